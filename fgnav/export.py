"""A run's trajectory in the formats other tools read: KML, GPX, GeoJSON, TUM, KITTI, plain CSV.

Thin adapters over well-kept writers (``simplekml``, ``gpxpy``, evo's TUM/KITTI writers, ``json``):
fgnav supplies only what they cannot know -- which frame the poses are in, what the horizontal sigma
is, where the GNSS outages were. Every file is written atomically. Formats, frames and units:
docs/outputs.md.

The input is a run's output folder (``trajectory.csv`` and ``summary.json``, see README "Output"), so
an export never needs the dataset. The horizontal sigma ``sigma_h_m`` is the distance RMS of the
position covariance, ``sqrt(sigma_e^2 + sigma_n^2)`` (what fgnav prints as "horizontal 1-sigma"): a
2-D error is within it about 63-68 % of the time.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pandas as pd

from .earth import LocalFrame
from .errors import ConfigError, DataError
from .io import atomic
from .transform import euler_to_R_nb

PathLike = str | os.PathLike

FORMATS = ("kml", "gpx", "geojson", "tum", "kitti", "csv")

#: horizontal-sigma classes of the KML/GeoJSON track colours [m]: upper bounds, the last open
SIGMA_CLASSES_M = (0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0)
#: one colour per class, green (good) to dark red (poor), as (r, g, b)
SIGMA_COLOURS_RGB = ((0, 104, 55), (26, 152, 80), (102, 189, 99), (166, 217, 106), (254, 224, 139), (253, 174, 97),
                     (244, 109, 67), (215, 48, 39))
#: XML namespace of fgnav's GPX extension elements
GPX_NAMESPACE = "https://fgnav.dev/xmlschemas/gpx-sigma/1"


@dataclass(frozen=True)
class RunOutput:
    """What the exporters read from a run's output folder."""

    folder: Path
    traj: pd.DataFrame
    summary: dict
    frame: LocalFrame

    @property
    def name(self) -> str:
        return str(self.summary.get("dataset", {}).get("name", self.folder.name))

    @property
    def outages_s(self) -> list[tuple[float, float]]:
        """GNSS outages of the run: (start_s, end_s) between consecutive used GNSS epochs."""
        return [(float(a), float(b)) for a, b in self.summary.get("gnss_outages", [])]

    @property
    def sigma_h_m(self) -> np.ndarray:
        """Horizontal 1-sigma (distance RMS) per keyframe [m]; NaN where the run has no covariances."""
        return np.hypot(self.traj["sigma_e_m"].to_numpy(float), self.traj["sigma_n_m"].to_numpy(float))

    def in_outage(self) -> np.ndarray:
        """Boolean per keyframe: strictly inside a GNSS outage."""
        t = self.traj["t_s"].to_numpy(float)
        m = np.zeros(len(t), bool)
        for a, b in self.outages_s:
            m |= (t > a) & (t < b)
        return m

    def R_wb(self) -> np.ndarray:
        """Attitude of the body (IMU) in the working frame, from the local-level roll/pitch/heading."""
        tr = self.traj
        R_nb = euler_to_R_nb(tr["roll_deg"].to_numpy(float), tr["pitch_deg"].to_numpy(float), tr["heading_deg"].to_numpy(float))
        return self.frame.R_wn(tr["lat_deg"].to_numpy(float), tr["lon_deg"].to_numpy(float)) @ R_nb

    def p_w(self) -> np.ndarray:
        """Position of the IMU in the working frame [m]."""
        return self.traj[["e_m", "n_m", "u_m"]].to_numpy(float)


