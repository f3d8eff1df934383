"""Keyframe policy: where the graph has navigation states."""
from __future__ import annotations

import numpy as np


def choose_keyframes(
    t_start: float, t_end: float, t_aiding: np.ndarray, max_interval_s: float, min_interval_s: float
) -> np.ndarray:
    """Keyframe times: every aiding epoch, plus regular fill so no interval exceeds ``max_interval_s``.

    Aiding epochs (GNSS) are kept exactly (no rounding).  The recording's start and end become
    keyframes unless an aiding epoch lies within ``min_interval_s`` of them.

    Parameters
    ----------
    t_start, t_end : float
        Span covered by the IMU [s].
    t_aiding : (M,) float
        Epochs that must be keyframes (sorted), already restricted to ``[t_start, t_end]``.
    max_interval_s, min_interval_s : float
        Largest allowed interval; closest spacing of a fill keyframe to a kept epoch.

    Returns
    -------
    (K,) float, strictly increasing.
    """
    t = np.asarray(t_aiding, dtype=float)
    anchors = [t]
    if len(t) == 0 or t[0] - t_start > min_interval_s:
        anchors.append(np.array([t_start]))
    if len(t) == 0 or t_end - t[-1] > min_interval_s:
        anchors.append(np.array([t_end]))
    kf = np.unique(np.concatenate(anchors))
    gaps = np.diff(kf)
    n_fill = np.ceil(gaps / max_interval_s - 1e-9).astype(int) - 1
    fills = [kf[i] + gaps[i] * np.arange(1, n + 1) / (n + 1) for i, n in enumerate(n_fill) if n > 0]
    if fills:
        kf = np.unique(np.concatenate([kf] + fills))
    return kf


def index_of(t_kf: np.ndarray, t: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Index of each time ``t`` in the keyframe array (which must contain it exactly)."""
    i = np.clip(np.searchsorted(t_kf, t), 0, len(t_kf) - 1)
    j = np.clip(i - 1, 0, len(t_kf) - 1)
    best = np.where(np.abs(t_kf[i] - t) <= np.abs(t_kf[j] - t), i, j)
    if np.any(np.abs(t_kf[best] - t) > tol):
        raise ValueError("time not among the keyframes")
    return best
