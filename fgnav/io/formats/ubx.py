"""u-blox UBX logs (NAV-PVT, NAV-COV) parsed by ``pyubx2`` into ``gnss.csv``.

- **Epochs**: one per NAV-PVT; NAV-COV with the same ``iTOW`` gives its covariances. Kept: ``gnssFixOk``
  set, ``fixType`` 2 (2-D), 3 (3-D) or 4 (GNSS + dead reckoning), ``invalidLlh`` clear; the others
  (no fix, dead reckoning only, time only) are dropped and counted.
- **Time**: ``iTOW`` is GPS time of week [ms]; the week comes from the message's UTC date and time
  (``validDate``/``validTime``) shifted by the leap seconds of fgnav's table. ``t_s`` is GPS seconds
  since the start of the first epoch's week (as ``fgnav convert nmea`` and ``rtklib-pos``).
- **Position**: ``lat``, ``lon`` [deg], ``height`` above the ellipsoid [mm -> m] (not ``hMSL``).
- **Velocity**: ``velN, velE, velD`` [mm/s] -> ENU [m/s] (``vu = -velD``).
- **Sigmas**: NAV-COV ``posCovNN, EE, DD`` [m^2] and ``velCov*`` when present and flagged valid
  (``posCovValid``, ``velCovValid``); else ``hAcc`` read as the RMS of the 2-D horizontal error
  (``hAcc / sqrt(2)`` per axis), ``vAcc`` as the vertical 1-sigma, ``sAcc`` as the 3-D speed error
  (``sAcc / sqrt(3)`` per component). u-blox does not define these estimates more closely; the
  choice is reported. The north-east correlation of NAV-COV is reported and dropped.
- **Quality** column: RTKLIB-like Q: 1 RTK fixed (``carrSoln`` 2), 2 float (1), 4 differential
  (``diffSoln``), 5 single.
"""
from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np

from ...errors import DataError
from ..converters.report import ConversionReport
from ..converters.timing import WEEK_S
from .common import add_gnss, gnss_stream, gps_time_base, utc_unix_to_gps_s

PVT_FIELDS = ("iTOW", "year", "month", "day", "hour", "min", "second", "nano", "validDate", "validTime", "fixType",
              "gnssFixOk", "diffSoln", "carrSoln", "invalidLlh", "numSV", "lat", "lon", "height", "hAcc", "vAcc",
              "velN", "velE", "velD", "sAcc")
COV_FIELDS = ("posCovValid", "velCovValid", "posCovNN", "posCovNE", "posCovEE", "posCovDD", "velCovNN", "velCovEE", "velCovDD")


def read_ubx(path) -> tuple[list[dict], dict[int, dict], dict]:
    """NAV-PVT rows, NAV-COV rows by iTOW, and counts of every message identity (pyubx2's parser)."""
    from pyubx2 import UBX_PROTOCOL, UBXReader
    from pyubx2.exceptions import UBXParseError

    path = Path(path)
    if not path.is_file():
        raise DataError(path, "UBX file not found")
    pvt, cov, counts = [], {}, {}
    with open(path, "rb") as fh:
        reader = UBXReader(fh, protfilter=UBX_PROTOCOL, quitonerror=0)
        while True:
            try:
                raw, msg = reader.read()
            except UBXParseError as exc:
                counts["(unparsed)"] = counts.get("(unparsed)", 0) + 1
                counts["(first error)"] = str(exc)
                continue
            if raw is None:
                break
            if msg is None:
                continue
            counts[msg.identity] = counts.get(msg.identity, 0) + 1
            if msg.identity == "NAV-PVT":
                pvt.append({f: getattr(msg, f) for f in PVT_FIELDS})
            elif msg.identity == "NAV-COV":
                cov[int(msg.iTOW)] = {f: getattr(msg, f) for f in COV_FIELDS}
    return pvt, cov, counts


