"""Error-state layout of the Kalman baselines, injection/reset, and the map to GTSAM's tangent spaces.

State (the graph's variables, same meaning and units)
-----------------------------------------------------
Nominal ``x``: attitude ``R_wb``, position ``p_w`` [m] and velocity ``v_w`` [m/s] of the IMU in the
working frame ``w``; IMU bias ``b = [accel m/s^2, gyro rad/s]`` (body axes, the *total* bias, as the
graph's ``B`` nodes); its turn-on constant ``m`` (the graph's ``M(0)``, present when a component is
Gauss-Markov); the GNSS receiver position bias ``g`` in ENU at the epoch [m] (the graph's ``G``
nodes), present when the dataset configures ``gnss.position_bias``; the calibration states ``c`` of
the aiding sensors in use (odometer scale factor and mounting angles, range offsets and scale
factors, uncertain beacon positions: :class:`fgnav.kalman.aiding.CalibrationStates` says which and
where), additive, in the units of the graph's variables.

Error ``dx`` (the filter's state), in this order::

    dp_w (3)  dv_w (3)  dtheta_b (3)  db (6: accel, gyro)  [dm (6)]  [dg_n (3)]  [dc (n_cal)]

with ``p = p_hat + dp_w``, ``v = v_hat + dv_w``, ``R = R_hat Exp(dtheta_b)`` (GTSAM's right
perturbation, body axes), and additive biases.  GTSAM's ``Pose3`` tangent ``[xi_rot, xi_trans]`` is
``R Exp(xi_rot)``, ``p + R xi_trans`` to first order, so ``xi_rot = dtheta_b`` and
``xi_trans = R_wb^T dp_w``: :func:`error_to_pose_tangent` is that map, used both for measurement
Jacobians (:func:`pose_jacobian_to_error`) and for covariances (:func:`pose_covariance`).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..transform import skew
from . import so3


@dataclass(frozen=True)
class StateLayout:
    """Index slices of the error state.

    Parameters
    ----------
    use_turn_on : bool
        Include the 6 turn-on bias states ``dm`` (some bias component is Gauss-Markov).
    use_gnss_bias : bool
        Include the 3 GNSS position-bias states ``dg_n``.
    n_cal : int
        Number of calibration states ``dc`` of the aiding sensors (last in the error state).
    """

    use_turn_on: bool
    use_gnss_bias: bool
    n_cal: int = 0

    P = slice(0, 3)
    V = slice(3, 6)
    TH = slice(6, 9)
    B = slice(9, 15)
    BA = slice(9, 12)
    BG = slice(12, 15)

    @property
    def M(self) -> slice | None:
        return slice(15, 21) if self.use_turn_on else None

    @property
    def G(self) -> slice | None:
        if not self.use_gnss_bias:
            return None
        s = 21 if self.use_turn_on else 15
        return slice(s, s + 3)

    @property
    def n_nav(self) -> int:
        """States before the calibration block (navigation, IMU and GNSS biases)."""
        return 15 + 6 * self.use_turn_on + 3 * self.use_gnss_bias

    @property
    def C(self) -> slice | None:
        """The calibration states, or None when there are none."""
        return slice(self.n_nav, self.n_nav + self.n_cal) if self.n_cal else None

    @property
    def n(self) -> int:
        return self.n_nav + self.n_cal

    @property
    def pose_index(self) -> np.ndarray:
        """Indices of ``[dtheta, dp_w]`` (the order of GTSAM's Pose3 tangent)."""
        return np.r_[6:9, 0:3]


@dataclass(frozen=True)
class NominalState:
    """Nominal (whole) state; see the module docstring for frames and units.

    Attributes
    ----------
    R_wb : (3, 3)
    p_w, v_w : (3,)
    b : (6,) total IMU bias ``[accel m/s^2, gyro rad/s]``
    m : (6,) turn-on part (zeros and unused when not estimated)
    g_n : (3,) GNSS position bias [m] (zeros and unused when not estimated)
    c : (n_cal,) calibration states of the aiding sensors (empty when there are none)
    """

    R_wb: np.ndarray
    p_w: np.ndarray
    v_w: np.ndarray
    b: np.ndarray
    m: np.ndarray
    g_n: np.ndarray
    c: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def inject(self, dx: np.ndarray, layout: StateLayout) -> NominalState:
        """The state ``self (+) dx`` (closed-loop correction)."""
        m = self.m + dx[layout.M] if layout.M is not None else self.m
        g = self.g_n + dx[layout.G] if layout.G is not None else self.g_n
        c = self.c + dx[layout.C] if layout.C is not None else self.c
        return NominalState(self.R_wb @ so3.exp(dx[layout.TH]), self.p_w + dx[layout.P], self.v_w + dx[layout.V],
                            self.b + dx[layout.B], m, g, c)

    def minus(self, other: NominalState, layout: StateLayout) -> np.ndarray:
        """Error ``dx`` with ``other (+) dx == self``."""
        dx = np.zeros(layout.n)
        dx[layout.P] = self.p_w - other.p_w
        dx[layout.V] = self.v_w - other.v_w
        dx[layout.TH] = so3.log(other.R_wb.T @ self.R_wb)
        dx[layout.B] = self.b - other.b
        if layout.M is not None:
            dx[layout.M] = self.m - other.m
        if layout.G is not None:
            dx[layout.G] = self.g_n - other.g_n
        if layout.C is not None:
            dx[layout.C] = self.c - other.c
        return dx

    def copy_with(self, **kw) -> NominalState:
        return replace(self, **kw)


def reset_jacobian(dtheta: np.ndarray, layout: StateLayout) -> np.ndarray:
    """Jacobian of the error after injecting ``dtheta`` w.r.t. the error before it.

    The new attitude error ``dtheta+`` satisfies ``Exp(dtheta) Exp(dtheta+) = Exp(dtheta_true)``,
    so ``dtheta+ = dtheta_true - dtheta - 0.5 dtheta x dtheta_true + ...``: the block is
    ``I - 0.5 [dtheta]x``; every other block is the identity.
    """
    G = np.eye(layout.n)
    G[layout.TH, layout.TH] -= 0.5 * skew(dtheta)
    return G


def error_to_pose_tangent(R_wb: np.ndarray) -> np.ndarray:
    """Linear map ``T`` (6x6, or (K,6,6)) from ``[dtheta_b, dp_w]`` to GTSAM's Pose3 tangent ``[xi_rot, xi_trans]``.

    ``xi_rot = dtheta_b`` and ``xi_trans = R_wb^T dp_w`` (first order).
    """
    R_wb = np.asarray(R_wb, dtype=float)
    T = np.zeros(R_wb.shape[:-2] + (6, 6))
    T[..., :3, :3] = np.eye(3)
    T[..., 3:, 3:] = np.swapaxes(R_wb, -1, -2)
    return T


def pose_jacobian_to_error(J_pose: np.ndarray, R_wb: np.ndarray) -> np.ndarray:
    """Measurement Jacobian w.r.t. GTSAM's Pose3 tangent -> w.r.t. the filter's ``[dtheta_b, dp_w]``.

    Parameters
    ----------
    J_pose : (..., m, 6)
        Jacobian w.r.t. ``[xi_rot, xi_trans]`` (what :mod:`fgnav.sensors` models return, stacked).
    R_wb : (..., 3, 3)
        Attitude at which it was evaluated.

    Returns
    -------
    (..., m, 6)
        ``J_pose @ T(R_wb)``, columns ``[dtheta_b, dp_w]``.
    """
    return np.asarray(J_pose, float) @ error_to_pose_tangent(R_wb)


def pose_covariance(P_theta_p: np.ndarray, R_wb: np.ndarray) -> np.ndarray:
    """Covariance of ``[dtheta_b, dp_w]`` (..., 6, 6) -> Pose3 tangent ``[rotation, translation]`` (body axes)."""
    T = error_to_pose_tangent(R_wb)
    return T @ P_theta_p @ np.swapaxes(T, -1, -2)
