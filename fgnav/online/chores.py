"""What an online update does after its estimate is published (so that the latency to the estimate
does not include it)."""
from __future__ import annotations

import time

import gtsam


def deferred_work(s, reweighter, publisher, streams, t_new: float, phase: int, lag_s: float) -> dict:
    """The periodic re-weighting, the blocks' table rows (with this update's weights, before any of the
    window is marginalised), the marginalisation (after both: they need the window's oldest states), as
    planned in ``s.chores`` by the update; returns their timings [ms] for ``latency.csv``."""
    chores, s.chores = s.chores, None
    if chores is None:
        return {}
    win, marg, periodic = chores
    tic = time.perf_counter()
    # the periodic re-weighting is planned on one update and its replacements (a re-elimination
    # reaching back over the horizon, ~10 ms) made on the next: the two halves on different updates
    rw = reweighter
    irls = rw.apply(s, rw.pending) if rw.pending is not None else 0
    rw.pending = rw.plan(s, win, t_new) if periodic else None
    t_irls = time.perf_counter()
    if win is not None:
        publisher.emit_tables(s, streams, win, t_new - lag_s, phase, refresh=True)
    t_tables = time.perf_counter()
    if marg:
        if s.last_window is not None:
            # its table rows may still be written (its start jumped, or the end of the stream):
            # its local values keep the states about to leave the smoother
            s.last_window.widen(0)
        s.smoother.update([], gtsam.Values(), marginalize=marg)
        s.forget(marg)
        s.estimate = s.smoother.estimate()
    out = {"irls_periodic_ms": 1e3 * (t_irls - tic), "tables_ms": 1e3 * (t_tables - t_irls),
           "marginalize_ms": 1e3 * (time.perf_counter() - t_tables)}
    if irls:
        out["irls_replaced_periodic"] = irls
    return out