def ubx_to_gnss(path, rep: ConversionReport):
    """The GNSS stream of a UBX log (see the module docstring)."""
    pvt, cov, counts = read_ubx(path)
    rep.figures["UBX messages"] = counts
    if not pvt:
        raise DataError(path, f"no NAV-PVT message (found {counts or 'none'}); enable NAV-PVT on the receiver")
    ok = [p for p in pvt if p["gnssFixOk"] == 1 and p["fixType"] in (2, 3, 4) and not p["invalidLlh"]]
    if len(ok) < len(pvt):
        rep.findings.append(f"{len(pvt) - len(ok)} NAV-PVT epoch(s) without a valid fix (gnssFixOk, fixType, invalidLlh) dropped")
    if not ok:
        raise DataError(path, "no NAV-PVT epoch with a valid fix")
    a = lambda k: np.array([p[k] for p in ok], float)  # noqa: E731
    tow = a("iTOW") * 1e-3
    dated = (a("validDate") == 1) & (a("validTime") == 1)
    if not dated.any():
        raise DataError(path, "no NAV-PVT with a valid UTC date and time: the GPS week cannot be found")
    unix = np.array([dt.datetime(int(p["year"]), int(p["month"]), int(p["day"]), int(p["hour"]), int(p["min"]),
                                 int(p["second"]), tzinfo=dt.UTC).timestamp() + p["nano"] * 1e-9
                     if d else np.nan for p, d in zip(ok, dated, strict=False)])
    week_dated = np.round((utc_unix_to_gps_s(unix) - tow) / WEEK_S)
    # an epoch without a valid date takes the week of the next dated one, corrected across a rollover
    idx = np.flatnonzero(dated)
    ref = idx[np.clip(np.searchsorted(idx, np.arange(len(ok))), 0, len(idx) - 1)]
    dtow = tow - tow[ref]
    week = week_dated[ref] + np.where(dtow < -WEEK_S / 2, 1, np.where(dtow > WEEK_S / 2, -1, 0))
    t_s, week0 = gps_time_base(week * WEEK_S + tow)
    rep.time_offsets_s[f"t_s = GPS seconds of week {week0} (iTOW)"] = 0.0
    lat, lon, h = a("lat"), a("lon"), a("height") * 1e-3
    vel = np.column_stack([a("velE"), a("velN"), -a("velD")]) * 1e-3
    c = [cov.get(int(p["iTOW"])) for p in ok]
    has_pos = np.array([x is not None and x["posCovValid"] == 1 for x in c])
    has_vel = np.array([x is not None and x["velCovValid"] == 1 for x in c])
    cv = lambda k, m: np.array([x[k] if mm else np.nan for x, mm in zip(c, m, strict=False)], float)  # noqa: E731
    sig = np.column_stack([np.where(has_pos, np.sqrt(np.abs(cv("posCovEE", has_pos))), a("hAcc") * 1e-3 / np.sqrt(2)),
                           np.where(has_pos, np.sqrt(np.abs(cv("posCovNN", has_pos))), a("hAcc") * 1e-3 / np.sqrt(2)),
                           np.where(has_pos, np.sqrt(np.abs(cv("posCovDD", has_pos))), a("vAcc") * 1e-3)])
    s_h = np.where(has_vel, np.sqrt(0.5 * (np.abs(cv("velCovNN", has_vel)) + np.abs(cv("velCovEE", has_vel)))),
                   a("sAcc") * 1e-3 / np.sqrt(3))
    s_u = np.where(has_vel, np.sqrt(np.abs(cv("velCovDD", has_vel))), a("sAcc") * 1e-3 / np.sqrt(3))
    sv = np.column_stack([s_h, s_h, s_u])
    rep.findings.append(f"position sigmas from NAV-COV at {int(has_pos.sum())} of {len(ok)} epochs, velocity at {int(has_vel.sum())}")
    if (~has_pos).any() or (~has_vel).any():
        rep.assumptions.append("without NAV-COV: hAcc taken as the 2-D RMS error (hAcc/sqrt(2) per axis), vAcc as the "
                               "vertical 1-sigma, sAcc as the 3-D speed error (sAcc/sqrt(3) per component)")
    if has_pos.any():
        ne = cv("posCovNE", has_pos)
        with np.errstate(invalid="ignore", divide="ignore"):
            rho = np.abs(ne / (sig[:, 0] * sig[:, 1]))[has_pos]
        rep.assumptions.append(f"NAV-COV north-east correlation dropped (gnss.csv holds sigmas only); largest |rho| "
                               f"{float(np.nanmax(rho, initial=0.0)):.3f}")
    floor = 1e-3
    low = ~(sig >= floor)
    if low.any():
        rep.assumptions.append(f"{int(low.sum())} position sigma(s) below 1 mm raised to 1 mm")
    sig = np.where(low, floor, sig)
    sv = np.where(sv >= floor, sv, floor)
    q = np.where(a("carrSoln") == 2, 1, np.where(a("carrSoln") == 1, 2, np.where(a("diffSoln") == 1, 4, 5)))
    return gnss_stream(t_s, lat, lon, h, sig, vel, sv, quality=q, nsat=a("numSV").astype(int))


def convert_ubx(path, out, settings: dict | None = None) -> ConversionReport:
    """``fgnav convert ubx FILE --out DIR``: ``gnss.csv`` (into the dataset in ``DIR`` when there is one)."""
    rep = ConversionReport(name=Path(path).stem, source=str(path), out_dir=str(out),
                           time_base="GPS seconds since the start of the first epoch's GPS week")
    gnss = ubx_to_gnss(path, rep)
    rep.counts["gnss"] = len(gnss)
    intro = "Converted with `fgnav convert ubx` (fgnav.io.formats.ubx, parsed by pyubx2)."
    return add_gnss(out, gnss, {"file": "gnss.csv"}, rep, settings=settings, intro=intro)
