"""Noise calibration with every sensor's stated noise wrong by 0.1x-10x: errors at withheld GNSS fixes, ANEES.

For each seed a car-s1 drive is simulated (seed 11 and up: not the demo's), every 10th GNSS fix is used and
the others are withheld and scored (antenna position predicted from the trajectory against the fix,
horizontal RMS). Every sensor's stated noise -- GNSS position and velocity sigmas, odometer, gyro ARW,
accelerometer VRW, both bias processes -- is multiplied by each factor; the non-holonomic constraint is a
vehicle model (an option), not a stated sensor noise, and is left as configured. Each case is run with the
noise calibration on (the default) and off. The table gives per multiplier the withheld-fix error against
the 1x run without calibration (the run with the true noise; within 15 % asked), the ANEES per degree of
freedom over the seeds with its 95 % chi-square bounds (fgnav.evaluate.anees_consistency), the calibrated
factors relative to the truth and the solves.

    PYTHONPATH=. .venv/bin/python tools/bench/noise_calibration.py --seeds 11,12,13 --duration 900 --out /tmp/nc
    PYTHONPATH=. .venv/bin/python tools/bench/noise_calibration.py --dataset DIR --multipliers 0.1,1,10 --out /tmp/nc

``--dataset`` (a converted real recording, no truth): the withheld-fix error only.  The GNSS screening is
off in these runs: with fixes 10 s apart it rejects the whole track even at the true noise (a limit of the
screening with sparse fixes, docs/integrity.md#noise-calibration).
"""
from __future__ import annotations

import argparse
import json
import logging
import resource
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from fgnav.evaluate import anees_consistency, evaluate
from fgnav.io.dataset import read_dataset
from fgnav.noise.groups import scaled
from fgnav.options import RunOptions
from fgnav.pipeline import run

#: the groups that are a sensor's stated noise (not the NHC, a vehicle model option)
SENSOR_GROUPS = ("gnss_pos", "gnss_vel", "odometer", "imu_gyro", "imu_accel", "imu_gyro_bias", "imu_accel_bias")


def thinned(rec, every: int):
    """``(recording with every ``every``-th fix, the withheld fixes in the working frame (N,3), their times)``."""
    g = rec.gnss
    used = np.arange(len(g)) % every == 0
    p_w = rec.frame.geodetic_to_w(g.lat_deg[~used], g.lon_deg[~used], g.h_m[~used])
    return replace(rec, gnss=g.select(used)), np.asarray(p_w), g.t_s[~used]


def withheld_error(sol, lever_b, p_fix_w, t_fix):
    """Horizontal RMS [m] of the predicted antenna position against the withheld fixes inside the solution."""
    inside = (t_fix >= sol.t_s[0]) & (t_fix <= sol.t_s[-1])
    t = t_fix[inside]
    p = np.column_stack([np.interp(t, sol.t_s, sol.p_w[:, c]) for c in range(3)])
    R = Slerp(sol.t_s, Rotation.from_matrix(sol.R_wb))(t).as_matrix()
    ant = p + R @ np.asarray(lever_b, float)
    d = ant - p_fix_w[inside]
    return float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)))


#: ``--modes`` -> ``integrity.noise_calibration``
MODES = {"auto": "auto", "on": True, "off": False}


