"""Converter for one comma2k19 segment (comma.ai's 2019 driving data set).

A segment folder holds numpy arrays, each stream as ``t.npy`` (seconds since device boot) and
``value.npy``:

- ``processed_log/IMU/accelerometer`` [m/s^2], ``gyro`` (Android-bias-corrected),
  ``gyro_uncalibrated`` (raw), ``gyro_bias`` [rad/s]; axes [forward, right, down] of the device;
- ``processed_log/GNSS/live_gnss_ublox``: rows ``[lat deg, lon deg, speed m/s, utc ms, altitude m,
  bearing deg]`` -- the u-blox receiver's fixes, ``t.npy`` being their arrival on the device;
- ``processed_log/CAN/speed`` [m/s], ``wheel_speed`` ``[FL, FR, RL, RR]`` [m/s];
- ``global_pose``: ``frame_times`` (boot time), ``frame_gps_times`` ``(week, tow)``,
  ``frame_positions`` / ``frame_velocities`` (ECEF m, m/s), ``frame_orientations`` (quaternion,
  ECEF from camera frame) -- the road-facing camera's pose from comma's offline optimiser.

Time base of the dataset: **device boot time** [s], the clock of every ``t.npy``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from ...config import DatasetConfig, GnssBias, GnssConfig, ImuConfig, ImuNoise, OdometerConfig, TruthConfig
from ...earth import LocalFrame, R_en, ecef_to_geodetic, normal_gravity
from ...errors import DataError
from ...recording import GnssStream, Truth
from ...transform import R_nb_to_euler, axes_to_R_bs, wrap_deg
from ..dataset import imu_frame
from .kinematics import (
    allan_deviation,
    along_track_specific_force_mps2,
    course_deg,
    identify_axes,
    mount_angles_deg,
    rotation_angle_deg,
    wahba,
)
from .report import ConversionReport, write_converted
from .timing import (
    centered_mean,
    estimate_time_offset,
    gps_leap_seconds,
    linear_fit,
    sampling_stats,
    utc_ms_to_gpst_week_tow,
)

#: u-blox M8-class fix accuracy assumed for live_gnss_ublox (no sigmas are logged)
ASSUMED_GNSS_SIGMAS = {"sigma_h_m": 0.5, "sigma_u_m": 1.0, "sigma_v_mps": 0.2}
#: slow receiver error (first-order Gauss-Markov, estimated by the smoother): u-blox M8-class
#: fixes wander by metres over minutes while their epoch-to-epoch scatter is decimetres
ASSUMED_GNSS_BIAS = {"sigma_e_m": 2.0, "sigma_n_m": 2.0, "sigma_u_m": 3.0, "corr_time_s": 300.0}

#: consumer (phone) MEMS IMU figures assumed for the segment (nothing is published for the device)
ASSUMED_IMU_NOISE = {
    "gyro_arw_deg_per_sqrt_h": 2.0,
    "accel_vrw_mps_per_sqrt_h": 1.5,
    "gyro_bias_initial_sigma_deg_per_h": {"uncalibrated": 18000.0, "calibrated": 1800.0},
    "accel_bias_initial_sigma_mps2": 0.3,
    "gyro_bias_rw_deg_per_h_per_sqrt_h": 100.0,
    "accel_bias_rw_mps2_per_sqrt_h": 0.1,
}


def load_comma_stream(src_dir, stream: str) -> tuple[np.ndarray, np.ndarray]:
    """``(t, value)`` of one comma2k19 stream, e.g. ``"processed_log/IMU/accelerometer"``.

    ``t`` is device boot time [s]; ``value`` as stored (units per stream, see the module doc).
    """
    d = Path(src_dir) / stream
    tp, vp = d / "t.npy", d / "value.npy"
    for p in (tp, vp):
        if not p.is_file():
            raise DataError(p, f"comma2k19 stream file not found ({stream})")
    t = np.load(tp)
    v = np.load(vp)
    if len(t) != len(v):
        raise DataError(vp, f"{len(v)} values for {len(t)} time stamps")
    return np.asarray(t, dtype=float), np.asarray(v, dtype=float)


def read_comma_imu(src_dir, gyro: str = "uncalibrated") -> dict:
    """IMU of a segment in the sensor's own axes (forward, right, down per comma's README).

    Parameters
    ----------
    src_dir : path-like
        Segment folder.
    gyro : {"uncalibrated", "calibrated"}
        ``gyro_uncalibrated`` (raw, bias left for the estimator) or ``gyro`` (Android's bias
        estimate removed).

    Returns
    -------
    dict
        ``t_s`` (boot time [s]), ``gyro_radps`` (N, 3), ``accel_mps2`` (N, 3),
        ``gyro_bias_radps`` (N, 3; Android's estimate), ``shared_time`` (bool: accelerometer and
        gyro share ``t.npy``), ``bias_consistency_radps`` (largest
        ``|gyro_uncalibrated - gyro - gyro_bias|``, NaN if not comparable), ``notes`` (list of str).
    """
    if gyro not in ("uncalibrated", "calibrated"):
        raise ValueError(f"gyro must be 'uncalibrated' or 'calibrated', got {gyro!r}")
    ta, a = load_comma_stream(src_dir, "processed_log/IMU/accelerometer")
    tg, g = load_comma_stream(src_dir, "processed_log/IMU/" + ("gyro_uncalibrated" if gyro == "uncalibrated" else "gyro"))
    tb, b = load_comma_stream(src_dir, "processed_log/IMU/gyro_bias")
    notes = []
    # gyro_uncalibrated - gyro should be Android's bias estimate
    other = "processed_log/IMU/" + ("gyro" if gyro == "uncalibrated" else "gyro_uncalibrated")
    consistency = float("nan")
    if (Path(src_dir) / other / "value.npy").is_file():
        to, go = load_comma_stream(src_dir, other)
        if np.array_equal(to, tg) and np.array_equal(tb, tg):
            unc, cal = (g, go) if gyro == "uncalibrated" else (go, g)
            consistency = float(np.abs(unc - cal - b).max())
    shared = bool(np.array_equal(ta, tg))
    if not shared:
        notes.append("accelerometer and gyro have different t.npy: the gyro is interpolated onto the accelerometer stamps")
        g = np.column_stack([np.interp(ta, tg, g[:, j]) for j in range(3)])
    if not np.array_equal(ta, tb):
        b = np.column_stack([np.interp(ta, tb, b[:, j]) for j in range(3)])
    d = np.diff(ta)
    if np.any(d <= 0):
        raise DataError(Path(src_dir) / "processed_log/IMU/accelerometer/t.npy", "IMU time stamps do not increase")
    return {"t_s": ta, "gyro_radps": g, "accel_mps2": a, "gyro_bias_radps": b, "shared_time": shared,
            "bias_consistency_radps": consistency, "notes": notes}


def read_comma_global_pose(src_dir) -> dict:
    """comma's global pose: ``t_s`` (boot), ``gps_week``, ``gps_tow_s``, ``p_e`` [m], ``v_e`` [m/s], ``q`` (as stored)."""
    gp = Path(src_dir) / "global_pose"
    out = {}
    for key, fn in (("t_s", "frame_times"), ("gps", "frame_gps_times"), ("p_e", "frame_positions"),
                    ("v_e", "frame_velocities"), ("q", "frame_orientations")):
        p = gp / f"{fn}.npy"
        if not p.is_file():
            raise DataError(p, "global_pose file not found")
        out[key] = np.asarray(np.load(p), dtype=float)
    out["gps_week"] = out["gps"][:, 0]
    out["gps_tow_s"] = out["gps"][:, 1]
    return out


