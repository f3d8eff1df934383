"""The pedestrian smoother: one or two foot backbones in one graph, solved at once (``fgnav run`` on a
dataset with a ``pedestrian`` section; docs/pedestrian.md).

With two feet the horizontal distance between them is bounded where it is known to be: at the
moving foot's mid-swing against the standing foot (whose pose then is that of its stance keyframe),
``|p_A - p_B| <= max_foot_separation_m``.  The one-sided bound is a GTSAM ``RangeFactorPose3``
(measured 0, sigma ``bound_sigma_m``) under the C++ ``L2WithDeadZone`` kernel with its dead zone at
the bound: no cost inside, ``((d - bound) / sigma)^2 / 2`` outside -- no Python in the solve.  The
range is 3-D: with the swing foot at most ~0.1 m above the standing one it bounds the horizontal
distance at ``sqrt(0.9^2 - 0.1^2) = 0.894`` m instead of 0.9 m, on the safe side.

With ``pedestrian.mid_swing_distance_m`` declared, the same pairs also get a two-sided range factor
(Huber) at that distance: the feet pass side by side at mid-swing, which a Gaussian marginal can carry
where an inactive one-sided bound carries nothing (docs/pedestrian.md#consistency).

``--without closure``, ``--without foot_bound``, ``--without magnetometer``, ``--without flat_floor`` and
``--without <foot>`` (``left``, ``right``)
switch the pieces off, which is how ``tools/s7_table.py`` makes the S7 table's columns.
"""
from __future__ import annotations

import shutil
import time
from pathlib import Path

import gtsam
import numpy as np
import pandas as pd

from ..errors import ConfigError, SolveError
from ..recording import ImuStream, Recording
from ..solution import Solution, solution_from_values
from ..solvers.marginals import QrMarginals
from .backbone import FootBackbone, WalkOptions
from .build import WalkResult, WalkSettings, build_walk, factor_counts, foot_imus, stance_speed_check, walk_options
from .magnetometer import inlier_factors


def solve_walk(rec: Recording, opt: WalkOptions | None = None, settings: WalkSettings | None = None,
               imus: dict[str, ImuStream] | None = None) -> WalkResult:
    """Smooth a walk: build every foot's backbone, the bounds between feet, solve with LM, marginals."""
    opt = opt or walk_options(rec)
    settings = settings or WalkSettings()
    ped = rec.config.pedestrian
    imus = imus if imus is not None else foot_imus(rec)
    names = [f.name for f in ped.feet] if settings.feet is None else list(settings.feet)
    unknown = sorted(set(names) - {f.name for f in ped.feet})
    if unknown or not names:
        raise ConfigError(f"feet {unknown or names} not in the dataset's pedestrian.feet {[f.name for f in ped.feet]}")
    t0 = time.perf_counter()
    wg = build_walk(rec, opt, settings, names, imus)
    graph, values, feet = wg.graph, wg.values, wg.feet
    core, mag_gauss = wg.core, wg.mag_gauss
    t_build = time.perf_counter() - t0
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(opt.max_iterations)
    params.setRelativeErrorTol(opt.relative_error_tol)
    lm = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    err0 = graph.error(values)
    result = lm.optimize()
    err1 = graph.error(result)
    t_solve = time.perf_counter() - t0 - t_build
    if not np.isfinite(err1):
        raise SolveError(f"the walk's smoother diverged (graph error {err1})")
    marg = None
    if settings.marginals:  # the magnetometer's inliers in full weight (magnetometer.inlier_factors)
        marg_graph = graph
        if mag_gauss.size():
            marg_graph = core
            marg_graph.push_back(inlier_factors(mag_gauss, result))
        marg = QrMarginals(marg_graph, result)
    sols = {name: _solution(fb, result, marg, rec) for name, fb in feet.items()}
    t_marg = time.perf_counter() - t0 - t_build - t_solve
    zupt_scale, reasons = stance_speed_check(feet, sols)
    for n, fb in feet.items():  # a closure the smoother could not meet: the model and the walk disagree
        if fb.closed:
            gap = float(np.linalg.norm(result.atPose3(fb.X(len(fb.kf.t_s) - 1)).translation() - result.atPose3(fb.X(0)).translation()))
            if gap > 3.0 * ped.closure_sigma_m:
                reasons.append(f"foot {n}: the walk is declared closed but its end stays {gap:.2f} m from its start "
                               f"({gap / ped.closure_sigma_m:.0f} times closure_sigma_m): the stance model does not fit "
                               "this walk (docs/pedestrian.md, Real walks)")
    if lm.iterations() >= opt.max_iterations:
        reasons.append(f"the smoother stopped at its iteration limit ({opt.max_iterations}) before converging")
    integrity = {"status": "degraded" if reasons else "ok", "reasons": reasons, "checks": [],
                 "zupt_noise_scale": zupt_scale}
    stats = {"keyframes": int(sum(len(fb.kf.t_s) for fb in feet.values())),
             "bias_nodes": int(sum(fb.n_bias for fb in feet.values())), "variables": int(result.size()),
             "lm_iterations": int(lm.iterations()), "outer_iterations": 1, "initial_error": float(err0),
             "final_error": float(err1), "factors": factor_counts(wg),
             "timings_s": {"build_s": t_build, "solve_s": t_solve, "marginals_s": t_marg},
             "stances": {n: len(fb.kf.stances) for n, fb in feet.items()}}
    return WalkResult(sols, {n: fb.kf for n, fb in feet.items()}, stats, integrity)


