"""IMU tables with a YAML mapping, EuRoC/ASL and KITTI raw OXTS folders (synthetic, in the exact layouts),
and the x-io NGIMU walks of the gait-tracking recordings read without a hand conversion."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from helpers import SHARED

from fgnav.cli import main
from fgnav.earth import LocalFrame
from fgnav.errors import ConfigError
from fgnav.io.dataset import read_dataset
from fgnav.io.formats.euroc import convert_euroc, identify_axes
from fgnav.io.formats.imu_table import TABLE_CLOCK, convert_imu_table
from fgnav.io.formats.kitti import FIELDS, convert_kitti_oxts
from fgnav.transform import axes_to_R_bs

G0 = 9.80665
ORIGIN = {"lat_deg": 47.0, "lon_deg": 8.0, "h_m": 400.0}


def test_the_six_line_mapping_ns_degps_g_frd(tmp_path):
    rng = np.random.default_rng(0)
    n = 500
    t_ns = 1_700_000_000_123_000_000 + np.arange(n, dtype=np.int64) * 5_000_000  # 200 Hz, Unix ns
    raw = np.column_stack([rng.normal(0, 5, (n, 3)), rng.normal(0, 0.02, (n, 3)) + [0.0, 0.0, -1.0]])  # FRD: z down
    df = pd.DataFrame(raw, columns=["gx", "gy", "gz", "ax", "ay", "az"])
    df.insert(0, "time_ns", t_ns)
    df.to_csv(tmp_path / "imu.csv", index=False, float_format="%.10g")
    (tmp_path / "map.yaml").write_text(
        "time: {column: time_ns, unit: ns}\n"
        "gyro: {columns: [gx, gy, gz], unit: deg/s}\n"
        "accel: {columns: [ax, ay, az], unit: g}\n"
        "axes: FRD\n"
        f"origin: {ORIGIN}\n")
    rep = convert_imu_table(tmp_path / "imu.csv", tmp_path / "map.yaml", tmp_path / "ds")
    rec = read_dataset(tmp_path / "ds")
    sign = np.array([1.0, -1.0, -1.0])  # FRD -> FLU
    np.testing.assert_allclose(rec.imu.gyro_radps, np.radians(raw[:, :3]) * sign, rtol=1e-9)
    np.testing.assert_allclose(rec.imu.accel_mps2, raw[:, 3:] * G0 * sign, rtol=1e-9)
    np.testing.assert_allclose(rec.imu.t_s, (t_ns - 1_700_000_000 * 10**9) * 1e-9, atol=1e-9)
    assert rep.time_offsets_s[TABLE_CLOCK] == -1_700_000_000
    assert rec.config.imu.rate_hz == pytest.approx(200.0)


def test_increments_and_a_rotation_matrix(tmp_path):
    n, dt = 300, 0.01
    R_bs = axes_to_R_bs("RFU")
    d = pd.DataFrame({"t": np.arange(1, n + 1) * dt, "dth1": 1e-4, "dth2": 0.0, "dth3": 2e-4,
                      "dv1": 0.0, "dv2": 0.0, "dv3": G0 * dt})
    d.to_csv(tmp_path / "inc.csv", index=False)
    m = {"time": {"column": "t", "unit": "s"}, "gyro": {"columns": ["dth1", "dth2", "dth3"], "unit": "rad"},
         "accel": {"columns": ["dv1", "dv2", "dv3"], "unit": "m/s"}, "axes": R_bs.tolist(), "origin": ORIGIN}
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(m))
    convert_imu_table(tmp_path / "inc.csv", tmp_path / "m.yaml", tmp_path / "ds")
    cfg = yaml.safe_load((tmp_path / "ds" / "dataset.yaml").read_text())
    assert cfg["imu"]["format"] == "increment"
    rec = read_dataset(tmp_path / "ds")
    np.testing.assert_allclose(rec.imu.gyro_radps[1:], np.tile(R_bs @ [1e-2, 0.0, 2e-2], (n - 1, 1)), rtol=1e-9)


def test_mixed_rate_and_increment_units_are_refused(tmp_path):
    (tmp_path / "m.yaml").write_text("time: {column: t}\ngyro: {columns: [a, b, c], unit: rad}\n"
                                     "accel: {columns: [d, e, f], unit: g}\n")
    (tmp_path / "x.csv").write_text("t,a,b,c,d,e,f\n0,0,0,0,0,0,1\n0.1,0,0,0,0,0,1\n")
    with pytest.raises(ConfigError, match="both rates .* or both increments"):
        convert_imu_table(tmp_path / "x.csv", tmp_path / "m.yaml", tmp_path / "ds")


@pytest.mark.parametrize("walk", ["short_walk.csv", "long_walk.csv"])
def test_gait_walks_read_without_a_hand_conversion(tmp_path, walk):
    src = SHARED / "gait-tracking-walks" / walk
    if not src.is_file():
        pytest.skip(f"{src} not present (../shared/data is not part of a user's clone)")
    cols = pd.read_csv(src).columns
    (tmp_path / "map.yaml").write_text(yaml.safe_dump({
        "time": {"column": cols[0], "unit": "s"}, "gyro": {"columns": list(cols[1:4]), "unit": "deg/s"},
        "accel": {"columns": list(cols[4:7]), "unit": "g"}, "axes": "FLU", "origin": ORIGIN}))
    assert main(["convert", "imu-table", str(src), "--mapping", str(tmp_path / "map.yaml"), "--out", str(tmp_path / "ds")]) == 0
    rec = read_dataset(tmp_path / "ds")
    raw = pd.read_csv(src).drop_duplicates()
    t_raw = np.unique(raw.iloc[:, 0].to_numpy(float))  # the logger's repeated rows dropped
    assert np.isin(np.round(t_raw, 9), np.round(rec.imu.t_s, 9)).all()  # every recorded sample kept
    # and the reader's bridging of the logger's short gaps (docs/dataset-format.md) is what it added
    inserted = sum(int(m.group(1)) for n in rec.notes for m in [re.search(r"\((\d+) sample\(s\) inserted\)", n)] if m)
    assert len(rec.imu) == len(t_raw) + inserted
    # at rest at the start (upstream: the walks start standing): |f| = 1 g of the raw file, in m/s^2
    first = np.isin(np.round(rec.imu.t_s, 9), np.round(t_raw[t_raw < t_raw[0] + 0.5], 9))  # recorded samples only
    f_raw = np.linalg.norm(raw[raw.iloc[:, 0] < raw.iloc[0, 0] + 0.5].iloc[:, 4:7].to_numpy(), axis=1).mean()
    assert np.linalg.norm(rec.imu.accel_mps2[first], axis=1).mean() == pytest.approx(f_raw * G0, rel=1e-6)
    assert f_raw == pytest.approx(1.0, abs=0.02)


# --- EuRoC / ASL -------------------------------------------------------------------------------------

EUROC_T0 = 1_403_636_579_758_555_392


def write_euroc(root: Path, n_imu=1000, n_cam=8) -> dict:
    """mav0 with imu0 (200 Hz, gravity on +x as EuRoC's IMU reads it), cam0 (pinhole, radtan, optical axis along the
    IMU's z) and state_groundtruth_estimate0 (a yaw about R's z)."""
    import cv2

    mav = root / "mav0"
    for d in ("imu0", "cam0/data", "state_groundtruth_estimate0"):
        (mav / d).mkdir(parents=True)
    t = EUROC_T0 + np.arange(n_imu, dtype=np.int64) * 5_000_000
    imu = pd.DataFrame({"#timestamp [ns]": t, "w_RS_S_x [rad s^-1]": 0.01, "w_RS_S_y [rad s^-1]": -0.02,
                        "w_RS_S_z [rad s^-1]": 0.03, "a_RS_S_x [m s^-2]": 9.81, "a_RS_S_y [m s^-2]": 0.05,
                        "a_RS_S_z [m s^-2]": -0.1})
    imu.to_csv(mav / "imu0" / "data.csv", index=False)
    (mav / "imu0" / "sensor.yaml").write_text(
        "%YAML:1.0\nsensor_type: imu\ncomment: VI-Sensor IMU (ADIS16448)\nT_BS:\n  cols: 4\n  rows: 4\n"
        "  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\nrate_hz: 200\n"
        "gyroscope_noise_density: 1.6968e-04\ngyroscope_random_walk: 1.9393e-05\n"
        "accelerometer_noise_density: 2.0000e-3\naccelerometer_random_walk: 3.0000e-3\n")
    T_SC = [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
            0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
            -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949, 0.0, 0.0, 0.0, 1.0]
    (mav / "cam0" / "sensor.yaml").write_text(
        "%YAML:1.0\nsensor_type: camera\ncomment: VI-Sensor cam0 (MT9M034)\nT_BS:\n  cols: 4\n  rows: 4\n"
        f"  data: {T_SC}\nrate_hz: 20\nresolution: [752, 480]\ncamera_model: pinhole\n"
        "intrinsics: [458.654, 457.296, 367.215, 248.375]\ndistortion_model: radial-tangential\n"
        "distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]\n")
    rng = np.random.default_rng(2)
    tex = cv2.GaussianBlur((rng.random((480, 800)) * 255).astype(np.uint8), (5, 5), 1.5)
    tc = EUROC_T0 + 100_000_000 + np.arange(n_cam, dtype=np.int64) * 50_000_000
    for k, ts in enumerate(tc):
        cv2.imwrite(str(mav / "cam0" / "data" / f"{ts}.png"), tex[:, 2 * k: 2 * k + 752])
    pd.DataFrame({"#timestamp [ns]": tc, "filename": [f"{ts}.png" for ts in tc]}).to_csv(mav / "cam0" / "data.csv", index=False)
    yaw = np.radians(30.0)
    # R_RS: the IMU's z (forward) points along R's (cos yaw, sin yaw, 0), its x up
    fwd = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    R_RS = np.column_stack([up, np.cross(fwd, up), fwd])
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R_RS).as_quat()  # x, y, z, w
    tg = t[::10]
    gt = pd.DataFrame({"#timestamp": tg, " p_RS_R_x [m]": 1.0 + 0.001 * np.arange(len(tg)), " p_RS_R_y [m]": 2.0,
                       " p_RS_R_z [m]": 0.5, " q_RS_w []": q[3], " q_RS_x []": q[0], " q_RS_y []": q[1], " q_RS_z []": q[2],
                       " v_RS_R_x [m s^-1]": 0.2, " v_RS_R_y [m s^-1]": 0.0, " v_RS_R_z [m s^-1]": 0.0})
    for c in ("b_w_RS_S_x", "b_w_RS_S_y", "b_w_RS_S_z", "b_a_RS_S_x", "b_a_RS_S_y", "b_a_RS_S_z"):
        gt[f" {c} []"] = 0.0
    gt.to_csv(mav / "state_groundtruth_estimate0" / "data.csv", index=False)
    return {"t": t, "tc": tc, "yaw_deg": 30.0}


def test_euroc_folder(tmp_path):
    truth = write_euroc(tmp_path / "MH_01_easy")
    rep = convert_euroc(tmp_path / "MH_01_easy", tmp_path / "ds")
    rec = read_dataset(tmp_path / "ds")
    assert rep.imu_axes == "URF"  # x up (gravity), z forward (the camera's optical axis), y right
    np.testing.assert_allclose(rec.imu.accel_mps2[0], axes_to_R_bs("URF") @ [9.81, 0.05, -0.1])
    t0 = EUROC_T0 // 10**9 * 10**9
    np.testing.assert_allclose(rec.imu.t_s, (truth["t"] - t0) * 1e-9, atol=1e-9)
    # noise from sensor.yaml: ARW = density [rad/s/sqrt(Hz)] in deg/sqrt(h)
    assert rec.config.imu.noise.gyro_arw_deg_per_sqrt_h == pytest.approx(1.6968e-4 * 180 / np.pi * 60)
    # truth: heading of the forward axis, 30 deg counter-clockwise from R's x (east) = 60 deg from north; level
    np.testing.assert_allclose(rec.truth.rph_deg[:, 2], 60.0, atol=1e-6)
    np.testing.assert_allclose(rec.truth.rph_deg[:, :2], 0.0, atol=1e-6)
    p = LocalFrame(47.3764, 8.5481, 500.0).geodetic_to_w(rec.truth.lat_deg[0], rec.truth.lon_deg[0], rec.truth.h_m[0])
    np.testing.assert_allclose(p, [1.0, 2.0, 0.5], atol=1e-5)  # truth.csv holds lat/lon to 1e-10 deg (~10 um)
    assert rep.counts["camera frames"] == 8 and "camera" in rec.streams
    cam = yaml.safe_load((tmp_path / "ds" / "camera.yaml").read_text())
    assert cam["distortion"]["model"] == "radtan" and cam["intrinsics"]["fx_px"] == 458.654


def test_identify_axes_covers_down_and_no_camera():
    assert identify_axes(np.array([[0.0, 0.0, -9.8]]), None) == "FRD"  # z down; x the next axis; y completes
    assert identify_axes(np.array([[0.0, 0.0, 9.8]]), None) == "FLU"


# --- KITTI raw OXTS -----------------------------------------------------------------------------------

def write_kitti(root: Path, n=50, gravity=True) -> dict:
    """oxts/ of a car at 10 m/s on heading 60 deg (yaw 30 deg), pitched 2 deg nose up, 10 Hz."""
    ox = root / "oxts"
    (ox / "data").mkdir(parents=True)
    frame = LocalFrame(49.0, 8.4, 110.0)
    yaw, pitch_kitti = np.radians(30.0), np.radians(-2.0)
    v_enu = 10.0 * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    stamps = []
    for k in range(n):
        lat, lon, h = frame.w_to_geodetic(v_enu * 0.1 * k)
        rec = dict.fromkeys(FIELDS, 0.0)
        rec.update(lat=float(lat), lon=float(lon), alt=float(h), roll=0.01, pitch=pitch_kitti, yaw=yaw, vn=v_enu[1],
                   ve=v_enu[0], vf=10.0, vu=0.0, ax=0.1, ay=0.0, az=(G0 * np.cos(pitch_kitti) if gravity else 0.0),
                   wx=0.001, wy=0.002, wz=0.003, pos_accuracy=0.4, vel_accuracy=0.05, navstat=4, numsats=9, posmode=5,
                   velmode=5, orimode=6)
        (ox / "data" / f"{k:010d}.txt").write_text(" ".join(f"{rec[f]:.12g}" for f in FIELDS) + "\n")
        s = 25.964389445 + 0.1 * k
        stamps.append(f"2011-09-26 13:02:{s:012.9f}" if s < 60 else f"2011-09-26 13:03:{s - 60:012.9f}")
    (ox / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    return {"n": n}


def test_kitti_oxts(tmp_path):
    write_kitti(tmp_path / "2011_09_26_drive_0001_sync")
    rep = convert_kitti_oxts(tmp_path / "2011_09_26_drive_0001_sync", tmp_path / "ds")
    rec = read_dataset(tmp_path / "ds")
    np.testing.assert_allclose(rec.truth.rph_deg[:, 2], 60.0, atol=1e-9)   # heading = 90 - yaw
    np.testing.assert_allclose(rec.truth.rph_deg[:, 1], 2.0, atol=1e-9)    # KITTI's pitch is front down
    np.testing.assert_allclose(rec.truth.rph_deg[:, 0], np.degrees(0.01), atol=1e-9)
    np.testing.assert_allclose(np.diff(rec.imu.t_s), 0.1, atol=1e-6)
    np.testing.assert_allclose(rec.gnss.sigma_enu_m[0], [0.4, 0.4, 0.8])
    np.testing.assert_allclose(rec.imu.gyro_radps[0], [0.001, 0.002, 0.003])
    assert any("not independent" in w for w in rep.warnings)


def test_kitti_gravity_removed_is_added_back(tmp_path):
    write_kitti(tmp_path / "d", gravity=False)
    convert_kitti_oxts(tmp_path / "d", tmp_path / "ds")
    rec = read_dataset(tmp_path / "ds")
    # at rest the specific force in FLU is g (sin(pitch), sin(roll) cos(pitch), cos(roll) cos(pitch)), fgnav's signs
    # (nose up, right side down positive): here pitch 2 deg, roll 0.01 rad, plus the 0.1 m/s^2 along x
    th, ph = np.radians(2.0), 0.01
    np.testing.assert_allclose(rec.imu.accel_mps2[0], [0.1 + G0 * np.sin(th), G0 * np.sin(ph) * np.cos(th),
                                                       G0 * np.cos(ph) * np.cos(th)], atol=1e-9)


def test_euroc_and_kitti_through_the_command_line(tmp_path, capsys):
    write_euroc(tmp_path / "V1_01", n_cam=3)
    assert main(["convert", "euroc", str(tmp_path / "V1_01"), "--no-images", "--out", str(tmp_path / "e")]) == 0
    assert not (tmp_path / "e" / "features.csv").exists()
    write_kitti(tmp_path / "drive")
    assert main(["convert", "kitti", str(tmp_path / "drive" / "oxts"), "--out", str(tmp_path / "k")]) == 0
    out = capsys.readouterr().out
    assert "imu 1000" in out and "imu 50, gnss 50, truth 50" in out