def boot_to_gps_offset(pose: dict) -> tuple[float, float]:
    """Offset from boot time to GPS time (continuous seconds since 1980-01-06) from global_pose.

    Returns ``(offset_s, spread_s)``: ``t_gps = t_boot + offset_s``; ``spread_s`` is the range of
    the per-frame values (zero for a constant offset).
    """
    d = pose["gps_week"] * 604800.0 + pose["gps_tow_s"] - pose["t_s"]
    return float(np.median(d)), float(d.max() - d.min())


def infer_quaternion_convention(q, lat_deg, lon_deg, vel_enu, min_speed_mps: float = 2.0) -> tuple[str, np.ndarray, str, dict]:
    """Work out a pose quaternion's component order and the axes of the frame it rotates from.

    Tries ``[w, x, y, z]`` and ``[x, y, z, w]``; for each, the frame's axes are expressed in
    local-level ENU and compared with the direction of travel and the vertical.  The right order
    puts one axis along the velocity and one along the vertical.

    Parameters
    ----------
    q : (N, 4) array_like
        Quaternions (ECEF from the frame), as stored.
    lat_deg, lon_deg : (N,) array_like
        Where each pose is (for ECEF -> ENU).
    vel_enu : (N, 3) array_like
        Velocity [m/s] of each pose, ENU.

    Returns
    -------
    order : str
        ``"wxyz"`` or ``"xyzw"``.
    R_ef : (N, 3, 3) ndarray
        Rotation from the frame to ECEF.
    letters : str
        The frame's x, y, z axes as vehicle directions (e.g. ``"FRD"``).
    evidence : dict
        Mean alignment of each axis with the velocity and with up, for the chosen order, and the
        score of the rejected one.
    """
    q = np.asarray(q, dtype=float)
    v = np.asarray(vel_enu, dtype=float)
    sp = np.linalg.norm(v, axis=1)
    m = sp > min_speed_mps
    vdir = v[m] / sp[m, None]
    Ren = R_en(lat_deg, lon_deg)[m]
    best = None
    scores = {}
    for order, idx in (("wxyz", [1, 2, 3, 0]), ("xyzw", [0, 1, 2, 3])):
        R = Rotation.from_quat(q[:, idx]).as_matrix()
        Rnf = np.einsum("nji,njk->nik", Ren, R[m])
        along = np.array([np.mean(np.sum(Rnf[:, :, j] * vdir, axis=1)) for j in range(3)])
        up = np.array([np.mean(Rnf[:, 2, j]) for j in range(3)])
        score = float(np.max(np.abs(along)) + np.max(np.abs(up)))
        scores[order] = score
        if best is None or score > best[0]:
            best = (score, order, R, along, up)
    score, order, R, along, up = best
    i_f = int(np.argmax(np.abs(along)))
    i_u = int(np.argmax(np.abs(up)))
    if i_f == i_u or np.abs(along[i_f]) < 0.9 or np.abs(up[i_u]) < 0.9:
        raise ValueError(f"no quaternion order puts one axis along the travel and one vertical (scores {scores})")
    cols = [None, None, None]
    cols[i_f] = "F" if along[i_f] > 0 else "B"
    cols[i_u] = "U" if up[i_u] > 0 else "D"
    i_t = 3 - i_f - i_u
    for c in ("L", "R"):
        cols[i_t] = c
        try:
            axes_to_R_bs("".join(cols))
            break
        except ValueError:
            continue
    evidence = {"axis_dot_velocity": along.round(4).tolist(), "axis_dot_up": up.round(4).tolist(), "scores": scores}
    return order, R, "".join(cols), evidence


def read_comma_can_speeds(src_dir) -> pd.DataFrame:
    """CAN vehicle speed and the four wheel speeds of a segment, in one table (for a later odometer stream).

    Parameters
    ----------
    src_dir : path-like
        Segment folder (``processed_log/CAN/speed`` and ``processed_log/CAN/wheel_speed``).

    Returns
    -------
    pandas.DataFrame
        ``t_s`` (boot time [s], the speed messages' stamps), ``speed_mps``, ``wheel_fl_mps``,
        ``wheel_fr_mps``, ``wheel_rl_mps``, ``wheel_rr_mps`` [m/s].  Wheel speeds are taken at
        the same stamps when the two streams share them, otherwise linearly interpolated (NaN
        outside the wheel-speed span).
    """
    ts, s = load_comma_stream(src_dir, "processed_log/CAN/speed")
    tw, w = load_comma_stream(src_dir, "processed_log/CAN/wheel_speed")
    s = s.reshape(len(ts), -1)[:, 0]
    if w.ndim != 2 or w.shape[1] != 4:
        raise DataError(Path(src_dir) / "processed_log/CAN/wheel_speed/value.npy", f"expected (N, 4) wheel speeds, got {w.shape}")
    if not np.array_equal(ts, tw):
        w = np.column_stack([np.interp(ts, tw, w[:, j], left=np.nan, right=np.nan) for j in range(4)])
    return pd.DataFrame({
        "t_s": ts, "speed_mps": s,
        "wheel_fl_mps": w[:, 0], "wheel_fr_mps": w[:, 1], "wheel_rl_mps": w[:, 2], "wheel_rr_mps": w[:, 3],
    })


