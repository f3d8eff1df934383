"""The gyro bias of a foot-mounted IMU from the quiet part of the walk's starting standstill.

Why (docs/pedestrian.md, Real walks): on the x-io short walk the upstream method (x-io's Fusion AHRS,
tools/xio_walks.py --upstream) and fgnav's smoother were run on the same samples and the same stance
mask, one thing changed at a time (tools/xio_experiment.py).  Feeding the smoother's gyro bias into
the upstream pipeline turned its 0.077 m end error into 0.294 m; nothing else of the smoother did as
much (its stance mask: 0.097 m, the file reading: 0.098 m, the g unit: no change).  The smoother had
learnt the gyro bias from the walk -- from stance holds that say "the foot does not turn" while a real
foot rolls 4-10 deg in every stance, and from the swings' velocity closure -- and put it 0.3 deg/s
from what the standing foot shows (world-vertical component), a heading drift of ~6 deg over the 20 s
of walking.  Fusion takes the bias where the foot stands still and nowhere else; so does this.

The starting standstill (the walk's first stance, at least ``WalkOptions.min_standstill_s``) is not
still throughout: the walker shifts weight (rates up to 20 deg/s on the short walk) and the first
step's heel lift is inside SHOE's stance.  The quiet samples are those of runs at least
``period_s`` long in which every gyro axis stays below ``threshold_dps`` -- Fusion's own rule
(``FusionBias``: 3 deg/s, 3 s).  Their mean is the bias (the Earth rate, 0.004 deg/s, is removed by the
caller); its sigma is the standard error of that mean combined with the IMU model's bias instability,
so the prior is as tight as the standstill says and the bias process carries it through the walk.
"""
from __future__ import annotations

import numpy as np

from ..masks import true_runs

#: Fusion's stationary test (FusionBias): every axis below this rate [deg/s] ...
QUIET_THRESHOLD_DPS = 3.0
#: ... for at least this long [s]
QUIET_PERIOD_S = 3.0


def quiet_mask(t_s: np.ndarray, gyro_radps: np.ndarray, threshold_dps: float = QUIET_THRESHOLD_DPS,
               period_s: float = QUIET_PERIOD_S) -> np.ndarray:
    """Samples inside runs of at least ``period_s`` where every gyro axis is below ``threshold_dps``."""
    below = np.all(np.abs(gyro_radps) < np.radians(threshold_dps), axis=1)
    out = np.zeros(len(t_s), bool)
    for a, b in true_runs(below):
        if t_s[b - 1] - t_s[a] >= period_s:
            out[a:b] = True
    return out


def standstill_gyro_bias(t_s: np.ndarray, gyro_radps: np.ndarray, instability_radps: float,
                         threshold_dps: float = QUIET_THRESHOLD_DPS,
                         period_s: float = QUIET_PERIOD_S) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Mean gyro [rad/s] over the quiet samples of a standstill's samples, its sigma per axis, and their
    duration [s]; None when no run of ``period_s`` is quiet (the caller keeps its own prior).

    ``t_s``, ``gyro_radps``: the standstill's samples only (body axes); ``instability_radps``: the IMU
    model's gyro bias instability, combined with the standard error of the mean.  The samples are
    correlated (a standing foot sways), so the standard error uses one independent sample per 0.1 s.
    """
    q = quiet_mask(t_s, gyro_radps, threshold_dps, period_s)
    if not q.any():
        return None
    w = gyro_radps[q]
    seconds = float(np.sum(np.diff(t_s)[q[1:]]))
    n_eff = max(seconds / 0.1, 1.0)
    sigma = np.hypot(w.std(axis=0) / np.sqrt(n_eff), instability_radps)
    return w.mean(axis=0), sigma, seconds
