"""Strapdown mechanisation in the Earth-fixed working frame and the error-state transition.

Same Earth model as the graph (:mod:`fgnav.earth`): WGS84 normal gravity (which holds the
centrifugal acceleration) at the current position rotated into ``w``, the Earth rate ``omega_ie``
as a constant vector in ``w``, and the Coriolis acceleration ``-2 omega_ie x v``::

    dR_wb/dt = -[omega_ie]x R_wb + R_wb [omega_ib]x
    dv_w/dt  = R_wb f_b + g_w(p_w) - 2 omega_ie x v_w
    dp_w/dt  = v_w

Samples are mean rates over their interval, cut exactly at keyframe times (a sample straddling a
keyframe is split, each part with the sample's mean), and integrated with second-order accuracy:
the body rotation of a sample is ``Exp(omega dt)`` (exact for a constant rate), its velocity
increment ``R_start (f + omega dt x f / 2) dt`` (the rotation within the sample), the Earth's
rotation exactly as ``Exp(-omega_ie t)`` (constant axis), positions by the trapezoidal rule (exact for a
constant acceleration).  Gravity is evaluated once per keyframe interval (<= 1 s by default) at
its predicted midpoint, as the graph does.

The nominal state is integrated per sample, vectorised over a keyframe interval (the bias estimate
is constant between keyframes because every update happens at a keyframe); the error covariance in
steps of at most ``cov_step_s``, each transition in closed form from the samples inside it (see
:class:`ErrorDynamics`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..earth import LocalFrame, gravity_n, normal_gravity, radii_of_curvature
from ..recording import ImuStream
from ..sensors.imu import BiasProcess
from ..transform import skew
from . import so3
from .state import NominalState, StateLayout


class ImuSegments:
    """IMU samples cut at keyframe times.

    Segment ``j`` covers ``(t_end[j] - dt[j], t_end[j]]`` and carries the mean rate and specific
    force of the sample that contains it (body frame, rad/s and m/s^2).  Keyframe ``i`` ends segment
    ``kf_index[i] - 1``; interval ``i`` (keyframe ``i`` to ``i+1``) is :meth:`interval`.

    Parameters
    ----------
    imu : ImuStream
    t_kf : (K,) float
        Keyframe times [s] inside the IMU span.
    tol_s : float
        Sample ends closer than this to a keyframe are merged into it.
    """

    def __init__(self, imu: ImuStream, t_kf: np.ndarray, tol_s: float = 1e-9):
        t_end = imu.t_s
        lo, hi = float(t_kf[0]), float(t_kf[-1])
        inner = t_end[(t_end > lo + tol_s) & (t_end < hi - tol_s)]
        j = np.clip(np.searchsorted(t_kf, inner), 1, len(t_kf) - 1)
        near = (np.abs(t_kf[j] - inner) <= tol_s) | (np.abs(t_kf[j - 1] - inner) <= tol_s)
        bounds = np.union1d(inner[~near], t_kf)
        self.t_end = bounds[1:]
        self.dt = np.diff(bounds)
        k = np.clip(np.searchsorted(t_end, self.t_end - tol_s, side="left"), 0, len(t_end) - 1)
        self.sample = k
        self.gyro = imu.gyro_radps[k]
        self.accel = imu.accel_mps2[k]
        self.kf_index = np.searchsorted(bounds, t_kf)

    def __len__(self) -> int:
        return len(self.dt)

    def interval(self, i: int) -> slice:
        """Segments between keyframes ``i`` and ``i + 1``."""
        return slice(int(self.kf_index[i]), int(self.kf_index[i + 1]))


class EarthModel:
    """Normal gravity and its gradient in the working frame (WGS84, :mod:`fgnav.earth`)."""

    def __init__(self, frame: LocalFrame):
        self.frame = frame
        self.omega_ie_w = frame.omega_ie_w
        rate = float(np.linalg.norm(self.omega_ie_w))
        self.omega_rate = rate
        self.omega_axis = self.omega_ie_w / rate

    def gravity(self, p_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(g_w, dg_w/dp_w)`` at ``p_w`` [m]: gravity [m/s^2] and its gradient [1/s^2] in ``w``.

        The gradient is the normal field's: ``-g/N``, ``-g/M`` horizontally (the direction turns with
        the position) and ``-d gamma/dh`` vertically.
        """
        lat, lon, h = self.frame.w_to_geodetic(p_w)
        C = self.frame.R_wn(lat, lon)
        g_w = C @ gravity_n(lat, h)
        gam = float(normal_gravity(lat, h))
        m_rad, n_rad = radii_of_curvature(lat)
        dgam_dh = float(normal_gravity(lat, h + 0.5) - normal_gravity(lat, h - 0.5))
        G_n = np.diag([-gam / float(n_rad), -gam / float(m_rad), -dgam_dh])
        return g_w, C @ G_n @ C.T


