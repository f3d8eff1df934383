"""EuRoC / ASL dataset folders (``mav0/``) into a fgnav dataset.

Read: ``mav0/imu0/data.csv`` (``#timestamp [ns], w_RS_S_x..z [rad/s], a_RS_S_x..z [m/s^2]``) and its
``sensor.yaml`` (noise densities and random walks -> ``imu.noise``); ``mav0/cam0/data.csv`` +
``data/*.png`` through fgnav's OpenCV front end into ``features.csv``, with ``cam0/sensor.yaml``
(pinhole ``intrinsics [fu, fv, cu, cv]``, ``radial-tangential`` or ``equidistant`` distortion,
``T_BS``) as ``camera.yaml``; ``mav0/state_groundtruth_estimate0/data.csv`` (``p_RS_R``, ``q_RS``
(w, x, y, z), ``v_RS_R``) into ``truth.csv``.

Frames (reported in ``conversion.md``):

- fgnav's body is x forward, y left, z up; EuRoC's IMU frame S has no such meaning. The IMU axis
  that reads gravity (the largest mean specific force over the first second) is *up*; the IMU axis
  closest to cam0's optical axis is *forward* (the camera looks ahead), or without cam0 the next
  axis in x, y, z order; the third axis completes a right-handed frame (for EuRoC's MAV: ``URF``).
- the ground-truth frame R is gravity aligned, z up; its x axis is taken as east (R's heading is
  not known); R's origin is placed at ``origin`` (default :data:`ASSUMED_ORIGIN`, ETH Zurich; EuRoC
  has no geodetic reference). Both are assumptions; give ``origin`` with ``--settings``.
- time: ``t_s`` = stamp [ns] minus ``T0`` (the first IMU stamp floored to a whole second).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import yaml
from scipy.spatial.transform import Rotation

from ...earth import LocalFrame
from ...errors import DataError
from ...recording import Truth
from ...transform import R_nb_to_euler, axes_to_R_bs
from ..converters.report import ConversionReport
from .common import finish

#: EuRoC's recordings carry no geodetic position: ETH Zurich is assumed (reported; --settings replaces it)
ASSUMED_ORIGIN = {"lat_deg": 47.3764, "lon_deg": 8.5481, "h_m": 500.0}
#: turn-on bias sigmas assumed (EuRoC's sensor.yaml gives densities and random walks only)
ASSUMED_BIAS_INITIAL = {"gyro_bias_initial_sigma_deg_per_h": 3600.0, "accel_bias_initial_sigma_mps2": 0.2}
NS = 1_000_000_000
_LETTERS = {(0, 1): "F", (0, -1): "B", (1, 1): "L", (1, -1): "R", (2, 1): "U", (2, -1): "D"}


def read_sensor_yaml(path) -> dict:
    """An ASL ``sensor.yaml`` (its ``%YAML:1.0`` directive line is OpenCV's, not PyYAML's: dropped)."""
    path = Path(path)
    if not path.is_file():
        return {}
    text = "\n".join(ln for ln in path.read_text().splitlines() if not ln.startswith("%"))
    try:
        return yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise DataError(path, f"not valid YAML: {exc}") from None


def _T(sensor: dict) -> np.ndarray:
    t = sensor.get("T_BS")
    return np.eye(4) if t is None else np.asarray(t["data"], float).reshape(4, 4)


def _read_csv(path, ncol: int) -> tuple[np.ndarray, pd.DataFrame]:
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "EuRoC file not found")
    df = pd.read_csv(path, dtype=str, skipinitialspace=True)
    if df.shape[1] < ncol:
        raise DataError(path, f"expected at least {ncol} columns, got {df.shape[1]}: {list(df.columns)}", line=1)
    t = pd.to_numeric(df.iloc[:, 0], errors="coerce")
    if t.isna().any():
        i = int(np.flatnonzero(t.isna())[0])
        raise DataError(path, f"time stamp {df.iloc[i, 0]!r} is not an integer of nanoseconds", line=i + 2, field=df.columns[0])
    return t.to_numpy(np.int64), df


def identify_axes(accel_s: np.ndarray, forward_s: np.ndarray | None) -> str:
    """``imu.axes`` letters from the gravity axis (up) and a forward direction in sensor axes (see the module doc)."""
    f = np.mean(accel_s, axis=0)
    iu = int(np.argmax(np.abs(f)))
    letters = [None, None, None]
    letters[iu] = "U" if f[iu] > 0 else "D"
    if forward_s is not None:
        fw = np.array(forward_s, float)
        fw[iu] = 0.0
        i_f = int(np.argmax(np.abs(fw)))
        sign_f = 1 if fw[i_f] > 0 else -1
    else:
        i_f, sign_f = (iu + 1) % 3, 1
    letters[i_f] = "F" if sign_f > 0 else "B"
    i_l = 3 - iu - i_f
    for c in "LR":
        letters[i_l] = c
        try:
            axes_to_R_bs("".join(letters))
            return "".join(letters)
        except ValueError:
            continue
    raise AssertionError("one of L and R completes a right-handed frame")


def convert_euroc(src, out, images: bool = True, settings: dict | None = None) -> ConversionReport:
    """``fgnav convert euroc FOLDER --out DIR`` (``FOLDER`` holds ``mav0/``, or is it)."""
    src = Path(src)
    mav = src / "mav0" if (src / "mav0").is_dir() else src
    if not (mav / "imu0" / "data.csv").is_file():
        raise DataError(mav / "imu0" / "data.csv", "not an EuRoC/ASL folder (mav0/imu0/data.csv not found)")
    rep = ConversionReport(name=src.name, source=str(src), out_dir=str(out), time_base="EuRoC stamps minus T0 [s]")
    t_ns, df = _read_csv(mav / "imu0" / "data.csv", 7)
    v = df.iloc[:, 1:7].apply(pd.to_numeric, errors="coerce").to_numpy(float)
    if not np.isfinite(v).all():
        i = int(np.flatnonzero(~np.isfinite(v).all(axis=1))[0])
        raise DataError(mav / "imu0" / "data.csv", "not a number", line=i + 2)
    t0 = int(t_ns[0]) // NS * NS
    rep.time_offsets_s["EuRoC stamp [s] -> t_s (minus T0, the first IMU stamp floored)"] = -t0 / NS
    t_s = (t_ns - t0) / NS
    imu_yaml = read_sensor_yaml(mav / "imu0" / "sensor.yaml")
    cam_yaml = read_sensor_yaml(mav / "cam0" / "sensor.yaml")
    R_S_imu = _T(imu_yaml)[:3, :3]
    if not np.allclose(R_S_imu, np.eye(3), atol=1e-6):
        rep.warnings.append("imu0 T_BS is not the identity: the IMU frame is taken as EuRoC's body frame B anyway")
    n1 = max(2, int(np.searchsorted(t_s, t_s[0] + 1.0)))
    optical = _T(cam_yaml)[:3, 2] if cam_yaml else None
    axes = identify_axes(v[:n1, 3:6], optical)
    rep.imu_axes = axes
    rep.findings.append(f"imu.axes {axes}: up = the axis reading gravity (mean specific force over the first second "
                        f"{np.round(v[:n1, 3:6].mean(axis=0), 3).tolist()} m/s^2), forward = "
                        + ("the axis nearest cam0's optical axis" if optical is not None else "the next axis (no cam0)"))
    dt = float(np.median(np.diff(t_s)))
    noise = dict(ASSUMED_BIAS_INITIAL)
    if imu_yaml:
        deg = 180.0 / np.pi
        noise.update(gyro_arw_deg_per_sqrt_h=float(imu_yaml["gyroscope_noise_density"]) * deg * 60.0,
                     accel_vrw_mps_per_sqrt_h=float(imu_yaml["accelerometer_noise_density"]) * 60.0,
                     gyro_bias_rw_deg_per_h_per_sqrt_h=float(imu_yaml["gyroscope_random_walk"]) * deg * 3600.0 * 60.0,
                     accel_bias_rw_mps2_per_sqrt_h=float(imu_yaml["accelerometer_random_walk"]) * 60.0)
        rep.findings.append("IMU noise densities and bias random walks from imu0/sensor.yaml")
    else:
        from .common import ASSUMED_MEMS_NOISE

        noise = dict(ASSUMED_MEMS_NOISE)
        rep.assumptions.append("no imu0/sensor.yaml: consumer MEMS noise assumed")
    rep.assumptions.append(f"IMU turn-on bias sigmas assumed {ASSUMED_BIAS_INITIAL} (not in EuRoC's sensor.yaml)")
    cols = ["wx_radps", "wy_radps", "wz_radps", "ax_mps2", "ay_mps2", "az_mps2"]
    tables: dict = {"imu.csv": pd.DataFrame(np.column_stack([t_s, v]), columns=["t_s", *cols])}
    rep.counts["imu"] = len(t_s)
    origin = {**ASSUMED_ORIGIN, **((settings or {}).get("origin") or {})}
    raw = {"name": rep.name, "description": f"EuRoC/ASL {src.name}", "origin": origin,
           "imu": {"file": "imu.csv", "format": "rate", "rate_hz": float(f"{1 / dt:.6g}"), "axes": axes, "noise": noise}}
    rep.assumptions.append(f"origin {origin} (EuRoC has no geodetic reference); ground-truth frame R: x east, y north, z up")
    truth = _truth(mav, t0, axes, origin, rep)
    if truth is not None:
        raw["truth"] = {"file": "truth.csv", "description": "EuRoC state_groundtruth_estimate0 (IMU position, velocity, attitude)"}
    if images and (mav / "cam0" / "data.csv").is_file():
        cam_raw = _camera(mav, cam_yaml, t0, axes, tables, rep, out)
        if cam_raw:
            raw["camera"] = cam_raw
    intro = "Converted with `fgnav convert euroc` (fgnav.io.formats.euroc)."
    return finish(out, raw, rep, tables, truth=truth, settings=settings, intro=intro)


def _truth(mav: Path, t0: int, axes: str, origin: dict, rep: ConversionReport) -> Truth | None:
    path = mav / "state_groundtruth_estimate0" / "data.csv"
    if not path.is_file():
        rep.findings.append("no state_groundtruth_estimate0: no truth.csv")
        return None
    t_ns, df = _read_csv(path, 11)
    v = df.iloc[:, 1:11].apply(pd.to_numeric, errors="coerce").to_numpy(float)
    p_R, q_wxyz, v_R = v[:, 0:3], v[:, 3:7], v[:, 7:10]
    frame = LocalFrame(origin["lat_deg"], origin["lon_deg"], origin["h_m"])
    lat, lon, h = frame.w_to_geodetic(p_R)
    R_RS = Rotation.from_quat(q_wxyz[:, [1, 2, 3, 0]]).as_matrix()
    R_nb = R_RS @ axes_to_R_bs(axes).T
    roll, pitch, heading = R_nb_to_euler(R_nb)
    rep.counts["truth"] = len(t_ns)
    return Truth((t_ns - t0) / NS, lat, lon, h, v_R, np.column_stack([roll, pitch, heading]))


def _camera(mav: Path, cam_yaml: dict, t0: int, axes: str, tables: dict, rep: ConversionReport, out) -> dict | None:
    import cv2

    from ...vision.camera import CameraConfig, CameraModel
    from ...vision.frontend import FeatureTracker, FrontEndOptions
    from .. import atomic

    t_ns, df = _read_csv(mav / "cam0" / "data.csv", 2)
    cam = None
    if cam_yaml:
        fu, fv, cu, cv = (float(x) for x in cam_yaml["intrinsics"])
        model = {"radial-tangential": "radtan", "equidistant": "fisheye"}.get(cam_yaml.get("distortion_model"), "none")
        T = _T(cam_yaml)
        R_bs = axes_to_R_bs(axes)
        cam = {"image_size_px": [int(x) for x in cam_yaml["resolution"]],
               "intrinsics": {"fx_px": fu, "fy_px": fv, "cx_px": cu, "cy_px": cv},
               "distortion": {"model": model, "coefficients": [float(x) for x in cam_yaml.get("distortion_coefficients", [])]
                              if model != "none" else []},
               "extrinsics": {"axes": (R_bs @ T[:3, :3]).round(12).tolist(), "t_bc_m": (R_bs @ T[:3, 3]).round(12).tolist()}}
        CameraConfig.model_validate(cam)
    tracker = FeatureTracker(FrontEndOptions(), CameraModel.from_config(CameraConfig.model_validate(cam)) if cam else None)
    for k, name in enumerate(df.iloc[:, 1].str.strip()):
        img = cv2.imread(str(mav / "cam0" / "data" / name), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise DataError(mav / "cam0" / "data.csv", f"cannot read image {name!r}", line=k + 2)
        tracker.process(img, (int(t_ns[k]) - t0) / NS)
    feats = tracker.features()
    tables["features.csv"] = feats
    rep.counts["camera frames"] = len(t_ns)
    rep.counts["feature tracks"] = int(feats["track_id"].nunique())
    rep.findings.append(f"cam0: {len(t_ns)} images through fgnav's OpenCV front end: {tracker.stats}")
    if cam is None:
        rep.warnings.append("no cam0/sensor.yaml: features.csv written without a camera section (no calibration)")
        return None
    Path(out).mkdir(parents=True, exist_ok=True)
    atomic.write_text(Path(out) / "camera.yaml", yaml.safe_dump(cam, sort_keys=False))
    rep.findings.append("camera.yaml from cam0/sensor.yaml: intrinsics, distortion, T_BS rotated into fgnav's body axes")
    dt = float(np.median(np.diff(t_ns))) / NS if len(t_ns) > 1 else 1.0
    return {"file": "features.csv", "calibration": "camera.yaml", "rate_hz": float(f"{1 / dt:.6g}")}
