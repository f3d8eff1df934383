#!/usr/bin/env python3
"""Offline smoothing benchmark: real-time factor and peak memory for 10 min, 1 h and 4 h of car-s1.

Run by hand (minutes): ``.venv/bin/python tools/bench/offline_scaling.py [--imu-rate 200]``.
Each run happens in a fresh process so its peak memory is its own. Prints ratios, not absolute
times: the real-time factor (recording duration / processing time) and the growth of processing
time relative to recording duration (1.0 = linear).
"""
from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def one(dataset: str) -> dict:
    """Smooth one dataset in this process; report timings and peak memory."""
    from fgnav.io.dataset import read_dataset
    from fgnav.options import RunOptions
    from fgnav.pipeline import run

    t0 = time.perf_counter()
    rec = read_dataset(dataset, with_truth=False)
    t1 = time.perf_counter()
    sol, summary = run(rec, None, RunOptions(progress=False))
    t2 = time.perf_counter()
    duration = rec.t_end_s - rec.t_start_s
    return {
        "duration_s": duration,
        "imu_samples": len(rec.imu),
        "keyframes": summary["solver"]["keyframes"],
        "rtf_smoothing": duration / (t2 - t1),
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
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(args.one)))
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
        out = subprocess.run(pin + [sys.executable, __file__, "--one", str(ds)], check=True, capture_output=True, text=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(r)
        print(f"{d / 60:7.0f} min  {r['imu_samples']:>9d} IMU samples  {r['keyframes']:>6d} keyframes  "
              f"real-time factor {r['rtf_smoothing']:7.0f}x (with CSV reading {r['rtf_with_reading']:6.0f}x)  "
              f"peak memory {r['peak_rss_mb']:6.0f} MB", flush=True)
    base = rows[0]
    print("\ncost growth relative to the shortest run (processing-time ratio / duration ratio; 1.0 = linear):")
    for r in rows[1:]:
        ratio = (base["rtf_smoothing"] / r["rtf_smoothing"])
        print(f"  {r['duration_s'] / base['duration_s']:5.1f}x longer recording: {ratio:.2f}")
    target = 500.0
    one_h = [r for r in rows if abs(r["duration_s"] - 3600) < 60]
    if one_h:
        r = one_h[0]
        print(f"\n1 h target: >= {target:.0f}x real time on one core and < 1024 MB: "
              f"{r['rtf_smoothing']:.0f}x, {r['peak_rss_mb']:.0f} MB -> "
              f"{'met' if r['rtf_smoothing'] >= target and r['peak_rss_mb'] < 1024 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
