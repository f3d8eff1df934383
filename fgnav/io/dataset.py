"""Dataset folders (``dataset.yaml`` + one CSV per stream) to and from :class:`~fgnav.recording.Recording`.

Readers validate and convert to SI units and fgnav's frames; they know nothing of factors.
"""
from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import DatasetConfig, Origin, dump_dataset_config, load_dataset_config
from ..earth import LocalFrame
from ..errors import ConfigError, DataError
from ..recording import GnssStream, ImuStream, Recording, Truth
from ..registry import SENSORS
from ..tables import DroppedRows, Rows, TableSpec, check_rate, read_rows, read_rows_chunked, read_text
from . import atomic
from .imu_plausibility import IMU_INCREMENT_COLUMNS, IMU_RATE_COLUMNS, Evidence, bridge_gaps, check_imu

log = logging.getLogger("fgnav")

GNSS_COLUMNS = ("t_s", "lat_deg", "lon_deg", "h_m", "sigma_e_m", "sigma_n_m", "sigma_u_m")
GNSS_SPEC = TableSpec(
    required=GNSS_COLUMNS,
    optional_groups=(("ve_mps", "vn_mps", "sigma_v_mps"),),
    optional=("vu_mps", "sigma_vu_mps", "quality", "nsat"),
    integer_columns=("quality", "nsat"),
)
TRUTH_SPEC = TableSpec(
    required=("t_s", "lat_deg", "lon_deg", "h_m"),
    optional_groups=(("ve_mps", "vn_mps", "vu_mps"), ("roll_deg", "pitch_deg", "heading_deg")),
)

#: full scale of the fastest common MEMS gyros (2000 deg/s) [rad/s]
_GYRO_MAX_RADPS = 35.0
#: full scale of high-g accelerometers (200 g) [m/s^2]: beyond it a value is a glitch or a unit error
_ACCEL_MAX_MPS2 = 2000.0
#: civil GNSS receivers stop reporting above 1000 knots (the COCOM limit, 515 m/s)
_GNSS_MAX_SPEED_MPS = 515.0


def read_imu(path, cfg) -> tuple[ImuStream, list[str]]:
    """Read ``imu.csv`` (rates or increments, per ``cfg.format``), rotate into the body frame.

    Rows that are bad on their own (a glitch beyond any sensor's full scale, a non-number, a line cut
    off) are dropped and the gap they leave is bridged like a lost sample (:func:`bridge_gaps`).
    The physics checks (units, axes) need the origin and the other streams:
    :func:`fgnav.io.imu_plausibility.check_imu`, called by :func:`read_dataset`.
    """
    path = Path(path)
    cols = IMU_RATE_COLUMNS if cfg.format == "rate" else IMU_INCREMENT_COLUMNS
    other = IMU_INCREMENT_COLUMNS if cfg.format == "rate" else IMU_RATE_COLUMNS
    notes: list[str] = []
    if cfg.columns is not None:  # a logger's own table, its columns and units declared in dataset.yaml
        rows, notes, cols = read_declared_imu(path, cfg)
    else:
        rows = read_rows_chunked(path, TableSpec(required=cols), "imu")  # None: not a plain file, read it the exact way
    if rows is None:
        text = read_text(path, "imu")
        header = [c.strip() for c in text.split("\n", 1)[0].strip().split(",")]
        if all(c in header for c in other[1:]) and not all(c in header for c in cols[1:]):
            raise DataError(
                path,
                f"the file holds {'increments' if cfg.format == 'rate' else 'rates'} but dataset.yaml says "
                f"imu.format: {cfg.format}; set imu.format: {'increment' if cfg.format == 'rate' else 'rate'}",
                line=1,
            )
        rows = read_rows(path, TableSpec(required=cols), "imu", text=text)
        del text
    per = 1.0 / cfg.rate_hz if cfg.format == "increment" else 1.0  # increments to rates, for the limits
    for c in cols[1:4]:
        rows.flag_spikes(c, rows[c] / per, _GYRO_MAX_RADPS, lambda k, a=rows[c]: (
            f"angular rate {a[k] / per:.4g} rad/s exceeds any gyro's range (2000 deg/s); "
            "the data look like deg/s - convert to rad/s or declare imu.gyro_unit: deg/s with imu.columns "
            "(docs/dataset-format.md)"))
    for c in cols[4:7]:
        rows.flag_spikes(c, rows[c] / per, _ACCEL_MAX_MPS2, lambda k, a=rows[c]: (
            f"specific force {a[k] / per:.4g} m/s^2 exceeds any accelerometer's range (200 g)"))
    dropped = rows.settle()
    notes += [dropped] if dropped else []
    t = rows[cols[0]]
    if len(t) < 2:
        raise DataError(path, "need at least two IMU samples")
    notes += check_rate(path, t, cfg.rate_hz, "imu", warn_gaps=False)
    dt = np.empty_like(t)
    dt[1:] = np.diff(t)
    dt[0] = 1.0 / cfg.rate_hz
    a = np.column_stack([rows[c] for c in cols[1:4]])
    b = np.column_stack([rows[c] for c in cols[4:7]])
    lines = rows.lines
    del rows  # its columns are copied into a and b
    if cfg.format == "increment":
        # an increment covers its own sample period; after lost samples (a gap) it is still one period's
        nominal = 1.0 / cfg.rate_hz
        span = np.where(dt > 1.5 * nominal, nominal, dt)
        a, b = a / span[:, None], b / span[:, None]
    t, a, b, n2 = bridge_gaps(path, t, a, b, lines, cfg.rate_hz)
    notes += n2
    dt = np.empty_like(t)
    dt[1:] = np.diff(t)
    dt[0] = 1.0 / cfg.rate_hz
    R = cfg.R_bs
    return ImuStream(t, dt, a @ R.T, b @ R.T), notes


