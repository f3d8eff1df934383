"""Validated reading of one CSV stream: columns, numbers, finiteness, time order, rate.

Every problem is a :class:`~fgnav.errors.DataError` naming the file, the 1-based line (the header is
line 1) and the column, or a logged warning that says the same.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DataError

log = logging.getLogger("fgnav")

#: columns whose names suggest a unit fgnav does not use, with the hint to give
_UNIT_HINTS = {
    "_dps": "angular rate must be in rad/s (column names end in _radps)",
    "_degps": "angular rate must be in rad/s (column names end in _radps)",
    "_g": "specific force must be in m/s^2 (column names end in _mps2)",
    "_deg": "angles here must be in the unit the column name states",
    "_ms": "times must be in seconds in t_s",
}


@dataclass(frozen=True)
class TableSpec:
    """What one CSV stream must look like.

    Attributes
    ----------
    required : tuple of str
        Columns that must be present (the first is the time column ``t_s``).
    optional_groups : tuple of tuple of str
        Column groups that may be present; within a group, the first name decides and the others
        are then required too (e.g. ``("ve_mps", "vn_mps", "sigma_v_mps")``).
    optional : tuple of str
        Single optional columns.
    """

    required: tuple[str, ...]
    optional_groups: tuple[tuple[str, ...], ...] = ()
    optional: tuple[str, ...] = ()
    integer_columns: tuple[str, ...] = field(default=())
    #: False for streams with several rows per epoch (ranges to several beacons): times must then
    #: only never decrease
    strictly_increasing: bool = True

    @property
    def known(self) -> set[str]:
        names = set(self.required) | set(self.optional)
        for g in self.optional_groups:
            names |= set(g)
        return names


def _hint_for(name: str) -> str:
    for suffix, hint in _UNIT_HINTS.items():
        if name.endswith(suffix):
            return f" ({hint})"
    return ""


def read_table(path, spec: TableSpec, stream: str) -> dict[str, np.ndarray]:
    """Read a CSV file and check it against ``spec``.

    Parameters
    ----------
    path : path-like
        CSV file with a header row.
    spec : TableSpec
        Expected columns.
    stream : str
        Name of the stream for messages (``"imu"``, ``"gnss"``, ...).

    Returns
    -------
    dict of str to ndarray
        One float array per present column (integers for ``spec.integer_columns``).

    Raises
    ------
    DataError
        Missing file, empty file, missing or unknown columns, non-numeric, NaN or infinite values,
        times not strictly increasing or duplicated.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, f"{stream} file not found")
    try:
        df = pd.read_csv(path, skipinitialspace=True, comment=None)
    except pd.errors.EmptyDataError:
        raise DataError(path, f"{stream} file is empty (expected a header row with {', '.join(spec.required)})") from None
    except pd.errors.ParserError as exc:
        raise DataError(path, f"not a valid CSV file: {exc}") from None
    df.columns = [str(c).strip() for c in df.columns]

    cols = list(df.columns)
    dup = sorted({c for c in cols if cols.count(c) > 1})
    if dup:
        raise DataError(path, f"duplicated column(s) {dup} in the header", line=1)
    missing = [c for c in spec.required if c not in cols]
    unknown = [c for c in cols if c not in spec.known]
    if missing or unknown:
        parts = []
        if missing:
            parts.append(f"missing required column(s) {missing}; expected {list(spec.required)}")
        if unknown:
            hints = "".join(_hint_for(c) for c in unknown)
            parts.append(f"unknown column(s) {unknown}{hints}; allowed columns are {sorted(spec.known)}")
        raise DataError(path, "; ".join(parts), line=1)
    for group in spec.optional_groups:
        present = [c for c in group if c in cols]
        if present and len(present) < len(group) and group[0] in present:
            absent = [c for c in group if c not in cols]
            raise DataError(path, f"column(s) {present} need {absent} as well", line=1)
        if present and group[0] not in present:
            raise DataError(path, f"column(s) {present} given without {group[0]}", line=1)
    if len(df) == 0:
        raise DataError(path, f"{stream} file has a header but no data rows")

    out: dict[str, np.ndarray] = {}
    for c in cols:
        s = df[c]
        if not pd.api.types.is_numeric_dtype(s.dtype):
            num = pd.to_numeric(s, errors="coerce")
            bad = np.flatnonzero(num.isna().to_numpy() & s.notna().to_numpy())
            if len(bad):
                i = int(bad[0])
                raise DataError(path, f"value {s.iloc[i]!r} is not a number", line=i + 2, field=c)
            s = num
        a = s.to_numpy(dtype=float)
        nonfinite = np.flatnonzero(~np.isfinite(a))
        if len(nonfinite):
            i = int(nonfinite[0])
            what = "empty or NaN" if np.isnan(a[i]) else "infinite"
            more = f" ({len(nonfinite)} such values in this column)" if len(nonfinite) > 1 else ""
            raise DataError(path, f"value is {what}{more}", line=i + 2, field=c)
        if c in spec.integer_columns:
            if np.any(a != np.round(a)):
                i = int(np.flatnonzero(a != np.round(a))[0])
                raise DataError(path, f"value {a[i]} must be an integer", line=i + 2, field=c)
            a = a.astype(np.int64)
        out[c] = a

    t = out[spec.required[0]]
    d = np.diff(t)
    back = np.flatnonzero(d < 0)
    if len(back):
        i = int(back[0]) + 1
        raise DataError(
            path, f"time goes backwards: {float(t[i])!r} after {float(t[i - 1])!r} (times must {'strictly increase' if spec.strictly_increasing else 'not decrease'})",
            line=i + 2, field=spec.required[0],
        )
    same = np.flatnonzero(d == 0) if spec.strictly_increasing else np.empty(0, int)
    if len(same):
        i = int(same[0]) + 1
        raise DataError(
            path, f"duplicated time stamp {float(t[i])!r} (also on line {i + 1}; {len(same)} duplicate(s) in all)",
            line=i + 2, field=spec.required[0],
        )
    return out


