"""Input plausibility before the solve: IMU units, axes and gaps from physics; bad rows; unreadable files.

Every wrong input is built from the bundled demo's clean data by the physical mistake a user makes
(a gyro logged in deg/s, an accelerometer in g, a z-down sensor frame, swapped columns, increments
declared as rates, ...); the test asserts the error and that its message names the file and the fix.
The clean data - the demo, the simulator's presets, the converted real recordings - must pass.
"""
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from helpers import COMMA_DIR, RTK_DIR, SHARED, needs_comma, needs_rtk

from fgnav.errors import EXIT_DATA, DataError
from fgnav.io.dataset import read_dataset

DEMO = Path(__file__).resolve().parents[1] / "data" / "car-s1-demo"
GYRO = ["wx_radps", "wy_radps", "wz_radps"]
ACCEL = ["ax_mps2", "ay_mps2", "az_mps2"]


@pytest.fixture()
def demo(tmp_path):
    d = tmp_path / "demo"
    shutil.copytree(DEMO, d)
    return d


def _imu(d):
    return pd.read_csv(d / "imu.csv")


def _write_imu(d, df):
    df.to_csv(d / "imu.csv", index=False, float_format="%.12g")


def _yaml(d, edit):
    cfg = yaml.safe_load((d / "dataset.yaml").read_text())
    edit(cfg)
    (d / "dataset.yaml").write_text(yaml.safe_dump(cfg))


def _fails(d, *fragments):
    with pytest.raises(DataError) as ei:
        read_dataset(d)
    msg = str(ei.value)
    assert ei.value.exit_code == EXIT_DATA
    for f in fragments:
        assert f in msg, f"{f!r} not in: {msg}"
    return ei.value


# --- the clean data pass ---------------------------------------------------------------------------

def test_demo_passes_and_is_seen_at_rest_with_normal_gravity(demo):
    rec = read_dataset(demo)
    rest = [n for n in rec.notes if "at rest" in n]
    assert rest, rec.notes  # the demo stops: the rest checks ran
    ratio = float(rest[0].split("specific force ")[1].split(" x")[0])
    assert abs(ratio - 1.0) < 0.01  # a simulated MEMS unit: gravity within its bias (0.05 m/s^2 = 0.5 %)
    assert rec.input_report == ()


@pytest.mark.parametrize("preset", ["car-s1", "dual-antenna-s4", "static-align-s10", "auv-transponders-s5"])
def test_simulated_presets_pass(tmp_path, preset):
    from fgnav.sim.runner import simulate

    d = simulate(preset, tmp_path / preset, duration_s=120.0)
    rec = read_dataset(d)
    assert rec.input_report == ()


def _convert(kind, src, out):
    from fgnav.cli import main

    assert main(["convert", kind, str(src), "--out", str(out)]) == 0
    return out


@needs_rtk
def test_rtklib_drive_passes(tmp_path):
    # the real MEMS unit reads 1.4 % high at rest (its scale error): within the 5 % bound
    rec = read_dataset(_convert("rtklib-drive", RTK_DIR, tmp_path / "rtk"))
    rest = [n for n in rec.notes if "at rest" in n]
    assert rest and 1.01 < float(rest[0].split("specific force ")[1].split(" x")[0]) < 1.02


@needs_comma
def test_comma2k19_passes(tmp_path):
    read_dataset(_convert("comma2k19", COMMA_DIR, tmp_path / "comma"))


@pytest.mark.skipif(not (SHARED / "librsf-indoor-uwb").exists(), reason="../shared/data/librsf-indoor-uwb not found")
def test_librsf_passes(tmp_path):
    read_dataset(_convert("librsf-uwb", SHARED / "librsf-indoor-uwb", tmp_path / "librsf"))


# --- IMU units and axes --------------------------------------------------------------------------------

