"""Differential-drive wheel odometry: planar motion between two times, with its covariance.

Plain numpy, shared by the factor graph (:mod:`fgnav.graph.wheel_block` turns each keyframe
interval into a ``BetweenFactorPose3``) and by the Kalman baselines.

Model (axle frame ``o``: x forward, y left, z up, at the centre of the axle)
---------------------------------------------------------------------------
Forward speed ``v = (v_l + v_r) / 2`` and yaw rate ``omega = (v_r - v_l) / b`` (track width ``b``) are
constant over each piece of a sample.  The planar pose ``(x, y, psi)`` relative to the start of the
interval is integrated with the midpoint rule ``x += v d cos(psi + omega d / 2)``,
``y += v d sin(psi + omega d / 2)``, ``psi += omega d`` (exact for straight pieces, error
``O(v d^3 omega^2)`` in arcs), and its covariance propagated to first order from the per-sample wheel
speed sigmas.  Samples straddling an interval boundary are split (each part keeps the sample's mean
speeds; the noise of one sample shared by two intervals is treated as independent).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PlanarIncrement:
    """Motion of the axle frame over one interval.

    Attributes
    ----------
    xy_m : (2,) float
        Position at the end in the frame at the start [m].
    psi_rad : float
        Heading change (counter-clockwise about z up) [rad].
    P : (3, 3) float
        Covariance of ``(x, y, psi)`` [m^2, m rad, rad^2].
    distance_m : float
        Distance travelled (integral of ``|v|``) [m].
    samples : int
        Samples (or parts of samples) used.
    """

    xy_m: np.ndarray
    psi_rad: float
    P: np.ndarray
    distance_m: float
    samples: int


def integrate(t_s, dt_s, v_left, v_right, sigma_left, sigma_right, track_width_m: float, t_a: float, t_b: float) -> PlanarIncrement:
    """Integrate wheel speeds over ``(t_a, t_b]``.

    Parameters
    ----------
    t_s, dt_s : (N,) float
        Sample times (end of each sample's interval) and intervals [s].
    v_left, v_right, sigma_left, sigma_right : (N,) float
        Mean wheel speeds and their 1-sigma [m/s].
    track_width_m : float
    t_a, t_b : float
        Interval [s].
    """
    t_beg = t_s - dt_s
    k0 = int(np.searchsorted(t_s, t_a, side="right"))
    k1 = int(np.searchsorted(t_beg, t_b, side="left"))
    x = np.zeros(3)
    P = np.zeros((3, 3))
    dist, n = 0.0, 0
    b = float(track_width_m)
    M = np.array([[0.5, 0.5], [-1.0 / b, 1.0 / b]])  # (v, omega) from (v_l, v_r)
    for k in range(k0, min(k1, len(t_s))):
        lo, hi = max(t_beg[k], t_a), min(t_s[k], t_b)
        d = hi - lo
        if d <= 0:
            continue
        v = 0.5 * (v_left[k] + v_right[k])
        w = (v_right[k] - v_left[k]) / b
        psi_m = x[2] + 0.5 * w * d
        c, s = np.cos(psi_m), np.sin(psi_m)
        F = np.array([[1.0, 0.0, -v * d * s], [0.0, 1.0, v * d * c], [0.0, 0.0, 1.0]])
        G = np.array([[d * c, -0.5 * v * d * d * s], [d * s, 0.5 * v * d * d * c], [0.0, d]]) @ M
        Q = np.diag([sigma_left[k] ** 2, sigma_right[k] ** 2])
        P = F @ P @ F.T + G @ Q @ G.T
        x = x + np.array([v * d * c, v * d * s, w * d])
        dist += abs(v) * d
        n += 1
    return PlanarIncrement(x[:2].copy(), float(x[2]), P, dist, n)


def increment_pose_covariance(inc: PlanarIncrement, sigma_lateral: float, sigma_vertical: float, sigma_tilt: float) -> np.ndarray:
    """6x6 covariance of the increment in GTSAM's ``Pose3`` tangent at the measured pose.

    Order ``[roll, pitch, yaw, x, y, z]``; the translation part is expressed in the end frame
    (``T_meas Exp(xi)``: ``xi_t = R_meas^T (t - t_meas)``).  The wheels measure ``x, y, yaw``;
    ``sigma_lateral`` (extra sideways slip), ``sigma_vertical`` and ``sigma_tilt`` (roll and pitch)
    are the planar-motion assumption's sigmas for the whole interval.
    """
    c, s = np.cos(inc.psi_rad), np.sin(inc.psi_rad)
    Rt = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # R_meas^T on (x, y, psi)
    P3 = Rt @ inc.P @ Rt.T
    out = np.zeros((6, 6))
    idx = [3, 4, 2]  # x, y, yaw positions in the tangent
    for a in range(3):
        for b in range(3):
            out[idx[a], idx[b]] = P3[a, b]
    out[4, 4] += sigma_lateral**2
    out[5, 5] = sigma_vertical**2
    out[0, 0] = out[1, 1] = sigma_tilt**2
    return 0.5 * (out + out.T)
