"""The walk online: the same factors as the offline smoother, fed in time order to a fixed-lag smoother.

``fgnav run --mode online`` on a walk (docs/pedestrian.md#online).  The graph is the one
:func:`fgnav.pedestrian.walk.build_walk` makes for the offline smoother, without the closure (it ties
the last standstill to the first, which the lag has marginalised by then).  Every factor is given the
time of its latest variable (a keyframe's time; a bias node's: its first keyframe's) and enters the
smoother at the first update at or after that time; the updates come every ``max_swing_interval_s``
of the walk (0.1 s by default), both feet in one smoother, so the inter-foot bound acts online as it does
offline.  A new keyframe's initial value is predicted from the smoother's current estimate of the one
before it (the preintegrated step, the current bias), not taken from the offline dead reckoning.

What is written for each keyframe is its estimate when it is about to leave the window, ``lag_s`` to
``2 lag_s`` after it (``online.lag_s``; variables leave in batches, see ``OnlineWalk.batch_s``; 0: the
estimate right after the update that added it, a filter), with the smoother's marginal covariance then:
the causal solution.  Variables leave once they are older than
the lag and every factor that names them is in the smoother (the bound of a mid-swing keyframe needs
the other foot's stance keyframe, which is older), through :class:`fgnav.solvers.fixed_lag.FixedLagSmoother`.

What is not online: the keyframes and stances come from the stance detector run over the file (a
sliding window, so causal up to its half-width, 0.05 s by default), and each stance's magnetometer
mean is over the whole stance, so it enters at the stance's end (the factor's latest keyframe).
"""
from __future__ import annotations

import time

import gtsam
import numpy as np

from ..errors import SolveError
from ..options import OnlineOptions
from ..recording import Recording
from ..solution import Solution
from ..solvers.fixed_lag import FixedLagSmoother, isam2_params
from .backbone import FootBackbone, WalkOptions
from .build import WalkGraph, WalkResult, WalkSettings, build_walk, factor_counts, foot_imus, stance_speed_check


def _key_times(feet: dict[str, FootBackbone]) -> dict[int, float]:
    """Time of every variable: a keyframe's time; a bias node's: its first keyframe's."""
    out = {}
    for fb in feet.values():
        t = fb.kf.t_s
        for i, ti in enumerate(t):
            out[int(fb.X(i))] = out[int(fb.V(i))] = float(ti)
        for j in range(fb.n_bias):
            out[int(fb.B(j))] = float(t[np.argmax(fb.bias_of_kf == j)])
    return out


def _thresholds(feet: dict[str, FootBackbone], oo: OnlineOptions) -> dict:
    """iSAM2's relinearisation thresholds per kind of variable, the car's online ones (each foot's keys)."""
    thr = {}
    for fb in feet.values():
        chars = [chr(gtsam.Symbol(k(0)).chr()) for k in (fb.X, fb.V, fb.B)]
        thr[chars[0]] = [oo.relinearize_rotation_rad] * 3 + [oo.relinearize_position_m] * 3
        thr[chars[1]] = [oo.relinearize_velocity_mps] * 3
        thr[chars[2]] = [oo.relinearize_other] * 6
    return thr


def _predict(fb: FootBackbone, i: int, est: gtsam.Values, values: gtsam.Values, guess: gtsam.Values) -> None:
    """Insert keyframe ``i``'s initial pose and velocity, predicted from ``i - 1`` in ``est`` (the offline
    ``guess`` for the first keyframe)."""
    if i == 0 or not est.exists(fb.X(i - 1)):
        values.insert(fb.X(i), guess.atPose3(fb.X(i)))
        values.insert(fb.V(i), guess.atVector(fb.V(i)))
        return
    bkey = fb.B(int(fb.bias_of_kf[i - 1]))
    bias = est.atConstantBias(bkey) if est.exists(bkey) else values.atConstantBias(bkey)
    nxt = fb.pims[i - 1].predict(gtsam.NavState(est.atPose3(fb.X(i - 1)), est.atVector(fb.V(i - 1))), bias)
    v = np.zeros(3) if fb.kf.stance[i] >= 0 else nxt.velocity()
    values.insert(fb.X(i), nxt.pose())
    values.insert(fb.V(i), v)


