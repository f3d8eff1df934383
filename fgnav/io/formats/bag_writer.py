"""Writing ROS bags with ``rosbags`` (rosbag 1, rosbag 2 sqlite3 / mcap): the messages fgnav reads.

Used by the tests (small bags with awkward cases) and by ``tools/dataset_to_rosbag.py`` (a dataset
into a bag, for the round trip ``dataset -> bag -> fgnav convert rosbag -> dataset``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

KINDS = ("rosbag1", "sqlite3", "mcap")
NS = 1_000_000_000


class BagWriter:
    """``with BagWriter(path, kind) as w: w.write(topic, msgtype, receive_ns, msg)``; ``w.msg(...)`` builds messages."""

    def __init__(self, path, kind: str = "mcap"):
        from rosbags.typesys import Stores, get_typestore

        if kind not in KINDS:
            raise ValueError(f"bag kind {kind!r}: one of {KINDS}")
        self.path, self.kind = Path(path), kind
        if kind == "rosbag1" and self.path.suffix != ".bag":
            raise ValueError(f"{path}: a rosbag 1 file must be named *.bag (readers tell the kinds apart by it)")
        self.ros1 = kind == "rosbag1"
        self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        self._cons: dict[str, object] = {}
        self._seq = 0

    def __enter__(self) -> BagWriter:
        if self.ros1:
            from rosbags.rosbag1 import Writer

            self._w = Writer(self.path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if self.kind == "mcap" else StoragePlugin.SQLITE3
            self._w = Writer(self.path, version=9, storage_plugin=plugin)
        self._w.open()
        return self

    def __exit__(self, *exc) -> None:
        self._w.close()

    def write(self, topic: str, msgtype: str, receive_ns: int, msg) -> None:
        if topic not in self._cons:
            self._cons[topic] = self._w.add_connection(topic, msgtype, typestore=self.store)
        data = (self.store.serialize_ros1 if self.ros1 else self.store.serialize_cdr)(msg, msgtype)
        self._w.write(self._cons[topic], int(receive_ns), data)

    # --- message builders ------------------------------------------------------------------------
    def _t(self, name):
        return self.store.types[name]

    def header(self, stamp_ns: int, frame_id: str = "base_link"):
        T = self._t("builtin_interfaces/msg/Time")
        st = T(sec=int(stamp_ns // NS), nanosec=int(stamp_ns % NS))
        H = self._t("std_msgs/msg/Header")
        self._seq += 1
        return H(seq=self._seq, stamp=st, frame_id=frame_id) if self.ros1 else H(stamp=st, frame_id=frame_id)

    def _vec(self, v):
        return self._t("geometry_msgs/msg/Vector3")(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def imu(self, stamp_ns, gyro_radps, accel_mps2, var_gyro=0.0, var_accel=0.0):
        Q = self._t("geometry_msgs/msg/Quaternion")
        cov = np.zeros(9)
        cov[0] = -1.0  # orientation not estimated (REP-145)
        return self._t("sensor_msgs/msg/Imu")(
            header=self.header(stamp_ns, "imu_link"), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=cov,
            angular_velocity=self._vec(gyro_radps), angular_velocity_covariance=np.diag([var_gyro] * 3).ravel().astype(float),
            linear_acceleration=self._vec(accel_mps2),
            linear_acceleration_covariance=np.diag([var_accel] * 3).ravel().astype(float))

    def fix(self, stamp_ns, lat_deg, lon_deg, h_m, cov_enu_m2=None, cov_type: int = 2, status: int = 0):
        S = self._t("sensor_msgs/msg/NavSatStatus")
        cov = np.zeros(9) if cov_enu_m2 is None else np.asarray(cov_enu_m2, float).reshape(9)
        return self._t("sensor_msgs/msg/NavSatFix")(
            header=self.header(stamp_ns, "gps"), status=S(status=int(status), service=1), latitude=float(lat_deg),
            longitude=float(lon_deg), altitude=float(h_m), position_covariance=cov, position_covariance_type=int(cov_type))

    def twist_cov(self, stamp_ns, v, var=(0.0, 0.0, 0.0)):
        cov = np.zeros(36)
        cov[[0, 7, 14]] = var
        tw = self._t("geometry_msgs/msg/Twist")(linear=self._vec(v), angular=self._vec((0, 0, 0)))
        twc = self._t("geometry_msgs/msg/TwistWithCovariance")(twist=tw, covariance=cov)
        return self._t("geometry_msgs/msg/TwistWithCovarianceStamped")(header=self.header(stamp_ns, "gps"), twist=twc)

    def twist(self, stamp_ns, v):
        tw = self._t("geometry_msgs/msg/Twist")(linear=self._vec(v), angular=self._vec((0, 0, 0)))
        return self._t("geometry_msgs/msg/TwistStamped")(header=self.header(stamp_ns), twist=tw)

    def odometry(self, stamp_ns, speed_mps, var=0.0):
        P = self._t("geometry_msgs/msg/Pose")(position=self._t("geometry_msgs/msg/Point")(x=0.0, y=0.0, z=0.0),
                                              orientation=self._t("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0))
        pc = self._t("geometry_msgs/msg/PoseWithCovariance")(pose=P, covariance=np.zeros(36))
        cov = np.zeros(36)
        cov[0] = var
        tw = self._t("geometry_msgs/msg/Twist")(linear=self._vec((speed_mps, 0, 0)), angular=self._vec((0, 0, 0)))
        twc = self._t("geometry_msgs/msg/TwistWithCovariance")(twist=tw, covariance=cov)
        return self._t("nav_msgs/msg/Odometry")(header=self.header(stamp_ns, "odom"), child_frame_id="base_link", pose=pc, twist=twc)

    def laser_scan(self, stamp_ns, ranges_m, angle_min=-np.pi / 2, angle_increment=np.pi / 180, time_increment=0.0):
        r = np.asarray(ranges_m, np.float32)
        return self._t("sensor_msgs/msg/LaserScan")(
            header=self.header(stamp_ns, "laser"), angle_min=float(angle_min), angle_max=float(angle_min + (len(r) - 1) * angle_increment),
            angle_increment=float(angle_increment), time_increment=float(time_increment), scan_time=0.1, range_min=0.1,
            range_max=30.0, ranges=r, intensities=np.zeros(len(r), np.float32))

    def point_cloud(self, stamp_ns, xyz, extra_field: bool = True, t_ns=None):
        """A PointCloud2 with x, y, z float32 (an intensity field after them, to test offsets; with ``t_ns``, an
        Ouster-style uint32 ``t`` field of each point's nanoseconds after the stamp)."""
        F = self._t("sensor_msgs/msg/PointField")
        pts = np.asarray(xyz, np.float32)
        names = ["x", "y", "z"] + (["intensity"] if extra_field else []) + (["t"] if t_ns is not None else [])
        rec = np.zeros(len(pts), dtype=[(n, "<u4" if n == "t" else "<f4") for n in names])
        for i, n in enumerate("xyz"):
            rec[n] = pts[:, i]
        if t_ns is not None:
            rec["t"] = np.asarray(t_ns, np.uint32)
        fields = [F(name=n, offset=4 * i, datatype=6 if n == "t" else 7, count=1) for i, n in enumerate(names)]
        step = 4 * len(names)
        return self._t("sensor_msgs/msg/PointCloud2")(
            header=self.header(stamp_ns, "lidar"), height=1, width=len(pts), fields=fields, is_bigendian=False,
            point_step=step, row_step=step * len(pts), data=np.frombuffer(rec.tobytes(), np.uint8), is_dense=True)

    def image(self, stamp_ns, grey_u8):
        g = np.ascontiguousarray(grey_u8, np.uint8)
        return self._t("sensor_msgs/msg/Image")(header=self.header(stamp_ns, "camera"), height=g.shape[0], width=g.shape[1],
                                                encoding="mono8", is_bigendian=0, step=g.shape[1], data=g.ravel())

    def compressed_image(self, stamp_ns, grey_u8):
        import cv2

        ok, buf = cv2.imencode(".png", np.asarray(grey_u8, np.uint8))
        return self._t("sensor_msgs/msg/CompressedImage")(header=self.header(stamp_ns, "camera"), format="png",
                                                          data=buf.ravel().astype(np.uint8))

    def camera_info(self, stamp_ns, width, height, K, D, model="plumb_bob"):
        ROI = self._t("sensor_msgs/msg/RegionOfInterest")
        roi = ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        K = np.asarray(K, float).reshape(9)
        P = np.zeros(12)
        arrays = {"d": np.asarray(D, float), "k": K, "r": np.eye(3).ravel(), "p": P}
        if self.ros1:
            arrays = {k.upper(): v for k, v in arrays.items()}
        return self._t("sensor_msgs/msg/CameraInfo")(header=self.header(stamp_ns, "camera"), height=int(height), width=int(width),
                                                     distortion_model=model, binning_x=0, binning_y=0, roi=roi, **arrays)


def dataset_to_bag(dataset, bag_path, kind: str = "mcap", base_unix_s: int = 1_700_000_000) -> dict:
    """Write a dataset's IMU and GNSS (fix + ENU velocity) into a bag (other streams are not written).

    Stamps are ``base_unix_s + t_s`` (header and receive time alike), so ``fgnav convert rosbag`` gives
    the same ``t_s`` back. IMU white noise goes into the message covariances (per-sample variance
    ``density^2 / dt``), GNSS sigmas into ``position_covariance`` (``COVARIANCE_TYPE_DIAGONAL_KNOWN``).
    Returns the topic names written.
    """
    from ..dataset import read_dataset

    rec = read_dataset(dataset, with_truth=False)
    base = int(base_unix_s) * NS
    to_ns = lambda t: base + int(round(float(t) * 1e9))  # noqa: E731
    topics = {"imu": "/imu/data", "gnss": "/gnss/fix", "gnss_velocity": "/gnss/fix_velocity"}
    noise = rec.config.imu.noise
    dt = 1.0 / rec.config.imu.rate_hz
    var_w, var_a = noise.gyro_white_radps_sqrt_hz ** 2 / dt, noise.accel_white_mps2_sqrt_hz ** 2 / dt
    imu_raw = rec.imu  # in the body frame after read_dataset (axes applied)
    with BagWriter(bag_path, kind) as w:
        for k in range(len(imu_raw.t_s)):
            s = to_ns(imu_raw.t_s[k])
            w.write(topics["imu"], "sensor_msgs/msg/Imu", s, w.imu(s, imu_raw.gyro_radps[k], imu_raw.accel_mps2[k], var_w, var_a))
        g = rec.gnss
        if g is not None:
            for k in range(len(g.t_s)):
                s = to_ns(g.t_s[k])
                w.write(topics["gnss"], "sensor_msgs/msg/NavSatFix", s,
                        w.fix(s, g.lat_deg[k], g.lon_deg[k], g.h_m[k], np.diag(g.sigma_enu_m[k] ** 2)))
                if g.vel_enu_mps is not None:
                    w.write(topics["gnss_velocity"], "geometry_msgs/msg/TwistWithCovarianceStamped", s,
                            w.twist_cov(s, np.nan_to_num(g.vel_enu_mps[k]), g.sigma_vel_enu_mps[k] ** 2))
    if rec.gnss is None or rec.gnss.vel_enu_mps is None:
        topics.pop("gnss_velocity")
    return topics
