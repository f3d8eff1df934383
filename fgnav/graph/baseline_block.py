"""Dual-antenna GNSS baseline as a sensor block: direction factors or single-difference phases.

Angles (``attitude.baseline.use: angles``, the default): one GTSAM ``AttitudeFactorPose3`` per epoch
(a C++ factor, exact and non-linear).  Its 2-D error is ``B^T (R_wb b_b)`` with ``B`` the
``Unit3.basis()`` of the measured direction in ``w``; the azimuth/elevation covariance
``diag((cos(el) sigma_az)^2, sigma_el^2)`` (basis ``e_az, e_el``) is rotated into that basis and given
as a full 2x2 Gaussian noise model (see :mod:`fgnav.sensors.baseline`).

Phases (``use: phases``): per epoch one ``JacobianFactor`` in a ``LinearContainerFactor`` with a row
per satellite, the wrapped single-difference phase residual linearised at the current estimate and
rebuilt by the outer loop.

Robustness: every epoch gets an IRLS weight from the robust kernel on its whitened residual
(outliers), and a second weight from a centred-window test of the mean azimuth residual (heading
jumps of a degree or two last for seconds; one epoch's residual hardly shows them, their mean over a
few seconds does).  The weights are applied by scaling the noise model and are listed in
``baseline_residuals.csv``; the detected jumps and outliers in ``baseline_events.csv``.

The rotation about the baseline is in the null space of every factor here: what determines it
(gravity through the accelerometers, turns through the gyro) comes from elsewhere, and the block
reports its marginal sigma.
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import X

from ..errors import ConfigError, InitialisationError
from ..masks import true_runs
from ..sensors.baseline import (
    BaselineDirectionModel,
    BaselineMeasurements,
    CarrierPhaseModel,
    azimuth_elevation,
    direction_enu,
    phase_sigma_cycles,
)
from .blocks import SensorBlock
from .keyframes import index_of
from .linear import linear_container, robust_weight


def window_means(t_s, x, var, half_s: float):
    """Weighted mean of ``x`` (weights ``1/var``) over the centred window ``|t - t_k| <= half_s``.

    Returns ``(mean, sigma_of_mean)``, each ``(N,)``; prefix sums make it ``O(N log N)``.
    """
    w = 1.0 / var
    cw = np.concatenate([[0.0], np.cumsum(w)])
    cx = np.concatenate([[0.0], np.cumsum(w * x)])
    lo = np.searchsorted(t_s, t_s - half_s, side="left")
    hi = np.searchsorted(t_s, t_s + half_s, side="right")
    sw = cw[hi] - cw[lo]
    return (cx[hi] - cx[lo]) / sw, 1.0 / np.sqrt(sw)


@dataclass(frozen=True)
class BaselineKalmanView:
    """What the Kalman baselines use of the dual-antenna baseline: angles (the direction model and the
    prepared epochs ``meas`` at keyframes ``kf``) or carrier phases (the phase model, each phase's epoch,
    line of sight ``ph_los_w``, value ``ph_z`` [cycles], sigma), and the robust kernel."""

    use_phases: bool
    kf: np.ndarray
    model: object
    meas: object
    phase_model: object | None
    ph_t: np.ndarray | None
    ph_epoch: np.ndarray | None
    ph_los_w: np.ndarray | None
    ph_z: np.ndarray | None
    ph_sigma: np.ndarray | None
    robust: str


class BaselineBlock(SensorBlock):
    """Baseline direction (or phases) of a dual-antenna GNSS receiver.

    Parameters
    ----------
    rec : Recording
        Needs ``rec.config.baseline`` and ``rec.streams["baseline"]``.
    options : RunOptions
        ``options.attitude.baseline``.
    """

    name = "baseline"

    def __init__(self, rec, options):
        self.cfg = cfg = rec.config.baseline
        self.opt = options.attitude.baseline
        s = rec.streams["baseline"]
        t0, t1 = float(rec.imu.t_s[0]), float(rec.imu.t_s[-1])
        keep = (s.t_s >= t0) & (s.t_s <= t1)
        if not keep.any():
            raise InitialisationError("no baseline epoch inside the IMU time span")
        self.t_s = s.t_s[keep]
        self.az, self.el, self.P_t = s.az_rad[keep], s.el_rad[keep], s.P_t[keep]
        self.sigma_from_rule = s.sigma_from_rule
        self.baseline_b = np.asarray(cfg.baseline_b_m, float)
        self.model = BaselineDirectionModel(self.baseline_b)
        self.use_phases = self.opt.use == "phases"
        self.phases = None
        if self.use_phases:
            if s.phases is None or cfg.phase is None:
                raise ConfigError("attitude.baseline.use: phases needs baseline.phase in dataset.yaml (the phase file)")
            ph = s.phases
            t_rows = ph.t_epoch_s[ph.epoch]
            ok = (t_rows >= t0) & (t_rows <= t1) & (ph.el_rad >= np.radians(cfg.phase.elevation_mask_deg))
            self.ph_t = np.unique(t_rows[ok])
            self.ph_epoch = np.searchsorted(self.ph_t, t_rows[ok])
            self.ph_sat, self.ph_az, self.ph_el = ph.sat[ok], ph.az_rad[ok], ph.el_rad[ok]
            self.ph_z = ph.phase_cycles[ok]
            self.ph_sigma = (ph.sigma_cycles[ok] if ph.sigma_cycles is not None
                             else phase_sigma_cycles(self.ph_el, cfg.phase.sigma_cycles, cfg.phase.multipath_cycles))
            self.phase_model = CarrierPhaseModel(self.baseline_b, cfg.phase.wavelength_m)
            self.w_phase = np.ones(len(self.ph_z))
        n = len(self.t_s)
        self.w_epoch = np.ones(n)
        self.robust_norm = None  #: residual norms of the last re-weighting [sigmas]
        self.w_jump = np.ones(n)
        self.jump_z = np.zeros(n)
        self.jump_mean = np.zeros(n)

    # ------------------------------------------------------------------ setup
    def required_epochs(self) -> np.ndarray:
        return self.ph_t if self.use_phases else self.t_s

    def _C_wn(self, ctx, t_s) -> np.ndarray:
        p = ctx.position_guess(t_s)
        lat, lon, _ = ctx.frame.w_to_geodetic(p)
        return ctx.frame.R_wn(lat, lon)

    def kalman_view(self) -> BaselineKalmanView:
        """The baseline epochs for the Kalman baselines (:mod:`fgnav.kalman.aiding`)."""
        if self.use_phases:
            return BaselineKalmanView(True, self.kf, self.model, self.meas, self.phase_model, self.ph_t, self.ph_epoch,
                                      self.ph_los_w, self.ph_z, self.ph_sigma, self.opt.robust)
        return BaselineKalmanView(False, self.kf, self.model, self.meas, None, None, None, None, None, None, self.opt.robust)

    def attach(self, ctx) -> None:
        super().attach(ctx)
        C = self._C_wn(ctx, self.t_s)
        self.meas = BaselineMeasurements.from_angles(self.az, self.el, self.P_t, C)
        self.cov_u3 = self.meas.covariance_unit3()
        self.kf_at = None
        self._unit_b = gtsam.Unit3(self.model.unit_b)
        if self.use_phases:
            self.kf = index_of(ctx.t_kf, self.ph_t)
            Cp = self._C_wn(ctx, self.ph_t)[self.ph_epoch]
            self.ph_los_w = np.einsum("nij,nj->ni", Cp, direction_enu(self.ph_az, self.ph_el))
            self._rows_of = np.split(np.arange(len(self.ph_z)), np.flatnonzero(np.diff(self.ph_epoch)) + 1)
            self._epoch_of_rows = np.array([int(self.ph_epoch[r[0]]) for r in self._rows_of])
        else:
            self.kf = index_of(ctx.t_kf, self.t_s)

    def epochs(self, i0: int, i1: int) -> np.ndarray:
        """Indices of the block's epochs (angle epochs, or phase epochs) with keyframes in ``[i0, i1]``."""
        return np.flatnonzero((self.kf >= i0) & (self.kf <= i1))

    def _R_at(self, values, kf) -> np.ndarray:
        return np.array([values.atPose3(X(int(i))).rotation().matrix() for i in kf])

    # ------------------------------------------------------------------ factors
    def linearized_factors(self, values, i0: int, i1: int) -> list:
        ep = self.epochs(i0, i1)
        if len(ep) == 0:
            return []
        if self.use_phases:
            return self._phase_factors(values, ep)
        out = []
        w = self.w_epoch * self.w_jump
        for m in ep:
            cov = self.cov_u3[m] / max(w[m], 1e-12)
            noise = gtsam.noiseModel.Gaussian.Covariance(cov)
            out.append(gtsam.AttitudeFactorPose3(X(int(self.kf[m])), gtsam.Unit3(self.meas.u_w[m]), noise, self._unit_b))
        return out

    def _phase_residuals(self, values, rows, kf_rows):
        R = self._R_at(values, kf_rows)
        r = self.phase_model.residual(R, self.ph_los_w[rows], self.ph_z[rows]) / self.ph_sigma[rows]
        J = self.phase_model.jacobian(R, self.ph_los_w[rows]) / self.ph_sigma[rows][:, None]
        return r, J

    def _phase_factors(self, values, ep) -> list:
        rows = np.concatenate([self._rows_of[e] for e in ep])
        kf_rows = self.kf[self.ph_epoch[rows]]
        r, J = self._phase_residuals(values, rows, kf_rows)
        sw = np.sqrt(self.w_phase[rows])
        out = []
        start = 0
        for e in ep:
            n = len(self._rows_of[e])
            sl = slice(start, start + n)
            start += n
            A = np.hstack([J[sl], np.zeros((n, 3))]) * sw[sl, None]
            out.append(linear_container([X(int(self.kf[e]))], [A], r[sl] * sw[sl], values))
        return out

    def linearization_point(self, values):
        """Predicted phases in their sigmas (phases only; the angle factors are exact non-linear factors)."""
        if not self.use_phases:
            return None
        R = self._R_at(values, self.kf[self.ph_epoch])
        return (self.phase_model.predicted_cycles(R, self.ph_los_w) / self.ph_sigma)[:, None]

    # ------------------------------------------------------------------ robustness
    def angle_residuals(self, values) -> tuple[np.ndarray, np.ndarray]:
        """Tangent error (N, 2) [rad] and whitened residual (N, 2) of every angle epoch at ``values``.

        Needs keyframes at the angle epochs; in phase mode the states are interpolated from the
        nearest keyframe (for the output table only).
        """
        kf = self.kf if not self.use_phases else np.clip(np.searchsorted(self.ctx.t_kf, self.t_s), 0, self.ctx.K - 1)
        R = self._R_at(values, kf)
        return self.model.tangent_error(R, self.meas), self.model.residual(R, self.meas)

    def update_weights(self, values) -> float:
        o = self.opt
        if self.use_phases:
            rows = np.arange(len(self.ph_z))
            r, _ = self._phase_residuals(values, rows, self.kf[self.ph_epoch])
            w = robust_weight(np.abs(r), o.robust, o.robust_threshold)
            change = float(np.max(np.abs(w - self.w_phase))) if len(w) else 0.0
            self.w_phase = w
            return change
        t_err, r = self.angle_residuals(values)
        w_e = robust_weight(np.linalg.norm(r, axis=1), o.robust, o.robust_threshold)
        # heading jumps: mean azimuth error over a centred window, epochs weighted by their own weight
        var = self.P_t[:, 0, 0] / np.maximum(w_e, 1e-6)
        mean, sig = window_means(self.t_s, t_err[:, 0], var, 0.5 * o.jump_window_s)
        z = np.abs(mean) / sig
        off_deg = np.degrees(np.abs(mean) / np.maximum(np.cos(self.el), 1e-6))
        jump = (z > o.jump_threshold_sigma) & (off_deg > o.jump_min_deg)
        w_j = np.where(jump, (o.jump_threshold_sigma / np.maximum(z, 1e-12)) ** 2, 1.0)
        # a jump's edges: the centred window dilutes its first and last half window, so the stretch
        # around a detected jump (half a window each side, same sign of the residual) shares its weight
        t = self.t_s
        for a, b in true_runs(jump):
            lo = np.searchsorted(t, t[a] - 0.5 * o.jump_window_s, side="left")
            hi = np.searchsorted(t, t[b - 1] + 0.5 * o.jump_window_s, side="right")
            sgn = np.sign(mean[a:b].mean())
            ext = np.arange(lo, hi)
            ext = ext[np.sign(t_err[ext, 0]) == sgn]
            w_j[ext] = np.minimum(w_j[ext], w_j[a:b].max())
        change = max(float(np.max(np.abs(w_e - self.w_epoch))), float(np.max(np.abs(w_j - self.w_jump))))
        self.w_epoch, self.w_jump, self.jump_z, self.jump_mean = w_e, w_j, z, mean
        return change

    def flags(self) -> np.ndarray:
        """Per angle epoch: ``"ok"``, ``"outlier"`` (robust kernel) or ``"jump"`` (window test)."""
        f = np.full(len(self.t_s), "ok", dtype=object)
        f[self.w_epoch < 1.0] = "outlier"
        f[self.w_jump < 1.0] = "jump"
        return f

    def _jump_runs(self):
        """``(start, stop)`` index ranges of jumps, stretches closer than a window merged."""
        runs = true_runs(self.flags() == "jump")
        merged = []
        for a, b in runs:
            if merged and self.t_s[a] - self.t_s[merged[-1][1] - 1] < self.opt.jump_window_s:
                merged[-1] = (merged[-1][0], b)
            else:
                merged.append((a, b))
        return merged

    def events(self) -> pd.DataFrame:
        """Detected heading jumps (contiguous flagged stretches) and outliers."""
        f = self.flags()
        rows = []
        for a, b in self._jump_runs():
            sel = np.flatnonzero(f[a:b] == "jump") + a
            off = np.degrees(self.jump_mean[sel] / np.maximum(np.cos(self.el[sel]), 1e-6))
            rows.append({"kind": "jump", "t_start_s": float(self.t_s[a]), "t_end_s": float(self.t_s[b - 1]),
                         "epochs": int(len(sel)), "offset_deg": -float(np.median(off)), "max_z": float(self.jump_z[sel].max())})
        for m in np.flatnonzero(f == "outlier"):
            rows.append({"kind": "outlier", "t_start_s": float(self.t_s[m]), "t_end_s": float(self.t_s[m]), "epochs": 1,
                         "offset_deg": np.nan, "max_z": float(self.robust_norm[m]) if self.robust_norm is not None else np.nan})
        cols = ["kind", "t_start_s", "t_end_s", "epochs", "offset_deg", "max_z"]
        return pd.DataFrame(rows, columns=cols).sort_values("t_start_s", kind="stable").reset_index(drop=True)

    # ------------------------------------------------------------------ outputs
    def factor_counts(self) -> dict[str, int]:
        if self.use_phases:
            return {"baseline_phase_epochs": len(self.ph_t), "baseline_phase_rows": len(self.ph_z)}
        return {"baseline_direction": len(self.t_s)}

    def tables(self, values, marginals) -> dict[str, pd.DataFrame]:
        """``baseline_residuals`` (and ``baseline_phase_residuals``) and ``baseline_events``."""
        t_err, r = self.angle_residuals(values)
        self.robust_norm = np.linalg.norm(r, axis=1)
        cos_el = np.maximum(np.cos(self.el), 1e-6)
        data = {
            "t_s": self.t_s,
            "azimuth_deg": np.degrees(self.az), "elevation_deg": np.degrees(self.el),
            "sigma_az_deg": np.degrees(np.sqrt(self.P_t[:, 0, 0]) / cos_el), "sigma_el_deg": np.degrees(np.sqrt(self.P_t[:, 1, 1])),
            "res_az_deg": -np.degrees(t_err[:, 0] / cos_el), "res_el_deg": -np.degrees(t_err[:, 1]),
            "res_norm_sigma": self.robust_norm,
            "window_mean_az_deg": -np.degrees(self.jump_mean / cos_el), "window_z": self.jump_z,
            "weight": self.w_epoch * self.w_jump, "flag": self.flags(),
        }
        out = {"baseline_residuals": pd.DataFrame(data), "baseline_events": self.events()}
        if self.use_phases:
            rows = np.arange(len(self.ph_z))
            rp, _ = self._phase_residuals(values, rows, self.kf[self.ph_epoch])
            out["baseline_phase_residuals"] = pd.DataFrame({
                "t_s": self.ph_t[self.ph_epoch], "sat": self.ph_sat, "el_deg": np.degrees(self.ph_el),
                "res_cycles": rp * self.ph_sigma, "res_sigma": rp, "weight": self.w_phase})
        return out

    def diagnostics(self, sol) -> list[str]:
        """Messages for ``summary.json``: jumps and outliers found; the rotation about the baseline."""
        msgs = []
        if not self.use_phases:
            ev = self.events()
            nj, no = int((ev.kind == "jump").sum()), int((ev.kind == "outlier").sum())
            if nj or no:
                msgs.append(f"baseline: {nj} heading jump(s) and {no} outlier epoch(s) detected and down-weighted "
                            "(baseline_events.csv, baseline_residuals.csv)")
        else:
            msgs.append(f"baseline: {int((self.w_phase < 1).sum())} of {len(self.w_phase)} satellite phases down-weighted")
        if sol.P_pose is not None:
            s_about = np.degrees(np.sqrt(np.einsum("i,kij,j->k", self.model.unit_b, sol.P_pose[:, :3, :3], self.model.unit_b)))
            msgs.append(f"baseline: the rotation about the baseline itself is unobservable from the baseline; its 1-sigma "
                        f"here (median {np.median(s_about):.3f} deg) comes from the IMU (gravity, turns)")
        return msgs

__all__ = ["BaselineBlock", "azimuth_elevation", "window_means"]
