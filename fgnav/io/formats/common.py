"""What every input format shares: assumed sensor figures, GPS/UTC time, settings overrides, and the
last step of a conversion (write the dataset, read it back with :func:`fgnav.io.dataset.read_dataset`,
write ``conversion.md``).

A converter builds the ``dataset.yaml`` content as a plain dict (so that a user's ``--settings`` YAML,
a partial ``dataset.yaml``, can be merged over it before it is validated), the stream tables in the
column layouts of ``docs/dataset-format.md``, and a :class:`~fgnav.io.converters.report.ConversionReport`.
"""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pandas as pd
import yaml
from pydantic import ValidationError

from ...config import DatasetConfig
from ...errors import ConfigError, DataError
from ...recording import GnssStream
from .. import atomic
from ..converters.report import ConversionReport
from ..converters.timing import GPS_EPOCH_UNIX_S, WEEK_S, gps_leap_seconds

#: consumer MEMS IMU figures assumed when a source gives none (an MPU-/BMI-class chip); every converter
#: says in conversion.md when it used them, and ``--settings`` replaces them
ASSUMED_MEMS_NOISE = {
    "gyro_arw_deg_per_sqrt_h": 0.5,
    "accel_vrw_mps_per_sqrt_h": 0.3,
    "gyro_bias_initial_sigma_deg_per_h": 3600.0,
    "accel_bias_initial_sigma_mps2": 0.2,
    "gyro_bias_rw_deg_per_h_per_sqrt_h": 50.0,
    "accel_bias_rw_mps2_per_sqrt_h": 0.05,
}

#: 1-sigma (horizontal per axis, vertical) [m] assumed from a solution's quality when it reports no
#: accuracy, by RTKLIB's Q codes (NMEA GGA fix quality is mapped onto them by the NMEA reader):
#: the typical spread of each solution type, not a promise of the receiver
ASSUMED_SIGMA_BY_Q_M = {
    1: (0.02, 0.04),   # RTK fixed
    2: (0.5, 1.0),     # RTK float
    3: (1.5, 3.0),     # SBAS
    4: (1.0, 2.0),     # DGPS
    5: (3.0, 6.0),     # single point
    6: (0.2, 0.4),     # PPP
}
Q_NAMES = {1: "fix", 2: "float", 3: "SBAS", 4: "DGPS", 5: "single", 6: "PPP"}


# --- time -------------------------------------------------------------------------------------------

def utc_unix_to_gps_s(unix_s) -> np.ndarray:
    """UTC Unix seconds to seconds since the GPS epoch (1980-01-06), leap seconds applied.

    The leap-second table is fgnav's (``fgnav.io.converters.timing``: IERS Bulletin C, 18 s since
    2017-01-01); the result is continuous GPS time, not seconds of week.
    """
    u = np.asarray(unix_s, dtype=float)
    return u - GPS_EPOCH_UNIX_S + gps_leap_seconds(u)


def gps_s_to_week_tow(gps_s) -> tuple[np.ndarray, np.ndarray]:
    """Seconds since the GPS epoch to (week, seconds of week)."""
    g = np.asarray(gps_s, dtype=float)
    week = np.floor(g / WEEK_S).astype(np.int64)
    return week, g - week * WEEK_S


def gps_time_base(gps_s) -> tuple[np.ndarray, int]:
    """``t_s`` of a GNSS-timed dataset: GPS seconds since the start of the first epoch's GPS week.

    Seconds of week keep 1 us resolution in 12 significant digits and stay continuous across a week
    rollover (unlike the raw time of week). Returns ``(t_s, week0)``.
    """
    g = np.asarray(gps_s, dtype=float)
    week0 = int(np.floor(g[0] / WEEK_S))
    return g - week0 * WEEK_S, week0


# --- settings and sigmas ---------------------------------------------------------------------------

#: sections a user's settings replace whole (a noise model is one choice: a random-walk bias given by the
#: user must not be merged with an assumed Gauss-Markov one)
WHOLE_SECTIONS = ("noise", "scale_factor", "position_bias", "extrinsics", "distortion", "intrinsics")


def deep_merge(base: dict, over: dict) -> dict:
    """``over`` merged into a copy of ``base`` (mappings merged key by key, except :data:`WHOLE_SECTIONS`,
    which are replaced, as is anything that is not a mapping)."""
    out = copy.deepcopy(base)
    for k, v in (over or {}).items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and k not in WHOLE_SECTIONS:
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_settings(path) -> dict:
    """A partial ``dataset.yaml`` (``--settings FILE``) to merge over what a converter assumed."""
    if path is None:
        return {}
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: settings file not found")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping (a partial dataset.yaml), got {type(raw).__name__}")
    return raw


def validate_config(raw: dict, where) -> DatasetConfig:
    """Validate a ``dataset.yaml`` dict as the reader does; :class:`ConfigError` names each bad field."""
    try:
        return DatasetConfig.model_validate(raw)
    except ValidationError as err:
        lines = [f"{where}: field '{'.'.join(str(p) for p in e['loc']) or '(top level)'}': {e['msg']}" for e in err.errors()]
        raise ConfigError("\n".join(lines)) from None


