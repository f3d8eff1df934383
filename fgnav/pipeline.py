"""The Python API behind ``fgnav run``: recording in, solution (and output folder) out."""
from __future__ import annotations

import logging
import time
import psutil

from . import __version__
from .evaluate import gnss_outages, gnss_withheld
from .graph.kinematic import KinematicProblem
from .graph.problem import Problem
from .integrity.batch import screen_recording, screening_summary, solve_checked
from .io.dataset import read_dataset
from .io.outputs import write_solution
from .options import RunOptions
from .recording import Recording
from .solution import Solution
from .solvers.batch import smooth

log = logging.getLogger("fgnav")


def run(dataset, out_dir=None, options: RunOptions | None = None, progress: bool | None = None) -> tuple[Solution, dict]:
    """Smooth a dataset (folder path or :class:`Recording`); write the outputs when ``out_dir`` is given.

    Returns ``(solution, summary)``; ``summary`` is what ``summary.json`` holds.
    """
    options = options or RunOptions()
    progress = options.progress if progress is None else progress
    if options.mode == "online":  # replay as a stream through the fixed-lag smoother (issue 6)
        from .integrity.batch import check_conventions
        from .online import run_online
        rec = dataset if isinstance(dataset, Recording) else read_dataset(dataset, with_truth=False)
        check_conventions(rec, options)
        return run_online(rec, out_dir, options, progress)
    t_start = time.perf_counter()
    rec = dataset if isinstance(dataset, Recording) else read_dataset(dataset, with_truth=False)
    t_read = time.perf_counter()
    rec_used, screening = screen_recording(rec, options)  # GNSS slips and gross errors, before the solve
    t_build = 0.0

    def solve(r):
        nonlocal t_build
        tb = time.perf_counter()
        problem = Problem(r, options) if r.imu is not None else KinematicProblem(r, options)  # no IMU: docs/ranges.md
        t_build += time.perf_counter() - tb
        return smooth(problem, progress=progress), problem

    sol, problem, integrity = solve_checked(rec_used, options, solve, screening, rec)
    t_done = time.perf_counter()
    duration = rec.t_end_s - rec.t_start_s
    processing = t_done - t_read
    sol.stats["timings_s"].update(read_s=t_read - t_start, build_s=t_build, total_s=t_done - t_start)
    summary = {
        "fgnav_version": __version__,
        "dataset": {"name": rec.config.name, "source": rec.source, "t_start_s": rec.t_start_s,
                    "t_end_s": rec.t_end_s, "duration_s": duration, "imu_samples": 0 if rec.imu is None else len(rec.imu),
                    "gnss_epochs_total": 0 if rec.gnss is None else len(rec.gnss),
                    "gnss_epochs_used": 0 if problem.gnss is None else len(problem.gnss.gd.t_s)},
        "origin": {"lat_deg": rec.frame.lat0_deg, "lon_deg": rec.frame.lon0_deg, "h_m": rec.frame.h0_m},
        "mode": options.mode,
        "options": options.model_dump(mode="json"),
        "alignment": sol.alignment,
        "solver": {k: v for k, v in sol.stats.items() if k != "timings_s" and k != "factors"},
        "factors": sol.stats["factors"],
        "timings_s": sol.stats["timings_s"],
        "real_time_factor": duration / processing if processing > 0 else None,
        "peak_memory_mb": psutil.Process().memory_info().rss / 2**20,
        "gnss_withheld": gnss_withheld(options, rec.t_end_s),  # --outage spans and --without gnss --after T
        "gnss_outages": [] if problem.gnss is None else [list(o) for o in gnss_outages(problem.gnss.gd.t_s, t_end_s=rec.t_end_s)],
        "diagnostics": sol.diagnostics,
        "notes": list(rec.notes),
        "integrity": integrity.as_dict(),
        "input": screening_summary(screening),
    }
    summary.setdefault("input", {})["dropped_rows"] = list(rec.input_report)  # docs/dataset-format.md, bad rows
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

