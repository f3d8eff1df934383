"""The online mode's outputs: each keyframe right after its update (``filtered``) and ``lag_s`` after it
(``lag``: the causal solution), the IMU bias nodes, the blocks' table rows, and per-update latency.

:class:`Publisher` owns the queue of keyframes waiting for their lag and what has been written; it
reads the smoother but never changes it.
"""
from __future__ import annotations

import time
from collections import deque

import numpy as np
from gtsam.symbol_shorthand import B, V, X

from ..graph.streaming import BlockWindow
from .records import BiasRecord, KeyframeRecord, Kf, LatencyHistogram


def keyframe_record(values, kx, kv, kb, t, available, cov) -> KeyframeRecord:
    """The record of keyframe ``(kx, kv)`` with bias ``kb`` from ``values`` (``cov(key)``: covariance or None)."""
    pose = values.atPose3(kx)
    bias = values.atConstantBias(kb).vector() if values.exists(kb) else None
    return KeyframeRecord(t, pose.rotation().matrix(), pose.translation(), values.atVector(kv), cov(kx), cov(kv),
                          available, bias)


def latency_row(t_s: float, stream_t_s: float, wall: tuple, published: tuple, info, chores, **parts_ms) -> dict:
    """A row of ``latency.csv``: the update of keyframe ``t_s`` started at ``wall = (perf_counter,
    thread_time)``, its estimate out at ``published`` (the same clocks); ``info`` and ``chores`` the
    update's own counters and timings, ``parts_ms`` more timings [ms]."""
    row = {"t_s": t_s, "stream_t_s": stream_t_s, "compute_ms": 1e3 * (time.perf_counter() - wall[0]),
           "cpu_ms": 1e3 * (time.thread_time() - wall[1]), "data_delay_s": stream_t_s - t_s,
           "latency_ms": 1e3 * (published[0] - wall[0]), "latency_cpu_ms": 1e3 * (published[1] - wall[1])}
    row.update(info or {})
    row.update(chores)
    row.update(parts_ms)  # output files and buffer trimming
    return row


def _none(key):
    return None