class OnlineWalk:
    """The replay: factors in time order into one fixed-lag smoother; the causal estimate of every keyframe.

    Parameters
    ----------
    wg : WalkGraph
        The walk built without the closure.
    oo : OnlineOptions
        ``lag_s``: variables older than this leave the window (and their estimate is written then); the
        engine, factorisation and relinearisation thresholds of the car's online mode.
    step_s : float
        Time between updates.
    """

    def __init__(self, wg: WalkGraph, oo: OnlineOptions, step_s: float):
        self.wg, self.lag_s, self.step_s = wg, float(oo.lag_s), float(step_s)
        self.key_time = _key_times(wg.feet)
        self.node_end = {int(fb.B(j)): float(fb.kf.t_s[fb.bias_of_kf == j].max()) for fb in wg.feet.values()
                         for j in range(fb.n_bias)}
        g = wg.graph
        self.factor_time = np.array([max(self.key_time[int(k)] for k in g.at(n).keys()) for n in range(g.size())])
        last_use: dict[int, float] = {}
        for n in range(g.size()):
            for k in g.at(n).keys():
                last_use[int(k)] = max(last_use.get(int(k), -np.inf), self.factor_time[n])
        self.last_use = last_use
        self.smoother = FixedLagSmoother(oo.engine, isam2_params(oo.factorization, _thresholds(wg.feet, oo)))
        self.rows: dict[str, dict[int, tuple]] = {name: {} for name in wg.feet}
        #: variables leave in batches this long: the window then holds lag_s to lag_s + batch_s.  Each
        #: marginalisation costs about the same whatever it drops (measured on a 40 s two-foot walk-s7 walk,
        #: lag 10 s, updates every 0.1 s: leaving at every update 15.5 s of CPU, p99 256 ms an update; in
        #: batches of lag_s 8.7 s, p99 74 ms)
        self.batch_s = max(oo.output_batch_s, self.lag_s)
        self.work_ms: list[float] = []

    def _publish(self, keys: list[int], est: gtsam.Values) -> None:
        """Record the estimate and marginal covariance of the keyframes among ``keys``."""
        for k in keys:
            if k not in self._pose_keys:
                continue
            name, i = self._keyframe_of[k]
            if i in self.rows[name]:
                continue  # written once: when it left the window (or, at lag 0, when it was added)
            fb = self.wg.feet[name]
            self.rows[name][i] = (est.atPose3(fb.X(i)), est.atVector(fb.V(i)), self.smoother.covariance(fb.X(i)),
                                  self.smoother.covariance(fb.V(i)))

    def run(self) -> None:
        wg, g = self.wg, self.wg.graph
        feet = wg.feet.items()
        self._keyframe_of = {int(key(i)): (name, i) for name, fb in feet for i in range(len(fb.kf.t_s)) for key in (fb.X, fb.V)}
        self._pose_keys = {int(fb.X(i)) for _, fb in feet for i in range(len(fb.kf.t_s))}
        bias_of = {int(fb.B(j)): (fb, j) for _, fb in feet for j in range(fb.n_bias)}
        order = np.argsort(self.factor_time, kind="stable")
        t_end = float(self.factor_time.max())
        t0 = float(self.factor_time.min())
        ticks = np.append(np.arange(t0, t_end, self.step_s), t_end)
        added_keys: set[int] = set()
        live: set[int] = set()
        n = 0
        est = gtsam.Values()
        for tick in ticks:
            c0 = time.perf_counter()
            new = []
            while n < len(order) and self.factor_time[order[n]] <= tick + 1e-9:
                new.append(int(order[n]))
                n += 1
            if not new:
                continue
            factors = [g.at(m) for m in new]
            values = gtsam.Values()
            fresh = sorted({int(k) for f in factors for k in f.keys()} - added_keys, key=lambda k: self.key_time[k])
            for k in fresh:
                if values.exists(k):
                    continue
                if k in self._keyframe_of:
                    name, i = self._keyframe_of[k]
                    _predict(wg.feet[name], i, est, values, wg.values)
                else:  # a bias node starts at the estimate of the node before it
                    fb, j = bias_of[k]
                    before = fb.B(j - 1) if j > 0 else None
                    values.insert(k, est.atConstantBias(before) if before is not None and est.exists(before)
                                  else wg.values.atConstantBias(k))
            for k in fresh:  # the elimination order: oldest first, so the tree stays a chain in time; a bias
                # node after the last keyframe it holds (eliminated before them it joins all their cliques)
                self.smoother.set_time(k, self.node_end[k] if k in bias_of else self.key_time[k], bias_node=k in bias_of)
            added_keys.update(fresh)
            # leaving: in the smoother before this update (never the update that adds a variable)
            old = sorted(k for k in live if self.key_time[k] < tick - self.lag_s and self.last_use[k] <= tick + 1e-9)
            if old and self.lag_s > 0 and min(self.key_time[k] for k in old) >= tick - self.lag_s - self.batch_s:
                old = []  # they leave in batches (below)
            live.update(fresh)
            if old:  # their estimate as they leave (the causal, lag-smoothed one), then marginalise
                self._publish(old, self.smoother.estimate())
            self.smoother.update(factors, values, marginalize=old)
            live.difference_update(old)
            est = self.smoother.estimate()
            if self.lag_s == 0.0:
                self._publish(fresh, est)
            self.work_ms.append(1e3 * (time.perf_counter() - c0))
        self._publish(sorted(live, key=lambda k: self.key_time[k]), est)


