#!/usr/bin/env python3
"""What the odometer costs: the 1 h, 200 Hz car-s1 benchmark with and without odometer and constraint.

Run by hand (minutes): ``.venv/bin/python tools/bench/odometer_cost.py [--repeats 3]``.

Simulates car-s1 (1 h, 200 Hz IMU, its default pulse odometer) like ``offline_scaling.py`` and smooths
it in fresh processes pinned to one core: INS+GNSS (``without: [odometer, nhc]``, the core benchmark),
with the non-holonomic constraint only, with odometer and constraint (the default), and with the
distance-travelled factor on top.  Each configuration is timed ``--repeats`` times; the median CPU time
of the smoothing (``time.process_time``, insensitive to other load on the machine) is compared with
INS+GNSS.  The target: the default configuration no more than 30 % slower.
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

CONFIGS = [
    ("INS+GNSS (core benchmark)", {"without": ["odometer", "nhc"]}),
    ("+ non-holonomic constraint", {"without": ["odometer"]}),
    ("+ odometer (default)", {}),
    ("+ distance windows of 1 km", {"aiding": {"odometer": {"distance_window_m": 1000.0}}}),
]


def one(dataset: str, options: str) -> dict:
    """Smooth one dataset in this process with the given options (JSON); report CPU and wall times."""
    from fgnav.io.dataset import read_dataset
    from fgnav.options import RunOptions
    from fgnav.pipeline import run

    rec = read_dataset(dataset, with_truth=False)
    opt = RunOptions.model_validate({"progress": False, **json.loads(options)})
    c0, w0 = time.process_time(), time.perf_counter()
    sol, summary = run(rec, None, opt)
    return {"cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - w0,
            "duration_s": rec.t_end_s - rec.t_start_s, "stages_s": summary["timings_s"],
            "outer": summary["solver"]["outer_iterations"], "lm": summary["solver"]["lm_iterations"],
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--one", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--imu-rate", type=float, default=200.0)
    ap.add_argument("--duration", type=float, default=3600.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workdir", help="where to simulate the dataset (default: a temporary folder)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(*args.one)))
        return 0
    from fgnav.sim import simulate

    work = Path(args.workdir or tempfile.mkdtemp(prefix="fgnav-bench-"))
    ds = work / f"car-s1-{int(args.duration)}s-{int(args.imu_rate)}hz"
    if not (ds / "dataset.yaml").is_file():
        simulate("car-s1", ds, seed=args.seed, duration_s=args.duration, imu_rate_hz=args.imu_rate)
    pin = ["taskset", "-c", "0"] if shutil.which("taskset") else []
    med = {}
    for name, options in CONFIGS:
        runs = []
        for _ in range(args.repeats):
            out = subprocess.run(pin + [sys.executable, __file__, "--one", str(ds), json.dumps(options)],
                                 check=True, capture_output=True, text=True)
            runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
        cpu = sorted(r["cpu_s"] for r in runs)[len(runs) // 2]
        r = runs[0]
        med[name] = cpu
        each = ", ".join(f"{x['cpu_s']:.2f}" for x in runs)
        print(f"{name:30s} CPU {cpu:7.2f} s (runs {each}), real-time factor "
              f"{r['duration_s'] / cpu:5.0f}x, outer {r['outer']}, LM {r['lm']}, peak {r['peak_rss_mb']:.0f} MB", flush=True)
    base = med[CONFIGS[0][0]]
    print("\nCPU time relative to INS+GNSS:")
    for name, _ in CONFIGS[1:]:
        print(f"  {name:30s} {med[name] / base:5.2f}x")
    d = med[CONFIGS[2][0]] / base
    print(f"\ntarget: odometer + constraint no more than 30 % slower: {100 * (d - 1):+.0f} % -> {'met' if d <= 1.3 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