def read_declared_imu(path, cfg) -> tuple[Rows, list[str], tuple[str, ...]]:
    """A logger's IMU table read as it is: ``cfg.columns`` says which header column holds which quantity,
    ``cfg.time_unit`` / ``gyro_unit`` / ``accel_unit`` their units (docs/dataset-format.md).

    Returns the rows (under the file's own column names, so that every message names the user's
    column) in SI units, the notes, and the names of time, gyro x, y, z and accelerometer x, y, z.
    The checks that follow are those of an ``imu.csv``.  Columns the map does not name are read and
    ignored.  A line repeating the line before it character for character is a logger writing a
    sample twice (the x-io NGIMU does, 205 and 252 times on the gait-tracking walks): dropped and
    counted, the other lines keep their numbers; a repeated stamp with other values stays an error.
    """
    text = read_text(path, "imu")
    raw = text.split("\n")
    first = next((k for k, ln in enumerate(raw) if ln.strip()), None)
    if first is None:
        raise DataError(path, "imu file is empty (expected a header row)")
    header = [c.strip() for c in raw[first].rstrip("\r").split(",")]
    declared = cfg.columns.model_dump()  # quantity -> header name
    for key, name in declared.items():
        if name not in header:
            raise DataError(path, f"dataset.yaml imu.columns.{key} names column {name!r}, which the header "
                                  f"does not have; the header has {header}", line=first + 1, field=name)
    repeated = [k for k in range(first + 2, len(raw)) if raw[k].strip() and raw[k] == raw[k - 1]]
    for k in repeated:
        raw[k] = ""  # a blank line: skipped by the reader, the other lines keep their numbers
    notes: list[str] = []
    if repeated:
        msg = (f"{path}: {len(repeated)} line(s) repeating the line before them (a logger writing a sample "
               f"twice) dropped; first on line {repeated[0] + 1}")
        log.warning(msg)
        notes.append(msg)
    names = tuple(declared.values())
    extra = tuple(c for c in header if c not in names)
    rows = read_rows(path, TableSpec(required=names, optional=extra), "imu", text="\n".join(raw))
    del text, raw
    st, sg, sa = cfg.si_scales()
    for c, k in zip(names, (st, sg, sg, sg, sa, sa, sa), strict=True):
        if k != 1.0:
            rows.columns[c] = rows.columns[c] * k
    for c in extra:  # read (their rows checked like any other) and not used
        del rows.columns[c]
    return rows, notes, names