@dataclass
class IntervalKinematics:
    """What the mechanisation of one keyframe interval leaves for the covariance propagation.

    Attributes
    ----------
    dt : (N,) segment lengths [s]
    theta : (N, 3) bias-corrected body rotation of each segment [rad]
    dv_sf : (N, 3) specific-force velocity increment of each segment, ``w`` [m/s]
    R_end : (N, 3, 3) attitude at the end of each segment
    g_w, G_w : gravity [m/s^2] and its gradient [1/s^2] used for the interval
    end : NominalState at the end of the interval (biases not yet propagated)
    """

    dt: np.ndarray
    theta: np.ndarray
    dv_sf: np.ndarray
    R_end: np.ndarray
    g_w: np.ndarray
    G_w: np.ndarray
    end: NominalState


class Mechanisation:
    """Nominal-state integration over keyframe intervals (see the module docstring)."""

    def __init__(self, segments: ImuSegments, earth: EarthModel):
        self.seg = segments
        self.earth = earth

    def interval(self, x: NominalState, i: int) -> IntervalKinematics:
        """Integrate ``x`` from keyframe ``i`` to ``i + 1`` with its bias estimate held constant."""
        sl = self.seg.interval(i)
        h = self.seg.dt[sl]
        w = self.seg.gyro[sl] - x.b[3:]
        f = self.seg.accel[sl] - x.b[:3]
        theta = w * h[:, None]
        # body rotation relative to the w frame frozen at the interval start, then the Earth's rotation
        A = x.R_wb @ so3.cumulative_product(so3.exp_batch(theta))
        A_start = np.concatenate([x.R_wb[None], A[:-1]])
        tau = np.cumsum(h)
        er = self.earth
        R_end = so3.rotation_about(er.omega_axis, -er.omega_rate * tau) @ A
        E_mid = so3.rotation_about(er.omega_axis, -er.omega_rate * (tau - 0.5 * h))
        f_mid = f + 0.5 * np.cross(theta, f)
        dv_sf = np.einsum("nij,nj->ni", E_mid @ A_start, f_mid) * h[:, None]
        T = float(tau[-1])
        g_w, G_w = er.gravity(x.p_w + 0.5 * T * x.v_w)
        v1 = x.v_w + np.cumsum(dv_sf + g_w * h[:, None], axis=0)
        p1 = _trapezoid(x.p_w, x.v_w, v1, h)
        # Coriolis: the integral of -2 omega x v is -2 omega x (p - p0)
        v = v1 - 2.0 * np.cross(er.omega_ie_w, p1 - x.p_w)
        p = _trapezoid(x.p_w, x.v_w, v, h)
        end = NominalState(so3.orthonormalise(R_end[-1]), p[-1].copy(), v[-1].copy(), x.b, x.m, x.g_n, x.c)
        return IntervalKinematics(h, theta, dv_sf, R_end, g_w, G_w, end)


def _trapezoid(p0, v0, v, h):
    v_prev = np.concatenate([v0[None], v[:-1]])
    return p0 + np.cumsum(0.5 * (v_prev + v) * h[:, None], axis=0)


