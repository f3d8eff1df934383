"""The quality-control report of a run (``fgnav report OUT``, ``fgnav run ... --report``): one
self-contained HTML page, ``OUT/report.html``, built from the run folder's tables only (docs/report.md).

    from fgnav.report.html import build_report
    path, info = build_report("out/car-s1", tolerance_h_m=0.1)
"""
from __future__ import annotations

import time
from pathlib import Path

from . import analysis as an
from .folder import read_run_folder
from .page import render, write_page
from .sections_nav import accuracy_section, plan_section, separation_section, summary_section, truth_section
from .sections_sensors import calibration_section, sensors_section

REPORT_NAME = "report.html"

ABSENT_FORWARD = ("This run folder has no causal solution (trajectory_forward.csv or, from the online mode, "
                  "trajectory_filtered.csv). Run again with 'fgnav run DATASET --out OUT --report': it runs the "
                  "error-state EKF on the same problem and writes trajectory_forward.csv.")


def build_report(out_dir, tolerance_h_m: float | None = None, truth=None, dataset=None,
                 path: Path | None = None, shown_as=None) -> tuple[Path, dict]:
    """Write ``report.html`` into ``out_dir`` (or ``path``); returns ``(path, info)`` with ``seconds``,
    ``bytes`` and per-section ``levels``.  ``shown_as``: the folder name the page shows (the final
    ``--out`` when ``out_dir`` is the staging folder of a run's output transaction)."""
    t0 = time.perf_counter()
    rf = read_run_folder(out_dir, dataset=dataset, truth=truth)
    acc = an.accuracy(rf.traj)
    sep = an.separation(rf.forward, rf.traj) if rf.forward is not None else None
    if sep is not None and sep.matched == 0:
        sep = None
    sensors, sensor_warnings = sensors_section(rf)
    truth = truth_section(rf)
    if truth.level == "warn":  # errors against a reference outside their sigmas: the summary says so
        sensor_warnings = [*sensor_warnings, f"against truth: {truth.verdict}"]
    secs = [summary_section(rf, acc, tolerance_h_m, sep, sensor_warnings), plan_section(rf, acc),
            accuracy_section(rf, acc), separation_section(rf, sep, ABSENT_FORWARD), sensors, calibration_section(rf),
            truth]
    name = rf.summary.get("dataset", {}).get("name", Path(out_dir).name)
    text = render(f"fgnav quality-control report: {name}", f"run folder {Path(shown_as or out_dir).resolve()}", secs,
                  footer=f"fgnav report; tables read from {Path(out_dir).resolve()}")
    dest = Path(path) if path is not None else Path(out_dir) / REPORT_NAME
    write_page(dest, text)
    seconds = time.perf_counter() - t0
    return dest, {"seconds": seconds, "bytes": dest.stat().st_size,
                  "levels": {s.key: s.level for s in secs}, "verdicts": {s.key: s.verdict for s in secs},
                  "separation": None if sep is None else {"share_all_axes": sep.share_all_axes,
                                                          "flagged_epochs": int(sep.flagged["t_s"].nunique()),
                                                          "matched": sep.matched}}
