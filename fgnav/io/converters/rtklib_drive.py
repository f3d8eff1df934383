"""Converter for rtklibexplorer's GNSS_IMU car drive ``drive_0708`` (RTKLIB .pos + raw IMU log).

Upstream: github.com/rtklibexplorer/GNSS_IMU (``data/drive_0708``; configuration
``src/drive_config.py``, IMU log conversion ``src/convert_imu_file.py``).  The upstream aligns
the IMU clock with a binary tag file that is not part of the recording used here, so the
IMU-to-GPS-time offset is estimated from the data (gyro yaw rate against the GNSS course rate,
cross-checked with the longitudinal accelerometer against the GNSS speed change).
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ...config import DatasetConfig, GnssConfig, ImuConfig, ImuNoise, TruthConfig
from ...earth import LocalFrame, normal_gravity
from ...errors import DataError
from ...recording import GnssStream, Truth
from ...transform import axes_to_R_bs
from ..dataset import imu_frame
from .kinematics import (
    R_nb_from_velocity,
    allan_deviation,
    along_track_specific_force_mps2,
    body_specific_force_from_track,
    course_rate_up_radps,
    identify_axes,
    longest_true_run,
    mount_angles_deg,
    rotation_angle_deg,
    wahba,
)
from .report import ConversionReport, write_converted
from .rtklib import floor_sigmas, read_rtklib_pos, read_rtklibexplorer_imu
from .timing import centered_mean, estimate_time_offset, fit_regular_grid, linear_fit, sampling_stats

log = logging.getLogger("fgnav")

G0_MPS2 = 9.80665  #: standard gravity: the accelerometer's "g" [m/s^2]

#: IMU figures of upstream ``src/drive_config.py`` (commit 8235ee6c), in upstream's units
UPSTREAM_DRIVE_CONFIG = {
    "imu_sample_rate": 100,                # Hz
    "gyro_noise_PSD": 0.0038,              # deg/s/sqrt(Hz)
    "accel_noise_PSD": 70.0,               # ug/sqrt(Hz)
    "accel_bias_PSD": 7.0,                 # ug/sqrt(Hz)
    "gyro_bias_PSD": 3.8e-5,               # deg/s^2/sqrt(Hz)
    "imu_noise_factors": (1, 2, 4, 2),     # attitude, velocity, accel bias, gyro bias
    "init_bias_acc_unc": 0.2,              # m/s^2
    "init_bias_gyro_unc": 0.2,             # deg/s
    "imu_offset": (0.0, 0.0, -0.65),       # m, forward, right, down from the system origin
    "gnss_offset": (0.0, -0.05, -0.65),    # m, forward, right, down from the system origin
    "imu_misalign": (180.0 + 0.0, 0.0 - 6.79, 180.0 + 5.35),  # deg roll, pitch, yaw (Groves CTM)
    "imu_t_off": -0.125,                   # s added to the tag-file-aligned IMU stamps
}


def upstream_noise(preset: str = "upstream") -> tuple[ImuNoise, str]:
    """IMU noise of the drive from upstream's ``drive_config.py``, as fgnav ``ImuNoise``.

    Parameters
    ----------
    preset : {"upstream", "datasheet"}
        ``"datasheet"``: the figures read literally as noise densities (gyro 0.0038 deg/s/sqrt(Hz),
        accelerometer 70 ug/sqrt(Hz), bias random walks 3.8e-5 deg/s^2/sqrt(Hz) and 7 ug/sqrt(Hz)).
        ``"upstream"``: the densities upstream's Kalman filter actually applies: its process
        noise is ``(PSD * sqrt(imu_sample_rate) * noise_factor)^2 * dt``, i.e. each density times
        ``sqrt(100) = 10`` and times the noise factor (1, 2, 4, 2).  These match the noise
        measured in the car (see the converter's report); the datasheet figures are 10-100
        times below it.

    Returns
    -------
    noise : ImuNoise
        Random-walk bias model; turn-on bias sigmas from upstream's initial uncertainties
        (0.2 m/s^2, 0.2 deg/s).
    text : str
        How the figures were derived (for the README).
    """
    c = UPSTREAM_DRIVE_CONFIG
    if preset == "upstream":
        k = np.sqrt(c["imu_sample_rate"])
        fa, fv, fab, fgb = c["imu_noise_factors"]
    elif preset == "datasheet":
        k, fa, fv, fab, fgb = 1.0, 1, 1, 1, 1
    else:
        raise ValueError(f"imu_noise must be 'upstream' or 'datasheet', got {preset!r}")
    arw = c["gyro_noise_PSD"] * k * fa * 60.0                      # deg/s/sqrt(Hz) -> deg/sqrt(h)
    vrw = c["accel_noise_PSD"] * 1e-6 * G0_MPS2 * k * fv * 60.0    # m/s^2/sqrt(Hz) -> m/s/sqrt(h)
    abrw = c["accel_bias_PSD"] * 1e-6 * G0_MPS2 * k * fab * 60.0   # m/s^2/sqrt(s) -> m/s^2/sqrt(h)
    gbrw = c["gyro_bias_PSD"] * 3600.0 * k * fgb * 60.0            # deg/s/sqrt(s) -> deg/h/sqrt(h)
    noise = ImuNoise(
        gyro_arw_deg_per_sqrt_h=round(arw, 6),
        accel_vrw_mps_per_sqrt_h=round(vrw, 6),
        gyro_bias_initial_sigma_deg_per_h=c["init_bias_gyro_unc"] * 3600.0,
        accel_bias_initial_sigma_mps2=c["init_bias_acc_unc"],
        gyro_bias_rw_deg_per_h_per_sqrt_h=round(gbrw, 6),
        accel_bias_rw_mps2_per_sqrt_h=round(abrw, 8),
    )
    how = (
        f"IMU noise preset '{preset}' from upstream drive_config.py: gyro_noise_PSD 0.0038 deg/s/sqrt(Hz), "
        "accel_noise_PSD 70 ug/sqrt(Hz), gyro_bias_PSD 3.8e-5 deg/s^2/sqrt(Hz), accel_bias_PSD 7 ug/sqrt(Hz), "
        "init bias uncertainty 0.2 m/s^2 and 0.2 deg/s"
        + (", each density multiplied by sqrt(imu_sample_rate)=10 and by imu_noise_factors (1, 2, 4, 2) as "
           "upstream's filter applies them" if preset == "upstream" else ", read literally as densities")
        + f" -> ARW {arw:.4g} deg/sqrt(h), VRW {vrw:.4g} m/s/sqrt(h), gyro bias RW {gbrw:.4g} deg/h/sqrt(h), "
          f"accel bias RW {abrw:.4g} m/s^2/sqrt(h), turn-on 720 deg/h and 0.2 m/s^2"
    )
    return noise, how


def upstream_R_bs() -> np.ndarray:
    """Upstream's IMU-to-body rotation (``imu_misalign``) as fgnav's ``R_bs`` (rows = FLU axes).

    Upstream applies ``f_b = Euler_to_CTM(imu_misalign) @ f_imu`` with its body frame FRD and
    Groves' ``Euler_to_CTM``; this is that matrix followed by FRD -> FLU.
    """
    r, p, y = np.radians(UPSTREAM_DRIVE_CONFIG["imu_misalign"])
    sr, cr, sp, cp, sy, cy = np.sin(r), np.cos(r), np.sin(p), np.cos(p), np.sin(y), np.cos(y)
    C = np.array([
        [cp * cy, cp * sy, -sp],
        [-cr * sy + sr * sp * cy, cr * cy + sr * sp * sy, sr * cp],
        [sr * sy + cr * sp * cy, -sr * cy + cr * sp * sy, cr * cp],
    ])
    return np.diag([1.0, -1.0, -1.0]) @ C


def _orthonormal(R) -> np.ndarray:
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=float))
    return U @ Vt


def _matrix_for_yaml(R) -> list[list[float]]:
    R = _orthonormal(R)
    return [[float(f"{x:.12f}") for x in row] for row in R]


def convert_rtklib_drive(
    src_dir,
    out_dir,
    *,
    pos_file: str = "gnss_1934_sf.pos",
    imu_file: str = "imu_1934.csv",
    name: str = "rtklibexplorer-drive-0708",
    mount: str = "estimated",
    imu_noise: str = "upstream",
    time_offset_s: float | None = None,
    offset_search_s: float = 30.0,
    regularize_imu_time: bool = True,
    min_sigma_m: float = 0.005,
    min_sigma_v_mps: float = 0.005,
    min_speed_mps: float = 2.0,
    truth_at_imu: bool = True,
    gnss_velocity: bool = False,
) -> ConversionReport:
    """Convert rtklibexplorer's ``drive_0708`` (RTKLIB .pos + raw IMU log) into an fgnav dataset.

    Time base of the dataset: **GPS seconds of week** (``t_s`` = GPST seconds since the start of
    the GPS week of the first GNSS epoch; it would continue past 604800 across a rollover).

    Parameters
    ----------
    src_dir : path-like
        Folder with ``pos_file`` and ``imu_file``.
    out_dir : path-like
        Dataset folder to write (created).
    pos_file, imu_file : str
        File names inside ``src_dir``.
    name : str
        Dataset name.
    mount : {"estimated", "upstream", "nominal"}
        ``imu.axes``: the IMU-to-body rotation estimated from the drive (Wahba fit of the IMU
        specific force to the one implied by the GNSS track, car frame along the velocity), the
        upstream ``imu_misalign``, or the nominal axis letters found from gravity/turn/acceleration.
    imu_noise : {"upstream", "datasheet"}
        See :func:`upstream_noise`.
    time_offset_s : float, optional
        Impose the IMU clock offset (``t_s = t_imu + offset``) instead of estimating it.
    offset_search_s : float
        Half width of the coarse offset search around "both logs started together" [s].
    regularize_imu_time : bool
        Replace the jittery millisecond tags by the least-squares regular grid through them
        (only when no sample is missing).
    min_sigma_m, min_sigma_v_mps : float
        Floors for the position and velocity sigmas of ``gnss.csv`` [m], [m/s].
    min_speed_mps : float
        Below this horizontal speed the GNSS course is not used [m/s].
    gnss_velocity : bool
        Also write RTKLIB's velocities into ``gnss.csv`` and ``truth.csv``.  Off by default: in this
        solution they are the backward difference of consecutive positions (measured and reported),
        i.e. not an independent measurement and valid half an epoch earlier than their stamp.
    truth_at_imu : bool
        Move the truth (the RTK-fixed antenna positions) to the IMU with the lever arm and the
        heading/pitch of the velocity (roll taken as zero); otherwise keep it at the antenna.

    Returns
    -------
    ConversionReport
        Also written into the dataset's ``README.md``.
    """
    src = Path(src_dir)
    out = Path(out_dir)
    rep = ConversionReport(
        name=name, source=str(src), out_dir=str(out),
        time_base="GPS time, seconds of the GPS week of the first epoch (GPST, no leap seconds)",
    )
    rep.sources += [
        "github.com/rtklibexplorer/GNSS_IMU src/drive_config.py (IMU noise, initial bias uncertainty, imu_offset, "
        "gnss_offset, imu_misalign, imu_t_off)",
        "github.com/rtklibexplorer/GNSS_IMU src/convert_imu_file.py (IMU log columns: accel in g, gyro converted "
        "with deg2rad, time tag in ms since IMU power-up aligned with a .tag file)",
        "github.com/rtklibexplorer/GNSS_IMU src/imu_files.py, src/imu_math.py (RTKLIB columns, NEU velocity, "
        "lever-arm use, process-noise scaling)",
    ]

    # ---- GNSS ------------------------------------------------------------------------------------
    pos = read_rtklib_pos(src / pos_file)
    rep.warnings += pos.attrs["warnings"]
    if pos.attrs["time_system"] != "GPST":
        rep.findings.append(f"{pos_file}: time system {pos.attrs['time_system']} converted to GPST with the leap seconds")
    for col in ("ve_mps", "vn_mps", "vu_mps", "sdvn_mps", "sdve_mps", "sdvu_mps"):
        if col not in pos:
            raise DataError(src / pos_file, f"column {col} missing: the drive's solution must carry velocities")
    tg = pos["t_gps_s"].to_numpy()
    lat, lon, h = (pos[c].to_numpy() for c in ("lat_deg", "lon_deg", "h_m"))
    vel = np.column_stack([pos["ve_mps"], pos["vn_mps"], pos["vu_mps"]])
    gstats = sampling_stats(tg)
    gnss_rate = float(np.round(1.0 / gstats.median_dt_s, 3))
    rep.figures["gnss sampling"] = gstats.describe()
    rep.findings.append(
        f"{pos_file}: RTKLIB lat/lon/height solution, GPST calendar stamps, GPS week {int(pos['week'].iloc[0])}; "
        f"columns read by name from the header (north before east: sdn sde, vn ve); "
        f"{len(pos)} epochs at {gnss_rate:g} Hz, Q counts "
        f"{ {int(k): int(v) for k, v in pos['Q'].value_counts().sort_index().items()} }"
    )
    if pos.attrs["height"] == "geodetic":
        rep.warnings.append(f"{pos_file}: the header says heights are geodetic (above the geoid), not ellipsoidal")
    elif pos.attrs["height"] == "unknown":
        rep.assumptions.append(f"{pos_file} does not state the height type; RTKLIB's default (ellipsoidal) assumed")

    sig_e, n_e = floor_sigmas(pos["sde_m"], min_sigma_m)
    sig_n, n_n = floor_sigmas(pos["sdn_m"], min_sigma_m)
    sig_u, n_u = floor_sigmas(pos["sdu_m"], min_sigma_m)
    sig_v, n_v = floor_sigmas(np.maximum(pos["sdve_mps"], pos["sdvn_mps"]), min_sigma_v_mps)
    sig_vu, n_vu = floor_sigmas(pos["sdvu_mps"], min_sigma_v_mps)
    rep.counts["gnss_position_sigmas_floored"] = n_e + n_n + n_u
    rep.counts["gnss_velocity_sigmas_floored"] = n_v + n_vu
    rep.assumptions.append(
        f"position sigmas below {min_sigma_m} m and velocity sigmas below {min_sigma_v_mps} m/s are raised to "
        f"those floors ({n_e + n_n + n_u} position and {n_v + n_vu} velocity values raised); sigma_v_mps is the "
        "larger of sdve and sdvn; RTKLIB's covariances (sdne, sdeu, sdun, sdvne, ...) are not carried"
    )
    rep.figures["gnss position sigma median e/n/u [m]"] = [float(np.median(s)) for s in (sig_e, sig_n, sig_u)]
    rep.figures["gnss velocity sigma median h/u [m/s]"] = [float(np.median(sig_v)), float(np.median(sig_vu))]
    rms_back, rms_central = _velocity_vs_position_differences(tg, lat, lon, h, vel)
    rep.figures["gnss velocity - position differences, rms horizontal [m/s]: backward, central"] = [rms_back, rms_central]
    rep.findings.append(
        f"{pos_file}: the velocity columns equal the backward difference of consecutive positions "
        f"(rms {rms_back:.3f} m/s horizontal; against the central difference, which is valid at the epoch, "
        f"{rms_central:.3f} m/s): they are RTKLIB's position-derived velocity, valid half an epoch "
        f"({0.5 / gnss_rate:.3f} s) before their stamp and not independent of the positions; "
        + ("written anyway (gnss_velocity=True)" if gnss_velocity else "left out of gnss.csv and truth.csv")
    )
    gnss = GnssStream(
        tg, lat, lon, h, np.column_stack([sig_e, sig_n, sig_u]), vel if gnss_velocity else None,
        np.column_stack([sig_v, sig_v, sig_vu]) if gnss_velocity else None, pos["Q"].to_numpy(), pos["ns"].to_numpy(),
    )

    # ---- IMU: read, clock, units ----------------------------------------------------------------
    raw, w = read_rtklibexplorer_imu(src / imu_file)
    rep.warnings += w
    t_tag = raw["t_ms"].to_numpy() * 1e-3
    istats = sampling_stats(t_tag)
    rep.figures["imu time tag sampling"] = istats.describe()
    imu_rate = float(UPSTREAM_DRIVE_CONFIG["imu_sample_rate"])
    if abs(istats.mean_rate_hz / imu_rate - 1) > 0.01:
        rep.warnings.append(f"mean IMU rate {istats.mean_rate_hz:.3f} Hz differs from upstream's nominal {imu_rate:g} Hz")
    if regularize_imu_time and istats.n_gaps == 0:
        t_imu, period, maxres = fit_regular_grid(t_tag)
        rep.findings.append(
            f"{imu_file}: the millisecond tags jitter by up to {maxres * 1e3:.2f} ms (std "
            f"{np.std(t_tag - t_imu) * 1e3:.2f} ms) about a regular {period * 1e3:.6f} ms grid with no missing "
            f"sample; the stamps are that least-squares grid ({1 / period:.4f} Hz on the logger clock)"
        )
        rep.figures["imu tag residual to regular grid max [ms]"] = maxres * 1e3
    else:
        t_imu = t_tag
        if istats.n_gaps:
            rep.warnings.append(f"{imu_file}: {istats.n_gaps} gap(s) in the time tags; tags kept as they are")
    vals = raw[["ax", "ay", "az", "gx", "gy", "gz"]].to_numpy()
    n_rep = int(np.sum(np.all(np.diff(vals, axis=0) == 0, axis=1)))
    rep.counts["imu_repeated_samples"] = n_rep
    if n_rep:
        rep.findings.append(
            f"{imu_file}: {n_rep} samples ({100 * n_rep / len(vals):.1f} %) repeat the previous one exactly in all "
            "six channels (the logger read the sensor before it updated); kept"
        )
    acc_raw = vals[:, :3]
    gyr_raw = vals[:, 3:]
    fmed = float(np.median(np.linalg.norm(acc_raw, axis=1)))
    if not 0.8 < fmed < 1.25:
        raise DataError(src / imu_file, f"median specific force {fmed:.3g}: expected about 1 (g)")
    accel = acc_raw * G0_MPS2
    rep.findings.append(
        f"accelerometer unit g (median |f| = {fmed:.4f}); converted with g0 = {G0_MPS2} m/s^2"
    )

    # ---- time offset: coarse search with the up-axis gyro ---------------------------------------
    h_w = 0.5 * (2 * gstats.median_dt_s)  # the central difference spans +-1 epoch
    wu = course_rate_up_radps(tg, vel, min_speed_mps)
    f_at = along_track_specific_force_mps2(tg, vel, lat, h, min_speed_mps)
    iu = int(np.argmax(np.abs(accel.mean(axis=0))))
    su = np.sign(accel.mean(axis=0)[iu])
    d0 = float(tg[0] - t_imu[0])
    if time_offset_s is None:
        coarse = estimate_time_offset(
            tg, wu, t_imu, centered_mean(t_imu, su * gyr_raw[:, iu], h_w), (d0 - offset_search_s, d0 + offset_search_s),
            signed=False,
        )
        off0 = coarse.offset_s
        rep.figures["coarse offset search"] = (
            f"|corr| peak {abs(coarse.correlation):.4f} at {coarse.offset_s - d0:+.3f} s from 'logs started together'; "
            f"next best outside +-2 s: {_second_peak(coarse):.3f}"
        )
    else:
        off0 = float(time_offset_s)
    # gyro unit from the slope against the course rate
    gi = np.interp(tg - off0, t_imu, centered_mean(t_imu, su * gyr_raw[:, iu], h_w), left=np.nan, right=np.nan)
    slope, _, r = linear_fit(wu, gi)
    slope = abs(slope)  # the sign is checked with the axes below
    if abs(slope / np.degrees(1.0) - 1) < 0.2:
        gyro = np.radians(gyr_raw)
        unit = "deg/s"
    elif abs(slope - 1) < 0.2:
        gyro = gyr_raw.copy()
        unit = "rad/s"
    else:
        raise DataError(src / imu_file, f"gyro unit not recognised: {slope:.3g} units per rad/s of course rate (r={r:.3f})")
    rep.findings.append(
        f"gyro unit {unit}: the up-axis gyro reads {slope:.2f} units per rad/s of GNSS course rate "
        f"(57.30 for deg/s; correlation {r:.4f}); peak |rate| {np.degrees(np.abs(gyro).max(axis=0)).round(1).tolist()} deg/s"
    )

    # ---- axes: gravity, turn, acceleration --------------------------------------------------------
    letters, ev = identify_axes(t_imu, gyro, accel, tg, wu, f_at, off0, h_w)
    R_nom = axes_to_R_bs(letters)
    rep.findings.append(
        f"IMU axes (sensor x, y, z as body directions): {letters}: mean specific force "
        f"{np.round(ev['mean_specific_force_mps2'], 3).tolist()} m/s^2 puts up on {ev['up_axis']}; that axis' gyro "
        f"follows the GNSS course rate (correlation {ev['yaw_correlation']:.4f}, right-handed); the along-track "
        f"specific force (d|v|/dt + g vu/|v|) correlates with the horizontal axes {_fmt_dict(ev['forward_correlations'])}, "
        f"so forward is {ev['forward_axis']}"
        + ("; upstream's imu_misalign (roll 180, yaw 180 plus a few degrees) is the same frame"
           if rotation_angle_deg(upstream_R_bs() @ R_nom.T) < 20 else "; upstream's imu_misalign is NOT this frame")
    )

    # ---- mounting: Wahba fit of the specific force ----------------------------------------------
    f_b = body_specific_force_from_track(tg, vel, lat, h, min_speed_mps=max(min_speed_mps, 3.0))
    f_s = np.column_stack([
        np.interp(tg - off0, t_imu, centered_mean(t_imu, accel[:, j], h_w), left=np.nan, right=np.nan) for j in range(3)
    ])
    R_est = wahba(f_b, f_s)
    ok = np.isfinite(f_b).all(axis=1) & np.isfinite(f_s).all(axis=1)
    res_est = float(np.sqrt(np.mean(np.sum((f_b[ok] - f_s[ok] @ R_est.T) ** 2, axis=1))))
    res_nom = float(np.sqrt(np.mean(np.sum((f_b[ok] - f_s[ok] @ R_nom.T) ** 2, axis=1))))
    R_up = upstream_R_bs()
    res_up = float(np.sqrt(np.mean(np.sum((f_b[ok] - f_s[ok] @ R_up.T) ** 2, axis=1))))
    m_est = mount_angles_deg(R_est @ R_nom.T)
    m_up = mount_angles_deg(R_up @ R_nom.T)
    rep.figures["mount estimated (roll, pitch, yaw) vs nominal axes [deg]"] = [round(x, 3) for x in m_est]
    rep.figures["mount upstream imu_misalign (roll, pitch, yaw) vs nominal axes [deg]"] = [round(x, 3) for x in m_up]
    rep.findings.append(
        f"mounting: the IMU sits rotated from the nominal {letters} axes by roll {m_est[0]:.2f}, pitch {m_est[1]:.2f}, "
        f"yaw {m_est[2]:.2f} deg (x up / x left positive) -- Wahba fit over {int(ok.sum())} epochs of the IMU specific "
        f"force to the one implied by the GNSS track in a car frame along the velocity (rms residual "
        f"{res_est:.3f} m/s^2; nominal axes {res_nom:.3f}); upstream's imu_misalign gives roll {m_up[0]:.2f}, pitch "
        f"{m_up[1]:.2f}, yaw {m_up[2]:.2f} deg (residual {res_up:.3f}), {rotation_angle_deg(R_est @ R_up.T):.2f} deg "
        "from the estimate"
    )
    if rotation_angle_deg(R_est @ R_nom.T) > 20:
        rep.warnings.append("the estimated mounting is more than 20 deg from the nominal axes; check the data")
    if mount == "estimated":
        R_bs = R_est
        axes_yaml = _matrix_for_yaml(R_est)
    elif mount == "upstream":
        R_bs = R_up
        axes_yaml = _matrix_for_yaml(R_up)
    elif mount == "nominal":
        R_bs = R_nom
        axes_yaml = letters
    else:
        raise ValueError(f"mount must be 'estimated', 'upstream' or 'nominal', got {mount!r}")
    rep.imu_axes = axes_yaml
    rep.assumptions.append(
        "the car body frame (FLU) is defined by the travel direction: no sideslip, and zero mean roll over the "
        "drive (the roll mounting is that of the IMU against the road surface); road grade from vu/|v|; the "
        "accelerometer bias (not separable here) enters the fitted mounting at ~0.1 deg per 0.02 m/s^2"
    )

    # ---- fine time offset: body yaw rate and body forward specific force -------------------------
    gyro_b = gyro @ R_bs.T
    accel_b = accel @ R_bs.T
    yaw_sig = centered_mean(t_imu, gyro_b[:, 2], h_w)
    fwd_sig = centered_mean(t_imu, accel_b[:, 0], h_w)
    if time_offset_s is None:
        win = (off0 - 0.5, off0 + 0.5)
        e_g = estimate_time_offset(tg, wu, t_imu, yaw_sig, win)
        e_a = estimate_time_offset(tg, f_at, t_imu, fwd_sig, win)
        offset = e_g.offset_s
        rep.time_offsets_s["gyro yaw rate vs GNSS course rate (used)"] = e_g.offset_s
        rep.time_offsets_s["forward accelerometer vs GNSS d|v|/dt + g*grade"] = e_a.offset_s
        rep.figures["offset correlation peaks (gyro, accel)"] = [round(e_g.correlation, 5), round(e_a.correlation, 5)]
        rep.figures["offset estimates differ by [ms]"] = round((e_a.offset_s - e_g.offset_s) * 1e3, 2)
        # clock drift and precision: the offset in six consecutive parts of the drive
        edges = np.linspace(tg[0], tg[-1], 7)
        parts = []
        for lo_, hi_ in zip(edges[:-1], edges[1:], strict=False):
            sel = (tg >= lo_) & (tg < hi_)
            try:
                eg = estimate_time_offset(tg, np.where(sel, wu, np.nan), t_imu, yaw_sig, win)
                ea = estimate_time_offset(tg, np.where(sel, f_at, np.nan), t_imu, fwd_sig, win)
            except ValueError:
                continue
            parts.append((0.5 * (lo_ + hi_), eg.offset_s, ea.offset_s))
        parts = np.array(parts)
        drift_txt = ""
        if len(parts) >= 3:
            tc = parts[:, 0] - parts[:, 0].mean()
            fits = []
            for col in (1, 2):
                coef, cov = np.polyfit(tc, parts[:, col], 1, cov=True)
                dev = parts[:, col] - np.median(parts[:, col])
                fits.append((coef[0] * 1e6, np.sqrt(cov[0, 0]) * 1e6, float(1.4826 * np.median(np.abs(dev)) * 1e3)))
            rep.figures["offset in sixths of the drive, gyro [ms from the used offset]"] = \
                ((parts[:, 1] - offset) * 1e3).round(1).tolist()
            rep.figures["offset in sixths of the drive, accel [ms from the used offset]"] = \
                ((parts[:, 2] - offset) * 1e3).round(1).tolist()
            rep.figures["IMU clock drift fitted to the sixths, gyro / accel [ppm, +- 1 sigma]"] = [
                f"{fits[0][0]:+.0f} +- {fits[0][1]:.0f}", f"{fits[1][0]:+.0f} +- {fits[1][1]:.0f}"]
            drift_txt = (
                f"; in sixths of the drive the offset scatters by {fits[0][2]:.0f} ms (gyro) and {fits[1][2]:.0f} ms "
                f"(accel; robust sigma) without a trend (drift {fits[0][0]:+.0f} +- {fits[0][1]:.0f} and "
                f"{fits[1][0]:+.0f} +- {fits[1][1]:.0f} ppm), so no clock drift is applied and the whole-drive gyro "
                f"offset is good to about {fits[0][2] / np.sqrt(len(parts)):.0f} ms"
            )
        rep.findings.append(
            f"IMU clock offset t_s = t_imu + {offset:.4f} s (t_imu = tag/1000 on the regular grid): the body yaw rate "
            f"matches the GNSS course rate best there (correlation {e_g.correlation:.4f}; coarse search on a 10 ms "
            f"grid, then a least-squares parabola through the correlation peak); the forward accelerometer against "
            f"d|v|/dt + g*vu/|v| gives {e_a.offset_s:.4f} s ({(e_a.offset_s - offset) * 1e3:+.1f} ms, correlation "
            f"{e_a.correlation:.4f}){drift_txt}; the IMU log starts {t_imu[0] + offset - tg[0]:.3f} s after the "
            "first GNSS epoch"
        )
        if abs(e_a.offset_s - offset) > 0.03:
            rep.warnings.append(f"gyro and accelerometer time offsets differ by {(e_a.offset_s - offset) * 1e3:.0f} ms")
    else:
        offset = float(time_offset_s)
        rep.time_offsets_s["imposed"] = offset
    t_s = t_imu + offset
    rep.findings.append(
        "imu.csv holds t_s with 10 significant digits (fgnav.io.dataset.write_dataset), i.e. 0.1 ms at "
        "seconds-of-week magnitudes: a rounding of the stamps that telescopes out of the integrated increments"
    )

    # yaw-rate scale after alignment
    yi = np.interp(tg, t_s, yaw_sig, left=np.nan, right=np.nan)
    s_y, _, r_y = linear_fit(wu, yi)
    rep.figures["body yaw rate / GNSS course rate (slope, corr)"] = [round(s_y, 4), round(r_y, 4)]

    # ---- noise at rest ----------------------------------------------------------------------------
    speed_i = np.interp(t_s, tg, np.linalg.norm(vel, axis=1))
    a0, a1 = longest_true_run(speed_i < 0.05)
    if a1 - a0 > 10 * imu_rate:
        gstd = allan_deviation(np.degrees(gyro[a0:a1]), imu_rate, 1.0)
        astd = allan_deviation(accel[a0:a1] / G0_MPS2 * 1e6, imu_rate, 1.0)
        f_rest = accel_b[a0:a1].mean(axis=0)
        g_loc = float(normal_gravity(lat[0], h[0]))
        rep.figures["at rest span [s]"] = round((a1 - a0) / imu_rate, 1)
        rep.figures["at rest gyro Allan dev at 1 s, sensor x,y,z [deg/s/sqrt(Hz)]"] = [round(x, 4) for x in gstd]
        rep.figures["at rest accel Allan dev at 1 s, sensor x,y,z [ug/sqrt(Hz)]"] = [round(x, 0) for x in astd]
        rep.figures["at rest gyro std, sensor x,y,z [deg/s]"] = np.degrees(gyro[a0:a1].std(axis=0)).round(3).tolist()
        rep.figures["at rest gyro mean (bias + earth rate), sensor x,y,z [deg/s]"] = \
            np.degrees(gyro[a0:a1].mean(axis=0)).round(4).tolist()
        rep.figures["at rest |f| vs normal gravity [m/s^2]"] = [round(float(np.linalg.norm(f_rest)), 4), round(g_loc, 4)]
        from scipy.signal import welch

        fq, pw = welch(gyro[a0:a1] - gyro[a0:a1].mean(axis=0), fs=imu_rate, nperseg=min(1024, a1 - a0), axis=0)
        ipk = np.unravel_index(int(np.argmax(pw[1:])) + pw.shape[1], pw.shape)  # skip the DC bin
        f_peak = float(fq[ipk[0]])
        rep.figures["at rest strongest gyro spectral line [Hz]"] = round(f_peak, 2)
        rep.findings.append(
            f"at rest ({(a1 - a0) / imu_rate:.0f} s) the gyro carries a vibration line at {f_peak:.1f} Hz (engine "
            f"running), std {np.degrees(gyro[a0:a1].std(axis=0)).round(3).tolist()} deg/s; Allan deviation at 1 s: gyro {np.round(gstd, 4).tolist()} deg/s/sqrt(Hz), accelerometer "
            f"{np.round(astd, 0).tolist()} ug/sqrt(Hz) (datasheet-type upstream figures 0.0038 and 70); |f| = "
            f"{np.linalg.norm(f_rest):.3f} m/s^2 against normal gravity {g_loc:.3f}: the accelerometer reads "
            f"{(np.linalg.norm(f_rest) / g_loc - 1) * 100:+.1f} % (bias/scale for the estimator)"
        )

    noise, how = upstream_noise(imu_noise)
    rep.findings.append(how)
    lever_frd = np.subtract(UPSTREAM_DRIVE_CONFIG["gnss_offset"], UPSTREAM_DRIVE_CONFIG["imu_offset"])
    lever = (float(lever_frd[0]) + 0.0, float(-lever_frd[1]) + 0.0, float(-lever_frd[2]) + 0.0)
    rep.assumptions.append(
        f"GNSS lever arm {list(lever)} m (FLU) = upstream gnss_offset - imu_offset read as positions of each device "
        "from the system origin (forward, right, down): the antenna 5 cm left of the IMU at the same height; "
        "upstream's code subtracts the other way round (antenna 5 cm right), a 10 cm difference in the "
        "across-track position at most"
    )

    # ---- truth: the RTK-fixed epochs ----------------------------------------------------------------
    fix = pos["Q"].to_numpy() == 1
    lat_t, lon_t, h_t = lat[fix], lon[fix], h[fix]
    if truth_at_imu:
        R_nb = R_nb_from_velocity(vel)
        moving = np.hypot(vel[:, 0], vel[:, 1]) > 1.0
        idx = np.where(moving, np.arange(len(tg)), -1)
        idx = np.maximum.accumulate(idx)
        first = int(np.argmax(moving)) if moving.any() else 0
        idx[idx < 0] = first
        R_nb = R_nb[idx]
        frame = LocalFrame(float(lat[0]), float(lon[0]), float(h[0]))
        p_w = frame.geodetic_to_w(lat, lon, h)
        R_wn = frame.R_wn(lat, lon)
        p_imu = p_w - np.einsum("nij,njk,k->ni", R_wn, R_nb, np.asarray(lever))
        lat_t, lon_t, h_t = (x[fix] for x in frame.w_to_geodetic(p_imu))
        rep.assumptions.append(
            "truth = RTK-fixed epochs (Q=1) moved from the antenna to the IMU by the lever arm with the heading and "
            "pitch of the GNSS velocity (held over standstills; roll zero); truth velocity = the antenna's (the "
            "omega x lever term, < 3 cm/s, is neglected); no attitude"
        )
    truth = Truth(tg[fix], lat_t, lon_t, h_t, vel[fix] if gnss_velocity else None, None)
    rep.counts.update(imu=len(t_s), gnss=len(tg), truth=int(fix.sum()))
    rep.rates_hz.update(imu=imu_rate, gnss=gnss_rate)

    cfg = DatasetConfig(
        name=name,
        description="rtklibexplorer GNSS_IMU drive_0708: roof-mounted u-blox RTK receiver and MEMS IMU on a car "
                    "(residential hill streets, then a flat parking lot with tight turns)",
        imu=ImuConfig(rate_hz=imu_rate, axes=axes_yaml, noise=noise),
        gnss=GnssConfig(lever_arm_b_m=lever, rate_hz=gnss_rate),
        truth=TruthConfig(description="the RTK-fixed (Q=1) epochs of the GNSS solution itself; not independent of gnss.csv"),
    )
    intro = (
        "Real car drive from rtklibexplorer's GNSS_IMU project (folder data/drive_0708, BSD-3 licence). "
        "gnss.csv is RTKLIB's RTK solution (every epoch); truth.csv is **the RTK-fixed solution itself** "
        "(Q=1 epochs, position, no attitude) -- a reference for the estimator's smoothing and "
        "dead-reckoning through simulated outages, not independent truth."
    )
    return write_converted(out, cfg, imu_frame(t_s, gyro, accel), gnss, truth, rep, intro)


def _velocity_vs_position_differences(t, lat, lon, h, vel) -> tuple[float, float]:
    """Horizontal rms of the reported velocity minus backward and central position differences [m/s]."""
    frame = LocalFrame(float(lat[0]), float(lon[0]), float(h[0]))
    p = frame.geodetic_to_w(lat, lon, h)
    vb = np.diff(p, axis=0) / np.diff(t)[:, None]
    vc = (p[2:] - p[:-2]) / (t[2:] - t[:-2])[:, None]
    rb = float(np.sqrt(np.mean(np.sum((vb - vel[1:])[:, :2] ** 2, axis=1))))
    rc = float(np.sqrt(np.mean(np.sum((vc - vel[1:-1])[:, :2] ** 2, axis=1))))
    return rb, rc


def _second_peak(e) -> float:
    c = np.abs(e.correlations)
    k = int(np.nanargmax(c))
    far = np.abs(e.offsets_s - e.offsets_s[k]) > 2.0
    return float(np.nanmax(c[far])) if far.any() else float("nan")


def _fmt_dict(d) -> str:
    return "{" + ", ".join(f"{k}: {v:+.3f}" for k, v in d.items()) + "}"