def read_gnss(path, cfg=None) -> tuple[GnssStream, list[str]]:
    """Read ``gnss.csv``; rows with a position or speed no receiver reports, or a sigma <= 0, are dropped
    (a stream with more than 1 % such rows fails)."""
    path = Path(path)
    rows = read_rows(path, GNSS_SPEC, "gnss")
    rows.flag_outside("lat_deg", -90, 90)
    rows.flag_outside("lon_deg", -180, 180)
    rows.flag_outside("h_m", -1000, 100000, " (no receiver on or near the Earth reports it)")
    rows.flag_nonpositive(("sigma_e_m", "sigma_n_m", "sigma_u_m", "sigma_v_mps", "sigma_vu_mps"),
                          hint=" (a zero sigma claims a perfect fix)")
    if "ve_mps" in rows:
        sp = np.hypot(rows["ve_mps"], rows["vn_mps"])
        rows.flag(sp > _GNSS_MAX_SPEED_MPS, "ve_mps",
                  lambda i: f"speed {sp[i]:.4g} m/s is above the {_GNSS_MAX_SPEED_MPS:g} m/s any civil receiver reports")
    if "vu_mps" in rows:
        vu = rows["vu_mps"]
        rows.flag(np.abs(vu) > _GNSS_MAX_SPEED_MPS, "vu_mps",
                  lambda i: f"vertical speed {vu[i]:.4g} m/s is above the {_GNSS_MAX_SPEED_MPS:g} m/s any civil receiver reports")
    dropped = rows.settle()
    tab = rows
    notes: list[str] = [dropped] if dropped else []
    if cfg is not None and cfg.rate_hz is not None:
        notes += check_rate(path, tab["t_s"], cfg.rate_hz, "gnss", tolerance=0.25)
    sig = np.column_stack([tab["sigma_e_m"], tab["sigma_n_m"], tab["sigma_u_m"]])
    vel = sv = None
    if "ve_mps" in tab:
        n = len(tab["t_s"])
        vu = tab.get("vu_mps", np.full(n, np.nan))
        vel = np.column_stack([tab["ve_mps"], tab["vn_mps"], vu])
        svu = tab.get("sigma_vu_mps", tab["sigma_v_mps"] if "vu_mps" in tab else np.full(n, np.nan))
        sv = np.column_stack([tab["sigma_v_mps"], tab["sigma_v_mps"], svu])
    elif "vu_mps" in tab or "sigma_vu_mps" in tab:
        raise DataError(path, "vertical velocity given without ve_mps, vn_mps, sigma_v_mps", line=1)
    return GnssStream(
        tab["t_s"], tab["lat_deg"], tab["lon_deg"], tab["h_m"], sig, vel, sv, tab.get("quality"), tab.get("nsat"),
        rows.lines.copy(),
    ), notes


def read_truth(path) -> Truth:
    """Read ``truth.csv``; velocity and attitude column groups are optional. Bad rows are dropped (with a
    warning) as in the aiding streams."""
    path = Path(path)
    rows = read_rows(path, TRUTH_SPEC, "truth")
    rows.flag_outside("lat_deg", -90, 90)
    rows.flag_outside("lon_deg", -180, 180)
    rows.settle()
    tab = rows
    vel = np.column_stack([tab["ve_mps"], tab["vn_mps"], tab["vu_mps"]]) if "ve_mps" in tab else None
    rph = np.column_stack([tab["roll_deg"], tab["pitch_deg"], tab["heading_deg"]]) if "roll_deg" in tab else None
    return Truth(tab["t_s"], tab["lat_deg"], tab["lon_deg"], tab["h_m"], vel, rph)


