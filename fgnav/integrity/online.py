"""Integrity of the online mode: a status with every update, and for the whole run.

The online navigator publishes each block's residual table rows as their keyframes leave the lag
(``table_rows``).  :class:`IntegrityMonitor` sits between the navigator and its output sink: it keeps the
last ``window`` scaled residuals of each sensor, grades them with the batch checks
(:func:`fgnav.integrity.checks.group_checks`) at every update, writes the status into the update's row
(``latency.csv``, column ``integrity``), logs each change of status with its reasons, and for the whole
run keeps constant-memory histograms of the same quantities, so that the run's status in
``summary.json`` does not grow with the recording.

What it does not do online: reject GNSS epochs before they are used (a causal estimator cannot see the
future epochs that make one an outlier; the robust kernel handles them) and inflate published sigmas
(they are already written when the residuals of their keyframe are known): the status says when they
cannot be trusted.
"""
from __future__ import annotations

import logging

import numpy as np

from ..residuals import collect_residuals
from .checks import RANK, IntegrityReport, group_checks, noise_scale, scaled_residuals

log = logging.getLogger("fgnav")

#: log-spaced bins of the whole-run histograms of scaled residuals: 1e-4 .. 1e4, 2.3 % wide
_EDGES = np.logspace(-4, 4, 801)


class _Group:
    """One sensor's recent scaled residuals (a ring buffer) and its whole-run histogram."""

    def __init__(self, window: int):
        self.r = np.empty(window)
        self.w = np.empty(window)
        self.n = 0
        self.hist = np.zeros(len(_EDGES) + 1, np.int64)
        self.down = 0

    def add(self, scaled: np.ndarray, weight: np.ndarray) -> None:
        W = len(self.r)
        skip = max(len(scaled) - W, 0)  # only the newest W fit
        idx = (self.n + skip + np.arange(len(scaled) - skip)) % W
        self.r[idx] = scaled[skip:]
        self.w[idx] = weight[skip:]
        self.n += len(scaled)
        self.hist += np.bincount(np.searchsorted(_EDGES, scaled), minlength=len(self.hist))
        self.down += int(np.sum(weight < 0.5))

    def recent(self):
        m = min(self.n, len(self.r))
        return self.r[:m], self.w[:m]

    def whole_median(self) -> float:
        c = np.cumsum(self.hist)
        half = 0.5 * c[-1]
        k = int(np.searchsorted(c, half))  # bin k holds the median: [EDGES[k-1], EDGES[k])
        lo = np.log(_EDGES[max(k - 1, 0)])
        hi = np.log(_EDGES[min(k, len(_EDGES) - 1)])
        below = c[k - 1] if k > 0 else 0
        frac = (half - below) / max(self.hist[k], 1)  # log-linear within the bin
        return float(np.exp(lo + frac * (hi - lo)))


class IntegrityMonitor:
    """A sink that grades the residuals passing through it and forwards everything to ``sink``."""

    def __init__(self, sink, opt, window: int = 300):
        self.sink = sink
        self.opt = opt
        self.window = window
        self.groups: dict[str, _Group] = {}
        self.status = "ok"
        self.reasons: list[str] = []
        self.timeline: list[dict] = []
        self._dirty = False

    # -------------------------------------------------------------- the sink interface, forwarded
    def keyframe(self, rec, kind: str) -> None:
        self.sink.keyframe(rec, kind)

    def bias(self, rec) -> None:
        self.sink.bias(rec)

    def idle(self) -> None:
        self.sink.idle()

    def propagated_state(self, row: dict) -> None:
        self.sink.propagated_state(row)

    def close(self, summary, ok: bool = True) -> None:
        self.sink.close(summary, ok)

    def table_rows(self, stem: str, df) -> None:
        self.sink.table_rows(stem, df)
        if not stem.endswith("_residuals"):
            return
        res = collect_residuals({stem: df})
        if res is None:
            return
        for sensor, (scaled, w) in scaled_residuals(res).items():
            self.groups.setdefault(sensor, _Group(self.window)).add(scaled, w)
        self._dirty = True

    def update(self, row: dict) -> None:
        if self._dirty:
            self._grade(float(row.get("t_s", np.nan)))
            self._dirty = False
        row["integrity"] = self.status
        self.sink.update(row)

    # -------------------------------------------------------------- grading
    def _grade(self, t_s: float) -> None:
        io = self.opt
        status, reasons = "ok", []
        for sensor, g in sorted(self.groups.items()):
            r, w = g.recent()
            if len(r) < io.min_measurements:
                continue
            for c in group_checks(sensor, noise_scale(r, w), float(np.mean(w < 0.5)), len(r), io):
                if c.status != "ok":
                    reasons.append(c.message)
                    if RANK[c.status] > RANK[status]:
                        status = c.status
        if status != self.status:
            self.timeline.append({"t_s": t_s, "status": status, "reasons": reasons})
            (log.warning if RANK[status] > 0 else log.info)(
                "t = %.1f s: online integrity %s%s", t_s, status, (": " + "; ".join(reasons)) if reasons else "")
        self.status, self.reasons = status, reasons

    def report(self) -> dict:
        """The whole run's ``integrity`` block, from the constant-memory histograms (for ``summary.json``)."""
        io = self.opt
        rep = IntegrityReport()
        for sensor, g in sorted(self.groups.items()):
            if g.n < io.min_measurements:
                continue
            checks = group_checks(sensor, g.whole_median(), g.down / g.n, g.n, io)
            rep.noise_scale[sensor] = checks[0].value
            for c in checks:
                rep.add(c)
        bad = [e for e in self.timeline if e["status"] != "ok"]
        if bad:
            worst = max((e["status"] for e in bad), key=RANK.get)
            rep.notes.append(f"the status was {worst} at times during the run ({len(bad)} changes, the first at "
                             f"t = {bad[0]['t_s']:.1f} s; summary.json integrity.timeline)")
        d = rep.as_dict()
        d["timeline"] = self.timeline
        return d
