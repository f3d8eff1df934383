"""Offline mode: batch Levenberg-Marquardt over the whole recording, then marginal covariances.

The loop around LM ("outer iterations") rebuilds the linearised GNSS factors at the new estimate,
refreshes their robust weights and the gravity of every IMU interval, until none of these moves;
the solution is then a stationary point of the exact non-linear cost.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from ..alignment import alignment_diagnostics
from ..errors import UnderconstrainedError
from ..graph.problem import Problem
from ..solution import Solution
from .gtsam_errors import failing_key, is_indeterminant
from .marginals import QrMarginals

log = logging.getLogger("fgnav")

#: a report built from the solved problem while its marginals are at hand (they are not kept: they hold
#: the factorisation of the whole graph): ``fn(problem, values, marginals or None) ->
#: {table name: DataFrame}``, put into ``Solution.tables``.  The caller chooses them (the calibration
#: report, :func:`fgnav.calibration.solution_tables`, is built above the solver).
Report = Callable[[Problem, gtsam.Values, QrMarginals | None], dict]


def _tqdm(*args, **kwargs):
    """tqdm's progress bar, ``tqdm.auto``'s only when it is shown: that module imports asyncio (about
    10 MB and 0.1 s of CPU), which a run without a bar (``-q``, not a terminal) should not pay for."""
    if kwargs.get("disable"):
        from tqdm.std import tqdm
    else:
        from tqdm.auto import tqdm
    return tqdm(*args, **kwargs)


def diagnose_indeterminant(problem: Problem, exc: Exception) -> UnderconstrainedError:
    """Turn GTSAM's IndeterminantLinearSystemException into a message naming variable, time and sensors."""
    key = failing_key(exc)
    if key is None:
        return UnderconstrainedError(f"the graph is under-constrained ({str(exc).strip()})")
    kind, idx, t = problem.key_info(key)
    near = np.abs(problem.gnss.gd.t_s - t) if problem.gnss is not None else np.empty(0)  # no GNSS: docs/ranges.md
    n_gnss = int((near <= 10.0).sum())
    reasons = []
    if kind in ("pose", "velocity", "GNSS bias") and n_gnss == 0:
        gap = float(near.min()) if len(near) else float("inf")
        reasons.append(f"no GNSS epoch within 10 s (nearest {gap:.1f} s away)")
    if kind == "IMU bias":
        reasons.append("an IMU bias node constrained only by its process model; check the IMU noise settings")
    if not reasons:
        reasons.append("its information is numerically zero or negative (check sigmas and units)")
    sym = f"{chr(gtsam.Symbol(key).chr())}{idx}"
    return UnderconstrainedError(
        f"the graph does not determine the {kind} {sym} at t = {t:.3f} s: " + "; ".join(reasons),
        variable=sym, t_s=t,
    )


def levenberg_marquardt(problem: Problem, graph, values, opts, desc: str | None = None, progress=False):
    """Run LM to convergence; return ``(values, iterations, final_error)``.

    GTSAM's exceptions about singular systems are turned into :class:`UnderconstrainedError`.
    """
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(opts.max_iterations)
    params.setRelativeErrorTol(opts.relative_error_tol)
    params.setAbsoluteErrorTol(1e-9)
    try:
        opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
        bar = _tqdm(total=opts.max_iterations, desc=desc, leave=False, disable=not progress or desc is None, unit="it")
        prev = opt.error()
        for _ in range(opts.max_iterations):
            opt.iterate()
            bar.update(1)
            err = opt.error()
            if gtsam.checkConvergence(opts.relative_error_tol, 1e-9, 0.0, prev, err):
                break
            prev = err
        bar.close()
        return opt.values(), opt.iterations(), opt.error()
    except RuntimeError as exc:
        if is_indeterminant(exc):
            raise diagnose_indeterminant(problem, exc) from None
        raise


def gauss_newton_polish(graph, values, max_steps: int = 3, min_decrease: float = 1e-4):
    """Undamped Gauss-Newton steps, QR-factorised, after LM: ``(values, steps taken, cost of values)``.

    LM stops when a *damped* step no longer lowers the cost by ``relative_error_tol``; along a
    weakly observed direction (a GNSS receiver bias against the position with minutes of data) the
    damped step is tiny while the solution is still measurably off (0.34 m of position on a 240 s,
    10 Hz GNSS run, measured).  One GN step solves the linearised problem exactly; QR because the
    normal equations of short keyframe intervals are too poorly conditioned for Cholesky (the same
    reason as :class:`~fgnav.solvers.marginals.QrMarginals`).  A step is kept only if it lowers the
    cost; a system GN cannot solve leaves LM's answer as it is.
    """
    params = gtsam.GaussNewtonParams()
    params.setLinearSolverType("MULTIFRONTAL_QR")
    params.setMaxIterations(1)
    err = graph.error(values)
    for k in range(max_steps):
        try:
            opt = gtsam.GaussNewtonOptimizer(graph, values, params)
            opt.iterate()
        except RuntimeError as exc:  # indeterminate along some direction: LM's damping was needed
            if not is_indeterminant(exc):
                raise
            log.debug("Gauss-Newton polish skipped: %s", str(exc).strip().splitlines()[0])
            return values, k, err
        new = opt.values()
        new_err = graph.error(new)
        if not new_err < err:
            return values, k, err
        values, decrease, err = new, err - new_err, new_err
        if decrease < min_decrease:
            return values, k + 1, err
    return values, max_steps, err


