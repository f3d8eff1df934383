"""A generic IMU table (CSV) with its mapping in YAML: which column is which axis, units, time unit and
axis convention, so that a table such as ``time_ns,gx,gy,gz,ax,ay,az`` in deg/s and g on FRD axes needs
a few lines of YAML instead of a script::

    time: {column: time_ns, unit: ns}
    gyro: {columns: [gx, gy, gz], unit: deg/s}
    accel: {columns: [ax, ay, az], unit: g}
    axes: FRD

Keys (``ImuTableMapping``): ``time`` (``column``; ``unit`` s, ms, us, ns or ``gps_tow_s``, GPS seconds
of week, with an optional ``week_column``; ``offset_s`` added), ``gyro`` / ``accel`` (``columns`` by
header name, or 0-based indices with ``header: false``; ``unit`` rad/s, deg/s, rad, deg for the gyro and
m/s^2, g, m/s for the accelerometer -- rad, deg and m/s are increments over the sample interval, which
must then be both), ``axes`` (letters F/B/L/R/U/D for the sensor's x, y, z in the body, e.g. FLU, FRD,
RFU, or a 3x3 rotation ``R_bs``), ``delimiter`` (default ``,``), ``header``, ``g_mps2`` (the value of
1 g, default 9.80665), ``rate_hz`` (default: from the median interval), and for the dataset ``name``,
``origin``, ``noise`` (``dataset.yaml``'s ``imu.noise``; default: assumed consumer MEMS, reported).

Time: an absolute clock (a first stamp above 1e6 s, e.g. Unix time) is shifted by ``T0``, the first
stamp floored to a whole second, which is reported; GPS seconds of week are kept as they are (the time
base of the GNSS converters, so that ``fgnav convert nmea/ubx/rtklib-pos`` can join the same folder).
Repeated rows (a logger writing a sample twice) and repeated stamps are dropped and counted.
"""
from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ...config import IMU_ACCEL_UNITS, IMU_GYRO_UNITS, IMU_TIME_UNITS
from ...errors import ConfigError, DataError
from ...transform import axes_to_R_bs
from ..converters.report import ConversionReport
from ..converters.timing import WEEK_S
from .common import ASSUMED_MEMS_NOISE, finish

G0_MPS2 = 9.80665
#: the report's name of the clock shift (t_s = table time + offset, offset = -T0)
TABLE_CLOCK = "table clock [s] -> t_s (minus T0, the first stamp floored)"
#: the units a table may declare (those of dataset.yaml's ``imu.columns``, :mod:`fgnav.config`), plus GPS
#: seconds of week; ``g`` is scaled by the mapping's own ``g_mps2``
_TIME_SCALE = {**IMU_TIME_UNITS, "gps_tow_s": 1.0}
_GYRO = IMU_GYRO_UNITS
_ACCEL = IMU_ACCEL_UNITS


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TimeColumn(_Strict):
    column: str | int
    unit: Literal["s", "ms", "us", "ns", "gps_tow_s"] = "s"
    week_column: str | int | None = None
    offset_s: float = 0.0


class Triad(_Strict):
    columns: tuple[str | int, str | int, str | int]
    unit: str


class ImuTableMapping(_Strict):
    """The mapping file (see the module docstring)."""

    time: TimeColumn
    gyro: Triad
    accel: Triad
    axes: str | list[list[float]] = "FLU"
    delimiter: str = ","
    header: bool = True
    g_mps2: float = Field(default=G0_MPS2, gt=9.7, lt=9.9)
    rate_hz: float | None = Field(default=None, gt=0)
    name: str | None = None
    origin: dict | None = None
    noise: dict | None = None

    @field_validator("axes")
    @classmethod
    def _axes(cls, v):
        axes_to_R_bs(v)
        return v

    @field_validator("gyro")
    @classmethod
    def _gyro_unit(cls, v):
        if v.unit not in _GYRO:
            raise ValueError(f"gyro unit {v.unit!r}: one of {list(_GYRO)}")
        return v

    @field_validator("accel")
    @classmethod
    def _accel_unit(cls, v):
        if v.unit not in _ACCEL:
            raise ValueError(f"accel unit {v.unit!r}: one of {list(_ACCEL)}")
        return v


