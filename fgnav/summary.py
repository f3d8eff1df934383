"""The ``summary.json`` of a run, built one way for the offline smoother and the online replay.

Memory is reported as the process's *peak* resident set size (``getrusage``'s ``ru_maxrss``: the most
the process ever held, interpreter, libraries and recording included), under ``peak_memory_mb``, with
``memory_measure`` saying so; the online mode's per-update ``rss_mb`` column (``latency.csv``) is the
current RSS at that update, which is what its memory slope is read from (docs/online.md).
"""
from __future__ import annotations

import resource
import sys

from . import __version__
from .evaluate import gnss_outages, gnss_withheld
from .options import RunOptions
from .recording import Recording

#: what ``peak_memory_mb`` measures (written next to it)
MEMORY_MEASURE = "peak resident set size of the process (getrusage ru_maxrss)"


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far [MiB] (``ru_maxrss`` is KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024.0


def run_summary(rec: Recording, options: RunOptions, *, mode: str, gnss_used_t_s, gnss_epochs_used: int, alignment: dict,
                sections: dict, timings_s: dict, processing_s: float, diagnostics: list, integrity: dict | None = None,
                screening: dict | None = None) -> dict:
    """What ``summary.json`` holds.

    Parameters
    ----------
    gnss_used_t_s : array or None
        Times of the GNSS epochs the run used (the outages are read from them); None without GNSS.
    sections : dict
        The mode's own sections, in order (``solver`` and ``factors`` offline; ``solver`` and ``online``
        online).
    processing_s : float
        Wall time from the data read to the solution (the real-time factor's denominator).
    integrity, screening : dict, optional
        The ``integrity`` block (docs/integrity.md) and the GNSS screening's part of ``input``.
    """
    duration = rec.t_end_s - rec.t_start_s
    return {
        "fgnav_version": __version__,
        "dataset": {"name": rec.config.name, "source": rec.source, "t_start_s": rec.t_start_s, "t_end_s": rec.t_end_s,
                    "duration_s": duration, "imu_samples": 0 if rec.imu is None else len(rec.imu),
                    "gnss_epochs_total": 0 if rec.gnss is None else len(rec.gnss),
                    "gnss_epochs_used": int(gnss_epochs_used)},
        "origin": {"lat_deg": rec.frame.lat0_deg, "lon_deg": rec.frame.lon0_deg, "h_m": rec.frame.h0_m},
        "mode": mode,
        "options": options.model_dump(mode="json"),
        "alignment": alignment,
        **sections,
        "timings_s": timings_s,
        "real_time_factor": duration / processing_s if processing_s > 0 else None,
        "peak_memory_mb": peak_rss_mb(),
        "memory_measure": MEMORY_MEASURE,
        "gnss_withheld": gnss_withheld(options, rec.t_end_s),  # --outage spans and --without gnss --after T
        "gnss_outages": [] if gnss_used_t_s is None else [list(o) for o in gnss_outages(gnss_used_t_s, t_end_s=rec.t_end_s)],
        "diagnostics": diagnostics,
        "notes": list(rec.notes),
        "integrity": integrity,
        # bad rows dropped by the readers (docs/dataset-format.md), GNSS epochs rejected before the solve
        "input": {**(screening or {}), "dropped_rows": list(rec.input_report)},
    }
