"""``OUT/residuals.csv``: every measurement's normalised residual and robust weight, from every block.

Built from the blocks' output tables (``SensorBlock.tables``), with no new interface: a table whose
file stem ends in ``_residuals`` contributes in one of two layouts.

- long: columns ``t_s, sensor, residual_sigma, weight`` (and optionally ``dof``): one row per
  measurement, taken as it is (ranges, wheel odometry);
- wide (the GNSS layout): per group ``g``, component columns ``<g>_<c>_sigma`` and a weight column
  ``<g>_weight``; one row per epoch and group, the residual being the norm of the finite components
  (``dof`` of them) -- the quantity the group's robust weight was computed from.  The sensor is the
  table's stem prefix and the group, e.g. ``gnss_pos``;
- narrow (odometer, NHC, carrier phases): one ``weight`` column and component columns ``<c>_sigma``
  (``residual_sigma``, ``lateral_sigma``, ...); the sensor is the stem prefix (``odometer``, ``nhc``).
  Columns that are sigmas rather than residuals (``sigma_*``) and norms (``*_norm_sigma``) are not
  components.

Columns of the result: ``t_s`` [s], ``sensor``, ``residual_sigma`` (whitened residual: signed for a
scalar, the norm for a vector), ``dof``, ``weight`` (the IRLS weight in [0, 1]: near 0 marks an
outlier), sorted by time.
"""
from __future__ import annotations

import re

import numpy as np
import pandas as pd

COLUMNS = ["t_s", "sensor", "residual_sigma", "dof", "weight"]
_WIDE = re.compile(r"^(?P<g>[a-z0-9]+)_(?P<c>[a-z0-9]+)_sigma$")


def _long(table: pd.DataFrame) -> pd.DataFrame:
    out = table[["t_s", "sensor", "residual_sigma", "weight"]].copy()
    out["dof"] = table["dof"] if "dof" in table else 1
    if "used" in table:
        out = out[table["used"].astype(bool).to_numpy()]
    return out


def _wide(stem: str, table: pd.DataFrame) -> list[pd.DataFrame]:
    groups: dict[str, list[str]] = {}
    for c in table.columns:
        m = _WIDE.match(str(c))
        if m and f"{m['g']}_weight" in table:
            groups.setdefault(m["g"], []).append(c)
    out = []
    prefix = stem[: -len("_residuals")]
    for g, cols in groups.items():
        comp = table[cols].to_numpy(float)
        fin = np.isfinite(comp)
        dof = fin.sum(axis=1)
        keep = dof > 0
        if len(cols) == 1:
            val = comp[:, 0]
        else:
            val = np.sqrt(np.nansum(np.where(fin, comp, 0.0) ** 2, axis=1))
        out.append(pd.DataFrame({"t_s": table["t_s"].to_numpy(float)[keep], "sensor": f"{prefix}_{g}",
                                 "residual_sigma": val[keep], "dof": dof[keep],
                                 "weight": table[f"{g}_weight"].to_numpy(float)[keep]}))
    return out


def _narrow(stem: str, table: pd.DataFrame) -> list[pd.DataFrame]:
    cols = [c for c in table.columns if str(c).endswith("_sigma") and not str(c).startswith("sigma_")
            and "norm" not in str(c)]
    if "weight" not in table or not cols:
        return []
    comp = table[cols].to_numpy(float)
    fin = np.isfinite(comp)
    dof = fin.sum(axis=1)
    keep = dof > 0
    val = comp[:, 0] if len(cols) == 1 else np.sqrt(np.nansum(np.where(fin, comp, 0.0) ** 2, axis=1))
    return [pd.DataFrame({"t_s": table["t_s"].to_numpy(float)[keep], "sensor": stem[: -len("_residuals")],
                          "residual_sigma": val[keep], "dof": dof[keep], "weight": table["weight"].to_numpy(float)[keep]})]


def collect_residuals(tables: dict[str, pd.DataFrame]) -> pd.DataFrame | None:
    """The ``residuals.csv`` table from a solution's tables, or None when no block reports residuals."""
    parts = []
    for stem, t in tables.items():
        if not stem.endswith("_residuals") or not isinstance(t, pd.DataFrame) or "t_s" not in t:
            continue
        if {"sensor", "residual_sigma", "weight"} <= set(t.columns):
            parts.append(_long(t))
        else:
            parts += _wide(stem, t) or _narrow(stem, t)
    parts = [p for p in parts if len(p)]
    if not parts:
        return None
    out = pd.concat(parts, ignore_index=True)[COLUMNS]
    return out.sort_values(["t_s", "sensor"], kind="stable").reset_index(drop=True)