def load_mapping(path) -> ImuTableMapping:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: IMU table mapping not found")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
        m = ImuTableMapping.model_validate(raw)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    except ValidationError as err:
        raise ConfigError("\n".join(f"{path}: field '{'.'.join(str(p) for p in e['loc'])}': {e['msg']}"
                                    for e in err.errors())) from None
    if _GYRO[m.gyro.unit][1] != _ACCEL[m.accel.unit][1]:
        raise ConfigError(f"{path}: gyro in {m.gyro.unit} and accel in {m.accel.unit}: both rates (rad/s, deg/s; m/s^2, g) "
                          "or both increments (rad, deg; m/s)")
    return m


def _column(path, df: pd.DataFrame, key, what: str) -> np.ndarray:
    if isinstance(key, int):
        if key >= df.shape[1]:
            raise DataError(path, f"{what}: column index {key} but the table has {df.shape[1]} columns", line=1)
        s = df.iloc[:, key]
    else:
        if key not in df.columns:
            raise DataError(path, f"{what}: no column {key!r}; the header has {list(df.columns)}", line=1, field=str(key))
        s = df[key]
    v = pd.to_numeric(s, errors="coerce").to_numpy(float)
    bad = np.flatnonzero(~np.isfinite(v))
    if len(bad):
        raise DataError(path, f"{what}: value {s.iloc[int(bad[0])]!r} is not a finite number",
                        line=int(bad[0]) + 2, field=str(key))
    return v


