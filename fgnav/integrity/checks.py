"""The integrity status of a solution: ``ok | degraded | failed``, with the reasons in plain words.

A smoother always returns *a* trajectory and *a* covariance; the covariance is right only if the
measurement models and their stated noise are.  So after the solve every sensor's normalised residuals
are compared with what their stated noise predicts, and the run says so when they disagree:

- **noise scale** per residual group (``gnss_pos``, ``odometer``, ...): the robust scatter of the
  whitened residuals, ``median(r / median(chi_dof))``, about 1 when the stated noise is right (0.93 and
  0.96 for GNSS position and velocity on the clean demo drive; 30-60 with 30 m noise stated as 0.5 m).
  The median, not the mean square, so that a few outliers -- which the robust kernel already handles --
  do not read as wrong noise;
- **down-weighted share**: robust weights below 0.5 (0.2 % on the clean drive; 99 % with the noise
  understated 60x, or the longitude sign flipped);
- **gross errors rejected** before the solve (:mod:`fgnav.integrity.gnss_screen`);
- **calibration states** outside physical bounds: a scale-factor error of tens of percent, mounting
  angles of tens of degrees, lever arms of tens of metres, or any state tens of prior sigmas away;
- **the optimiser**: no iteration made, or the iteration limit reached.

Thresholds are in :class:`fgnav.options.IntegrityOptions`; docs/integrity.md lists them with the
reasons, and what the status means for the reported sigmas.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd

from ..residuals import collect_residuals

RANK = {"ok": 0, "degraded": 1, "failed": 2}


def _chi_median(k: np.ndarray) -> np.ndarray:
    """Median of the chi distribution with ``k`` degrees of freedom (the norm of k unit normals)."""
    from scipy.special import gammaincinv  # the chi-square median is the inverse of the regularised gamma at 1/2

    return np.sqrt(2.0 * gammaincinv(np.asarray(k, float) / 2.0, 0.5))


@dataclass
class Check:
    name: str
    sensor: str
    value: float
    expected: list[float]
    status: str
    message: str


@dataclass
class IntegrityReport:
    """The ``integrity`` block of ``summary.json`` (see docs/integrity.md)."""

    status: str = "ok"
    reasons: list[str] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    noise_scale: dict[str, float] = field(default_factory=dict)
    sigma_inflation: dict = field(default_factory=lambda: {"applied": False, "factor": 1.0})
    notes: list[str] = field(default_factory=list)
    #: the noise calibration's groups, factors and iterations (docs/integrity.md#noise-calibration); empty when off
    noise_calibration: dict = field(default_factory=dict)
    #: CPU-cheap but measured: wall time of the screening and the checks of this run [s]
    elapsed_s: float = 0.0

    def add(self, check: Check) -> None:
        self.checks.append(check)
        if RANK[check.status] > RANK[self.status]:
            self.status = check.status
        if check.status != "ok":
            self.reasons.append(check.message)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["checks"] = [asdict(c) for c in self.checks]
        return d


def _grade(value: float, degraded: float, failed: float) -> str:
    return "failed" if value > failed else "degraded" if value > degraded else "ok"


def group_checks(sensor: str, scale: float, share: float, n: int, opt) -> list[Check]:
    """Grades of one residual group from its noise scale and its down-weighted share.

    ``scale`` is the median of the residual magnitudes over the median of their chi distribution
    (``|r| / median(chi_dof)``), ``share`` the share of robust weights below 0.5, over ``n`` measurements.
    """
    status = _grade(scale, opt.noise_scale_degraded, opt.noise_scale_failed)
    if status != "ok":
        msg = (f"{sensor}: residuals are {scale:.1f}x their stated sigma over {n} measurements "
               f"(about 1 expected): its stated noise is too small by about {scale:.0f}x, or the data or model is wrong")
    elif scale < opt.noise_scale_low:
        msg = (f"{sensor}: residuals are {scale:.2f}x their stated sigma: its stated noise is pessimistic "
               "(sigmas that depend on it are too large, not too small)")
    else:
        msg = f"{sensor}: noise scale {scale:.2f}"
    out = [Check(f"{sensor}.noise_scale", sensor, scale, [opt.noise_scale_low, opt.noise_scale_degraded], status, msg)]
    status = _grade(share, opt.downweighted_degraded, opt.downweighted_failed)
    msg = (f"{sensor}: {100 * share:.1f} % of {n} measurements down-weighted by the robust kernel"
           + ("" if status == "ok" else " (the solution rests on the others)"))
    out.append(Check(f"{sensor}.downweighted_share", sensor, share, [0.0, opt.downweighted_degraded], status, msg))
    return out


def noise_scale(scaled: np.ndarray, weight: np.ndarray) -> float:
    """The noise scale of a group: the median over the measurements the robust kernel kept (weight >= 0.5)
    when they are the majority, else over all.

    Outliers that the kernel already handles are not noise: on the S6 multilateration preset (one
    +300 m outlier among the 6 ranges of every epoch, by design) the median over all ranges reads 2.4,
    over the kept ones 1.7.
    """
    kept = weight >= 0.5
    return float(np.median(scaled[kept] if kept.mean() >= 0.5 else scaled))


def scaled_residuals(residuals: pd.DataFrame) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per sensor of a ``residuals.csv`` table: ``(|r| / median(chi_dof), weight)`` of its finite rows."""
    out = {}
    for sensor, d in residuals.groupby("sensor", sort=True):
        r = np.abs(d["residual_sigma"].to_numpy(float))
        k = d["dof"].to_numpy(int)
        fin = np.isfinite(r) & (k > 0)
        out[str(sensor)] = (r[fin] / _chi_median(k[fin]), d["weight"].to_numpy(float)[fin])
    return out


