#!/usr/bin/env python3
"""The two real closed walks of x-io's Gait-Tracking (``../shared/data/gait-tracking-walks``) through ``fgnav run``.

Each walk is one foot-mounted x-io NGIMU (``Time (s)``, gyroscope in deg/s, accelerometer in g, about
400 Hz) that ends where it started.  The tool writes a ``dataset.yaml`` into ``OUT/<walk>[-<model>]/`` that
points at the shared CSV by its absolute path and declares its columns and units (``imu.columns``,
``gyro_unit: deg/s``, ``accel_unit: g``; docs/dataset-format.md): the file is read as it is, nothing is
converted or copied.  It then runs ``fgnav run`` twice per walk and stance model (fgnav's defaults, and
:data:`ROLLING_FOOT`, :data:`STANDSTILL_BIAS`, :data:`ROLLING_STANDSTILL` declared as ``pedestrian.stance``):

- **without closure** (``--without closure``): the walk is closed, so the distance between the first
  and the last keyframe (both in a standstill) IS the end-point error; given as a share of the walked
  distance (the horizontal length of the smoothed track);
- **with closure**: the closure factor (0.05 m) then pulls the end to the start; what is left of the
  end error says how well the stance model and the closure agree, not how good the track is.

The IMU noise is ``walk-s7``'s MPU-9250 model (not the NGIMU's own data sheet).  The default stance
model is fgnav's, not chosen on these walks (the SHOE sigmas of
:class:`fgnav.pedestrian.stance.ShoeOptions` were set in an earlier session so that these walks give one
stance per step: stance counts, not end errors, were looked at).  :data:`ROLLING_FOOT`,
:data:`STANDSTILL_BIAS` and :data:`ROLLING_STANDSTILL` were chosen on ``short_walk`` only: ``long_walk`` is their test.

``--upstream`` also runs a reimplementation of the upstream script's method (x-io's Fusion AHRS from
the ``imufusion`` PyPI package, a zero-velocity mask from |earth acceleration| > 3 m/s^2 widened by
0.1 s as the script's two passes do, velocity integrated in motion with its drift removed linearly over each motion, position
integrated), written here from the upstream description, not copied; its figure is the 3-D distance
between the first and last position, as upstream prints it.

    PYTHONPATH=. .venv/bin/python tools/xio_walks.py --out /tmp/xio [--upstream]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

#: ../shared/data beside the repository, or $FGNAV_SHARED_DATA (as the tests find it)
SHARED = Path(os.environ.get("FGNAV_SHARED_DATA") or Path(__file__).resolve().parents[1].parent / "shared" / "data") \
    / "gait-tracking-walks"
#: the upstream README's figures of its own method: walk -> (end error [m], walked distance "~" [m])
UPSTREAM_README = {"short_walk": (0.082, 25.0), "long_walk": (0.421, 60.0)}
#: the header of both files
COLUMNS = {"t_s": "Time (s)", "gyro_x": "Gyroscope X (deg/s)", "gyro_y": "Gyroscope Y (deg/s)",
           "gyro_z": "Gyroscope Z (deg/s)", "accel_x": "Accelerometer X (g)", "accel_y": "Accelerometer Y (g)",
           "accel_z": "Accelerometer Z (g)"}
#: the walks were recorded in Bristol (x-io's home); the origin only sets gravity and the Earth rate
ORIGIN = {"lat_deg": 51.45, "lon_deg": -2.59, "h_m": 50.0}


def dataset_yaml(csv: Path, stance: dict | None = None, flat_floor: bool = False) -> dict:
    """``dataset.yaml`` of one walk: the shared CSV by absolute path, its columns and units declared;
    ``stance``: the walker's stance model (``pedestrian.stance``), None for fgnav's defaults;
    ``flat_floor``: the floor declared flat (``pedestrian.flat_floor``)."""
    from fgnav.sim.walk_s7 import MPU9250

    noise = {k: v for k, v in MPU9250.items() if k != "rate_hz"}
    return {"name": f"xio-{csv.stem}", "description": f"x-io NGIMU foot walk {csv} (read as it is)",
            "origin": ORIGIN,
            "imu": {"file": str(csv), "rate_hz": 400.0, "axes": "FLU", "noise": noise, "columns": COLUMNS,
                    "time_unit": "s", "gyro_unit": "deg/s", "accel_unit": "g"},
            "pedestrian": {"feet": [{"name": "foot", "imu_file": str(csv)}], "closed_loop": True,
                           **({"stance": stance} if stance else {}), **({"flat_floor": True} if flat_floor else {})}}


def end_point(traj: pd.DataFrame) -> dict:
    """First and last keyframe (both standing): their distance, the track's horizontal length."""
    p = traj[["e_m", "n_m", "u_m"]].to_numpy()
    d = p[-1] - p[0]
    walked = float(np.sum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)))
    return {"end_h_m": float(np.hypot(d[0], d[1])), "end_3d_m": float(np.linalg.norm(d)), "walked_m": walked,
            "end_h_pct": 100.0 * float(np.hypot(d[0], d[1])) / walked, "end_3d_pct": 100.0 * float(np.linalg.norm(d)) / walked,
            "p_end_m": p[-1].tolist()}


