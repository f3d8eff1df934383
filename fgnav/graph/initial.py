"""Initial values for the whole trajectory: alignment, then short overlapping windows solved in turn.

A MEMS IMU's turn-on gyro bias can tilt a dead-reckoned attitude by tens of degrees in minutes, so a
single forward pass is a poor start for the global optimiser.  Instead the recording is cut into
windows (default 60 s, overlapping by 10 s); each is solved with the same factors as the global
problem, starting from dead reckoning from the previous window's last state (reset to the GNSS
fixes where they exist), with the previous estimate as a prior on its first state.  The global
solve then starts from a trajectory that is already close.
"""
from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, G, M, V, X

from ..alignment import Alignment, align, nav_state


def chain_attitude(problem, R_wb0, gyro_bias, i_end: int) -> np.ndarray:
    """Attitudes ``R_wb`` at keyframes ``0..i_end`` propagated with the preintegrated gyro."""
    bias = gtsam.imuBias.ConstantBias(np.zeros(3), np.asarray(gyro_bias, float))
    R = [np.asarray(R_wb0, float)]
    z = np.zeros(3)
    for i in range(i_end):
        ns = problem.pims[i].predict(nav_state(R[-1], z, z), bias)
        R.append(ns.attitude().matrix())
    return np.array(R)


def gnss_velocity_guess(problem) -> np.ndarray:
    """Velocity guess in ``w`` at each GNSS epoch (NaN where none): measured, else differenced positions."""
    gd = problem.gd
    n = len(gd.t_s)
    v_n = np.full((n, 3), np.nan)
    if n >= 2:
        dpos = np.gradient(gd.z_w, gd.t_s, axis=0)
        dt = np.diff(gd.t_s)
        close = np.ones(n, bool)
        close[1:] &= dt < 2.5
        close[:-1] &= dt < 2.5
        v_diff_n = np.einsum("nji,nj->ni", gd.C_wn, dpos)
        v_n[close] = v_diff_n[close]
    if gd.vel_n is not None:
        meas = np.isfinite(gd.vel_n)
        v_n = np.where(meas, gd.vel_n, v_n)
    out = np.einsum("nij,nj->ni", gd.C_wn, np.nan_to_num(v_n))
    out[~np.isfinite(v_n).all(axis=1)] = np.nan
    return out