def read_imu_table(path, mapping: ImuTableMapping, rep: ConversionReport) -> tuple[pd.DataFrame, str, float]:
    """The table in ``imu.csv`` layout (sensor axes, SI), its format (rate or increment) and its rate [Hz]."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "IMU table not found")
    df = pd.read_csv(path, sep=mapping.delimiter, header=0 if mapping.header else None, dtype=str,
                     skipinitialspace=True, comment=None)
    if len(df) < 2:
        raise DataError(path, "fewer than two IMU rows")
    tm = mapping.time
    t = _column(path, df, tm.column, "time")
    raw_t = pd.to_numeric(df.iloc[:, tm.column] if isinstance(tm.column, int) else df[tm.column])
    if tm.unit == "ns" and raw_t.dtype.kind in "iu":
        # integer nanoseconds stay integers until T0 is taken off: a float64 of Unix ns keeps only ~256 ns
        t_ns = raw_t.to_numpy(np.int64)
        t0 = int(t_ns[0]) // 10**9 * 10**9 if t_ns[0] > 10**15 else 0
        t = (t_ns - t0) * 1e-9
        if t0:
            rep.time_offsets_s[TABLE_CLOCK] = -t0 * 1e-9
    else:
        t = t * _TIME_SCALE[tm.unit]
        if tm.unit == "gps_tow_s":
            if tm.week_column is not None:
                week = _column(path, df, tm.week_column, "week")
                t = t + (week - week[0]) * WEEK_S
            rep.findings.append("time in GPS seconds of week: the GNSS converters' time base")
        elif t[0] > 1e6:
            t0 = float(np.floor(t[0]))
            t = t - t0
            rep.time_offsets_s[TABLE_CLOCK] = -t0
    t = t + tm.offset_s
    g = np.column_stack([_column(path, df, c, f"gyro {a}") for c, a in zip(mapping.gyro.columns, "xyz", strict=False)])
    a = np.column_stack([_column(path, df, c, f"accel {a}") for c, a in zip(mapping.accel.columns, "xyz", strict=False)])
    gs, form = _GYRO[mapping.gyro.unit]
    as_, _ = _ACCEL[mapping.accel.unit]
    g = g * gs
    a = a * (mapping.g_mps2 if mapping.accel.unit == "g" else as_)
    rep.findings.append(f"units: gyro {mapping.gyro.unit}, accel {mapping.accel.unit}, time {tm.unit} "
                        f"(converted to {'rad/s, m/s^2' if form == 'rate' else 'rad, m/s increments'}, s)")
    # repeated rows and stamps, then order
    same_t = np.r_[False, np.diff(t) == 0]
    same_row = same_t & np.r_[False, np.all(np.diff(np.column_stack([g, a]), axis=0) == 0, axis=1)]
    if same_row.any():
        rep.warnings.append(f"{int(same_row.sum())} row(s) repeating the row before (same stamp and values) dropped "
                            f"(first at line {int(np.flatnonzero(same_row)[0]) + 2})")
    if (same_t & ~same_row).any():
        rep.warnings.append(f"{int((same_t & ~same_row).sum())} row(s) with the stamp of the row before but other "
                            f"values dropped (first at line {int(np.flatnonzero(same_t & ~same_row)[0]) + 2})")
    keep = ~same_t
    back = np.flatnonzero(np.diff(t[keep]) < 0)
    if len(back):
        line = int(np.flatnonzero(keep)[back[0] + 1]) + 2
        raise DataError(path, "time goes backwards", line=line, field=str(tm.column))
    t, g, a = t[keep], g[keep], a[keep]
    rate = mapping.rate_hz or float(f"{1.0 / np.median(np.diff(t)):.6g}")
    d = np.diff(t)
    rep.figures["IMU interval [s] (median, min, max)"] = [float(np.median(d)), float(d.min()), float(d.max())]
    cols = (["wx_radps", "wy_radps", "wz_radps", "ax_mps2", "ay_mps2", "az_mps2"] if form == "rate"
            else ["dthx_rad", "dthy_rad", "dthz_rad", "dvx_mps", "dvy_mps", "dvz_mps"])
    tab = pd.DataFrame(np.column_stack([t, g, a]), columns=["t_s", *cols])
    return tab, form, rate


def convert_imu_table(path, mapping_path, out, settings: dict | None = None) -> ConversionReport:
    """``fgnav convert imu-table CSV --mapping YAML --out DIR``.

    A ``gnss.csv`` already in ``DIR`` (written by a GNSS converter before) becomes the dataset's GNSS.
    """
    from .common import deep_merge

    m = load_mapping(mapping_path)
    out = Path(out)
    rep = ConversionReport(name=m.name or Path(path).stem, source=str(path), out_dir=str(out),
                           time_base="the table's time column in seconds (see the time offsets)", imu_axes=m.axes)
    tab, form, rate = read_imu_table(path, m, rep)
    rep.counts["imu"] = len(tab)
    noise = m.noise
    if noise is None:
        noise = ASSUMED_MEMS_NOISE
        rep.assumptions.append(f"IMU noise not in the mapping: consumer MEMS assumed {ASSUMED_MEMS_NOISE}")
    rep.assumptions.append(f"axes {m.axes}: the sensor's x, y, z as body directions (body x forward, y left, z up)")
    raw = {"name": rep.name, "description": f"IMU table {Path(path).name}",
           "imu": {"file": "imu.csv", "format": form, "rate_hz": rate, "axes": m.axes, "noise": dict(noise)}}
    if m.origin is not None:
        raw["origin"] = m.origin
    gnss = None
    if (out / "gnss.csv").is_file():
        from ..dataset import read_gnss

        gnss, _ = read_gnss(out / "gnss.csv")
        raw["gnss"] = {"file": "gnss.csv"}
        rep.findings.append(f"{out / 'gnss.csv'} (written before) taken as the dataset's GNSS")
    if gnss is None and "origin" not in deep_merge(raw, settings or {}):
        raise ConfigError(f"{mapping_path}: a dataset without GNSS needs an origin: add origin: {{lat_deg: .., lon_deg: .., "
                          "h_m: ..}} to the mapping (or --settings), or convert the GNSS file into --out first")
    intro = "Converted with `fgnav convert imu-table` (fgnav.io.formats.imu_table)."
    return finish(out, raw, rep, {"imu.csv": tab}, gnss=gnss, settings=settings, intro=intro)