def one_run(rec, p_fix, t_fix, mult: float, calibrate: str):
    opt = RunOptions()
    opt.integrity.noise_calibration = MODES[calibrate]
    # the GNSS screening rejects every fix of a track thinned to one in 10 s (100 % "disagree with their
    # neighbours", at the true noise too): a limit of the screening with sparse fixes, not under test here
    opt.integrity.screen_gnss = False
    r, _ = scaled(rec, opt, {g: mult for g in SENSOR_GROUPS})
    c0 = time.process_time()
    sol, summary = run(r, options=opt, progress=False)
    cpu = time.process_time() - c0
    out = {"mult": mult, "calibration": calibrate, "cpu_s": cpu, "status": summary["integrity"]["status"],
           "withheld_h_rms_m": withheld_error(sol, rec.config.gnss.lever_arm_b_m, p_fix, t_fix)}
    nc = summary["integrity"].get("noise_calibration") or {}
    if nc:
        out["solves"] = nc["solves"]
        out["factors"] = {g: c["factor"] for g, c in nc["groups"].items()}
        # factor x multiplier: 1 when the calibration undid the multiplier (the true noise)
        out["to_truth"] = {g: c["factor"] * (mult if g in SENSOR_GROUPS else 1.0) for g, c in nc["groups"].items()
                           if c["estimated"]}
    if rec.truth is not None:
        _, err = evaluate(sol.navigation_table(), rec.truth)
        out["nees"] = {g: err[f"nees_{g}"].to_numpy(float) for g in ("position", "velocity", "attitude")}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="11", help="car-s1 seeds, comma-separated")
    ap.add_argument("--duration", type=float, default=900.0, help="simulated duration [s]")
    ap.add_argument("--multipliers", default="0.1,0.3,1,3,10")
    ap.add_argument("--every", type=int, default=10, help="use every N-th GNSS fix, withhold the others")
    ap.add_argument("--modes", default="auto,off", help="noise calibration modes to run: auto (the default), on, off")
    ap.add_argument("--dataset", help="a dataset folder instead of simulations (a converted real recording)")
    ap.add_argument("--out", required=True, help="scratch folder (simulations, runs.json, results.json)")
    ap.add_argument("--from-runs", help="runs.json files of earlier calls, separated by \":\": the table over all of them, no runs")
    args = ap.parse_args(argv)
    logging.getLogger("fgnav").setLevel(logging.ERROR)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mults = [float(m) for m in args.multipliers.split(",")]
    modes = args.modes.split(",")
    if args.from_runs:
        sets, rows = None, []
        for f in args.from_runs.split(":"):
            for r in json.loads(Path(f).read_text()):
                r["nees"] = {g: np.asarray(v, float) for g, v in r.get("nees", {}).items()} or None
                if r["nees"] is None:
                    del r["nees"]
                rows.append(r)
        # only the sets with every multiplier and mode (an interrupted call leaves some incomplete)
        need = {(m, c) for m in mults for c in modes}
        done = {n for n in {r["set"] for r in rows} if need <= {(r["mult"], r["calibration"]) for r in rows if r["set"] == n}}
        rows = [r for r in rows if r["set"] in done]
        print(f"complete sets: {', '.join(sorted(done))}")
        return _table(rows, mults, modes, args, out, len(done))
    if args.dataset:
        sets = {Path(args.dataset).name: read_dataset(args.dataset, with_truth=False)}
    else:
        from fgnav.sim import simulate

        sets = {}
        for s in (int(x) for x in args.seeds.split(",")):
            d = out / f"car-s1-seed{s}-{int(args.duration)}s"
            if not (d / "dataset.yaml").is_file():
                d.mkdir(parents=True, exist_ok=True)
                simulate("car-s1", d, seed=s, duration_s=args.duration)
            sets[f"seed {s}"] = read_dataset(d)
    rows = []
    for name, rec in sets.items():
        rec_used, p_fix, t_fix = thinned(rec, args.every)
        for m in mults:
            for cal in modes:
                r = one_run(rec_used, p_fix, t_fix, m, cal)
                r["set"] = name
                rows.append(r)
                print(f"{name:14s} x{m:<5g} calibration {cal:4s}: withheld {r['withheld_h_rms_m']:.3f} m, "
                      f"{r['status']}, {r.get('solves', 1)} solves, {r['cpu_s']:.1f} s CPU", flush=True)
                (out / "runs.json").write_text(json.dumps(  # after every run: an interrupted call keeps its runs
                    [{**r, "nees": {g: v.tolist() for g, v in r.get("nees", {}).items()}} for r in rows], default=float))
    return _table(rows, mults, modes, args, out, len(sets))


def _table(rows, mults, modes, args, out: Path, n_sets: int) -> int:
    print()
    print(f"{n_sets} set(s), every {args.every}th GNSS fix used; withheld-fix horizontal RMS [m], ratio to the 1x run "
          "without calibration (the true noise); ANEES per dof (95 % bounds over the sets)")
    head = f"{'noise x':>8s} {'cal':>4s} {'withheld m':>10s} {'ratio':>6s} {'ANEES pos':>10s} {'vel':>6s} {'att':>6s} {'bounds':>12s}  factor x multiplier (1 = truth)"
    print(head)
    ref = {r["set"]: r["withheld_h_rms_m"] for r in rows if r["mult"] == 1.0 and r["calibration"] == "off"}
    table = []
    for m in mults:
        for cal in modes:
            sel = [r for r in rows if r["mult"] == m and r["calibration"] == cal]
            w = float(np.sqrt(np.mean([r["withheld_h_rms_m"] ** 2 for r in sel])))
            ratio = float(np.mean([r["withheld_h_rms_m"] / ref[r["set"]] for r in sel])) if ref else float("nan")
            line = {"mult": m, "calibration": cal, "withheld_h_rms_m": w, "ratio": ratio,
                    "solves": [r.get("solves", 1) for r in sel], "cpu_s": float(np.sum([r["cpu_s"] for r in sel])), "status": [r["status"] for r in sel]}
            an = {}
            if all("nees" in r for r in sel):
                for g in ("position", "velocity", "attitude"):
                    k = min(len(r["nees"][g]) for r in sel)
                    an[g] = anees_consistency(np.array([r["nees"][g][:k] for r in sel]), 3)
                line["anees"] = {g: {"anees": a["anees"], "bounds": a["bounds"], "inside": a["inside"]} for g, a in an.items()}
            tt = {}
            for r in sel:
                for g, v in r.get("to_truth", {}).items():
                    tt.setdefault(g, []).append(v)
            line["to_truth"] = {g: float(np.mean(v)) for g, v in tt.items()}
            table.append(line)
            a = line.get("anees")
            txt = (f"{a['position']['anees']:10.2f} {a['velocity']['anees']:6.2f} {a['attitude']['anees']:6.2f} "
                   f"[{a['position']['bounds'][0]:.2f}, {a['position']['bounds'][1]:.2f}]") if a else f"{'-':>10s} {'-':>6s} {'-':>6s} {'-':>12s}"
            ftxt = " ".join(f"{g.replace('imu_', '')} {v:.2f}" for g, v in line["to_truth"].items())
            print(f"{m:8g} {cal:>4s} {w:10.3f} {ratio:6.2f} {txt}  {ftxt}")
    (out / "results.json").write_text(json.dumps({"rows": table, "args": vars(args)}, indent=1, default=float))
    print(f"\npeak memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB; CPU "
          f"{sum(r['cpu_s'] for r in rows):.0f} s in the runs; results in {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