#: rear-axle centre of the RAV4 relative to the device behind the windshield, car frame FLU [m]:
#: wheelbase 2.66 m, device about 1 m behind the front axle and 1.4 m above the road, wheel radius 0.35 m
#: (assumed; the segment's yaw rates are too small to measure it, see the report)
ASSUMED_REAR_AXLE_B_M = (-1.7, 0.0, -1.1)
#: noise assumed for one CAN speed message [m/s] (the wheel speeds come in steps of 1/36 km/h), and its
#: correlation time [s]: CAN minus the reference speed scatters by 0.045 m/s and its 1 s means still by
#: 0.023 m/s (0.005 if independent): the ECU filters the speed
ASSUMED_CAN_SPEED_SIGMA_MPS = 0.05
ASSUMED_CAN_SPEED_CORR_TIME_S = 0.5


def comma_odometer(can: pd.DataFrame, rep: ConversionReport, t_ref, v_ref_enu, R_nb_ref, imu_time_offset_s: float = 0.0):
    """``odometer.csv`` (CAN speed and the four wheel speeds) and its ``dataset.yaml`` section (docs/odometer.md).

    Compares the CAN speed with the reference speed (its scale error) and clock, and fits the lateral
    velocity of the reference against its yaw rate (where the non-slipping point is); none of these is
    applied: the scale factor is estimated by the smoother, the offsets are reported.
    """
    from .timing import estimate_time_offset

    ok = np.isfinite(can.to_numpy()).all(axis=1)
    can = can[ok]
    keep = np.concatenate([[True], np.diff(can["t_s"].to_numpy()) > 0])
    if (~keep).any():
        rep.warnings.append(f"{int((~keep).sum())} CAN speed messages with repeated time stamps dropped")
    can = can[keep].reset_index(drop=True)
    t = can["t_s"].to_numpy() + imu_time_offset_s
    table = pd.DataFrame({"t_s": t, "speed_mps": can["speed_mps"], "fl_mps": can["wheel_fl_mps"], "fr_mps": can["wheel_fr_mps"],
                          "rl_mps": can["wheel_rl_mps"], "rr_mps": can["wheel_rr_mps"]})
    st = sampling_stats(t)
    sp_ref = np.interp(t, t_ref, np.linalg.norm(v_ref_enu, axis=1))
    m = sp_ref > 5.0
    ratio = {k: float(np.median(table[c][m] / sp_ref[m])) for k, c in (("CAN speed", "speed_mps"), ("front left", "fl_mps"),
                                                                        ("front right", "fr_mps"), ("rear left", "rl_mps"), ("rear right", "rr_mps"))}
    off = estimate_time_offset(t_ref, np.linalg.norm(v_ref_enu, axis=1), t, table["speed_mps"].to_numpy(), (-1.0, 1.0))
    rep.figures["CAN / reference speed (median, above 5 m/s): speed, fl, fr, rl, rr"] = [round(v, 5) for v in ratio.values()]
    rep.time_offsets_s["CAN speed vs reference speed (t_ref = t_can + offset), not applied"] = off.offset_s
    d = table["speed_mps"].to_numpy() / ratio["CAN speed"] - np.interp(t + off.offset_s, t_ref, np.linalg.norm(v_ref_enu, axis=1))
    d -= d.mean()
    tg = np.arange(t[0], t[-1], 0.01)
    dg = np.interp(tg, t, d)
    means = dg[: len(dg) // 100 * 100].reshape(-1, 100).mean(axis=1)
    rep.figures["CAN speed (scaled, shifted) - reference speed: std, std of 1 s means [m/s]"] = [
        round(float(d.std()), 4), round(float(means.std()), 4)]
    # where the car does not slip: lateral velocity of the reference (camera) = d * yaw rate, d ahead of that point
    v_b = np.einsum("nji,nj->ni", R_nb_ref, v_ref_enu)
    wz = -np.gradient(np.unwrap(np.radians(R_nb_to_euler(R_nb_ref)[2])), t_ref)
    A = np.column_stack([wz, np.ones_like(wz)])
    coef, *_ = np.linalg.lstsq(A, v_b[:, 1], rcond=None)
    res = v_b[:, 1] - A @ coef
    sd = float(res.std() / max(wz.std() * np.sqrt(len(wz)), 1e-12))
    rep.figures["reference lateral velocity = d x yaw rate: d [m] (sigma, ignoring correlation), yaw-rate std [rad/s]"] = [
        round(float(coef[0]), 2), round(sd, 2), round(float(wz.std()), 4)]
    rep.findings.append(
        f"odometer.csv: CAN vehicle speed and the four wheel speeds, {len(table)} messages at {st.mean_rate_hz:.1f} Hz "
        f"(irregular: intervals {st.min_dt_s * 1e3:.1f} to {st.max_dt_s * 1e3:.1f} ms); against the reference the CAN speed "
        f"reads {100 * (ratio['CAN speed'] - 1):+.2f} % (scale factor k = {1 / ratio['CAN speed'] - 1:+.4f} in fgnav's "
        f"convention, left to the smoother), rear wheels {100 * (0.5 * (ratio['rear left'] + ratio['rear right']) - 1):+.2f} %, "
        f"and lags it by {off.offset_s * 1e3:.0f} ms (correlation {off.correlation:.4f}; not applied)"
    )
    rep.assumptions.append(
        f"odometer measurement point and non-slipping point: the rear-axle centre, assumed at {list(ASSUMED_REAR_AXLE_B_M)} m "
        f"from the device (car frame FLU; RAV4 wheelbase 2.66 m); the reference's lateral velocity against its yaw rate puts "
        f"the device {coef[0]:.2f} m ahead of the non-slipping point, but the highway's yaw rates ({wz.std():.4f} rad/s rms) "
        f"are too small for that to mean much (formal sigma {sd:.2f} m ignores the reference's correlated errors and the "
        f"roll between camera and car): not used; CAN speed noise {ASSUMED_CAN_SPEED_SIGMA_MPS} m/s per "
        f"message, correlated over {ASSUMED_CAN_SPEED_CORR_TIME_S} s (figures below); the car frame's x axis is the mean "
        "direction of travel, so the nominal mounting angles are 0 (+- 2 deg)"
    )
    cfg = OdometerConfig(file="odometer.csv", rate_hz=float(np.round(1.0 / st.median_dt_s)), use="speed", wheels="rear",
                         lever_arm_b_m=ASSUMED_REAR_AXLE_B_M, nhc_point_b_m=ASSUMED_REAR_AXLE_B_M,
                         speed_sigma_mps=ASSUMED_CAN_SPEED_SIGMA_MPS, speed_corr_time_s=ASSUMED_CAN_SPEED_CORR_TIME_S)
    return cfg, table


def car_frame_from_velocity(R_bnom_f, vel_f) -> tuple[np.ndarray, dict]:
    """Rotation from a car body frame (FLU, x along the mean travel) to a device frame.

    Parameters
    ----------
    R_bnom_f : (3, 3) array_like
        Device frame -> the device's nominal FLU axes (from its axis letters).
    vel_f : (N, 3) array_like
        Velocities expressed in the device frame (moving epochs only).

    Returns
    -------
    R_fb : (3, 3) ndarray
        Car FLU -> device frame.  The car's x axis is the mean direction of travel seen from the
        device; its z axis is the device's nominal up made perpendicular to it (the roll between
        car and device is taken as zero: it is not observable from the velocity).
    info : dict
        ``yaw_deg`` (travel left of the device's forward axis), ``pitch_deg`` (travel above it),
        ``spread_deg`` (rms scatter of the travel direction about its mean).
    """
    R = np.asarray(R_bnom_f, dtype=float)
    u = np.asarray(vel_f, dtype=float) @ R.T
    u /= np.linalg.norm(u, axis=1)[:, None]
    x = u.mean(axis=0)
    x /= np.linalg.norm(x)
    zn = np.array([0.0, 0.0, 1.0])
    z = zn - (zn @ x) * x
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    R_nom_car = np.column_stack([x, y, z])
    spread = float(np.degrees(np.sqrt(np.mean(np.sum((u - x) ** 2, axis=1)))))
    info = {"yaw_deg": float(np.degrees(np.arctan2(x[1], x[0]))), "pitch_deg": float(np.degrees(np.arcsin(x[2]))),
            "spread_deg": spread}
    return R.T @ R_nom_car, info


def convert_comma2k19(
    src_dir,
    out_dir,
    *,
    name: str = "comma2k19-segment",
    gyro: str = "uncalibrated",
    body: str = "car",
    gnss_time: str = "fix",
    gnss_time_offset_s: float = 0.0,
    imu_time_offset_s: float = 0.0,
    imu_rate_hz: float = 104.0,
    altitude: str = "auto",
    sigma_h_m: float = ASSUMED_GNSS_SIGMAS["sigma_h_m"],
    sigma_u_m: float = ASSUMED_GNSS_SIGMAS["sigma_u_m"],
    sigma_v_mps: float = ASSUMED_GNSS_SIGMAS["sigma_v_mps"],
    gnss_bias: dict | None = ASSUMED_GNSS_BIAS,
    min_speed_mps: float = 2.0,
) -> ConversionReport:
    """Convert one comma2k19 segment into an fgnav dataset (IMU, u-blox fixes, comma's pose as truth).

    Time base of the dataset: device boot time [s] (every ``t.npy``).

    Parameters
    ----------
    src_dir, out_dir : path-like
        Segment folder; dataset folder to write.
    name : str
        Dataset name.
    gyro : {"uncalibrated", "calibrated"}
        Which gyro stream goes into ``imu.csv`` (raw, or with Android's bias estimate removed).
    body : {"car", "device"}
        Body frame of the dataset: the car (x along the mean direction of travel, found from
        the reference pose) or the device/camera frame itself.  ``imu.axes`` and the truth
        attitude both refer to it.
    gnss_time : {"fix", "arrival"}
        GNSS epoch: the receiver's time of fix (``utc_timestamp`` -> GPST with the leap
        seconds -> boot time with ``global_pose``'s boot-to-GPS offset) or the arrival on the
        device (``t.npy``, ~0.2 s later).
    gnss_time_offset_s, imu_time_offset_s : float
        Extra offsets added to the GNSS and IMU stamps [s] (default none; the report gives the
        offsets the data suggest).
    imu_rate_hz : float
        Nominal IMU rate for ``dataset.yaml`` (the data run at ~104.3 Hz).
    altitude : {"auto", "ellipsoidal", "msl"}
        What ``altitude`` of live_gnss_ublox is.  ``"auto"``: compared with the reference's
        ellipsoidal height; a mean difference beyond 5 m is taken as the geoid undulation of an
        MSL altitude and removed (h = altitude - difference).
    sigma_h_m, sigma_u_m, sigma_v_mps : float
        Assumed 1-sigma of the fixes: horizontal and vertical position [m], each horizontal
        velocity component [m/s] (none are logged): the white, epoch-to-epoch part.
    gnss_bias : dict or None
        Slow receiver position error written to ``gnss.position_bias`` (keys of
        :class:`fgnav.config.GnssBias`); None for white noise only.
    min_speed_mps : float
        Below this speed the course is not used [m/s].

    Returns
    -------
    ConversionReport
        Also written into the dataset's ``README.md``.
    """
    if body not in ("car", "device"):
        raise ValueError(f"body must be 'car' or 'device', got {body!r}")
    if gnss_time not in ("fix", "arrival"):
        raise ValueError(f"gnss_time must be 'fix' or 'arrival', got {gnss_time!r}")
    if altitude not in ("auto", "ellipsoidal", "msl"):
        raise ValueError(f"altitude must be 'auto', 'ellipsoidal' or 'msl', got {altitude!r}")
    src = Path(src_dir)
    out = Path(out_dir)
    rep = ConversionReport(name=name, source=str(src), out_dir=str(out),
                           time_base="device boot time [s] (the clock of every t.npy)")
    rep.sources.append("comma2k19 README (format section) as quoted in the segment's SOURCE.md: IMU axes [forward, "
                       "right, down], units, live_gnss_ublox row layout, global_pose contents")

    # ---- reference pose --------------------------------------------------------------------------
    pose = read_comma_global_pose(src)
    tt = pose["t_s"]
    lat_t, lon_t, h_t = ecef_to_geodetic(pose["p_e"])
    Ren = R_en(lat_t, lon_t)
    v_enu = np.einsum("nji,nj->ni", Ren, pose["v_e"])
    order, R_ec, cam_letters, qev = infer_quaternion_convention(pose["q"], lat_t, lon_t, v_enu, min_speed_mps)
    rep.findings.append(
        f"global_pose quaternions are [{', '.join(order)}] (scalar {'first' if order == 'wxyz' else 'last'}) and "
        f"rotate camera-frame vectors into ECEF: with that order the camera axes x, y, z have mean dot products "
        f"{qev['axis_dot_velocity']} with the direction of travel and {qev['axis_dot_up']} with up, so the "
        f"'camera frame' is {cam_letters}"
        + (" (x forward, y right, z down: comma's device frame, not an optical frame); " if cam_letters == "FRD" else "; ")
        + f"the other order scores {min(qev['scores'].values()):.3f} against {max(qev['scores'].values()):.3f}"
    )
    R_nc = np.einsum("nji,njk->nik", Ren, R_ec)
    R_bnom_c = axes_to_R_bs(cam_letters)
    moving_t = np.linalg.norm(v_enu, axis=1) > min_speed_mps
    v_c = np.einsum("nji,nj->ni", R_nc, v_enu)
    if body == "car":
        R_cb, mi = car_frame_from_velocity(R_bnom_c, v_c[moving_t])
        rep.findings.append(
            f"car body frame: seen from the camera the car travels {abs(mi['yaw_deg']):.2f} deg to the "
            f"{'left' if mi['yaw_deg'] > 0 else 'right'} of and {abs(mi['pitch_deg']):.2f} deg "
            f"{'above' if mi['pitch_deg'] > 0 else 'below'} the camera's x axis (rms scatter {mi['spread_deg']:.2f} deg): the "
            f"camera looks {abs(mi['pitch_deg']):.1f} deg {'down' if mi['pitch_deg'] > 0 else 'up'}; the body frame "
            "(FLU) of truth.csv and imu.axes is the car's, x along that mean travel direction"
        )
        rep.figures["camera in car: travel direction (yaw left, pitch up) [deg]"] = [
            round(mi["yaw_deg"], 3), round(mi["pitch_deg"], 3)]
        rep.assumptions.append(
            "the roll between the camera (device) and the car is taken as zero: it is not observable from the "
            "velocity (the camera's mean roll against local level over the segment is reported below; road "
            "crossfall of ~1 deg is typical)"
        )
    else:
        R_cb = R_bnom_c.T
    R_nb = R_nc @ R_cb
    roll_t, pitch_t, head_t = R_nb_to_euler(R_nb)
    roll_c, pitch_c, _ = R_nb_to_euler(R_nc @ R_bnom_c.T)
    rep.figures["camera roll, pitch against local level: mean (std) [deg]"] = (
        f"roll {roll_c.mean():+.2f} ({roll_c.std():.2f}), pitch {pitch_c.mean():+.2f} ({pitch_c.std():.2f})"
    )
    crs = course_deg(v_enu)
    dh = wrap_deg(head_t - crs)[moving_t]
    rep.figures["truth heading - direction of travel: mean, rms, max [deg]"] = [
        round(float(dh.mean()), 3), round(float(np.sqrt(np.mean(dh**2))), 3), round(float(np.abs(dh).max()), 3)]
    truth = Truth(tt, lat_t, lon_t, h_t, v_enu, np.column_stack([roll_t, pitch_t, head_t]))
    rep.assumptions.append(
        "truth.csv is the road-facing camera's pose from comma's offline tightly-coupled INS/GNSS/vision optimiser "
        "(a high-quality reference, not independent truth); its position is the camera's, taken as the body "
        "origin: the camera-to-IMU offset is unknown and small (both are in the same device)"
    )
    b2g, spread = boot_to_gps_offset(pose)
    rep.figures["boot -> GPS time offset from global_pose [s]"] = f"{b2g:.6f} (per-frame spread {spread * 1e6:.1f} us)"

    # ---- IMU --------------------------------------------------------------------------------------
    imu = read_comma_imu(src, gyro)
    rep.warnings += imu["notes"]
    t_imu = imu["t_s"] + imu_time_offset_s
    if imu_time_offset_s:
        rep.time_offsets_s["IMU, imposed"] = imu_time_offset_s
    g_s, a_s = imu["gyro_radps"], imu["accel_mps2"]
    st = sampling_stats(t_imu)
    rep.figures["imu sampling"] = st.describe()
    rep.findings.append(
        f"accelerometer and gyro {'share one t.npy' if imu['shared_time'] else 'have different t.npy'}; IMU at "
        f"{st.mean_rate_hz:.3f} Hz mean ({1 / st.median_dt_s:.3f} Hz median), intervals {st.min_dt_s * 1e3:.3f} to "
        f"{st.max_dt_s * 1e3:.3f} ms, {st.n_gaps} gap(s); rate_hz = {imu_rate_hz:g} (nominal output data rate)"
    )
    gb = imu["gyro_bias_radps"]
    rep.figures["Android gyro_bias (mean over segment) [deg/s]"] = np.degrees(gb.mean(axis=0)).round(4).tolist()
    rep.figures["Android gyro_bias range over segment [deg/s]"] = float(np.degrees(np.ptp(gb, axis=0).max()))
    rep.findings.append(
        f"gyro stream '{gyro}' written ("
        + ("raw" if gyro == "uncalibrated" else "Android's bias estimate removed")
        + f"; gyro_uncalibrated - gyro - gyro_bias is at most {imu['bias_consistency_radps']:.3g} rad/s; Android's bias "
        f"estimate {np.degrees(gb.mean(axis=0)).round(3).tolist()} deg/s, "
        + ("constant over the segment)" if np.ptp(gb, axis=0).max() == 0
           else f"varying by up to {np.degrees(np.ptp(gb, axis=0).max()):.3f} deg/s)")
    )
    # axes check against the reference: gravity, a turn (the pose's yaw rate), an acceleration
    w_ref, f_ref, t_mid = _reference_rates(tt, R_nc, v_enu, lat_t, h_t)
    R_nc_mid = R_nc[:-1]
    w_up = np.einsum("nij,nj->ni", R_nc_mid, w_ref)[:, 2]
    fat_t = along_track_specific_force_mps2(tt, v_enu, lat_t, h_t, min_speed_mps)
    fat_mid = np.interp(t_mid, tt, fat_t)
    h_ref = float(np.median(np.diff(tt)))
    g_for_axes = g_s - (gb if gyro == "uncalibrated" else 0.0)
    letters, ev = identify_axes(t_imu, g_for_axes, a_s, t_mid, w_up, fat_mid, 0.0, 0.5 * h_ref)
    rep.findings.append(
        f"IMU axes from the data: {letters} (comma: [forward, right, down]): mean specific force "
        f"{np.round(ev['mean_specific_force_mps2'], 3).tolist()} m/s^2 (up is {ev['up_axis']}); that axis' gyro "
        f"follows the reference pose's yaw rate (correlation {ev['yaw_correlation']:.3f}, scale {ev['yaw_scale']:.3f}); "
        f"forward is {ev['forward_axis']} (along-track correlations "
        f"{ {k: round(v, 3) for k, v in ev['forward_correlations'].items()} })"
    )
    if letters != "FRD":
        rep.warnings.append(f"the data say the IMU axes are {letters}, not FRD as documented; {letters} is used")
    R_c_s = R_bnom_c.T @ axes_to_R_bs(letters)     # IMU axes taken as the device (camera) axes
    R_bs = R_cb.T @ R_c_s
    # residual rotation IMU vs camera, from the gyro and the specific force
    gi = np.column_stack([np.interp(t_mid, t_imu, centered_mean(t_imu, g_for_axes[:, j], 0.5 * h_ref)) for j in range(3)])
    R_gyro = wahba(w_ref, gi)
    ai = np.column_stack([np.interp(tt, t_imu, centered_mean(t_imu, a_s[:, j], h_ref)) for j in range(3)])
    R_acc = wahba(f_ref, ai)
    for what, Rx in (("gyro", R_gyro), ("specific force", R_acc)):
        dR = Rx @ R_c_s.T
        rep.figures[f"IMU vs camera frame from {what} (angle, roll/pitch/yaw) [deg]"] = (
            [round(rotation_angle_deg(dR), 3)] + [round(x, 3) for x in mount_angles_deg(dR)])
    rep.assumptions.append(
        f"the IMU axes are the camera (device) frame's axes exactly; the data put them within "
        f"{max(rotation_angle_deg(R_gyro @ R_c_s.T), rotation_angle_deg(R_acc @ R_c_s.T)):.1f} deg of it (Wahba fits "
        "of the gyro to the reference angular rate and of the accelerometer to the reference specific force; at "
        "that level not separable from gyro/accelerometer biases)"
    )
    if body == "car":
        axes_yaml = [[float(f"{x:.12f}") + 0.0 for x in row] for row in _orthonormal(R_bs)]
    else:
        axes_yaml = letters
    rep.imu_axes = axes_yaml
    # IMU clock against the reference
    off_imu = {}
    for j, ax in enumerate("xyz"):
        e = estimate_time_offset(t_mid, w_ref[:, j], t_imu, centered_mean(t_imu, g_for_axes[:, j], 0.5 * h_ref), (-0.5, 0.5))
        off_imu[ax] = (e.offset_s, e.correlation)
    rep.figures["IMU clock vs reference from the gyro axes x, y, z: offset [ms] (corr)"] = [
        f"{v[0] * 1e3:+.1f} ({v[1]:.3f})" for v in off_imu.values()]
    best = max(off_imu.values(), key=lambda v: v[1])
    rep.time_offsets_s["IMU vs reference pose (best gyro axis), not applied"] = best[0]
    rep.findings.append(
        f"IMU stamps against the reference pose: the gyro axes match the pose's angular rate best at "
        f"{', '.join(f'{v[0] * 1e3:+.0f} ms' for v in off_imu.values())} (x, y, z; t_pose = t_imu + offset): "
        "under one 104 Hz sample, not applied"
    )

    # ---- GNSS -------------------------------------------------------------------------------------
    t_arr, gv = load_comma_stream(src, "processed_log/GNSS/live_gnss_ublox")
    if gv.ndim != 2 or gv.shape[1] != 6:
        raise DataError(src / "processed_log/GNSS/live_gnss_ublox/value.npy", f"expected (N, 6) rows, got {gv.shape}")
    wk, tow = utc_ms_to_gpst_week_tow(gv[:, 3])
    t_fix = wk * 604800.0 + tow - b2g
    lat_g, lon_g, spd, alt, brg = gv[:, 0], gv[:, 1], gv[:, 2], gv[:, 4], gv[:, 5]
    lat_ = np.percentile(t_arr - t_fix, [0, 50, 100])
    rep.figures["GNSS arrival - time of fix: min, median, max [s]"] = [round(float(x), 4) for x in lat_]
    t_g = (t_fix if gnss_time == "fix" else t_arr) + gnss_time_offset_s
    if gnss_time_offset_s:
        rep.time_offsets_s["GNSS, imposed"] = gnss_time_offset_s
    order_g = np.argsort(t_g, kind="stable")
    if np.any(np.diff(t_g) <= 0):
        keep = np.concatenate([[True], np.diff(t_g[order_g]) > 0])
        rep.warnings.append(f"{int((~keep).sum())} GNSS fixes with repeated time stamps dropped")
        order_g = order_g[keep]
    t_g, lat_g, lon_g, spd, alt, brg, t_arr_s = (x[order_g] for x in (t_g, lat_g, lon_g, spd, alt, brg, t_arr))
    gst = sampling_stats(t_g)
    gnss_rate = float(np.round(1.0 / gst.median_dt_s))
    rep.figures["gnss sampling"] = gst.describe()
    rep.findings.append(
        "GNSS epochs: "
        + (f"time of fix: utc_timestamp (Unix ms, UTC) + {gps_leap_seconds(gv[0, 3] * 1e-3):.0f} leap seconds -> "
           "GPST -> boot time with global_pose"
           if gnss_time == "fix" else "arrival on the device (t.npy)")
        + f"; fixes arrive {lat_[1]:.3f} s (median) after their time of fix; {gnss_rate:g} Hz with {gst.n_gaps} missed epoch(s)"
    )
    # altitude type
    h_ref_g = np.interp(t_g, tt, h_t)
    dalt = alt - h_ref_g
    mean_d = float(np.mean(dalt))
    rep.figures["GNSS altitude - reference ellipsoidal height: mean, std [m]"] = [round(mean_d, 3), round(float(np.std(dalt)), 3)]
    if altitude == "auto":
        alt_type = "ellipsoidal" if abs(mean_d) < 5.0 else "msl"
    else:
        alt_type = altitude
    if alt_type == "ellipsoidal":
        h_g = alt
        rep.findings.append(
            f"live_gnss_ublox altitude is ellipsoidal (WGS84): it exceeds the reference's ellipsoidal height by only "
            f"{mean_d:+.2f} +- {np.std(dalt):.2f} m, while an MSL altitude would differ from it by the geoid undulation "
            "(tens of metres almost everywhere; about -32 m in the San Francisco Bay Area); written unchanged"
        )
    else:
        h_g = alt - mean_d
        rep.findings.append(
            f"live_gnss_ublox altitude taken as above mean sea level: the reference ellipsoidal height is "
            f"{-mean_d:+.2f} m from it on average, used as the geoid undulation (h = altitude - {mean_d:.2f} m)"
        )
        rep.assumptions.append("one constant geoid undulation over the segment (taken from the reference)")
    ve = spd * np.sin(np.radians(brg))
    vn = spd * np.cos(np.radians(brg))
    vel_g = np.column_stack([ve, vn, np.full(len(t_g), np.nan)])
    n = len(t_g)
    gnss = GnssStream(
        t_g, lat_g, lon_g, h_g, np.column_stack([np.full(n, sigma_h_m), np.full(n, sigma_h_m), np.full(n, sigma_u_m)]),
        vel_g, np.column_stack([np.full(n, sigma_v_mps), np.full(n, sigma_v_mps), np.full(n, np.nan)]),
    )
    rep.assumptions.append(
        f"no accuracies are logged: assumed u-blox M8-class sigmas {sigma_h_m} m horizontal, {sigma_u_m} m vertical "
        f"and {sigma_v_mps} m/s per horizontal velocity component; velocity from speed and bearing (clockwise from "
        "north) as ve = speed sin(bearing), vn = speed cos(bearing); no vertical velocity; no quality or satellite count"
    )
    if gnss_bias is not None:
        rep.assumptions.append(
            "slow GNSS position error modelled as a first-order Gauss-Markov bias estimated by the smoother: sigma "
            f"{gnss_bias['sigma_e_m']}/{gnss_bias['sigma_n_m']}/{gnss_bias['sigma_u_m']} m (east/north/up), "
            f"correlation time {gnss_bias['corr_time_s']} s (u-blox M8 class: metres of wander over minutes, decimetres "
            "epoch to epoch; the scatter about the mean offset seen against the reference, below, is ~0.4 m)"
        )
    # GNSS against the reference: bearing, speed, position, timing
    crs_ref = np.interp(t_g, tt, np.unwrap(np.radians(crs)))
    dbr = wrap_deg(brg - np.degrees(crs_ref))
    sp_ref = np.interp(t_g, tt, np.hypot(v_enu[:, 0], v_enu[:, 1]))
    rep.figures["GNSS bearing - reference course: mean, std [deg]"] = [round(float(dbr.mean()), 3), round(float(dbr.std()), 3)]
    rep.figures["GNSS speed - reference horizontal speed: mean, std [m/s]"] = [
        round(float(np.mean(spd - sp_ref)), 4), round(float(np.std(spd - sp_ref)), 4)]
    frame = LocalFrame(float(lat_t[0]), float(lon_t[0]), float(h_t[0]))
    pg = frame.geodetic_to_w(lat_g, lon_g, h_g)
    pt = frame.geodetic_to_w(lat_t, lon_t, h_t)
    pti = np.column_stack([np.interp(t_g, tt, pt[:, j]) for j in range(3)])
    vti = np.column_stack([np.interp(t_g, tt, v_enu[:, j]) for j in range(3)])
    vh = vti[:, :2] / np.linalg.norm(vti[:, :2], axis=1)[:, None]
    d = pg - pti
    along = d[:, 0] * vh[:, 0] + d[:, 1] * vh[:, 1]
    cross = d[:, 0] * vh[:, 1] - d[:, 1] * vh[:, 0]
    rep.figures["GNSS - reference position: along-track, right, up mean [m]"] = [
        round(float(along.mean()), 3), round(float(cross.mean()), 3), round(float(d[:, 2].mean()), 3)]
    rep.figures["GNSS - reference horizontal position: std about the mean [m]"] = round(
        float(np.sqrt(np.var(along) + np.var(cross))), 3)
    span = 3
    fat_g = along_track_specific_force_mps2(t_g, vel_g, lat_g, h_g, min_speed_mps, span=span)
    hw = span * gst.median_dt_s
    a_body_fwd = (a_s @ R_bs.T)[:, 0]
    e_imu = estimate_time_offset(t_g, fat_g, t_imu, centered_mean(t_imu, a_body_fwd, hw), (-0.5, 0.5))
    fat_ref = along_track_specific_force_mps2(tt, v_enu, lat_t, h_t, min_speed_mps)
    e_ref = estimate_time_offset(t_g, fat_g, tt, centered_mean(tt, fat_ref, hw), (-0.5, 0.5))
    rep.time_offsets_s["GNSS d|v|/dt vs IMU forward accelerometer (t_gnss = t_imu + offset), not applied"] = e_imu.offset_s
    rep.time_offsets_s["GNSS d|v|/dt vs reference d|v|/dt (t_gnss = t_ref + offset), not applied"] = e_ref.offset_s
    k_al, c_al, r_al = linear_fit(sp_ref, along)
    rep.figures["GNSS along-track residual = a * speed + b: a [s], b [m], corr"] = [
        round(k_al, 4), round(c_al, 3), round(r_al, 3)]
    rep.findings.append(
        f"GNSS velocities fit the time-of-fix stamps: the GNSS speed change over +-{hw:.1f} s matches the IMU's "
        f"forward specific force at {e_imu.offset_s * 1e3:+.0f} ms (correlation {e_imu.correlation:.3f}) and the "
        f"reference's at {e_ref.offset_s * 1e3:+.0f} ms ({e_ref.correlation:.3f}); the arrival stamps would be "
        f"~{lat_[1]:.2f} s late. The GNSS positions however sit {along.mean():+.2f} m along track (and "
        f"{cross.mean():+.2f} m right, {d[:, 2].mean():+.2f} m up) of the camera pose, and the along-track part grows "
        f"with speed: {k_al:.3f} s * speed {c_al:+.2f} m (correlation {r_al:.2f}) -- the positions behave as if "
        f"valid {k_al:.2f} s after their stamp, the velocities do not; no offset is applied "
        f"(gnss_time_offset_s={k_al:.2f} would align the positions with the reference and shift the velocities)"
    )
    if abs(k_al) > 0.05 and abs(r_al) > 0.5:
        rep.warnings.append(
            f"GNSS positions lead the reference by {k_al:.2f} s * speed along track while the GNSS velocities are "
            f"aligned within {max(abs(e_imu.offset_s), abs(e_ref.offset_s)) * 1e3:.0f} ms: a latency between u-blox "
            "position and velocity, or in comma's boot-to-GPS mapping"
        )
    if abs(e_imu.offset_s) > 0.05:
        rep.warnings.append(
            f"GNSS and IMU clocks disagree by {e_imu.offset_s * 1e3:.0f} ms (GNSS speed change vs forward accelerometer)")
    rep.assumptions.append(
        "GNSS lever arm [0, 0, 0]: the u-blox antenna position relative to the IMU is not given (both in the device)")

    # ---- noise ------------------------------------------------------------------------------------
    rg = gi @ R_c_s.T - w_ref
    rg -= np.nanmean(rg, axis=0)
    ra = ai @ R_c_s.T - f_ref
    ok = np.isfinite(ra).all(axis=1)
    ra = ra[ok] - ra[ok].mean(axis=0)
    fs_ref = 1.0 / h_ref
    dg = np.degrees(allan_deviation(rg, fs_ref, 1.0))
    da = allan_deviation(ra, fs_ref, 1.0)
    rep.figures["IMU - reference, Allan dev at 1 s, gyro x,y,z [deg/s/sqrt(Hz)] (bounds the white noise)"] = \
        dg.round(4).tolist()
    rep.figures["IMU - reference, Allan dev at 1 s, accel x,y,z [m/s^2/sqrt(Hz)] (bounds the white noise)"] = \
        da.round(4).tolist()
    c = ASSUMED_IMU_NOISE
    noise = ImuNoise(
        gyro_arw_deg_per_sqrt_h=c["gyro_arw_deg_per_sqrt_h"],
        accel_vrw_mps_per_sqrt_h=c["accel_vrw_mps_per_sqrt_h"],
        gyro_bias_initial_sigma_deg_per_h=c["gyro_bias_initial_sigma_deg_per_h"][gyro],
        accel_bias_initial_sigma_mps2=c["accel_bias_initial_sigma_mps2"],
        gyro_bias_rw_deg_per_h_per_sqrt_h=c["gyro_bias_rw_deg_per_h_per_sqrt_h"],
        accel_bias_rw_mps2_per_sqrt_h=c["accel_bias_rw_mps2_per_sqrt_h"],
    )
    rep.assumptions.append(
        f"IMU noise: conservative consumer (phone) MEMS figures, nothing being published for the device: ARW "
        f"{noise.gyro_arw_deg_per_sqrt_h} deg/sqrt(h) (= {noise.gyro_arw_deg_per_sqrt_h / 60:.3f} deg/s/sqrt(Hz); the "
        f"IMU-minus-reference Allan deviation at 1 s is {dg.round(3).tolist()}), VRW {noise.accel_vrw_mps_per_sqrt_h} "
        f"m/s/sqrt(h) (= {noise.accel_vrw_mps_per_sqrt_h / 60:.4f} m/s^2/sqrt(Hz); data {da.round(3).tolist()}, the "
        "vertical axis carrying the road's vibration), turn-on bias "
        f"{noise.gyro_bias_initial_sigma_deg_per_h:g} deg/h ({noise.gyro_bias_initial_sigma_deg_per_h / 3600:g} deg/s; "
        f"Android's bias estimate reaches {np.degrees(np.abs(gb).max()):.2f} deg/s) and "
        f"{noise.accel_bias_initial_sigma_mps2} m/s^2, bias random walks {noise.gyro_bias_rw_deg_per_h_per_sqrt_h} "
        f"deg/h/sqrt(h) and {noise.accel_bias_rw_mps2_per_sqrt_h} m/s^2/sqrt(h)"
    )
    g_loc = float(normal_gravity(lat_t.mean(), h_t.mean()))
    rep.figures["mean |specific force| vs normal gravity [m/s^2]"] = [
        round(float(np.linalg.norm(a_s, axis=1).mean()), 4), round(g_loc, 4)]

    # ---- write ------------------------------------------------------------------------------------
    rep.counts.update(imu=len(t_imu), gnss=len(t_g), truth=len(tt))
    rep.rates_hz.update(imu=imu_rate_hz, gnss=gnss_rate)
    odo_cfg, odo_table = comma_odometer(read_comma_can_speeds(src), rep, tt, v_enu, R_nb, imu_time_offset_s)
    cfg = DatasetConfig(
        name=name,
        description="comma2k19 segment: phone-grade IMU and u-blox fixes of a Toyota RAV4 on California highway 280",
        imu=ImuConfig(rate_hz=imu_rate_hz, axes=axes_yaml, noise=noise),
        gnss=GnssConfig(rate_hz=gnss_rate, position_bias=GnssBias(**gnss_bias) if gnss_bias is not None else None),
        truth=TruthConfig(description="comma's offline-optimised pose of the road-facing camera (not independent truth)"),
        odometer=odo_cfg,
    )
    from ..atomic import write_csv

    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / odo_cfg.file, odo_table, float_format="%.10g")  # before write_converted reads the dataset back
    intro = (
        "One 60 s segment of comma2k19 (comma.ai, MIT licence): "
        f"`{rep.source}`. truth.csv is **the road-facing camera's pose from comma's offline tightly-coupled "
        "INS/GNSS/vision optimiser** -- a high-quality reference, not independent truth; the camera-to-IMU offset is "
        "unknown and small."
    )
    return write_converted(out, cfg, imu_frame(t_imu, g_s, a_s), gnss, truth, rep, intro)


def _reference_rates(t, R_nf, v_enu, lat, h):
    """Angular rate (frame axes, midpoints) and specific force (frame axes, epochs) of a reference pose.

    The angular rate is the rotation between consecutive poses over their interval (with respect
    to local level: the Earth and transport rates, ~1e-4 rad/s, are neglected).
    """
    dR = np.einsum("nji,njk->nik", R_nf[:-1], R_nf[1:])
    w = Rotation.from_matrix(dR).as_rotvec() / np.diff(t)[:, None]
    t_mid = 0.5 * (t[1:] + t[:-1])
    from .kinematics import central_difference

    a = central_difference(t, v_enu)
    a[:, 2] += normal_gravity(lat, h)
    f = np.einsum("nji,nj->ni", R_nf, a)
    return w, f, t_mid


def _orthonormal(R) -> np.ndarray:
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=float))
    return U @ Vt
