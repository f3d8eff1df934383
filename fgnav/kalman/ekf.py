"""Error-state (closed-loop) extended Kalman filter over a :class:`~fgnav.graph.problem.Problem`.

The Problem supplies everything the graph uses, so a comparison is like for like: the keyframes
(every GNSS epoch kept after ``withhold_outages``, plus fill), the prepared GNSS epochs, the shared
measurement models, the IMU noise and bias process, the GNSS-bias model, the alignment and the
priors.  Between keyframes the nominal state is integrated at the IMU rate
(:class:`~fgnav.kalman.propagate.Mechanisation`) and the covariance in short steps
(:class:`~fgnav.kalman.propagate.ErrorDynamics`); at a keyframe with a GNSS epoch the position and
velocity rows are processed in one update (:mod:`fgnav.kalman.updates`), the correction injected into
the nominal state and the error reset; then, each in its own update linearised at the corrected
state, the stationary constraints and the other aiding sensors of :mod:`fgnav.kalman.aiding`
(odometer speed, non-holonomic constraint, baseline, ranges, depth), whose calibration states are
part of the error state.  The output is a :class:`~fgnav.solution.Solution` at the graph's keyframe
times, with the calibration report of :mod:`fgnav.calibration`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..registry import SENSORS
from ..solution import Solution
from .aiding import CalibrationStates, apply_node_process, build_updates
from .history import KeyframeHistory
from .initial import initial_state
from .options import KalmanOptions
from .output import add_calibration, residual_table, to_solution
from .problem_view import GnssView, check_supported, gnss_view, zupt_view
from .propagate import (
    EarthModel,
    ErrorDynamics,
    ImuSegments,
    Mechanisation,
    propagate_biases,
)
from .readmission import GnssReadmission
from .state import StateLayout, reset_jacobian
from .updates import GnssMeasurements, StationaryMeasurements, kalman_update


@dataclass
class FilterRun:
    """Result of the forward pass.

    Attributes
    ----------
    problem : Problem
    gnss : GnssView
    layout : StateLayout
    history : KeyframeHistory
    nu : (M, 6) innovations of each GNSS epoch normalised by their predicted sigma (position ENU,
        velocity ENU; NaN where not measured)
    weight : (M, 6) gating weights ``R / R_inflated`` (1 where not gated)
    gating : str
    calibration : CalibrationStates
        Where the aiding sensors' calibration states sit in the error state.
    aiding : dict
        Per aiding sensor: updates, rows, gating, gated rows.
    timings_s : dict
    """

    problem: object
    gnss: GnssView
    layout: StateLayout
    history: KeyframeHistory
    nu: np.ndarray
    weight: np.ndarray
    gating: str
    alignment: dict = field(default_factory=dict)
    timings_s: dict = field(default_factory=dict)
    calibration: CalibrationStates | None = None
    aiding: dict = field(default_factory=dict)
    readmitted_t_s: list = field(default_factory=list)  #: GNSS epochs re-admitted after an outage (fgnav.kalman.readmission)

    def solution(self) -> Solution:
        """Filtered states and covariances at the keyframes (``method="ekf"``)."""
        p, g = self.problem, self.gnss
        data = {"t_s": g.gd.t_s}
        for i, c in enumerate("enu"):
            data[f"pos_{c}_sigma"] = self.nu[:, i]
        data["pos_weight"] = np.nanmin(self.weight[:, :3], axis=1)
        if g.use_velocity:
            for i, c in enumerate("enu"):
                data[f"vel_{c}_sigma"] = self.nu[:, 3 + i]
            data["vel_weight"] = np.nanmin(np.where(np.isfinite(self.nu[:, 3:]), self.weight[:, 3:], np.nan), axis=1)
        sol = to_solution(p, g, self.layout, self.history.x_filt, self.history.P_filt, "ekf", pd.DataFrame(data))
        add_calibration(sol, p, self.layout, self.calibration, self.history.x_filt, self.history.P_filt)
        sol.alignment = dict(self.alignment)
        sol.stats.update(filter_stats(self))
        sol.diagnostics.append("gnss_residuals.csv of an EKF holds pre-update innovations normalised by their "
                               "predicted sigma sqrt(HPH' + R) and the gating weights R / R_inflated")
        return sol


def filter_stats(run: FilterRun) -> dict:
    p = run.problem
    return {"keyframes": int(p.K), "states": int(run.layout.n), "gnss_epochs": len(run.gnss.gd.t_s),
            "gating": run.gating, "gated_rows": int(np.sum(run.weight < 1.0)),
            "gnss_readmitted_t_s": list(run.readmitted_t_s),
            "history_mb": run.history.nbytes / 2**20, "timings_s": dict(run.timings_s),
            "aiding": {k: dict(v) for k, v in run.aiding.items()}}


class ErrorStateEkf:
    """The forward filter.

    Parameters
    ----------
    problem : fgnav.graph.problem.Problem
    options : KalmanOptions, optional
    """

    def __init__(self, problem, options: KalmanOptions | None = None):
        self.p = problem
        self.opt = options or KalmanOptions()
        check_supported(problem)
        self.gnss = gnss = gnss_view(problem)
        base = StateLayout(bool(problem.use_M), gnss.bias is not None).n
        self.cal = CalibrationStates.of(problem, base)
        self.layout = StateLayout(bool(problem.use_M), gnss.bias is not None, self.cal.n)
        self.earth = EarthModel(problem.frame)
        self.segments = ImuSegments(problem.imu, problem.t_kf)
        self.mech = Mechanisation(self.segments, self.earth)
        noise = problem.rec.config.imu.noise
        self.gnss_tau = gnss.bias.corr_time_s if gnss.bias is not None else None
        self.dyn = ErrorDynamics(self.layout, problem.bias_proc, noise.accel_white_mps2_sqrt_hz,
                                 noise.gyro_white_radps_sqrt_hz, gnss.bias_sigma, self.gnss_tau, self.earth.omega_ie_w,
                                 self.opt.cov_step_s)
        self.meas = GnssMeasurements(gnss, problem.frame, problem.imu, self.layout)
        zb = zupt_view(problem)
        zb = zb.kalman_view() if zb is not None else None
        self.still = StationaryMeasurements(zb, self.layout, noise.gyro_white_radps_sqrt_hz, self.opt.heading_hold) if zb is not None else None
        self.gating = self.opt.gating_for(problem.opt.gnss.robust)
        self.aiding = build_updates(problem, self.layout, self.cal, self.opt, SENSORS)

    def run(self, for_smoother: bool = True, progress=None) -> FilterRun:
        """Filter the whole recording.

        Parameters
        ----------
        for_smoother : bool
            Keep the predicted covariances and transitions an RTS pass needs.
        progress : callable ``(i, K)``, optional
        """
        t0 = time.perf_counter()
        p, L = self.p, self.layout
        x, P, al = initial_state(p, L, self.opt.initial_gyro_bias, self.cal)
        t_init = time.perf_counter()
        K = p.K
        hist = KeyframeHistory(K, L.n, for_smoother, L.n_cal)
        gd = self.gnss.gd
        M = len(gd.t_s)
        epoch_at_kf = np.full(K, -1)
        epoch_at_kf[gd.kf] = np.arange(M)
        nu = np.full((M, 6), np.nan)
        weight = np.ones((M, 6))
        bias_proc = p.bias_proc
        t_kf = p.t_kf
        readmit = GnssReadmission(gd.t_s, self.opt.gate_nis) if self.gating == "s2" and self.opt.readmission else None
        for i in range(K):
            Phi = None
            if i > 0:
                kin = self.mech.interval(x, i - 1)
                P, Phi = self.dyn.propagate(P, kin, x.R_wb)
                x = propagate_biases(kin.end, bias_proc, float(t_kf[i] - t_kf[i - 1]), self.gnss_tau)
                step = self.cal.transition(i)
                if step is not None:  # a new odometer calibration node starts here (the graph's node process)
                    x, P, Phi = apply_node_process(step, x, P, Phi, self.cal.base)
            m = epoch_at_kf[i]
            meas = self.meas.linearise(x, int(m)) if m >= 0 else None
            if meas is not None and readmit is not None:  # stored scaled: the RTS sees it as process noise
                P = readmit.prior(int(m), meas, P)
            hist.store_predicted(i, x, P, Phi)
            if meas is not None:
                dx, P, info = kalman_update(P, meas, self.gating, self.opt.gate_nis)
                x = x.inject(dx, L)
                G = reset_jacobian(dx[L.TH], L)
                P = G @ P @ G.T
                if readmit is not None:
                    readmit.record(int(m), meas, dx, P, info.weight)
                col = info.kind * 3 + info.comp
                nu[m, col] = info.nu_normalised
                weight[m, col] = info.weight
            if self.still is not None:
                R_prev = hist.x_filt.R_wb[i - 1] if i > 0 else None
                sm = self.still.linearise(i, x, R_prev, float(t_kf[i] - t_kf[i - 1]) if i > 0 else 0.0)
                if sm is not None:
                    dx, P, _ = kalman_update(P, sm)
                    x = x.inject(dx, L)
                    G = reset_jacobian(dx[L.TH], L)
                    P = G @ P @ G.T
            for upd in self.aiding:
                am = upd.linearise(i, x)
                if am is None:
                    continue
                dx, P, info = kalman_update(P, am, upd.gating, self.opt.gate_nis)
                x = x.inject(dx, L)
                G = reset_jacobian(dx[L.TH], L)
                P = G @ P @ G.T
                upd.record(info)
            hist.store_filtered(i, x, P)
            if progress is not None and (i % 200 == 0 or i == K - 1):
                progress(i + 1, K)
        t1 = time.perf_counter()
        return FilterRun(p, self.gnss, L, hist, nu, weight, self.gating, al.as_dict() if al else {},
                         {"alignment_s": t_init - t0, "filter_s": t1 - t_init}, self.cal,
                         {u.name: u.stats() for u in self.aiding},
                         [float(gd.t_s[m]) for m in readmit.readmitted] if readmit is not None else [])


def run_ekf(problem, options: KalmanOptions | None = None) -> Solution:
    """Filter ``problem`` and return the filtered Solution (``method="ekf"``)."""
    return ErrorStateEkf(problem, options).run(for_smoother=False).solution()


__all__ = ["ErrorStateEkf", "FilterRun", "residual_table", "run_ekf"]