def test_gyro_in_deg_per_s(demo):
    df = _imu(demo)
    df[GYRO] = np.degrees(df[GYRO])
    _write_imu(demo, df)
    _fails(demo, "imu.csv", "deg/s", "pi/180")


def test_gyro_scale_seen_from_turns_alone(demo):
    # the turn check by itself: the gyro scaled by 5 (below the sustained-rate bound: the demo turns at
    # up to 24 deg/s), speeds saying "moving" everywhere (so no rest check): the gyro's heading change
    # is 5 times the GNSS course change, within the course noise
    from dataclasses import replace

    from fgnav.io.dataset import motion_evidence
    from fgnav.io.imu_plausibility import Evidence, check_imu

    rec = read_dataset(demo)
    ev = motion_evidence(rec.frame, rec.gnss, rec.streams)
    moving = Evidence(ev.course_t_s, np.full(len(ev.course_t_s), 10.0), ev.course_t_s, ev.course_rad, ev.course_speed_mps)
    args = (rec.config.imu, rec.frame.lat0_deg, rec.frame.h0_m, moving)
    check_imu(demo / "imu.csv", rec.imu, *args)  # the clean data pass
    with pytest.raises(DataError, match=r"heading change is (\S+) times the GNSS course change") as ei:
        check_imu(demo / "imu.csv", replace(rec.imu, gyro_radps=5.0 * rec.imu.gyro_radps), *args)
    ratio = float(str(ei.value).split("heading change is ")[1].split(" ")[0])
    assert ratio == pytest.approx(5.0, rel=0.05) and ei.value.field == "wz_radps"


def test_yaw_gyro_with_the_wrong_sign(demo):
    df = _imu(demo)
    df["wz_radps"] = -df["wz_radps"]  # the gyro's z axis flipped, the accelerometer's not
    _write_imu(demo, df)
    _fails(demo, "imu.csv", "field 'wz_radps'", "turns the other way", "imu.axes")


def test_accelerometer_in_g(demo):
    df = _imu(demo)
    df[ACCEL] = df[ACCEL] / 9.80665
    _write_imu(demo, df)
    _fails(demo, "imu.csv", "in g", "multiply", "9.80665")


def test_z_down_sensor_declared_flu(demo):
    df = _imu(demo)  # FRD: y and z negated (a rotation by 180 deg about x)
    for c in ("wy_radps", "wz_radps", "ay_mps2", "az_mps2"):
        df[c] = -df[c]
    _write_imu(demo, df)
    _fails(demo, "imu.csv", "z down", "imu.axes: FRD")
    _yaml(demo, lambda c: c["imu"].update(axes="FRD"))  # the fix the message gives
    read_dataset(demo)


def test_gravity_on_sensor_x(demo):
    df = _imu(demo)  # sensor x up, y left, z back (ULB): x_s = z_b, y_s = y_b, z_s = -x_b
    out = df.copy()
    for (xs, ys, zs), (xb, yb, zb) in ((("wx_radps", "wy_radps", "wz_radps"), ("wx_radps", "wy_radps", "wz_radps")),
                                       (("ax_mps2", "ay_mps2", "az_mps2"), ("ax_mps2", "ay_mps2", "az_mps2"))):
        out[xs], out[ys], out[zs] = df[zb], df[yb], -df[xb]
    _write_imu(demo, out)
    _fails(demo, "imu.csv", "sensor axis +x", "points up", "ULB")
    _yaml(demo, lambda c: c["imu"].update(axes="ULB"))
    read_dataset(demo)


def test_gyro_and_accelerometer_columns_swapped(demo):
    df = _imu(demo)
    sw = df.copy()
    sw[GYRO], sw[ACCEL] = df[ACCEL].to_numpy(), df[GYRO].to_numpy()
    _write_imu(demo, sw)
    _fails(demo, "imu.csv", "swapped")