def read_run(folder: PathLike) -> RunOutput:
    """Read ``trajectory.csv`` and ``summary.json`` of a run's output folder."""
    folder = Path(folder)
    tp, sp = folder / "trajectory.csv", folder / "summary.json"
    for p in (tp, sp):
        if not p.is_file():
            raise DataError(p, f"not found: is {folder} the --out folder of 'fgnav run'?")
    traj = pd.read_csv(tp)
    need = ["t_s", "lat_deg", "lon_deg", "h_m", "e_m", "n_m", "u_m", "roll_deg", "pitch_deg", "heading_deg",
            "sigma_e_m", "sigma_n_m", "sigma_u_m"]
    missing = [c for c in need if c not in traj]
    if missing:
        raise DataError(tp, f"missing columns {', '.join(missing)} (not a fgnav trajectory)", field=missing[0])
    if len(traj) == 0:
        raise DataError(tp, "no keyframes")
    try:
        summary = json.loads(sp.read_text())
        o = summary["origin"]
        frame = LocalFrame(float(o["lat_deg"]), float(o["lon_deg"]), float(o["h_m"]))
    except (ValueError, KeyError, TypeError) as exc:
        raise DataError(sp, f"cannot read the working-frame origin: {exc}", field="origin") from None
    return RunOutput(folder, traj, summary, frame)


def sigma_class(sigma_h_m: np.ndarray) -> np.ndarray:
    """Index into :data:`SIGMA_CLASSES_M` / :data:`SIGMA_COLOURS_RGB` of each sigma (NaN: the last class)."""
    s = np.where(np.isfinite(sigma_h_m), sigma_h_m, np.inf)
    return np.searchsorted(np.asarray(SIGMA_CLASSES_M), s, side="left")


def class_label(k: int) -> str:
    """Human label of sigma class ``k``, e.g. ``"sigma_h 0.3-1 m"``."""
    lo = 0.0 if k == 0 else SIGMA_CLASSES_M[k - 1]
    return f"sigma_h > {lo:g} m" if k == len(SIGMA_CLASSES_M) else f"sigma_h {lo:g}-{SIGMA_CLASSES_M[k]:g} m"


def track_breaks(t_s: np.ndarray, max_gap_s: float | None = None) -> np.ndarray:
    """Indices where a new piece of track starts because the keyframes are more than ``max_gap_s`` apart
    (default 10 median intervals, at least 5 s): no line is drawn across a gap in the solution."""
    if len(t_s) < 2:
        return np.zeros(0, int)
    d = np.diff(t_s)
    thr = max_gap_s if max_gap_s is not None else max(10.0 * float(np.median(d)), 5.0)
    return np.flatnonzero(d > thr) + 1


