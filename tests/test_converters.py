"""Real-data converters: parsers and estimators on synthetic data, both converters on the shared recordings."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers import COMMA_DIR, RTK_DIR, needs_comma, needs_rtk
from scipy.spatial.transform import Rotation

from fgnav.earth import LocalFrame, R_en, normal_gravity
from fgnav.errors import DataError
from fgnav.io.converters import (
    convert_comma2k19,
    convert_rtklib_drive,
    estimate_time_offset,
    floor_sigmas,
    gpst_to_week_tow,
    read_comma_can_speeds,
    read_rtklib_pos,
    read_rtklibexplorer_imu,
    utc_ms_to_gpst_week_tow,
)
from fgnav.io.converters.comma2k19 import infer_quaternion_convention, read_comma_imu
from fgnav.io.converters.kinematics import (
    central_difference,
    course_rate_up_radps,
    identify_axes,
    mount_angles_deg,
    mount_matrix,
    rotation_angle_deg,
)
from fgnav.io.converters.timing import GPS_EPOCH, centered_mean, fit_regular_grid, linear_fit
from fgnav.io.dataset import read_dataset
from fgnav.transform import axes_to_R_bs, wrap_deg

G0 = 9.80665

POS_HEADER = (
    "% program   : RTKPOST ver.demo5\n"
    "% pos mode  : Kinematic\n"
    "%\n"
    "% (lat/lon/height=WGS84/ellipsoidal,Q=1:fix,2:float,3:sbas,4:dgps,5:single,6:ppp,ns=# of satellites)\n"
    "%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  "
    "sdne(m)  sdeu(m)  sdun(m) age(s)  ratio  vn(m/s)  ve(m/s)  vu(m/s)  sdvn  sdve  sdvu  sdvne  sdveu  sdvun\n"
)


def _pos_line(date, time, lat, lon, h, q, ns, sdn, sde, sdu, vn, ve, vu, sdvn, sdve, sdvu):
    return (f"{date} {time} {lat:.9f} {lon:.9f} {h:.4f} {q} {ns} {sdn:.4f} {sde:.4f} {sdu:.4f} 0.0 0.0 0.0 0.0 0.0 "
            f"{vn:.5f} {ve:.5f} {vu:.5f} {sdvn:.5f} {sdve:.5f} {sdvu:.5f} 0.0 0.0 0.0\n")


# --- time conversions -------------------------------------------------------------------------------

def test_gpst_calendar_to_week_and_seconds_of_week():
    week, tow = gpst_to_week_tow(
        ["1980/01/06", "2025/07/08", "2025/07/12", "2025/07/13"],
        ["00:00:00", "19:34:18.499", "23:59:59.999", "00:00:00.000"],
    )
    assert week.tolist() == [0, 2374, 2374, 2375]
    np.testing.assert_allclose(tow, [0.0, 2 * 86400 + 19 * 3600 + 34 * 60 + 18.499, 604799.999, 0.0], atol=1e-9)


def test_utc_milliseconds_to_gpst_applies_leap_seconds():
    # comma2k19: 2018-08-02 16:14:48.299 UTC is GPS week 2012, Thursday, +18 s
    week, tow = utc_ms_to_gpst_week_tow(1533226488299.0)
    assert int(week) == 2012
    assert float(tow) == pytest.approx(4 * 86400 + 16 * 3600 + 14 * 60 + 48.299 + 18.0, abs=1e-6)


# --- RTKLIB .pos parser -----------------------------------------------------------------------------

def test_read_rtklib_pos_header_and_north_east_order(tmp_path):
    p = tmp_path / "x.pos"
    p.write_text(POS_HEADER
                 + _pos_line("2025/07/08", "19:34:18.499", 40.1, -105.1, 1601.5, 1, 21, 0.011, 0.022, 0.033,
                             1.0, 2.0, 3.0, 0.04, 0.05, 0.06)
                 + _pos_line("2025/07/08", "19:34:18.749", 40.1, -105.1, 1601.5, 2, 20, 0.011, 0.022, 0.033,
                             1.5, 2.5, 3.5, 0.04, 0.05, 0.06))
    df = read_rtklib_pos(p)
    assert df.attrs["time_system"] == "GPST"
    assert df.attrs["height"] == "ellipsoidal"
    assert len(df) == 2
    row = df.iloc[0]
    assert (row.sdn_m, row.sde_m, row.sdu_m) == (0.011, 0.022, 0.033)
    assert (row.vn_mps, row.ve_mps, row.vu_mps) == (1.0, 2.0, 3.0)
    assert (row.sdvn_mps, row.sdve_mps) == (0.04, 0.05)
    assert df["Q"].tolist() == [1, 2] and df["ns"].dtype.kind == "i"
    assert df["week"].tolist() == [2374, 2374]
    np.testing.assert_allclose(df["tow_s"], [243258.499, 243258.749], atol=1e-9)


def test_read_rtklib_pos_columns_by_name_not_position(tmp_path):
    p = tmp_path / "x.pos"
    p.write_text("%  GPST  latitude(deg) longitude(deg) height(m) Q ns ve(m/s) vn(m/s) sde(m) sdn(m) sdu(m)\n"
                 "2374 243258.499 40.1 -105.1 1601.5 1 21 2.0 1.0 0.022 0.011 0.033\n"
                 "2374 243258.749 40.1 -105.1 1601.5 1 21 2.0 1.0 0.022 0.011 0.033\n")
    df = read_rtklib_pos(p)
    assert (df.ve_mps[0], df.vn_mps[0], df.sde_m[0], df.sdn_m[0]) == (2.0, 1.0, 0.022, 0.011)
    assert df.tow_s[0] == pytest.approx(243258.499)  # week / seconds-of-week time format


def test_read_rtklib_pos_truncated_last_line_and_bad_line(tmp_path):
    good = _pos_line("2025/07/08", "19:34:18.499", 40.1, -105.1, 1601.5, 1, 21, 0.01, 0.01, 0.01, 0, 0, 0, .05, .05, .05)
    p = tmp_path / "x.pos"
    p.write_text(POS_HEADER + good + good.replace("18.499", "18.749") + "2025/07/08 19:34:19.000 40.1 -105.1")
    df = read_rtklib_pos(p)
    assert len(df) == 2 and any("truncated" in w for w in df.attrs["warnings"])
    p.write_text(POS_HEADER + good + "2025/07/08 19:34:18.749 40.1 -105.1 x\n" + good.replace("18.499", "19.000"))
    with pytest.raises(DataError, match="line 7"):
        read_rtklib_pos(p)


def test_read_rtklib_pos_utc_stamps_are_shifted_to_gpst(tmp_path):
    p = tmp_path / "x.pos"
    p.write_text("%  UTC latitude(deg) longitude(deg) height(m) Q ns\n"
                 "2025/07/08 19:34:00.499 40.1 -105.1 1601.5 1 21\n2025/07/08 19:34:00.749 40.1 -105.1 1601.5 1 21\n")
    df = read_rtklib_pos(p)
    assert df.tow_s[0] == pytest.approx(243258.499)  # + 18 leap seconds


def test_floor_sigmas_counts_raised_values():
    s, n = floor_sigmas([0.0, 0.001, 0.005, 0.02, np.nan], 0.005)
    np.testing.assert_allclose(s, [0.005, 0.005, 0.005, 0.02, 0.005])
    assert n == 3


def test_read_rtklibexplorer_imu_skips_header_and_truncated_tail(tmp_path):
    p = tmp_path / "imu.csv"
    p.write_text("ax,ay,az,gx,gy,gz,t\n0.1,0.0,1.0,0.5,0.1,0.2,1000\n0.1,0.0,1.0,0.5,0.1,0.2,1010\n0.1,0.0")
    df, warnings = read_rtklibexplorer_imu(p)
    assert len(df) == 2 and df.t_ms.tolist() == [1000, 1010] and len(warnings) == 2


# --- time offset estimation -------------------------------------------------------------------------

def _smooth_random(t, rng, n=40, fmax=0.4):
    f = rng.uniform(0.02, fmax, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    amp = rng.normal(0, 1, n) / np.sqrt(n)
    return (amp[None, :] * np.sin(2 * np.pi * f[None, :] * t[:, None] + ph[None, :])).sum(axis=1)


def test_estimate_time_offset_recovers_known_offset():
    rng = np.random.default_rng(1)
    true_offset = 242999.9681  # t_ref = t_sig + offset, as for GPS seconds of week vs a logger clock
    t_sig = np.arange(0.0, 300.0, 0.01)
    t_ref = np.arange(true_offset + 5.0, true_offset + 295.0, 0.25)
    truth = lambda t: _smooth_random(t, np.random.default_rng(7))  # noqa: E731 - same signal on both clocks
    y_sig = truth(t_sig) + rng.normal(0, 0.02, len(t_sig))
    y_ref = truth(t_ref - true_offset) + rng.normal(0, 0.02, len(t_ref))
    y_ref[::7] = np.nan  # masked epochs are ignored
    e = estimate_time_offset(t_ref, y_ref, t_sig, y_sig, (true_offset - 20.0, true_offset + 20.0))
    assert e.offset_s == pytest.approx(true_offset, abs=2e-3)
    assert e.correlation > 0.98
    # an inverted signal is found with signed=False, with a negative correlation
    e2 = estimate_time_offset(t_ref, -y_ref, t_sig, y_sig, (true_offset - 20.0, true_offset + 20.0), signed=False)
    assert e2.offset_s == pytest.approx(true_offset, abs=2e-3) and e2.correlation < -0.98


def test_centered_mean_matches_central_difference_of_the_integral():
    t = np.arange(0.0, 20.0, 0.01)
    # the rate is cos(t); sample k is its mean over (t[k-1], t[k]]
    w_mean = (np.sin(t) - np.sin(t - 0.01)) / 0.01
    m = centered_mean(t, w_mean, 0.25)
    ref = (np.sin(t + 0.25) - np.sin(t - 0.25)) / 0.5
    np.testing.assert_allclose(m[100:-100], ref[100:-100], atol=1e-6)
    w_mean[500] = np.nan
    m = centered_mean(t, w_mean, 0.25)
    assert np.isnan(m[476:525]).all() and np.isfinite(m[[470, 530]]).all()


def test_fit_regular_grid_removes_tag_jitter():
    rng = np.random.default_rng(3)
    k = np.arange(5000)
    tags = np.round((12.3456 + 0.0100003 * k) * 1000 + rng.uniform(-1.4, 1.4, len(k))) / 1000
    t, period, maxres = fit_regular_grid(tags)
    assert period == pytest.approx(0.0100003, rel=1e-6)
    assert maxres < 2e-3
    np.testing.assert_allclose(t, 12.3456 + 0.0100003 * k, atol=1e-4)


# --- kinematics -----------------------------------------------------------------------------------

def test_mount_angles_roundtrip():
    R = mount_matrix(1.5, -6.8, 5.4)
    assert mount_angles_deg(R) == pytest.approx((1.5, -6.8, 5.4), abs=1e-9)
    assert (mount_matrix(0, 10, 0) @ [1, 0, 0])[2] > 0  # pitch: x up
    assert (mount_matrix(0, 0, 10) @ [1, 0, 0])[1] > 0  # yaw: x left


def _car(fs=100.0, duration=150.0, t0=0.0):
    """A level car drive: rest, accelerate, four turns, brake; returns fine-grid kinematics (FLU, ENU)."""
    t = np.arange(0.0, duration, 1.0 / fs) + t0
    tau = t - t0
    bump = lambda c, w: np.exp(-0.5 * ((tau - c) / w) ** 2)  # noqa: E731
    acc = 1.2 * bump(18, 3) + 0.6 * bump(70, 2) - 0.6 * bump(95, 2) - 1.0 * bump(135, 3)
    speed = np.cumsum(acc) / fs
    speed -= speed[0]
    yaw_rate = (0.25 * bump(40, 2) - 0.3 * bump(55, 2.5) + 0.35 * bump(80, 1.5) - 0.2 * bump(110, 3))
    yaw_rate *= np.clip(speed / 3.0, 0, 1)
    psi = np.radians(30.0) + np.cumsum(yaw_rate) / fs
    vel = np.column_stack([speed * np.cos(psi), speed * np.sin(psi), np.zeros_like(t)])
    pos = np.cumsum(vel, axis=0) / fs
    return t, acc, speed, yaw_rate, vel, pos


@pytest.mark.parametrize("letters", ["FRD", "BRU", "RFU"])
def test_identify_axes_finds_sensor_axes(letters):
    t, acc, speed, yaw_rate, vel, _ = _car()
    g = float(normal_gravity(40.0, 1600.0))
    f_b = np.column_stack([acc, speed * yaw_rate, np.full_like(t, g)])
    w_b = np.column_stack([np.zeros_like(t), np.zeros_like(t), yaw_rate])
    R = axes_to_R_bs(letters)
    tg = t[::25]
    wu = course_rate_up_radps(tg, vel[::25])
    from fgnav.io.converters.kinematics import along_track_specific_force_mps2

    fat = along_track_specific_force_mps2(tg, vel[::25], np.full(len(tg), 40.0), np.full(len(tg), 1600.0))
    found, ev = identify_axes(t, w_b @ R, f_b @ R, tg, wu, fat, 0.0, 0.25)
    assert found == letters
    assert ev["yaw_correlation"] > 0.95


def test_infer_quaternion_convention_both_orders():
    n = 50
    lat, lon = np.full(n, 37.7), np.full(n, -122.47)
    heading = np.linspace(10, 40, n)
    from fgnav.transform import euler_to_R_nb

    R_nb = euler_to_R_nb(np.zeros(n), np.full(n, -2.0), heading)  # FLU body
    R_nc = R_nb @ np.diag([1.0, -1.0, -1.0])  # camera FRD
    R_ec = R_en(lat, lon) @ R_nc
    vel = np.einsum("nij,j->ni", R_nb, [10.0, 0, 0])
    q_xyzw = Rotation.from_matrix(R_ec).as_quat()
    for order, q in (("xyzw", q_xyzw), ("wxyz", q_xyzw[:, [3, 0, 1, 2]])):
        found, R, letters, _ = infer_quaternion_convention(q, lat, lon, vel)
        assert found == order and letters == "FRD"
        np.testing.assert_allclose(R, R_ec, atol=1e-9)


# --- comma loaders on synthetic arrays ----------------------------------------------------------------

def _save(d: Path, stream: str, t, v):
    p = d / stream
    p.mkdir(parents=True, exist_ok=True)
    np.save(p / "t.npy", np.asarray(t, float))
    np.save(p / "value.npy", np.asarray(v, float))


def test_read_comma_can_speeds_and_imu(tmp_path):
    t = 100.0 + np.arange(10) * 0.01
    _save(tmp_path, "processed_log/CAN/speed", t, np.arange(10.0)[:, None])
    _save(tmp_path, "processed_log/CAN/wheel_speed", t + 0.002, np.tile([1.0, 2.0, 3.0, 4.0], (10, 1)))
    df = read_comma_can_speeds(tmp_path)
    assert list(df.columns) == ["t_s", "speed_mps", "wheel_fl_mps", "wheel_fr_mps", "wheel_rl_mps", "wheel_rr_mps"]
    assert df.speed_mps.tolist() == list(np.arange(10.0))
    assert np.isnan(df.wheel_fl_mps.iloc[0]) and df.wheel_rr_mps.iloc[5] == 4.0  # interpolated, NaN outside
    ti = 100.0 + np.arange(20) * 0.0096
    _save(tmp_path, "processed_log/IMU/accelerometer", ti, np.tile([0.0, 0.0, -9.8], (20, 1)))
    _save(tmp_path, "processed_log/IMU/gyro_uncalibrated", ti, np.tile([0.01, 0.02, 0.07], (20, 1)))
    _save(tmp_path, "processed_log/IMU/gyro", ti, np.tile([0.0, 0.0, 0.0], (20, 1)))
    _save(tmp_path, "processed_log/IMU/gyro_bias", ti, np.tile([0.01, 0.02, 0.07], (20, 1)))
    imu = read_comma_imu(tmp_path, "uncalibrated")
    assert imu["shared_time"] and imu["gyro_radps"][0, 2] == 0.07
    assert read_comma_imu(tmp_path, "calibrated")["gyro_radps"][0, 2] == 0.0


# --- rtklib converter end to end on a synthetic drive ------------------------------------------------

def _write_synthetic_drive(folder: Path, offset_s: float, R_bs: np.ndarray):
    """A .pos (4 Hz, calendar GPST) and a raw IMU log (100 Hz, g and deg/s, ms tags) of one level drive."""
    week, tow0 = 2374, 100000.0
    fine_fs = 1000.0
    t, acc, speed, yaw_rate, vel, pos = _car(fs=fine_fs, duration=160.0, t0=tow0)
    g = float(normal_gravity(40.0, 1600.0))
    f_b = np.column_stack([acc, speed * yaw_rate, np.full_like(t, g)])
    w_b = np.column_stack([np.zeros_like(t), np.zeros_like(t), yaw_rate])
    # IMU: the mean over each 10 ms interval, sensor axes, g and deg/s, starting 2 s after the GNSS
    k = np.arange(int(2.0 * fine_fs) + 10, len(t) - 10, 10)
    f_s = np.array([f_b[i - 9:i + 1].mean(axis=0) for i in k]) @ R_bs
    w_s = np.array([w_b[i - 9:i + 1].mean(axis=0) for i in k]) @ R_bs
    rng = np.random.default_rng(5)
    tags = np.round((t[k] - offset_s) * 1000.0 + rng.uniform(-1.0, 1.0, len(k)))
    rows = np.column_stack([f_s / G0 + rng.normal(0, 0.002, f_s.shape), np.degrees(w_s) + rng.normal(0, 0.05, w_s.shape), tags])
    with open(folder / "imu.csv", "w") as fh:
        for r in rows:
            fh.write(f"{r[0]:.4f},{r[1]:.4f},{r[2]:.4f},{r[3]:.3f},{r[4]:.3f},{r[5]:.3f},{int(r[6])}\n")
    # GNSS at 4 Hz
    frame = LocalFrame(40.0, -105.0, 1600.0)
    j = np.arange(0, len(t), 250)
    lat, lon, h = frame.w_to_geodetic(pos[j])
    stamps = GPS_EPOCH + np.timedelta64(week * 7, "D") + (np.round((t[j]) * 1000).astype(np.int64)).astype("timedelta64[ms]")
    lines = [POS_HEADER]
    for n, i in enumerate(j):
        s = str(stamps[n])
        date, time = s[:10].replace("-", "/"), s[11:23]
        sig = 0.0 if n in (100, 101) else 0.01  # two epochs with zero sigmas (floored)
        lines.append(_pos_line(date, time, lat[n], lon[n], h[n], 1 if n % 50 else 2, 18, sig, sig, 1.5 * sig,
                               vel[i, 1], vel[i, 0], vel[i, 2], 0.05, 0.05, 0.08))
    (folder / "drive.pos").write_text("".join(lines))


def test_convert_rtklib_drive_synthetic(tmp_path):
    offset = 99996.4321  # GPST seconds of week = tag / 1000 + offset
    R_true = mount_matrix(0.5, -6.0, 4.0) @ axes_to_R_bs("BRU")
    src = tmp_path / "src"
    src.mkdir()
    _write_synthetic_drive(src, offset, R_true)
    rep = convert_rtklib_drive(src, tmp_path / "ds", pos_file="drive.pos", imu_file="imu.csv", name="synthetic")
    used = rep.time_offsets_s["gyro yaw rate vs GNSS course rate (used)"]
    assert used == pytest.approx(offset, abs=3e-3)
    assert rep.time_offsets_s["forward accelerometer vs GNSS d|v|/dt + g*grade"] == pytest.approx(offset, abs=10e-3)
    assert rotation_angle_deg(np.asarray(rep.imu_axes) @ R_true.T) < 0.3
    assert rep.counts["gnss_position_sigmas_floored"] == 6
    assert rep.counts["truth"] == rep.counts["gnss"] - int(np.ceil(rep.counts["gnss"] / 50))
    rec = read_dataset(tmp_path / "ds")
    assert rec.gnss.sigma_enu_m.min() == pytest.approx(0.005)
    assert rec.config.imu.rate_hz == 100.0
    assert rec.imu.accel_mps2[:, 2].mean() == pytest.approx(normal_gravity(40.0, 1600.0), abs=0.05)
    assert "g" in " ".join(rep.findings) and "deg/s" in " ".join(rep.findings)
    assert (tmp_path / "ds" / "README.md").read_text().count("Time offsets") == 1


# --- real recordings ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def rtk(tmp_path_factory):
    out = tmp_path_factory.mktemp("rtk") / "ds"
    rep = convert_rtklib_drive(RTK_DIR, out)
    return rep, read_dataset(out)


@pytest.fixture(scope="module")
def comma(tmp_path_factory):
    out = tmp_path_factory.mktemp("comma") / "ds"
    rep = convert_comma2k19(COMMA_DIR, out)
    return rep, read_dataset(out)


def _yaw_rate_vs_course(rec, span=1):
    g = rec.gnss
    if g.vel_enu_mps is not None:
        vel = np.nan_to_num(g.vel_enu_mps)
    else:  # positions only: central differences, valid at the epochs
        p = rec.frame.geodetic_to_w(g.lat_deg, g.lon_deg, g.h_m)
        vel = np.einsum("nji,nj->ni", rec.frame.R_wn(g.lat_deg, g.lon_deg), np.gradient(p, g.t_s, axis=0))
    wu = course_rate_up_radps(g.t_s, vel, 2.0, span=span)
    h = span * float(np.median(np.diff(g.t_s)))
    wz = np.interp(g.t_s, rec.imu.t_s, centered_mean(rec.imu.t_s, rec.imu.gyro_radps[:, 2], h), left=np.nan, right=np.nan)
    # GNSS course rate regressed on the (far less noisy) gyro: slope 1 = same sign and size; the
    # intercept absorbs the gyro bias
    return linear_fit(wz, wu)


def _rate_ok(rec):
    d = np.diff(rec.imu.t_s)
    return (len(d) / (rec.imu.t_s[-1] - rec.imu.t_s[0])) / rec.config.imu.rate_hz


@needs_rtk
def test_rtklib_drive_dataset(rtk):
    rep, rec = rtk
    assert rec.config.imu.rate_hz == 100.0 and rec.config.gnss.rate_hz == 4.0
    assert _rate_ok(rec) == pytest.approx(1.0, abs=0.01)
    f = rec.imu.accel_mps2.mean(axis=0)
    assert f[2] == pytest.approx(9.8, abs=0.2) and abs(f[0]) < 0.3 and abs(f[1]) < 0.3
    slope, _, r = _yaw_rate_vs_course(rec)
    assert r > 0.98 and slope == pytest.approx(1.0, abs=0.05)
    offs = rep.time_offsets_s
    assert abs(offs["forward accelerometer vs GNSS d|v|/dt + g*grade"] - offs["gyro yaw rate vs GNSS course rate (used)"]) < 0.02
    assert rec.truth is not None and rec.truth.rph_deg is None and len(rec.truth.t_s) == rep.counts["truth"]
    assert rec.gnss.quality is not None and set(np.unique(rec.gnss.quality)) <= {1, 2}
    assert rec.config.gnss.lever_arm_b_m == (0.0, 0.05, 0.0)
    # RTKLIB's velocities here are backward position differences: measured, reported and left out
    back, central = rep.figures["gnss velocity - position differences, rms horizontal [m/s]: backward, central"]
    assert back < 0.5 * central
    assert rec.gnss.vel_enu_mps is None and rec.truth.vel_enu_mps is None


@needs_comma
def test_comma2k19_dataset(comma):
    rep, rec = comma
    assert _rate_ok(rec) == pytest.approx(1.0, abs=0.01)
    f = rec.imu.accel_mps2.mean(axis=0)
    assert f[2] == pytest.approx(9.8, abs=0.3) and abs(f[0]) < 0.3 and abs(f[1]) < 0.3
    # highway: small turns and a noisy 10 Hz bearing; compare over +-1 s
    slope, _, r = _yaw_rate_vs_course(rec, span=10)
    assert r > 0.4 and 0.7 < slope < 1.3
    tr = rec.truth
    # and against the reference heading rate (20 Hz, smooth)
    w_up = -np.radians(central_difference(tr.t_s, np.unwrap(tr.rph_deg[:, 2], period=360.0)))
    wz = np.interp(tr.t_s, rec.imu.t_s, centered_mean(rec.imu.t_s, rec.imu.gyro_radps[:, 2], 0.05))
    slope_t, _, r_t = linear_fit(wz, w_up)
    assert r_t > 0.8 and slope_t == pytest.approx(1.0, abs=0.15)
    v = tr.vel_enu_mps
    moving = np.hypot(v[:, 0], v[:, 1]) > 2.0
    course = np.degrees(np.arctan2(v[:, 0], v[:, 1]))
    dh = wrap_deg(tr.rph_deg[:, 2] - course)[moving]
    assert np.abs(dh).max() < 3.0
    # altitude is ellipsoidal: within a few metres of the reference height
    h_ref = np.interp(rec.gnss.t_s, tr.t_s, tr.h_m)
    assert abs(np.mean(rec.gnss.h_m - h_ref)) < 3.0
    assert rec.gnss.vel_enu_mps is not None and np.isnan(rec.gnss.vel_enu_mps[:, 2]).all()


@needs_comma
def test_comma2k19_can_speeds_table():
    df = read_comma_can_speeds(COMMA_DIR)
    assert len(df) > 1000 and np.isfinite(df[["speed_mps", "wheel_fl_mps", "wheel_rr_mps"]].to_numpy()).all()
    wheels = df[["wheel_fl_mps", "wheel_fr_mps", "wheel_rl_mps", "wheel_rr_mps"]].mean(axis=1)
    assert df.speed_mps.median() == pytest.approx(wheels.median(), rel=0.05)


def test_central_difference_gaps():
    t = np.array([0.0, 0.25, 0.5, 0.75, 2.0, 2.25, 2.5])
    d = central_difference(t, 2.0 * t)
    assert np.isnan(d[[0, 3, 4, -1]]).all()
    np.testing.assert_allclose(d[[1, 2, 5]], 2.0)
