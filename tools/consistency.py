#!/usr/bin/env python3
"""Monte Carlo consistency of the offline smoother on car-s1: ANEES over N seeds with chi-square bounds.

    .venv/bin/python tools/consistency.py --runs 10 --duration 600

Simulates each seed, smooths it, and applies :func:`fgnav.evaluate.anees_consistency` per state group.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np


def consistency(runs: int, duration_s: float, imu_rate_hz: float, first_seed: int = 0, progress: bool = True) -> dict:
    from tqdm import tqdm

    from fgnav.evaluate import anees_consistency, error_table
    from fgnav.io.dataset import read_dataset
    from fgnav.options import RunOptions
    from fgnav.pipeline import run
    from fgnav.sim import simulate

    nees = {"position": [], "velocity": [], "attitude": []}
    rms = []
    with tempfile.TemporaryDirectory(prefix="fgnav-consistency-") as tmp:
        for seed in tqdm(range(first_seed, first_seed + runs), desc="seeds", disable=not progress):
            ds = simulate("car-s1", Path(tmp) / f"s{seed}", seed=seed, duration_s=duration_s, imu_rate_hz=imu_rate_hz)
            rec = read_dataset(ds)
            sol, _ = run(rec, None, RunOptions(progress=False))
            err = error_table(sol.navigation_table(), rec.truth)
            for g in nees:
                nees[g].append(err[f"nees_{g}"].to_numpy())
            rms.append({"horiz_m": float(np.sqrt(np.mean(err.err_e_m**2 + err.err_n_m**2))),
                        "roll_deg": float(np.sqrt(np.mean(err.err_roll_deg**2))),
                        "pitch_deg": float(np.sqrt(np.mean(err.err_pitch_deg**2))),
                        "heading_deg": float(np.sqrt(np.mean(err.err_heading_deg**2)))})
    out = {g: anees_consistency(np.vstack(v), 3) for g, v in nees.items()}
    out["rms"] = {k: float(np.mean([r[k] for r in rms])) for k in rms[0]}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--imu-rate", type=float, default=50.0)
    ap.add_argument("--first-seed", type=int, default=0)
    a = ap.parse_args()
    res = consistency(a.runs, a.duration, a.imu_rate, a.first_seed)
    print(f"car-s1, {a.runs} seeds x {a.duration:.0f} s, IMU {a.imu_rate:g} Hz")
    print(f"{'group':10s} {'ANEES/dof':>10s} {'95% bounds':>16s} {'inside':>7s} {'epochs inside':>14s}")
    for g in ("position", "velocity", "attitude"):
        r = res[g]
        print(f"{g:10s} {r['anees']:10.3f} [{r['bounds'][0]:.3f}, {r['bounds'][1]:.3f}] {str(r['inside']):>7s} "
              f"{100 * r['epoch_fraction_inside']:13.1f}%")
    print("mean RMS over seeds: " + ", ".join(f"{k} {v:.4f}" for k, v in res["rms"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
