"""Measurement updates of the error-state filter, built from the shared models in :mod:`fgnav.sensors`.

A model is written once: the GNSS position and velocity residuals and Jacobians are those of
:class:`~fgnav.sensors.gnss.GnssPositionModel` / :class:`~fgnav.sensors.gnss.GnssVelocityModel` (the
graph's factors use the same), evaluated at the filter's nominal state; their Jacobians, w.r.t.
GTSAM's Pose3 tangent, are mapped to the filter's error state by
:func:`fgnav.kalman.state.pose_jacobian_to_error`.  Residuals are predicted minus measured, in ENU at
the epoch; the innovation is their negative.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import so3
from .state import NominalState, StateLayout, pose_jacobian_to_error


@dataclass
class Measurement:
    """A linearised measurement: residual ``r = h(x_hat) - z``, ``H = dr/ddx``, noise ``R`` (diagonal)."""

    r: np.ndarray
    H: np.ndarray
    var: np.ndarray
    kind: np.ndarray  #: 0 position, 1 velocity, per row
    comp: np.ndarray  #: ENU component (0, 1, 2) per row


@dataclass
class UpdateInfo:
    """Diagnostics of one update: innovations normalised by their predicted sigma (before gating) and the
    gating weights ``R / R_inflated``."""

    nu_normalised: np.ndarray
    weight: np.ndarray
    kind: np.ndarray
    comp: np.ndarray


class GnssMeasurements:
    """GNSS position (+ velocity) rows of one epoch.

    Parameters
    ----------
    gnss : fgnav.kalman.problem_view.GnssView
        Prepared epochs (``gd``) and the shared models.
    frame : fgnav.earth.LocalFrame
    imu : fgnav.recording.ImuStream
        For the rate at the epoch used by the velocity lever-arm term.
    layout : StateLayout
    """

    def __init__(self, gnss, frame, imu, layout: StateLayout):
        self.gd = gnss.gd
        self.pos = gnss.pos_model
        self.vel = gnss.vel_model
        self.use_velocity = gnss.use_velocity
        self.use_bias = gnss.bias is not None
        self.L = layout
        self.omega_ie_w = frame.omega_ie_w
        # the sample covering each epoch, as the graph's Problem.gyro_at_epochs
        k = np.clip(np.searchsorted(imu.t_s, self.gd.t_s, side="left"), 0, len(imu.t_s) - 1)
        self.gyro_at_epoch = imu.gyro_radps[k]

    def position_residual(self, x: NominalState, m: int) -> np.ndarray:
        """Antenna position residual (predicted - measured) in ENU [m] at epoch ``m``."""
        gd = self.gd
        b = x.g_n[None] if self.use_bias else None
        return self.pos.residual(x.R_wb[None], x.p_w[None], gd.z_w[m:m + 1], gd.C_wn[m:m + 1], b)[0]

    def velocity_residual(self, x: NominalState, m: int) -> np.ndarray:
        """Antenna velocity residual (predicted - measured) in ENU [m/s] at epoch ``m`` (NaN rows unmeasured)."""
        gd = self.gd
        w_ib = (self.gyro_at_epoch[m] - x.b[3:])[None]
        z = gd.vel_n[m:m + 1]
        return self.vel.residual(x.R_wb[None], x.v_w[None], np.nan_to_num(z), gd.C_wn[m:m + 1], w_ib, self.omega_ie_w)[0] \
            + np.where(np.isfinite(z[0]), 0.0, np.nan)

    def linearise(self, x: NominalState, m: int) -> Measurement:
        """Residual, Jacobian and noise of epoch ``m`` at ``x``."""
        L, gd = self.L, self.gd
        R = x.R_wb[None]
        C = gd.C_wn[m:m + 1]
        rows_r, rows_H, rows_var, kind, comp = [], [], [], [], []
        Jr, Jt, Jb = self.pos.jacobians(R, C)
        H = np.zeros((3, L.n))
        Hpose = pose_jacobian_to_error(np.concatenate([Jr, Jt], axis=-1), R)[0]
        H[:, L.TH] = Hpose[:, :3]
        H[:, L.P] = Hpose[:, 3:]
        if self.use_bias:
            H[:, L.G] = Jb[0]
        rows_r.append(self.position_residual(x, m))
        rows_H.append(H)
        rows_var.append(gd.sigma_p[m] ** 2)
        kind.append(np.zeros(3, int))
        comp.append(np.arange(3))
        if self.use_velocity:
            rv = self.velocity_residual(x, m)
            ok = np.isfinite(rv)
            if ok.any():
                w_ib = (self.gyro_at_epoch[m] - x.b[3:])[None]
                Jvr, Jvv = self.vel.jacobians(R, C, w_ib, self.omega_ie_w)
                Hv = np.zeros((3, L.n))
                Hv[:, L.TH] = Jvr[0]
                Hv[:, L.V] = Jvv[0]
                rows_r.append(rv[ok])
                rows_H.append(Hv[ok])
                rows_var.append(gd.sigma_v[m][ok] ** 2)
                kind.append(np.ones(int(ok.sum()), int))
                comp.append(np.flatnonzero(ok))
        return Measurement(np.concatenate(rows_r), np.vstack(rows_H), np.concatenate(rows_var),
                           np.concatenate(kind), np.concatenate(comp))


class StationaryMeasurements:
    """The graph's stationary constraints (:mod:`fgnav.graph.zupt_block`) as filter updates.

    - zero velocity at every keyframe inside a detected stop: ``r = v_w``, ``H = [0 I 0 ...]``, the
      block's ``sigma_velocity_mps`` (the graph's ``PriorFactorVector`` on ``V(i)``);
    - optionally (``use_hold``), the heading hold between consecutive still keyframes (the graph's
      identity ``BetweenFactorPose3``) becomes a zero-angular-rate update: the nominal relative rotation ``Log(R_f(i-1)^T R_p(i))``
      over the interval ``T`` is ``-T db_g`` plus the integrated gyro noise, measured as zero with
      variance ``sigma_rotation^2 + q_g T`` (the filter has no clone of the state at ``i-1``; the
      noise's correlation with the attitude error is neglected).  The translation part of the hold is
      covered by the zero-velocity rows.

    Parameters
    ----------
    block : fgnav.graph.zupt_block.ZuptKalmanView
    layout : StateLayout
    gyro_density : float
        Gyro white-noise density [rad/s/sqrt(Hz)].
    use_hold : bool
        Apply the zero-angular-rate rows (see :class:`~fgnav.kalman.options.KalmanOptions`).
    """

    def __init__(self, block, layout: StateLayout, gyro_density: float, use_hold: bool = True):
        self.L = layout
        self.still = {int(i) for i in block.kf_still}
        self.hold_end = {int(i) + 1 for i in block.pairs} if use_hold else set()
        self.var_v = block.sigma_velocity_mps**2
        self.var_rot = np.radians(block.sigma_rotation_deg) ** 2
        self.qg = gyro_density**2

    def linearise(self, i: int, x: NominalState, R_prev: np.ndarray | None, T: float) -> Measurement | None:
        """Rows at keyframe ``i`` (None when the vehicle is not standing there)."""
        L = self.L
        rows_r, rows_H, rows_var = [], [], []
        if i in self.still:
            H = np.zeros((3, L.n))
            H[:, L.V] = np.eye(3)
            rows_r.append(x.v_w)
            rows_H.append(H)
            rows_var.append(np.full(3, self.var_v))
        if i in self.hold_end and R_prev is not None:
            H = np.zeros((3, L.n))
            H[:, L.BG] = -T * np.eye(3)
            rows_r.append(so3.log(R_prev.T @ x.R_wb))
            rows_H.append(H)
            rows_var.append(np.full(3, (self.var_rot + self.qg) * T))  # per second, as the graph's hold
        if not rows_r:
            return None
        n = 3 * len(rows_r)
        return Measurement(np.concatenate(rows_r), np.vstack(rows_H), np.concatenate(rows_var),
                           np.full(n, 2), np.tile(np.arange(3), len(rows_r)))


def s2_inflation(nu: np.ndarray, S_diag: np.ndarray, var: np.ndarray, gate_nis: float) -> np.ndarray:
    """Measurement variances after S2's gating (unchanged where the scalar NIS is within the gate).

    Where ``nu_i^2 / S_ii > gate_nis`` the variance grows by ``nu_i^2 / gate_nis - S_ii`` so that the
    normalised innovation squared equals ``gate_nis`` exactly.
    """
    nis = nu**2 / S_diag
    return np.where(nis > gate_nis, var + nu**2 / gate_nis - S_diag, var)


def kalman_update(P: np.ndarray, meas: Measurement, gating: str = "none", gate_nis: float = 1.0 + 3.0 * np.sqrt(2.0)):
    """Error-state update (Joseph form).

    Returns
    -------
    dx : (n,) correction to inject into the nominal state
    P : (n, n) updated covariance (before the reset)
    info : UpdateInfo
    """
    H, nu = meas.H, -meas.r
    PHt = P @ H.T
    S0 = H @ PHt
    var = meas.var
    S_diag = np.diag(S0) + meas.var
    if gating == "s2":
        var = s2_inflation(nu, S_diag, meas.var, gate_nis)
    S = S0 + np.diag(var)
    K = np.linalg.solve(S, PHt.T).T
    dx = K @ nu
    IKH = np.eye(len(P)) - K @ H
    P = IKH @ P @ IKH.T + (K * var) @ K.T
    info = UpdateInfo(nu / np.sqrt(S_diag), meas.var / var, meas.kind, meas.comp)
    return dx, 0.5 * (P + P.T), info
