"""KITTI raw OXTS folders (``oxts/data/NNNNNNNNNN.txt`` + ``oxts/timestamps.txt``) into IMU, GNSS and truth.

Each ``data/*.txt`` holds one OXTS RT3003 record of 30 values (KITTI devkit ``dataformat.txt``)::

    lat lon alt roll pitch yaw vn ve vf vl vu ax ay az af al au wx wy wz wf wl wu
    pos_accuracy vel_accuracy navstat numsats posmode velmode orimode

- **IMU**: ``wx, wy, wz`` [rad/s] and ``ax, ay, az`` [m/s^2] are about / along the vehicle's x forward,
  y left, z up axes: ``imu.axes: FLU``. Whether ``a*`` holds gravity is checked (the median of ``az``
  near +g: a specific force, used as is; near 0: gravity removed by the unit, added back from roll and
  pitch) and reported. OXTS values are instantaneous samples, not means over the interval as fgnav's
  convention says: at 10 Hz (KITTI's synced data) this aliases the vehicle's vibration; 100 Hz (the
  unsynced *extract* data) is much better.
- **GNSS**: ``lat, lon, alt`` (alt taken as ellipsoidal, which the devkit does not say), sigma
  ``pos_accuracy`` per horizontal axis and twice that vertically (assumed: the vertical accuracy is not
  in the record), velocity ``ve, vn, vu`` with sigma ``vel_accuracy``; ``numsats``; ``posmode`` as quality.
- **Truth**: the same record's position, velocity and attitude: ``roll`` (positive left side up =
  fgnav's right side down), ``pitch`` (positive front down: fgnav's pitch is its negative), ``yaw``
  (0 = east, counter-clockwise: heading = 90 deg - yaw). GNSS and truth are the *same* OXTS INS/GNSS
  solution, not independent: the report says so; use the truth for checks of the pipeline, not accuracy.
- **Time**: ``timestamps.txt`` (``YYYY-MM-DD HH:MM:SS.fffffffff``, the recording computer's clock);
  ``t_s`` = stamp minus ``T0`` (the first stamp floored to a whole second).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ...errors import DataError
from ...recording import Truth
from ...transform import euler_to_R_nb
from ..converters.report import ConversionReport
from .common import finish, gnss_stream

FIELDS = ("lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu", "ax", "ay", "az", "af", "al", "au",
          "wx", "wy", "wz", "wf", "wl", "wu", "pos_accuracy", "vel_accuracy", "navstat", "numsats", "posmode", "velmode",
          "orimode")
#: OXTS RT3003 figures (its data sheet: gyro ARW 0.2 deg/sqrt(h), bias stability 2 deg/h; accel 0.005 m/s^2 class)
OXTS_NOISE = {"gyro_arw_deg_per_sqrt_h": 0.2, "accel_vrw_mps_per_sqrt_h": 0.06, "gyro_bias_initial_sigma_deg_per_h": 100.0,
              "accel_bias_initial_sigma_mps2": 0.05, "gyro_bias_rw_deg_per_h_per_sqrt_h": 2.0,
              "accel_bias_rw_mps2_per_sqrt_h": 0.005}
G0 = 9.80665


def read_oxts(folder) -> tuple[np.ndarray, pd.DataFrame]:
    """``(stamps as datetime64[ns], table of the 30 fields)`` of a KITTI ``oxts`` folder."""
    folder = Path(folder)
    ox = folder / "oxts" if (folder / "oxts").is_dir() else folder
    ts_path, data = ox / "timestamps.txt", ox / "data"
    if not ts_path.is_file() or not data.is_dir():
        raise DataError(ox, "not a KITTI raw OXTS folder (timestamps.txt and data/ expected)")
    lines = [ln.strip() for ln in ts_path.read_text().splitlines() if ln.strip()]
    try:
        stamps = np.array([np.datetime64(ln.replace(" ", "T"), "ns") for ln in lines])
    except ValueError as exc:
        raise DataError(ts_path, f"not a time stamp: {exc}") from None
    files = sorted(data.glob("*.txt"))
    if len(files) != len(stamps):
        raise DataError(ts_path, f"{len(stamps)} time stamps for {len(files)} files in {data}")
    rows = []
    for f in files:
        vals = f.read_text().split()
        if len(vals) != len(FIELDS):
            raise DataError(f, f"expected {len(FIELDS)} values, got {len(vals)}", line=1)
        try:
            rows.append([float(x) for x in vals])
        except ValueError:
            raise DataError(f, "a value is not a number", line=1) from None
    return stamps, pd.DataFrame(rows, columns=list(FIELDS))


def convert_kitti_oxts(src, out, settings: dict | None = None) -> ConversionReport:
    """``fgnav convert kitti DRIVE --out DIR`` (``DRIVE`` holds ``oxts/``, or is it)."""
    stamps, tab = read_oxts(src)
    rep = ConversionReport(name=Path(src).name, source=str(src), out_dir=str(out),
                           time_base="timestamps.txt minus T0 [s]", imu_axes="FLU")
    ns = stamps.astype("datetime64[ns]").astype(np.int64)
    t0 = int(ns[0]) // 10**9 * 10**9
    t_s = (ns - t0) * 1e-9
    rep.time_offsets_s["timestamps.txt clock (Unix s) -> t_s (minus T0, the first stamp floored)"] = -t0 * 1e-9
    d = np.diff(t_s)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0]) + 1
        raise DataError(Path(src), f"time stamp {i + 1} does not follow the one before", line=i + 1)
    rate = float(f"{1.0 / np.median(d):.6g}")
    roll, pitch_fg, heading = tab["roll"].to_numpy() * 180 / np.pi, -tab["pitch"].to_numpy() * 180 / np.pi, \
        np.mod(90.0 - tab["yaw"].to_numpy() * 180 / np.pi, 360.0)
    acc = tab[["ax", "ay", "az"]].to_numpy()
    med_az = float(np.median(acc[:, 2]))
    if abs(med_az - G0) < 1.5:
        rep.findings.append(f"a_z median {med_az:.3f} m/s^2: accelerations hold gravity (specific force), used as they are")
    elif abs(med_az) < 1.5:
        R_nb = euler_to_R_nb(roll, pitch_fg, heading)
        acc = acc + np.einsum("nji,j->ni", R_nb, np.array([0.0, 0.0, G0]))
        rep.findings.append(f"a_z median {med_az:.3f} m/s^2: gravity removed by the unit; added back from roll and pitch")
    else:
        rep.warnings.append(f"a_z median {med_az:.3f} m/s^2 is neither near g nor near 0: used as it is")
    imu = pd.DataFrame({"t_s": t_s, "wx_radps": tab["wx"], "wy_radps": tab["wy"], "wz_radps": tab["wz"],
                        "ax_mps2": acc[:, 0], "ay_mps2": acc[:, 1], "az_mps2": acc[:, 2]})
    if rate < 50:
        rep.warnings.append(f"IMU at {rate:g} Hz from instantaneous OXTS samples (KITTI's synced data): vibration aliases; "
                            "use the unsynced 100 Hz extract where there is one")
    pa = np.maximum(tab["pos_accuracy"].to_numpy(), 0.01)
    va = np.maximum(tab["vel_accuracy"].to_numpy(), 0.01)
    sig = np.column_stack([pa, pa, 2.0 * pa])
    vel = tab[["ve", "vn", "vu"]].to_numpy()
    gnss = gnss_stream(t_s, tab["lat"], tab["lon"], tab["alt"], sig, vel, np.column_stack([va, va, va]),
                       quality=tab["posmode"].round().astype(int), nsat=tab["numsats"].round().astype(int))
    rep.assumptions += [
        "IMU axes: the vehicle's x forward, y left, z up (imu.axes FLU); OXTS RT3003 noise figures assumed "
        f"{OXTS_NOISE}",
        "alt taken as the ellipsoidal height; GNSS sigma: pos_accuracy per horizontal axis, 2 x pos_accuracy vertical, "
        "vel_accuracy per velocity component (floored at 0.01)",
        "GNSS lever arm [0, 0, 0]: the OXTS solution is of the unit itself",
    ]
    rep.warnings.append("gnss.csv and truth.csv are the same OXTS INS/GNSS solution: the truth is not independent of the GNSS")
    truth = Truth(t_s, tab["lat"].to_numpy(), tab["lon"].to_numpy(), tab["alt"].to_numpy(), vel,
                  np.column_stack([roll, pitch_fg, heading]))
    rep.counts.update(imu=len(imu), gnss=len(gnss), truth=len(t_s))
    raw = {"name": rep.name, "description": f"KITTI raw OXTS {Path(src).name}",
           "imu": {"file": "imu.csv", "format": "rate", "rate_hz": rate, "axes": "FLU", "noise": dict(OXTS_NOISE)},
           "gnss": {"file": "gnss.csv"}, "truth": {"file": "truth.csv", "description": "OXTS solution (same as gnss.csv)"}}
    intro = "Converted with `fgnav convert kitti` (fgnav.io.formats.kitti)."
    return finish(out, raw, rep, {"imu.csv": imu}, gnss=gnss, truth=truth, settings=settings, intro=intro)
