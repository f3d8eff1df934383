"""Dynamic-time-warping distance between two trajectories (left foot against right, estimate against truth).

S7 (Chistyakov, Nikulin, Gartseev) scores a two-foot walk by the DTW distance between the left and the
right foot's trajectories without stating its normalisation; fgnav reports two, both on the horizontal
positions resampled to a common rate (``rate_hz``, default 10 Hz: a step's detail is not what is being
compared, and the cost grows with the square of the samples):

- ``dtw_m``: ``sqrt(sum over the optimal warping path of |a_i - b_j|^2)`` [m], the classical
  definition (that of dtaidistance, whose C implementation computes it);
- ``dtw_mean_m``: the mean of ``|a_i - b_j|`` over the same path [m], a per-sample figure that does
  not grow with the walk's duration, comparable across walks.

Hand-checkable: two parallel straight lines ``d`` apart give ``dtw_mean_m = d`` (every matched pair is
``d`` apart; ``tests/test_evaluate_dtw.py``); a copy of a track shifted in time gives 0 over the span
both cover.  The warping path needs dtaidistance's full cost matrix, ``8 N M`` bytes: trajectories
longer than ``MAX_SAMPLES`` resampled samples (700 s at 10 Hz, ~390 MB) are not compared (the result
says why) -- DTW is a metric of walks, not of hour-long drives.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

#: longest trajectory compared, in resampled samples (the cost matrix is 8 N M bytes)
MAX_SAMPLES = 7000


def resample(t_s: np.ndarray, p: np.ndarray, rate_hz: float) -> np.ndarray:
    """Positions (N, d) linearly interpolated at ``rate_hz`` over their own time span."""
    t = np.arange(t_s[0], t_s[-1], 1.0 / rate_hz)
    return np.stack([np.interp(t, t_s, p[:, i]) for i in range(p.shape[1])], axis=1)


def dtw(t_a: np.ndarray, p_a: np.ndarray, t_b: np.ndarray, p_b: np.ndarray, rate_hz: float = 10.0) -> dict:
    """DTW distances between trajectory a and b (times [s], horizontal positions (N, 2) [m]).

    Returns ``dtw_m``, ``dtw_mean_m`` (see the module docstring), the path length and the resampled
    sample counts; or, for trajectories too long to compare, ``dtw_m = dtw_mean_m = None`` and ``skipped``.
    """
    from dtaidistance import dtw_ndim  # C implementation

    a = resample(np.asarray(t_a, float), np.asarray(p_a, float), rate_hz)
    b = resample(np.asarray(t_b, float), np.asarray(p_b, float), rate_hz)
    base = {"rate_hz": rate_hz, "samples": [int(len(a)), int(len(b))]}
    if max(len(a), len(b)) > MAX_SAMPLES:
        return {**base, "dtw_m": None, "dtw_mean_m": None, "path_length": 0,
                "skipped": f"longer than {MAX_SAMPLES} samples at {rate_hz:g} Hz ({8 * len(a) * len(b) / 1e6:.0f} MB "
                           "cost matrix): DTW is compared on walks (docs/pedestrian.md#dtw-distance)"}
    path = dtw_ndim.warping_path(a, b, use_c=True)
    i, j = np.array(path).T
    d = np.linalg.norm(a[i] - b[j], axis=1)
    return {**base, "dtw_m": float(np.sqrt(np.sum(d ** 2))), "dtw_mean_m": float(np.mean(d)), "path_length": int(len(d))}


def _horizontal_w(lat_deg, lon_deg, h_m, frame) -> np.ndarray:
    return frame.geodetic_to_w(np.asarray(lat_deg, float), np.asarray(lon_deg, float), np.asarray(h_m, float))[:, :2]


def dtw_to_truth(traj, truth) -> dict:
    """DTW between a trajectory table (``trajectory.csv``) and a reference over the trajectory's time span,
    horizontally, both in ENU at the trajectory's first point."""
    from .earth import LocalFrame

    frame = LocalFrame(float(traj["lat_deg"].iloc[0]), float(traj["lon_deg"].iloc[0]), float(traj["h_m"].iloc[0]))
    t = traj["t_s"].to_numpy(float)
    p = _horizontal_w(traj["lat_deg"], traj["lon_deg"], traj["h_m"], frame)
    inside = (truth.t_s >= t[0]) & (truth.t_s <= t[-1])  # the reference over the trajectory's span only
    if inside.sum() < 2:
        return {"dtw_m": None, "dtw_mean_m": None, "skipped": "the reference has fewer than two samples in the trajectory's span"}
    q = _horizontal_w(truth.lat_deg[inside], truth.lon_deg[inside], truth.h_m[inside], frame)
    return dtw(t, p, truth.t_s[inside], q)


def feet_dtw(out_dir) -> dict | None:
    """Left against right for a two-foot output folder (exactly two ``trajectory_<foot>.csv``), else None."""
    import pandas as pd

    from .earth import LocalFrame

    files = sorted(Path(out_dir).glob("trajectory_*.csv"))
    if len(files) != 2:
        return None
    a, b = (pd.read_csv(f) for f in files)
    frame = LocalFrame(float(a["lat_deg"].iloc[0]), float(a["lon_deg"].iloc[0]), float(a["h_m"].iloc[0]))
    r = dtw(a["t_s"].to_numpy(float), _horizontal_w(a["lat_deg"], a["lon_deg"], a["h_m"], frame),
            b["t_s"].to_numpy(float), _horizontal_w(b["lat_deg"], b["lon_deg"], b["h_m"], frame))
    return {**r, "feet": [f.stem.removeprefix("trajectory_") for f in files]}


def format_dtw(m: dict) -> list[str]:
    """Lines for ``fgnav evaluate``'s printout."""
    lines = []
    for key, what in (("dtw", "estimate - truth"), ("dtw_feet", None)):
        r = m.get(key)
        if not r or r.get("dtw_m") is None:
            continue
        what = what or f"{r['feet'][0]} - {r['feet'][1]}"
        lines.append(f"DTW {what} (horizontal, {r['rate_hz']:g} Hz): dtw {r['dtw_m']:.3f} m, "
                     f"mean along the path {r['dtw_mean_m']:.3f} m")
    return lines
