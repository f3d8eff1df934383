"""ROS bags (rosbag 1, rosbag 2 with sqlite3 or mcap storage) read through ``rosbags`` (no ROS install).

This module opens bags, lists their topics (``fgnav inspect``) and turns each supported message type
into numpy arrays; :mod:`fgnav.io.formats.rosbag_convert` makes a dataset of them.

Time: every message has two stamps, the time it was written to the bag (*receive* time) and, for
stamped messages, ``header.stamp`` (the driver's measurement time). Both are kept as integer
nanoseconds; the converter chooses one and reports their offset.

Message types and what is taken from them (ROS REP-103 frames: body x forward, y left, z up; ENU;
SI units):

- ``sensor_msgs/Imu``: ``angular_velocity`` [rad/s], ``linear_acceleration`` [m/s^2] (specific force),
  the diagonals of their covariances; ``orientation`` is not used;
- ``sensor_msgs/NavSatFix``: latitude, longitude [deg], altitude above the WGS84 ellipsoid [m],
  ``status.status`` (-1 no fix, 0 fix, 1 SBAS, 2 GBAS), ``position_covariance`` (ENU, row-major [m^2])
  and ``position_covariance_type`` (0 unknown, 1 approximated, 2 diagonal known, 3 known);
- ``geometry_msgs/TwistStamped``, ``TwistWithCovarianceStamped``, ``nav_msgs/Odometry``: linear
  velocity (and its covariance diagonal): a forward speed (wheel odometry, ``twist.linear.x`` in the
  child/body frame) or an ENU velocity (a GNSS receiver's ``fix_velocity``);
- ``sensor_msgs/LaserScan``, ``sensor_msgs/PointCloud2``: points in the sensor frame [m];
- ``sensor_msgs/Image``, ``sensor_msgs/CompressedImage``: grey images (OpenCV), ``sensor_msgs/CameraInfo``.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ...errors import DataError

IMU_TYPES = ("sensor_msgs/msg/Imu",)
FIX_TYPES = ("sensor_msgs/msg/NavSatFix",)
TWIST_TYPES = ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/TwistWithCovarianceStamped", "nav_msgs/msg/Odometry")
SCAN_TYPES = ("sensor_msgs/msg/LaserScan", "sensor_msgs/msg/PointCloud2")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)


def _bag_path(path) -> Path:
    """A rosbag 1 file, or a rosbag 2 folder (a ``.db3`` / ``.mcap`` file inside one is taken as its folder)."""
    p = Path(path)
    if not p.exists():
        raise DataError(p, "bag not found")
    if p.is_file() and p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").is_file():
        return p.parent
    if p.is_file() and p.suffix != ".bag":
        head = p.open("rb").read(13)
        what = "a rosbag 1 file without the .bag suffix" if head.startswith(b"#ROSBAG V2.0") else \
            "neither a rosbag 1 file (NAME.bag) nor a rosbag 2 folder"
        raise DataError(p, f"{what}: rosbags tells the kinds apart by the name; rename it to NAME.bag")
    if p.is_dir() and not (p / "metadata.yaml").is_file():
        raise DataError(p, "a rosbag 2 folder needs metadata.yaml (a bare .mcap or .db3 file cannot be read without it)")
    return p


class Bag:
    """An open bag (context manager); ``messages(topics)`` yields ``(topic, msgtype, receive_ns, msg)``."""

    def __init__(self, path):
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore

        self.path = _bag_path(path)
        self._errors = (AnyReaderError,)
        try:
            # the default store serves rosbag 2 files written without message definitions
            self._reader = AnyReader([self.path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        except AnyReaderError as exc:
            raise DataError(self.path, f"not a readable rosbag: {exc}") from None

    def __enter__(self) -> Bag:
        try:
            self._reader.open()
        except self._errors as exc:
            raise DataError(self.path, f"not a readable rosbag: {exc}") from None
        return self

    def __exit__(self, *exc) -> None:
        self._reader.close()

    @property
    def kind(self) -> str:
        """``rosbag1``, ``rosbag2 (sqlite3)`` or ``rosbag2 (mcap)``."""
        if self.path.is_file():
            return "rosbag1"
        return "rosbag2 (mcap)" if any(self.path.glob("*.mcap")) else "rosbag2 (sqlite3)"

    def topics(self) -> dict[str, tuple[str, int]]:
        """Topic -> (message type, message count)."""
        return {t: (i.msgtype, i.msgcount) for t, i in self._reader.topics.items()}

    def receive_times(self, decode_first: dict[str, int]) -> Iterator[tuple[str, int, object | None]]:
        """``(topic, receive_ns, msg)`` of every message; ``msg`` is decoded only for the first
        ``decode_first[topic]`` messages of a topic (``None`` after: counting needs no decoding)."""
        left = dict(decode_first)
        for con, t_ns, raw in self._reader.messages():
            msg = None
            if left.get(con.topic, 0) > 0:
                left[con.topic] -= 1
                try:
                    msg = self._reader.deserialize(raw, con.msgtype)
                except self._errors as exc:
                    raise DataError(self.path, f"message on {con.topic} cannot be decoded as {con.msgtype}: {exc}") from None
            yield con.topic, int(t_ns), msg

    def messages(self, topics) -> Iterator[tuple[str, str, int, object]]:
        want = set(topics)
        cons = [c for c in self._reader.connections if c.topic in want]
        for con, t_ns, raw in self._reader.messages(connections=cons):
            try:
                msg = self._reader.deserialize(raw, con.msgtype)
            except self._errors as exc:
                raise DataError(self.path, f"message on {con.topic} at receive time {t_ns} ns cannot be decoded as "
                                f"{con.msgtype}: {exc}") from None
            yield con.topic, con.msgtype, int(t_ns), msg


def stamp_ns(msg) -> int:
    """``header.stamp`` of a stamped message in integer nanoseconds (0 when the driver left it unset)."""
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def inspect_bag(path) -> tuple[pd.DataFrame, dict]:
    """Topics of a bag: type, count, receive-time span and mean rate; plus the bag's kind and span.

    The rate is ``(count - 1) / span`` of the receive times (what a user sees in ``ros2 bag info``);
    the header stamps of the first 500 messages of each type fgnav converts are decoded, and their
    median offset from the receive time is shown.
    """
    rows = []
    with Bag(path) as bag:
        topics = bag.topics()
        first: dict[str, list] = {t: [] for t in topics}
        offsets: dict[str, list] = {t: [] for t in topics}
        stamped = {t for t, (ty, _) in topics.items() if ty in IMU_TYPES + FIX_TYPES + TWIST_TYPES + SCAN_TYPES + IMAGE_TYPES}
        for topic, t_ns, msg in bag.receive_times({t: 500 for t in stamped}):
            first[topic].append(t_ns)
            if msg is not None:
                offsets[topic].append(t_ns - stamp_ns(msg))
        t0 = min((min(v) for v in first.values() if v), default=0)
        for topic, (ty, n) in sorted(topics.items()):
            t = np.asarray(first[topic], np.int64)
            span = (t.max() - t.min()) * 1e-9 if len(t) else 0.0
            off = np.asarray(offsets[topic], float) * 1e-9
            rows.append({
                "topic": topic, "type": ty.replace("/msg/", "/"), "count": int(n),
                "rate_hz": (len(t) - 1) / span if span > 0 else float("nan"),
                "start_s": (t.min() - t0) * 1e-9 if len(t) else float("nan"),
                "end_s": (t.max() - t0) * 1e-9 if len(t) else float("nan"),
                "receive_minus_header_ms": float(np.median(off)) * 1e3 if len(off) else float("nan"),
                "converted_as": _role(ty),
            })
        info = {"kind": bag.kind, "path": str(bag.path), "start_unix_s": t0 * 1e-9}
    return pd.DataFrame(rows), info


def _role(msgtype: str) -> str:
    for names, role in ((IMU_TYPES, "--imu"), (FIX_TYPES, "--gnss"), (TWIST_TYPES, "--odometry / --gnss-velocity"),
                        (SCAN_TYPES, "--scan"), (IMAGE_TYPES, "--image"), (INFO_TYPES, "--camera-info")):
        if msgtype in names:
            return role
    return ""


def format_inspection(table: pd.DataFrame, info: dict) -> str:
    """The table of :func:`inspect_bag` as text."""
    lines = [f"{info['path']}: {info['kind']}, starts at Unix time {info['start_unix_s']:.3f} s (receive time)"]
    w = max([len(t) for t in table["topic"]] + [5])
    wt = max([len(t) for t in table["type"]] + [4])
    lines.append(f"{'topic':{w}s}  {'type':{wt}s}  {'count':>7s}  {'rate Hz':>8s}  {'start s':>8s}  {'end s':>8s}  "
                 f"{'recv-hdr ms':>11s}  convert with")
    for r in table.itertuples():
        lines.append(f"{r.topic:{w}s}  {r.type:{wt}s}  {r.count:7d}  {r.rate_hz:8.2f}  {r.start_s:8.2f}  {r.end_s:8.2f}  "
                     f"{r.receive_minus_header_ms:11.2f}  {r.converted_as}")
    return "\n".join(lines)


# --- message contents ------------------------------------------------------------------------------

def imu_row(msg) -> list[float]:
    """gyro x y z [rad/s], accel x y z [m/s^2], gyro and accel covariance diagonals (6 values)."""
    w, a = msg.angular_velocity, msg.linear_acceleration
    cw, ca = msg.angular_velocity_covariance, msg.linear_acceleration_covariance
    return [w.x, w.y, w.z, a.x, a.y, a.z, cw[0], cw[4], cw[8], ca[0], ca[4], ca[8]]


def fix_row(msg) -> list[float]:
    """lat, lon, alt, status, covariance type, the 9 covariance entries (ENU row-major)."""
    return [msg.latitude, msg.longitude, msg.altitude, float(msg.status.status), float(msg.position_covariance_type),
            *[float(c) for c in msg.position_covariance]]


def twist_row(msgtype: str, msg) -> list[float]:
    """Linear velocity x, y, z and its covariance diagonal (NaN where the message has none)."""
    if msgtype == "nav_msgs/msg/Odometry":
        v, c = msg.twist.twist.linear, msg.twist.covariance
    elif msgtype == "geometry_msgs/msg/TwistWithCovarianceStamped":
        v, c = msg.twist.twist.linear, msg.twist.covariance
    else:
        v, c = msg.twist.linear, None
    cov = [np.nan] * 3 if c is None else [c[0], c[7], c[14]]
    return [v.x, v.y, v.z, *cov]


def laser_points(msg) -> tuple[np.ndarray, np.ndarray | None]:
    """Points (N, 3) of a LaserScan in its frame (z = 0) and each point's time after the first ray [s]."""
    r = np.asarray(msg.ranges, float)
    i = np.arange(len(r))
    ang = msg.angle_min + i * msg.angle_increment
    ok = np.isfinite(r) & (r >= msg.range_min) & (r <= msg.range_max)
    pts = np.column_stack([r * np.cos(ang), r * np.sin(ang), np.zeros(len(r))])[ok]
    t = (i * msg.time_increment)[ok] if msg.time_increment > 0 else None
    return pts, t