def _solution(fb: FootBackbone, values: gtsam.Values, marg: QrMarginals | None, rec: Recording) -> Solution:
    t_bias = fb.kf.t_s[0] + np.arange(fb.n_bias) * fb.opt.bias_interval_s
    return solution_from_values(rec.frame, fb.kf.t_s.copy(), values, fb.X, fb.V, fb.B, fb.n_bias, t_bias, marg,
                                method="walk")


def run_walk(rec: Recording, out_dir, options) -> tuple[Solution, dict]:
    """``fgnav run`` on a walk: smooth, write ``trajectory.csv`` (the first foot), ``trajectory_<foot>.csv``
    and ``stances_<foot>.csv`` per foot, ``summary.json``; returns the first foot's solution and the summary."""
    from ..io.atomic import atomic_path
    from ..io.outputs import write_solution
    from ..summary import run_summary

    t0 = time.perf_counter()
    without = set(options.without)
    names = [f.name for f in rec.config.pedestrian.feet if f.name not in without]
    if not names:
        raise ConfigError("--without leaves no foot to smooth")
    online = options.mode == "online"
    # online: no closure (it ties the last standstill to the first, marginalised by then)
    settings = WalkSettings(feet=tuple(names), closure="closure" not in without and not online,
                            foot_bound="foot_bound" not in without, magnetometer="magnetometer" not in without,
                            flat_floor="flat_floor" not in without)
    if online:
        from .online import run_walk_online

        res = run_walk_online(rec, walk_options(rec), settings, names, options.online)
    else:
        res = solve_walk(rec, walk_options(rec), settings)
    first = names[0]
    sol = res.solutions[first]
    for name, s in res.solutions.items():
        if name != first:  # the first foot's is trajectory.csv, copied below (its table formatted once)
            sol.tables[f"trajectory_{name}"] = s.navigation_table()
        iv = np.array(res.keyframes[name].stances, float).reshape(-1, 2)
        sol.tables[f"stances_{name}"] = pd.DataFrame({"t_start_s": iv[:, 0], "t_end_s": iv[:, 1], "duration_s": iv[:, 1] - iv[:, 0]})
    processing = time.perf_counter() - t0
    timings = {**res.stats["timings_s"], "total_s": processing}
    summary = run_summary(
        rec, options, mode=options.mode, gnss_used_t_s=None, gnss_epochs_used=0, alignment={},
        sections={"solver": {k: v for k, v in res.stats.items() if k not in ("timings_s", "factors")},
                  "factors": res.stats["factors"],
                  "pedestrian": {"feet": names, "closure": settings.closure and rec.config.pedestrian.closed_loop,
                                 "foot_bound": settings.foot_bound and len(names) == 2}},
        timings_s=timings, processing_s=processing, diagnostics=[], integrity=res.integrity)
    if out_dir is not None:
        write_solution(sol, out_dir, summary)
        out = Path(out_dir)
        with atomic_path(out / f"trajectory_{first}.csv") as tmp:
            shutil.copyfile(out / "trajectory.csv", tmp)
    return sol, summary