class WindowedInitializer:
    """Builds initial values for a :class:`~fgnav.graph.problem.Problem` window by window."""

    def __init__(self, problem, window_s: float = 60.0, overlap_s: float = 10.0, progress=None):
        self.p = problem
        self.window_s = window_s
        self.overlap_s = overlap_s
        self.progress = progress
        self.vel_guess = gnss_velocity_guess(problem)
        self.epoch_at_kf = np.full(problem.K, -1)
        self.epoch_at_kf[problem.gd.kf] = np.arange(len(problem.gd.kf))
        self.alignment: Alignment | None = None

    def _first_state(self):
        p = self.p
        self.alignment = al = align(p, lambda R, bg, i: chain_attitude(p, R, bg, i))
        gd = p.gd
        m = 0
        lat, lon, _ = p.frame.w_to_geodetic(gd.z_w[m])
        R_wb = p.frame.R_wn(lat, lon) @ al.R_nb
        p_w = gd.z_w[m] - R_wb @ p.lever_b
        if al.static_until_s is not None or not np.isfinite(self.vel_guess[m]).all():
            v_w = np.zeros(3)
        else:
            v_w = self.vel_guess[m]
        if gd.kf[m] != 0 and al.static_until_s is None and np.isfinite(self.vel_guess[m]).all():
            p_w = p_w - self.vel_guess[m] * (gd.t_s[m] - p.t_kf[0])
        bias = gtsam.imuBias.ConstantBias(np.zeros(3), al.gyro_bias_guess_radps)
        return R_wb, p_w, v_w, bias

    def _dead_reckon(self, values, i_from: int, i_to: int, bias_of_node):
        """Insert guesses for keyframes ``i_from+1..i_to`` by dead reckoning with GNSS resets."""
        p = self.p
        pose = values.atPose3(X(i_from))
        R, pw, vw = pose.rotation().matrix(), pose.translation(), values.atVector(V(i_from))
        for i in range(i_from, i_to):
            bias = bias_of_node(int(p.node_of[i]))
            ns = p.pims[i].predict(nav_state(R, pw, vw), bias)
            R, pw, vw = ns.attitude().matrix(), ns.position(), ns.velocity()
            m = self.epoch_at_kf[i + 1]
            if m >= 0:
                pw = p.gd.z_w[m] - R @ p.lever_b
                vg = self.vel_guess[m]
                if np.isfinite(vg).all():
                    vw = vg
            values.insert(X(i + 1), gtsam.Pose3(gtsam.Rot3(R), pw))
            values.insert(V(i + 1), np.asarray(vw, float))

    def run(self, solve_window) -> gtsam.Values:
        """Initial values for the whole problem.

        ``solve_window(graph, values) -> values`` optimises one window (the batch solver's LM).
        """
        p = self.p
        R0, p0, v0, bias0 = self._first_state()
        p.set_prior_means(gtsam.Pose3(gtsam.Rot3(R0), p0), v0)
        values = gtsam.Values()
        values.insert(X(0), gtsam.Pose3(gtsam.Rot3(R0), p0))
        values.insert(V(0), v0)
        if p.use_M:
            values.insert(M(0), gtsam.imuBias.ConstantBias())
        node_bias = {}

        def bias_of_node(j):
            if j in node_bias:
                return node_bias[j]
            return node_bias[max(node_bias)] if node_bias else bias0

        i0, done = 0, 0
        t = p.t_kf
        # windows grow from 5 s to window_s: a large unknown gyro bias (phone IMUs: degrees per
        # second) is estimated in a short window before it can spoil a long dead-reckoned guess
        length = min(5.0, self.window_s)
        while True:
            i1 = int(np.searchsorted(t, t[i0] + length, side="right")) - 1
            i1 = min(max(i1, i0 + 1), p.K - 1)
            if i1 - i0 < 3 and i1 < p.K - 1:
                i1 = min(i0 + 3, p.K - 1)
            self._dead_reckon(values, done, i1, bias_of_node)
            for j in range(p.J):  # nodes used by the window's intervals or starting at its end
                if p.node_kf[j] <= i1 and not values.exists(B(j)):
                    values.insert(B(j), bias_of_node(j))
            epochs = p.gnss_epochs(i0, i1)
            if p.gnss_bias is not None:
                for m in epochs:
                    if not values.exists(G(int(m))):
                        values.insert(G(int(m)), np.zeros(3))
            extra = self._window_priors(values, i0, epochs) if i0 > 0 else []
            graph = p.graph(values, i0, i1, extra=extra)
            result = solve_window(graph, copy_keys(values, graph.keyVector()))
            values.update(result)
            for j in range(p.J):
                if result.exists(B(j)):
                    node_bias[j] = result.atConstantBias(B(j))
            done = i1
            if self.progress is not None:
                self.progress(i1 + 1, p.K)
            if i1 >= p.K - 1:
                break
            overlap = min(self.overlap_s, 0.5 * length)
            nxt = int(np.searchsorted(t, t[i1] - overlap, side="left"))
            i0 = max(nxt, i0 + 1)
            length = min(2.0 * length, self.window_s)
        return values

    def _window_priors(self, values, i0: int, epochs) -> list:
        """Priors holding a later window's first states near the previous window's estimate."""
        p = self.p
        pose_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([np.radians(0.5)] * 3 + [0.5] * 3))
        out = [
            gtsam.PriorFactorPose3(X(i0), values.atPose3(X(i0)), pose_noise),
            gtsam.PriorFactorVector(V(i0), values.atVector(V(i0)), gtsam.noiseModel.Isotropic.Sigma(3, 0.1)),
        ]
        bkey = p.bias_key_of_kf(i0)
        sig_b = p.bias_proc.initial_sigma()
        out.append(gtsam.PriorFactorConstantBias(bkey, values.atConstantBias(bkey), gtsam.noiseModel.Diagonal.Sigmas(sig_b)))
        if p.use_M:
            out.append(gtsam.PriorFactorConstantBias(M(0), values.atConstantBias(M(0)), gtsam.noiseModel.Diagonal.Sigmas(p.bias_proc.sigma0)))
        if p.gnss_bias is not None and len(epochs):
            gb = p.gnss_bias
            sig = np.array([gb.sigma_e_m, gb.sigma_n_m, gb.sigma_u_m])
            m0 = int(epochs[0])
            out.append(gtsam.PriorFactorVector(G(m0), values.atVector(G(m0)), gtsam.noiseModel.Diagonal.Sigmas(sig)))
        return out


def copy_keys(values: gtsam.Values, keys) -> gtsam.Values:
    """Values restricted to ``keys`` (fgnav's variable kinds: X pose, V/G vectors, B/M biases)."""
    out = gtsam.Values()
    for k in keys:
        ch = chr(gtsam.Symbol(k).chr())
        if ch == "x":
            out.insert(k, values.atPose3(k))
        elif ch in "vg":
            out.insert(k, values.atVector(k))
        else:
            out.insert(k, values.atConstantBias(k))
    return out