#: PointField datatypes -> numpy
_PF_DTYPES = {1: np.int8, 2: np.uint8, 3: np.int16, 4: np.uint16, 5: np.int32, 6: np.uint32, 7: np.float32, 8: np.float64}


#: per-point time fields of common lidar drivers -> (scale to seconds, relative to the header stamp?)
#: Velodyne ``time`` [s, float, from the sweep's stamp], Ouster ``t`` [ns, uint32, from the sweep's stamp],
#: Hesai/Livox-style ``timestamp`` [s, float64, absolute]
POINT_TIME_FIELDS = {"time": (1.0, True), "t": (1e-9, True), "timestamp": (1.0, False)}


def cloud_points(msg) -> tuple[np.ndarray, np.ndarray | None, str | None]:
    """x, y, z (N, 3) of a PointCloud2 (any point layout, NaN points dropped), via a numpy record view,
    with each point's time after the header stamp [s] when the cloud has one of :data:`POINT_TIME_FIELDS`
    (and the name of that field)."""
    fields = {f.name: f for f in msg.fields}
    missing = [c for c in "xyz" if c not in fields]
    if missing:
        raise ValueError(f"PointCloud2 without field(s) {missing}")
    tname = next((n for n in POINT_TIME_FIELDS if n in fields), None)
    names = list("xyz") + ([tname] if tname else [])
    endian = ">" if msg.is_bigendian else "<"
    dt = np.dtype({"names": names, "formats": [np.dtype(_PF_DTYPES[fields[c].datatype]).newbyteorder(endian) for c in names],
                   "offsets": [fields[c].offset for c in names], "itemsize": msg.point_step})
    n = msg.width * msg.height
    buf = np.asarray(msg.data, np.uint8)
    if msg.height > 1 and msg.row_step != msg.width * msg.point_step:
        buf = buf.reshape(msg.height, msg.row_step)[:, : msg.width * msg.point_step].ravel()
    rec = np.frombuffer(buf.tobytes(), dtype=dt, count=n)
    pts = np.column_stack([rec["x"], rec["y"], rec["z"]]).astype(float)
    ok = np.isfinite(pts).all(axis=1)
    if tname is None:
        return pts[ok], None, None
    scale, relative = POINT_TIME_FIELDS[tname]
    t = rec[tname].astype(float) * scale
    if not relative:
        t = t - stamp_ns(msg) * 1e-9
    return pts[ok], t[ok], tname


