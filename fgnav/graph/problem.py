"""Graph assembly: keyframes, variables and every factor -- the one place used by every solver mode.

Variables (GTSAM symbols)
-------------------------
``X(i)``  body pose ``(R_wb, p_w)`` at keyframe ``i`` (Pose3; working frame, metres)
``V(i)``  body velocity ``v_w`` at keyframe ``i`` [m/s]
``B(j)``  IMU bias node ``j`` ([accel m/s^2, gyro rad/s], body frame), constant over its span
``M(0)``  turn-on (constant) part of the IMU bias, when a bias component is Gauss-Markov
``G(m)``  GNSS receiver position bias at GNSS epoch ``m`` (ENU at the epoch, metres), when modelled

Factors
-------
- ``gtsam.ImuFactor`` between consecutive keyframes (exact Earth-fixed mechanisation, see
  :mod:`fgnav.sensors.imu`);
- IMU bias process: Gauss-Markov ``B(j+1) - phi B(j) - (1 - phi) M = w`` or random walk, and the
  turn-on prior -- exactly linear, built once;
- GNSS position ``p + R l (+ b)`` and velocity ``v + R (w x l)`` -- linearised, rebuilt by the outer loop;
- GNSS bias Gauss-Markov process -- exactly linear;
- loose priors on the first pose and velocity (they only regularise; their sigmas are options).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, G, M, V, X

from ..errors import InitialisationError, UnderconstrainedError
from ..options import RunOptions
from ..recording import GnssStream, Recording
from ..sensors.gnss import GnssPositionModel, GnssVelocityModel
from ..sensors.imu import ImuModel
from .keyframes import choose_keyframes, index_of
from .linear import linear_container, robust_weight

log = logging.getLogger("fgnav")

#: longest IMU gap the preintegration bridges by holding the next sample [s]
MAX_IMU_GAP_S = 1.0


@dataclass
class GnssData:
    """GNSS epochs prepared for the graph (all arrays indexed by epoch ``m``)."""

    t_s: np.ndarray
    kf: np.ndarray  #: keyframe index of each epoch
    z_w: np.ndarray  #: measured antenna position in the working frame [m]
    C_wn: np.ndarray  #: local ENU at the epoch -> working frame
    sigma_p: np.ndarray  #: position sigmas ENU [m]
    vel_n: np.ndarray | None  #: measured velocity ENU [m/s] (NaN up where horizontal only)
    sigma_v: np.ndarray | None


def withhold_outages(gnss: GnssStream, outages) -> GnssStream:
    """GNSS stream without the epochs inside the given ``(start_s, duration_s)`` outages."""
    if not outages:
        return gnss
    keep = np.ones(len(gnss), bool)
    for start, dur in outages:
        keep &= ~((gnss.t_s >= start) & (gnss.t_s < start + dur))
    return gnss.select(keep)


class Problem:
    """A recording turned into GTSAM variables and factors.

    Parameters
    ----------
    rec : Recording
        Validated input.
    options : RunOptions
        Keyframe, GNSS and prior settings.
    """

    def __init__(self, rec: Recording, options: RunOptions):
        self.rec = rec
        self.opt = options
        self.frame = rec.frame
        imu = rec.imu
        self.imu = imu
        self.imu_model = ImuModel(rec.config.imu.noise, rec.frame)
        if rec.gnss is None or rec.config.gnss is None:
            raise InitialisationError("no GNSS stream: fgnav needs GNSS positions to anchor the trajectory")
        gnss = withhold_outages(rec.gnss, options.gnss.outages)
        t0, t1 = float(imu.t_s[0]), float(imu.t_s[-1])
        inside = (gnss.t_s >= t0) & (gnss.t_s <= t1)
        gnss = gnss.select(inside)
        if len(gnss) == 0:
            raise InitialisationError("no GNSS epoch inside the IMU time span after outages were withheld")
        self.gnss_stream = gnss
        kopt = options.keyframes
        self.t_kf = choose_keyframes(t0, t1, gnss.t_s, kopt.max_interval_s, kopt.min_interval_s)
        self.K = len(self.t_kf)
        self._check_imu_coverage()

        # bias nodes: interval i uses node node_of[i]; node j starts at keyframe node_kf[j]
        rel = (self.t_kf[:-1] - self.t_kf[0]) / kopt.bias_interval_s
        raw = np.floor(rel + 1e-9).astype(int)
        _, self.node_of = np.unique(raw, return_inverse=True)
        self.J = int(self.node_of.max()) + 1
        self.node_kf = np.array([int(np.flatnonzero(self.node_of == j)[0]) for j in range(self.J)])
        self.t_node = self.t_kf[self.node_kf]
        self.bias_proc = self.imu_model.bias
        self.use_M = bool(self.bias_proc.is_gauss_markov.any())

        gcfg = rec.config.gnss
        self.lever_b = np.asarray(gcfg.lever_arm_b_m, dtype=float)
        self.pos_model = GnssPositionModel(self.lever_b)
        self.vel_model = GnssVelocityModel(self.lever_b)
        self.gnss_bias = gcfg.position_bias
        self.gd = self._prepare_gnss(gnss)
        self.use_velocity = options.gnss.use_velocity and self.gd.vel_n is not None

        # IMU: gravity from GNSS-interpolated positions; refreshed by the solvers as the estimate moves
        p_kf = np.column_stack([np.interp(self.t_kf, self.gd.t_s, self.gd.z_w[:, c]) for c in range(3)])
        self.g_mid = self.imu_model.gtsam_gravity(p_kf[:-1], 0.5 * (p_kf[:-1] + p_kf[1:]))
        zero = gtsam.imuBias.ConstantBias()
        self.pims, self.params = self.imu_model.preintegrate(imu, self.t_kf, self.g_mid, [zero] * (self.K - 1))
        self._imu_factors = [
            gtsam.ImuFactor(X(i), V(i), X(i + 1), V(i + 1), B(int(self.node_of[i])), self.pims[i])
            for i in range(self.K - 1)
        ]
        self._bias_factors = self._build_bias_factors()
        self._gnss_bias_factors = self._build_gnss_bias_factors() if self.gnss_bias is not None else []
        self.weights_p = np.ones(len(self.gd.t_s))
        self.weights_v = np.ones(len(self.gd.t_s))

    # ------------------------------------------------------------------ preparation / checks
    def _check_imu_coverage(self):
        imu = self.imu
        gap = np.flatnonzero(imu.dt_s[1:] > MAX_IMU_GAP_S) + 1
        if len(gap):
            k = int(gap[0])
            raise UnderconstrainedError(
                f"IMU data missing for {imu.dt_s[k]:.3f} s before t = {imu.t_s[k]:.3f} s "
                f"(imu file line {k + 2}): the motion across the gap is unknown and no other sensor "
                f"bridges it; split the recording at the gap",
                variable="X", t_s=float(imu.t_s[k]),
            )
        n = self.imu_model.samples_per_interval(imu, self.t_kf)
        bad = np.flatnonzero(n <= 0)
        if len(bad):
            i = int(bad[0])
            raise UnderconstrainedError(
                f"no IMU sample between keyframes at t = {self.t_kf[i]:.3f} s and {self.t_kf[i + 1]:.3f} s",
                variable=f"x{i + 1}", t_s=float(self.t_kf[i + 1]),
            )

    def _prepare_gnss(self, g: GnssStream) -> GnssData:
        z_w = self.frame.geodetic_to_w(g.lat_deg, g.lon_deg, g.h_m)
        C_wn = self.frame.R_wn(g.lat_deg, g.lon_deg)
        kf = index_of(self.t_kf, g.t_s)
        return GnssData(g.t_s, kf, z_w, C_wn, g.sigma_enu_m, g.vel_enu_mps, g.sigma_vel_enu_mps)

    # ------------------------------------------------------------------ keys and times
    def key_info(self, key: int) -> tuple[str, int, float]:
        """``(kind, index, t_s)`` of a variable key, for diagnostics."""
        s = gtsam.Symbol(key)
        c, i = chr(s.chr()), int(s.index())
        kinds = {"x": "pose", "v": "velocity", "b": "IMU bias", "m": "IMU turn-on bias", "g": "GNSS bias"}
        if c in "xv":
            t = float(self.t_kf[i])
        elif c == "b":
            t = float(self.t_node[i])
        elif c == "g":
            t = float(self.gd.t_s[i])
        else:
            t = float(self.t_kf[0])
        return kinds.get(c, c), i, t

    def bias_key_of_kf(self, i: int) -> int:
        """Bias node key used by the interval starting at keyframe ``i``."""
        return B(int(self.node_of[min(i, self.K - 2)]))

    # ------------------------------------------------------------------ factors
    def _build_bias_factors(self) -> list:
        """Bias process factors between nodes and the turn-on priors (exactly linear; built once)."""
        bp = self.bias_proc
        zero = gtsam.imuBias.ConstantBias()
        lin = gtsam.Values()
        for j in range(self.J):
            lin.insert(B(j), zero)
        if self.use_M:
            lin.insert(M(0), zero)
        gm = bp.is_gauss_markov.astype(float)
        out = []
        # prior on the first node: deviation from the turn-on mean (GM) or the bias itself (RW)
        s_first = np.where(bp.is_gauss_markov, bp.sigma, bp.sigma0)
        if self.use_M:
            out.append((0, linear_container([B(0), M(0)], [np.diag(1 / s_first), np.diag(-gm / s_first)], np.zeros(6), lin)))
            out.append((0, linear_container([M(0)], [np.diag(1 / bp.sigma0)], np.zeros(6), lin)))
        else:
            out.append((0, linear_container([B(0)], [np.diag(1 / s_first)], np.zeros(6), lin)))
        for j in range(self.J - 1):
            phi, sw = bp.transition(float(self.t_node[j + 1] - self.t_node[j]))
            keys = [B(j + 1), B(j)]
            blocks = [np.diag(1 / sw), np.diag(-phi / sw)]
            if self.use_M:
                keys.append(M(0))
                blocks.append(np.diag(-(1 - phi) * gm / sw))
            out.append((int(self.node_kf[j + 1]), linear_container(keys, blocks, np.zeros(6), lin)))
        return out

    def _build_gnss_bias_factors(self) -> list:
        gb = self.gnss_bias
        sig = np.array([gb.sigma_e_m, gb.sigma_n_m, gb.sigma_u_m])
        t = self.gd.t_s
        zero = np.zeros(3)
        lin = gtsam.Values()
        for m in range(len(t)):
            lin.insert(G(m), zero)
        out = [(int(self.gd.kf[0]), linear_container([G(0)], [np.diag(1 / sig)], zero, lin))]
        for m in range(len(t) - 1):
            phi = np.exp(-(t[m + 1] - t[m]) / gb.corr_time_s)
            sw = sig * np.sqrt(max(1.0 - phi**2, 1e-18))
            out.append((int(self.gd.kf[m + 1]), linear_container([G(m + 1), G(m)], [np.diag(1 / sw), np.diag(-phi / sw)], zero, lin)))
        return out

    def gnss_epochs(self, i0: int, i1: int) -> np.ndarray:
        """GNSS epoch indices whose keyframe lies in ``[i0, i1]``."""
        return np.flatnonzero((self.gd.kf >= i0) & (self.gd.kf <= i1))

    def gyro_at_epochs(self, values: gtsam.Values, epochs: np.ndarray) -> np.ndarray:
        """Bias-corrected gyro rate at GNSS epochs: the sample covering the epoch minus its bias node [rad/s]."""
        imu = self.imu
        t = self.gd.t_s[epochs]
        k = np.clip(np.searchsorted(imu.t_s, t, side="left"), 0, len(imu.t_s) - 1)
        w_ib = imu.gyro_radps[k].copy()
        for n, m in enumerate(epochs):
            w_ib[n] -= values.atConstantBias(self.bias_key_of_kf(int(self.gd.kf[m]))).gyroscope()
        return w_ib

    def gnss_residuals(self, values: gtsam.Values, epochs: np.ndarray):
        """Whitened GNSS residuals and Jacobians at ``values`` for the given epochs.

        Returns a dict with ``rp`` (N,3) position residual / sigma, ``Jp_rot``, ``Jp_pos``,
        ``Jp_bias`` (whitened, (N,3,3)), and for velocity ``rv``, ``Jv_rot``, ``Jv_vel``, ``rows_v``
        (boolean (N,3): components measured).
        """
        gd = self.gd
        kf = gd.kf[epochs]
        poses = [values.atPose3(X(int(i))) for i in kf]
        R_wb = np.array([p.rotation().matrix() for p in poses])
        p_w = np.array([p.translation() for p in poses])
        C = gd.C_wn[epochs]
        b_n = np.array([values.atVector(G(int(m))) for m in epochs]) if self.gnss_bias is not None else None
        sp = gd.sigma_p[epochs]
        rp = self.pos_model.residual(R_wb, p_w, gd.z_w[epochs], C, b_n) / sp
        Jr, Jt, Jb = self.pos_model.jacobians(R_wb, C)
        out = dict(rp=rp, Jp_rot=Jr / sp[:, :, None], Jp_pos=Jt / sp[:, :, None], Jp_bias=Jb / sp[:, :, None])
        if self.use_velocity:
            v_w = np.array([values.atVector(V(int(i))) for i in kf])
            w_ib = self.gyro_at_epochs(values, epochs)
            w_ie = self.frame.omega_ie_w
            z = gd.vel_n[epochs]
            rows = np.isfinite(z)
            sv = np.where(rows, gd.sigma_v[epochs], 1.0)
            rv = self.vel_model.residual(R_wb, v_w, np.where(rows, z, 0.0), C, w_ib, w_ie) / sv
            Jvr, Jvv = self.vel_model.jacobians(R_wb, C, w_ib, w_ie)
            out.update(rv=rv, Jv_rot=Jvr / sv[:, :, None], Jv_vel=Jvv / sv[:, :, None], rows_v=rows)
        return out

    def update_robust_weights(self, values: gtsam.Values) -> float:
        """Recompute IRLS weights of GNSS residuals at ``values``; return the largest change."""
        g = self.opt.gnss
        epochs = np.arange(len(self.gd.t_s))
        r = self.gnss_residuals(values, epochs)
        wp = robust_weight(np.linalg.norm(r["rp"], axis=1), g.robust, g.robust_threshold)
        change = float(np.max(np.abs(wp - self.weights_p))) if len(wp) else 0.0
        self.weights_p = wp
        if self.use_velocity:
            rv = np.where(r["rows_v"], r["rv"], 0.0)
            wv = robust_weight(np.linalg.norm(rv, axis=1), g.robust, g.robust_threshold)
            change = max(change, float(np.max(np.abs(wv - self.weights_v))))
            self.weights_v = wv
        return change

    def gnss_factors(self, values: gtsam.Values, i0: int, i1: int) -> list:
        """Linearised GNSS factors at ``values`` for keyframes ``i0..i1``."""
        epochs = self.gnss_epochs(i0, i1)
        if len(epochs) == 0:
            return []
        r = self.gnss_residuals(values, epochs)
        zero3 = np.zeros((3, 3))
        out = []
        for n, m in enumerate(epochs):
            xk = X(int(self.gd.kf[m]))
            sw = np.sqrt(self.weights_p[m])
            A_x = np.hstack([r["Jp_rot"][n], r["Jp_pos"][n]]) * sw
            if self.gnss_bias is not None:
                out.append(linear_container([xk, G(int(m))], [A_x, r["Jp_bias"][n] * sw], r["rp"][n] * sw, values))
            else:
                out.append(linear_container([xk], [A_x], r["rp"][n] * sw, values))
            if self.use_velocity:
                rows = r["rows_v"][n]
                if rows.any():
                    sv = np.sqrt(self.weights_v[m])
                    A_xv = np.hstack([r["Jv_rot"][n], zero3])[rows] * sv
                    A_v = r["Jv_vel"][n][rows] * sv
                    vk = V(int(self.gd.kf[m]))
                    out.append(linear_container([xk, vk], [A_xv, A_v], r["rv"][n][rows] * sv, values))
        return out

    def refresh_gravity(self, values: gtsam.Values, tol_mps2: float = 1e-7) -> float:
        """Re-evaluate gravity at the current interval midpoints; update the shared params in place.

        Returns the largest change [m/s^2].
        """
        p = np.array([values.atPose3(X(i)).translation() for i in range(self.K)])
        g = self.imu_model.gtsam_gravity(p[:-1], 0.5 * (p[:-1] + p[1:]))
        d = np.linalg.norm(g - self.g_mid, axis=1)
        for i in np.flatnonzero(d > tol_mps2):
            self.params[i].n_gravity = g[i]
            self.g_mid[i] = g[i]
        return float(d.max()) if len(d) else 0.0

    def set_prior_means(self, pose0: gtsam.Pose3, vel0: np.ndarray) -> None:
        """Fix the means of the loose priors on the first pose and velocity (from the alignment)."""
        self._prior_pose0 = pose0
        self._prior_vel0 = np.asarray(vel0, dtype=float)

    def priors(self) -> list:
        """Loose priors on the first pose and velocity, centred on the alignment (see :meth:`set_prior_means`)."""
        io = self.opt.init
        att = np.radians(io.prior_attitude_deg)
        pose_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([att] * 3 + [io.prior_position_m] * 3))
        vel_noise = gtsam.noiseModel.Isotropic.Sigma(3, io.prior_velocity_mps)
        return [
            gtsam.PriorFactorPose3(X(0), self._prior_pose0, pose_noise),
            gtsam.PriorFactorVector(V(0), self._prior_vel0, vel_noise),
        ]

    def graph(self, values: gtsam.Values, i0: int = 0, i1: int | None = None, extra=()) -> gtsam.NonlinearFactorGraph:
        """Factor graph over keyframes ``i0..i1`` with GNSS factors linearised at ``values``.

        For the whole recording (``i0 = 0``) the IMU-bias and GNSS-bias priors are the true priors;
        a window starting later gets the bias factors inside it and whatever ``extra`` priors the
        caller supplies for its first states.
        """
        i1 = self.K - 1 if i1 is None else i1
        g = gtsam.NonlinearFactorGraph()
        for f in self.priors() if i0 == 0 else ():
            g.add(f)
        for f in extra:
            g.add(f)
        for i in range(i0, i1):
            g.add(self._imu_factors[i])
        for kf, f in self._bias_factors:
            if (i0 == 0 and kf == 0) or (kf > i0 and kf <= i1 and kf != 0):
                g.add(f)
        if self.gnss_bias is not None:
            m0 = self.gnss_epochs(i0, i1)
            m_first = int(m0[0]) if len(m0) else -1
            for kf, f in self._gnss_bias_factors:
                keys = f.keys()
                if i0 == 0 and len(keys) == 1:
                    g.add(f)
                elif len(keys) == 2 and i0 <= kf <= i1 and gtsam.Symbol(keys[1]).index() >= m_first >= 0:
                    g.add(f)
        for f in self.gnss_factors(values, i0, i1):
            g.add(f)
        return g

    def factor_counts(self) -> dict[str, int]:
        """Number of factors by type in the full graph."""
        n_gnss = len(self.gd.t_s)
        n_vel = int(np.any(np.isfinite(self.gd.vel_n), axis=1).sum()) if self.use_velocity else 0
        return {
            "imu_preintegrated": self.K - 1,
            "imu_bias_process": len(self._bias_factors),
            "gnss_position": n_gnss,
            "gnss_velocity": n_vel,
            "gnss_bias_process": len(self._gnss_bias_factors),
            "priors": 2,
        }
