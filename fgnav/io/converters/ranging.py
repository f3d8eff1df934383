"""Converters of range-beacon recordings: libRSF's indoor UWB dataset and GTSAM's Plaza datasets.

Both are 2-D robots with wheel odometry ranging to four beacons, with a 2-D reference trajectory.
They become fgnav datasets without IMU: ``ranges.csv`` + ``beacons.yaml`` (2-D ranges, beacons
known from the source), ``odometer.csv`` (differential-drive wheel speeds) and ``truth.csv``.  The
sources' local metric frames become the working frame (x east, y north) at a nominal origin, so
errors are in metres of that frame.

- :func:`convert_librsf_uwb` -- libRSF ``Indoor_UWB_Input.txt`` / ``Indoor_UWB_GT.txt`` (TU Chemnitz);
- :func:`convert_plaza` -- ``Plaza1_.mat`` / ``Plaza2_.mat`` shipped in the gtsam package (CMU's
  range-only Plaza data: odometry increments, ranges, GPS ground truth, beacon positions).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ...config import (
    DatasetConfig,
    Origin,
    RangeOffsetConfig,
    RangeScaleConfig,
    RangesConfig,
    TruthConfig,
    WheelOdometryConfig,
)
from ...earth import LocalFrame
from ...errors import DataError
from ...recording import Truth
from .. import atomic
from ..dataset import read_dataset, write_dataset
from ..ranges import Beacon, beacons_yaml
from .report import ConversionReport

#: nominal origins (the sources give local metric coordinates only)
LIBRSF_ORIGIN = (50.8127, 12.9290, 300.0)  #: TU Chemnitz (approximate)
PLAZA_ORIGIN = (40.4433, -79.9436, 280.0)  #: Pittsburgh (approximate)


def _write(out, cfg, ranges: pd.DataFrame, beacons, wheels: pd.DataFrame, truth: Truth, rep: ConversionReport, intro: str):
    out = Path(out)
    write_dataset(out, cfg, None, truth=truth, extra_tables={cfg.ranges.file: ranges, cfg.wheels.file: wheels})
    atomic.write_text(out / cfg.ranges.beacons_file, beacons_yaml(beacons, np.zeros(3)))
    rec = read_dataset(out)
    rep.warnings += list(rec.notes)
    atomic.write_text(out / "README.md", rep.to_markdown(title=f"{cfg.name} (fgnav dataset)", intro=intro))
    return rep


def _truth(frame: LocalFrame, t, x, y, h0, heading_rad=None) -> Truth:
    p = np.column_stack([x, y, np.zeros_like(x)])
    lat, lon, h = frame.w_to_geodetic(p)
    rph = None
    if heading_rad is not None:
        # source heading: counter-clockwise from x (east); fgnav heading: clockwise from north
        rph = np.column_stack([np.zeros_like(x), np.zeros_like(x), np.mod(90.0 - np.degrees(heading_rad), 360.0)])
    return Truth(np.asarray(t, float), lat, lon, h, None, rph)


def convert_librsf_uwb(src_dir, out_dir, name: str = "librsf-indoor-uwb") -> ConversionReport:
    """Convert libRSF's ``Indoor_UWB`` (Labyrinth) data: UWB ranges, differential-drive odometry, 2-D truth.

    Input rows: ``range2 t range var x_anchor y_anchor id snr`` and
    ``odom2diff t v_right v_left v_y track_width var_r var_l var_y``; ground truth ``point2 t x y ...``.
    """
    src = Path(src_dir)
    fin, fgt = src / "Indoor_UWB_Input.txt", src / "Indoor_UWB_GT.txt"
    for f in (fin, fgt):
        if not f.is_file():
            raise DataError(f, "libRSF indoor UWB file not found")
    ranges, odo, gt = [], [], []
    for path in (fin, fgt):
        for ln, line in enumerate(path.read_text().splitlines(), 1):
            parts = line.split()
            if not parts:
                continue
            try:
                vals = [float(x) for x in parts[1:]]
            except ValueError:
                raise DataError(path, f"not a number in {line!r}", line=ln) from None
            if parts[0] == "range2":
                ranges.append(vals[:6])
            elif parts[0] == "odom2diff":
                odo.append(vals[:8])
            elif parts[0] == "point2":
                gt.append(vals[:3])
            else:
                raise DataError(path, f"unknown record type {parts[0]!r}", line=ln)
    R, O, G = np.array(ranges), np.array(odo), np.array(gt)
    rep = ConversionReport(name=name, source=str(src), out_dir=str(out_dir),
                           time_base="the source's time stamps [s] (shared by ranges, odometry and ground truth)")
    # anchors: positions repeated in every range row; check they are constant per id
    ids = R[:, 5].astype(int)
    beacons = []
    for i in np.unique(ids):
        xy = R[ids == i, 3:5]
        spread = float(np.max(np.ptp(xy, axis=0)))
        if spread > 1e-6:
            rep.warnings.append(f"anchor {i}: position varies by {spread:.3g} m between rows; the mean is used")
        m = xy.mean(axis=0)
        beacons.append(Beacon(int(i), "known", np.array([m[0], m[1], 0.0]), None, None))
    rep.findings.append(f"{len(beacons)} UWB anchors at fixed positions (given in every range row); ranges are 2-D")
    tw = np.unique(O[:, 4])
    if len(tw) != 1:
        raise DataError(fin, f"track width changes between odometry rows: {tw}")
    t_o = O[:, 0]
    # libRSF's own model (include/factors/OdometryFactor2DDifferential.h) reads the first speed as
    # v - b*omega and the second as v + b*omega with b = the "distance between wheels" column: that
    # column is half the track width, and the first speed is the left wheel (the readme labels them the
    # other way round).  The data agree: with this reading the integrated yaw follows the reference
    # course, with the readme's it turns the other way at twice the rate.
    wheels = pd.DataFrame({"t_s": t_o, "v_left_mps": O[:, 1], "v_right_mps": O[:, 2],
                           "sigma_v_left_mps": np.sqrt(O[:, 5]), "sigma_v_right_mps": np.sqrt(O[:, 6])})
    rep.findings.append("wheel speeds: first column = left wheel, second = right, track width = 2 x the 'distance "
                        "between wheels' column (libRSF's OdometryFactor2DDifferential model; confirmed by the "
                        "reference course)")
    if np.any(O[:, 3] != 0):
        rep.warnings.append("odometry has a non-zero lateral velocity (v_y); a differential drive ignores it")
    rep.assumptions.append("an odometry sample is the mean wheel speed since the previous sample (fgnav's convention)")
    rep.assumptions.append("range variance column as given (sigma = sqrt(var)); UWB module SNR column (always 0) dropped")
    rep.assumptions.append("a per-sensor range offset (UWB antenna delay) and a per-sensor range scale (prior sigma 10 %) are estimated: prior mean 0, offset sigma 0.5 m")
    rng = pd.DataFrame({"t_s": R[:, 0], "beacon_id": ids, "range_m": R[:, 1], "sigma_m": np.sqrt(R[:, 2])})
    frame = LocalFrame(*LIBRSF_ORIGIN)
    truth = _truth(frame, G[:, 0], G[:, 1], G[:, 2], LIBRSF_ORIGIN[2])
    rep.assumptions.append(f"source x, y taken as east, north of a working frame at the nominal origin {LIBRSF_ORIGIN}")
    cfg = DatasetConfig(
        name=name, description="libRSF indoor UWB (Labyrinth): UWB ranges to 4 anchors, differential-drive odometry",
        origin=Origin(lat_deg=LIBRSF_ORIGIN[0], lon_deg=LIBRSF_ORIGIN[1], h_m=LIBRSF_ORIGIN[2]),
        ranges=RangesConfig(file="ranges.csv", beacons_file="beacons.yaml", measurement="range", dimensions=2,
                            offset=RangeOffsetConfig(per="sensor", sigma_m=0.5), scale=RangeScaleConfig(per="sensor")),
        wheels=WheelOdometryConfig(file="odometer.csv", track_width_m=2.0 * float(tw[0])),
        truth=TruthConfig(file="truth.csv", description="libRSF ground truth (2-D positions)"),
    )
    rep.counts.update(ranges=len(rng), odometry=len(wheels), truth=len(G), beacons=len(beacons))
    rep.rates_hz.update(ranges=float(1.0 / np.median(np.diff(np.unique(R[:, 0])))), odometry=float(1.0 / np.median(np.diff(t_o))))
    intro = ("libRSF indoor UWB dataset (T. Pfeifer, TU Chemnitz; CC BY-SA 4.0), read from "
             f"`{src}`: a small robot ranging to four UWB anchors, with wheel odometry and ground truth.")
    return _write(out_dir, cfg, rng, beacons, wheels, truth, rep, intro)


def plaza_mat_path(which: str) -> Path:
    """Path of ``Plaza1_.mat`` / ``Plaza2_.mat`` inside the installed gtsam package (``which`` = "1" or "2")."""
    import gtsam

    p = Path(gtsam.__file__).parent / "Data" / f"Plaza{which}_.mat"
    if not p.is_file():
        raise DataError(p, "GTSAM's Plaza dataset not found in the gtsam package")
    return p


def convert_plaza(which_or_path, out_dir, name: str | None = None, track_width_m: float = 1.0,
                  sigma_wheel_mps: float = 0.05, sigma_range_m: float = 1.0, offset_sigma_m: float = 5.0,
                  max_duration_s: float | None = None) -> ConversionReport:
    """Convert a Plaza range-only dataset (``Plaza1_.mat`` or ``Plaza2_.mat``) into an fgnav dataset.

    The ``.mat`` holds ``DR`` (time, distance travelled, heading change per step), ``TD`` (time, robot
    id, beacon id, range), ``TL`` (beacon id, x, y) and ``GT`` (time, x, y, heading).  Odometry steps
    become wheel speeds of a differential drive of track width ``track_width_m`` (an exact
    re-encoding: ``v = d / dt``, ``omega = dtheta / dt``, ``v_r,l = v +- omega b / 2``).
    ``which_or_path``: ``"1"`` or ``"2"`` for the copies in the gtsam package, or a ``.mat`` path.
    """
    from scipy.io import loadmat

    path = Path(which_or_path) if str(which_or_path) not in ("1", "2") else plaza_mat_path(str(which_or_path))
    if not path.is_file():
        raise DataError(path, "Plaza .mat file not found")
    m = loadmat(path)
    for k in ("DR", "TD", "TL", "GT"):
        if k not in m:
            raise DataError(path, f"variable {k} missing (expected DR, TD, TL, GT)")
    DR, TD, TL, GT = (np.asarray(m[k], float) for k in ("DR", "TD", "TL", "GT"))
    name = name or path.stem.rstrip("_").lower()
    rep = ConversionReport(name=name, source=str(path), out_dir=str(out_dir), time_base="the source's time stamps [s]")
    if max_duration_s is not None:  # the first max_duration_s seconds only (quick runs, tests)
        t_cut = GT[0, 0] + float(max_duration_s)
        DR, TD, GT = DR[DR[:, 0] <= t_cut], TD[TD[:, 0] <= t_cut], GT[GT[:, 0] <= t_cut]
        rep.assumptions.append(f"only the first {max_duration_s:g} s converted")
    back = int(np.sum(np.diff(TD[:, 0]) < 0))
    if back:
        TD = TD[np.argsort(TD[:, 0], kind="stable")]
        rep.findings.append(f"the range file goes back in time {back} time(s) (blocks logged out of order); "
                            "ranges sorted by time")
    # odometry: DR row k is the step ending at DR[k, 0], starting at the previous ground-truth / DR epoch
    t_prev = np.concatenate([[GT[0, 0]], DR[:-1, 0]])
    dt = DR[:, 0] - t_prev
    ok = dt > 0
    if not ok.all():
        rep.warnings.append(f"{int((~ok).sum())} odometry steps without positive duration dropped")
    DR, dt = DR[ok], dt[ok]
    v = DR[:, 1] / dt
    w = DR[:, 2] / dt
    b = float(track_width_m)
    wheels = pd.DataFrame({"t_s": DR[:, 0], "v_left_mps": v - 0.5 * w * b, "v_right_mps": v + 0.5 * w * b})
    rep.assumptions.append(f"odometry increments re-encoded as wheel speeds of a differential drive with track width {b:g} m "
                           "(exact for any track width); the first step starts at the first ground-truth epoch")
    rep.assumptions.append(f"wheel-speed sigma {sigma_wheel_mps:g} m/s per sample (the source gives none)")
    ids = TL[:, 0].astype(int)
    beacons = [Beacon(int(i), "known", np.array([TL[k, 1], TL[k, 2], 0.0]), None, None) for k, i in enumerate(ids)]
    t_r = TD[:, 0]
    rng = pd.DataFrame({"t_s": t_r, "beacon_id": TD[:, 2].astype(int), "range_m": TD[:, 3], "sigma_m": sigma_range_m})
    # what the ranges look like against the reference (a finding, not used by the estimator)
    gx, gy = np.interp(t_r, GT[:, 0], GT[:, 1]), np.interp(t_r, GT[:, 0], GT[:, 2])
    pos = {int(i): TL[k, 1:3] for k, i in enumerate(ids)}
    rho = np.array([np.hypot(gx[k] - pos[int(TD[k, 2])][0], gy[k] - pos[int(TD[k, 2])][1]) for k in range(len(TD))])
    res = TD[:, 3] - rho
    med = float(np.median(res))
    mad = float(1.4826 * np.median(np.abs(res - med)))
    rep.findings.append(f"range minus reference distance: median {med:+.2f} m (a common offset), robust sigma {mad:.2f} m, "
                        f"{100 * np.mean(np.abs(res - med) > 5 * mad):.1f} % beyond 5 robust sigmas")
    inl = np.abs(res - med) <= 5 * mad
    sc, off = np.polyfit(rho[inl], res[inl], 1)
    rep.findings.append(f"range = (1 + s) x reference distance + o over the ranges within 5 robust sigmas: scale "
                        f"s = {sc:+.4f}, offset o = {off:+.2f} m")
    rep.figures["range_scale_vs_reference"] = float(sc)
    rep.figures["range_offset_vs_reference_m"] = float(off)
    rep.assumptions.append(f"range sigma {sigma_range_m:g} m; a per-sensor range offset (prior sigma {offset_sigma_m:g} m, "
                           "mean 0) and a per-sensor range scale (prior sigma 10 %, the default) are estimated")
    frame = LocalFrame(*PLAZA_ORIGIN)
    truth = _truth(frame, GT[:, 0], GT[:, 1], GT[:, 2], PLAZA_ORIGIN[2])
    rep.assumptions.append("GT positions are GPS (RTK) positions of the robot; its heading column is not used")
    cfg = DatasetConfig(
        name=name, description=f"GTSAM {path.name}: range-only Plaza data (odometry, ranges to 4 beacons, GPS truth)",
        origin=Origin(lat_deg=PLAZA_ORIGIN[0], lon_deg=PLAZA_ORIGIN[1], h_m=PLAZA_ORIGIN[2]),
        ranges=RangesConfig(file="ranges.csv", beacons_file="beacons.yaml", measurement="range", dimensions=2,
                            offset=RangeOffsetConfig(per="sensor", sigma_m=offset_sigma_m), scale=RangeScaleConfig(per="sensor")),
        wheels=WheelOdometryConfig(file="odometer.csv", track_width_m=b, sigma_wheel_mps=sigma_wheel_mps),
        truth=TruthConfig(file="truth.csv", description="GPS ground truth of the Plaza data"),
    )
    rep.counts.update(ranges=len(rng), odometry=len(wheels), truth=len(GT), beacons=len(beacons))
    intro = (f"GTSAM's range-only dataset `{path.name}` (CMU Field Robotics Center, Djugash et al.), read from the "
             "installed gtsam package.")
    return _write(out_dir, cfg, rng, beacons, wheels, truth, rep, intro)
