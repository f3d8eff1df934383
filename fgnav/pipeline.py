"""The Python API behind ``fgnav run``: recording in, solution (and output folder) out."""
from __future__ import annotations

import logging
import time

from .calibration import solution_tables as calibration_tables
from .graph.gauge import refuse_online
from .graph.kinematic import KinematicProblem
from .graph.problem import Problem
from .integrity.batch import screen_recording, screening_summary, solve_checked
from .io.dataset import read_dataset
from .io.outputs import write_solution
from .options import RunOptions
from .recording import Recording
from .second_imu import bodies_summary
from .solution import Solution
from .solvers.batch import smooth
from .summary import run_summary

log = logging.getLogger("fgnav")


def run(dataset, out_dir=None, options: RunOptions | None = None, progress: bool | None = None) -> tuple[Solution, dict]:
    """Smooth a dataset (folder path or :class:`Recording`); write the outputs when ``out_dir`` is given.

    Returns ``(solution, summary)``; ``summary`` is what ``summary.json`` holds.
    """
    options = options or RunOptions()
    progress = options.progress if progress is None else progress
    t_start = time.perf_counter()
    rec = dataset if isinstance(dataset, Recording) else read_dataset(dataset, with_truth=False)
    if rec.config.pedestrian is not None:  # foot-mounted IMUs: the walk smoother, offline or online (docs/pedestrian.md)
        from .pedestrian.walk import run_walk
        return run_walk(rec, out_dir, options)
    if options.mode == "online":  # replay as a stream through the fixed-lag smoother (docs/online.md)
        from .integrity.batch import check_conventions
        from .online import run_online
        check_conventions(rec, options)
        refuse_online(rec, options)  # VIO without GNSS: offline only (fgnav/graph/gauge.py)
        return run_online(rec, out_dir, options, progress)
    t_read = time.perf_counter()
    rec_used, screening = screen_recording(rec, options)  # GNSS slips and gross errors, before the solve
    t_build = 0.0

    def solve(r, opt):  # opt: the run's options, or a copy with calibrated noise (fgnav/noise/)
        nonlocal t_build
        tb = time.perf_counter()
        problem = Problem(r, opt) if r.imu is not None else KinematicProblem(r, opt)  # no IMU: docs/ranges.md
        t_build += time.perf_counter() - tb
        return smooth(problem, progress=progress, reports=(calibration_tables,)), problem

    sol, problem, integrity = solve_checked(rec_used, options, solve, screening, rec)
    t_done = time.perf_counter()
    processing = t_done - t_read
    sol.stats["timings_s"].update(read_s=t_read - t_start, build_s=t_build, total_s=t_done - t_start)
    summary = run_summary(
        rec, options, mode=options.mode, gnss_used_t_s=None if problem.gnss is None else problem.gnss.gd.t_s,
        gnss_epochs_used=0 if problem.gnss is None else len(problem.gnss.gd.t_s), alignment=sol.alignment,
        sections={"solver": {k: v for k, v in sol.stats.items() if k != "timings_s" and k != "factors"},
                  "factors": sol.stats["factors"]},
        timings_s=sol.stats["timings_s"], processing_s=processing, diagnostics=sol.diagnostics,
        integrity=integrity.as_dict(), screening=screening_summary(screening))
    if rec.config.second_imu is not None:  # both IMU bodies and their output files (docs/multi-imu.md)
        summary["bodies"] = bodies_summary(rec.config)
    if out_dir is not None:
        write_solution(sol, out_dir, summary)
    return sol, summary


def periodic_outages(t0: float, t1: float, every_s: float, duration_s: float, first_s: float | None = None) -> list[tuple[float, float]]:
    """``(start, duration)`` outages of ``duration_s`` every ``every_s`` seconds within ``[t0, t1]``.

    The first starts at ``first_s`` (default: ``t0 + every_s``) so the solution is converged first.
    """
    start = t0 + every_s if first_s is None else first_s
    out = []
    while start + duration_s <= t1:
        out.append((start, duration_s))
        start += every_s
    return out

