"""Stance detection for a foot-mounted IMU: the SHOE detector (stance hypothesis optimal estimator).

Skog, Handel, Nilsson, Rantakokko, "Zero-velocity detection -- an algorithm evaluation", IEEE TBME
2010: over a window of W samples, the generalised likelihood ratio test of "the foot is still" is

    T_k = 1/W sum_l [ |a_l - g abar / |abar||^2 / sigma_a^2 + |w_l|^2 / sigma_w^2 ]

(``abar`` the window's mean specific force, ``g`` gravity), and the foot is in stance where
``T_k < threshold``.  Expanding the square, the window mean of the first term is
``mean|a|^2 - 2 g |abar| + g^2``, so the whole statistic is three moving averages: vectorised, about
20 ms for 10 minutes at 200 Hz.

Short misdetections are cleaned afterwards: stances shorter than ``min_stance_s`` are dropped (a
still moment in the swing) and gaps shorter than ``min_swing_s`` inside a stance are filled (a heel
strike shock inside the stance).  ``trim_s`` (default 0) then shortens every stance at both ends
(not at the recording's first and last sample, the standstills that anchor a walk): a real foot rolls
heel to toe there, 4-10 deg within each SHOE stance of the x-io walks (docs/pedestrian.md, Real walks).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..masks import true_runs


@dataclass(frozen=True)
class ShoeOptions:
    """SHOE settings; the defaults are for walking with a MEMS IMU at 100-1000 Hz.

    The "sigmas" are the motion a standing foot still has (it rolls from heel to toe), not the sensor
    noise: with sensor-noise sigmas (OpenShoe's 0.01 m/s^2, 0.1 deg/s) the walking stances of the x-io
    walks in ../shared/data merge with the swings at any threshold or vanish.  With these defaults the
    70.7 s x-io long walk (26 s of it standing) gives 39 stances of median 0.35 s, its cadence, and the
    41.6 s short walk 17 (``tests/test_pedestrian.py``).
    """

    #: window of the test [s]
    window_s: float = 0.04
    #: specific-force and rate scatter of a foot in stance [m/s^2], [rad/s]
    sigma_accel_mps2: float = 0.5
    sigma_gyro_radps: float = np.radians(10.0)
    #: stance where the statistic (per degree of freedom) is below this
    threshold: float = 4.0
    #: stances shorter than this are dropped, swing gaps shorter than this filled [s]
    min_stance_s: float = 0.08
    min_swing_s: float = 0.05
    #: each stance shortened by this at both ends (not at the recording's start and end) [s]
    trim_s: float = 0.0
    #: gravity [m/s^2]
    g_mps2: float = 9.80665


def _moving_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving mean over ``n`` samples (shorter at the ends)."""
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)])
    k = np.arange(len(x))
    lo = np.clip(k - n // 2, 0, len(x))
    hi = np.clip(k - n // 2 + n, 0, len(x))
    return (c[hi] - c[lo]) / (hi - lo).reshape((-1,) + (1,) * (x.ndim - 1))


def shoe_statistic(t_s: np.ndarray, gyro_radps: np.ndarray, accel_mps2: np.ndarray,
                   opt: ShoeOptions = ShoeOptions()) -> np.ndarray:
    """The SHOE statistic ``T_k`` per sample, divided by its degrees of freedom (6: about 1 at rest)."""
    dt = float(np.median(np.diff(t_s)))
    n = max(int(round(opt.window_s / dt)), 1)
    a2 = _moving_mean(np.sum(accel_mps2 ** 2, axis=1), n)
    abar = np.linalg.norm(_moving_mean(accel_mps2, n), axis=1)
    w2 = _moving_mean(np.sum(gyro_radps ** 2, axis=1), n)
    acc_term = np.maximum(a2 - 2.0 * opt.g_mps2 * abar + opt.g_mps2 ** 2, 0.0) / opt.sigma_accel_mps2 ** 2
    return (acc_term + w2 / opt.sigma_gyro_radps ** 2) / 6.0


def detect_stance(t_s: np.ndarray, gyro_radps: np.ndarray, accel_mps2: np.ndarray,
                  opt: ShoeOptions = ShoeOptions()) -> np.ndarray:
    """Boolean stance mask per sample (SHOE, then the short-run clean-up)."""
    still = shoe_statistic(t_s, gyro_radps, accel_mps2, opt) < opt.threshold
    dt = float(np.median(np.diff(t_s)))
    for a, b in true_runs(~still):  # short swings inside a stance: filled
        if a > 0 and b < len(still) and (b - a) * dt < opt.min_swing_s:
            still[a:b] = True
    for a, b in true_runs(still):  # short stances inside a swing: dropped
        if (b - a) * dt < opt.min_stance_s:
            still[a:b] = False
    n = int(round(opt.trim_s / dt))
    if n > 0:
        for a, b in true_runs(still):
            lo = a if a == 0 else a + n
            hi = b if b == len(still) else b - n
            if hi <= lo:  # shorter than the trim: its middle sample
                lo = (a + b) // 2
                hi = lo + 1
            still[a:lo] = False
            still[hi:b] = False
    return still


def stance_intervals(t_s: np.ndarray, stance: np.ndarray) -> list[tuple[float, float]]:
    """``(start_s, end_s)`` of every stance."""
    return [(float(t_s[a]), float(t_s[b - 1])) for a, b in true_runs(stance)]
