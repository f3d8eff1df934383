"""Re-admission of GNSS after an outage: when two returning fixes agree with each other and not with the
filter, the filter's covariance is too small, not the fixes wrong.

S2's gate (:func:`fgnav.kalman.updates.s2_inflation`) treats an innovation beyond ``gate_nis`` as the
measurement's fault and inflates its variance.  After an outage that is right for an outlier but wrong
when the filter itself has drifted further than its predicted covariance says (the covariance of a long
outage is a linearised figure): the inflated fix pulls the state by only ``gate_nis P / nu`` per epoch
and the filter holds its own drift for seconds.  One fix cannot tell the two apart; the next one can:

- an outlier at the returning epoch ``m`` is a one-epoch fault: the next fix agrees with the filter
  (its innovation passes the gate);
- a drift is the filter's fault: the next fix fails the gate too, and it *agrees with fix m*.  The
  innovation of ``m + 1`` equals what was left of fix ``m`` after its update, ``e_m = nu_m - H dx_m``,
  up to the two fixes' noise and the filter's prediction error over the interval.

So at ``m + 1``, when its position rows fail the gate and ``d = nu_(m+1) - e_m`` passes it per row,
with the variance ``R_m + R_(m+1) + alpha_m (H P_pred(m+1) H' - H P_post(m) H')`` (the two fixes' noise
and the growth of the position variance over the interval, scaled by the factor ``alpha_m`` by which the
filter was too confident at ``m``), the fix is re-admitted: the predicted covariance is scaled by the
smallest ``alpha >= 1`` that brings every position row's normalised innovation squared to the gate
(covariance matching: the covariance is wrong by the factor the innovations show), then updated as
usual.  When ``d`` fails (one of the two fixes is an outlier) the test moves on to the next pair while
the fixes stay gated: an outlier *taken* at the return (after a long outage the predicted sigma can
exceed the outlier) makes the next good fixes fail the gate and disagree with it, but agree with each
other one epoch later.  The only threshold is the filter's own ``gate_nis``; "returning" is an epoch
after a gap of more than 1.5 nominal GNSS intervals (at least one epoch missing).  Two outliers in a
row agree only if they are the same offset, which the GNSS alone cannot tell from a drift.

Evidence (tests/test_kalman_readmission.py, docs/kalman.md "Re-admission after outages"): with a filter
told IMU noise three times smaller than the data's and 2 cm GNSS (300 s, seed 3), S2 alone holds 20, 8.4,
2.7 m of horizontal error for three epochs after a 60 s outage (and 3.7 m after a 6 s gap); with
re-admission (at the second fix after each of the two short gaps before it) the return after the
outage is at 0.015 m from its first fix.
"""
from __future__ import annotations

import numpy as np

from .updates import Measurement

#: an epoch is "returning" after a gap longer than this many nominal GNSS intervals (one missing epoch)
RETURN_GAP_INTERVALS = 1.5


class GnssReadmission:
    """The two-epoch test above, fed by :class:`~fgnav.kalman.ekf.ErrorStateEkf` at every GNSS epoch:
    :meth:`prior` before the update, :meth:`record` after it.

    Parameters
    ----------
    t_s : (M,) GNSS epoch times [s]
    gate_nis : float
        The filter's scalar gate (``KalmanOptions.gate_nis``).
    """

    def __init__(self, t_s: np.ndarray, gate_nis: float):
        t = np.asarray(t_s, float)
        dt = np.diff(t)
        self.returning = np.zeros(len(t), bool)
        if len(dt):
            self.returning[1:] = dt > RETURN_GAP_INTERVALS * float(np.median(dt))
        self.gate = float(gate_nis)
        self._at = None  # (m, nu, var, alpha) of the returning epoch being updated
        self._pending = None  # (m, e_m, R_m, HPH'_post(m), alpha_m) of a gated returning epoch
        self.readmitted: list[int] = []  #: epochs at which a fix was re-admitted

    def _rows(self, meas: Measurement, P: np.ndarray):
        """Position rows: innovation, measurement variance and ``diag(H P H')``."""
        rows = np.flatnonzero(meas.kind == 0)
        H = meas.H[rows]
        return rows, -meas.r[rows], meas.var[rows], np.einsum("ij,jk,ik->i", H, P, H)

    def _alpha(self, nu, var, hph) -> float:
        """The smallest factor on ``P`` that brings every row's ``nu^2 / (alpha HPH' + R)`` to the gate."""
        return float(max(1.0, np.max((nu**2 / self.gate - var) / hph)))

    def prior(self, m: int, meas: Measurement, P: np.ndarray) -> np.ndarray:
        """The predicted covariance to update epoch ``m`` with: ``P`` scaled when ``m`` re-admits GNSS."""
        _, nu, var, hph = self._rows(meas, P)
        pend, self._pending, self._at = self._pending, None, None
        alpha_here = self._alpha(nu, var, hph)
        if self.returning[m]:
            self._at = (m, alpha_here)  # a return starts a chain; it is tested by the next fix
            return P
        if pend is None or pend[0] != m - 1:
            return P
        self._at = (m, alpha_here)  # in a chain: this fix is compared with the previous one
        if not np.any(nu**2 / (hph + var) > self.gate):
            return P  # the fix agrees with the filter: nothing to re-admit
        _, e_prev, var_prev, hph_prev, alpha_prev = pend
        var_d = var_prev + var + alpha_prev * np.maximum(hph - hph_prev, 0.0)
        if np.any((nu - e_prev) ** 2 / var_d > self.gate):
            return P  # the two fixes disagree: an outlier at one of them, S2's gate is right for now
        self.readmitted.append(m)
        return alpha_here * P

    def record(self, m: int, meas: Measurement, dx: np.ndarray, P_post: np.ndarray, weight: np.ndarray) -> None:
        """After the update of epoch ``m`` (``weight``: its gating weights per row).  The chain started
        by a return goes on to the next fix while its fixes are gated (the return itself always: its
        fix could not be tested against the filter's own large covariance); each link keeps what its
        update left of the fix for the next test."""
        at, self._at = self._at, None
        if at is None or at[0] != m:
            return
        rows, nu, var, hph_post = self._rows(meas, P_post)
        if not self.returning[m] and np.all(weight[rows] >= 1.0):
            return  # the filter and the fixes agree again: the chain ends
        e = nu - meas.H[rows] @ dx  # what the update left of the fix (to first order)
        self._pending = (m, e, var, hph_post, at[1])
