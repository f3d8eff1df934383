"""Noise that calibrates itself: solve, estimate each group's variance factor, solve again with it.

The iteration of :mod:`fgnav.noise.vce` (Förstner's iterated variance-component estimation): start from
the stated noise -- the IMU's white noise from the Allan deviation of the stationary stretches when
there are any (:mod:`fgnav.noise.allan`) -- solve, multiply each group's sigma factor by
``sqrt(theta_k)``, bound it to ``[noise_factor_min, noise_factor_max]`` and solve again, until no
factor moves by more than ``noise_calibration_tol`` (5 %) or its own standard error ``1 / sqrt(2 r_k)``
(whichever is larger: the accelerometer's, with a redundancy of 60-90 on 10 minutes, is 8 %), or
``noise_calibration_max_solves`` solves.
A group whose redundancy is below ``noise_min_redundancy`` keeps its starting factor (the bias processes
on a short recording: 2-7 residual degrees of freedom in 10 minutes of car-s1).

All groups are updated together from Helmert's equations (:func:`fgnav.noise.vce.estimate`).  Updating
the aiding sensors first and the IMU after them converged faster on car-s1 (5 solves against 8 with the
GNSS and IMU noise 5x understated) but never freed the IMU on a real recording whose IMU noise was
stated 0.1x: held that tight, the IMU's redundancy fell to 5 rows and the GNSS factor ran into its
bound.  Measured: tools/bench/noise_calibration.py, docs/integrity.md#noise-calibration.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..graph.blocks import speed_evidence
from ..graph.problem import Problem, build_blocks
from ..integrity.inflate import DEAD_BAND
from .allan import allan_start
from .groups import scaled, stated
from .vce import IMU_GROUPS, estimate, family_z

log = logging.getLogger("fgnav")

#: groups whose factor is never below 1: the non-holonomic constraint is a model of the vehicle, not a
#: sensor, and its errors (slip in turns, crossfall) follow the manoeuvres instead of being white.  The
#: states absorb much of them, so the white-noise variance components read far too low: free, the NHC
#: factor went to 0.069 on car-s1 (seed 11, 10 min, everything else stated right) and the attitude ANEES
#: from 0.85 to 2.37 (pitch inside its 3 sigma 86 % of the time).  Found too tight it is widened.
FLOOR_ONE = frozenset({"nhc"})


@dataclass
class NoiseCalibration:
    """What the calibration did (``summary.json`` ``integrity.noise_calibration``, ``calibration.yaml``)."""

    stated: dict[str, dict] = field(default_factory=dict)  #: group -> {value, unit, field}
    start: dict[str, float] = field(default_factory=dict)  #: group -> starting factor
    start_source: dict[str, str] = field(default_factory=dict)  #: group -> "stated" or "allan"
    factors: dict[str, float] = field(default_factory=dict)  #: group -> factor of the returned solution
    estimates: dict[str, dict] = field(default_factory=dict)  #: group -> last GroupEstimate
    history: list[dict] = field(default_factory=list)  #: per solve: factors used, variance factors
    allan: dict | None = None
    solves: int = 0
    converged: bool = False
    #: tr(H) / variables of the last solve (1 expected; the hat-matrix trace estimate's check)
    trace_check: float = float("nan")
    #: CPU-cheap but measured: wall time of the variance-component estimates (not the solves) [s]
    elapsed_s: float = 0.0

    def groups(self) -> dict[str, dict]:
        """Per group: stated value, starting and final factor, calibrated value, redundancy."""
        out = {}
        for g, s in self.stated.items():
            e = self.estimates.get(g, {})
            f = self.factors.get(g, 1.0)
            out[g] = {"unit": s["unit"], "stated": _r(s["value"]), "start_factor": _r(self.start.get(g, 1.0)),
                      "start_source": self.start_source.get(g, "stated"), "factor": _r(f),
                      "calibrated": _r(s["value"] * f), "estimated": bool(np.isfinite(e.get("variance_factor", np.nan))),
                      "redundancy": _r(e.get("redundancy", np.nan)),
                      "effective_redundancy": _r(e.get("effective_redundancy", np.nan)),
                      "residual_correlation": _r(e.get("correlation", np.nan)),
                      "white_correlation": _r(e.get("correlation_white", np.nan)), "white": e.get("white", True),
                      "rows": e.get("rows", 0), "field": s["field"]}
        return out

    def as_dict(self) -> dict:
        return {"groups": self.groups(), "solves": self.solves, "converged": self.converged,
                "trace_check": _r(self.trace_check), "allan": self.allan, "history": self.history,
                "elapsed_s": _r(self.elapsed_s)}


def _r(x) -> float | None:
    x = float(x)
    return float(f"{x:.6g}") if np.isfinite(x) else None


def _se(e) -> float:
    """Standard error of a sigma factor estimated with (effective) redundancy ``r``: ``1 / sqrt(2 r)``."""
    return 0.0 if e is None or not e.effective_redundancy > 0 else float(1.0 / np.sqrt(2.0 * e.effective_redundancy))


def _updated(F: dict, F_prev: dict, est: dict, lo: float, hi: float) -> dict:
    """The next factors: ``F sqrt(theta)`` for the free groups whose variance factor the data reject as
    1 (outside the chi-square interval of its effective redundancy,
    :meth:`fgnav.noise.vce.GroupEstimate.consistent`), bounded; the others keep theirs.  A factor whose
    step reverses the previous one moves half-way (in the logarithm) -- the low-redundancy IMU groups
    otherwise swing around their fixed point (4.0, 4.7, 4.2, 4.6, 4.3 for a true 5, measured on car-s1).

    Only rejected noise moves: a factor moved on a variance factor the chi-square spread explains would
    follow the noise of the estimate (on car-s1 at the true noise the IMU groups went to 0.79-0.86), and
    a sigma shrunk on weak evidence makes the answer over-confident where a stated one was right.  The
    interval holds the family-wise level over the estimated groups (:func:`fgnav.noise.vce.family_z`).
    Nor does a sigma factor within the sigma inflation's dead band (1/1.1-1.1,
    :data:`fgnav.integrity.inflate.DEAD_BAND`): with 1 650 residual degrees of freedom a 7.5 % GNSS factor
    is significant (car-s1, seed 21, 600 s) but changes no answer, and cost a second solve."""
    new = dict(F)
    z = family_z(sum(1 for e in est.values() if np.isfinite(e.variance_factor)))
    absorbed = [g for g, e in est.items() if g not in FLOOR_ONE and g not in IMU_GROUPS and not e.white]
    for g, e in est.items():
        if not (g in F and np.isfinite(e.variance_factor) and e.variance_factor > 0) or e.consistent(z):
            continue
        if 1.0 / DEAD_BAND <= np.sqrt(e.variance_factor) <= DEAD_BAND:  # significant but immaterial
            continue
        # correlated residuals read low: their group's sigma is never shrunk below the stated one, nor is
        # any group's while an aiding sensor's errors are followed by the states (see the module's notes)
        floor = 1.0 if g in FLOOR_ONE else lo if e.white and not absorbed else min(1.0, F[g])
        f = float(np.clip(F[g] * np.sqrt(e.variance_factor), floor, hi))
        if (f - F[g]) * (F[g] - F_prev[g]) < 0:
            f = float(np.sqrt(f * F[g]))
        new[g] = f
    return new


def _allan_factors(rec, opt, cal: NoiseCalibration, lo: float, hi: float) -> dict[str, float]:
    """The IMU white-noise groups' starting factors from the Allan deviation (empty when there are no
    stationary stretches long enough); sets ``cal.allan``."""
    if rec.imu is None:
        return {}
    evidence = speed_evidence(build_blocks(rec, opt, with_imu=False))
    cal.allan = allan_start(rec, opt.integrity.allan_min_duration_s, evidence)
    if cal.allan is None:
        return {}
    return {g: float(np.clip(cal.allan[g] / cal.stated[g]["value"], lo, hi)) for g in ("imu_gyro", "imu_accel")}


def calibrate(rec, opt, solve):
    """``solve(rec, opt) -> (solution, problem)`` iterated with calibrated noise; returns
    ``(solution, problem, NoiseCalibration)`` of the last solve.

    ``integrity.noise_calibration: auto`` (the default) first solves with the stated noise and stops
    there when no group's variance factor rejects it (one solve, as with the calibration off, plus one
    estimate); otherwise it goes on as ``true`` does, the IMU from its Allan start when there is one.
    ``true`` starts from the Allan start at once."""
    io = opt.integrity
    cal = NoiseCalibration(stated=stated(rec, opt))
    lo, hi = io.noise_factor_min, io.noise_factor_max
    F = {g: 1.0 for g in cal.stated}
    src = {g: "stated" for g in cal.stated}
    allan = {} if io.noise_calibration == "auto" else _allan_factors(rec, opt, cal, lo, hi)
    for g, f in allan.items():
        F[g], src[g] = f, "allan"
    cal.start, cal.start_source = dict(F), src
    sol = problem = None
    vce_s = 0.0
    F_prev = dict(F)
    for k in range(io.noise_calibration_max_solves):
        r, o = scaled(rec, opt, F)
        sol, problem = solve(r, o)
        if not isinstance(problem, Problem):  # no IMU backbone (docs/ranges.md): not calibrated
            break
        t_e = time.perf_counter()
        test_only = k == 0 and io.noise_calibration == "auto"  # the stated noise tested: one probe solve
        est, cal.trace_check = estimate(problem, problem.solved_values, io.noise_min_redundancy, helmert=not test_only)
        new = _updated(F, F_prev, est, lo, hi)
        if test_only and new != F:  # the stated noise rejected: Helmert's estimate; an IMU group too
            # tight to be estimated (too few residual degrees of freedom) from its Allan deviation
            est, cal.trace_check = estimate(problem, problem.solved_values, io.noise_min_redundancy)
            new = _updated(F, F_prev, est, lo, hi)
            for g, f in _allan_factors(rec, opt, cal, lo, hi).items():
                if not np.isfinite(est[g].variance_factor) if g in est else True:
                    new[g] = f
                    cal.start_source[g] = "allan (after the first solve)"
        vce_s += time.perf_counter() - t_e
        cal.estimates = {g: e.as_dict() for g, e in est.items()}
        cal.history.append({"solve": k + 1, "factors": {g: _r(v) for g, v in F.items()},
                            "variance_factors": {g: _r(e.variance_factor) for g, e in est.items()},
                            "effective_redundancy": {g: _r(e.effective_redundancy) for g, e in est.items()}})
        cal.factors, cal.solves = dict(F), k + 1
        change = max((abs(new[g] / F[g] - 1.0) for g in F), default=0.0)
        # settled when no factor moves by more than the tolerance or its own standard error, 1/sqrt(2 r_k)
        # (the spread of a chi-square variance factor): further steps are indistinguishable from noise
        settled = all(abs(new[g] / F[g] - 1.0) <= max(io.noise_calibration_tol, _se(est.get(g))) for g in F)
        log.info("noise calibration, solve %d: %s (largest change %.1f %%)", k + 1,
                 ", ".join(f"{g} {v:.3g}" for g, v in new.items()), 100 * change)
        if settled:
            cal.converged = True
            break
        F_prev, F = F, new
    cal.elapsed_s = vce_s
    return sol, problem, cal
