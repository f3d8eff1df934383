"""A ROS bag (rosbag 1, rosbag 2 sqlite3 / mcap) into a fgnav dataset (``fgnav convert rosbag``).

Assumptions, all written to ``conversion.md``:

- frames: ROS REP-103/105: IMU axes are the body's (x forward, y left, z up: ``imu.axes: FLU``),
  GNSS velocity is ENU, wheel odometry speed is ``twist.linear.x`` of the body/child frame;
- time: ``t_s = stamp - T0``, ``T0`` the first used stamp floored to a whole second (Unix time in the
  report); the stamp is ``header.stamp`` by default (``time="receive"``: the bag's receive time); the
  offset ``receive - header`` of every topic is reported (median, range);
- covariances: a zero or unknown one (``COVARIANCE_TYPE_UNKNOWN``, zeros, ``-1``) is never taken as a
  precise measurement: an assumed sigma replaces it and the report says so; GNSS correlations
  (off-diagonal terms) are dropped, ``gnss.csv`` has none (their largest value is reported);
- ``NavSatFix`` with ``status = -1`` (no fix) is dropped.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ...errors import DataError
from ..converters.report import ConversionReport
from .common import ASSUMED_MEMS_NOISE, finish, gnss_stream, sigma_from_covariance
from .rosbag import (
    FIX_TYPES,
    IMAGE_TYPES,
    IMU_TYPES,
    INFO_TYPES,
    SCAN_TYPES,
    TWIST_TYPES,
    Bag,
    Series,
    camera_info,
    cloud_points,
    fix_row,
    image_grey,
    imu_row,
    laser_points,
    stamp_ns,
    twist_row,
)

NS = 1_000_000_000
#: NavSatFix position sigma assumed without a usable covariance: horizontal per axis, vertical [m]
ASSUMED_FIX_SIGMA_M = (3.0, 6.0)
ASSUMED_VEL_SIGMA_MPS = 0.1
ASSUMED_ODO_SIGMA_MPS = 0.05


@dataclass
class BagTopics:
    """Which topic is which sensor (``None``: not converted)."""

    imu: str
    gnss: str | None = None
    gnss_velocity: str | None = None
    odometry: str | None = None
    scan: str | None = None
    image: str | None = None
    camera_info: str | None = None

    def roles(self) -> dict[str, tuple[str, tuple]]:
        """Role -> (topic, message types allowed) of the topics given."""
        given = {"imu": (self.imu, IMU_TYPES), "gnss": (self.gnss, FIX_TYPES),
                 "gnss_velocity": (self.gnss_velocity, TWIST_TYPES), "odometry": (self.odometry, TWIST_TYPES),
                 "scan": (self.scan, SCAN_TYPES), "image": (self.image, IMAGE_TYPES),
                 "camera_info": (self.camera_info, INFO_TYPES)}
        return {r: v for r, v in given.items() if v[0]}


@dataclass
class _Collected:
    series: dict = field(default_factory=dict)
    scans: list = field(default_factory=list)  # (receive_ns, header_ns, points, t_rel_s)
    frames: list = field(default_factory=list)  # (receive_ns, header_ns)
    info: dict | None = None
    skipped: dict = field(default_factory=dict)
    point_time_field: str | None = None


def _check_topics(bag: Bag, topics: BagTopics) -> dict[str, str]:
    have = bag.topics()
    role_of = {}
    for role, (topic, allowed) in topics.roles().items():
        if topic not in have:
            listing = ", ".join(f"{t} ({ty.replace('/msg/', '/')})" for t, (ty, _) in sorted(have.items()))
            raise DataError(bag.path, f"topic {topic} (--{role.replace('_', '-')}) is not in the bag; it has: {listing}")
        ty = have[topic][0]
        if ty not in allowed:
            raise DataError(bag.path, f"topic {topic} is {ty}, not one of {[a.replace('/msg/', '/') for a in allowed]} "
                            f"(--{role.replace('_', '-')})")
        if topic in role_of:
            raise DataError(bag.path, f"topic {topic} given for both --{role_of[topic]} and --{role}")
        role_of[topic] = role
    return role_of


def _collect(bag: Bag, role_of: dict[str, str], tracker) -> _Collected:
    c = _Collected()
    for topic, ty, t_ns, msg in bag.messages(role_of):
        role = role_of[topic]
        if role == "camera_info":
            if c.info is None:
                c.info = camera_info(msg)
            continue
        h = stamp_ns(msg)
        try:
            if role == "scan":
                if ty == "sensor_msgs/msg/LaserScan":
                    pts, trel = laser_points(msg)
                else:
                    pts, trel, tfield = cloud_points(msg)
                    c.point_time_field = c.point_time_field or tfield
                c.scans.append((t_ns, h, pts, trel))
                continue
            if role == "image":
                tracker.process(image_grey(ty, msg), float(len(c.frames)))
                c.frames.append((t_ns, h))
                continue
            row = {"imu": imu_row, "gnss": fix_row}.get(role)
            values = row(msg) if row else twist_row(ty, msg)
        except ValueError as exc:
            c.skipped.setdefault(topic, []).append(str(exc))
            continue
        s = c.series.setdefault(role, Series(topic, ty, [], [], []))
        s.receive_ns.append(t_ns)
        s.header_ns.append(h)
        s.rows.append(values)
    return c


def _choose_stamps(name: str, receive: np.ndarray, header: np.ndarray, use: str, rep: ConversionReport) -> np.ndarray:
    """The stamps of one topic (header or receive) and the report of their offset."""
    off_ms = (receive - header) * 1e-6
    if use == "header" and np.any(header == 0):
        rep.warnings.append(f"{name}: {int((header == 0).sum())} message(s) with an unset header stamp: receive time used for this topic")
        use = "receive"
    if len(off_ms):
        rep.figures[f"{name}: receive - header stamp [ms] (median, min, max)"] = [
            round(float(np.median(off_ms)), 3), round(float(off_ms.min()), 3), round(float(off_ms.max()), 3)]
    return header if use == "header" else receive


def _ordered(name: str, t_ns: np.ndarray, rep: ConversionReport) -> np.ndarray:
    """Indices that sort a topic by its stamps, duplicates (the later copies) dropped and reported."""
    order = np.argsort(t_ns, kind="stable")
    ts = t_ns[order]
    keep = np.r_[True, np.diff(ts) > 0]
    if (~keep).any():
        rep.warnings.append(f"{name}: {int((~keep).sum())} message(s) with a repeated stamp dropped")
    if np.any(np.diff(t_ns) < 0):
        rep.findings.append(f"{name}: stamps not in the bag's order at {int((np.diff(t_ns) < 0).sum())} place(s); sorted")
    return order[keep]


def _imu(s: Series, t_s: np.ndarray, rep: ConversionReport) -> tuple[pd.DataFrame, dict]:
    _, _, a = s.arrays()
    dt = float(np.median(np.diff(t_s)))
    tab = pd.DataFrame({"t_s": t_s, "wx_radps": a[:, 0], "wy_radps": a[:, 1], "wz_radps": a[:, 2],
                        "ax_mps2": a[:, 3], "ay_mps2": a[:, 4], "az_mps2": a[:, 5]})
    noise = dict(ASSUMED_MEMS_NOISE)
    var_w, var_a = np.median(a[:, 6:9]), np.median(a[:, 9:12])
    if var_w > 0 and var_a > 0:
        # per-sample variance sigma^2 of a rate sampled every dt -> white-noise density sigma*sqrt(dt)
        noise["gyro_arw_deg_per_sqrt_h"] = float(f"{np.sqrt(var_w * dt) * np.degrees(1.0) * 60.0:.9g}")
        noise["accel_vrw_mps_per_sqrt_h"] = float(f"{np.sqrt(var_a * dt) * 60.0:.9g}")
        rep.findings.append(f"{s.topic}: IMU white noise from the message covariances (median diagonal "
                            f"{var_w:.3g} (rad/s)^2, {var_a:.3g} (m/s^2)^2 at {1 / dt:.4g} Hz): ARW "
                            f"{noise['gyro_arw_deg_per_sqrt_h']:.4g} deg/sqrt(h), VRW {noise['accel_vrw_mps_per_sqrt_h']:.4g} m/s/sqrt(h)")
        rep.assumptions.append("IMU bias model not in the messages: consumer-MEMS figures assumed "
                               f"{ {k: v for k, v in ASSUMED_MEMS_NOISE.items() if 'bias' in k} }")
    else:
        rep.assumptions.append(f"{s.topic}: IMU covariances zero or unknown: consumer-MEMS noise assumed {ASSUMED_MEMS_NOISE}")
    rep.assumptions.append(f"{s.topic}: IMU axes are the body's, ROS REP-103 (x forward, y left, z up): imu.axes FLU; "
                           "orientation fields are not used")
    section = {"file": "imu.csv", "format": "rate", "rate_hz": float(round(1.0 / dt, 6)), "axes": "FLU", "noise": noise}
    return tab, section


def _gnss(s: Series, t_s: np.ndarray, vel: tuple | None, rep: ConversionReport, fix_sigma_m) -> tuple:
    _, _, a = s.arrays()
    status, ctype = a[:, 3].astype(int), a[:, 4].astype(int)
    ok = status >= 0
    if (~ok).any():
        rep.findings.append(f"{s.topic}: {int((~ok).sum())} fix(es) with status -1 (STATUS_NO_FIX) dropped")
    finite = np.isfinite(a[:, :3]).all(axis=1)
    if (ok & ~finite).any():
        rep.findings.append(f"{s.topic}: {int((ok & ~finite).sum())} fix(es) with a NaN latitude, longitude or altitude "
                            "(a 2-D fix without altitude) dropped")
    ok &= finite
    a, t_s, status, ctype = a[ok], t_s[ok], status[ok], ctype[ok]
    if not len(a):
        raise DataError(s.topic, "no NavSatFix with a fix (every status is -1)")
    cov = a[:, 5:14].reshape(-1, 3, 3)
    var = np.stack([cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2]], axis=1)
    var[ctype == 0] = 0.0  # COVARIANCE_TYPE_UNKNOWN: whatever is there is not a covariance
    n_unknown = int((ctype == 0).sum())
    if n_unknown:
        rep.findings.append(f"{s.topic}: {n_unknown} fix(es) with COVARIANCE_TYPE_UNKNOWN")
    sig = np.column_stack([sigma_from_covariance(var[:, i], f"{s.topic} {ax} position", rep, fb)[0]
                           for i, (ax, fb) in enumerate((("east", fix_sigma_m[0]), ("north", fix_sigma_m[0]),
                                                         ("up", fix_sigma_m[1])))])
    d = np.sqrt(np.maximum(var, 1e-300))
    rho = np.abs(np.stack([cov[:, 0, 1] / (d[:, 0] * d[:, 1]), cov[:, 0, 2] / (d[:, 0] * d[:, 2]),
                           cov[:, 1, 2] / (d[:, 1] * d[:, 2])], axis=1))
    rho = rho[np.all(var > 0, axis=1)]
    if len(rho) and np.nanmax(rho) > 0:
        rep.assumptions.append(f"{s.topic}: position correlations dropped (gnss.csv holds sigmas only); largest |rho| "
                               f"{float(np.nanmax(rho)):.3f}")
    rep.figures[f"{s.topic}: covariance types (0 unknown, 1 approximated, 2 diagonal, 3 known)"] = {
        int(k): int(v) for k, v in zip(*np.unique(ctype, return_counts=True), strict=False)}
    v = sv = None
    if vel is not None:
        t_v, va, vtopic = vel
        j = np.searchsorted(t_v, t_s)
        j = np.clip(j, 0, len(t_v) - 1)
        jm = np.clip(j - 1, 0, len(t_v) - 1)
        j = np.where(np.abs(t_v[jm] - t_s) < np.abs(t_v[j] - t_s), jm, j)
        match = np.abs(t_v[j] - t_s) <= 1e-3
        if match.all():
            v = va[j, :3]
            var_v = va[j, 3:6]
            sh = sigma_from_covariance(np.sqrt(np.nan_to_num(var_v[:, 0]) * np.nan_to_num(var_v[:, 1])),
                                       f"{vtopic} horizontal velocity", rep, ASSUMED_VEL_SIGMA_MPS)[0]
            su = sigma_from_covariance(np.nan_to_num(var_v[:, 2]), f"{vtopic} vertical velocity", rep, ASSUMED_VEL_SIGMA_MPS)[0]
            sv = np.column_stack([sh, sh, su])
            rep.assumptions.append(f"{vtopic}: velocity taken as ENU (as a receiver's fix_velocity), joined to the fixes by stamp")
        else:
            rep.warnings.append(f"{vtopic}: only {int(match.sum())} of {len(match)} fixes have a velocity with the same "
                                "stamp (within 1 ms): GNSS velocity not written")
    return gnss_stream(t_s, a[:, 0], a[:, 1], a[:, 2], sig, v, sv, quality=status), {"file": "gnss.csv"}


def _odometer(s: Series, t_s: np.ndarray, rep: ConversionReport) -> tuple[pd.DataFrame, dict]:
    _, _, a = s.arrays()
    var = np.nan_to_num(a[:, 3])
    sig = float(np.sqrt(np.median(var))) if np.median(var) > 0 else ASSUMED_ODO_SIGMA_MPS
    if not np.median(var) > 0:
        rep.assumptions.append(f"{s.topic}: speed covariance zero or absent: speed_sigma_mps {ASSUMED_ODO_SIGMA_MPS} assumed")
    rep.assumptions.append(f"{s.topic} ({s.msgtype.replace('/msg/', '/')}): forward speed = linear.x of the body frame; "
                           "odometer lever arm [0, 0, 0] and mounting angles 0 assumed (give them with --settings)")
    dt = float(np.median(np.diff(t_s)))
    return (pd.DataFrame({"t_s": t_s, "speed_mps": a[:, 0]}),
            {"file": "odometer.csv", "use": "speed", "rate_hz": float(round(1.0 / dt, 6)), "speed_sigma_mps": sig})


def _scans(col: _Collected, topic: str, use: str, t0: int, rep: ConversionReport) -> tuple[dict, dict]:
    rec = np.array([r for r, _, _, _ in col.scans], np.int64)
    hdr = np.array([h for _, h, _, _ in col.scans], np.int64)
    t_ns = _choose_stamps(topic, rec, hdr, use, rep)
    tables, rows = {}, []
    for k in _ordered(topic, t_ns, rep):
        _, _, pts, trel = col.scans[k]
        t = (t_ns[k] - t0) / NS
        if trel is not None and len(trel):
            # ROS stamps a sweep at its first ray (LaserScan; the drivers' PointCloud2 time fields count from the
            # stamp too); fgnav's scan time is its last point (t_rel_s <= 0), as its deskewing wants
            t += float(trel.max())
            pts = np.column_stack([pts, trel - trel.max()])
        name = f"scans/{len(rows):06d}.npy"
        tables[name] = pts
        rows.append((t, name))
    idx = pd.DataFrame(rows, columns=["t_s", "file"])
    tables["scans.csv"] = idx
    dt = float(np.median(np.diff(idx["t_s"]))) if len(idx) > 1 else 1.0
    rep.assumptions.append(f"{topic}: lidar frame = body frame (extrinsics position [0, 0, 0], axes FLU) assumed; give "
                           "lidar.extrinsics with --settings")
    if col.point_time_field:
        from .rosbag import POINT_TIME_FIELDS

        scale, relative = POINT_TIME_FIELDS[col.point_time_field]
        rep.assumptions.append(f"{topic}: per-point times from the field '{col.point_time_field}' read as "
                               f"{'seconds' if scale == 1 else 'nanoseconds'} "
                               f"{'after the header stamp' if relative else 'of absolute time'} (kept as t_rel_s for deskewing)")
    return tables, {"file": "scans.csv", "rate_hz": float(round(1.0 / dt, 6))}


def convert_rosbag(bag_path, out, topics: BagTopics, time: str = "header", settings: dict | None = None,
                   fix_sigma_m=ASSUMED_FIX_SIGMA_M, name: str | None = None) -> ConversionReport:
    """Convert the chosen topics of a bag into a dataset folder; see the module docstring.

    Parameters
    ----------
    bag_path : path-like
        rosbag 1 file, or rosbag 2 folder (sqlite3 or mcap).
    out : path-like
        Dataset folder to write (``dataset.yaml``, CSVs, ``conversion.md``).
    topics : BagTopics
        The topics to convert and what they are.
    time : {"header", "receive"}
        Which stamp becomes ``t_s``.
    settings : dict, optional
        A partial ``dataset.yaml`` merged over what is assumed (noise, lever arms, origin, ...).
    fix_sigma_m : (float, float)
        Horizontal (per axis) and vertical sigma [m] for fixes without a usable covariance.
    """
    from ...vision.frontend import FeatureTracker, FrontEndOptions

    if time not in ("header", "receive"):
        raise DataError(bag_path, f"time {time!r}: use header or receive")
    out = Path(out)
    with Bag(bag_path) as bag:
        role_of = _check_topics(bag, topics)
        info_first = None
        if topics.image and topics.camera_info:
            info_first = _first_info(bag, topics.camera_info)
        cam = None
        if info_first is not None:
            from ...vision.camera import CameraConfig, CameraModel
            cam = CameraModel.from_config(CameraConfig.model_validate(_camera_yaml(info_first)))
        tracker = FeatureTracker(FrontEndOptions(), cam)
        col = _collect(bag, role_of, tracker)
        kind = bag.kind
        bag_dir = bag.path
    rep = ConversionReport(name=name or Path(bag_dir).stem, source=str(bag_dir), out_dir=str(out),
                           time_base=f"{time} stamps minus T0 [s]", imu_axes="FLU")
    rep.findings.append(f"bag: {kind}")
    for topic, errs in col.skipped.items():
        rep.warnings.append(f"{topic}: {len(errs)} message(s) skipped: {errs[0]}")
    if "imu" not in col.series:
        raise DataError(bag_dir, f"topic {topics.imu} has no messages")
    stamps = {}
    for role, s in col.series.items():
        rec, hdr, _ = s.arrays()
        stamps[role] = _choose_stamps(s.topic, rec, hdr, time, rep)
    firsts = [v.min() for v in stamps.values()]
    if col.scans:
        firsts.append(min(h if (time == "header" and h) else r for r, h, _, _ in col.scans))
    t0 = int(min(firsts)) // NS * NS
    rep.time_offsets_s["bag stamp (Unix s) -> t_s (minus T0, the first used stamp floored)"] = -t0 / NS
    raw: dict = {"name": rep.name, "description": f"converted from {kind} {Path(bag_dir).name}"}
    tables: dict = {}
    t_of = {}
    for role, s in col.series.items():
        keep = _ordered(s.topic, stamps[role], rep)
        s.rows = [s.rows[i] for i in keep]
        t_of[role] = (stamps[role][keep] - t0) / NS
        rep.counts[role] = len(keep)
        rep.figures[f"{s.topic}: span [s]"] = [round(float(t_of[role][0]), 3), round(float(t_of[role][-1]), 3)]
    ends = {role: t[-1] for role, t in t_of.items()}
    for role, t_end in ends.items():
        if t_end < max(ends.values()) - 1.0:
            rep.warnings.append(f"{col.series[role].topic} stops at {t_end:.3f} s, {max(ends.values()) - t_end:.3f} s "
                                "before the last topic")
    tables["imu.csv"], raw["imu"] = _imu(col.series["imu"], t_of["imu"], rep)
    gnss = None
    if "gnss" in col.series:
        vel = None
        if "gnss_velocity" in col.series:
            vs = col.series["gnss_velocity"]
            vel = (t_of["gnss_velocity"], np.asarray(vs.rows, float), vs.topic)
        gnss, raw["gnss"] = _gnss(col.series["gnss"], t_of["gnss"], vel, rep, fix_sigma_m)
        rep.counts["gnss"] = len(gnss)
    if "odometry" in col.series:
        tables["odometer.csv"], raw["odometer"] = _odometer(col.series["odometry"], t_of["odometry"], rep)
    if col.scans:
        tabs, raw["lidar"] = _scans(col, topics.scan, time, t0, rep)
        tables.update(tabs)
        rep.counts["scans"] = len(tabs) - 1
    if col.frames:
        raw_cam, tabs = _features(col, tracker, topics, time, t0, info_first, rep)
        tables.update(tabs)
        if raw_cam:
            raw["camera"] = raw_cam
    if gnss is None and "origin" not in (settings or {}):
        raise DataError(bag_dir, "no GNSS topic: the dataset needs an origin; give --gnss TOPIC or origin: "
                        "{lat_deg, lon_deg, h_m} in --settings")
    intro = ("Converted with `fgnav convert rosbag` (fgnav.io.formats.rosbag_convert). Frames: ROS REP-103/105 "
             "(body x forward, y left, z up; ENU); SI units.")
    return finish(out, raw, rep, tables, gnss=gnss, settings=settings, intro=intro)


def _first_info(bag: Bag, topic: str) -> dict | None:
    for _, _, _, msg in bag.messages([topic]):
        return camera_info(msg)
    return None


def _camera_yaml(info: dict) -> dict:
    return {"image_size_px": info["image_size_px"], "intrinsics": info["intrinsics"], "distortion": info["distortion"],
            "extrinsics": {"axes": "RDF", "t_bc_m": [0.0, 0.0, 0.0]}}


def _features(col: _Collected, tracker, topics: BagTopics, time: str, t0: int, info: dict | None,
              rep: ConversionReport) -> tuple[dict | None, dict]:
    rec = np.array([r for r, _ in col.frames], np.int64)
    hdr = np.array([h for _, h in col.frames], np.int64)
    t_ns = _choose_stamps(topics.image, rec, hdr, time, rep)
    t_frame = (t_ns - t0) / NS
    feats = tracker.features()
    k = feats["t_s"].to_numpy().astype(int)
    feats = feats.assign(t_s=t_frame[k]).sort_values(["t_s", "track_id"], kind="stable").reset_index(drop=True)
    rep.counts["camera frames"] = len(col.frames)
    rep.counts["feature tracks"] = int(feats["track_id"].nunique())
    rep.findings.append(f"{topics.image}: {len(col.frames)} images through fgnav's OpenCV front end "
                        f"(fgnav.vision.frontend): {tracker.stats}")
    tables = {"features.csv": feats}
    if info is None:
        rep.warnings.append(f"{topics.image}: no --camera-info topic: features.csv written, but no camera section "
                            "(fgnav needs the calibration: add camera.yaml and a camera section, docs/camera-lidar.md)")
        return None, tables
    cam = _camera_yaml(info)
    rep.assumptions.append(f"{topics.camera_info}: intrinsics and distortion ({info['distortion_model_ros']}) from "
                           "CameraInfo; camera at the body origin with OpenCV axes (RDF) assumed: TF is not read")
    import yaml

    from ...vision.camera import CameraConfig
    from .. import atomic

    CameraConfig.model_validate(cam)
    Path(rep.out_dir).mkdir(parents=True, exist_ok=True)
    atomic.write_text(Path(rep.out_dir) / "camera.yaml", yaml.safe_dump(cam, sort_keys=False))
    dt = float(np.median(np.diff(t_frame))) if len(t_frame) > 1 else 1.0
    return {"file": "features.csv", "calibration": "camera.yaml", "rate_hz": float(round(1.0 / dt, 6))}, tables
