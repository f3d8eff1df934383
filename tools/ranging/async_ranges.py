"""Ranges at their own time stamps against a keyframe per range epoch: CPU of the whole `fgnav run` and
accuracy (docs/ranges.md#ranges-at-their-own-time-stamps).

    .venv/bin/python tools/ranging/async_ranges.py [--only sim|librsf] [--duration 300]

- simulated: a robot without IMU or wheels on a 1 m/s loop in a 24 x 18 m hall with four anchors at
  the corners, ranges of 0.1 m noise; the same trajectory (a) ranged 10 Hz x 4 anchors each at its own
  stamp (one anchor every 25 ms), (b) 10 Hz epochs of four grouped ranges, (c) 10 Hz position fixes
  (a `gnss.csv`, 0.1 m horizontal sigma), each with the timings that apply;
- libRSF indoor UWB as recorded (``fgnav convert librsf-uwb``): keyframe per range against the grid.

CPU is user + system time of the `fgnav run` child process (``resource.getrusage``), the figure that
does not depend on the machine's load; RMS is horizontal against the truth at the output keyframes.
"""
from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from fgnav.earth import LocalFrame
from fgnav.evaluate_ranging import horizontal_errors
from fgnav.io.dataset import read_dataset

ORIGIN = (50.0, 10.0, 200.0)
ANCHORS = ((1, 0.0, 0.0), (2, 24.0, 0.0), (3, 24.0, 18.0), (4, 0.0, 18.0))


def truth_at(t):
    """A rounded loop at 1 m/s (Lissajous-like), positions [m] in the working frame."""
    w = 2 * np.pi / 60.0
    return 12.0 + 8.0 * np.sin(w * t), 9.0 + 6.0 * np.sin(2 * w * t)