def image_grey(msgtype: str, msg) -> np.ndarray:
    """A grey uint8 image from ``Image`` (mono8/16, rgb8, bgr8, rgba8, bgra8, bayer_*) or ``CompressedImage``."""
    import cv2

    data = np.asarray(msg.data, np.uint8)
    if msgtype == "sensor_msgs/msg/CompressedImage":
        img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise ValueError(f"cannot decode compressed image ({msg.format})")
        return img
    enc = msg.encoding.lower()
    h, w, step = msg.height, msg.width, msg.step
    rows = data[: h * step].reshape(h, step)
    if enc in ("mono8", "8uc1"):
        return rows[:, :w].copy()
    if enc in ("mono16", "16uc1"):
        v = rows[:, : 2 * w].copy().view(">u2" if msg.is_bigendian else "<u2")
        return (v >> 8).astype(np.uint8)
    chans = {"rgb8": (3, cv2.COLOR_RGB2GRAY), "bgr8": (3, cv2.COLOR_BGR2GRAY), "rgba8": (4, cv2.COLOR_RGBA2GRAY),
             "bgra8": (4, cv2.COLOR_BGRA2GRAY)}
    if enc in chans:
        c, code = chans[enc]
        return cv2.cvtColor(rows[:, : c * w].reshape(h, w, c), code)
    bayer = {"bayer_rggb8": cv2.COLOR_BayerRG2GRAY, "bayer_bggr8": cv2.COLOR_BayerBG2GRAY,
             "bayer_gbrg8": cv2.COLOR_BayerGB2GRAY, "bayer_grbg8": cv2.COLOR_BayerGR2GRAY}
    if enc in bayer:
        return cv2.cvtColor(rows[:, :w].copy(), bayer[enc])
    raise ValueError(f"image encoding {msg.encoding!r} not supported (mono8, mono16, rgb8, bgr8, rgba8, bgra8, bayer_*8)")


