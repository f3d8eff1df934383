#!/usr/bin/env python3
"""Online mode benchmark: update latency (p50/p99), memory over time and real-time factor on one core.

Run by hand (tens of minutes): ``.venv/bin/python tools/bench/online_latency.py [--duration 3600]``.
Simulates car-s1 (default 1 h), replays it with ``fgnav run --mode online`` (10 Hz keyframes, 10 s lag
by default) in a fresh process pinned to one core (``taskset -c 0``), and reads the run's
``latency.csv`` and ``summary.json``:

- latency of every keyframe update: from the keyframe being released to its estimate being published
  (``latency_ms`` wall clock, ``latency_cpu_ms`` the process's own CPU time), p50, p99, p99.9 and max,
  after the start-up;
- the work of every update: the same plus what it does after publishing (periodic re-weighting, table
  rows, marginalisation, lag outputs; ``compute_ms`` wall, ``cpu_ms`` CPU) -- on one core this is
  what the next keyframe could have to wait for;
- resident memory sampled every 50 updates: first and last value, maximum, and the slope of a
  straight-line fit (MB per hour) -- flat means memory does not grow with time;
- real-time factor: recording duration / processing time.

The machine's load average is printed with the figures: on a shared machine other processes take
the pinned core part of the time, which inflates the wall-clock latency but not the CPU time.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[2]


def analyse(out: Path) -> dict:
    """Latency, memory and speed figures of one online output folder."""
    lat = pd.read_csv(out / "latency.csv")
    summ = json.loads((out / "summary.json").read_text())
    q = [50, 90, 99, 99.9]
    res = {"updates": len(lat), "duration_s": summ["dataset"]["duration_s"],
           "real_time_factor": summ["real_time_factor"], "processing_s": summ["timings_s"]["processing_s"],
           "startup_s": summ["timings_s"]["startup_s"], "peak_memory_mb": summ["peak_memory_mb"],
           "lag_s": summ["online"]["lag_s"], "engine": summ["online"]["engine"],
           "recoveries": len(summ["online"]["recoveries"])}
    for col in ("latency_ms", "latency_cpu_ms", "compute_ms", "cpu_ms"):
        x = lat[col].to_numpy()
        res[col] = {f"p{p:g}": float(np.percentile(x, p)) for p in q} | {"max": float(x.max()), "mean": float(x.mean())}
    mem = lat.dropna(subset=["rss_mb"])
    t_h = (mem["t_s"].to_numpy() - mem["t_s"].iloc[0]) / 3600.0
    slope = float(np.polyfit(t_h, mem["rss_mb"].to_numpy(), 1)[0]) if len(mem) > 2 else float("nan")
    res["memory"] = {"first_mb": float(mem["rss_mb"].iloc[0]), "last_mb": float(mem["rss_mb"].iloc[-1]),
                     "max_mb": float(mem["rss_mb"].max()), "slope_mb_per_h": slope,
                     "variables_max": float(mem["variables"].max()), "variables_last": float(mem["variables"].iloc[-1])}
    # latency per hour of stream: a slow growth would show here
    hour = ((lat["t_s"] - lat["t_s"].iloc[0]) // 3600).astype(int)
    res["per_hour"] = {int(h): {"latency_cpu_p99": float(g.latency_cpu_ms.quantile(0.99)),
                                "cpu_p50": float(g.cpu_ms.quantile(0.5)), "cpu_p99": float(g.cpu_ms.quantile(0.99)),
                                "wall_p99": float(g.compute_ms.quantile(0.99))} for h, g in lat.groupby(hour)}
    return res


def print_per_hour(r: dict) -> None:
    """The CPU percentiles of each hour of stream (:func:`analyse`'s ``per_hour``): growth would show."""
    for h, v in r["per_hour"].items():
        print(f"  hour {h}: latency cpu p99 {v['latency_cpu_p99']:.2f} ms; whole update cpu p50 {v['cpu_p50']:.2f} ms, "
              f"cpu p99 {v['cpu_p99']:.2f} ms, wall p99 {v['wall_p99']:.2f} ms")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=3600.0, help="recording length [s]")
    ap.add_argument("--imu-rate", type=float, default=None, help="IMU rate [Hz] (preset default: 100)")
    ap.add_argument("--lag", type=float, default=10.0)
    ap.add_argument("--keyframe-interval", type=float, default=0.1)
    ap.add_argument("--engine", default="gtsam-ifls")
    ap.add_argument("--workdir", help="where datasets and outputs go (default: a temporary folder)")
    ap.add_argument("--dataset", help="use this dataset instead of simulating car-s1")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--core", type=int, default=0, help="CPU core to pin the run to (taskset -c)")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args()
    work = Path(args.workdir or tempfile.mkdtemp(prefix="fgnav-online-"))
    ds = Path(args.dataset) if args.dataset else work / f"car-s1-{int(args.duration)}s"
    if not (ds / "dataset.yaml").is_file():
        from fgnav.sim import simulate
        simulate("car-s1", ds, seed=args.seed, duration_s=args.duration, imu_rate_hz=args.imu_rate)
    out = work / f"online-{ds.name}-lag{args.lag:g}-kf{args.keyframe_interval:g}-{args.engine}"
    pin = ["taskset", "-c", str(args.core)] if shutil.which("taskset") else []
    cmd = pin + [str(Path(sys.executable).parent / "fgnav"), "run", str(ds), "--out", str(out), "--mode", "online",
                 "--lag", str(args.lag), "--keyframe-interval", str(args.keyframe_interval), "--engine", args.engine,
                 "-q", "--no-plots"]
    load0 = os.getloadavg()
    subprocess.run(cmd, check=True)
    load1 = os.getloadavg()
    r = analyse(out)
    r["load_average_before_after"] = [load0[1], load1[1]]
    r["output"] = str(out)
    c, w, m = r["cpu_ms"], r["compute_ms"], r["memory"]
    lc, lw = r["latency_cpu_ms"], r["latency_ms"]
    print(f"\n{r['duration_s'] / 3600:.2f} h of car-s1, {args.keyframe_interval:g} s keyframes, lag {args.lag:g} s, "
          f"engine {args.engine}, one core (load average {load0[1]:.1f} -> {load1[1]:.1f} on {os.cpu_count()} cores)")
    print(f"  {r['updates']} updates; latency to the estimate, wall p50 {lw['p50']:.2f} ms, p99 {lw['p99']:.2f} ms, "
          f"p99.9 {lw['p99.9']:.1f} ms, max {lw['max']:.1f} ms")
    print(f"                                          cpu  p50 {lc['p50']:.2f} ms, p99 {lc['p99']:.2f} ms, "
          f"p99.9 {lc['p99.9']:.1f} ms, max {lc['max']:.1f} ms")
    print(f"  whole update (with the chores after publishing), wall p50 {w['p50']:.2f} ms, p99 {w['p99']:.2f} ms, "
          f"p99.9 {w['p99.9']:.1f} ms, max {w['max']:.1f} ms")
    print(f"                                          cpu  p50 {c['p50']:.2f} ms, p99 {c['p99']:.2f} ms, "
          f"p99.9 {c['p99.9']:.1f} ms, max {c['max']:.1f} ms")
    print(f"  memory: {m['first_mb']:.0f} MB after the start-up, {m['last_mb']:.0f} MB at the end, max {m['max_mb']:.0f} MB, "
          f"slope {m['slope_mb_per_h']:+.2f} MB/h; variables in the smoother at most {m['variables_max']:.0f}")
    print(f"  processing {r['processing_s']:.0f} s for {r['duration_s']:.0f} s of data: {r['real_time_factor']:.1f}x real time "
          f"(start-up batch {r['startup_s']:.1f} s); peak RSS {r['peak_memory_mb']:.0f} MB; recoveries {r['recoveries']}")
    print_per_hour(r)
    target = 20.0
    print(f"  target p99 <= {target:.0f} ms on one core: latency wall {'met' if lw['p99'] <= target else 'NOT met'}, "
          f"cpu {'met' if lc['p99'] <= target else 'NOT met'}; whole update wall {'met' if w['p99'] <= target else 'NOT met'}, "
          f"cpu {'met' if c['p99'] <= target else 'NOT met'}")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
