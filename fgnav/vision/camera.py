"""Camera model: pinhole intrinsics, radial-tangential or fisheye distortion, extrinsics, time offset.

Frames
------
- camera frame ``c``: OpenCV's, x right, y down, z along the optical axis;
- ``R_bc`` rotates camera vectors into the body frame (FLU), ``t_bc_m`` is the camera's optical centre
  in the body frame: ``p_b = R_bc p_c + t_bc``;
- time: a frame stamped ``t_cam`` was exposed at ``t_s = t_cam + time_offset_s`` on the dataset time base.

``camera.yaml``::

    image_size_px: [640, 480]
    intrinsics: {fx_px: 500, fy_px: 500, cx_px: 320, cy_px: 240}
    distortion: {model: radtan, coefficients: [k1, k2, p1, p2]}   # or model: fisheye, [k1, k2, k3, k4]; or none
    extrinsics:
      axes: RDF                  # camera x, y, z as body directions (letters), or a 3x3 R_bc
      t_bc_m: [1.5, 0.0, 1.2]
    time_offset_s: 0.0
    pixel_sigma_px: 1.0          # 1-sigma of a feature position

Distortion is removed with OpenCV (``cv2.undistortPoints`` / ``cv2.fisheye.undistortPoints``) before
the factors, which then use an ideal pinhole (``gtsam.Cal3_S2``) with the same focal lengths.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ..errors import ConfigError
from ..extras import require_extra
from ..transform import axes_to_R_bs


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Intrinsics(_Strict):
    fx_px: float = Field(gt=0)
    fy_px: float = Field(gt=0)
    cx_px: float
    cy_px: float
    skew_px: float = 0.0


class Distortion(_Strict):
    """``radtan``: OpenCV's ``k1, k2, p1, p2[, k3]``; ``fisheye``: ``k1..k4`` (Kannala-Brandt)."""

    model: Literal["none", "radtan", "fisheye"] = "none"
    coefficients: list[float] = Field(default_factory=list)

    @field_validator("coefficients")
    @classmethod
    def _finite(cls, v):
        if not all(np.isfinite(v)):
            raise ValueError("distortion coefficients must be finite numbers")
        return v


class Extrinsics(_Strict):
    axes: str | list[list[float]] = "RDF"
    t_bc_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @field_validator("axes")
    @classmethod
    def _valid_axes(cls, v):
        axes_to_R_bs(v)
        return v


class CameraConfig(_Strict):
    """Content of ``camera.yaml`` (see the module docstring)."""

    image_size_px: tuple[int, int]
    intrinsics: Intrinsics
    distortion: Distortion = Field(default_factory=Distortion)
    extrinsics: Extrinsics = Field(default_factory=Extrinsics)
    time_offset_s: float = 0.0
    pixel_sigma_px: float = Field(default=1.0, gt=0)

    @field_validator("image_size_px")
    @classmethod
    def _positive(cls, v):
        if v[0] <= 0 or v[1] <= 0:
            raise ValueError("image size must be positive")
        return v