def write_sim(folder: Path, kind: str, duration_s: float, seed: int = 0) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    B = np.array([a[1:] for a in ANCHORS])
    ids = np.array([a[0] for a in ANCHORS])
    fr = LocalFrame(*ORIGIN)
    cfg = {"name": f"sim-{kind}", "origin": dict(zip(("lat_deg", "lon_deg", "h_m"), ORIGIN, strict=True)),
           "truth": {"file": "truth.csv"}}
    if kind == "fixes":
        t = np.arange(0.0, duration_s + 1e-9, 0.1)
        x, y = truth_at(t)
        lat, lon, h = fr.w_to_geodetic(np.column_stack([x + rng.normal(0, 0.1, len(t)), y + rng.normal(0, 0.1, len(t)),
                                                        rng.normal(0, 0.1, len(t))]))
        pd.DataFrame({"t_s": t, "lat_deg": lat, "lon_deg": lon, "h_m": h, "sigma_e_m": 0.1, "sigma_n_m": 0.1,
                      "sigma_u_m": 0.1}).to_csv(folder / "gnss.csv", index=False)
        cfg["gnss"] = {"file": "gnss.csv", "lever_arm_b_m": [0.0, 0.0, 0.0]}
        # a dataset without IMU needs a ranges or wheels section: one range at t = 0 (the backbone is the
        # same constant-velocity model; the fixes carry the trajectory)
        x0, y0 = truth_at(np.zeros(1))
        pd.DataFrame({"t_s": [0.0], "beacon_id": [ids[0]], "range_m": np.hypot(x0 - B[0, 0], y0 - B[0, 1]),
                      "sigma_m": 0.1}).to_csv(folder / "ranges.csv", index=False)
    else:
        if kind == "stamped":  # one anchor every 25 ms: 10 Hz per anchor, each at its own stamp
            t = np.arange(0.0, duration_s + 1e-9, 0.025)
            j = np.arange(len(t)) % 4
        else:  # grouped: four ranges at every 10 Hz epoch
            t = np.repeat(np.arange(0.0, duration_s + 1e-9, 0.1), 4)
            j = np.tile(np.arange(4), len(t) // 4)
        x, y = truth_at(t)
        rho = np.hypot(x - B[j, 0], y - B[j, 1])
        pd.DataFrame({"t_s": t, "beacon_id": ids[j], "range_m": rho + rng.normal(0, 0.1, len(t)), "sigma_m": 0.1}).to_csv(
            folder / "ranges.csv", index=False)
    cfg["ranges"] = {"file": "ranges.csv", "dimensions": 2, "offset": {"per": "none", "sigma_m": 0.5},
                     "beacons": {"lever_arm_b_m": [0.0, 0.0, 0.0],
                                 "beacons": [{"id": int(i), "e_m": float(e), "n_m": float(n), "u_m": 0.0} for i, e, n in ANCHORS]}}
    tt = np.arange(0.0, duration_s + 1e-9, 0.01)
    x, y = truth_at(tt)
    lat, lon, h = fr.w_to_geodetic(np.column_stack([x, y, np.zeros_like(x)]))
    pd.DataFrame({"t_s": tt, "lat_deg": lat, "lon_deg": lon, "h_m": h}).to_csv(folder / "truth.csv", index=False)
    (folder / "dataset.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    return folder


def run_cli(data: Path, out: Path, options: dict) -> tuple[float, dict]:
    """``fgnav run`` in a child process: (CPU user + system [s], horizontal errors)."""
    opt = out.with_suffix(".yaml")
    opt.write_text(yaml.safe_dump(options))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-m", "fgnav.cli", "run", str(data), "--out", str(out), "--options", str(opt)],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    rec = read_dataset(data)
    traj = pd.read_csv(out / "trajectory.csv")
    return cpu, horizontal_errors(traj, rec.truth, rec.frame) | {"K": len(traj)}


def row(name, data, out, options, duration_s):
    cpu, h = run_cli(data, out, options)
    print(f"| {name} | {h['K']} | {h['rms_m']:.4f} | {h['max_m']:.4f} | {cpu:.1f} | {60.0 * cpu / duration_s:.2f} |", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", choices=["sim", "librsf"])
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--shared", default=str(Path(__file__).resolve().parents[2] / ".." / "shared" / "data"))
    args = ap.parse_args(argv)
    print("| case | keyframes | RMS [m] | max [m] | CPU [s] | CPU per minute of data [s] |\n|---|---|---|---|---|---|")
    planar = {"ranging": {"kinematic": {"planar": "yes"}}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.only in (None, "sim"):
            d = args.duration
            stamped = write_sim(tmp / "stamped", "stamped", d)
            grouped = write_sim(tmp / "grouped", "grouped", d)
            fixes = write_sim(tmp / "fixes", "fixes", d)
            row("sim, 10 Hz x 4 anchors at own stamps, keyframe per range", stamped, tmp / "o1",
                {"ranging": {"ranges": {"timing": "keyframe"}}}, d)
            row("sim, 10 Hz x 4 anchors at own stamps, interpolated, 0.1 s grid (default)", stamped, tmp / "o2", {}, d)
            row("sim, 10 Hz epochs of 4 grouped ranges (keyframe per epoch, default)", grouped, tmp / "o3", {}, d)
            row("sim, 10 Hz position fixes (and one range at t = 0)", fixes, tmp / "o4", planar, d)
        if args.only in (None, "librsf"):
            from fgnav.io.converters.ranging import convert_librsf_uwb

            lib = tmp / "librsf"
            convert_librsf_uwb(Path(args.shared) / "librsf-indoor-uwb", lib)
            rec = read_dataset(lib)
            d = rec.t_end_s - rec.t_start_s
            row("libRSF as recorded, keyframe per range (default)", lib, tmp / "l1", {}, d)
            for g in (0.1, 0.2, 0.5):
                row(f"libRSF as recorded, interpolated, {g:g} s grid", lib, tmp / f"l{g}",
                    {"ranging": {"ranges": {"timing": "interpolate", "keyframe_interval_s": g}}}, d)


if __name__ == "__main__":
    main()
