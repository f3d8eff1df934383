"""Relative-pose benchmark of Kümmerle et al. (2009), "On measuring the accuracy of SLAM algorithms".

A relation ``(t1, t2, x, y, z, roll, pitch, yaw)`` gives the true pose at ``t2`` in the frame of the
pose at ``t1`` (manually verified).  The metric compares the estimated relative pose with it:
``e = delta_est ⊖ delta_ref``; the translational error is ``|e_xy|`` [m] and the rotational error
``|e_yaw|`` [rad].  Reported as mean and standard deviation of the absolute and of the squared errors,
as in the paper.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError


@dataclass(frozen=True)
class Relations:
    """Benchmark relations (planar part): times [s] and ``(x_m, y_m, yaw_rad)`` of pose 2 in pose 1."""

    t1_s: np.ndarray
    t2_s: np.ndarray
    xyt: np.ndarray

    def __len__(self) -> int:
        return len(self.t1_s)


def read_relations(path) -> Relations:
    """Read a ``.relations`` file (8 numbers a line: t1 t2 x y z roll pitch yaw)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "relations file not found")
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        tok = s.split()
        if len(tok) != 8:
            raise DataError(path, f"expected 8 numbers (t1 t2 x y z roll pitch yaw), got {len(tok)}", line=lineno)
        try:
            rows.append([float(x) for x in tok])
        except ValueError as exc:
            raise DataError(path, str(exc), line=lineno) from None
    if not rows:
        raise DataError(path, "no relation in the file")
    a = np.array(rows)
    return Relations(a[:, 0], a[:, 1], a[:, [2, 3, 7]])


def _between(a, b):
    """``a^-1 b`` for planar poses ``(N, 3)``."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy, np.arctan2(np.sin(b[:, 2] - a[:, 2]), np.cos(b[:, 2] - a[:, 2]))])


def relative_errors(t_s: np.ndarray, xyt: np.ndarray, rel: Relations, tol_s: float = 1e-3) -> dict:
    """Kümmerle relative errors of a planar trajectory ``xyt`` (N, 3) at times ``t_s``.

    Relations whose times are not trajectory times (within ``tol_s``) are skipped and counted.

    Returns
    -------
    dict with ``n``, ``skipped``, ``trans_abs_mean_m``, ``trans_abs_std_m``, ``trans_sq_mean_m2``,
    ``trans_sq_std_m2``, ``rot_abs_mean_deg``, ``rot_abs_std_deg``, ``rot_sq_mean_deg2``, ``rot_sq_std_deg2``,
    and the per-relation errors ``trans_m``, ``rot_deg``.
    """
    t_s = np.asarray(t_s, float)

    def idx(t):
        i = np.clip(np.searchsorted(t_s, t), 1, len(t_s) - 1)
        j = np.where(np.abs(t_s[i - 1] - t) < np.abs(t_s[i] - t), i - 1, i)
        return j, np.abs(t_s[j] - t) <= tol_s

    i1, ok1 = idx(rel.t1_s)
    i2, ok2 = idx(rel.t2_s)
    ok = ok1 & ok2
    est = _between(xyt[i1[ok]], xyt[i2[ok]])
    e = _between(rel.xyt[ok], est)
    tr = np.hypot(e[:, 0], e[:, 1])
    rot = np.degrees(np.abs(e[:, 2]))
    return {
        "n": int(ok.sum()), "skipped": int((~ok).sum()),
        "trans_abs_mean_m": float(tr.mean()), "trans_abs_std_m": float(tr.std()),
        "trans_sq_mean_m2": float((tr**2).mean()), "trans_sq_std_m2": float((tr**2).std()),
        "rot_abs_mean_deg": float(rot.mean()), "rot_abs_std_deg": float(rot.std()),
        "rot_sq_mean_deg2": float((rot**2).mean()), "rot_sq_std_deg2": float((rot**2).std()),
        "trans_m": tr, "rot_deg": rot,
    }