def _linearization_change(old: list, new: list) -> float:
    """Largest move of any block's linearisation point, in measurement sigmas."""
    d = [float(np.max(np.linalg.norm(b - a, axis=-1))) for a, b in zip(old, new, strict=True)
         if a is not None and len(a)]
    return max(d, default=0.0)


def outer_loop(problem, values, opts, progress: bool = False):
    """LM to convergence, then the linearised factors rebuilt, the robust weights and the gravity of
    every IMU interval refreshed, until none of these moves (``opts.outer_tol_sigma``, weights by
    1e-3, gravity by 1e-6 m/s^2) or ``opts.max_outer_iterations`` passes.

    Returns ``(values, LM iterations, outer passes)``.  The batch smoother and the online start-up
    both solve this way.
    """
    iterations, outer = 0, 0
    lin = problem.linearization_point(values)
    for outer in range(1, opts.max_outer_iterations + 1):
        graph = problem.graph(values)
        values, its, err = levenberg_marquardt(problem, graph, values, opts, desc=f"smoothing (pass {outer})", progress=progress)
        iterations += its
        d_grav = problem.refresh_gravity(values)
        d_w = problem.update_weights(values)
        new = problem.linearization_point(values)
        d_lin = _linearization_change(lin, new)
        lin = new
        log.debug("outer %d: LM %d it, error %.6g, d_lin %.2e sigma, d_weight %.2e, d_gravity %.2e", outer, its, err, d_lin, d_w, d_grav)
        if d_lin < opts.outer_tol_sigma and d_w < 1e-3 and d_grav < 1e-6:
            break
    return values, iterations, outer


def smooth(problem: Problem, progress: bool = False, reports: Sequence[Report] = ()) -> Solution:
    """Full-trajectory smoothing of ``problem`` with marginal covariances of every state; ``reports``
    add their tables to the solution (:data:`Report`)."""
    opts = problem.opt.solver
    timings = {}
    t0 = time.perf_counter()

    bar = _tqdm(total=problem.K, desc="initialising", unit="kf", disable=not progress, leave=False)

    def window_progress(n, total):
        bar.update(n - bar.n)

    init = problem.initializer(progress=window_progress)  # each backbone brings its own
    values = init.run(lambda g, v: levenberg_marquardt(problem, g, v, opts)[0])
    bar.close()
    timings["initialisation_s"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    values, iterations, outer = outer_loop(problem, values, opts, progress=progress)
    graph = problem.graph(values)
    values, gn_steps, final_error = gauss_newton_polish(graph, values)
    timings["optimisation_s"] = time.perf_counter() - t1
    problem.solved_values = values  # the estimate the noise calibration linearises at (fgnav/noise/vce.py)

    t2 = time.perf_counter()
    sol = extract_solution(problem, graph, values, marginals=opts.marginals, progress=progress, reports=reports)
    timings["marginals_s"] = time.perf_counter() - t2
    # alignment check against the smoothed start, and the blocks' own messages (docs/baseline-and-alignment.md)
    sol.diagnostics += alignment_diagnostics(init.alignment, sol, problem.opt)
    for b in problem.blocks:
        sol.diagnostics += b.diagnostics(sol)
    sol.alignment = init.alignment.as_dict() if init.alignment else {}
    sol.stats.update(
        lm_iterations=iterations, outer_iterations=outer, gauss_newton_steps=gn_steps, final_error=float(final_error),
        keyframes=problem.K, bias_nodes=problem.J, factors=problem.factor_counts(),
        timings_s=timings, variables=int(values.size()), initialisation=init.choice.as_dict(),
    )
    return sol


def extract_solution(problem: Problem, graph, values, marginals: bool = True, progress: bool = False,
                     reports: Sequence[Report] = ()) -> Solution:
    """Read estimates (and marginal covariances) out of GTSAM values into a :class:`Solution`, with the
    blocks' tables and those of ``reports`` (:data:`Report`)."""
    K, J = problem.K, problem.J
    poses = [values.atPose3(X(i)) for i in range(K)]
    R_wb = np.array([p.rotation().matrix() for p in poses])
    p_w = np.array([p.translation() for p in poses])
    v_w = np.array([values.atVector(V(i)) for i in range(K)])
    bias = np.array([values.atConstantBias(B(j)).vector() for j in range(J)]).reshape(J, 6)  # J = 0 without IMU
    P_pose = P_vel = P_bias = None
    mg = None
    if marginals:
        try:
            mg = QrMarginals(graph, values)
            it = _tqdm(range(K), desc="covariances", unit="kf", disable=not progress, leave=False)
            P_pose = np.empty((K, 6, 6))
            P_vel = np.empty((K, 3, 3))
            for i in it:
                P_pose[i] = mg.covariance(X(i))
                P_vel[i] = mg.covariance(V(i))
            P_bias = np.array([mg.covariance(B(j)) for j in range(J)]).reshape(J, 6, 6)
            tables = {}
            for b in problem.blocks:
                tables.update(b.tables(values, mg))
            for report in reports:
                tables.update(report(problem, values, mg))
        except RuntimeError as exc:
            if is_indeterminant(exc):
                raise diagnose_indeterminant(problem, exc) from None
            raise
    else:
        tables = {}
        for b in problem.blocks:
            tables.update(b.tables(values, None))
        for report in reports:
            tables.update(report(problem, values, None))
    sol = Solution(problem.frame, problem.t_kf.copy(), R_wb, p_w, v_w, P_pose, P_vel, problem.t_node.copy(), bias, P_bias)
    sol.tables = tables
    return sol
