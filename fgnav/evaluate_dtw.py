"""Dynamic-time-warping distance between two trajectories (left foot against right, estimate against truth).

S7 (Chistyakov, Nikulin, Gartseev) scores a two-foot walk by the DTW distance between the left and the
right foot's trajectories without stating its normalisation; fgnav reports two, both on the horizontal
positions resampled to a common rate (``rate_hz``, default 10 Hz: a step's detail is not what is being
compared, and the cost grows with the square of the samples):

- ``dtw_m``: ``sqrt(sum over the optimal warping path of |a_i - b_j|^2)`` [m], the classical
  definition (that of dtaidistance, whose C implementation computes it);
- ``dtw_mean_m``: the mean of ``|a_i - b_j|`` over the same path [m], a per-sample figure that does
  not grow with the walk's duration, comparable across walks.
"""
from __future__ import annotations

import numpy as np


def resample(t_s: np.ndarray, p: np.ndarray, rate_hz: float) -> np.ndarray:
    """Positions (N, d) linearly interpolated at ``rate_hz`` over their own time span."""
    t = np.arange(t_s[0], t_s[-1], 1.0 / rate_hz)
    return np.stack([np.interp(t, t_s, p[:, i]) for i in range(p.shape[1])], axis=1)


def dtw(t_a: np.ndarray, p_a: np.ndarray, t_b: np.ndarray, p_b: np.ndarray, rate_hz: float = 10.0) -> dict:
    """DTW distances between trajectory a and b (times [s], horizontal positions (N, 2) [m])."""
    from dtaidistance import dtw_ndim  # C implementation; an optional dependency of the metric only

    a = resample(np.asarray(t_a, float), np.asarray(p_a, float), rate_hz)
    b = resample(np.asarray(t_b, float), np.asarray(p_b, float), rate_hz)
    path = dtw_ndim.warping_path(a, b, use_c=True)
    i, j = np.array(path).T
    d = np.linalg.norm(a[i] - b[j], axis=1)
    return {"dtw_m": float(np.sqrt(np.sum(d ** 2))), "dtw_mean_m": float(np.mean(d)), "path_length": int(len(d)),
            "rate_hz": rate_hz, "samples": [int(len(a)), int(len(b))]}
