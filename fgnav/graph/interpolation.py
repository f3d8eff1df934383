"""The pose at a time between two keyframes, from their poses and velocities, with its Jacobians.

A measurement stamped between keyframes ``i`` and ``j = i + 1`` (a range to one anchor, any scalar aid)
is tied to both through the motion model instead of getting a keyframe of its own
(docs/ranges.md#ranges-at-their-own-time-stamps).

Position: the cubic Hermite polynomial through ``p_i, v_i`` and ``p_j, v_j`` (``s = (t - t_i)/dt``)::

    p(t) = h00(s) p_i + h10(s) dt v_i + h01(s) p_j + h11(s) dt v_j

This is exactly the mean of the white-noise-acceleration (constant-velocity) motion model of
:mod:`fgnav.graph.kinematic` conditioned on both keyframes: the integrated Wiener process interpolates
by cubic splines (Barfoot, Tong, Sarkka 2014, "Batch continuous-time trajectory estimation as
exactly sparse Gaussian process regression").  With an IMU between the keyframes it is the
interpolation of the preintegrated motion: over a 0.1 s interval its error is below
``dt^4/384 max|d^4p/dt^4|`` (micrometres for a car or a robot), so both backbones share it.

Attitude: the geodesic ``R(t) = R_i Exp(s Log(R_i^T R_j))``.

Jacobians in GTSAM's ``Pose3`` / ``NavState`` conventions: attitude perturbed on the right
(``R Exp(dtheta)``), position ``p_w + R dp`` (body axes), velocity ``v_w + dv`` (working frame).
The interpolated pose's perturbation is returned as ``[dtheta(t), dp_w(t)]`` (position in the working
frame, so that a sensor model's Jacobian w.r.t. antenna position chains directly).  With
``phi = Log(R_i^T R_j)``::

    d dtheta(t) / d dtheta_i = Exp(s phi)^T - s Jr(s phi) Jl^-1(phi)
    d dtheta(t) / d dtheta_j = s Jr(s phi) Jr^-1(phi)

(``Jr``, ``Jl`` the right and left Jacobians of SO(3)); tested against numerical derivatives of the
``Pose3``/``Vector`` retractions (``tests/test_interpolation.py``).  Plain numpy, vectorised over
measurements.
"""
from __future__ import annotations

import numpy as np

from ..transform import exp_so3, log_so3, skew

#: below this rotation angle the SO(3) Jacobians use their Taylor series [rad]
_SMALL = 1e-5


def so3_right_jacobian(w: np.ndarray) -> np.ndarray:
    """``Jr(w)``: ``Exp(w + dw) = Exp(w) Exp(Jr(w) dw)``, ``(N, 3, 3)``."""
    w = np.asarray(w, float).reshape(-1, 3)
    th = np.linalg.norm(w, axis=1)
    W = skew(w)
    small = th < _SMALL
    t = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(th)) / t**2)
    b = np.where(small, 1.0 / 6.0 - th**2 / 120.0, (th - np.sin(th)) / t**3)
    return np.eye(3) - a[:, None, None] * W + b[:, None, None] * (W @ W)


def so3_right_jacobian_inv(w: np.ndarray) -> np.ndarray:
    """``Jr(w)^-1``: ``Log(Exp(w) Exp(d)) = w + Jr(w)^-1 d``, ``(N, 3, 3)``."""
    w = np.asarray(w, float).reshape(-1, 3)
    th = np.linalg.norm(w, axis=1)
    W = skew(w)
    small = th < _SMALL
    t = np.where(small, 1.0, th)
    c = np.where(small, 1.0 / 12.0 + th**2 / 720.0, 1.0 / t**2 - (1.0 + np.cos(th)) / (2.0 * t * np.sin(t)))
    return np.eye(3) + 0.5 * W + c[:, None, None] * (W @ W)


def hermite_weights(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cubic Hermite basis ``h00, h10, h01, h11`` at fractions ``s`` of the interval."""
    s = np.asarray(s, float)
    s2, s3 = s * s, s * s * s
    return 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2


def interpolate(R_i, p_i, v_i, R_j, p_j, v_j, s, dt_s) -> tuple[np.ndarray, np.ndarray, dict]:
    """Pose at fractions ``s`` of the intervals ``[t_i, t_j]`` (length ``dt_s`` [s]) and its Jacobians.

    Parameters
    ----------
    R_i, R_j : (N, 3, 3)
        Attitudes ``R_wb`` at the two keyframes.
    p_i, p_j, v_i, v_j : (N, 3)
        Positions ``p_w`` [m] and velocities ``v_w`` [m/s] at the two keyframes.
    s, dt_s : (N,)

    Returns
    -------
    R_wb (N,3,3), p_w (N,3), and a dict of Jacobians of ``[dtheta(t), dp_w(t)]``: ``x_i``, ``x_j``
    (N,6,6) w.r.t. the keyframes' ``Pose3`` tangent ``[dtheta, dp]``, ``v_i``, ``v_j`` (N,6,3) w.r.t.
    their velocities.
    """
    R_i, R_j = np.asarray(R_i, float), np.asarray(R_j, float)
    s = np.asarray(s, float)
    dt = np.asarray(dt_s, float)
    h00, h10, h01, h11 = hermite_weights(s)
    p_t = h00[:, None] * p_i + (h10 * dt)[:, None] * v_i + h01[:, None] * p_j + (h11 * dt)[:, None] * v_j
    phi = log_so3(np.einsum("nji,njk->nik", R_i, R_j))
    sphi = s[:, None] * phi
    E = exp_so3(sphi)
    R_t = R_i @ E
    Jr_s = so3_right_jacobian(sphi)
    D_j = s[:, None, None] * Jr_s @ so3_right_jacobian_inv(phi)
    D_i = np.transpose(E, (0, 2, 1)) - s[:, None, None] * Jr_s @ so3_right_jacobian_inv(-phi)
    n = len(s)
    J_xi = np.zeros((n, 6, 6))
    J_xj = np.zeros((n, 6, 6))
    J_xi[:, :3, :3] = D_i
    J_xj[:, :3, :3] = D_j
    J_xi[:, 3:, 3:] = h00[:, None, None] * R_i
    J_xj[:, 3:, 3:] = h01[:, None, None] * R_j
    J_vi = np.zeros((n, 6, 3))
    J_vj = np.zeros((n, 6, 3))
    J_vi[:, 3:, :] = (h10 * dt)[:, None, None] * np.eye(3)
    J_vj[:, 3:, :] = (h11 * dt)[:, None, None] * np.eye(3)
    return R_t, p_t, {"x_i": J_xi, "x_j": J_xj, "v_i": J_vi, "v_j": J_vj}