class ErrorDynamics:
    """Error-state transition ``Phi`` and process noise ``Q`` (see :mod:`fgnav.kalman.state` for the layout).

    Continuous model (``a = R_wb f_b`` the specific force in ``w``, ``omega`` the bias-corrected
    gyro; ``eps = R_wb dtheta`` the attitude error in ``w``)::

        d(dp)/dt   = dv
        d(dv)/dt   = G dp - 2 [omega_ie]x dv - [a]x eps - R_wb db_a - R_wb n_a
        d(eps)/dt  = -[omega_ie]x eps - R_wb db_g - R_wb n_g     (<=> d(dtheta)/dt = -[omega]x dtheta - db_g - n_g)
        d(db)/dt   = -(db - dm) / tau + w_b      (Gauss-Markov components; random walk: w_b)
        d(dm)/dt   = 0
        d(dg)/dt   = -dg / tau_g + w_g

    Over a covariance step ``[0, h]`` the nav block is integrated in closed form from the samples
    (exact in the rotation and specific-force history; first order in ``omega_ie h``, ``G h^2`` and
    ``h / tau``), with ``S(t) = int_0^t R dt``::

        eps(h) = (I - [omega_ie]x h) eps0 - S(h) db_g
        dv(h)  = dv0 + G h dp0 - 2 [omega_ie]x h dv0 - [Dv]x eps0 - S(h) db_a + sum [Dv_k]x S(t_k) db_g
        dp(h)  = dp0 + h dv0 - sum [Dv_k]x (h - t_k) eps0 - sum R_k dt_k (h - t_k) db_a + ...

    (``Dv_k`` the specific-force velocity increment of sample ``k``, ``t_k`` its midpoint).  The bias
    blocks are the exact discrete processes of :class:`~fgnav.sensors.imu.BiasProcess` (and of the
    graph's GNSS-bias factors).  Steps compose as ``P <- Phi P Phi^T + Q``.

    Parameters
    ----------
    layout : StateLayout
    bias : BiasProcess
    accel_density, gyro_density : float
        White-noise densities [m/s^2/sqrt(Hz)], [rad/s/sqrt(Hz)].
    gnss_bias_sigma : (3,) float or None
        Stationary sigma of the GNSS position bias [m] ...
    gnss_bias_tau_s : float or None
        ... and its correlation time [s].
    omega_ie_w : (3,) float
        Earth rate in ``w`` [rad/s].
    cov_step_s : float
        Longest covariance step [s].
    """

    def __init__(self, layout: StateLayout, bias: BiasProcess, accel_density: float, gyro_density: float,
                 gnss_bias_sigma, gnss_bias_tau_s, omega_ie_w: np.ndarray, cov_step_s: float):
        self.L = layout
        self.bias = bias
        self.qa = accel_density**2
        self.qg = gyro_density**2
        self.sig_g = None if gnss_bias_sigma is None else np.asarray(gnss_bias_sigma, float)
        self.tau_g = gnss_bias_tau_s
        self.cov_step_s = cov_step_s
        self.W = skew(omega_ie_w)
        self.gm = bias.is_gauss_markov.astype(float)
        self._I = np.eye(layout.n)

    def substeps(self, kin: IntervalKinematics) -> np.ndarray:
        """Segment indices where the covariance steps of an interval start and end, ``(M + 1,)``."""
        N = len(kin.dt)
        T = float(kin.dt.sum())
        M = int(min(N, max(1, np.ceil(T / self.cov_step_s - 1e-9))))
        return np.round(np.linspace(0, N, M + 1)).astype(int)

    def transition(self, kin: IntervalKinematics, R_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Phi, Q)`` of each covariance step of an interval starting at attitude ``R_start``, each ``(M, n, n)``."""
        L = self.L
        edges = self.substeps(kin)
        first = edges[:-1]
        M = len(first)
        dt = kin.dt
        sid = np.repeat(np.arange(M), np.diff(edges))
        R_prev = np.concatenate([R_start[None], kin.R_end[:-1]])
        R_int = 0.5 * (R_prev + kin.R_end) * dt[:, None, None]  # int R dt over each sample (trapezoid)

        def restart_cumsum(x):  # inclusive cumulative sum restarting at every step
            c = np.cumsum(x, axis=0)
            off = np.concatenate([np.zeros((1,) + x.shape[1:]), c[first[1:] - 1]])
            return c - off[sid]

        h = np.add.reduceat(dt, first)
        t_mid = restart_cumsum(dt) - 0.5 * dt
        rem = (h[sid] - t_mid)[:, None, None]
        S_mid = restart_cumsum(R_int) - 0.5 * R_int
        Kdv = skew(kin.dv_sf)
        KS = Kdv @ S_mid
        A = np.add.reduceat(R_int, first)
        dV = np.add.reduceat(kin.dv_sf, first)
        Bm = np.add.reduceat(KS, first)
        Cm = np.add.reduceat(Kdv * rem, first)
        Dm = np.add.reduceat(R_int * rem, first)
        Em = np.add.reduceat(KS * rem, first)
        R0 = R_prev[first]
        R1T = np.swapaxes(kin.R_end[edges[1:] - 1], 1, 2)
        hh = h[:, None, None]
        eye = np.eye(3)

        Phi = np.broadcast_to(self._I, (M,) + self._I.shape).copy()
        W, Gw = self.W, kin.G_w
        Phi[:, L.P, L.P] = eye + 0.5 * Gw * hh**2
        Phi[:, L.P, L.V] = eye * hh - W * hh**2
        Phi[:, L.P, L.TH] = -Cm @ R0
        Phi[:, L.P, L.BA] = -Dm
        Phi[:, L.P, L.BG] = Em
        Phi[:, L.V, L.P] = Gw * hh
        Phi[:, L.V, L.V] = eye - 2.0 * W * hh + 0.5 * Gw * hh**2
        Phi[:, L.V, L.TH] = -skew(dV) @ R0
        Phi[:, L.V, L.BA] = -A
        Phi[:, L.V, L.BG] = Bm
        Phi[:, L.TH, L.TH] = R1T @ (eye - W * hh) @ R0
        Phi[:, L.TH, L.BG] = -R1T @ A
        phi, sw = self.bias.transition(h[:, None])  # vectorised over steps: (M, 6)
        ib = np.arange(L.B.start, L.B.stop)
        Phi[:, ib, ib] = phi
        Q = np.zeros_like(Phi)
        Q[:, ib, ib] = sw**2
        if L.M is not None:
            Phi[:, ib, np.arange(L.M.start, L.M.stop)] = (1.0 - phi) * self.gm
        if L.G is not None:
            ig = np.arange(L.G.start, L.G.stop)
            pg = np.exp(-h[:, None] / self.tau_g)
            Phi[:, ig, ig] = pg
            Q[:, ig, ig] = self.sig_g**2 * (1.0 - pg**2)
        Q[:, L.P, L.P] = self.qa * hh**3 / 3.0 * eye
        Q[:, L.P, L.V] = Q[:, L.V, L.P] = self.qa * hh**2 / 2.0 * eye
        Q[:, L.V, L.V] = self.qa * hh * eye
        Q[:, L.TH, L.TH] = self.qg * hh * eye
        return Phi, Q

    def propagate(self, P: np.ndarray, kin: IntervalKinematics, R_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Propagate ``P`` over an interval; return ``(P, Phi)`` with ``Phi`` the interval's transition."""
        Phi, Q = self.transition(kin, R_start)
        Phi_acc = Phi[0]
        P = Phi[0] @ P @ Phi[0].T + Q[0]
        for k in range(1, len(Phi)):
            Pk = Phi[k]
            P = Pk @ P @ Pk.T + Q[k]
            Phi_acc = Pk @ Phi_acc
        return 0.5 * (P + P.T), Phi_acc


def propagate_biases(x: NominalState, bias: BiasProcess, T: float, gnss_tau_s: float | None) -> NominalState:
    """Mean of the bias processes after ``T`` seconds: Gauss-Markov decay towards the turn-on part."""
    phi, _ = bias.transition(T)
    b = phi * x.b + (1.0 - phi) * x.m * bias.is_gauss_markov
    g = x.g_n if gnss_tau_s is None else x.g_n * np.exp(-T / gnss_tau_s)
    return x.copy_with(b=b, g_n=g)