def residual_checks(rep: IntegrityReport, residuals: pd.DataFrame | None, opt) -> None:
    """Noise scale and down-weighted share of every residual group."""
    if residuals is None or not len(residuals):
        return
    for sensor, (scaled, w) in scaled_residuals(residuals).items():
        if len(scaled) < opt.min_measurements:
            continue
        checks = group_checks(sensor, noise_scale(scaled, w), float(np.mean(w < 0.5)), len(scaled), opt)
        rep.noise_scale[sensor] = checks[0].value
        for c in checks:
            rep.add(c)


def screening_check(rep: IntegrityReport, n_rejected: int, n_total: int, opt) -> None:
    if n_total == 0:
        return
    share = n_rejected / n_total
    status = _grade(share, opt.rejected_degraded, opt.rejected_failed)
    msg = f"gnss: {n_rejected} of {n_total} epochs ({100 * share:.1f} %) rejected as gross errors before the solve"
    rep.add(Check("gnss.rejected_share", "gnss", share, [0.0, opt.rejected_degraded], status, msg))


#: physical bounds by calibration state kind: (name fragment, {unit: factor to the bound's unit},
#: degraded above, failed above); a state in a unit not listed is judged against its prior only
CALIBRATION_BOUNDS = (
    ("scale", {"1": 1.0, "": 1.0, "ppm": 1e-6, "%": 0.01}, 0.1, 0.3),  # a scale-factor *error*: 10 % / 30 %
    ("mounting", {"deg": 1.0, "rad": 57.29577951308232}, 10.0, 30.0),  # mounting angles [deg]
    ("lever_arm", {"m": 1.0}, 10.0, 100.0),  # lever arms [m]
)


def calibration_checks(rep: IntegrityReport, calibration: pd.DataFrame | None, opt) -> None:
    """Calibration states against physical bounds and against their priors."""
    if calibration is None or not len(calibration):
        return
    for _, row in calibration.iterrows():
        name = str(row["name"])
        unit = "" if not isinstance(row["unit"], str) or row["unit"] in ("1", "") else f" {row['unit']}"
        lo = row.get("estimate_min", np.nan)
        hi = row.get("estimate_max", np.nan)
        vals = [v for v in (row["estimate"], lo, hi) if np.isfinite(v)]
        if not vals:
            continue
        worst = max(vals, key=abs)
        for frag, units, deg, fail in CALIBRATION_BOUNDS:
            to_bound = units.get(str(row["unit"]) if isinstance(row["unit"], str) else "")
            if frag in name and to_bound is not None:
                status = _grade(abs(worst) * to_bound, deg, fail)
                if status != "ok":
                    rep.add(Check(f"{name}.bound", name.split(".")[0], float(worst), [-deg, deg], status,
                                  f"{name} = {worst:.4g}{unit}: outside the plausible range +-{deg:g} "
                                  "(a wrong sign, axis, unit or lever arm in the input?)"))
                break
        prior = float(row["prior_sigma"]) if np.isfinite(row["prior_sigma"]) else np.nan
        if np.isfinite(prior) and prior > 0:
            n_sig = abs(worst) / prior
            status = _grade(n_sig, opt.calibration_prior_degraded, opt.calibration_prior_failed)
            if status != "ok":
                rep.add(Check(f"{name}.prior", name.split(".")[0], n_sig, [0.0, opt.calibration_prior_degraded], status,
                              f"{name} = {worst:.4g}{unit} is {n_sig:.0f} prior sigmas ({prior:.3g}) from zero: "
                              "the data pull it far outside what its prior allows"))


def solver_checks(rep: IntegrityReport, stats: dict, max_iterations: int) -> None:
    its = stats.get("lm_iterations")
    if its is None:
        return
    if its == 0:
        rep.add(Check("solver.iterations", "solver", 0.0, [1.0, float(max_iterations)], "degraded",
                      "solver: the optimiser made no iteration (it could not lower the cost from its start)"))


def config_checks(rep: IntegrityReport, rec) -> None:
    """Configured geometry that no vehicle has (a lever arm of hundreds of metres)."""
    g = rec.config.gnss
    if g is not None and g.lever_arm_b_m is not None:
        n = float(np.linalg.norm(g.lever_arm_b_m))
        status = _grade(n, 10.0, 100.0)
        if status != "ok":
            rep.add(Check("gnss.lever_arm_configured", "gnss", n, [0.0, 10.0], status,
                          f"gnss: the lever arm in dataset.yaml is {n:.1f} m long: implausible for a vehicle "
                          "(metres or millimetres? body axes x forward, y left, z up)"))


