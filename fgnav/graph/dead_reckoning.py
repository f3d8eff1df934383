"""The cheap initial guess: one dead-reckoning pass reset at the fixes, used when a stated test says it is good.

The growing windows of :mod:`fgnav.graph.initial` solve the recording about twice over before the
global solve (75 window solves on a 1 h drive, 17 % of a run's CPU).  On good data one forward pass
of the preintegrated IMU from the alignment, with position and velocity reset at every fix, is
already close enough for the global solve.  Whether it is, is tested on the pass itself:

1. the test must be able to see an attitude error: roll and pitch from a stationary start (levelling
   or gyrocompassing), a heading found, and measured GNSS velocity (a heading or tilt error turns the
   velocity change the IMU predicts between two fixes away from the measured one; positions alone
   a second later barely see it);
2. at every fix the pass's state before the reset is compared with the fix: the position and velocity
   innovations are normalised by what the stated noise predicts (both fixes' sigmas, the velocity reset's
   error carried over the gap, the accelerometer's turn-on bias and the levelling's tilt over the gap,
   the velocity random walk) -- but not the gyro bias the alignment could not see: that is what the
   test is for;
3. over the last ``TEST_FIXES`` fixes, more than ``MAX_RECENT_EXCEED`` beyond the 99 % point of their
   chi-square stop the pass: one window ending there re-estimates the biases and the pass goes on
   (:class:`DeadReckoningStart`); re-estimations more often than every ``MIN_STRETCH_WINDOWS`` window
   lengths, or more than ``MAX_EXCEED_SHARE`` of all fixes beyond their 99 % point at the end
   (1 % expected; degraded stretches with honest sigmas pass), and the windows run instead.

On a phone IMU (a gyro bias of degrees per second that a moving start cannot see, or one that wanders)
the pass fails again within seconds of each re-estimation and the windows are chosen.  The choice and its figures are in
``summary.json`` (``solver.initialisation``) and the log (docs/initialisation.md).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from ..alignment import nav_state

log = logging.getLogger("fgnav")

#: largest share of fixes whose normalised innovation may exceed its 99 % chi-square point
MAX_EXCEED_SHARE = 0.05
#: longest stretch without fixes the pass may cross (the start and the end included) [s]: car-s1's
#: outages are 31-61 s; a recording whose GNSS ends (``--without gnss --after T``) gets the windows,
#: which carry the odometer and the other sensors through it
MAX_GAP_S = 120.0
#: fewest fixes the test needs (fewer: the windows, which are cheap then anyway)
MIN_TESTED_FIXES = 10
#: the test runs over the last this many fixes ...
TEST_FIXES = 30
#: ... and fails when more than this many exceed their 99 % point (binomial, p = 1 %: 0.3 % chance for 3 of 30)
MAX_RECENT_EXCEED = 2
#: re-estimations more often than every this many window lengths: the windows run instead
MIN_STRETCH_WINDOWS = 3.0


def solve_keyframe_window(p, values: gtsam.Values, i0: int, i1: int, bias_for, loose: bool, solve_window,
                          node_bias: dict) -> None:
    """Solve keyframes ``i0..i1`` of problem ``p`` in place: the step of the initialisation windows and of
    the dead-reckoning pass's bias re-estimation.

    Bias nodes used up to ``i1`` and not yet in ``values`` start at ``bias_for(j)``; the blocks' initial
    values are inserted; a window after the first is held to what comes before it by the window
    priors (``loose``: as loose priors); ``solve_window(graph, values) -> values`` optimises it.  The
    result goes into ``values``, and the bias nodes it holds into ``node_bias``.
    """
    for j in range(p.J):  # nodes used by the window's intervals or starting at its end
        if p.node_kf[j] <= i1 and not values.exists(B(j)):
            values.insert(B(j), bias_for(j))
    p.insert_block_initial(values, i0, i1)
    extra = p.window_priors(values, i0, i1, loose=loose) if i0 > 0 else []
    graph = p.graph(values, i0, i1, extra=extra)
    result = solve_window(graph, p.subset(values, graph.keyVector()))
    values.update(result)
    for j in range(p.J):
        if result.exists(B(j)):
            node_bias[j] = result.atConstantBias(B(j))


@dataclass
class InitChoice:
    """Which initial guess was used and why (``summary.json``: ``solver.initialisation``)."""

    method: str  #: "dead_reckoning" or "windows"
    reason: str
    fixes_tested: int = 0
    exceed_share: float | None = None
    median_nis_per_dof: float | None = None
    #: times [s] at which the pass's biases were re-estimated by one window
    reestimations_t_s: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"method": self.method, "reason": self.reason, "fixes_tested": self.fixes_tested,
                "exceed_share": self.exceed_share, "median_nis_per_dof": self.median_nis_per_dof,
                "reestimations_t_s": self.reestimations_t_s}


def eligible(problem, alignment) -> str | None:
    """Why the dead-reckoning test cannot be trusted on these data (None when it can)."""
    g = problem.gnss
    if g is None:
        return "no GNSS fixes to reset at"
    if not g.use_velocity:
        return "no GNSS velocity: positions alone cannot show an attitude error of the pass"
    if alignment.static_until_s is None and alignment.heading_method != "gyrocompass":
        return "no stationary start: roll and pitch unknown until the windows estimate them"
    if not alignment.heading_observable:
        return "heading not found by the alignment"
    t = np.concatenate([[problem.t_kf[0]], g.gd.t_s, [problem.t_kf[-1]]])
    gap = float(np.max(np.diff(t)))
    if gap > MAX_GAP_S:
        return (f"a stretch of {gap:.0f} s without fixes (more than {MAX_GAP_S:g} s): the pass would be inertial "
                f"navigation alone there, where the windows use every other sensor")
    return None


def innovation_sigmas(problem, alignment, dt_s, sp_prev, sp, sv_prev, sv):
    """Predicted 1-sigma of the position and velocity innovations at a fix ``dt_s`` after the last reset.

    ``sp*``, ``sv*``: (N, 3) position and velocity sigmas of the previous and this fix [m, m/s].
    Returns ``(sigma_p (N, 3) [m], sigma_v (N, 3) [m/s])`` (see the module docstring, step 2).
    """
    noise = problem.rec.config.imu.noise
    dt = np.asarray(dt_s, float)[:, None]
    a0 = noise.bias_process("accel")[0]
    tilt = np.radians(float(np.max(alignment.sigma_rph_deg[:2])))
    acc = np.hypot(a0, 9.8 * tilt)  # an accelerometer error the pass does not know, as an acceleration
    vrw = noise.accel_white_mps2_sqrt_hz
    s_v = np.sqrt(sv_prev**2 + sv**2 + (acc * dt) ** 2 + vrw**2 * dt)
    s_p = np.sqrt(sp_prev**2 + sp**2 + (sv_prev * dt) ** 2 + (0.5 * acc * dt**2) ** 2 + vrw**2 * dt**3 / 3.0)
    return s_p, s_v


class DeadReckoningStart:
    """One pass of the IMU from the aligned first state, reset at the fixes, tested as it goes.

    A MEMS gyro's bias wanders (car-s1: 7.2 deg/h over 600 s) and the alignment's guess of it ages: on
    car-s1's hour the pass explained the fixes for 1500 s and failed 91-100 % of them after 2100 s.  So
    the test runs over the last ``TEST_FIXES`` fixes; when more than ``MAX_RECENT_EXCEED`` of them exceed
    their 99 % point, one window of ``window_s`` ending there is solved (the windows' own solve, loose
    priors) and the pass goes on from its state and biases.  When such re-estimations come more often
    than every ``MIN_STRETCH_WINDOWS`` windows' length the pass saves nothing: the windows run instead.

    Parameters
    ----------
    problem : Problem
    alignment : Alignment
    fix : callable ``(i, R_wb) -> (p_w or None, v_w or None)``
        The fixes at keyframe ``i`` (:func:`fgnav.graph.initial.first_fix`).
    window_s : float
        Length of a re-estimation window [s].
    """

    def __init__(self, problem, alignment, fix, window_s: float = 60.0):
        self.p = problem
        self.al = alignment
        self.fix = fix
        self.window_s = window_s
        g = problem.gnss
        #: GNSS epoch at each keyframe (-1: none)
        self._epoch_at_kf = np.full(problem.K, -1)
        if g is not None:
            self._epoch_at_kf[g.gd.kf] = np.arange(len(g.gd.kf))

    def run(self, values: gtsam.Values, bias, solve_window) -> tuple[gtsam.Values | None, InitChoice]:
        """``(values of every variable, choice)``; values is None when the windows must run.

        ``solve_window(graph, values) -> values`` is the windows' solve (batch LM).
        """
        why = eligible(self.p, self.al)
        if why is not None:
            return None, InitChoice("windows", why)
        from scipy.special import chdtri  # the chi-square upper quantile (scipy.stats is slow to import)

        p = self.p
        out = gtsam.Values(values)
        self._q99 = {d: float(chdtri(d, 0.01)) for d in (3, 4, 5, 6)}
        nis_all, recent, restarts = [], [], []
        node_bias = {}
        i, last_fix = 0, None
        while i < p.K - 1:
            i_stop = self._pass(out, bias, i, last_fix, nis_all, recent, node_bias)
            if i_stop is None:
                break
            restarts.append(float(p.t_kf[i_stop]))
            if len(restarts) * MIN_STRETCH_WINDOWS * self.window_s > p.t_kf[i_stop] - p.t_kf[0] + MIN_STRETCH_WINDOWS * self.window_s:
                return None, InitChoice("windows", (f"dead reckoning reset at the fixes needed its biases re-estimated "
                                                    f"{len(restarts)} times by t = {p.t_kf[i_stop]:.0f} s (more often than "
                                                    f"every {MIN_STRETCH_WINDOWS * self.window_s:g} s): the IMU's errors "
                                                    f"wander faster than one pass can follow"), len(nis_all))
            bias = self._reestimate(out, i_stop, node_bias, solve_window)
            recent.clear()
            i, last_fix = i_stop, i_stop
        for j in range(p.J):
            if not out.exists(B(j)):
                out.insert(B(j), node_bias.get(j, bias))
        p.insert_block_initial(out, 0, p.K - 1)
        nis = np.array(nis_all)
        if len(nis) < MIN_TESTED_FIXES:
            return None, InitChoice("windows", f"{len(nis)} fixes to test the dead-reckoning pass on (fewer than {MIN_TESTED_FIXES})")
        share = float(np.mean(nis[:, 0] > nis[:, 2]))
        med = float(np.median(nis[:, 0] / nis[:, 1]))
        if share > MAX_EXCEED_SHARE:
            return None, InitChoice("windows", (f"dead reckoning reset at the fixes: {100 * share:.1f} % of {len(nis)} fixes "
                                                f"beyond their 99 % chi-square point (more than {100 * MAX_EXCEED_SHARE:g} %)"),
                                    len(nis), share, med)
        reason = (f"dead reckoning reset at the fixes, {len(restarts)} bias re-estimation(s) (at t = "
                  f"{', '.join(f'{t:.0f}' for t in restarts) or '-'} s): {100 * share:.1f} % of {len(nis)} fixes beyond "
                  f"their 99 % chi-square point, median NIS/dof {med:.2f}")
        choice = InitChoice("dead_reckoning", reason, len(nis), share, med)
        choice.reestimations_t_s = restarts
        return out, choice

    def _pass(self, values, bias, i_from, last_fix, nis_all, recent, node_bias) -> int | None:
        """Dead-reckon from keyframe ``i_from`` (in ``values``) to the end, or to the keyframe (returned)
        where the recent fixes fail the test; keyframes after ``i_from`` up to there go into ``values``."""
        p = self.p
        pose = values.atPose3(X(i_from))
        R, pw, vw = pose.rotation().matrix(), pose.translation(), values.atVector(V(i_from))
        for i in range(i_from, p.K - 1):
            j = int(p.node_of[i])
            node_bias.setdefault(j, bias)
            ns = p.pims[i].predict(nav_state(R, pw, vw), bias)
            R, pw, vw = ns.attitude().matrix(), ns.position(), ns.velocity()
            pf, vf = self.fix(i + 1, R)
            if pf is not None and last_fix is not None:
                r = self._nis(i + 1, last_fix, R, pw, vw, pf, vf)
                if r is not None:
                    nis_all.append(r)
                    recent.append(r[0] > r[2])
                    del recent[:-TEST_FIXES]
            if pf is not None:
                last_fix = i + 1
            pw = pw if pf is None else pf
            vw = vw if vf is None else vf
            values.insert(X(i + 1), gtsam.Pose3(gtsam.Rot3(R), pw))
            values.insert(V(i + 1), np.asarray(vw, float))
            if len(recent) == TEST_FIXES and sum(recent) > MAX_RECENT_EXCEED and p.t_kf[i + 1] - p.t_kf[0] > self.window_s:
                return i + 1
        return None

    def _reestimate(self, values, i1: int, node_bias, solve_window):
        """Solve the window of ``window_s`` ending at keyframe ``i1``; update ``values``; the bias at ``i1``."""
        p = self.p
        i0 = max(int(np.searchsorted(p.t_kf, p.t_kf[i1] - self.window_s, side="left")), 0)
        solve_keyframe_window(p, values, i0, i1, lambda j: node_bias.get(j, node_bias[max(node_bias)]), True,
                              solve_window, node_bias)
        log.debug("dead reckoning: biases re-estimated over t = %.1f..%.1f s", p.t_kf[i0], p.t_kf[i1])
        return node_bias[max(k for k in node_bias if p.node_kf[k] <= i1)]

    def _nis(self, i: int, i_prev: int, R, pw, vw, pf, vf):
        """``(NIS, dof, 99 % point)`` of the fix at keyframe ``i`` against the pass since the fix at ``i_prev``."""
        g = self.p.gnss
        gd = g.gd
        m, mp = int(self._epoch_at_kf[i]), int(self._epoch_at_kf[i_prev])
        if m < 0 or mp < 0 or not (g.accept[m] and g.accept[mp]) or vf is None:
            return None
        C = gd.C_wn[m]
        r_p = C.T @ (pw - pf)
        dt = np.array([self.p.t_kf[i] - self.p.t_kf[i_prev]])
        s_p, s_v = innovation_sigmas(self.p, self.al, dt, gd.sigma_p[mp][None], gd.sigma_p[m][None],
                                     gd.sigma_v[mp][None], gd.sigma_v[m][None])
        measured = np.isfinite(gd.vel_n[m]) & np.isfinite(gd.vel_n[mp])
        r_v = (C.T @ (vw - vf))[measured]
        nis = float(np.sum((r_p / s_p[0]) ** 2) + np.sum((r_v / s_v[0][measured]) ** 2))
        dof = 3 + int(measured.sum())
        return nis, dof, self._q99[dof]
