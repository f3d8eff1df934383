"""NMEA 0183 logs (GGA, RMC, GST, VTG, GSA) parsed by ``pynmea2`` into ``gnss.csv``.

- **Epochs**: sentences are grouped by their UTC time of day (GGA, RMC, GST carry one); VTG and GSA,
  which carry none, belong to the epoch of the last time-stamped sentence before them (the order
  receivers send: RMC, VTG, GGA, GSA, ...; a log whose epochs open with VTG before any time-stamped
  sentence would shift VTG by one epoch). RMC's speed wins over VTG's.
- **Time**: NMEA carries UTC *time of day* only; the date comes from RMC (the epoch's own RMC, or the
  last one before it; epochs before the first RMC take its date). A time of day that goes back by more
  than 12 h starts the next day. UTC becomes GPS time with fgnav's leap-second table; ``t_s`` is GPS
  seconds since the start of the first epoch's GPS week (the same base as ``fgnav convert ubx`` and
  ``rtklib-pos``). A log without RMC needs ``date=``.
- **Position**: GGA latitude, longitude; height = altitude above mean sea level + geoid separation
  (GGA fields 9 and 11) = ellipsoidal height; without the separation the MSL altitude is used and a
  warning says so. GGA fix quality 0 (invalid), 6 (dead reckoning), 7 (manual) and 8 (simulator) are dropped.
- **Sigmas**: GST's ``std_dev_latitude``, ``std_dev_longitude``, ``std_dev_altitude`` (north, east, up
  1-sigma [m]) when present; else by the fix quality (1 GPS -> single, 2 DGPS, 4 RTK fixed, 5 RTK float,
  9 SBAS) from :data:`~fgnav.io.formats.common.ASSUMED_SIGMA_BY_Q_M`, reported with the median HDOP/VDOP (GSA).
- **Velocity**: RMC speed over ground [knots] and true course, or VTG [km/h]; horizontal only
  (``vu`` absent), 1-sigma 0.1 m/s assumed; written only when every epoch has one.
"""
from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np

from ...errors import DataError
from ..converters.report import ConversionReport
from .common import ASSUMED_SIGMA_BY_Q_M, add_gnss, gnss_stream, gps_time_base, utc_unix_to_gps_s

#: GGA fix quality -> RTKLIB Q (for the assumed sigmas); qualities not listed are dropped
GGA_TO_Q = {1: 5, 2: 4, 3: 5, 4: 1, 5: 2, 9: 3}
KNOT_MPS = 1852.0 / 3600.0
ASSUMED_SOG_SIGMA_MPS = 0.1


def _seconds_of_day(t: dt.time) -> float:
    return t.hour * 3600.0 + t.minute * 60.0 + t.second + t.microsecond * 1e-6


