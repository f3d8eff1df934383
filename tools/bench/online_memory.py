#!/usr/bin/env python3
"""Hours of online smoothing: memory and latency over time, for GTSAM's IncrementalFixedLagSmoother
and fgnav's own marginalisation on iSAM2.

Run by hand (an hour or more): ``.venv/bin/python tools/bench/online_memory.py [--duration 14400]``.
Simulates car-s1 (default 4 h: four laps with their stops and outages), replays it once per engine
with ``fgnav run --mode online`` on one pinned core and reports, per engine, the resident memory at
each hour of stream and its straight-line slope, the latency per hour (a slow growth, as reported for
IncrementalFixedLagSmoother in borglab/gtsam#1935, would show here), and any failure or recovery.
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

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
from online_latency import analyse, print_per_hour


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=14400.0)
    ap.add_argument("--engines", default="gtsam-ifls,isam2")
    ap.add_argument("--lag", type=float, default=10.0)
    ap.add_argument("--keyframe-interval", type=float, default=0.1)
    ap.add_argument("--workdir")
    ap.add_argument("--dataset")
    ap.add_argument("--core", type=int, default=0, help="CPU core to pin the run to (taskset -c)")
    ap.add_argument("--json")
    args = ap.parse_args()
    work = Path(args.workdir or tempfile.mkdtemp(prefix="fgnav-online-4h-"))
    ds = Path(args.dataset) if args.dataset else work / f"car-s1-{int(args.duration)}s"
    if not (ds / "dataset.yaml").is_file():
        from fgnav.sim import simulate
        simulate("car-s1", ds, duration_s=args.duration)
    pin = ["taskset", "-c", str(args.core)] if shutil.which("taskset") else []
    report = {}
    for engine in args.engines.split(","):
        out = work / f"online-{engine}"
        cmd = pin + [str(Path(sys.executable).parent / "fgnav"), "run", str(ds), "--out", str(out), "--mode", "online",
                     "--lag", str(args.lag), "--keyframe-interval", str(args.keyframe_interval), "--engine", engine,
                     "-q", "--no-plots"]
        load0 = os.getloadavg()[1]
        p = subprocess.run(cmd, check=False, capture_output=True, text=True)
        if p.returncode != 0:
            report[engine] = {"failed": True, "returncode": p.returncode, "stderr": p.stderr[-2000:]}
            print(f"{engine}: FAILED (return code {p.returncode})\n{p.stderr[-2000:]}", flush=True)
            continue
        r = analyse(out)
        lat = pd.read_csv(out / "latency.csv").dropna(subset=["rss_mb"])
        hour = ((lat["t_s"] - lat["t_s"].iloc[0]) // 3600).astype(int)
        r["rss_by_hour_mb"] = {int(h): float(g["rss_mb"].iloc[-1]) for h, g in lat.groupby(hour)}
        r["load_average"] = [load0, os.getloadavg()[1]]
        report[engine] = r
        m = r["memory"]
        print(f"{engine}: {r['duration_s'] / 3600:.1f} h in {r['processing_s']:.0f} s ({r['real_time_factor']:.1f}x), "
              f"{r['updates']} updates, recoveries {r['recoveries']}, load {load0:.1f}", flush=True)
        print(f"  memory: after start-up {m['first_mb']:.0f} MB, end {m['last_mb']:.0f} MB, max {m['max_mb']:.0f} MB, "
              f"slope {m['slope_mb_per_h']:+.2f} MB/h; by hour: "
              + ", ".join(f"{h}: {v:.0f}" for h, v in r["rss_by_hour_mb"].items()))
        lc, c = r["latency_cpu_ms"], r["cpu_ms"]
        print(f"  latency to the estimate, cpu p50 {lc['p50']:.2f} ms, p99 {lc['p99']:.2f} ms, max {lc['max']:.1f} ms; "
              f"whole update cpu p50 {c['p50']:.2f} ms, p99 {c['p99']:.2f} ms, max {c['max']:.1f} ms")
        print_per_hour(r)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