def camera_info(msg) -> dict:
    """``sensor_msgs/CameraInfo`` as a ``camera.yaml`` dict (intrinsics and distortion; extrinsics not in the message).

    Field names differ between ROS 1 (``K``, ``D``) and ROS 2 (``k``, ``d``); the message's fields are
    read as a dict with lower-cased names.
    """
    d = {f.name.lower(): getattr(msg, f.name) for f in dataclasses.fields(msg)}
    K = np.asarray(d["k"], float).reshape(3, 3)
    D = [float(x) for x in d["d"]]
    model = d["distortion_model"]
    if model in ("plumb_bob", "rational_polynomial") and any(D):
        dist = {"model": "radtan", "coefficients": D[:5]}
    elif model in ("equidistant", "fisheye") and any(D):
        dist = {"model": "fisheye", "coefficients": D[:4]}
    else:
        dist = {"model": "none", "coefficients": []}
    return {"image_size_px": [int(d["width"]), int(d["height"])],
            "intrinsics": {"fx_px": float(K[0, 0]), "fy_px": float(K[1, 1]), "cx_px": float(K[0, 2]),
                           "cy_px": float(K[1, 2]), "skew_px": float(K[0, 1])},
            "distortion": dist, "distortion_model_ros": model}


@dataclass
class Series:
    """One topic's rows: receive and header stamps [ns] and a float row per message."""

    topic: str
    msgtype: str
    receive_ns: list
    header_ns: list
    rows: list

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (np.asarray(self.receive_ns, np.int64), np.asarray(self.header_ns, np.int64),
                np.asarray(self.rows, float).reshape(len(self.rows), -1))