def run_fgnav(csv: Path, out: Path, stance: dict | None = None, tag: str = "", flat_floor: bool = False) -> dict:
    """``fgnav run`` on one walk without and with the closure (``stance``: declared in its dataset.yaml)."""
    from fgnav.cli import main as fgnav

    ds = out / (csv.stem + (f"-{tag}" if tag else ""))
    ds.mkdir(parents=True, exist_ok=True)
    (ds / "dataset.yaml").write_text(yaml.safe_dump(dataset_yaml(csv, stance, flat_floor), sort_keys=False))
    row = {}
    for case, extra in (("no_closure", ["--without", "closure"]), ("closure", [])):
        o = out / f"{ds.name}-{case}"
        code = fgnav(["run", str(ds), "--out", str(o), "--quiet", *extra])
        if code != 0:
            raise SystemExit(f"fgnav run {ds} {' '.join(extra)} exited {code}")
        summary = json.loads((o / "summary.json").read_text())
        row[case] = {**end_point(pd.read_csv(o / "trajectory.csv")), "integrity": summary["integrity"]["status"],
                     "integrity_reasons": summary["integrity"]["reasons"],
                     "stances": summary["solver"]["stances"]["foot"]}
    return row


#: stance settings for a foot that rolls (chosen on short_walk only, so long_walk is the test): every
#: SHOE stance of these walks turns the foot by 4-10 deg (gyro-integrated), which fgnav's default hold
#: (0.05 deg/sqrt(s), a flat still foot as walk-s7's) cannot take; the ends of each stance trimmed by
#: 0.1 s and the rotation hold loosened to 0.5 deg/sqrt(s)
ROLLING_FOOT = {"trim_s": 0.1, "hold_deg_per_sqrt_s": 0.5}
#: ROLLING_FOOT with the gyro bias from the quiet part of the starting standstill (fgnav.pedestrian.foot_model),
#: the one change the controlled experiment (tools/xio_experiment.py, short_walk) pointed at
STANDSTILL_BIAS = {**ROLLING_FOOT, "standstill_gyro_bias": True}
#: STANDSTILL_BIAS's best on short_walk of a grid of trim 0.1 / 0.15 s, zero-velocity sigma 0.01 / 0.03 m/s,
#: position hold 0.002 / 0.02 m/sqrt(s) (8 runs, 0.084-0.210 m); chosen there, long_walk is its test
ROLLING_STANDSTILL = {"trim_s": 0.15, "speed_sigma_mps": 0.03, "hold_deg_per_sqrt_s": 0.5, "standstill_gyro_bias": True}
#: the stance models the tool runs: name -> (declared stance, folder tag)
#: name -> (stance model, folder tag, floor declared flat); the last row adds ``pedestrian.flat_floor`` to
#: ROLLING_STANDSTILL: an assumption a walker would declare (one level, no stairs) which SOURCE.md does
#: not state for these walks, so it is reported as its own row, not as the result
MODELS = {"default": (None, "", False), "rolling_foot": (ROLLING_FOOT, "rolling", False),
          "standstill_bias": (STANDSTILL_BIAS, "standstill", False),
          "rolling_standstill": (ROLLING_STANDSTILL, "rolling-standstill", False),
          "rolling_standstill_flat_floor": (ROLLING_STANDSTILL, "rolling-standstill-flat", True)}


def fusion_attitude(t_s, gyro_dps, accel_g, rate_hz: float = 400.0, bias_dps=None):
    """x-io's Fusion AHRS over the samples, as the upstream script sets it (NWU, gain 0.5, gyro range 2000
    deg/s, acceleration rejection 10 deg, no magnetometer, rejection timeout 5 s; imufusion >= 1.3 takes
    the timeout in seconds).  ``dt`` from the stamps (0 for a repeated one, as upstream).  The gyro offset
    is Fusion's ``Bias`` (the script's ``Offset``) unless ``bias_dps`` (per sample) is given.
    Returns ``R_nwu_s`` (N, 3, 3) and the Earth-frame acceleration (N, 3) [g]."""
    import imufusion
    from scipy.spatial.transform import Rotation

    dt = np.diff(t_s, prepend=t_s[0])
    bias = imufusion.Bias()
    bias.set_settings(imufusion.BiasSettings(sample_rate=rate_hz))
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(imufusion.AhrsSettings(sample_rate=rate_hz, convention=imufusion.CONVENTION_NWU, gain=0.5,
                                             gyroscope_range=2000.0, acceleration_rejection=10.0,
                                             magnetic_rejection=0.0, rejection_timeout=5.0))
    q = np.empty((len(t_s), 4))
    acc = np.empty((len(t_s), 3))
    for k in range(len(t_s)):
        g = bias.update(gyro_dps[k]) if bias_dps is None else gyro_dps[k] - bias_dps[k]
        ahrs.set_sample_period(float(dt[k]))
        ahrs.update_no_magnetometer(g, accel_g[k])
        q[k] = ahrs.get_quaternion()  # w, x, y, z
        acc[k] = ahrs.get_earth_acceleration()
    return Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix(), acc


