#!/usr/bin/env python3
"""Consistency of the pedestrian smoother over N seeds of one ``walk-s7`` walk: ANEES with chi-square bounds.

Each seed is simulated (its own IMU errors and its own declared start spot and heading per foot, drawn
within the stated sigmas) and smoothed with ``fgnav run``'s settings (both feet, closure, the bound,
marginals).  Per seed and state group (position, velocity, attitude; 3 degrees of freedom each) the
NEES is averaged over both feet's keyframes; the ANEES per degree of freedom over the N seeds is then
compared with the two-sided 95 % bounds ``chi2.ppf([0.025, 0.975], 3 N) / (3 N)``
(N = 20: [0.675, 1.388]).  A seed's feet share its bound factors and are not independent, hence one
sample per seed, not per foot.  Each group is also split along its covariance's principal axes (the
mean squared error there in units of its sigma), which says which direction is too loose or too tight.

Each walk is smoothed as ``fgnav run`` would smooth its dataset: the preset declares what its feet do
(``WALKER_STANCE`` and ``WalkS7.mid_swing_distance_m`` in fgnav/sim/walk_s7.py, the magnetometer's noise; docs/pedestrian.md#consistency).
``--undeclared`` simulates without those declarations (``declare_feet=False``: fgnav's defaults), in
folders of their own.

    PYTHONPATH=. .venv/bin/python tools/walk_consistency.py --walk straight-93 --seeds 20 --out /tmp/cons [--undeclared]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

GROUPS = ("position", "velocity", "attitude")


def one_seed(folder: Path, walk: str, seed: int, declare_feet: bool = True) -> dict:
    """Simulate (unless present) and smooth one seed; per-foot NEES and errors against the truth."""
    from fgnav.evaluate import error_table
    from fgnav.io.dataset import read_dataset, read_truth
    from fgnav.pedestrian.walk import solve_walk
    from fgnav.sim import simulate

    if not (folder / "dataset.yaml").is_file():
        simulate("walk-s7", folder, seed=seed, walk=walk, declare_feet=declare_feet)
    rec = read_dataset(folder)
    t0 = time.process_time()
    res = solve_walk(rec)
    cpu = time.process_time() - t0
    out = {"seed": seed, "cpu_s": cpu, "feet": {}}
    for foot in rec.config.pedestrian.feet:
        traj = res.solutions[foot.name].navigation_table()
        err = error_table(traj, read_truth(folder / foot.truth_file))
        tr = traj.iloc[err["row"].to_numpy()].reset_index(drop=True)
        out["feet"][foot.name] = {
            **{f"nees_{g}": err[f"nees_{g}"].to_numpy() for g in GROUPS},
            **{f"axes_{g}": principal_axes(err, tr, g) for g in GROUPS},
            "t_s": err["t_s"].to_numpy(),
            "horiz_rms_m": float(np.sqrt(np.mean(err.err_e_m ** 2 + err.err_n_m ** 2))),
            "heading_rms_deg": float(np.sqrt(np.mean(err.err_heading_deg ** 2))),
            "err_heading_start_deg": float(err.err_heading_deg.iloc[0]),
        }
    return out


ERR_COLUMNS = {"position": ["err_e_m", "err_n_m", "err_u_m"], "velocity": ["err_ve_mps", "err_vn_mps", "err_vu_mps"],
               "attitude": ["err_roll_deg", "err_pitch_deg", "err_heading_deg"]}


def principal_axes(err, traj, group: str) -> np.ndarray:
    """Mean squared error along each principal axis of the group's covariance, in its sigma there,
    smallest axis first (each about 1 when consistent): which direction is too loose or too tight."""
    from fgnav.solution import covariance_from_table

    P = covariance_from_table(traj, group)
    w, V = np.linalg.eigh(P)
    z = np.einsum("kji,kj->ki", V, err[ERR_COLUMNS[group]].to_numpy()) / np.sqrt(w)
    return np.mean(z ** 2, axis=0)


def summarise(runs: list[dict]) -> dict:
    from scipy import stats

    n = len(runs)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 3 * n) / (3 * n)
    out = {"seeds": n, "bounds": [float(lo), float(hi)]}
    for g in GROUPS:
        per_seed = np.array([np.nanmean(np.concatenate([f[f"nees_{g}"] for f in r["feet"].values()])) / 3.0
                             for r in runs])
        a = float(per_seed.mean())
        axes = np.mean([f[f"axes_{g}"] for r in runs for f in r["feet"].values()], axis=0)
        out[g] = {"anees": a, "inside": bool(lo <= a <= hi), "per_seed": per_seed.round(3).tolist(),
                  "principal_axes_small_to_large": axes.round(3).tolist()}
    out["horiz_rms_m"] = [round(f["horiz_rms_m"], 3) for r in runs for f in r["feet"].values()]
    out["cpu_s_mean"] = float(np.mean([r["cpu_s"] for r in runs]))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--walk", default="straight-93")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="folder for the simulated walks and walk_consistency.json")
    ap.add_argument("--undeclared", action="store_true", help="simulate without the preset's declarations of its feet")
    a = ap.parse_args()
    out = Path(a.out)
    runs = []
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        tag = "-undeclared" if a.undeclared else ""
        r = one_seed(out / f"{a.walk}-s{seed}{tag}", a.walk, seed, not a.undeclared)
        runs.append(r)
        print(seed, {n: {k: (round(float(np.nanmean(v)) / 3, 3) if k.startswith("nees") else v) for k, v in f.items()
                         if k != "t_s" and not k.startswith("axes")} for n, f in r["feet"].items()},
              f"cpu {r['cpu_s']:.1f} s", flush=True)
    s = summarise(runs)
    print(f"{a.walk}, {s['seeds']} seeds; 95 % bounds of the ANEES per dof [{s['bounds'][0]:.3f}, {s['bounds'][1]:.3f}]")
    for g in GROUPS:
        print(f"  {g:9s} {s[g]['anees']:.3f}  inside: {s[g]['inside']}; along the covariance's principal axes "
              f"(small to large) {s[g]['principal_axes_small_to_large']}")
    s["declared"] = not a.undeclared
    (out / f"walk_consistency_{a.walk}{'_undeclared' if a.undeclared else ''}.json").write_text(json.dumps(s, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
