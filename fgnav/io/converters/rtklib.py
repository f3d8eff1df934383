"""Parsers for RTKLIB solution files (``.pos``) and rtklibexplorer's raw IMU log.

RTKLIB's solution format (``lat/lon/height``) is a text table: header lines start with ``%``,
the last of them names the columns, e.g.::

    %  GPST            latitude(deg) longitude(deg) height(m) Q ns sdn(m) sde(m) sdu(m) sdne(m) ...
    2025/07/08 19:34:18.499 40.0966268 -105.1474483 1601.4740000 1 21 0.0099 0.0099 0.0100 ...

Columns are looked up **by name** from that header (RTKLIB writes north before east: ``sdn sde``
and ``vn ve``), never by position, so files with extra or missing optional columns read right.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from ...errors import DataError
from .timing import GPS_EPOCH_UNIX_S, WEEK_S, gps_leap_seconds, gpst_to_week_tow

#: RTKLIB column labels (units stripped) -> fgnav column names
_POS_COLUMNS = {
    "latitude": "lat_deg", "longitude": "lon_deg", "height": "h_m", "q": "Q", "ns": "ns",
    "sdn": "sdn_m", "sde": "sde_m", "sdu": "sdu_m", "sdne": "sdne_m", "sdeu": "sdeu_m", "sdun": "sdun_m",
    "age": "age_s", "ratio": "ratio",
    "vn": "vn_mps", "ve": "ve_mps", "vu": "vu_mps",
    "sdvn": "sdvn_mps", "sdve": "sdve_mps", "sdvu": "sdvu_mps",
    "sdvne": "sdvne_mps", "sdveu": "sdveu_mps", "sdvun": "sdvun_mps",
}
#: the order RTKLIB writes when no column header is present
_DEFAULT_ORDER = ("latitude", "longitude", "height", "q", "ns", "sdn", "sde", "sdu", "sdne", "sdeu", "sdun",
                  "age", "ratio", "vn", "ve", "vu", "sdvn", "sdve", "sdvu", "sdvne", "sdveu", "sdvun")
_TIME_SYSTEMS = ("GPST", "UTC", "JST")


def _label(tok: str) -> str:
    return re.sub(r"\(.*\)$", "", tok).strip().lower()


def read_rtklib_pos(path) -> pd.DataFrame:
    """Read an RTKLIB solution file in ``lat/lon/height`` format.

    Parameters
    ----------
    path : path-like
        ``.pos`` file.  Time may be calendar (``YYYY/MM/DD HH:MM:SS.sss``) or ``week tow``, in
        GPST, UTC or JST (as the column header says); positions in decimal degrees.

    Returns
    -------
    pandas.DataFrame
        Columns ``week`` (GPS week), ``tow_s`` (GPS seconds of week [s]), ``t_gps_s`` (GPS
        seconds since the start of the first epoch's week: continuous across a week rollover),
        then, as present in the file: ``lat_deg, lon_deg`` (WGS84), ``h_m`` (height as RTKLIB
        wrote it, see ``attrs['height']``), ``Q`` (1 fix, 2 float, 3 SBAS, 4 DGPS, 5 single,
        6 PPP), ``ns`` (satellites), ``sdn_m, sde_m, sdu_m`` (1-sigma north, east, up [m]),
        ``sdne_m, sdeu_m, sdun_m`` (RTKLIB's signed square roots of the covariances [m]),
        ``age_s, ratio``, ``vn_mps, ve_mps, vu_mps`` (velocity north, east, up [m/s]) and
        ``sdvn_mps, ...`` (their sigmas).  ``attrs``: ``time_system``, ``height``
        (``"ellipsoidal"``, ``"geodetic"`` or ``"unknown"``), ``warnings`` (list of str).

    Raises
    ------
    DataError
        No data, a malformed line (other than a truncated last line, which is dropped with a
        warning), ECEF/ENU or d:m:s solution formats, an unknown time system.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "RTKLIB solution file not found")
    warnings: list[str] = []
    labels: list[str] | None = None
    time_system = None
    height = "unknown"
    data: list[tuple[int, list[str]]] = []
    for lineno, raw in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        s = raw.strip()
        if not s:
            continue
        if s.startswith("%"):
            body = s[1:].strip()
            low = body.lower()
            if "height=" in low:
                height = "ellipsoidal" if "ellipsoidal" in low else ("geodetic" if "geodetic" in low else height)
            toks = body.split()
            if toks and toks[0] in _TIME_SYSTEMS and len(toks) > 1:
                rest = [_label(t) for t in toks[1:]]
                if any(r.startswith("x-ecef") or r.startswith("e-baseline") for r in rest):
                    raise DataError(path, "ECEF or ENU-baseline solution format: re-export with lat/lon/height", line=lineno)
                if "latitude" not in rest:
                    raise DataError(path, f"no latitude column in the header {body!r}", line=lineno)
                if any("d'" in t or "dms" in t.lower() for t in toks[1:3]):
                    raise DataError(path, "latitude/longitude in d:m:s: re-export in decimal degrees", line=lineno)
                time_system, labels = toks[0], rest
            continue
        data.append((lineno, s.split()))
    if not data:
        raise DataError(path, "no solution epochs in the file")
    if labels is None:
        warnings.append(f"{path.name}: no column header; assumed RTKLIB's default order and GPST")
        time_system, labels = "GPST", list(_DEFAULT_ORDER)
    unknown = [lb for lb in labels if lb not in _POS_COLUMNS]
    if unknown:
        warnings.append(f"{path.name}: column(s) {unknown} not known; kept under their RTKLIB names")

    calendar = "/" in data[0][1][0] or "-" in data[0][1][0][1:]
    ntime = 2
    ncol = ntime + len(labels)
    if len(data[-1][1]) != ncol and len(data) > 1:
        warnings.append(f"{path.name}: last line {data[-1][0]} is truncated ({len(data[-1][1])} of {ncol} fields); dropped")
        data = data[:-1]
    for lineno, f in data:
        if len(f) != ncol:
            raise DataError(path, f"expected {ncol} fields ({ntime} time + {len(labels)} columns), got {len(f)}", line=lineno)
    d0 = np.array([f[0] for _, f in data])
    d1 = np.array([f[1] for _, f in data])
    try:
        vals = np.array([[float(x) for x in f[ntime:]] for _, f in data])
    except ValueError:
        for lineno, f in data:
            for x, lb in zip(f[ntime:], labels, strict=False):
                try:
                    float(x)
                except ValueError:
                    raise DataError(path, f"value {x!r} is not a number", line=lineno, field=lb) from None
        raise
    if calendar:
        try:
            week, tow = gpst_to_week_tow(d0, d1)
        except ValueError as exc:
            raise DataError(path, str(exc), line=data[0][0]) from None
        if time_system in ("UTC", "JST"):
            # the calendar stamps are UTC (or UTC+9 h): shift onto GPS time with the leap seconds
            unix = (week * WEEK_S + tow) + GPS_EPOCH_UNIX_S - (9 * 3600.0 if time_system == "JST" else 0.0)
            gps = unix - GPS_EPOCH_UNIX_S + gps_leap_seconds(unix)
            week = np.floor(gps / WEEK_S).astype(np.int64)
            tow = gps - week * WEEK_S
    else:
        if time_system != "GPST":
            raise DataError(path, f"week/seconds-of-week stamps in {time_system}: only GPST is supported", line=data[0][0])
        week = d0.astype(float).astype(np.int64)
        tow = d1.astype(float)
    df = pd.DataFrame({"week": week, "tow_s": tow, "t_gps_s": (week - week[0]) * WEEK_S + tow})
    for j, lb in enumerate(labels):
        df[_POS_COLUMNS.get(lb, lb)] = vals[:, j]
    for c in ("Q", "ns"):
        if c in df:
            df[c] = df[c].round().astype(np.int64)
    t = df["t_gps_s"].to_numpy()
    back = np.flatnonzero(np.diff(t) <= 0)
    if len(back):
        i = int(back[0]) + 1
        raise DataError(path, f"epoch {t[i]:.3f} s does not follow {t[i - 1]:.3f} s (times must increase)", line=data[i][0])
    df.attrs.update(time_system=time_system, height=height, warnings=warnings)
    return df


def floor_sigmas(sigma, minimum: float) -> tuple[np.ndarray, int]:
    """Raise sigmas below ``minimum`` (zeros, RTKLIB's rounding of tiny values) to ``minimum``.

    Returns the floored array and how many values were raised.
    """
    s = np.asarray(sigma, dtype=float)
    low = ~(s >= minimum)
    return np.where(low, minimum, s), int(low.sum())


def read_rtklibexplorer_imu(path) -> tuple[pd.DataFrame, list[str]]:
    """Read rtklibexplorer's raw IMU log (``imu_*.csv``): 7 comma-separated columns, no header.

    Columns, as written by the logger (GNSS_IMU's ``convert_imu_file.py``): accelerometer x, y, z
    [g]; gyro x, y, z (in deg/s -- upstream's comment says rad/s but its code converts with
    ``deg2rad``; the converter checks the unit against the GNSS course rate); a time tag in
    milliseconds since the IMU powered up (not GPS time).

    Returns
    -------
    table : pandas.DataFrame
        Columns ``ax, ay, az`` (as logged, nominally g), ``gx, gy, gz`` (as logged), ``t_ms``.
    warnings : list of str
        Lines skipped (a non-numeric header line, a truncated last line).

    Raises
    ------
    DataError
        A malformed line inside the file, or time tags that do not increase.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "IMU file not found")
    rows = []
    warnings: list[str] = []
    lines = path.read_text(errors="replace").splitlines()
    for lineno, raw in enumerate(lines, start=1):
        s = raw.strip()
        if not s:
            continue
        f = s.split(",")
        try:
            v = [float(x) for x in f]
        except ValueError:
            if not rows:
                warnings.append(f"{path.name}: line {lineno} is not numeric (a header?); skipped")
                continue
            if lineno == len(lines):
                warnings.append(f"{path.name}: last line {lineno} is truncated; dropped")
                continue
            raise DataError(path, f"not a number in {s!r}", line=lineno) from None
        if len(v) != 7:
            if lineno == len(lines) and rows:
                warnings.append(f"{path.name}: last line {lineno} has {len(v)} of 7 fields; dropped")
                continue
            raise DataError(path, f"expected 7 fields (ax, ay, az, gx, gy, gz, t_ms), got {len(v)}", line=lineno)
        rows.append(v)
    if len(rows) < 2:
        raise DataError(path, "fewer than two IMU samples")
    a = np.array(rows)
    df = pd.DataFrame(a, columns=["ax", "ay", "az", "gx", "gy", "gz", "t_ms"])
    bad = np.flatnonzero(np.diff(df["t_ms"].to_numpy()) <= 0)
    if len(bad):
        raise DataError(path, f"time tag does not increase after sample {int(bad[0]) + 1} ({len(bad)} such place(s))",
                        field="t_ms")
    return df, warnings