def upstream_moving(acc_mps2: np.ndarray, rate_hz: float = 400.0) -> np.ndarray:
    """The upstream motion mask: |Earth acceleration| > 3 m/s^2, widened by 0.1 s as the script's two
    passes do (first each sample takes the motion of the m samples from it on, then, on that result, of
    the m samples before it)."""
    from numpy.lib.stride_tricks import sliding_window_view as windows

    moving = np.linalg.norm(acc_mps2, axis=1) > 3.0
    m, n = int(0.1 * rate_hz), len(moving)
    lead = moving.copy()
    lead[:n - m] = windows(moving, m).any(axis=1)[:n - m]
    moving = lead.copy()
    moving[m + 1:] = windows(lead, m).any(axis=1)[1:n - m]
    return moving


def integrate_detrended(t_s: np.ndarray, acc_mps2: np.ndarray, moving: np.ndarray) -> dict:
    """Velocity integrated in motion only (zero where still), each motion's drift removed linearly from
    the last still sample to its end, position integrated; the end error as upstream prints it (3-D
    distance between the first and last position) and horizontally, and the walked distance."""
    from fgnav.masks import true_runs

    dt = np.diff(t_s, prepend=t_s[0])
    v = np.zeros_like(acc_mps2)
    for k in range(1, len(t_s)):
        v[k] = v[k - 1] + dt[k] * acc_mps2[k] if moving[k] else 0.0
    for a, b in true_runs(moving):
        lo, hi = max(a - 1, 0), b - 1
        w = (t_s[lo:hi + 1] - t_s[lo]) / max(t_s[hi] - t_s[lo], 1e-12)
        v[lo:hi + 1] -= v[lo] + w[:, None] * (v[hi] - v[lo])
    p = np.cumsum(dt[:, None] * v, axis=0)
    walked = float(np.sum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)))
    return {"end_3d_m": float(np.linalg.norm(p[-1] - p[0])), "end_h_m": float(np.hypot(*(p[-1, :2] - p[0, :2]))),
            "walked_m": walked}


def upstream_method(csv: Path, rate_hz: float = 400.0) -> dict:
    """The upstream script's method, reimplemented (see the module docstring) on the file's rows as they
    are; positions NWU [m]."""
    raw = pd.read_csv(csv).to_numpy(float)
    t = raw[:, 0]
    _, acc_g = fusion_attitude(t, raw[:, 1:4], raw[:, 4:7], rate_hz)
    acc = 9.81 * acc_g  # upstream's g
    return integrate_detrended(t, acc, upstream_moving(acc, rate_hz))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="folder for the dataset.yaml files, the runs and xio_walks.json")
    ap.add_argument("--upstream", action="store_true", help="also run the upstream method (needs imufusion)")
    a = ap.parse_args()
    if not SHARED.is_dir():
        print(f"skipped: {SHARED} not present (../shared/data is not part of a user's clone)")
        return 0
    out = Path(a.out)
    rows = {}
    for walk in ("short_walk", "long_walk"):
        csv = SHARED / f"{walk}.csv"
        rows[walk] = {name: run_fgnav(csv, out, stance, tag, flat) for name, (stance, tag, flat) in MODELS.items()}
        if a.upstream:
            rows[walk]["upstream_reimplemented"] = upstream_method(csv)
        rows[walk]["upstream_readme"] = dict(zip(("end_m", "walked_m"), UPSTREAM_README[walk], strict=True))
    (out / "xio_walks.json").write_text(json.dumps(rows, indent=1))
    print("| walk | stance model | walked m | `--without closure`: end 3-D m (% of walked), horizontal m | with closure: "
          "end 3-D m, integrity | upstream README end m (~walked m) | upstream reimplemented end 3-D m (%), horizontal m |")
    print("|---|---|---|---|---|---|---|")
    for walk, r in rows.items():
        u, up = r["upstream_readme"], r.get("upstream_reimplemented")
        ups = f"{up['end_3d_m']:.3f} ({100 * up['end_3d_m'] / up['walked_m']:.2f} %), {up['end_h_m']:.3f}" if up else "-"
        for model in MODELS:
            n, c = r[model]["no_closure"], r[model]["closure"]
            print(f"| {walk} | {model} | {n['walked_m']:.1f} | {n['end_3d_m']:.3f} ({n['end_3d_pct']:.2f} %), {n['end_h_m']:.3f} | "
                  f"{c['end_3d_m']:.3f}, {c['integrity']} | {u['end_m']:.3f} (~{u['walked_m']:.0f}) | {ups} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
