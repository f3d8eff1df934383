"""Robust weights online: post-fit IRLS over the recent linearised factors, as the batch outer loop does.

The blocks recompute their robust weights at the current estimate and rebuild their linearised
factors over the last ``online.relinearize_horizon_s``; a factor whose rebuilt version differs
materially from the one in the smoother (:func:`linearization_moved`) is replaced.  Done at once when
a new factor ends up far from the new estimate (an outlier, a jump after an outage), and every
``online.irls_every`` updates, planned on one update and applied on the next.
"""
from __future__ import annotations

import gtsam
import numpy as np

from ..graph.streaming import BlockWindow


def linearization_moved(A0: np.ndarray, b0: np.ndarray, A1: np.ndarray, b1: np.ndarray, tol: float) -> bool:
    """Whether a rebuilt linearised factor ``(A1, b1)`` (whitened, at the current estimate) differs
    materially from the one in the smoother, ``(A0, b0)`` (the same factor carried to the current
    estimate: its Jacobian, and its residual moved along it).

    Both are measured in the factor's own whitened units, row by row:

    - the residual: ``|b1 - b0| > tol`` sigmas (the old linearisation mispredicts the residual at the
      current estimate by that much);
    - the Jacobian: ``|A1 - A0| > tol * max(1, |A0|)`` for a row's 2-norm, i.e. the change of the
      residual the row predicts for a step that moves it by one sigma (``|A0 dx| = 1``) is more than
      ``tol`` sigmas.  A robust weight that changed by ``w1 / w0`` moves the row by
      ``|sqrt(w1 / w0) - 1|``.  Relative, this does not scale with the Jacobian's own size: the
      constraint's rows on the attitude are ``speed / sigma`` per radian, and an absolute threshold
      replaced all of them after any attitude change of ``tol * sigma / speed`` (5e-5 rad at 20 m/s).
      Rows weaker than one sigma per unit step keep the absolute threshold.
    """
    if A0.shape != A1.shape or b0.shape != b1.shape:
        return True
    if np.max(np.abs(b1 - b0), initial=0.0) > tol:
        return True
    scale = np.maximum(np.linalg.norm(A0, axis=1), 1.0)
    return bool(np.any(np.linalg.norm(A1 - A0, axis=1) > tol * scale))


class Reweighter:
    """Plans and applies the factor replacements of a re-weighting pass.

    Parameters
    ----------
    online : fgnav.options.OnlineOptions
        ``irls_every``, ``irls_iterations``, ``irls_trigger_sigma``, ``relinearize_tol_sigma``,
        ``relinearize_horizon_s``.
    stats : OnlineStats
        ``irls_replacements`` is counted there.
    """

    def __init__(self, online, stats):
        self.oo = online
        self.stats = stats
        self.pending = None  #: a periodic re-weighting planned, its replacements not yet made

    def periodic_due(self) -> bool:
        """Whether this update (the next to be counted) is one of the periodic re-weightings."""
        return (self.stats.updates + 1) % self.oo.irls_every == 0

    def triggered(self, factors, sigs, estimate) -> bool:
        """Re-weighting is due at once when a new linearised factor ends up more than
        ``irls_trigger_sigma`` from the new estimate."""
        for f, sig in zip(factors, sigs, strict=True):
            if sig is not None and np.sqrt(2.0 * f.error(estimate)) > self.oo.irls_trigger_sigma:
                return True
        return False

    def now(self, s, win: BlockWindow, t_new: float) -> int:
        """Up to ``irls_iterations`` passes of :meth:`plan` and :meth:`apply`, now; the number replaced."""
        self.pending = None  # a deferred plan would remove factors this replaces
        replaced = 0
        for _ in range(self.oo.irls_iterations):
            plan = self.plan(s, win, t_new)
            if not plan[1]:
                break
            replaced += self.apply(s, plan)
        return replaced

    def plan(self, s, win: BlockWindow, t_new: float) -> tuple[list, list, list]:
        """One re-weighting pass on smoother state ``s``: ``(smoother indices to remove, factors to
        add, their signatures)``."""
        tol = self.oo.relinearize_tol_sigma
        i_h = int(np.searchsorted(win.p.t_kf, t_new - self.oo.relinearize_horizon_s, side="left"))
        win.refresh(s.estimate)
        win.widen(0)  # every block re-weights over the whole window
        for b in win.blocks:
            win.call(b.update_weights)
        win.weighted = True
        remove, add, sigs = [], [], []
        for _, sig, f in win.linearized(i_h):
            rec = s.lin_records.get(sig)
            if rec is None:
                continue
            idx, old = rec
            A0, b0 = gtsam.JacobianFactor(old.linearize(s.estimate)).jacobian()
            A1, b1 = gtsam.JacobianFactor(f.linearize(win.local)).jacobian()
            if linearization_moved(A0, b0, A1, b1, tol):
                remove.append(idx)
                add.append(win.to_global(f, win.local))
                sigs.append(sig)
        return remove, add, sigs

    def apply(self, s, plan) -> int:
        """Replace the factors of a :meth:`plan` in the smoother of state ``s``; the number replaced."""
        remove, add, sigs = plan
        if not add:
            return 0
        res = s.smoother.update(add, gtsam.Values(), remove=remove)
        for idx, sig, f in zip(res.new_indices, sigs, add, strict=True):
            s.lin_records[sig] = (idx, f)
        s.estimate = s.smoother.estimate()
        self.stats.irls_replacements += len(add)
        return len(add)