def read_dataset(folder, with_truth: bool = True) -> Recording:
    """Read a dataset folder into a :class:`Recording`.

    Parameters
    ----------
    folder : path-like
        Folder holding ``dataset.yaml`` and the CSV files it names.
    with_truth : bool
        Also read the truth file when the dataset has one.

    Every stream is validated by its reader (bad rows dropped and listed in
    ``Recording.input_report``, see :class:`fgnav.tables.Rows`); the IMU is then checked against
    physics (:mod:`fgnav.io.imu_plausibility`).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(folder, "dataset folder not found")
    if os.path.lexists(folder / "dataset.yaml"):
        read_text(folder / "dataset.yaml", "dataset.yaml")  # unreadable, binary or not UTF-8: a DataError
    cfg = load_dataset_config(folder / "dataset.yaml")
    if cfg.imu is None and cfg.ranges is None and cfg.wheels is None:  # no IMU: only a range / wheel vehicle (docs/ranges.md)
        raise ConfigError(f"{folder / 'dataset.yaml'}: field 'imu': required key is missing "
                          "(only a vehicle with ranges or wheels sections may go without an IMU)")
    imu, notes = read_imu(folder / cfg.imu.file, cfg.imu) if cfg.imu is not None else (None, [])
    gnss = None
    if cfg.gnss is not None:
        gnss, n2 = read_gnss(folder / cfg.gnss.file, cfg.gnss)
        notes += n2
        inside = (gnss.t_s >= imu.t_s[0]) & (gnss.t_s <= imu.t_s[-1]) if imu is not None else np.ones(len(gnss), bool)
        if not inside.any():
            raise DataError(
                folder / cfg.gnss.file,
                f"no GNSS epoch lies within the IMU time span [{imu.t_s[0]:.3f}, {imu.t_s[-1]:.3f}] s: "
                "the two files do not share a time base",
                field="t_s",
            )
        if not inside.all():
            msg = f"{folder / cfg.gnss.file}: {int((~inside).sum())} GNSS epoch(s) outside the IMU time span are ignored"
            log.warning(msg)
            notes.append(msg)
            gnss = gnss.select(inside)
    truth = read_truth(folder / cfg.truth.file) if (with_truth and cfg.truth is not None) else None
    streams = {}
    for sensor in SENSORS:  # each sensor's stream file, by its reader (fgnav/registry.py)
        section = sensor.section(cfg) if sensor.section is not None else None
        if section is not None:
            streams[sensor.name], n3 = sensor.reader(folder / section.file, section)
            notes += n3
    if cfg.origin is not None:
        o = cfg.origin
        frame = LocalFrame(o.lat_deg, o.lon_deg, o.h_m)
    elif gnss is not None:
        frame = LocalFrame(float(gnss.lat_deg[0]), float(gnss.lon_deg[0]), float(gnss.h_m[0]))
    elif truth is not None:
        frame = LocalFrame(float(truth.lat_deg[0]), float(truth.lon_deg[0]), float(truth.h_m[0]))
    else:
        raise DataError(folder / "dataset.yaml", "no GNSS and no origin: add origin: {lat_deg, lon_deg, h_m}", field="origin")
    if imu is not None:
        notes += check_imu(folder / cfg.imu.file, imu, cfg.imu, frame.lat0_deg, frame.h0_m,
                           motion_evidence(frame, gnss, streams))
    if cfg.second_imu is not None:  # a second IMU on the same vehicle (docs/multi-imu.md)
        streams["second_imu"], n4 = read_second_imu(folder, cfg, frame, motion_evidence(frame, gnss, streams))
        notes += n4
    report = tuple(r for n in notes if isinstance(n, DroppedRows) for r in n.records)
    return Recording(cfg, frame, imu, gnss, truth, streams=streams, source=str(folder),
                     notes=tuple(str(n) for n in notes), input_report=report)


def read_second_imu(folder: Path, cfg: DatasetConfig, frame: LocalFrame, evidence: Evidence) -> tuple[ImuStream, list]:
    """The ``second_imu`` section's table (its own body axes), read and checked as ``imu.csv`` is: the
    same reader with the section's file, rate and axes; the physics checks (units, axes against gravity
    and the GNSS course) on its samples turned into the primary's axes by the declared mounting."""
    if cfg.imu is None:
        raise ConfigError(f"{folder / 'dataset.yaml'}: field 'second_imu': needs the imu section (the primary IMU)")
    sec = cfg.second_imu.imu_section(cfg.imu)
    second, notes = read_imu(folder / sec.file, sec)
    R_ab = cfg.second_imu.R_ab
    in_a = ImuStream(second.t_s, second.dt_s, second.gyro_radps @ R_ab.T, second.accel_mps2 @ R_ab.T)
    notes += check_imu(folder / sec.file, in_a, sec, frame.lat0_deg, frame.h0_m, evidence)
    return second, notes


def motion_evidence(frame: LocalFrame, gnss: GnssStream | None, streams: dict) -> Evidence:
    """Speeds (GNSS, odometer, wheels) and the GNSS course, for the IMU's plausibility checks."""
    ts, vs = [], []
    course = (np.empty(0), np.empty(0), np.empty(0))
    if gnss is not None and len(gnss) >= 3:
        if gnss.has_velocity:
            v_en = gnss.vel_enu_mps[:, :2]
            t_c = gnss.t_s
        else:  # central differences of the positions
            p = frame.geodetic_to_w(gnss.lat_deg, gnss.lon_deg, gnss.h_m)
            t_c = 0.5 * (gnss.t_s[1:] + gnss.t_s[:-1])
            v_en = np.diff(p[:, :2], axis=0) / np.diff(gnss.t_s)[:, None]
        speed = np.hypot(v_en[:, 0], v_en[:, 1])
        course = (t_c, np.arctan2(v_en[:, 0], v_en[:, 1]), speed)
        # (noisy differenced positions only ever say "moving": they hide stops, never invent one)
        ts.append(t_c)
        vs.append(speed)
    odo = streams.get("odometer")
    if odo is not None:
        t, v = odo.speeds()
        ts.append(t)
        vs.append(np.abs(v))
    wh = streams.get("wheels")
    if wh is not None:
        ts.append(wh.t_s)
        vs.append(np.abs(wh.speed_mps))
    if ts:
        return Evidence(np.concatenate(ts), np.concatenate(vs), *course)
    return Evidence(np.empty(0), np.empty(0), *course)


