"""IMU white-noise starting values from the Allan deviation of the stationary stretches.

Standing still, a gyro or accelerometer reads its bias plus noise; for white noise of density ``N`` the
overlapping Allan deviation is ``N / sqrt(tau)`` (IEEE Std 952), so ``N = adev(tau) * sqrt(tau)`` at
averaging times short enough that the bias instability does not yet show (here ``tau <= 1 s`` and at
most a tenth of the stretch), the median over 8 of them.  The stretches are those
:class:`fgnav.motion.StationaryDetector` finds with the sensors' speed evidence (GNSS, odometer, wheels).  One value per
sensor type (the model has one ARW and one VRW for all axes): the RMS over the axes, pooled over the
stretches by their length.

A starting value only: the variance-component iterations (:mod:`fgnav.noise.calibrate`) then take the
residuals' word.  A vehicle shakes more while driving than standing, so the stationary figure is a lower
bound of the driving noise -- still far closer than a datasheet off by 10x.
"""
from __future__ import annotations

import numpy as np

from ..motion import StationaryDetector

#: longest averaging time used [s]
TAU_MAX_S = 1.0


def overlapping_adev(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Overlapping Allan deviation of rate samples ``x`` at averaging factors ``m`` (samples per cluster).

    ``sigma^2(m) = sum_k (S[k + 2m] - 2 S[k + m] + S[k])^2 / (2 m^2 (N - 2m + 1))`` with ``S`` the
    cumulative sum (IEEE Std 952; allantools' ``oadev``).  Hand-written because allantools imports
    scipy.stats when it loads (1-14 s here, and ``fgnav run`` imports no scipy.stats:
    tests/test_install.py); tests/test_noise_calibration.py checks it against allantools.
    """
    S = np.concatenate([[0.0], np.cumsum(np.asarray(x, float))])
    out = np.empty(len(m))
    for i, mi in enumerate(np.asarray(m, int)):
        d = S[2 * mi:] - 2.0 * S[mi:-mi] + S[:-2 * mi]
        out[i] = np.sqrt(np.sum(d**2) / (2.0 * mi**2 * len(d)))
    return out


def white_density(x: np.ndarray, rate_hz: float, tau_max_s: float) -> float:
    """White-noise density [unit/sqrt(Hz)] of one axis's samples ``x`` from the overlapping Allan
    deviation at averaging times from one sample up to ``tau_max_s``."""
    n_max = max(1, int(tau_max_s * rate_hz))
    m = np.unique(np.round(np.geomspace(1, n_max, 8)).astype(int))
    return float(np.median(overlapping_adev(x, m) * np.sqrt(m / rate_hz)))


def allan_start(rec, min_duration_s: float, speed_evidence: tuple[np.ndarray, np.ndarray]) -> dict | None:
    """``{"imu_gyro": ARW [deg/sqrt(h)], "imu_accel": VRW [m/s/sqrt(h)], "stationary_s": total,
    "stretches": n}`` from the stationary stretches at least ``min_duration_s`` long, or None.

    ``speed_evidence`` ``(t_s, speed_mps)``: what the sensors say of the speed, the same as the ZUPT
    block is told (:func:`fgnav.graph.blocks.speed_evidence`)."""
    imu = rec.imu
    if imu is None or len(imu.t_s) < 100:
        return None
    t_v, v = speed_evidence
    det = StationaryDetector(min_duration_s=min_duration_s)
    spans = det.intervals(imu, rec.config.imu.noise, t_v, v)
    if not spans:
        return None
    rate = 1.0 / float(np.median(imu.dt_s))
    acc = {"gyro": [], "accel": []}
    weights = []
    for a, b in spans:
        m = (imu.t_s > a + 1.0) & (imu.t_s < b - 1.0)  # a second off each end: the stop's own jerk
        if m.sum() < 10 * rate:
            continue
        tau = min(TAU_MAX_S, m.sum() / rate / 10.0)
        acc["gyro"].append(np.sqrt(np.mean([white_density(imu.gyro_radps[m, c], rate, tau) ** 2 for c in range(3)])))
        acc["accel"].append(np.sqrt(np.mean([white_density(imu.accel_mps2[m, c], rate, tau) ** 2 for c in range(3)])))
        weights.append(float(m.sum()))
    if not weights:
        return None
    w = np.asarray(weights) / np.sum(weights)
    n_g = float(np.sqrt(np.sum(w * np.square(acc["gyro"]))))  # rad/s/sqrt(Hz) = rad/sqrt(s)
    n_a = float(np.sqrt(np.sum(w * np.square(acc["accel"]))))  # m/s^2/sqrt(Hz) = m/s/sqrt(s)
    return {"imu_gyro": float(np.degrees(n_g) * 60.0), "imu_accel": n_a * 60.0,
            "stationary_s": float(np.sum(weights) / rate), "stretches": len(weights)}