def sigma_from_covariance(var, what: str, rep: ConversionReport, fallback: float) -> tuple[np.ndarray, int]:
    """1-sigma from variances, with ``fallback`` where the variance is zero, negative or not finite.

    ROS messages fill covariances with zeros when they are unknown (and ``-1`` in the first element
    for "no data"); a zero sigma would make a measurement infinitely precise, so it is never used.
    """
    v = np.asarray(var, dtype=float)
    bad = ~(v > 0) | ~np.isfinite(v)
    if bad.any():
        rep.assumptions.append(f"{what}: {int(bad.sum())} of {len(v)} variance(s) zero or unknown; "
                               f"1-sigma {fallback:g} assumed for them")
    return np.where(bad, fallback, np.sqrt(np.where(bad, 1.0, v))), int(bad.sum())


def gnss_stream(t_s, lat_deg, lon_deg, h_m, sigma_enu_m, vel_enu_mps=None, sigma_vel_enu_mps=None,
                quality=None, nsat=None) -> GnssStream:
    """A :class:`GnssStream` from arrays (sorted by time; the last of duplicated epochs is kept)."""
    t = np.asarray(t_s, float)
    order = np.argsort(t, kind="stable")
    t_sorted = t[order]
    keep = np.r_[np.diff(t_sorted) > 0, True]
    idx = order[keep]

    def s(a, dtype=float):
        return None if a is None else np.asarray(a, dtype)[idx]

    return GnssStream(t[idx], s(lat_deg), s(lon_deg), s(h_m), s(sigma_enu_m), s(vel_enu_mps), s(sigma_vel_enu_mps),
                      s(quality, np.int64), s(nsat, np.int64))


# --- the last step --------------------------------------------------------------------------------

def finish(out, raw_cfg: dict, rep: ConversionReport, tables: dict[str, pd.DataFrame | np.ndarray],
           gnss: GnssStream | None = None, truth=None, settings: dict | None = None, intro: str = "") -> ConversionReport:
    """Write a converted dataset, read it back through fgnav's reader, write ``conversion.md``.

    ``raw_cfg`` is the ``dataset.yaml`` content as a dict; ``settings`` (a partial dataset.yaml from
    the user) is merged over it and reported. ``tables`` maps file names (relative to ``out``) to
    tables or point arrays (``.npy``). Reading back proves the dataset is accepted as written; the
    reader's notes become warnings of the report.
    """
    from ..dataset import read_dataset, write_dataset

    out = Path(out)
    if settings:
        raw_cfg = deep_merge(raw_cfg, settings)
        rep.assumptions.append(f"settings given by the user replace the assumed values: {sorted(settings)}")
    cfg = validate_config(raw_cfg, out / "dataset.yaml")
    tables = dict(tables)
    imu_table = tables.pop(cfg.imu.file, None) if cfg.imu is not None else None
    write_dataset(out, cfg, imu_table, gnss, truth, extra_tables=tables)
    try:
        rec = read_dataset(out)
    except DataError as err:
        atomic.write_text(out / "conversion.md", rep.to_markdown(title=f"{cfg.name}: conversion (FAILED read-back)", intro=intro))
        raise DataError(err.path, f"{err.message} (the converted dataset does not read back; see {out / 'conversion.md'})",
                        line=err.line, field=err.field) from None
    rep.warnings += list(rec.notes)
    if rec.imu is not None and len(rec.imu.t_s):
        rep.figures["read_dataset mean body specific force [m/s^2]"] = np.round(rec.imu.accel_mps2.mean(axis=0), 4).tolist()
    atomic.write_text(out / "conversion.md", rep.to_markdown(title=f"{cfg.name}: conversion", intro=intro))
    return rep


def add_gnss(out, gnss: GnssStream, gnss_section: dict, rep: ConversionReport, settings: dict | None = None,
             intro: str = "") -> ConversionReport:
    """Add a GNSS stream to a dataset folder: into its ``dataset.yaml`` when one is there (e.g. written by
    ``fgnav convert imu-table``), else as ``gnss.csv`` alone with a note that a dataset needs an IMU.

    The GNSS readers' time base is GPS time (:func:`gps_time_base`); an IMU in the same folder must be
    on it (``time: {unit: gps_tow_s}`` in an IMU table mapping), which the read-back checks.
    """
    from ..dataset import gnss_frame

    out = Path(out)
    yml = out / "dataset.yaml"
    if yml.is_file():
        raw = yaml.safe_load(yml.read_text())
        raw["gnss"] = deep_merge(raw.get("gnss") or {}, gnss_section)
        rep.findings.append(f"added as the gnss section of the existing dataset {yml}")
        prev = out / "conversion.md"
        if prev.is_file():
            intro = (intro + "\n\n" if intro else "") + "Earlier conversion into this folder:\n\n" + prev.read_text()
        return finish(out, raw, rep, {}, gnss=gnss, settings=settings, intro=intro)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_csv(out / "gnss.csv", gnss_frame(gnss))
    rep.warnings.append(f"{out} holds no dataset.yaml: gnss.csv written alone (a dataset needs an IMU: convert the IMU "
                        "into this folder first, e.g. fgnav convert imu-table, then this GNSS file again)")
    atomic.write_text(out / "conversion.md", rep.to_markdown(title=f"{rep.name}: conversion", intro=intro))
    return rep
