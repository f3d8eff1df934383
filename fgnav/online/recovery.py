"""What the online mode does when an update fails: the recovery policy.

Only GTSAM's indeterminate-system and marginalisation failures are recovered from
(:func:`fgnav.solvers.gtsam_errors.is_recoverable`); anything else is a bug and propagates.  The
policy owns the fail streak and the blocks' quarantine and acts through a narrow interface
(:class:`RecoveryActions`): re-anchor, retry the keyframe without one block, restart.

- first failure of a keyframe: re-anchor on the last good marginals;
- second: find the block whose factors make it fail (the update without each contributing block in
  turn); that block is left out for ``online.quarantine_s`` (for good the second time); if none is to
  blame, the keyframe's aiding factors are skipped;
- third: restart (a new start-up).

An IMU gap is bridged at constant velocity when short, else the navigator restarts after it; a clock
jumping back restarts on the new time base.
"""
from __future__ import annotations

import logging
from typing import Protocol

import gtsam
import numpy as np

from ..solvers.gtsam_errors import failing_key, is_indeterminant

log = logging.getLogger("fgnav")

_KINDS = {"x": "pose", "v": "velocity", "b": "IMU bias", "m": "IMU turn-on bias"}


class RecoveryActions(Protocol):
    """What the recovery policy may ask of the navigator."""

    def reanchor(self, skip_aiding_to: float | None = None) -> None:
        """A new smoother from the anchor (aiding factors up to ``skip_aiding_to`` skipped)."""

    def retry_without(self, block: str, t_new: float) -> bool:
        """Re-anchor and add the keyframe at ``t_new`` again without ``block``'s factors; True if it went in."""

    def restart(self, t_s: float) -> None:
        """Drop the smoother and start up again from the data after ``t_s``."""

    def bridge(self, t_before: float, t_after: float) -> None:
        """Carry the state across an IMU gap at constant velocity, its uncertainty grown."""


def diagnose(exc, t_new: float, key_time: dict, missing_around) -> str:
    """What failed: the variable, its time and the aiding streams missing around it
    (``missing_around(t, half_width_s)`` -> stream names)."""
    key = failing_key(exc, symbols_only=True)
    t = t_new
    what = "the system"
    if key is not None:
        s = gtsam.Symbol(key)
        c, i = chr(s.chr()).lower(), int(s.index())
        tk = key_time.get(gtsam.symbol(c, i))
        t = t_new if tk is None else tk
        what = f"the {_KINDS.get(c, 'variable')} {c}{i} at t = {t:.3f} s"
    missing = missing_around(t, 10.0)
    why = (f"no {' and no '.join(missing)} within 10 s" if missing
           else "its information is numerically zero or negative (check sigmas and units)")
    kind = "indeterminate linear system" if is_indeterminant(exc) else type(exc).__name__
    return f"online update at t = {t_new:.3f} s failed ({kind}): {what} is not determined; {why}"


class RecoveryPolicy:
    """The fail streak, the quarantine of blocks, and the log of recoveries.

    Parameters
    ----------
    quarantine_s : float
        How long a block to blame is left out the first time [s].
    recoveries : list
        Where every recovery is recorded (``OnlineStats.recoveries``: ``summary.json``).
    """

    def __init__(self, quarantine_s: float, recoveries: list, max_bridge_s: float = 5.0):
        self.quarantine_s = quarantine_s
        self.max_bridge_s = max_bridge_s
        self.recoveries = recoveries
        self.streak = 0
        self.quarantine: dict[str, float] = {}  #: block -> left out until [s]
        self.offences: set = set()
        self.disabled: set = set()
        self._exclude: set = set()  # blocks left out of the current attempt

    def log(self, t_s: float, text: str, action: str) -> None:
        log.warning("%s; %s", text, action)
        self.recoveries.append({"t_s": t_s, "message": text, "action": action})

    def excluded(self, name: str, t_s: float) -> bool:
        """Whether block ``name``'s factors at ``t_s`` are left out."""
        return name in self.disabled or name in self._exclude or self.quarantine.get(name, -np.inf) > t_s

    def succeeded(self) -> None:
        self.streak = 0

    def failed(self, text: str, t_new: float, contributors: list, act: RecoveryActions) -> None:
        """An update at ``t_new`` failed (``text``: the diagnosis); ``contributors``: the blocks that
        added factors to it."""
        self.streak += 1
        if self.streak == 1:
            self.log(t_new, text, "re-anchored on the last good marginals")
            act.reanchor()
        elif self.streak == 2:
            culprit = self._find_culprit(t_new, contributors, act)
            if culprit is not None:
                if culprit in self.offences:
                    self.disabled.add(culprit)
                    what = f"block {culprit} is to blame and is left out of the online mode from now on (second time)"
                else:
                    self.offences.add(culprit)
                    self.quarantine[culprit] = t_new + self.quarantine_s
                    what = f"block {culprit} is to blame and is left out for {self.quarantine_s:g} s"
                self.log(t_new, text, "re-anchored; " + what)
            else:
                self.log(t_new, text, "re-anchored; the aiding factors due at this keyframe are skipped")
                act.reanchor(skip_aiding_to=t_new)
        else:
            self.log(t_new, text, "restarted (new start-up)")
            act.restart(t_new)

    def _find_culprit(self, t_new: float, contributors: list, act: RecoveryActions) -> str | None:
        """The block without whose factors the keyframe at ``t_new`` goes in (the update is then kept)."""
        for name in contributors:
            self._exclude = {name}
            try:
                ok = act.retry_without(name, t_new)
            finally:
                self._exclude = set()
            if ok:
                self.streak = 0
                return name
        return None

    def imu_gap(self, t_before: float, t_after: float, act: RecoveryActions) -> None:
        """The IMU is missing between ``t_before`` and ``t_after``: bridged when short
        (``online.max_bridge_s``), else a restart after it."""
        tau = t_after - t_before
        text = (f"IMU data missing for {tau:.3f} s after t = {t_before:.3f} s: the motion across the gap is unknown "
                "(no IMU samples)")
        if tau <= self.max_bridge_s:
            log.warning("%s; the state is carried across at constant velocity with its uncertainty grown", text)
            self.recoveries.append({"t_s": t_after, "message": text, "action": "bridged (re-anchored)"})
            act.bridge(t_before, t_after)
        else:
            log.warning("%s; longer than online.max_bridge_s = %g s: starting again after it", text, self.max_bridge_s)
            self.recoveries.append({"t_s": t_after, "message": text, "action": "restarted (new start-up)"})
            act.restart(t_after - 1e-9)

    def clock_reset(self, t_new: float, t_prev: float) -> None:
        """The IMU clock jumped back (the caller restarts on the new time base)."""
        log.warning("IMU time jumped back from %.3f s to %.3f s (a clock reset): starting again on the new time base",
                    t_prev, t_new)
        self.recoveries.append({"t_s": t_new, "message": f"IMU time jumped back from {t_prev:.3f} s to {t_new:.3f} s",
                                "action": "restarted (new start-up)"})

    def summary(self) -> dict:
        return {"blocks_quarantined": dict(self.quarantine), "blocks_disabled": sorted(self.disabled)}
