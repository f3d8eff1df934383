#!/usr/bin/env python3
"""Accuracy against lag: the causal online solution at several lags, the batch smoother and the EKF.

Run by hand: ``.venv/bin/python tools/bench/online_lag.py [--dataset sim/car-s1] [--lags 0,1,10,60]``.
Every method sees the same recording and the same run options (keyframes every ``--keyframe-interval``
seconds and at every GNSS epoch) and is scored by :func:`fgnav.evaluate.evaluate` against the
simulation's truth at its own keyframes.  The online figure at lag L is ``trajectory.csv`` of
``fgnav run --mode online --lag L``: each keyframe as estimated L seconds after it (L to L + 2 s: the
older keyframes are written in batches).  Each method runs in its own process.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

KEYS = ("horiz_rms_m", "horiz_max_m", "vert_rms_m", "vel_rms_mps", "roll_rms_deg", "pitch_rms_deg", "heading_rms_deg",
        "heading_max_deg", "anees_position", "anees_velocity", "anees_attitude", "outage_horiz_drift_rms_m")


def one(method: str, dataset: str, lag: float, kf: float, out: str, without: str = "") -> dict:
    """Run one method in this process; return its metrics."""
    from fgnav.evaluate import evaluate, gnss_outages
    from fgnav.graph.problem import Problem
    from fgnav.io.dataset import read_dataset
    from fgnav.kalman import run_ekf
    from fgnav.online import run_online
    from fgnav.options import RunOptions
    from fgnav.pipeline import run

    rec = read_dataset(dataset)
    opt = RunOptions(progress=False)
    opt.keyframes.max_interval_s = kf
    opt.without = [w for w in without.split(",") if w]
    t0 = time.perf_counter()
    res = None
    if method == "batch":
        sol, summ = run(rec, None, opt)
        tab = sol.navigation_table()
        outages = summ["gnss_outages"]
        res = sol.tables.get("gnss_residuals")
    elif method == "ekf":
        p = Problem(rec, opt)
        tab = run_ekf(p).navigation_table()
        outages = gnss_outages(p.gnss.gd.t_s)
    else:
        opt.mode = "online"
        opt.online.lag_s = lag
        _, summ = run_online(rec, out, opt, keep_solution=False)
        tab = pd.read_csv(Path(out) / "trajectory.csv")
        outages = summ["gnss_outages"]
        res = pd.read_csv(Path(out) / "gnss_residuals.csv")
    wall = time.perf_counter() - t0
    m, _ = evaluate(tab, rec.truth, [tuple(o) for o in outages])
    r = {k: m.get(k) for k in KEYS}
    r["wall_s"] = wall
    truth_err = Path(dataset) / "truth_gnss_errors.csv"
    if res is not None and truth_err.is_file():  # robust weights against the simulated outliers
        te = pd.read_csv(truth_err)[["t_s", "outlier"]]
        j = res.merge(te, on="t_s")
        out_w = j.loc[j.outlier == 1, "pos_weight"]
        r["outliers"] = len(out_w)
        r["outliers_downweighted"] = int((out_w < 0.5).sum())
        r["clean_downweighted"] = int((j.loc[j.outlier == 0, "pos_weight"] < 0.999).sum())
    return r


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--one", nargs=6, help=argparse.SUPPRESS)
    ap.add_argument("--dataset", help="dataset folder (default: simulate car-s1, 1 h)")
    ap.add_argument("--lags", default="0,1,10,60")
    ap.add_argument("--methods", default="batch,ekf,online", help="which of batch, ekf, online to run")
    ap.add_argument("--keyframe-interval", type=float, default=1.0)
    ap.add_argument("--without", default="", help="sensors left out for every method (e.g. odometer,nhc)")
    ap.add_argument("--core", type=int, default=None, help="pin every run to this CPU core (taskset -c)")
    ap.add_argument("--workdir")
    ap.add_argument("--json")
    args = ap.parse_args()
    if args.one:
        method, dataset, lag, kf, out, without = args.one
        print(json.dumps(one(method, dataset, float(lag), float(kf), out, without.strip(":"))))
        return 0
    work = Path(args.workdir or tempfile.mkdtemp(prefix="fgnav-lag-"))
    ds = Path(args.dataset) if args.dataset else work / "car-s1"
    if not (ds / "dataset.yaml").is_file():
        from fgnav.sim import simulate
        simulate("car-s1", ds)
    rows = {}
    methods = args.methods.split(",")
    runs = [(m, 0.0) for m in ("batch", "ekf") if m in methods]
    runs += [("online", float(x)) for x in args.lags.split(",")] if "online" in methods else []
    for method, lag in runs:
        name = method if method != "online" else f"online lag {lag:g} s"
        out = work / f"out-{method}-{lag:g}"
        pin = ["taskset", "-c", str(args.core)] if args.core is not None and shutil.which("taskset") else []
        p = subprocess.run(pin + [sys.executable, __file__, "--one", method, str(ds), str(lag), str(args.keyframe_interval), str(out),
                                  ":" + args.without], check=False, capture_output=True, text=True)
        if p.returncode != 0:
            print(f"{name}: FAILED\n{p.stderr[-1500:]}", flush=True)
            continue
        rows[name] = json.loads(p.stdout.strip().splitlines()[-1])
        r = rows[name]
        print(f"{name:20s} horiz {r['horiz_rms_m']:.3f} m (max {r['horiz_max_m']:.2f}), vert {r['vert_rms_m']:.3f} m, "
              f"vel {r['vel_rms_mps']:.3f} m/s, heading {r['heading_rms_deg']:.3f} deg, ANEES {r['anees_position']:.2f}/"
              f"{r['anees_velocity']:.2f}/{r['anees_attitude']:.2f}, outage drift {r['outage_horiz_drift_rms_m']:.2f} m"
              + (f", outliers weighted < 0.5: {r['outliers_downweighted']} of {r['outliers']} (clean epochs < 1: "
                 f"{r['clean_downweighted']})" if "outliers" in r else ""), flush=True)
    tab = pd.DataFrame(rows).T
    print()
    print(tab[["horiz_rms_m", "vert_rms_m", "vel_rms_mps", "roll_rms_deg", "pitch_rms_deg", "heading_rms_deg",
               "anees_position", "anees_velocity", "anees_attitude", "outage_horiz_drift_rms_m"]].to_string(float_format="%.3f"))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
