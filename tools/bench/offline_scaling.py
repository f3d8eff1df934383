#!/usr/bin/env python3
"""Offline smoothing benchmark: real-time factor and peak memory for 10 min, 1 h and 4 h of car-s1.

Run by hand (minutes): ``.venv/bin/python tools/bench/offline_scaling.py [--imu-rate 200] [--without odometer,nhc]``.
car-s1 carries an odometer; ``--without odometer,nhc`` measures the IMU + GNSS configuration of the core
benchmark.  Besides wall-clock time the process's own CPU time is reported: on a shared machine other
jobs take the pinned core part of the time, which inflates the wall clock but not the CPU time.
Each run happens in a fresh process so its peak memory is its own. Prints ratios, not absolute
times: the real-time factor (recording duration / processing time) and the growth of processing
time relative to recording duration (1.0 = linear).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def one(dataset: str, without: tuple[str, ...] = ()) -> dict:
    """Smooth one dataset in this process; report timings and peak memory."""
    from fgnav.io.dataset import read_dataset
    from fgnav.options import RunOptions
    from fgnav.pipeline import run

    t0 = time.perf_counter()
    rec = read_dataset(dataset, with_truth=False)
    t1, c1 = time.perf_counter(), time.process_time()
    sol, summary = run(rec, None, RunOptions(progress=False, without=list(without)))
    t2, c2 = time.perf_counter(), time.process_time()
    duration = rec.t_end_s - rec.t_start_s
    return {
        "duration_s": duration,
        "imu_samples": len(rec.imu),
        "keyframes": summary["solver"]["keyframes"],
        "rtf_smoothing": duration / (t2 - t1),
        "rtf_cpu": duration / (c2 - c1),
        "rtf_with_reading": duration / (t2 - t0),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "stages_s": summary["timings_s"],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--imu-rate", type=float, default=200.0)
    ap.add_argument("--durations", default="600,3600,14400", help="comma-separated recording durations [s]")
    ap.add_argument("--workdir", help="where to simulate the datasets (default: a temporary folder)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--without", default="", help="sensors to leave out, e.g. odometer,nhc (IMU + GNSS only)")
    args = ap.parse_args()
    without = tuple(w for w in args.without.split(",") if w)
    if args.one:
        print(json.dumps(one(args.one, without)))
        return 0
    from fgnav.sim import simulate

    work = Path(args.workdir or tempfile.mkdtemp(prefix="fgnav-bench-"))
    rows = []
    for d in [float(x) for x in args.durations.split(",")]:
        ds = work / f"car-s1-{int(d)}s-{int(args.imu_rate)}hz"
        if not (ds / "dataset.yaml").is_file():
            simulate("car-s1", ds, seed=args.seed, duration_s=d, imu_rate_hz=args.imu_rate)
        # one core: pin the process (GTSAM's wheel may use threads)
        pin = ["taskset", "-c", "0"] if shutil.which("taskset") else []
        out = subprocess.run(pin + [sys.executable, __file__, "--one", str(ds), "--without", args.without], check=True, capture_output=True, text=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(r)
        print(f"{d / 60:7.0f} min  {r['imu_samples']:>9d} IMU samples  {r['keyframes']:>6d} keyframes  "
              f"real-time factor {r['rtf_smoothing']:7.0f}x wall, {r['rtf_cpu']:7.0f}x CPU (with CSV reading {r['rtf_with_reading']:6.0f}x)  "
              f"peak memory {r['peak_rss_mb']:6.0f} MB", flush=True)
    base = rows[0]
    print(f"\nsensors left out: {', '.join(without) or 'none'}; load average {os.getloadavg()[1]:.1f} on {os.cpu_count()} cores")
    print("cost growth relative to the shortest run (CPU-time ratio / duration ratio; 1.0 = linear):")
    for r in rows[1:]:
        ratio = (base["rtf_cpu"] / r["rtf_cpu"])
        print(f"  {r['duration_s'] / base['duration_s']:5.1f}x longer recording: {ratio:.2f}")
    target = 500.0
    one_h = [r for r in rows if abs(r["duration_s"] - 3600) < 60]
    if one_h:
        r = one_h[0]
        print(f"\n1 h target: >= {target:.0f}x real time on one core and < 1024 MB: "
              f"{r['rtf_smoothing']:.0f}x wall, {r['rtf_cpu']:.0f}x CPU, {r['peak_rss_mb']:.0f} MB -> "
              f"{'met' if r['rtf_cpu'] >= target and r['peak_rss_mb'] < 1024 else 'NOT met'} (CPU time)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
