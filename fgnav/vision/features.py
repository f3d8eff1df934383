"""Reader of tracked image features: ``features.csv`` and the camera.

Columns ``t_s, track_id`` and either ``u_px, v_px`` (pixels as measured, distorted) or ``x_norm, y_norm``
(undistorted normalised image coordinates ``x_c / z_c, y_c / z_c`` in the camera frame, unitless: what a
front end that undistorts writes; they may fall outside the pixel grid on a wide-angle lens).

``t_s`` is the frame's time stamp on the camera's clock; the stream holds it moved onto the dataset
time base with the calibration's ``time_offset_s``.  A track is one physical point seen in consecutive
frames (a track that is lost and found again gets a new id).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from ..errors import ConfigError, DataError
from ..tables import TableSpec, read_table
from .camera import CameraConfig, CameraModel, load_camera_config

FEATURE_COLUMNS = ("t_s", "track_id", "u_px", "v_px")
PIXEL_COLUMNS, NORMALISED_COLUMNS = ("u_px", "v_px"), ("x_norm", "y_norm")
FEATURE_SPEC = TableSpec(("t_s", "track_id"), optional_groups=(PIXEL_COLUMNS, NORMALISED_COLUMNS),
                         integer_columns=("track_id",), strictly_increasing=False)


@dataclass(frozen=True)
class FeatureStream:
    """Feature observations, one row each, sorted by time.

    Attributes
    ----------
    t_s : (M,) float
        Exposure time on the dataset time base [s] (camera stamp + time offset).
    track_id : (M,) int
    uv_px : (M, 2) float
        Measured (distorted) pixel coordinates; with ``undistorted`` the ideal pinhole pixels
        ``K [x_norm, y_norm, 1]`` of normalised input (no distortion left to remove).
    camera : CameraModel
    undistorted : bool
        The input was undistorted normalised coordinates.
    """

    t_s: np.ndarray
    track_id: np.ndarray
    uv_px: np.ndarray
    camera: CameraModel
    undistorted: bool = False

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def frame_times(self) -> np.ndarray:
        return np.unique(self.t_s)


def camera_from_section(folder: Path, section) -> CameraModel:
    """The camera model of a ``camera`` dataset section: inline ``model`` or the ``calibration`` file."""
    if section.model is not None:
        try:
            return CameraModel.from_config(CameraConfig.model_validate(section.model))
        except ValidationError as err:
            msgs = [f"field 'camera.model.{'.'.join(map(str, e['loc']))}': {e['msg']}" for e in err.errors()]
            raise ConfigError(f"{folder / 'dataset.yaml'}: " + "; ".join(msgs)) from None
    if section.calibration is None:
        raise ConfigError(f"{folder / 'dataset.yaml'}: field 'camera': give calibration (a camera.yaml) or model")
    return CameraModel.from_config(load_camera_config(folder / section.calibration))


def read_features(path, section=None, camera: CameraModel | None = None) -> tuple[FeatureStream, list[str]]:
    """Read ``features.csv`` (the ``camera`` section's reader for the registry, :data:`fgnav.registry.SENSORS`).

    Checks: columns (pixels or normalised coordinates, not both), numbers, time not decreasing, no track
    seen twice in one frame, pixels inside the image (a pixel outside by more than 1 px means the wrong
    calibration or unit; normalised coordinates may lie outside it, but not beyond 89 deg off the axis),
    at least two frames.
    """
    path = Path(path)
    if camera is None:
        camera = camera_from_section(path.parent, section)
    # rows of one frame share t_s (several tracks): times only never decrease
    a = read_table(path, FEATURE_SPEC, "camera features")
    t, tid = a["t_s"], a["track_id"]
    order = np.lexsort((tid, t))
    dup = np.flatnonzero((np.diff(t[order]) == 0) & (np.diff(tid[order]) == 0))
    if len(dup):
        i = int(order[dup[0] + 1])
        raise DataError(path, f"track {tid[i]} appears twice in the frame at t = {t[i]:g} s", line=i + 2, field="track_id")
    if ("u_px" in a) == ("x_norm" in a):
        raise DataError(path, "give pixels (u_px, v_px) or normalised coordinates (x_norm, y_norm), one of the two",
                        line=1, field="u_px" if "u_px" in a else "x_norm")
    if len(np.unique(t)) < 2:
        raise DataError(path, "features from fewer than two frames", field="t_s")
    if "x_norm" in a:
        xn = np.column_stack([a["x_norm"], a["y_norm"]])
        far = np.flatnonzero(np.hypot(xn[:, 0], xn[:, 1]) > np.tan(np.radians(89.0)))
        if len(far):
            i = int(far[0])
            raise DataError(path, f"normalised coordinates {xn[i, 0]:g}, {xn[i, 1]:g} more than 89 deg off the optical "
                            "axis (pixels given as x_norm, y_norm?)", line=i + 2, field="x_norm")
        uv = np.column_stack([xn, np.ones(len(xn))]) @ camera.K[:2].T
        return FeatureStream(t + camera.time_offset_s, tid, uv, camera, undistorted=True), []
    uv = np.column_stack([a["u_px"], a["v_px"]])
    w, h = camera.size_px
    for j, (c, lim) in enumerate((("u_px", w), ("v_px", h))):
        out = np.flatnonzero((uv[:, j] < -1.0) | (uv[:, j] > lim + 1.0))
        if len(out):
            i = int(out[0])
            raise DataError(path, f"pixel {uv[i, j]:g} outside the {w}x{h} image of the calibration", line=i + 2, field=c)
    return FeatureStream(t + camera.time_offset_s, tid, uv, camera), []
