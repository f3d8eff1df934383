"""Initial values for the whole trajectory: alignment, then short overlapping windows solved in turn.

A MEMS IMU's turn-on gyro bias can tilt a dead-reckoned attitude by tens of degrees in minutes (a
phone's by degrees per second), so a single forward pass is a poor start for the global optimiser.
Instead the recording is cut into windows that grow from 5 s to 60 s (overlapping by up to 10 s);
each is solved with the same factors as the global problem, starting from dead reckoning from the
previous window's last state (reset to the sensors' position/velocity fixes where they exist), with
the previous estimate as a prior on its first state.  The global solve then starts from a trajectory
that is already close.

On good data (GNSS velocity, a stationary start) one dead-reckoning pass reset at the fixes is tried
first and used when its own test passes (:mod:`fgnav.graph.dead_reckoning`: half the CPU of the windows
on car-s1's hour).  With sparse fixes a window is made long enough to hold ``MIN_WINDOW_FIXES`` fixes,
and one after a window that still had fewer is not held tightly to it (docs/initialisation.md).
"""
from __future__ import annotations

import logging

import gtsam
import numpy as np
from gtsam.symbol_shorthand import M, V, X

from ..alignment import Alignment, align, nav_state
from .dead_reckoning import DeadReckoningStart, InitChoice, solve_keyframe_window

log = logging.getLogger("fgnav")


def chain_attitude(problem, R_wb0, gyro_bias, i_end: int) -> np.ndarray:
    """Attitudes ``R_wb`` at keyframes ``0..i_end`` propagated with the preintegrated gyro."""
    bias = gtsam.imuBias.ConstantBias(np.zeros(3), np.asarray(gyro_bias, float))
    R = [np.asarray(R_wb0, float)]
    z = np.zeros(3)
    for i in range(i_end):
        ns = problem.pims[i].predict(nav_state(R[-1], z, z), bias)
        R.append(ns.attitude().matrix())
    return np.array(R)


def next_window(t: np.ndarray, i0: int, i1: int, length_s: float, overlap_s: float, window_s: float) -> tuple[int, float]:
    """Start keyframe and length [s] of the next initialisation window after ``[i0, i1]``: it overlaps the
    last one by ``overlap_s`` (at most half its length) and is twice as long, up to ``window_s``."""
    overlap = min(overlap_s, 0.5 * length_s)
    nxt = int(np.searchsorted(t, t[i1] - overlap, side="left"))
    return max(nxt, i0 + 1), min(2.0 * length_s, window_s)


#: fixes a window needs to determine its states (position-only fixes: three give velocity and
#: acceleration, hence tilt; one more for redundancy).  A window holding fewer is made longer, and the
#: window after one that is still undetermined gets loose priors (docs/initialisation.md)
MIN_WINDOW_FIXES = 4
#: a window grows to hold MIN_WINDOW_FIXES fixes up to this many times ``window_s`` (a recording whose
#: GNSS ends keeps windows of ordinary length)
MAX_FIX_WINDOW = 4.0


def fixes_in(problem, i0: int, i1: int) -> int:
    """GNSS fixes at keyframes ``i0..i1`` (0 without GNSS)."""
    g = problem.gnss
    return 0 if g is None else len(g.epochs(i0, i1))


def window_end_with_fixes(problem, i0: int, i1: int, max_s: float) -> int:
    """``i1``, or the keyframe of a later fix so that ``i0..i1`` holds ``MIN_WINDOW_FIXES`` fixes, within ``max_s`` [s].

    With fixes 10-30 s apart a window of 5-60 s holds one or two: its states are not determined by
    them, and a window held to such an estimate diverged (850 m with fixes 20 s apart).
    """
    g = problem.gnss
    if g is None or fixes_in(problem, i0, i1) >= MIN_WINDOW_FIXES:
        return i1
    later = g.gd.kf[g.gd.kf > i1]
    need = MIN_WINDOW_FIXES - fixes_in(problem, i0, i1)
    if len(later) == 0:
        return i1
    cand = int(later[min(need, len(later)) - 1])
    if problem.t_kf[cand] - problem.t_kf[i0] > max_s:
        within = later[problem.t_kf[later] - problem.t_kf[i0] <= max_s]
        return int(within[-1]) if len(within) else i1
    return cand


def first_fix(blocks, i: int, R_wb):
    """Body position and velocity in ``w`` at keyframe ``i``: the first each offered by any block (None if none)."""
    p = v = None
    for b in blocks:
        pb, vb = b.fix(i, R_wb)
        p = pb if p is None else p
        v = vb if v is None else v
    return p, v


class GrowingWindows:
    """What every initialiser shares: a problem solved over windows growing to ``window_s`` [s] that
    overlap by ``overlap_s`` (class defaults per initialiser), a progress callback, the alignment found."""

    window_s: float = 60.0
    overlap_s: float = 10.0

    def __init__(self, problem, window_s: float | None = None, overlap_s: float | None = None, progress=None):
        self.p = problem
        self.window_s = type(self).window_s if window_s is None else window_s
        self.overlap_s = type(self).overlap_s if overlap_s is None else overlap_s
        self.progress = progress
        self.alignment = None
        #: which initial guess was used and why (``summary.json``: ``solver.initialisation``)
        self.choice = InitChoice("windows", "growing windows (the only initialiser of this backbone)")

    def _fix(self, i: int, R_wb):
        return first_fix(self.p.blocks, i, R_wb)