def check_positive(path, tab: dict, cols, hint: str = "") -> None:
    """Raise a :class:`DataError` naming the line and field of the first value <= 0 in any of ``cols``
    present in ``tab`` (sigmas: a zero sigma claims a perfect measurement)."""
    for c in cols:
        if c in tab:
            bad = np.flatnonzero(tab[c] <= 0)
            if len(bad):
                i = int(bad[0])
                raise DataError(path, f"sigma must be positive, got {tab[c][i]}{hint}", line=i + 2, field=c)


def check_rate(path, t_s: np.ndarray, rate_hz: float, stream: str, tolerance: float = 0.1) -> list[str]:
    """Compare the sampling of ``t_s`` with a declared rate.

    Raises :class:`DataError` when the median interval differs from ``1/rate_hz`` by more than
    ``tolerance`` (relative).  Returns warnings (also logged) for gaps longer than five nominal
    periods, with the line of the first sample after each gap.
    """
    notes: list[str] = []
    if len(t_s) < 2:
        return notes
    d = np.diff(t_s)
    nominal = 1.0 / rate_hz
    med = float(np.median(d))
    if abs(med / nominal - 1.0) > tolerance:
        raise DataError(
            path,
            f"{stream} samples are {1.0 / med:.6g} Hz apart (median interval {med:.6g} s) but rate_hz declares "
            f"{rate_hz:g} Hz; fix rate_hz in dataset.yaml or the time column",
            field="t_s",
        )
    gaps = np.flatnonzero(d > 5.0 * nominal)
    if len(gaps):
        first = ", ".join(f"{d[i]:.3g} s before line {i + 3}" for i in gaps[:3])
        msg = f"{path}: {len(gaps)} gap(s) longer than 5 sample periods in {stream} data: {first}" + (
            ", ..." if len(gaps) > 3 else ""
        )
        log.warning(msg)
        notes.append(msg)
    return notes