def run_walk_online(rec: Recording, opt: WalkOptions, settings: WalkSettings, names: list[str],
                    oo: OnlineOptions, imus: dict | None = None) -> WalkResult:
    """The causal solution of a walk (module docstring); the same :class:`WalkResult` as offline
    (``imus``: every foot's IMU stream, read from the dataset when None)."""
    t0 = time.perf_counter()
    imus = foot_imus(rec) if imus is None else imus
    wg = build_walk(rec, opt, settings, names, imus)
    t_build = time.perf_counter() - t0
    replay = OnlineWalk(wg, oo, opt.max_swing_interval_s)
    replay.run()
    sols = {}
    for name, fb in wg.feet.items():
        rows = replay.rows[name]
        K = len(fb.kf.t_s)
        if len(rows) != K:
            raise SolveError(f"online walk: foot {name!r}: {K - len(rows)} of {K} keyframes got no estimate")
        poses = [rows[i][0] for i in range(K)]
        R = np.array([p.rotation().matrix() for p in poses])
        p = np.array([p.translation() for p in poses])
        v = np.array([rows[i][1] for i in range(K)])
        P_pose = np.array([rows[i][2] for i in range(K)])
        P_vel = np.array([rows[i][3] for i in range(K)])
        sols[name] = Solution(rec.frame, fb.kf.t_s.copy(), R, p, v, P_pose, P_vel, np.zeros(0), np.zeros((0, 6)), None,
                              method="walk-online")
    work = np.array(replay.work_ms)
    stats = {"keyframes": int(sum(len(fb.kf.t_s) for fb in wg.feet.values())),
             "bias_nodes": int(sum(fb.n_bias for fb in wg.feet.values())), "variables": int(wg.values.size()),
             "updates": int(len(work)),
             "lag_s": float(oo.lag_s), "factors_total": int(wg.graph.size()),
             "work_ms": {"p50": float(np.percentile(work, 50)), "p99": float(np.percentile(work, 99)),
                         "max": float(work.max())} if len(work) else {},
             "timings_s": {"build_s": t_build, "solve_s": time.perf_counter() - t0 - t_build},
             "stances": {n: len(fb.kf.stances) for n, fb in wg.feet.items()}, "factors": factor_counts(wg)}
    zupt_scale, reasons = stance_speed_check(wg.feet, sols)  # on the written (causal) estimates
    integrity = {"status": "degraded" if reasons else "ok", "reasons": reasons, "checks": [],
                 "zupt_noise_scale": zupt_scale}
    return WalkResult(sols, {n: fb.kf for n, fb in wg.feet.items()}, stats, integrity)
