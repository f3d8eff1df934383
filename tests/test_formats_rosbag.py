"""rosbag 1 / rosbag 2 (sqlite3, mcap) into datasets: small bags written with ``rosbags`` itself, with the
awkward cases (unknown and zero covariances, no-fix messages, header stamps against receive times, a
topic that stops early), and the round trip of car-s1-demo through a bag."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from fgnav.cli import main
from fgnav.errors import DataError
from fgnav.io.dataset import read_dataset
from fgnav.io.formats.bag_writer import KINDS, BagWriter, dataset_to_bag
from fgnav.io.formats.rosbag import inspect_bag
from fgnav.io.formats.rosbag_convert import ASSUMED_FIX_SIGMA_M, BagTopics, convert_rosbag

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_700_000_000 * 10**9
IMU_LAG_NS = 5_000_000      # receive time 5 ms after the header stamp
GNSS_LAG_NS = 80_000_000    # 80 ms
G = 9.80665


def _bag_path(tmp: Path, kind: str) -> Path:
    return tmp / ("b.bag" if kind == "rosbag1" else f"b_{kind}")


def write_small_bag(path: Path, kind: str, scan: str = "laser") -> dict:
    """20 s static IMU at 100 Hz; fixes at 1 Hz for 12 s only and a 2-D fix (NaN altitude) at 12.5 s (the topic stops
    early), fix 3 without a fix,
    fixes 5 and 6 with COVARIANCE_TYPE_UNKNOWN / a zero covariance; odometry at 10 Hz; scans at 5 Hz."""
    truth = {"lat": 48.1, "lon": 11.5, "h": 520.0, "sig": (0.3, 0.4, 0.9), "ranges": None}
    with BagWriter(path, kind) as w:
        for k in range(1, 2001):
            h = T0 + k * 10_000_000
            gyro = (0.001 * np.sin(k / 50), 0.0, 0.002)
            w.write("/imu", "sensor_msgs/msg/Imu", h + IMU_LAG_NS, w.imu(h, gyro, (0.0, 0.0, G), 1e-6, 1e-4))
        for k in range(13):
            h = T0 + k * 10**9
            cov, ctype, status = np.diag(np.square(truth["sig"])), 2, 0
            if k == 3:
                status = -1
            if k == 5:
                ctype = 0
            if k == 6:
                cov = np.zeros((3, 3))
            w.write("/fix", "sensor_msgs/msg/NavSatFix", h + GNSS_LAG_NS,
                    w.fix(h, truth["lat"] + 1e-6 * k, truth["lon"], truth["h"], cov, ctype, status))
        h = T0 + 12_500_000_000  # a 2-D fix without altitude: dropped
        w.write("/fix", "sensor_msgs/msg/NavSatFix", h + GNSS_LAG_NS, w.fix(h, truth["lat"], truth["lon"], np.nan))
        for k in range(1, 201):
            h = T0 + k * 100_000_000
            w.write("/odom", "nav_msgs/msg/Odometry", h + 2_000_000, w.odometry(h, 0.01 * k, 0.0004))
        r = 2.0 + 0.01 * np.arange(181)
        truth["ranges"] = r
        for k in range(1, 100):
            h = T0 + k * 200_000_000
            if scan == "laser":
                w.write("/scan", "sensor_msgs/msg/LaserScan", h, w.laser_scan(h, r, time_increment=1e-4))
            else:
                w.write("/points", "sensor_msgs/msg/PointCloud2", h,
                        w.point_cloud(h, np.column_stack([r, -r, 0.5 * r]), t_ns=np.arange(181) * 100_000))
    return truth


@pytest.mark.parametrize("kind", KINDS)
def test_small_bag_every_storage(tmp_path, kind):
    bag = _bag_path(tmp_path, kind)
    truth = write_small_bag(bag, kind, scan="laser" if kind != "sqlite3" else "cloud")
    scan_topic = "/scan" if kind != "sqlite3" else "/points"
    out = tmp_path / "ds"
    rep = convert_rosbag(bag, out, BagTopics(imu="/imu", gnss="/fix", odometry="/odom", scan=scan_topic))
    rec = read_dataset(out)
    # header stamps by default: the IMU's t_s are k * 10 ms exactly, T0 floored to a whole second
    np.testing.assert_allclose(rec.imu.t_s, np.arange(1, 2001) * 0.01, atol=1e-9)
    np.testing.assert_allclose(rec.imu.accel_mps2[:, 2], G)
    # the no-fix epoch dropped; the GNSS topic stops at 12 s and is reported
    # (t = 0 lies before the first IMU sample and is left out by the reader)
    np.testing.assert_allclose(rec.gnss.t_s, [k for k in range(1, 13) if k != 3])
    sig = pd.read_csv(out / "gnss.csv").set_index("t_s")[["sigma_e_m", "sigma_n_m", "sigma_u_m"]]
    np.testing.assert_allclose(sig.loc[4.0], truth["sig"])
    for k in (5.0, 6.0):  # unknown and zero covariance: the assumed sigmas, never a zero
        np.testing.assert_allclose(sig.loc[k], [ASSUMED_FIX_SIGMA_M[0], ASSUMED_FIX_SIGMA_M[0], ASSUMED_FIX_SIGMA_M[1]])
    text = (out / "conversion.md").read_text()
    assert "STATUS_NO_FIX" in text and "COVARIANCE_TYPE_UNKNOWN" in text and "1 fix(es) with a NaN" in text
    assert "/fix stops at 12.500 s" in text  # its last message (the 2-D fix, then dropped)
    assert "/imu: receive - header stamp [ms] (median, min, max): [5, 5, 5]" in text
    assert "/fix: receive - header stamp [ms] (median, min, max): [80, 80, 80]" in text
    # odometry: forward speed and its sigma from the covariance
    odo = pd.read_csv(out / "odometer.csv")
    np.testing.assert_allclose(odo["speed_mps"], 0.01 * np.arange(1, 201))
    assert yaml.safe_load((out / "dataset.yaml").read_text())["odometer"]["speed_sigma_mps"] == pytest.approx(0.02)
    # scans: the points of the ranges, in the sensor frame
    scans = rec.streams["lidar"]
    assert len(scans) == 99 and rep.counts["scans"] == 99
    pts, trel = scans.points(0)
    r = truth["ranges"]
    if scan_topic == "/scan":
        ang = -np.pi / 2 + np.arange(181) * np.pi / 180
        np.testing.assert_allclose(pts, np.column_stack([r * np.cos(ang), r * np.sin(ang), 0 * r]), atol=1e-5)
        # stamped at the first ray in ROS, at the last point in fgnav (t_rel_s <= 0)
        np.testing.assert_allclose(trel, (np.arange(181) - 180) * 1e-4, atol=1e-9)
        np.testing.assert_allclose(scans.t_s[0], 0.2 + 180 * 1e-4, atol=1e-9)
    else:
        np.testing.assert_allclose(pts, np.column_stack([r, -r, 0.5 * r]), atol=1e-5)
        # Ouster-style 't' [ns after the stamp]: the scan is timed at its last point, 18 ms after the stamp
        np.testing.assert_allclose(trel, (np.arange(181) - 180) * 1e-4, atol=1e-9)
        np.testing.assert_allclose(scans.t_s[0], 0.2 + 0.018, atol=1e-9)
        assert "per-point times from the field 't'" in (out / "conversion.md").read_text()


def test_receive_time_option_shifts_by_the_lag(tmp_path):
    bag = _bag_path(tmp_path, "mcap")
    write_small_bag(bag, "mcap")
    convert_rosbag(bag, tmp_path / "ds", BagTopics(imu="/imu", gnss="/fix"), time="receive")
    rec = read_dataset(tmp_path / "ds")
    np.testing.assert_allclose(rec.imu.t_s, np.arange(1, 2001) * 0.01 + IMU_LAG_NS * 1e-9, atol=1e-9)
    # the fix at t = 0 now lies after the first IMU sample (15 ms): kept
    np.testing.assert_allclose(rec.gnss.t_s[:4], np.array([0.0, 1.0, 2.0, 4.0]) + GNSS_LAG_NS * 1e-9, atol=1e-9)


def test_imu_noise_from_covariance(tmp_path):
    bag = _bag_path(tmp_path, "rosbag1")
    write_small_bag(bag, "rosbag1")
    convert_rosbag(bag, tmp_path / "ds", BagTopics(imu="/imu", gnss="/fix"))
    noise = yaml.safe_load((tmp_path / "ds" / "dataset.yaml").read_text())["imu"]["noise"]
    # per-sample sigma 1e-3 rad/s at 100 Hz -> 1e-4 rad/sqrt(s) = 0.34377 deg/sqrt(h)
    assert noise["gyro_arw_deg_per_sqrt_h"] == pytest.approx(np.degrees(1e-3 * 0.1) * 60, rel=1e-9)
    assert noise["accel_vrw_mps_per_sqrt_h"] == pytest.approx(1e-2 * 0.1 * 60, rel=1e-9)


def test_missing_topic_and_wrong_type_name_the_topic(tmp_path):
    bag = _bag_path(tmp_path, "mcap")
    write_small_bag(bag, "mcap")
    with pytest.raises(DataError, match="/nope .*not in the bag; it has: .*/fix"):
        convert_rosbag(bag, tmp_path / "a", BagTopics(imu="/nope"))
    with pytest.raises(DataError, match="/fix is sensor_msgs/msg/NavSatFix"):
        convert_rosbag(bag, tmp_path / "b", BagTopics(imu="/fix"))


def test_inspect_lists_counts_rates_spans(tmp_path, capsys):
    bag = _bag_path(tmp_path, "sqlite3")
    write_small_bag(bag, "sqlite3")
    table, info = inspect_bag(bag)
    t = table.set_index("topic")
    assert t.loc["/imu", "count"] == 2000 and t.loc["/fix", "count"] == 14
    assert t.loc["/imu", "rate_hz"] == pytest.approx(100.0)
    assert t.loc["/fix", "end_s"] - t.loc["/fix", "start_s"] == pytest.approx(12.5)
    assert t.loc["/fix", "receive_minus_header_ms"] == pytest.approx(80.0)
    assert main(["inspect", str(bag)]) == 0
    assert "sensor_msgs/NavSatFix" in capsys.readouterr().out


@pytest.mark.parametrize("msgtype", ["sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"])
def test_images_through_the_front_end(tmp_path, msgtype):
    """A textured image sliding 2 px per frame: tracks move by 2 px; CameraInfo gives camera.yaml."""
    rng = np.random.default_rng(1)
    base = (rng.random((240, 400)) * 255).astype(np.uint8)
    import cv2

    base = cv2.GaussianBlur(base, (5, 5), 1.5)
    bag = _bag_path(tmp_path, "mcap")
    with BagWriter(bag, "mcap") as w:
        for k in range(1, 401):
            h = T0 + k * 10_000_000
            w.write("/imu", "sensor_msgs/msg/Imu", h, w.imu(h, (0, 0, 0), (0, 0, G)))
        K = [300.0, 0, 160, 0, 300.0, 120, 0, 0, 1]
        for k in range(1, 11):
            h = T0 + k * 200_000_000
            w.write("/cam/info", "sensor_msgs/msg/CameraInfo", h, w.camera_info(h, 320, 240, K, [0, 0, 0, 0, 0]))
            img = base[:, 2 * k: 2 * k + 320]
            msg = w.compressed_image(h, img) if msgtype.endswith("CompressedImage") else w.image(h, img)
            w.write("/cam/image", msgtype, h, msg)
    settings = {"origin": {"lat_deg": 48.0, "lon_deg": 11.0, "h_m": 500.0}}
    rep = convert_rosbag(bag, tmp_path / "ds", BagTopics(imu="/imu", image="/cam/image", camera_info="/cam/info"),
                         settings=settings)
    rec = read_dataset(tmp_path / "ds")
    f = pd.read_csv(tmp_path / "ds" / "features.csv")
    assert rep.counts["camera frames"] == 10 and "camera" in rec.streams
    # a track's u moves by -2 px a frame (the window slides right over the texture)
    du = f.sort_values("t_s").groupby("track_id")["u_px"].diff().dropna()
    assert len(du) > 100
    assert np.median(du) == pytest.approx(-2.0, abs=0.05)
    cam = yaml.safe_load((tmp_path / "ds" / "camera.yaml").read_text())
    assert cam["intrinsics"]["fx_px"] == 300.0 and cam["image_size_px"] == [320, 240]


def _csv_reference(src: Path, dst: Path) -> dict:
    """car-s1-demo without its odometer (a bag of IMU + GNSS), and the settings a user would give."""
    dst.mkdir(parents=True)
    raw = yaml.safe_load((src / "dataset.yaml").read_text())
    raw.pop("odometer")
    raw.pop("truth")
    for f in ("imu.csv", "gnss.csv"):
        shutil.copy(src / f, dst / f)
    (dst / "dataset.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    return {"origin": raw["origin"], "imu": {"noise": raw["imu"]["noise"]}, "gnss": {
        "lever_arm_b_m": raw["gnss"]["lever_arm_b_m"], "rate_hz": raw["gnss"]["rate_hz"],
        "position_bias": raw["gnss"]["position_bias"]}}


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["mcap", "rosbag1"])
def test_round_trip_car_s1_demo(tmp_path, kind):
    """car-s1-demo -> bag -> fgnav convert rosbag -> fgnav run: the trajectory of the CSV dataset to 1 mm."""
    ref = tmp_path / "ref"
    settings = _csv_reference(ROOT / "data" / "car-s1-demo", ref)
    (tmp_path / "settings.yaml").write_text(yaml.safe_dump(settings))
    bag = _bag_path(tmp_path, kind)
    topics = dataset_to_bag(ref, bag, kind)
    assert main(["convert", "rosbag", str(bag), "--imu", topics["imu"], "--gnss", topics["gnss"],
                 "--gnss-velocity", topics["gnss_velocity"], "--settings", str(tmp_path / "settings.yaml"),
                 "--out", str(tmp_path / "conv")]) == 0
    for ds, out in ((ref, "out_ref"), (tmp_path / "conv", "out_bag")):
        assert main(["run", str(ds), "--out", str(tmp_path / out), "--no-plots", "-q"]) == 0
    a = pd.read_csv(tmp_path / "out_ref" / "trajectory.csv")
    b = pd.read_csv(tmp_path / "out_bag" / "trajectory.csv")
    assert len(a) == len(b) > 500
    np.testing.assert_allclose(b["t_s"], a["t_s"], atol=1e-6)
    assert np.abs(b[["e_m", "n_m", "u_m"]].to_numpy() - a[["e_m", "n_m", "u_m"]].to_numpy()).max() < 1e-3


def test_a_rosbag1_file_without_its_suffix_is_named(tmp_path):
    bag = _bag_path(tmp_path, "rosbag1")
    write_small_bag(bag, "rosbag1")
    bare = tmp_path / "recording"
    bag.rename(bare)
    with pytest.raises(DataError, match="rosbag 1 file without the .bag suffix.*rename it to NAME.bag"):
        inspect_bag(bare)


def test_twist_stamped_odometry_and_gnss_velocity_without_covariance(tmp_path):
    """TwistStamped carries no covariance: the assumed sigmas are used and reported."""
    from fgnav.io.formats.rosbag_convert import ASSUMED_ODO_SIGMA_MPS, ASSUMED_VEL_SIGMA_MPS

    bag = _bag_path(tmp_path, "rosbag1")
    with BagWriter(bag, "rosbag1") as w:
        for k in range(1, 1001):
            h = T0 + k * 10_000_000
            w.write("/imu", "sensor_msgs/msg/Imu", h, w.imu(h, (0, 0, 0), (0, 0, G)))
        for k in range(11):
            h = T0 + k * 10**9
            w.write("/fix", "sensor_msgs/msg/NavSatFix", h, w.fix(h, 48.1, 11.5, 520.0, np.diag([0.25, 0.25, 1.0])))
            w.write("/vel", "geometry_msgs/msg/TwistStamped", h, w.twist(h, (1.0, 2.0, 0.5)))
        for k in range(1, 101):
            h = T0 + k * 100_000_000
            w.write("/wheel", "geometry_msgs/msg/TwistStamped", h, w.twist(h, (3.0, 0.0, 0.0)))
    rep = convert_rosbag(bag, tmp_path / "ds", BagTopics(imu="/imu", gnss="/fix", gnss_velocity="/vel", odometry="/wheel"))
    rec = read_dataset(tmp_path / "ds")
    np.testing.assert_allclose(rec.gnss.vel_enu_mps, np.tile([1.0, 2.0, 0.5], (len(rec.gnss), 1)))
    np.testing.assert_allclose(rec.gnss.sigma_vel_enu_mps, ASSUMED_VEL_SIGMA_MPS)
    cfg = yaml.safe_load((tmp_path / "ds" / "dataset.yaml").read_text())
    assert cfg["odometer"]["speed_sigma_mps"] == ASSUMED_ODO_SIGMA_MPS
    assert any("zero or unknown" in a for a in rep.assumptions)