def test_increments_declared_as_rates(demo):
    df = _imu(demo)
    dt = 1.0 / 50.0
    df[GYRO + ACCEL] = df[GYRO + ACCEL] * dt  # what an integrating IMU logs per sample
    _write_imu(demo, df)
    _fails(demo, "imu.csv", "sample period", "imu.format: increment")


def test_rates_declared_as_increments(demo):
    df = _imu(demo)
    df.columns = ["t_s", "dthx_rad", "dthy_rad", "dthz_rad", "dvx_mps", "dvy_mps", "dvz_mps"]  # renamed, not scaled
    _write_imu(demo, df)
    _yaml(demo, lambda c: c["imu"].update(format="increment"))
    _fails(demo, "imu.csv", "imu.format: rate")


# --- IMU time ----------------------------------------------------------------------------------------------

def test_short_imu_gap_is_bridged_by_interpolation(demo):
    df = _imu(demo)
    kept = df.drop(index=[1000, 1001, 1002]).reset_index(drop=True)  # 3 samples lost at 50 Hz: 0.08 s
    _write_imu(demo, kept)
    rec = read_dataset(demo)
    assert len(rec.imu) == len(df) and np.allclose(np.diff(rec.imu.t_s), 0.02)
    # the three inserted samples lie on the line between the samples either side (FLU: body = sensor)
    f = np.interp(df.t_s[1000:1003], df.t_s[[999, 1003]], df.az_mps2[[999, 1003]])
    assert np.allclose(rec.imu.accel_mps2[1000:1003, 2], f)
    assert any("bridged by linear interpolation" in n and "before line(s) 1002" in n for n in rec.notes)


def test_imu_gap_longer_than_the_bridge_fails_with_time_and_line(demo):
    df = _imu(demo)
    kept = df.drop(index=range(1000, 1025)).reset_index(drop=True)  # 0.5 s lost
    _write_imu(demo, kept)
    e = _fails(demo, "imu.csv", "missing for 0.520 s", f"t = {df.t_s[999]:.3f} s", "split the recording")
    assert e.line == 1002 and e.field == "t_s"


def test_imu_glitch_row_is_a_bridged_gap(demo):
    df = _imu(demo)
    df.loc[2000, "wz_radps"] = 1e6  # a corrupted sample, beyond any gyro's full scale
    _write_imu(demo, df)
    rec = read_dataset(demo)
    assert rec.input_report[0]["line"] == 2002 and rec.input_report[0]["field"] == "wz_radps"
    assert len(rec.imu) == len(df) and np.abs(rec.imu.gyro_radps).max() < 35.0


# --- bad rows in aiding streams ------------------------------------------------------------------------------

@pytest.mark.parametrize("col, value, reason", [
    ("lat_deg", 95.0, "outside [-90, 90]"),
    ("lon_deg", -181.0, "outside [-180, 180]"),
    ("h_m", 1e6, "outside [-1000, 100000]"),
    ("sigma_n_m", 0.0, "sigma must be positive"),
    ("ve_mps", 1e4, "above the 515 m/s"),
    ("lat_deg", np.inf, "infinite"),
])
def test_single_bad_gnss_row_is_dropped_and_reported(demo, col, value, reason):
    g = pd.read_csv(demo / "gnss.csv")
    g.loc[100, col] = value
    g.to_csv(demo / "gnss.csv", index=False)
    rec = read_dataset(demo)
    assert len(rec.gnss) == len(g) - 1 and not np.isin(g.t_s[100], rec.gnss.t_s)
    (r,) = rec.input_report
    assert r["file"] == "gnss.csv" and r["line"] == 102 and r["field"] == col and reason in r["reason"]
    assert any("gnss.csv: 1 bad row(s)" in n for n in rec.notes)


