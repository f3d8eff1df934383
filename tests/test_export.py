"""Exports (fgnav.export): each file read back by a second, independent reader, and evo on the exported
truth reproducing fgnav evaluate's numbers."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fgnav.cli import main
from fgnav.evaluate import evaluate
from fgnav.evaluate_rpe import relative_errors
from fgnav.export import (
    GPX_NAMESPACE,
    SIGMA_CLASSES_M,
    SIGMA_COLOURS_RGB,
    class_label,
    export,
    export_truth,
    read_run,
    sigma_class,
    track_breaks,
)
from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions
from fgnav.pipeline import run

DEMO = Path(__file__).resolve().parents[1] / "data" / "car-s1-demo"
EVO_BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """The bundled 10-min drive with two GNSS outages withheld (so outages exist to mark)."""
    out = tmp_path_factory.mktemp("export") / "run"
    opt = RunOptions(progress=False)
    opt.gnss.outages = [(300.0, 30.0), (420.0, 20.0)]
    run(read_dataset(DEMO, with_truth=False), out, opt)
    return out


@pytest.fixture(scope="module")
def ramp_run(demo_run, tmp_path_factory):
    """The demo run with its horizontal sigmas scaled from 0.05x to 10x over time, so that the track
    crosses every colour class (the demo's own sigma hardly varies: the receiver's slow bias dominates)."""
    import shutil

    out = tmp_path_factory.mktemp("ramp") / "run"
    shutil.copytree(demo_run, out)
    tab = pd.read_csv(out / "trajectory.csv")
    f = np.geomspace(0.05, 10.0, len(tab))
    tab["sigma_e_m"] *= f
    tab["sigma_n_m"] *= f
    tab.to_csv(out / "trajectory.csv", index=False)
    return out


def _rot_angle(Ra, Rb):
    c = (np.trace(np.swapaxes(Ra, -1, -2) @ Rb, axis1=-2, axis2=-1) - 1) / 2
    return np.arccos(np.clip(c, -1, 1))


def test_tum_from_csv_equals_the_runs_own_tum(demo_run, tmp_path):
    """trajectory.csv -> TUM rebuilds the pipeline's trajectory.tum (written from the solution itself):
    checks the frame and the attitude composition R_wb = R_wn(lat, lon) R_nb(roll, pitch, heading)."""
    from evo.tools import file_interface

    export(demo_run, tmp_path / "t.tum", "tum")
    a = file_interface.read_tum_trajectory_file(str(demo_run / "trajectory.tum"))
    b = file_interface.read_tum_trajectory_file(str(tmp_path / "t.tum"))
    assert a.num_poses == b.num_poses
    np.testing.assert_allclose(b.timestamps, a.timestamps, atol=1e-4)  # csv keeps 10 digits of t_s
    np.testing.assert_allclose(b.positions_xyz, a.positions_xyz, atol=1e-5)
    Ra = np.array([p[:3, :3] for p in a.poses_se3])
    Rb = np.array([p[:3, :3] for p in b.poses_se3])
    assert np.max(_rot_angle(Ra, Rb)) < 1e-6  # rad; csv angles to 1e-7 deg


def test_kitti_poses_and_times(demo_run, tmp_path):
    from evo.tools import file_interface

    files = export(demo_run, tmp_path / "k.txt", "kitti")
    export(demo_run, tmp_path / "t.tum", "tum")
    k = file_interface.read_kitti_poses_file(str(files[0]))
    t = file_interface.read_tum_trajectory_file(str(tmp_path / "t.tum"))
    np.testing.assert_allclose(np.array(k.poses_se3), np.array(t.poses_se3), atol=1e-9)
    times = np.loadtxt(files[1])
    np.testing.assert_allclose(times, t.timestamps, atol=1e-6)


@pytest.mark.parametrize("which", ["demo_run", "ramp_run"])
def test_kml_is_valid_ogc_kml_and_colours_follow_sigma(which, request, tmp_path):
    """Written with simplekml, read back with fastkml validating against the OGC KML 2.2 schema it ships."""
    from fastkml import kml

    demo_run = request.getfixturevalue(which)
    export(demo_run, tmp_path / "t.kml", "kml")
    doc = kml.KML.parse(str(tmp_path / "t.kml"), validate=True).features[0]
    r = read_run(demo_run)
    sig = r.sigma_h_m
    lonlat = np.column_stack([r.traj["lon_deg"], r.traj["lat_deg"]])
    folders = {f.name: f for f in doc.features if type(f).__name__ == "Folder"}
    pieces = []  # (start time, class, coordinates)
    for k in range(len(SIGMA_COLOURS_RGB)):
        f = folders.get(class_label(k))
        for pm in (f.features if f is not None else []):
            t0 = float(re.match(r"t ([-0-9.]+)-", pm.name).group(1))
            pieces.append((t0, k, np.array(pm.geometry.coords)[:, :2], pm.style_url.url))
    pieces.sort(key=lambda x: x[0])
    seq, cls = [], []
    for i, (_, k, xy, _) in enumerate(pieces):
        last = i + 1 < len(pieces) and np.array_equal(xy[-1], pieces[i + 1][2][0])
        keep = xy[:-1] if last else xy  # a piece ends on the next one's first point so the line joins
        seq.append(keep)
        cls += [k] * len(keep)
    # the pieces, in time order, are the whole track once; each point is in its sigma class's folder
    np.testing.assert_allclose(np.concatenate(seq), lonlat, atol=1e-9)
    np.testing.assert_array_equal(cls, sigma_class(sig))
    styles = {}
    for _, k, _, url in pieces:
        styles.setdefault(k, set()).add(url)
    assert all(len(v) == 1 for v in styles.values()) and len({next(iter(v)) for v in styles.values()}) == len(styles)
    if which == "ramp_run":
        assert len(styles) == len(SIGMA_COLOURS_RGB)
    outs = folders["GNSS outages"].features
    assert len([p for p in outs if type(p.geometry).__name__ == "LineString"]) == len(r.outages_s)
    assert any(29.0 < b - a < 32.0 for a, b in r.outages_s) and any(19.0 < b - a < 22.0 for a, b in r.outages_s)


def test_sigma_classes():
    assert len(SIGMA_COLOURS_RGB) == len(SIGMA_CLASSES_M) + 1
    assert list(sigma_class(np.array([0.05, 0.1, 0.15, 3.0, 50.0, np.nan]))) == [0, 0, 1, 5, 7, 7]
    assert list(track_breaks(np.array([0.0, 1.0, 2.0, 30.0, 31.0]))) == [3]


def test_gpx_reads_back_with_gpxpy(demo_run, tmp_path):
    import gpxpy

    t0 = datetime(2024, 5, 1, 8, 0, tzinfo=UTC)
    export(demo_run, tmp_path / "t.gpx", "gpx", time_origin=t0)
    g = gpxpy.parse((tmp_path / "t.gpx").read_text())
    r = read_run(demo_run)
    pts = [p for trk in g.tracks for seg in trk.segments for p in seg.points]
    assert len(pts) == len(r.traj)
    np.testing.assert_allclose([p.latitude for p in pts], r.traj["lat_deg"], atol=1e-12)
    np.testing.assert_allclose([p.longitude for p in pts], r.traj["lon_deg"], atol=1e-12)
    np.testing.assert_allclose([p.elevation for p in pts], r.traj["h_m"], atol=1e-6)
    ext = {e.tag: [] for e in pts[0].extensions}
    for p in pts:
        for e in p.extensions:
            ext[e.tag].append(float(e.text))
    np.testing.assert_allclose(ext[f"{{{GPX_NAMESPACE}}}sigma_h_m"], r.sigma_h_m, atol=6e-5)
    np.testing.assert_array_equal(np.array(ext[f"{{{GPX_NAMESPACE}}}gnss_outage"], bool), r.in_outage())
    dt = np.array([(p.time - t0).total_seconds() for p in pts])
    np.testing.assert_allclose(dt, r.traj["t_s"], atol=1e-3)
    assert pts[0].time == t0 + timedelta(seconds=float(r.traj["t_s"].iloc[0]))


def test_geojson_is_rfc7946_lon_lat_with_sigma_properties(demo_run, tmp_path):
    export(demo_run, tmp_path / "t.geojson", "geojson")
    fc = json.loads((tmp_path / "t.geojson").read_text())
    r = read_run(demo_run)
    pts = [f for f in fc["features"] if f["geometry"]["type"] == "Point"]
    assert fc["type"] == "FeatureCollection" and len(pts) == len(r.traj)
    xy = np.array([f["geometry"]["coordinates"] for f in pts])
    np.testing.assert_allclose(xy[:, 0], r.traj["lon_deg"], atol=1e-8)  # [lon, lat, h]
    np.testing.assert_allclose(xy[:, 1], r.traj["lat_deg"], atol=1e-8)
    np.testing.assert_allclose([f["properties"]["sigma_h_m"] for f in pts], r.sigma_h_m, atol=1e-6)
    np.testing.assert_allclose([f["properties"]["sigma_u_m"] for f in pts], r.traj["sigma_u_m"], atol=1e-6)
    kinds = [f["properties"].get("kind") for f in fc["features"] if f["geometry"]["type"] == "LineString"]
    assert kinds.count("gnss_outage") == len(r.outages_s)


def test_csv_export(demo_run, tmp_path):
    export(demo_run, tmp_path / "t.csv", "csv")
    tab = pd.read_csv(tmp_path / "t.csv")
    r = read_run(demo_run)
    np.testing.assert_allclose(tab["sigma_h_m"], np.hypot(r.traj["sigma_e_m"], r.traj["sigma_n_m"]), rtol=1e-9)
    assert tab["gnss_outage"].sum() == r.in_outage().sum() > 0


def _evo(cmd, *args) -> dict:
    exe = EVO_BIN / cmd
    if not exe.exists():
        pytest.skip(f"{cmd} not installed beside {sys.executable}")
    out = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, check=True).stdout
    return {k: float(v) for k, v in re.findall(r"^\s*(\w+)\s+([-0-9.e+]+)\s*$", out, re.M)}


def test_evo_ape_on_exported_truth_equals_evaluate_3d_rms(demo_run, tmp_path):
    """evo_ape (nearest-time association, no interpolation, no alignment) on export-truth --at equals
    evaluate's 3-D RMS: the reference is interpolated to the keyframe times exactly as evaluate does, so
    evo pairs every pose with a time difference of zero. The two differ only by trajectory.csv's rounding
    of lat/lon to 1e-8 deg (at most 0.6 mm per axis), hence 1 mm."""
    truth = read_dataset(DEMO).truth
    m, _ = evaluate(pd.read_csv(demo_run / "trajectory.csv"), truth)
    rms3 = np.hypot(m["horiz_rms_m"], m["vert_rms_m"])
    assert main(["export-truth", str(DEMO), "--format", "tum", "--output", str(tmp_path / "truth.tum"), "--at", str(demo_run)]) == 0
    ape = _evo("evo_ape", "tum", tmp_path / "truth.tum", demo_run / "trajectory.tum")
    assert abs(ape["rmse"] - rms3) < 1e-3, (ape, rms3)
    # and evo_rpe over 100 m (all pairs) equals evaluate's RPE, which calls evo on the same poses
    rpe = _evo("evo_rpe", "tum", tmp_path / "truth.tum", demo_run / "trajectory.tum", "--delta", "100", "--delta_unit", "m",
               "--all_pairs")
    assert abs(rpe["rmse"] - m["rpe"]["100m"]["trans_rmse_m"]) < 1e-3, (rpe, m["rpe"])


def test_export_truth_at_own_samples(tmp_path):
    from evo.tools import file_interface

    rec = read_dataset(DEMO)
    export_truth(DEMO, tmp_path / "truth.tum", "tum")
    t = file_interface.read_tum_trajectory_file(str(tmp_path / "truth.tum"))
    np.testing.assert_allclose(t.timestamps, rec.truth.t_s)
    np.testing.assert_allclose(t.positions_xyz, rec.frame.geodetic_to_w(rec.truth.lat_deg, rec.truth.lon_deg, rec.truth.h_m), atol=1e-9)


def _circle(n=6000, v_mps=10.0, dt=0.1, r_m=400.0):
    t = np.arange(n) * dt
    s = v_mps * t
    a = s / r_m
    p = np.column_stack([r_m * np.sin(a), r_m * (1 - np.cos(a)), np.zeros(n)])
    R = np.zeros((n, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a), 1.0
    return t, s, p, R


@pytest.mark.slow
def test_rpe_of_a_scale_error_is_k_times_the_distance():
    """An estimate p_est = p_ref + k s(t) u (error growing with distance s along a fixed direction u,
    same attitude) has relative translation error |k (s_j - s_i)| for every pair: evo picks pairs whose
    path length is nearest delta, here within one 1 m step, so the mean is k delta to 1 %."""
    t, s, p, R = _circle()
    k, u = 0.004, np.array([0.6, 0.8, 0.0])
    res = relative_errors(t, p, R, p + k * s[:, None] * u, R)
    for d in (100.0, 1000.0):
        r = res[f"{d:g}m"]
        assert abs(r["trans_mean_m"] - k * d) < 0.01 * k * d
        assert abs(r["trans_pct"] - 100 * k) < 0.01 * 100 * k
        assert r["rot_mean_deg"] < 1e-9


@pytest.mark.slow
def test_rpe_is_blind_to_a_rigid_displacement_and_none_when_too_short():
    t, s, p, R = _circle()
    a = np.radians(30.0)
    Q = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    res = relative_errors(t, p, R, p @ Q.T + [50.0, -20.0, 3.0], Q @ R)
    assert res["100m"]["trans_max_m"] < 1e-9 and res["1000m"]["trans_max_m"] < 1e-9
    short = relative_errors(t[:500], p[:500], R[:500], p[:500], R[:500])  # 500 m of path
    assert short["1000m"] is None and short["100m"]["pairs"] > 0


def test_export_cli_default_paths_and_errors(demo_run, tmp_path, capsys):
    assert main(["export", str(demo_run), "--format", "geojson"]) == 0
    assert (demo_run / "export" / "trajectory.geojson").is_file()
    assert main(["export", str(tmp_path), "--format", "kml"]) != 0  # no run there: a message, no traceback
    assert "trajectory.csv" in capsys.readouterr().err


def test_plot_lines_break_at_gaps_only():
    from fgnav.report.plots import gapped

    t = np.array([0.0, 1.0, 2.0, 40.0, 41.0])
    tt, y = gapped(t, t * 2)
    assert np.isnan(tt[3]) and np.isnan(y[3]) and len(tt) == 6  # one NaN, at the 38 s gap
    np.testing.assert_array_equal(tt[[0, 1, 2, 4, 5]], t)
    tt, = gapped(np.arange(0.0, 10.0, 0.1))
    assert np.isfinite(tt).all()
