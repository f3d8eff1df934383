"""Target motion models and rig measurement models on the ground plane (plain numpy).

The target moves in the horizontal plane of the working frame ``w`` (east ``e``, north ``n``) [m].

States
------
- constant velocity, ``CV``: ``[e, n, ve, vn]`` (m, m/s);
- constant turn rate and velocity, ``CTRV``: ``[e, n, v, psi, omega]`` -- speed [m/s], course ``psi``
  counter-clockwise from east [rad] (the output tables give the heading clockwise from north), turn
  rate [rad/s].

Process noise: CV, white acceleration of density ``q_accel`` [m^2/s^3] per axis (exact discretisation);
CTRV, white longitudinal acceleration ``q_accel`` and white yaw acceleration ``q_yaw`` [rad^2/s^3],
integrated exactly for the model linearised at the start of the step, plus a tiny ``jitter`` so the
covariance stays invertible at zero speed.

Measurements (functions of ``p = (e, n)`` and ``v = (ve, vn)``; each with its Jacobians):
- ground-plane position from the camera: ``z = p`` (covariance from the pixel back-projection);
- lidar range ``|p - l|``, bearing ``atan2`` of ``p - l`` in the lidar frame (yaw ``psi_l``), range
  rate ``(p - l).(v - v_l) / |p - l|``, with ``l, v_l`` the lidar's position and velocity.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def wrap(a):
    """Angles wrapped into [-pi, pi)."""
    return np.mod(np.asarray(a, float) + np.pi, 2 * np.pi) - np.pi


@dataclass(frozen=True)
class CVModel:
    """Constant-velocity target, state ``[e, n, ve, vn]``."""

    q_accel: float = 0.05
    name: str = "cv"
    dim: int = 4
    angle_rows: tuple = ()

    def predict(self, x, dt):
        return self.F(x, dt) @ x

    def F(self, x, dt):
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        return F

    def Q(self, x, dt):
        q = self.q_accel
        Q = np.zeros((4, 4))
        Q[0, 0] = Q[1, 1] = q * dt**3 / 3
        Q[0, 2] = Q[2, 0] = Q[1, 3] = Q[3, 1] = q * dt**2 / 2
        Q[2, 2] = Q[3, 3] = q * dt
        return Q

    def position(self, x):
        return np.asarray(x)[..., :2]

    def velocity(self, x):
        return np.asarray(x)[..., 2:4]

    def dvelocity(self, x):
        """Jacobian of the velocity ``(2, 4)``."""
        J = np.zeros((2, 4))
        J[0, 2] = J[1, 3] = 1.0
        return J

    def from_pv(self, p, v):
        return np.concatenate([p, v])


@dataclass(frozen=True)
class CTRVModel:
    """Constant turn rate and velocity target, state ``[e, n, v, psi, omega]``."""

    q_accel: float = 0.05
    q_yaw: float = 0.05
    jitter: float = 1e-8
    name: str = "ctrv"
    dim: int = 5
    angle_rows: tuple = (3,)

    # The arc written without a branch at w = 0: with phi = psi + w dt / 2 and a = w dt / 2,
    # sin(psi + w dt) - sin(psi) = 2 cos(phi) sin(a), so e' = e + v dt sinc(a) cos(phi) (same for n):
    # exact for every w and free of the cancellation of v / w (sin(psi + w dt) - sin psi) at small w.
    @staticmethod
    def _sinc(a):
        """``sin(a) / a`` and its derivative, stable at ``a = 0``."""
        S = np.sinc(a / np.pi)
        dS = -a / 3.0 + a**3 / 30.0 if abs(a) < 1e-4 else (a * np.cos(a) - np.sin(a)) / a**2
        return S, dS

    def predict(self, x, dt):
        e, n, v, psi, w = x
        phi = psi + 0.5 * w * dt
        S, _ = self._sinc(0.5 * w * dt)
        return np.array([e + v * dt * S * np.cos(phi), n + v * dt * S * np.sin(phi), v, psi + w * dt, w])

    def F(self, x, dt):
        e, n, v, psi, w = x
        phi = psi + 0.5 * w * dt
        S, dS = self._sinc(0.5 * w * dt)
        c, s = np.cos(phi), np.sin(phi)
        F = np.eye(5)
        F[0, 2], F[1, 2] = dt * S * c, dt * S * s
        F[0, 3], F[1, 3] = -v * dt * S * s, v * dt * S * c
        F[0, 4] = v * dt * 0.5 * dt * (dS * c - S * s)
        F[1, 4] = v * dt * 0.5 * dt * (dS * s + S * c)
        F[3, 4] = dt
        return F

    def Q(self, x, dt):
        # continuous model linearised at x, dx = A x + G w; A is nilpotent (omega -> psi -> position,
        # A^3 = 0), so Phi(s) = I + A s + A^2 s^2 / 2 exactly and the integral
        # Q = int_0^dt Phi(s) Qc Phi(s)^T ds is a sum of nine closed-form terms (what Van Loan's
        # matrix exponential gives, without computing one)
        e, n, v, psi, w = x
        A = np.zeros((5, 5))
        A[0, 2], A[1, 2] = np.cos(psi), np.sin(psi)
        A[0, 3], A[1, 3] = -v * np.sin(psi), v * np.cos(psi)
        A[3, 4] = 1.0
        Qc = np.zeros((5, 5))
        Qc[2, 2], Qc[4, 4] = self.q_accel, self.q_yaw
        P = [np.eye(5), A, A @ A]
        fact = (1.0, 1.0, 2.0)
        Q = np.zeros((5, 5))
        for i in range(3):
            for j in range(3):
                Q += P[i] @ Qc @ P[j].T * dt ** (i + j + 1) / (fact[i] * fact[j] * (i + j + 1))
        return 0.5 * (Q + Q.T) + self.jitter * np.eye(5)

    def position(self, x):
        return np.asarray(x)[..., :2]

    def velocity(self, x):
        x = np.asarray(x)
        return np.stack([x[..., 2] * np.cos(x[..., 3]), x[..., 2] * np.sin(x[..., 3])], axis=-1)

    def dvelocity(self, x):
        v, psi = x[2], x[3]
        J = np.zeros((2, 5))
        J[0, 2], J[1, 2] = np.cos(psi), np.sin(psi)
        J[0, 3], J[1, 3] = -v * np.sin(psi), v * np.cos(psi)
        return J

    def from_pv(self, p, v):
        return np.array([p[0], p[1], np.hypot(v[0], v[1]), np.arctan2(v[1], v[0]), 0.0])


MODELS = {"cv": CVModel, "ctrv": CTRVModel}


@dataclass(frozen=True)
class LidarMeasurementModel:
    """Range, bearing and range rate of the target from a 2-D lidar (its plane level).

    ``l_w`` (2,), ``psi_l`` lidar yaw (counter-clockwise from east) [rad], ``vl_w`` (2,) lidar velocity.
    """

    def predict(self, p, v, l_w, psi_l, vl_w):
        d = p - l_w
        r = np.hypot(d[0], d[1])
        b = wrap(np.arctan2(d[1], d[0]) - psi_l)
        rr = d @ (v - vl_w) / r
        return np.array([r, b, rr])

    def jacobians(self, p, v, l_w, psi_l, vl_w):
        """``(3, 2)`` Jacobians of ``[range, bearing, range_rate]`` w.r.t. ``p`` and ``v``."""
        d = p - l_w
        r2 = d @ d
        r = np.sqrt(r2)
        u = d / r
        dv = v - vl_w
        Jp = np.zeros((3, 2))
        Jv = np.zeros((3, 2))
        Jp[0] = u
        Jp[1] = np.array([-d[1], d[0]]) / r2
        Jp[2] = dv / r - (d @ dv) * d / r**3
        Jv[2] = u
        return Jp, Jv