def test_truncated_last_lines_are_dropped(demo):
    for name in ("gnss.csv", "imu.csv"):
        text = (demo / name).read_text()
        last = text.rstrip("\n").split("\n")[-1]
        (demo / name).write_text(text + last[: len(last) // 2])  # a logger cut off mid-write, no newline
    rec = read_dataset(demo)
    files = sorted(r["file"] for r in rec.input_report)
    assert files == ["gnss.csv", "imu.csv"]
    assert all("field(s) but the header has" in r["reason"] or "not a number" in r["reason"] for r in rec.input_report)


def test_many_bad_rows_fail_naming_the_first(demo):
    g = pd.read_csv(demo / "gnss.csv")
    g.loc[100:120, "sigma_e_m"] = -1.0  # 21 of 585: more than 1 %
    g.to_csv(demo / "gnss.csv", index=False)
    e = _fails(demo, "gnss.csv", "sigma must be positive", "21 bad row(s)", "more than 1 %")
    assert e.line == 102 and e.field == "sigma_e_m"


def test_odometer_speed_glitch_is_dropped_but_a_km_per_h_stream_fails(demo):
    t = np.arange(0, 600.0, 0.1)
    v = np.clip(t / 10.0, 0, 25.0)
    odo = pd.DataFrame({"t_s": t, "speed_mps": v})
    odo.loc[3000, "speed_mps"] = 1e4  # a glitch: 10 km/s between two samples at 25 m/s
    odo.to_csv(demo / "odometer.csv", index=False)
    _yaml(demo, lambda c: c["odometer"].pop("metres_per_pulse", None))
    rec = read_dataset(demo)
    assert [(r["file"], r["line"], r["field"]) for r in rec.input_report] == [("odometer.csv", 3002, "speed_mps")]
    odo["speed_mps"] = v * 3.6 * 1.2  # km/h, up to 108: the values above 100 follow their neighbours
    odo.to_csv(demo / "odometer.csv", index=False)
    _fails(demo, "odometer.csv", "km/h")


def test_pulse_row_in_the_middle_cannot_be_dropped(demo):
    lines = (demo / "odometer.csv").read_text().split("\n")
    lines[500] = lines[500].split(",")[0] + ",x"
    (demo / "odometer.csv").write_text("\n".join(lines))
    _fails(demo, "odometer.csv", "line 501", "not a number")


# --- unreadable files ------------------------------------------------------------------------------------------

def test_binary_and_non_utf8_files(demo):
    (demo / "gnss.csv").write_bytes(b"t_s,lat_deg\x00\x01\x02")
    _fails(demo, "gnss.csv", "binary file")
    (demo / "gnss.csv").write_bytes("t_s,lat_deg,lon_deg,h_m,sigma_e_m,sigma_n_m,sigma_u_m\n0,55.7°,37,1,1,1,1\n".encode("latin-1"))
    _fails(demo, "gnss.csv", "not UTF-8", "line 2")
    (demo / "dataset.yaml").write_bytes(b"name: \xff\xfe\n")
    _fails(demo, "dataset.yaml", "not UTF-8")


def test_kernel_fifo_directory_and_empty_files(demo):
    _yaml(demo, lambda c: c["imu"].update(file="/proc/self/status"))
    _fails(demo, "/proc/self/status", "kernel file")
    _yaml(demo, lambda c: c["imu"].update(file="imu.csv"))
    os.mkfifo(demo / "fifo.csv")
    _yaml(demo, lambda c: c["gnss"].update(file="fifo.csv"))
    _fails(demo, "fifo.csv", "FIFO")
    (demo / "dir.csv").mkdir()
    _yaml(demo, lambda c: c["gnss"].update(file="dir.csv"))
    _fails(demo, "dir.csv", "is a directory")
    (demo / "empty.csv").write_text("")
    _yaml(demo, lambda c: c["gnss"].update(file="empty.csv"))
    _fails(demo, "empty.csv", "gnss file is empty")


def test_permission_denied(demo, monkeypatch):
    def denied(self):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_bytes", denied)  # root reads any file: the error is simulated
    _fails(demo, "dataset.yaml", "permission denied")
