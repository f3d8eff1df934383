"""S6 table: horizontal RMS of least squares, subset rejection (RAIM-like), fgnav's robust estimate per
epoch, the Bayesian sum over hypotheses (reference) and fgnav's smoother with the motion model.

    .venv/bin/python tools/ranging/s6_table.py [--seeds 0 1 2] [--duration 600]

Each seed simulates ``multilateration-s6`` (six stations, 2-D TOA with unknown emission time, sigma 30 m,
one +300 m outlier per epoch) and runs fgnav with the preset's options.yaml (Tukey kernel, GNC).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd
import yaml

from fgnav.evaluate_ranging import comparison_table, snapshot_table
from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions
from fgnav.pipeline import run
from fgnav.sim import simulate


def one_seed(seed: int, duration: float, folder: Path) -> pd.DataFrame:
    d = simulate("multilateration-s6", folder / f"s6-{seed}", seed=seed, duration_s=duration)
    rec = read_dataset(d)
    base = yaml.safe_load((d / "options.yaml").read_text())
    sols = {}
    for label, rob in (("fgnav, motion model, no robust kernel", dict(robust="none", gnc=False)),
                       ("fgnav, motion model, Huber", dict(robust="huber", gnc=False, robust_threshold=3.0)),
                       ("fgnav, motion model, Tukey + GNC", {})):
        opt = RunOptions.model_validate(base)
        opt.progress = False
        for k, v in rob.items():
            setattr(opt.ranging.ranges, k, v)
        sol, _ = run(rec, None, opt)
        sols[label] = sol.navigation_table()
    # per epoch: fgnav's kernel on one epoch uses the same Tukey threshold
    r = base["ranging"]["ranges"]
    snap = snapshot_table(rec, kernel=r["robust"], threshold=r["robust_threshold"], exactly_one=True)
    tab = comparison_table(rec, snap, sols)
    tab.insert(0, "seed", seed)
    return tab


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--duration", type=float, default=600.0)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tabs = [one_seed(s, args.duration, Path(tmp)) for s in args.seeds]
    all_ = pd.concat(tabs, ignore_index=True)
    per = all_.groupby(["method"], sort=False).apply(
        lambda g: pd.Series({"epochs": int(g["epochs"].sum()),
                             "horiz_rms_m": float((g["horiz_rms_m"] ** 2 * g["epochs"]).sum() / g["epochs"].sum()) ** 0.5,
                             "worst_seed_rms_m": float(g["horiz_rms_m"].max()), "horiz_p95_m": float(g["horiz_p95_m"].mean())}),
        include_groups=False)
    pd.set_option("display.width", 160)
    print(all_.to_string(index=False))
    print()
    print(f"S6 over seeds {args.seeds} ({args.duration:g} s each):")
    print(per.to_string(float_format=lambda x: f"{x:.1f}"))
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