def _float(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return np.nan


def read_nmea(path) -> tuple[list[dict], dict]:
    """Epochs of an NMEA log: one dict per UTC time of day with what its sentences said."""
    import pynmea2

    path = Path(path)
    if not path.is_file():
        raise DataError(path, "NMEA file not found")
    epochs: list[dict] = []
    stats = {"sentences": 0, "bad": 0, "first_bad_line": None, "types": {}}
    pending: dict = {}
    for lineno, raw in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        i = raw.find("$")
        if i < 0:
            continue
        try:
            msg = pynmea2.parse(raw[i:].strip(), check=True)
        except (pynmea2.ParseError, ValueError, AttributeError):
            stats["bad"] += 1
            stats["first_bad_line"] = stats["first_bad_line"] or lineno
            continue
        ty = msg.sentence_type
        stats["sentences"] += 1
        stats["types"][ty] = stats["types"].get(ty, 0) + 1
        if ty in ("GGA", "RMC", "GST"):
            if msg.timestamp is None:
                continue
            sod = _seconds_of_day(msg.timestamp)
            if not epochs or abs(epochs[-1]["sod"] - sod) > 1e-6:
                epochs.append({"sod": sod, "line": lineno, **pending})
                pending = {}
            e = epochs[-1]
        elif ty in ("VTG", "GSA"):
            e = epochs[-1] if epochs else pending
        else:
            continue
        if ty == "GGA":
            e.update(lat=msg.latitude, lon=msg.longitude, alt=_float(msg.altitude), sep=_float(msg.geo_sep),
                     qual=int(msg.gps_qual or 0), nsat=_float(msg.num_sats), hdop=_float(msg.horizontal_dil))
        elif ty == "RMC":
            e.update(date=msg.datestamp, rmc_valid=msg.status == "A")
            if msg.status == "A" and msg.spd_over_grnd is not None and msg.true_course is not None:
                e.update(sog=float(msg.spd_over_grnd) * KNOT_MPS, cog=float(msg.true_course))
        elif ty == "GST":
            e.update(sn=_float(msg.std_dev_latitude), se=_float(msg.std_dev_longitude), su=_float(msg.std_dev_altitude))
        elif ty == "VTG" and "sog" not in e and msg.spd_over_grnd_kmph is not None and msg.true_track is not None:
            e.update(sog=float(msg.spd_over_grnd_kmph) / 3.6, cog=float(msg.true_track))
        elif ty == "GSA":
            e.update(vdop=_float(msg.vdop), pdop=_float(msg.pdop), fix_type=_float(msg.mode_fix_type))
    return epochs, stats


def _dates(epochs: list[dict], date: dt.date | None, path) -> list[dt.date]:
    """The UTC date of every epoch (see the module docstring)."""
    first = next((e["date"] for e in epochs if e.get("date")), None)
    if first is None and date is None:
        raise DataError(path, "no RMC sentence with a date: NMEA carries UTC time of day only; give the date "
                        "(fgnav convert nmea --date YYYY-MM-DD)")
    i_first = next((i for i, e in enumerate(epochs) if e.get("date")), len(epochs))
    out: list = [None] * len(epochs)
    cur = date if date is not None else first
    for i in range(i_first - 1, -1, -1):  # before the first RMC: back from its date
        nxt_sod = epochs[i + 1]["sod"] if i + 1 < len(epochs) else epochs[i]["sod"]
        if i + 1 < len(epochs) and epochs[i]["sod"] > nxt_sod + 43200:
            cur = cur - dt.timedelta(days=1)
        out[i] = cur
    cur = first if first is not None else date
    for i in range(i_first, len(epochs)):
        d = epochs[i].get("date")
        if d:
            cur = d
        elif i > 0 and epochs[i]["sod"] < epochs[i - 1]["sod"] - 43200:
            cur = cur + dt.timedelta(days=1)
        out[i] = cur
    return out


def nmea_to_gnss(path, rep: ConversionReport, date: dt.date | None = None):
    """The GNSS stream of an NMEA log (see the module docstring)."""
    epochs, stats = read_nmea(path)
    rep.figures["NMEA sentences by type"] = stats["types"]
    if stats["bad"]:
        rep.warnings.append(f"{stats['bad']} line(s) failed to parse or their checksum (first: line {stats['first_bad_line']}); skipped")
    epochs = [e for e in epochs if "lat" in e]
    if not epochs:
        raise DataError(path, "no GGA sentence: the position comes from GGA")
    dates = _dates(epochs, date, path)
    q = np.array([e["qual"] for e in epochs])
    keep = np.array([qq in GGA_TO_Q for qq in q])
    if (~keep).any():
        rep.findings.append(f"{int((~keep).sum())} epoch(s) with GGA fix quality {sorted(set(q[~keep].tolist()))} "
                            "(0 invalid, 6 dead reckoning, 7 manual, 8 simulator) dropped")
    epochs = [e for e, k in zip(epochs, keep, strict=False) if k]
    dates = [d for d, k in zip(dates, keep, strict=False) if k]
    if not epochs:
        raise DataError(path, "no epoch with a valid fix")
    unix = np.array([dt.datetime(d.year, d.month, d.day, tzinfo=dt.UTC).timestamp() + e["sod"]
                     for e, d in zip(epochs, dates, strict=False)])
    t_s, week0 = gps_time_base(utc_unix_to_gps_s(unix))
    rep.time_offsets_s[f"t_s = GPS seconds of week {week0} (UTC + leap seconds)"] = 0.0
    g = lambda k: np.array([e.get(k, np.nan) for e in epochs], float)  # noqa: E731
    alt, sep = g("alt"), g("sep")
    if np.isnan(sep).any():
        rep.warnings.append(f"{int(np.isnan(sep).sum())} epoch(s) without the geoid separation: their altitude above "
                            "mean sea level is used as the ellipsoidal height (off by the geoid undulation)")
    h = alt + np.nan_to_num(sep)
    Q = np.array([GGA_TO_Q[e["qual"]] for e in epochs])
    sn, se, su = g("sn"), g("se"), g("su")
    has_gst = np.isfinite(sn) & np.isfinite(se) & np.isfinite(su) & (sn > 0) & (se > 0) & (su > 0)
    tab = np.array([ASSUMED_SIGMA_BY_Q_M[qq] for qq in Q])
    sig = np.column_stack([np.where(has_gst, se, tab[:, 0]), np.where(has_gst, sn, tab[:, 0]), np.where(has_gst, su, tab[:, 1])])
    rep.findings.append(f"sigmas from GST at {int(has_gst.sum())} of {len(epochs)} epochs")
    if (~has_gst).any():
        rep.assumptions.append(f"{int((~has_gst).sum())} epoch(s) without GST: sigmas by fix quality "
                               f"{ {int(k): ASSUMED_SIGMA_BY_Q_M[GGA_TO_Q[k]] for k in sorted(set(int(e['qual']) for e in epochs))} } "
                               f"(median HDOP {np.nanmedian(g('hdop')):.2f}, VDOP {np.nanmedian(g('vdop')) if np.isfinite(g('vdop')).any() else float('nan'):.2f})")
    sog, cog = g("sog"), g("cog")
    vel = sv = None
    if np.isfinite(sog).all():
        c = np.radians(cog)
        vel = np.column_stack([sog * np.sin(c), sog * np.cos(c), np.full(len(sog), np.nan)])
        sv = np.full((len(sog), 3), ASSUMED_SOG_SIGMA_MPS)
        rep.assumptions.append(f"horizontal velocity from speed and course over ground, 1-sigma {ASSUMED_SOG_SIGMA_MPS} m/s assumed")
    elif np.isfinite(sog).any():
        rep.warnings.append(f"speed over ground at only {int(np.isfinite(sog).sum())} of {len(sog)} epochs: velocity not written")
    return gnss_stream(t_s, g("lat"), g("lon"), h, sig, vel, sv, quality=np.array([e["qual"] for e in epochs]),
                       nsat=np.nan_to_num(g("nsat")).astype(int))


def convert_nmea(path, out, settings: dict | None = None, date: dt.date | None = None) -> ConversionReport:
    """``fgnav convert nmea FILE --out DIR``: ``gnss.csv`` (into the dataset in ``DIR`` when there is one)."""
    rep = ConversionReport(name=Path(path).stem, source=str(path), out_dir=str(out),
                           time_base="GPS seconds since the start of the first epoch's GPS week")
    gnss = nmea_to_gnss(path, rep, date)
    rep.counts["gnss"] = len(gnss)
    intro = "Converted with `fgnav convert nmea` (fgnav.io.formats.nmea, parsed by pynmea2)."
    return add_gnss(out, gnss, {"file": "gnss.csv"}, rep, settings=settings, intro=intro)