def _runs(labels: np.ndarray, breaks: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` index ranges of equal label, split at ``breaks``. Consecutive ranges share their
    boundary point (``stop`` of one is included in it) so that the coloured pieces of a line join."""
    cut = np.zeros(len(labels), bool)
    cut[1:] = labels[1:] != labels[:-1]
    starts = np.union1d(np.flatnonzero(cut), breaks)
    starts = np.union1d([0], starts).astype(int)
    brk = set(int(b) for b in breaks)
    out = []
    for i, s in enumerate(starts):
        e = int(starts[i + 1]) if i + 1 < len(starts) else len(labels)
        join = e < len(labels) and e not in brk  # extend to the next piece's first point
        out.append((int(s), e + 1 if join else e))
    return out


def _time(origin: datetime | None, t_s: float) -> datetime | None:
    return None if origin is None else origin + timedelta(seconds=float(t_s))


# --- writers -----------------------------------------------------------------------------------------

def write_kml(run: RunOutput, path: PathLike, time_origin: datetime | None = None) -> None:
    """Google Earth KML: the track coloured by horizontal sigma (one folder per class), the GNSS outages
    as thick red pieces with a start marker each, and the start and end points.

    Altitudes are clamped to the ground: KML's absolute altitude is above mean sea level, fgnav's
    ``h_m`` above the ellipsoid, and a vehicle track is read on the ground.
    """
    import simplekml

    tr = run.traj
    lat, lon, t = tr["lat_deg"].to_numpy(), tr["lon_deg"].to_numpy(), tr["t_s"].to_numpy()
    sig = run.sigma_h_m
    cls = sigma_class(sig)
    breaks = track_breaks(t)
    kml = simplekml.Kml(name=f"fgnav: {run.name}")
    kml.document.description = (f"fgnav trajectory of {run.name}; colour: horizontal 1-sigma sqrt(sigma_e^2 + sigma_n^2); "
                                f"{len(run.outages_s)} GNSS outages")
    styles = []
    for r, g, b in SIGMA_COLOURS_RGB:
        st = simplekml.Style()
        st.linestyle.color = simplekml.Color.rgb(r, g, b)
        st.linestyle.width = 4
        styles.append(st)
    folders = {}
    for s, e in _runs(cls, breaks):
        k = int(cls[s])
        if k not in folders:
            folders[k] = kml.newfolder(name=class_label(k))
        f = folders[k]
        coords = list(zip(lon[s:e].tolist(), lat[s:e].tolist(), strict=False))
        name = f"t {t[s]:.2f}-{t[e - 1]:.2f} s"
        if len(coords) >= 2:
            ls = f.newlinestring(name=name, coords=coords)
            ls.tessellate = 1
        else:  # a lone keyframe between two gaps: a LineString needs two points
            ls = f.newpoint(name=name, coords=coords)
        ls.altitudemode = simplekml.AltitudeMode.clamptoground
        ls.style = styles[k]
        ls.description = f"horizontal 1-sigma {np.nanmin(sig[s:e]):.3f}-{np.nanmax(sig[s:e]):.3f} m"
        if time_origin is not None:
            ls.timespan.begin = _time(time_origin, t[s]).isoformat()
            ls.timespan.end = _time(time_origin, t[e - 1]).isoformat()
    if run.outages_s:
        fo = kml.newfolder(name="GNSS outages")
        ost = simplekml.Style()
        ost.linestyle.color = simplekml.Color.rgb(200, 0, 0)
        ost.linestyle.width = 8
        ost.iconstyle.color = simplekml.Color.rgb(200, 0, 0)
        for a, b in run.outages_s:
            m = np.flatnonzero((t >= a) & (t <= b))
            if len(m) == 0:
                continue
            desc = f"no GNSS used from t = {a:.2f} s to {b:.2f} s ({b - a:.1f} s)"
            ls = fo.newlinestring(name=f"GNSS outage {b - a:.1f} s", coords=list(zip(lon[m].tolist(), lat[m].tolist(), strict=False)))
            ls.altitudemode = simplekml.AltitudeMode.clamptoground
            ls.style = ost
            ls.description = desc
            pt = fo.newpoint(name=f"outage {b - a:.0f} s", coords=[(float(lon[m[0]]), float(lat[m[0]]))])
            pt.style = ost
            pt.description = desc
    for i, label in ((0, "start"), (len(t) - 1, "end")):
        pt = kml.newpoint(name=label, coords=[(float(lon[i]), float(lat[i]))])
        pt.description = f"t = {t[i]:.3f} s, h = {tr['h_m'].iloc[i]:.2f} m (ellipsoidal), horizontal 1-sigma {sig[i]:.3f} m"
    atomic.write_text(path, _valid_ids(kml.kml()))


#: children of a KML feature that the OGC schema places after its styles (StyleSelector)
_AFTER_STYLES = {"Region", "Metadata", "ExtendedData", "Schema", "Folder", "Document", "Placemark", "NetworkLink",
                 "GroundOverlay", "ScreenOverlay", "PhotoOverlay", "Point", "LineString", "LinearRing", "Polygon",
                 "MultiGeometry", "Model", "Track", "MultiTrack"}


def _valid_ids(kml_text: str) -> str:
    """Make simplekml's output valid against the OGC KML 2.2 schema (which Google Earth does not need but
    validators do; fastkml's validator found both):

    - simplekml numbers its objects (``id="8"``, ``<styleUrl>#8</styleUrl>``); an ``xs:ID`` may not start
      with a digit, so the ids are prefixed;
    - simplekml writes a feature's ``Style`` first, the schema wants it after ``name``, ``description``,
      the time primitive and ``styleUrl``, so styles are moved there.
    """
    from lxml import etree

    root = etree.fromstring(kml_text.encode("utf-8"))
    for el in root.iter():
        if not isinstance(el.tag, str):
            continue
        i = el.get("id")
        if i is not None and i[:1].isdigit():
            el.set("id", f"fgnav{i}")
        if etree.QName(el).localname == "styleUrl" and el.text and el.text.startswith("#") and el.text[1:2].isdigit():
            el.text = f"#fgnav{el.text[1:]}"
        styles = [c for c in el if isinstance(c.tag, str) and etree.QName(c).localname in ("Style", "StyleMap")]
        if styles:
            for c in styles:
                el.remove(c)
            rest = list(el)
            at = next((k for k, c in enumerate(rest) if isinstance(c.tag, str) and etree.QName(c).localname in _AFTER_STYLES),
                      len(rest))
            for k, c in enumerate(styles):
                el.insert(at + k, c)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True).decode("utf-8")


def write_gpx(run: RunOutput, path: PathLike, time_origin: datetime | None = None) -> None:
    """GPX 1.1 track, one segment per unbroken piece; each point carries its ellipsoidal height as
    ``ele`` and, as extension elements in :data:`GPX_NAMESPACE`, ``t_s`` (dataset time), ``sigma_h_m``
    (horizontal 1-sigma, the metric counterpart of a receiver's HDOP), ``sigma_u_m`` and ``gnss_outage``.

    GPX's ``time`` needs an absolute epoch, which a dataset's time base does not have: give
    ``time_origin`` (the UTC time of ``t_s = 0``) to write it.
    """
    import xml.etree.ElementTree as ET

    import gpxpy.gpx

    tr = run.traj
    lat, lon, h, t = (tr[c].to_numpy(float) for c in ("lat_deg", "lon_deg", "h_m", "t_s"))
    sig, sig_u, out = run.sigma_h_m, tr["sigma_u_m"].to_numpy(float), run.in_outage()
    gpx = gpxpy.gpx.GPX()
    gpx.creator = "fgnav"
    gpx.nsmap["fgnav"] = GPX_NAMESPACE
    track = gpxpy.gpx.GPXTrack(name=run.name, description="fgnav smoothed trajectory of the IMU")
    gpx.tracks.append(track)
    bounds = np.concatenate([[0], track_breaks(t), [len(t)]])
    for s, e in zip(bounds[:-1], bounds[1:], strict=False):
        seg = gpxpy.gpx.GPXTrackSegment()
        for i in range(s, e):
            p = gpxpy.gpx.GPXTrackPoint(latitude=float(lat[i]), longitude=float(lon[i]), elevation=float(h[i]),
                                        time=_time(time_origin, t[i]))
            for key, val in (("t_s", f"{t[i]:.6f}"), ("sigma_h_m", f"{sig[i]:.4f}"), ("sigma_u_m", f"{sig_u[i]:.4f}"),
                             ("gnss_outage", "1" if out[i] else "0")):
                el = ET.Element(f"{{{GPX_NAMESPACE}}}{key}")
                el.text = val
                p.extensions.append(el)
            seg.points.append(p)
        track.segments.append(seg)
    atomic.write_text(path, gpx.to_xml(version="1.1"))


def geojson_dict(run: RunOutput) -> dict:
    """RFC 7946 FeatureCollection: one Point per keyframe with its time, sigmas and outage flag as
    properties, one LineString per unbroken piece of track and one per GNSS outage.

    Coordinates are ``[lon, lat, h]`` (WGS84; ``h`` ellipsoidal, metres).
    """
    tr = run.traj
    lat, lon, h, t = (tr[c].to_numpy(float) for c in ("lat_deg", "lon_deg", "h_m", "t_s"))
    sig, out, cls = run.sigma_h_m, run.in_outage(), sigma_class(run.sigma_h_m)
    sig_cols = [c for c in tr.columns if c.startswith("sigma_")]
    props = tr[["t_s", "roll_deg", "pitch_deg", "heading_deg", *sig_cols]].astype(float).round(6)
    coords = np.round(np.column_stack([lon, lat, h]), 9).tolist()

    def clean(d):
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}

    feats = []
    for i, rec in enumerate(props.to_dict("records")):
        p = clean({**rec, "sigma_h_m": round(float(sig[i]), 6), "sigma_class": class_label(int(cls[i])),
                   "gnss_outage": bool(out[i])})
        feats.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": coords[i]}, "properties": p})
    bounds = np.concatenate([[0], track_breaks(t), [len(t)]])
    for s, e in zip(bounds[:-1], bounds[1:], strict=False):
        if e - s >= 2:
            feats.append({"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords[s:e]},
                          "properties": {"kind": "track", "t_start_s": float(t[s]), "t_end_s": float(t[e - 1])}})
    for a, b in run.outages_s:
        m = np.flatnonzero((t >= a) & (t <= b))
        if len(m) >= 2:
            feats.append({"type": "Feature", "geometry": {"type": "LineString", "coordinates": [coords[j] for j in m]},
                          "properties": {"kind": "gnss_outage", "t_start_s": a, "t_end_s": b, "duration_s": b - a}})
    return {"type": "FeatureCollection", "name": run.name, "features": feats}


def write_geojson(run: RunOutput, path: PathLike) -> None:
    """Write :func:`geojson_dict` as JSON."""
    atomic.write_text(path, json.dumps(geojson_dict(run), separators=(",", ":"), allow_nan=False) + "\n")


def _pose_trajectory(t_s, p_w, R_wb):
    from evo.core.trajectory import PoseTrajectory3D
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R_wb).as_quat()  # x y z w
    return PoseTrajectory3D(positions_xyz=np.asarray(p_w, float), orientations_quat_wxyz=q[:, [3, 0, 1, 2]],
                            timestamps=np.asarray(t_s, float))


def write_tum_poses(path: PathLike, t_s: np.ndarray, p_w: np.ndarray, R_wb: np.ndarray) -> None:
    """TUM file ``t x y z qx qy qz qw`` (evo's writer)."""
    from evo.tools import file_interface

    with atomic.atomic_path(path) as tmp:
        file_interface.write_tum_trajectory_file(str(tmp), _pose_trajectory(t_s, p_w, R_wb))


def write_kitti_poses(path: PathLike, t_s: np.ndarray, p_w: np.ndarray, R_wb: np.ndarray) -> Path:
    """KITTI odometry file (one row-major 3x4 ``[R | p]`` per line, evo's writer) and, beside it,
    ``<stem>.times.txt`` with the time of each line [s] (KITTI's ``times.txt``). Returns the times file."""
    from evo.tools import file_interface

    path = Path(path)
    with atomic.atomic_path(path) as tmp:
        file_interface.write_kitti_poses_file(str(tmp), _pose_trajectory(t_s, p_w, R_wb))
    times = path.with_name(path.stem + ".times.txt")
    atomic.write_text(times, "".join(f"{x:.6f}\n" for x in np.asarray(t_s, float)))
    return times


def write_csv(run: RunOutput, path: PathLike) -> None:
    """Plain CSV: ``t_s, lat_deg, lon_deg, h_m, e_m, n_m, u_m``, velocity, attitude, the 1-sigmas,
    ``sigma_h_m`` and ``gnss_outage`` (0/1), for spreadsheets and tools that read one table."""
    tr = run.traj
    keep = [c for c in tr.columns if not c.startswith("rho_")]
    tab = tr[keep].copy()
    tab["sigma_h_m"] = run.sigma_h_m
    tab["gnss_outage"] = run.in_outage().astype(int)
    atomic.write_csv(path, tab, float_format="%.10g")


def export(run_dir: PathLike, out: PathLike, fmt: str, time_origin: datetime | None = None) -> list[Path]:
    """Export the run in ``run_dir`` to ``out`` in format ``fmt`` (one of :data:`FORMATS`); returns the
    files written."""
    if fmt not in FORMATS:
        raise ConfigError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    run = read_run(run_dir)
    out = Path(out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "kml":
        write_kml(run, out, time_origin)
    elif fmt == "gpx":
        write_gpx(run, out, time_origin)
    elif fmt == "geojson":
        write_geojson(run, out)
    elif fmt == "tum":
        write_tum_poses(out, run.traj["t_s"].to_numpy(float), run.p_w(), run.R_wb())
    elif fmt == "kitti":
        return [out, write_kitti_poses(out, run.traj["t_s"].to_numpy(float), run.p_w(), run.R_wb())]
    else:
        write_csv(run, out)
    return [out]


def truth_poses(dataset: PathLike, at_run: PathLike | None = None, max_gap_s: float = 1.0
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, LocalFrame]:
    """The reference trajectory of a dataset as poses of the IMU in a working frame: ``(t_s, p_w, R_wb, frame)``.

    Without ``at_run``: at the reference's own samples, in the dataset's working frame (the frame
    ``fgnav run`` uses). With ``at_run`` (a run's output folder): in that run's frame, interpolated
    to the run's keyframe times exactly as ``fgnav evaluate`` does (:func:`fgnav.evaluate.interpolate_truth`:
    linear in latitude, longitude and height, slerp in attitude, never across reference gaps longer
    than ``max_gap_s``), so that evo associates every pose with a time difference of zero and
    ``evo_ape`` reproduces evaluate's 3-D RMS.
    """
    from .evaluate import interpolate_truth
    from .io.dataset import read_dataset

    rec = read_dataset(dataset, with_truth=True)
    truth = rec.truth
    if truth is None:
        raise DataError(Path(dataset) / "dataset.yaml", "the dataset has no truth (add a truth: section)", field="truth")
    if truth.rph_deg is None:
        raise DataError(Path(dataset) / rec.config.truth.file, "poses need the reference attitude: add roll_deg, "
                        "pitch_deg, heading_deg", field="roll_deg")
    if at_run is None:
        frame, t = rec.frame, truth.t_s
        lat, lon, h = truth.lat_deg, truth.lon_deg, truth.h_m
        R_nb = euler_to_R_nb(*truth.rph_deg.T)
    else:
        run = read_run(at_run)
        frame, t = run.frame, run.traj["t_s"].to_numpy(float)
        mask, lat, lon, h, _, R_nb = interpolate_truth(truth, t, max_gap_s)
        if not mask.any():
            raise DataError(Path(at_run) / "trajectory.csv", "the run and the dataset's truth do not overlap in time", field="t_s")
        t, lat, lon, h, R_nb = t[mask], lat[mask], lon[mask], h[mask], R_nb[mask]
    p_w = frame.geodetic_to_w(lat, lon, h)
    return t, p_w, frame.R_wn(lat, lon) @ R_nb, frame


def export_truth(dataset: PathLike, out: PathLike, fmt: str = "tum", at_run: PathLike | None = None,
                 max_gap_s: float = 1.0) -> list[Path]:
    """Write the dataset's reference poses (:func:`truth_poses`) as TUM or KITTI; returns the files."""
    t, p_w, R_wb, _ = truth_poses(dataset, at_run, max_gap_s)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "tum":
        write_tum_poses(out, t, p_w, R_wb)
        return [out]
    if fmt == "kitti":
        return [out, write_kitti_poses(out, t, p_w, R_wb)]
    raise ConfigError(f"export-truth writes poses: --format tum or kitti, not {fmt!r}")
