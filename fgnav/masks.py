"""Runs of a boolean mask: the stretches where a per-sample condition holds (stops, stances, rejected epochs)."""
from __future__ import annotations

import numpy as np


def true_runs(mask) -> list[tuple[int, int]]:
    """``(start, stop)`` index ranges (stop exclusive) where a boolean array is true."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(mask, int), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))
