"""The state of one fixed-lag smoother: its variables, their times, and what has been added to it.

A :class:`SmootherState` is what the start-up loads (:mod:`fgnav.online.startup`) and what a restart
drops whole; a re-anchor keeps its stream bookkeeping (``due``, ``node_t``, ``block_keys``) and
replaces the smoother and the variables it holds (:meth:`SmootherState.replace_smoother`).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import gtsam
import numpy as np
from gtsam.symbol_shorthand import V, X

from ..graph.streaming import BACKBONE_CHARS, BlockKeys, BlockWindow, bias_node
from ..solvers.fixed_lag import FixedLagSmoother
from .records import Kf


def marginalisation_cut(t_ref: float, online, reach_s: float, last_epochs: list, oldest_pending: float | None) -> float:
    """Keyframes before this time may be marginalised: ``t_ref`` less the lag or the blocks' window
    reach (the window cannot start before the oldest keyframe: at short lags the stop detector then
    lacked its context -- lag 0 with 10 Hz keyframes: the window was 3.6 s long, and two thirds of a
    stop's zero-velocity factors were never added), back to each aiding stream's last epoch within
    ``online.hold_s`` (chained variables link across gaps) and to the oldest keyframe still waiting
    for its lag output."""
    cut = t_ref - max(online.lag_s, reach_s)
    for t_last in last_epochs:
        if t_ref - t_last <= online.hold_s:
            cut = min(cut, t_last)
    if oldest_pending is not None:
        cut = min(cut, oldest_pending)
    return cut


@dataclass
class SmootherState:
    """One smoother and its bookkeeping (see the module documentation)."""

    t_origin: float = 0.0  #: start of the stream's grids (bias nodes, calibration nodes) [s]
    bias_interval_s: float = 10.0
    smoother: FixedLagSmoother | None = None
    estimate: gtsam.Values = field(default_factory=gtsam.Values)
    kfs: deque = field(default_factory=deque)  #: keyframes in the smoother (Kf), oldest first
    g_next: int = 0  #: global index of the next keyframe
    block_keys: BlockKeys = field(default_factory=BlockKeys)
    key_time: dict = field(default_factory=dict)  #: every variable in the smoother -> its time (None: untimed)
    #: timed block variable -> time of the newest factor on it (a calibration node spans many
    #: keyframes: it is marginalised with the last keyframe it touches, as a bias node is)
    last_use: dict = field(default_factory=dict)
    node_t: dict = field(default_factory=dict)  #: bias node -> its start time (first keyframe of the node)
    due: dict = field(default_factory=dict)  #: block -> time up to which its factors have been added
    due_backup: dict = field(default_factory=dict)  #: ``due`` before the current update
    lin_records: dict = field(default_factory=dict)  #: factor signature -> (smoother index, factor)
    startup_blocks: list = field(default_factory=list)  #: the start-up problem's blocks (accessors)
    last_window: BlockWindow | None = None
    window_t: float = -np.inf  #: keyframe time of the last block window
    full_due: bool = True  #: the next block window is looked at whole (BlockWindow.due)
    g_last: np.ndarray | None = None  #: gravity of the last keyframe interval
    contributors: list = field(default_factory=list)  #: blocks that added factors to the current update
    busy: bool = False  #: the current update added aiding factors
    chores: tuple | None = None  #: what the update does after its estimate is published

    def node_of(self, t_s: float) -> int:
        """IMU-bias node of an interval starting at ``t_s``."""
        return bias_node(t_s, self.t_origin, self.bias_interval_s)

    def replace_smoother(self, smoother: FixedLagSmoother) -> None:
        """A new, empty smoother (a re-anchor): the variables and factors of the old one are forgotten."""
        self.smoother = smoother
        self.full_due = True  # its first block window is looked at whole
        self.key_time = {}
        self.last_use = {}
        self.lin_records = {}

    def reanchor(self, smoother: FixedLagSmoother, anchor, priors, skip_aiding_to: float | None) -> None:
        """Start ``smoother`` (new, empty) from ``anchor`` (:class:`~fgnav.online.anchor.Anchor`) with
        its ``priors`` (:class:`~fgnav.online.anchor.AnchorPriors`); the blocks' factors up to the
        anchor keyframe (or ``skip_aiding_to``) count as added."""
        self.replace_smoother(smoother)
        for nk, t in priors.times.items():
            self.set_time(nk, t)
            if t is not None and chr(gtsam.Symbol(nk).chr()) not in BACKBONE_CHARS:
                self.use(nk, priors.kf.t)  # a block variable in use at the anchor keyframe
        smoother.update(priors.factors, priors.values)
        self.estimate = smoother.estimate()
        self.kfs = deque([priors.kf])
        self.node_t = {anchor.node: self.node_t.get(anchor.node, anchor.kf.t)}
        for name in self.due:
            self.due[name] = max(self.due[name], priors.kf.t, skip_aiding_to if skip_aiding_to is not None else -np.inf)

    def set_time(self, key: int, t: float | None) -> None:
        """Record a variable (in the smoother from this update on) and its time (None: untimed)."""
        self.key_time[key] = t
        if self.smoother is not None:
            self.smoother.set_time(key, t, bias_node=chr(gtsam.Symbol(key).chr()) == "b")

    def use(self, key: int, t: float) -> None:
        """A factor at time ``t`` touches block variable ``key``: it stays until that keyframe goes, and
        the ``isam2`` engine eliminates it after that keyframe (as a bias node after its last interval)."""
        t0 = self.key_time.get(key)
        if t0 is None or t <= self.last_use.get(key, t0):
            return
        self.last_use[key] = t
        if self.smoother is not None:
            self.smoother.set_time(key, t, bias_node=True)

    def current_node(self) -> int:
        """The bias node in use at the newest keyframe interval."""
        kfs = self.kfs
        t = kfs[-2].t if len(kfs) > 1 else kfs[-1].t
        j = self.node_of(t)
        if not self.estimate.exists(gtsam.symbol("b", j)):
            j = max(n for n in self.node_t if self.estimate.exists(gtsam.symbol("b", n)))
        return j

    def older_than(self, cut: float, min_count: int) -> list:
        """Variables to marginalise: keyframes before ``cut`` (at least ``min_count`` of them, else none;
        the newest two always kept), and the bias nodes and block variables older than the oldest
        keyframe kept (a bias node's time is the end of its last interval: it goes with the last
        keyframe it touches; so does a block variable, by its last use)."""
        kfs = list(self.kfs)
        n = 0
        while n < len(kfs) - 2 and kfs[n].t < cut:
            n += 1
        if n == 0 or n < min_count:
            return []
        t_keep = kfs[n].t
        out = [k for kf in kfs[:n] for k in (X(kf.g), V(kf.g))]
        for key, t in self.key_time.items():
            if t is not None and max(t, self.last_use.get(key, t)) < t_keep and chr(gtsam.Symbol(key).chr()) not in "xvm":
                out.append(key)
        return out

    def forget(self, keys: list) -> None:
        """Bookkeeping after marginalisation."""
        if not keys:
            return
        ks = {int(k) for k in keys}
        while self.kfs and X(self.kfs[0].g) in ks:
            self.kfs.popleft()
        for k in ks:
            t = self.key_time.pop(k, None)
            self.last_use.pop(k, None)
            c = chr(gtsam.Symbol(k).chr())
            if t is not None and c not in BACKBONE_CHARS:
                self.block_keys.forget(c, t)
        for s in [s for s in self.lin_records if any(int(k) in ks for k in s[1])]:
            del self.lin_records[s]
        self.block_keys.forget_before(self.kfs[0].t, alive=self.key_time.__contains__)

    def elimination_order(self) -> dict:
        """Key -> elimination time of a loaded tree: by time, a bias node after its last keyframe."""
        return {k: (None if t is None else t + (1e-6 if chr(gtsam.Symbol(k).chr()) == "b" else 0.0))
                for k, t in self.key_time.items()}

    def add_keyframe(self, t_s: float) -> Kf:
        """A new keyframe at the end of the chain."""
        kf = Kf(self.g_next, t_s)
        self.g_next += 1
        self.kfs.append(kf)
        return kf