class Publisher:
    """Writes estimates to a sink as they become final (see the module documentation).

    Parameters
    ----------
    sink : FolderSink or MemorySink
    options : RunOptions
        ``online.lag_s``, ``online.covariances``, ``online.output_batch_s``, ``online.window_every_s``,
        ``keyframes``.
    """

    def __init__(self, sink, options):
        self.sink = sink
        self.opt = options
        self.oo = options.online
        self.latency = LatencyHistogram()  # until the estimate is published
        self.work = LatencyHistogram()  # the whole update
        self.reset()

    def reset(self) -> None:
        self.pending: deque[Kf] = deque()  #: keyframes waiting for their lag output
        self.emitted_bias: set = set()
        self.table_emitted: dict[str, float] = {}
        self.tables_to = -np.inf
        self.newest: tuple | None = None  #: (KeyframeRecord, 9x9 covariance or None)
        self.newest_joint = None  #: joint covariance of the newest keyframe's pose, velocity and bias

    def oldest_pending(self) -> float | None:
        return self.pending[0].t if self.pending else None

    # ---------------------------------------------------------------- the start-up
    def startup(self, sol, T: float) -> None:
        """The batch estimate of every keyframe, bias node and table row: what the online mode has at ``T``."""
        p, values = sol.problem, sol.values
        cov = sol.covariances(self.oo.covariances)
        L = self.oo.lag_s
        for i, t in enumerate(p.t_kf):
            rec = keyframe_record(values, X(i), V(i), p.bias_key_of_kf(i), float(t), T, cov)
            self.sink.keyframe(rec, "filtered")
            if t <= T - L:
                self.sink.keyframe(rec, "lag")
            else:
                self.pending.append(Kf(i, float(t)))
        for j in range(p.J - 1):  # the last node is still in use
            self.sink.bias(BiasRecord(float(p.t_node[j]), values.atConstantBias(B(j)).vector(), cov(B(j)), T))
            self.emitted_bias.add(j)
        t_last = float(p.t_kf[-1])
        for b in p.blocks:
            for stem, tab in b.tables(values, None).items():
                if "t_s" in tab:
                    rows = tab[tab["t_s"] <= t_last]
                    self.sink.table_rows(stem, rows)
                    self.table_emitted[stem] = t_last
        self.tables_to = t_last

    # ---------------------------------------------------------------- after every update
    def newest_estimate(self, s, joint, t_new: float, filtered: bool) -> KeyframeRecord:
        """The newest keyframe's record from ``joint`` (its pose, velocity and bias covariance); written
        as the ``filtered`` row (and queued for its lag row) when ``filtered``."""
        est = s.estimate
        kf = s.kfs[-1]
        jb = s.current_node()
        pose = est.atPose3(X(kf.g))
        P9 = joint[:9, :9] if self.oo.covariances else None
        rec = KeyframeRecord(kf.t, pose.rotation().matrix(), pose.translation(), est.atVector(V(kf.g)),
                             None if P9 is None else P9[:6, :6], None if P9 is None else P9[6:9, 6:9], t_new,
                             est.atConstantBias(B(jb)).vector())
        self.newest = (rec, P9)
        self.newest_joint = joint
        if filtered:
            self.sink.keyframe(rec, "filtered")
            self.pending.append(Kf(kf.g, kf.t))
        return rec

    def emit_due(self, s, t_new: float, phase: int, everything: bool = False) -> None:
        """Write the keyframes, bias nodes and table rows whose lag has passed (``phase``: the update's
        place in the cycle of ten, :meth:`OnlineNavigator.phase_of_cycle`)."""
        L = self.oo.lag_s
        t_lim = np.inf if everything else t_new - L
        cov = s.smoother.covariance if self.oo.covariances else _none
        est = s.estimate
        newest = self.newest[0] if self.newest is not None else None
        # older keyframes are written a batch at a time, on the update of the cycle of ten that has no
        # other chore: their covariances share one walk up the Bayes tree (each lag L to L + 2
        # output_batch_s).  With 1 s keyframes a second's worth on such an update that added no aiding
        # factors; with 10 Hz keyframes (ten a cycle) what has passed the lag, whatever the update
        # added: with a vehicle constraint at every keyframe no update is without aiding factors, and
        # the batch then waited for its deadline and fell on any update, also with the periodic
        # re-weighting (measured)
        pending = self.pending
        deep = pending and newest is not None and pending[0].t < newest.t_s
        batch = self.oo.output_batch_s
        oldest = pending[0].t if pending else np.inf
        if self.opt.keyframes.max_interval_s < batch:  # several keyframes a batch: what has passed the lag, once a cycle
            ready = phase == 6
        else:
            ready = phase == 6 and not s.busy and oldest <= t_lim - batch
        if deep and not everything and not ready and oldest > t_lim - 2 * batch:
            t_lim = -np.inf  # not yet: wait for a quiet update (at most another batch)
        while pending and pending[0].t <= t_lim:
            k = pending.popleft()
            if not est.exists(X(k.g)):
                continue
            if newest is not None and newest.t_s == k.t and newest.P_pose is not None:
                rec = KeyframeRecord(**{**newest.__dict__, "available_s": t_new})
            else:
                jb = s.node_of(k.t)
                kb = B(jb) if est.exists(B(jb)) else B(s.current_node())
                rec = keyframe_record(est, X(k.g), V(k.g), kb, k.t, t_new, cov)
            self.sink.keyframe(rec, "lag")
        j_now = s.current_node()
        for j in sorted(s.node_t):
            if j in self.emitted_bias or not est.exists(B(j)):
                continue
            t_end = s.key_time.get(B(j))
            if everything or (j < j_now and t_end is not None and t_end <= t_lim):
                self.sink.bias(BiasRecord(s.node_t[j], est.atConstantBias(B(j)).vector(), cov(B(j)), t_new))
                self.emitted_bias.add(j)

    def emit_final(self, s, streams, t_new: float, phase: int) -> None:
        """The end of the stream: everything still pending, with the final estimate."""
        self.emit_due(s, t_new, phase, everything=True)
        if s.last_window is not None:
            s.last_window.refresh(s.estimate)
            self.emit_tables(s, streams, s.last_window, np.inf, phase, refresh=False)

    def emit_tables(self, s, streams, win: BlockWindow, t_lim: float, phase: int, refresh: bool = False,
                    force: bool = False) -> None:
        """Rows of the blocks' tables (``gnss_residuals``, ...) once their time has passed the lag, or
        when they are about to leave the blocks' window (at the estimate before the current update);
        tables without a ``t_s`` column are not written online.

        Computing the tables costs about as much for one row as for the whole window (5 ms with 10 Hz
        keyframes, measured), so with 10 Hz keyframes the rows are written a batch at a time, on one
        update of the cycle of ten, and on any other only when rows would otherwise leave the window
        before the next one (with 1 s keyframes: at every update, as before).  ``force``: the rows up to
        ``t_lim`` now (they are leaving the window)."""
        kf = self.opt.keyframes
        # the window's start moves by at most this before the next window is built (unless an aiding
        # stream's previous epoch moves on: the caller then forces the rows left behind out)
        step = self.oo.window_every_s + kf.max_interval_s + kf.min_interval_s
        start = float(win.p.t_kf[0])
        if force:
            lim = min(t_lim, float(win.p.t_kf[-1]))
        elif np.isfinite(t_lim) and phase != 5 and self.tables_to >= start + step:
            return
        else:
            lim = min(max(t_lim, start + step + self.oo.output_batch_s), float(win.p.t_kf[-1]))
        if lim <= self.tables_to or not streams.any_epoch_in(self.tables_to, lim):
            return
        if refresh:
            win.refresh(s.estimate)
        win.widen(0)  # the tables cover the whole window
        if not win.weighted:
            # a window's blocks start with weight 1; the factors in the smoother carry the weights of the
            # last re-weighting: the tables show those (the weights at the current estimate), not 1
            for b in win.blocks:
                win.call(b.update_weights)
            win.weighted = True
        for stem, tab in win.tables().items():
            if "t_s" not in tab:
                continue
            prev = self.table_emitted.get(stem, -np.inf)
            rows = tab[(tab["t_s"] > max(prev, self.tables_to)) & (tab["t_s"] <= lim)]
            if len(rows):
                self.sink.table_rows(stem, rows)
                self.table_emitted[stem] = float(rows["t_s"].iloc[-1])
        self.tables_to = lim

    def flush_pending(self, s, values, t_avail: float) -> None:
        """Write pending lag outputs from ``values`` (no covariance: the smoother is being replaced)."""
        while self.pending:
            k = self.pending.popleft()
            if values.exists(X(k.g)):
                self.sink.keyframe(keyframe_record(values, X(k.g), V(k.g), B(s.node_of(k.t)), k.t, t_avail, _none), "lag")

    def forget_nodes(self, s) -> None:
        """Bias nodes written and marginalised: no longer needed."""
        for j in [j for j in s.node_t if j in self.emitted_bias and not s.estimate.exists(B(j))]:
            del s.node_t[j]
            self.emitted_bias.discard(j)

    def update_row(self, row: dict) -> None:
        """One row of ``latency.csv``."""
        self.sink.update(row)
        self.latency.add(row["latency_ms"])
        self.work.add(row["compute_ms"])