class WindowedInitializer(GrowingWindows):
    """Builds initial values for a :class:`~fgnav.graph.problem.Problem` window by window."""

    alignment: Alignment | None

    def first_state(self):
        """Alignment and the state at the first GNSS keyframe: ``(R_wb, p_w, v_w, bias)``.

        Also what the Kalman baselines start from, so that filter and smoother share one initialisation.
        """
        p = self.p
        if p.gauge is not None:  # no GNSS: levelled at rest, position and heading the gauge's (fgnav.graph.gauge)
            self.alignment = al = p.gauge.alignment()
            return p.gauge.first_state(al)
        self.alignment = al = align(p, lambda R, bg, i: chain_attitude(p, R, bg, i))
        gd = p.gnss.gd
        lat, lon, _ = p.frame.w_to_geodetic(gd.z_w[0])
        R_wb = p.frame.R_wn(lat, lon) @ al.R_nb
        i_first = int(gd.kf[0])
        p_w, v_fix = self._fix(i_first, R_wb)
        v_w = np.zeros(3) if (al.static_until_s is not None or v_fix is None) else v_fix
        if i_first != 0 and al.static_until_s is None and v_fix is not None:
            p_w = p_w - v_fix * (p.t_kf[i_first] - p.t_kf[0])
        bias = gtsam.imuBias.ConstantBias(np.zeros(3), al.gyro_bias_guess_radps)
        return R_wb, p_w, v_w, bias

    def _dead_reckon(self, values, i_from: int, i_to: int, bias_of_node):
        """Insert guesses for keyframes ``i_from+1..i_to`` by dead reckoning, reset at the fixes."""
        p = self.p
        pose = values.atPose3(X(i_from))
        R, pw, vw = pose.rotation().matrix(), pose.translation(), values.atVector(V(i_from))
        for i in range(i_from, i_to):
            ns = p.pims[i].predict(nav_state(R, pw, vw), bias_of_node(int(p.node_of[i])))
            R, pw, vw = ns.attitude().matrix(), ns.position(), ns.velocity()
            pf, vf = self._fix(i + 1, R)
            pw = pw if pf is None else pf
            vw = vw if vf is None else vf
            values.insert(X(i + 1), gtsam.Pose3(gtsam.Rot3(R), pw))
            values.insert(V(i + 1), np.asarray(vw, float))

    def run(self, solve_window) -> gtsam.Values:
        """Initial values for the whole problem.

        ``solve_window(graph, values) -> values`` optimises one window (the batch solver's LM).
        """
        p = self.p
        R0, p0, v0, bias0 = self.first_state()
        # at rest on a stationary start (what the levelling assumed): held there even when no GNSS speed
        # lets the stop detector see the stop (an outage at the start: 18.8 m/s at t0 after 200 s without fixes)
        still = self.alignment.static_until_s is not None
        p.set_prior_means(gtsam.Pose3(gtsam.Rot3(R0), p0), v0, p.opt.zupt.sigma_velocity_mps if still else None)
        values = gtsam.Values()
        values.insert(X(0), gtsam.Pose3(gtsam.Rot3(R0), p0))
        values.insert(V(0), v0)
        if p.use_M:
            values.insert(M(0), gtsam.imuBias.ConstantBias())
        dr, self.choice = DeadReckoningStart(p, self.alignment, self._fix, self.window_s).run(values, bias0, solve_window)
        log.info("initialisation: %s (%s)", "one dead-reckoning pass" if dr is not None else "growing windows",
                 self.choice.reason)
        if dr is not None:  # good data: the global solve starts from the pass (fgnav.graph.dead_reckoning)
            if self.progress is not None:
                self.progress(p.K, p.K)
            return dr
        node_bias = {}

        def bias_of_node(j):
            if j in node_bias:
                return node_bias[j]
            return node_bias[max(node_bias)] if node_bias else bias0

        i0, done = 0, 0
        # whether the state the next window starts from is pinned down (by fixes; by the gauge without GNSS)
        determined = p.gauge is not None
        t = p.t_kf
        # windows grow from 5 s to window_s: a large unknown gyro bias (phone IMUs: degrees per
        # second) is estimated in a short window before it can spoil a long dead-reckoned guess
        length = min(5.0, self.window_s)
        while True:
            i1 = int(np.searchsorted(t, t[i0] + length, side="right")) - 1
            i1 = min(max(i1, i0 + 1), p.K - 1)
            if i1 - i0 < 3 and i1 < p.K - 1:
                i1 = min(i0 + 3, p.K - 1)
            i1 = window_end_with_fixes(p, i0, i1, MAX_FIX_WINDOW * self.window_s)
            self._dead_reckon(values, done, i1, bias_of_node)
            solve_keyframe_window(p, values, i0, i1, bias_of_node, not determined, solve_window, node_bias)
            determined = determined or fixes_in(p, i0, i1) >= MIN_WINDOW_FIXES
            done = i1
            if self.progress is not None:
                self.progress(i1 + 1, p.K)
            if i1 >= p.K - 1:
                break
            i0, length = next_window(t, i0, i1, length, self.overlap_s, self.window_s)
        return values
