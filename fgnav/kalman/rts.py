"""Rauch-Tung-Striebel smoother over the forward filter's keyframe history.

With ``x_f(i)``, ``P_f(i)`` the filtered state and covariance at keyframe ``i``, ``x_p(i+1)``,
``P_p(i+1)`` the prediction at ``i + 1`` and ``Phi(i+1)`` the error transition between them::

    C(i)   = P_f(i) Phi(i+1)^T P_p(i+1)^-1
    ds(i)  = C(i) (x_s(i+1) [-] x_p(i+1))            error of the smoothed state about x_f(i)
    x_s(i) = x_f(i) [+] ds(i)
    P_s(i) = P_f(i) + C(i) (P_s(i+1) - P_p(i+1)) C(i)^T

``[+]`` / ``[-]`` are the error-state injection and difference of :mod:`fgnav.kalman.state`
(attitude on the manifold).  Only keyframe quantities are needed: the IMU-rate covariance steps
between keyframes are folded into ``Phi``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from ..solution import Solution
from .ekf import ErrorStateEkf, FilterRun, filter_stats
from .history import StateArrays
from .output import add_calibration, residual_table, to_solution
from .updates import GnssMeasurements


@dataclass
class SmootherRun:
    """Smoothed states ``x`` and covariances ``P`` at the keyframes."""

    forward: FilterRun
    x: StateArrays
    P: np.ndarray
    timings_s: dict = field(default_factory=dict)

    def solution(self) -> Solution:
        """Smoothed Solution (``method="rts"``) with post-fit GNSS residuals in measurement sigmas."""
        fw = self.forward
        wp = np.nanmin(fw.weight[:, :3], axis=1)
        wv = np.nanmin(np.where(np.isfinite(fw.nu[:, 3:]), fw.weight[:, 3:], np.nan), axis=1)
        p = fw.problem
        meas = GnssMeasurements(fw.gnss, p.frame, p.imu, fw.layout)
        res = residual_table(fw.gnss, meas, self.x, wp, wv if fw.gnss.use_velocity else None)
        sol = to_solution(p, fw.gnss, fw.layout, self.x, self.P, "rts", res)
        add_calibration(sol, p, fw.layout, fw.calibration, self.x, self.P)
        sol.alignment = dict(fw.alignment)
        st = filter_stats(fw)
        st["timings_s"].update(self.timings_s)
        sol.stats.update(st)
        return sol


def rts_smooth(fw: FilterRun) -> SmootherRun:
    """Backward RTS pass over a forward run made with ``for_smoother=True``."""
    h = fw.history
    if not h.for_smoother:
        raise ValueError("the forward filter did not keep the smoother's data (run it with for_smoother=True)")
    t0 = time.perf_counter()
    L = fw.layout
    K = len(h.x_filt)
    xs = StateArrays(K, L.n_cal)
    Ps = np.empty_like(h.P_filt)
    xs[K - 1] = h.x_filt[K - 1]
    Ps[K - 1] = h.P_filt[K - 1]
    x_next = h.x_filt[K - 1]
    for i in range(K - 2, -1, -1):
        Pf = h.P_filt[i]
        Pp = h.P_pred[i + 1]
        Phi = h.Phi[i + 1]
        # C = Pf Phi^T Pp^-1  <=>  Pp C^T = Phi Pf
        try:
            C = scipy.linalg.cho_solve(scipy.linalg.cho_factor(Pp, check_finite=False), Phi @ Pf, check_finite=False).T
        except np.linalg.LinAlgError:
            C = np.linalg.lstsq(Pp, Phi @ Pf, rcond=None)[0].T
        d = x_next.minus(h.x_pred[i + 1], L)
        xf = h.x_filt[i]
        x_i = xf.inject(C @ d, L)
        P_i = Pf + C @ (Ps[i + 1] - Pp) @ C.T
        Ps[i] = 0.5 * (P_i + P_i.T)
        xs[i] = x_i
        x_next = x_i
    return SmootherRun(fw, xs, Ps, {"smoother_s": time.perf_counter() - t0})


def run_rts(problem, options=None) -> Solution:
    """Filter and RTS-smooth ``problem``; return the smoothed Solution (``method="rts"``)."""
    return rts_smooth(ErrorStateEkf(problem, options).run(for_smoother=True)).solution()