def load_camera_config(path) -> CameraConfig:
    """Read and validate ``camera.yaml``; errors name the file and the field."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: camera calibration file not found")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    try:
        cfg = CameraConfig.model_validate(raw)
    except ValidationError as err:
        msgs = []
        for e in err.errors():
            msg = "unknown key (check its spelling and unit suffix)" if e["type"] == "extra_forbidden" else e["msg"]
            msgs.append(f"{path}: field '{'.'.join(map(str, e['loc']))}': {msg}")
        raise ConfigError("\n".join(msgs)) from None
    d = cfg.distortion
    need = {"none": (0,), "radtan": (4, 5), "fisheye": (4,)}[d.model]
    if len(d.coefficients) not in need:
        raise ConfigError(f"{path}: field 'distortion.coefficients': model {d.model} needs {' or '.join(map(str, need))} coefficients, got {len(d.coefficients)}")
    return cfg


def dump_camera_config(cfg: CameraConfig) -> str:
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)


@dataclass(frozen=True)
class CameraModel:
    """A calibrated camera (numpy + OpenCV; knows nothing of files or factors).

    Attributes
    ----------
    K : (3, 3) float
        Intrinsic matrix [px].
    dist_model : {"none", "radtan", "fisheye"}
    dist : (n,) float
        Distortion coefficients (OpenCV order).
    size_px : (width, height)
    R_bc : (3, 3) float
        Camera-to-body rotation.
    t_bc : (3,) float
        Optical centre in the body frame [m].
    time_offset_s : float
    pixel_sigma_px : float
    """

    K: np.ndarray
    dist_model: str
    dist: np.ndarray
    size_px: tuple[int, int]
    R_bc: np.ndarray
    t_bc: np.ndarray
    time_offset_s: float = 0.0
    pixel_sigma_px: float = 1.0

    @classmethod
    def from_config(cls, cfg: CameraConfig) -> CameraModel:
        i = cfg.intrinsics
        K = np.array([[i.fx_px, i.skew_px, i.cx_px], [0.0, i.fy_px, i.cy_px], [0.0, 0.0, 1.0]])
        return cls(K, cfg.distortion.model, np.array(cfg.distortion.coefficients, float), tuple(cfg.image_size_px),
                   axes_to_R_bs(cfg.extrinsics.axes), np.array(cfg.extrinsics.t_bc_m, float), cfg.time_offset_s,
                   cfg.pixel_sigma_px)

    # ------------------------------------------------------------------ geometry
    def project(self, p_c: np.ndarray) -> np.ndarray:
        """Pixels ``(N, 2)`` of points ``(N, 3)`` in the camera frame (distortion applied)."""
        p = np.asarray(p_c, float)
        xn = p[:, :2] / p[:, 2:3]
        if self.dist_model == "none":
            return xn @ self.K[:2, :2].T + self.K[:2, 2]
        pts = np.ascontiguousarray(np.column_stack([xn, np.ones(len(xn))]).reshape(-1, 1, 3))
        z = np.zeros(3)
        cv2 = require_extra("cv2")  # OpenCV: fgnav[camera]
        if self.dist_model == "fisheye":
            out, _ = cv2.fisheye.projectPoints(pts, z, z, self.K, self.dist)
        else:
            out, _ = cv2.projectPoints(pts, z, z, self.K, self.dist)
        return out.reshape(-1, 2)

    def undistort(self, uv: np.ndarray) -> np.ndarray:
        """Ideal (undistorted) pixels ``(N, 2)`` with the same ``K`` (identity for ``none``)."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        if self.dist_model == "none" or len(uv) == 0:
            return uv.copy()
        src = np.ascontiguousarray(uv.reshape(-1, 1, 2))
        cv2 = require_extra("cv2")  # OpenCV: fgnav[camera]
        if self.dist_model == "fisheye":
            out = cv2.fisheye.undistortPoints(src, self.K, self.dist, P=self.K)
        else:
            out = cv2.undistortPoints(src, self.K, self.dist, P=self.K,
                                      criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10))
        return out.reshape(-1, 2)

    def rays_c(self, uv: np.ndarray) -> np.ndarray:
        """Viewing rays ``(N, 3)`` (z = 1) in the camera frame of pixels ``uv``."""
        u = self.undistort(uv)
        xn = np.linalg.solve(self.K, np.column_stack([u, np.ones(len(u))]).T).T
        return xn / xn[:, 2:3]

    def in_image(self, uv: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        w, h = self.size_px
        return (uv[:, 0] >= margin_px) & (uv[:, 0] < w - margin_px) & (uv[:, 1] >= margin_px) & (uv[:, 1] < h - margin_px)

    def body_to_camera(self, p_b: np.ndarray) -> np.ndarray:
        """Body-frame points ``(N, 3)`` in the camera frame."""
        return (np.asarray(p_b, float) - self.t_bc) @ self.R_bc


def camera_axes_tilted(pitch_down_deg: float, yaw_left_deg: float = 0.0) -> np.ndarray:
    """``R_bc`` of a camera looking forward (body x), pitched down and yawed left by the given angles."""
    from ..transform import exp_so3

    R_fwd = axes_to_R_bs("RDF")
    R_tilt = exp_so3(np.array([0.0, np.radians(pitch_down_deg), 0.0]))  # about body y (left): nose down
    R_yaw = exp_so3(np.array([0.0, 0.0, np.radians(yaw_left_deg)]))
    return R_yaw @ R_tilt @ R_fwd
