"""The pose between two keyframes (fgnav.graph.interpolation): Jacobians against numerical derivatives
of GTSAM's retractions, the position against the constant-velocity model's conditional mean computed
by Gaussian conditioning, the attitude against GTSAM's Rot3 interpolation."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from fgnav.graph.interpolation import interpolate, so3_right_jacobian
from fgnav.transform import exp_so3, log_so3

RNG = np.random.default_rng(11)


def _state(rot_sigma=0.6):
    return (gtsam.Pose3(gtsam.Rot3.Expmap(RNG.normal(0, rot_sigma, 3)), RNG.normal(0, 5, 3)), RNG.normal(0, 2, 3))


def _interp(Xi, vi, Xj, vj, s, dt):
    R, p, J = interpolate(Xi.rotation().matrix()[None], Xi.translation()[None], vi[None],
                          Xj.rotation().matrix()[None], Xj.translation()[None], vj[None], np.array([s]), np.array([dt]))
    return R[0], p[0], {k: v[0] for k, v in J.items()}


def _tangent(R0, p0, R1, p1):
    """``[dtheta, dp_w]`` taking (R0, p0) to (R1, p1)."""
    return np.concatenate([gtsam.Rot3.Logmap(gtsam.Rot3(R0).between(gtsam.Rot3(R1))), p1 - p0])


@pytest.mark.parametrize("s", [0.0, 0.13, 0.5, 0.87, 1.0])
@pytest.mark.parametrize("rot_sigma", [1e-7, 0.05, 0.6])
def test_interpolation_jacobians_match_numerical(s, rot_sigma):
    dt, eps = 0.37, 1e-6
    for _ in range(3):
        (Xi, vi), (Xj, vj) = _state(), _state()
        Xj = gtsam.Pose3(Xi.rotation().compose(gtsam.Rot3.Expmap(RNG.normal(0, rot_sigma, 3))), Xj.translation())
        R0, p0, J = _interp(Xi, vi, Xj, vj, s, dt)
        for name, n in (("x_i", 6), ("v_i", 3), ("x_j", 6), ("v_j", 3)):
            num = np.zeros((6, n))
            for k in range(n):
                d = np.zeros(n)
                d[k] = eps
                out = []
                for sign in (1, -1):
                    args = [Xi, vi, Xj, vj]
                    slot = {"x_i": 0, "v_i": 1, "x_j": 2, "v_j": 3}[name]
                    args[slot] = args[slot].retract(sign * d) if n == 6 else args[slot] + sign * d
                    R1, p1, _ = _interp(*args, s, dt)
                    out.append(_tangent(R0, p0, R1, p1))
                num[:, k] = (out[0] - out[1]) / (2 * eps)
            assert np.allclose(J[name], num, atol=1e-6), (name, J[name] - num)


def test_position_is_the_constant_velocity_models_conditional_mean():
    """Integrated white noise conditioned on both ends, computed by Gaussian conditioning."""
    q, dt = 0.7, 0.9
    F = lambda t: np.array([[1.0, t], [0.0, 1.0]])  # noqa: E731
    Q = lambda t: q**2 * np.array([[t**3 / 3, t**2 / 2], [t**2 / 2, t]])  # noqa: E731
    (Xi, vi), (Xj, vj) = _state(), _state()
    for tau in (0.1, 0.45, 0.8):
        mean = []
        for ax in range(3):
            xi = np.array([Xi.translation()[ax], vi[ax]])
            xj = np.array([Xj.translation()[ax], vj[ax]])
            gain = Q(tau) @ F(dt - tau).T @ np.linalg.inv(Q(dt))
            mean.append((F(tau) @ xi + gain @ (xj - F(dt) @ xi))[0])
        _, p, _ = _interp(Xi, vi, Xj, vj, tau / dt, dt)
        assert np.allclose(p, mean, atol=1e-12)


def test_attitude_is_gtsams_geodesic():
    (Xi, vi), (Xj, vj) = _state(), _state()
    for s in (0.2, 0.7):
        R, _, _ = _interp(Xi, vi, Xj, vj, s, 1.0)
        ref = Xi.rotation().compose(gtsam.Rot3.Expmap(s * gtsam.Rot3.Logmap(Xi.rotation().between(Xj.rotation()))))
        assert np.allclose(R, ref.matrix(), atol=1e-12)


def test_so3_helpers_against_gtsam():
    for w in (RNG.normal(0, 1, 3), np.array([1e-7, -2e-7, 3e-8])):
        assert np.allclose(exp_so3(w[None])[0], gtsam.Rot3.Expmap(w).matrix(), atol=1e-12)
        assert np.allclose(log_so3(exp_so3(w[None]))[0], w, atol=1e-10)
        assert np.allclose(so3_right_jacobian(w[None])[0], gtsam.Rot3.ExpmapDerivative(w), atol=1e-10)
