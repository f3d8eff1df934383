"""Reader of tracked image features: ``features.csv`` (``t_s, track_id, u_px, v_px``) and the camera.

``t_s`` is the frame's time stamp on the camera's clock; the stream holds it moved onto the dataset
time base with the calibration's ``time_offset_s``.  Pixels are as measured (distorted); a track is one
physical point seen in consecutive frames (a track that is lost and found again gets a new id).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from ..errors import ConfigError, DataError
from .camera import CameraConfig, CameraModel, load_camera_config

FEATURE_COLUMNS = ("t_s", "track_id", "u_px", "v_px")


@dataclass(frozen=True)
class FeatureStream:
    """Feature observations, one row each, sorted by time.

    Attributes
    ----------
    t_s : (M,) float
        Exposure time on the dataset time base [s] (camera stamp + time offset).
    track_id : (M,) int
    uv_px : (M, 2) float
        Measured (distorted) pixel coordinates.
    camera : CameraModel
    """

    t_s: np.ndarray
    track_id: np.ndarray
    uv_px: np.ndarray
    camera: CameraModel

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
    """Read ``features.csv`` (the ``camera`` section's reader for :data:`fgnav.io.streams.STREAM_READERS`).

    Checks: columns, numbers, time not decreasing, no track seen twice in one frame, pixels inside the
    image (a pixel outside by more than 1 px means the wrong calibration or unit), at least two frames.
    """
    import pandas as pd

    path = Path(path)
    if camera is None:
        camera = camera_from_section(path.parent, section)
    if not path.is_file():
        raise DataError(path, "camera features file not found")
    try:
        df = pd.read_csv(path, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise DataError(path, f"features file is empty (expected a header row with {', '.join(FEATURE_COLUMNS)})") from None
    df.columns = [str(c).strip() for c in df.columns]
    cols = list(df.columns)
    missing = [c for c in FEATURE_COLUMNS if c not in cols]
    unknown = [c for c in cols if c not in FEATURE_COLUMNS]
    if missing or unknown:
        raise DataError(path, f"missing column(s) {missing}, unknown column(s) {unknown}; expected {list(FEATURE_COLUMNS)}", line=1)
    if len(df) == 0:
        raise DataError(path, "features file has a header but no data rows")
    a = {}
    for c in FEATURE_COLUMNS:
        num = pd.to_numeric(df[c], errors="coerce").to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(num))
        if len(bad):
            i = int(bad[0])
            raise DataError(path, f"value {df[c].iloc[i]!r} is not a finite number", line=i + 2, field=c)
        a[c] = num
    t = a["t_s"]
    back = np.flatnonzero(np.diff(t) < 0)
    if len(back):
        i = int(back[0]) + 1
        raise DataError(path, f"time goes backwards: {t[i]!r} after {t[i - 1]!r} (rows must be sorted by frame)", line=i + 2, field="t_s")
    tid = a["track_id"]
    if np.any(tid != np.round(tid)):
        i = int(np.flatnonzero(tid != np.round(tid))[0])
        raise DataError(path, f"track_id {tid[i]} must be an integer", line=i + 2, field="track_id")
    tid = tid.astype(np.int64)
    order = np.lexsort((tid, t))
    dup = np.flatnonzero((np.diff(t[order]) == 0) & (np.diff(tid[order]) == 0))
    if len(dup):
        i = int(order[dup[0] + 1])
        raise DataError(path, f"track {tid[i]} appears twice in the frame at t = {t[i]!r}", line=i + 2, field="track_id")
    uv = np.column_stack([a["u_px"], a["v_px"]])
    w, h = camera.size_px
    for j, (c, lim) in enumerate((("u_px", w), ("v_px", h))):
        out = np.flatnonzero((uv[:, j] < -1.0) | (uv[:, j] > lim + 1.0))
        if len(out):
            i = int(out[0])
            raise DataError(path, f"pixel {uv[i, j]:g} outside the {w}x{h} image of the calibration", line=i + 2, field=c)
    if len(np.unique(t)) < 2:
        raise DataError(path, "features from fewer than two frames", field="t_s")
    return FeatureStream(t + camera.time_offset_s, tid, uv, camera), []