def unaided_start_check(rep: IntegrityReport, sol, rec, opt) -> None:
    """A recording that moves for long before its first GNSS fix: that stretch is free inertial
    navigation run backwards from the fix, and on a MEMS IMU its sigma is not to be trusted (200 s of
    it on car-s1: 580 m off at a reported 58 m sigma), so the status is failed (docs/initialisation.md)."""
    from ..graph.gnss_block import withhold_outages

    if rec.gnss is None or rec.imu is None or "gnss" in opt.without or len(sol.t_s) == 0:
        return
    g = withhold_outages(rec.gnss, opt.gnss.outages)
    if len(g) == 0:
        return
    t0 = float(sol.t_s[0])
    still = sol.alignment.get("static_until_s") if sol.alignment else None
    moving_s = float(g.t_s[0]) - max(t0, still if still is not None else t0)
    limit = opt.integrity.max_unaided_start_s
    if moving_s > limit:
        rep.add(Check("start.unaided_s", "gnss", moving_s, [0.0, limit], "failed",
                      f"start: the vehicle moves for {moving_s:.0f} s before the first GNSS fix (t = {g.t_s[0]:.1f} s): "
                      f"that stretch is inertial navigation alone, run backwards from the fix, and its position "
                      f"cannot be trusted (more than integrity.max_unaided_start_s = {limit:g} s)"))


def camera_tracking_check(rep: IntegrityReport, sol, opt) -> None:
    """Odometry without GNSS (the gauge at the start, :mod:`fgnav.graph.gauge`) rests on the camera: the
    longest stretch of camera keyframes with fewer than ``integrity.min_camera_tracks`` tracks in the
    factors (outside the stops, where no track has parallax and the zero-velocity factors hold) is the
    IMU alone, and a MEMS IMU alone drifts metres in seconds; no stationary start leaves the first
    velocity to the tracks (docs/camera-lidar.md#can-a-vio-result-be-trusted)."""
    kf = sol.tables.get("camera_keyframes")
    if not sol.alignment or sol.alignment.get("heading_method") != "gauge" or kf is None:  # no camera: lidar odometry
        return
    io = opt.integrity
    if sol.alignment.get("static_until_s") is None:
        rep.add(Check("camera.static_start", "camera", 0.0, [1.0, float("inf")], "degraded",
                      "camera: no stationary start: the first velocity and the tilt come from the tracks and the IMU "
                      "alone while moving; a VIO recording should start with a few seconds at rest"))
    if len(kf) == 0:
        rep.add(Check("camera.tracks", "camera", 0.0, [float(io.min_camera_tracks), float("inf")], "failed",
                      "camera: no camera keyframe: nothing but the IMU observes the motion"))
        return
    t, n = kf["t_s"].to_numpy(float), kf["tracks"].to_numpy(int)
    # standing still there is no parallax and no track triangulates; the zero-velocity factors hold the pose
    still = np.zeros(len(t), bool)
    st = sol.tables.get("stationary")
    for a, b in ([] if st is None else zip(st["t_start_s"], st["t_end_s"], strict=True)):
        still |= (t >= a) & (t <= b)
    poor = (n < io.min_camera_tracks) & ~still
    gap, at = 0.0, float(t[0])
    if poor.any():  # longest run of poor keyframes, from the good keyframe before it to the one after
        edges = np.diff(np.r_[0, poor.astype(int), 0])
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
            span = float(t[min(b, len(t) - 1)] - t[max(a - 1, 0)])
            if span > gap:
                gap, at = span, float(t[a])
    status = _grade(gap, io.camera_gap_degraded_s, io.camera_gap_failed_s) if poor.any() else "ok"
    rep.add(Check("camera.tracking_gap_s", "camera", gap, [0.0, io.camera_gap_degraded_s], status,
                  f"camera: {gap:.1f} s from t = {at:.1f} s with fewer than {io.min_camera_tracks} tracks in the factors "
                  f"(median {int(np.median(n))} per keyframe): the IMU alone carries that stretch, so position and "
                  "heading after it cannot be trusted" if status != "ok" else "camera: tracked throughout"))


def assess(sol, rec, opt, screening=None) -> IntegrityReport:
    """All checks of a batch solution; ``opt`` is the run's :class:`~fgnav.options.RunOptions`."""
    io = opt.integrity
    rep = IntegrityReport()
    config_checks(rep, rec)
    if screening is not None and rec.gnss is not None:
        screening_check(rep, screening.n_rejected, len(rec.gnss), io)
    residual_checks(rep, collect_residuals(sol.tables), io)
    calibration_checks(rep, sol.tables.get("calibration"), io)
    solver_checks(rep, sol.stats, opt.solver.max_iterations)
    unaided_start_check(rep, sol, rec, opt)
    camera_tracking_check(rep, sol, opt)
    return rep