# --- writing ---------------------------------------------------------------------------------------

def imu_frame(t_s, gyro_radps, accel_mps2) -> pd.DataFrame:
    """Table of IMU rates in the column layout of ``imu.csv`` (rate format)."""
    data = {"t_s": t_s}
    for i, c in enumerate(IMU_RATE_COLUMNS[1:4]):
        data[c] = gyro_radps[:, i]
    for i, c in enumerate(IMU_RATE_COLUMNS[4:7]):
        data[c] = accel_mps2[:, i]
    return pd.DataFrame(data)


def gnss_frame(g: GnssStream) -> pd.DataFrame:
    """Table of a GNSS stream in the column layout of ``gnss.csv``."""
    data = {
        "t_s": g.t_s, "lat_deg": g.lat_deg, "lon_deg": g.lon_deg, "h_m": g.h_m,
        "sigma_e_m": g.sigma_enu_m[:, 0], "sigma_n_m": g.sigma_enu_m[:, 1], "sigma_u_m": g.sigma_enu_m[:, 2],
    }
    if g.vel_enu_mps is not None:
        data.update(ve_mps=g.vel_enu_mps[:, 0], vn_mps=g.vel_enu_mps[:, 1], sigma_v_mps=g.sigma_vel_enu_mps[:, 0])
        if np.isfinite(g.vel_enu_mps[:, 2]).all():
            data["vu_mps"] = g.vel_enu_mps[:, 2]
            if not np.allclose(g.sigma_vel_enu_mps[:, 2], g.sigma_vel_enu_mps[:, 0]):
                data["sigma_vu_mps"] = g.sigma_vel_enu_mps[:, 2]
    if g.quality is not None:
        data["quality"] = g.quality
    if g.nsat is not None:
        data["nsat"] = g.nsat
    return pd.DataFrame(data)


def truth_frame(tr: Truth) -> pd.DataFrame:
    """Table of a reference trajectory in the column layout of ``truth.csv``."""
    data = {"t_s": tr.t_s, "lat_deg": tr.lat_deg, "lon_deg": tr.lon_deg, "h_m": tr.h_m}
    if tr.vel_enu_mps is not None:
        data.update(ve_mps=tr.vel_enu_mps[:, 0], vn_mps=tr.vel_enu_mps[:, 1], vu_mps=tr.vel_enu_mps[:, 2])
    if tr.rph_deg is not None:
        data.update(roll_deg=tr.rph_deg[:, 0], pitch_deg=tr.rph_deg[:, 1], heading_deg=tr.rph_deg[:, 2])
    return pd.DataFrame(data)


def write_dataset(
    folder,
    cfg: DatasetConfig,
    imu_table: pd.DataFrame,
    gnss: GnssStream | None = None,
    truth: Truth | None = None,
    extra_tables: dict[str, pd.DataFrame] | None = None,
    readme: str | None = None,
) -> Path:
    """Write a dataset folder; every file is written atomically.

    ``imu_table`` is given in the sensor's own axes and units as the CSV must hold them (see
    :func:`imu_frame`); ``extra_tables`` maps further file names to tables (e.g. true biases).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if imu_table is not None:  # None for a vehicle without IMU (docs/ranges.md)
        atomic.write_csv(folder / cfg.imu.file, imu_table, float_format="%.12g")
    if gnss is not None:
        atomic.write_csv(folder / cfg.gnss.file, gnss_frame(gnss))
    if truth is not None:
        atomic.write_csv(folder / cfg.truth.file, truth_frame(truth))
    for name, table in (extra_tables or {}).items():
        if isinstance(table, np.ndarray):  # point clouds of a simulated lidar, scans/NNNNNN.npy (docs/camera-lidar.md)
            with atomic.atomic_path(folder / name) as tmp:
                with open(tmp, "wb") as fh:
                    np.save(fh, table)
        else:
            atomic.write_csv(folder / name, table)
    if readme:
        atomic.write_text(folder / "README.md", readme)
    atomic.write_text(folder / "dataset.yaml", dump_dataset_config(cfg))
    return folder


__all__ = ["read_dataset", "write_dataset", "read_imu", "read_gnss", "read_truth", "imu_frame", "Origin"]
