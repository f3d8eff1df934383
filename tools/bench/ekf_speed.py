#!/usr/bin/env python3
"""Speed of the Kalman baselines: real-time factor of the EKF (and the RTS pass) at the IMU rate, one core.

Run by hand: ``.venv/bin/python tools/bench/ekf_speed.py [--duration 3600] [--imu-rate 200]``.
Simulates car-s1 (1 h, 200 Hz: 720k IMU samples by default) unless ``--dataset`` is given, then
filters it in a fresh process pinned to one core (``taskset -c 0``) with every aiding sensor the
recording has (car-s1: GNSS, stationary constraints, odometer and non-holonomic constraint; leave
some out with ``--without odometer,nhc``).  Prints ratios, not absolute times: the real-time factor (recording duration / processing time) of the filter alone, of the
filter with the Problem it runs on (keyframes, GNSS preparation, the alignment's preintegration),
and of the RTS pass; and the target (the 1 h, 200 Hz recording filtered in under 2 minutes, i.e. a
real-time factor of at least 30).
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


def one(dataset: str, without: list[str] | None = None) -> dict:
    """Filter one dataset in this process (sensors in ``without`` left out); report stage times as ratios."""
    from fgnav.graph.problem import Problem
    from fgnav.io.dataset import read_dataset
    from fgnav.kalman import ErrorStateEkf, rts_smooth
    from fgnav.options import RunOptions

    rec = read_dataset(dataset, with_truth=False)
    duration = rec.t_end_s - rec.t_start_s
    t0 = time.perf_counter()
    problem = Problem(rec, RunOptions(progress=False, without=list(without or [])))
    t1 = time.perf_counter()
    fw = ErrorStateEkf(problem).run(for_smoother=True)
    t2 = time.perf_counter()
    rts_smooth(fw)
    t3 = time.perf_counter()
    return {"duration_s": duration, "imu_samples": len(rec.imu), "keyframes": int(problem.K),
            "rtf_filter": duration / (t2 - t1), "rtf_filter_with_problem": duration / (t2 - t0),
            "rtf_rts_pass": duration / (t3 - t2), "rtf_total": duration / (t3 - t0),
            "history_mb": fw.history.nbytes / 2**20, "sensors": [b.name for b in problem.blocks],
            "states": int(fw.layout.n), "cpu_s": time.process_time(),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--dataset", help="existing dataset folder (default: simulate car-s1)")
    ap.add_argument("--duration", type=float, default=3600.0)
    ap.add_argument("--imu-rate", type=float, default=200.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--without", default="", help="comma-separated sensors to leave out (e.g. odometer,nhc)")
    args = ap.parse_args()
    without = [w.strip() for w in args.without.split(",") if w.strip()]
    if args.one:
        print(json.dumps(one(args.one, without)))
        return 0
    ds = args.dataset
    if ds is None:
        from fgnav.sim import simulate

        ds = str(Path(tempfile.mkdtemp(prefix="fgnav-ekf-bench-")) / f"car-s1-{int(args.duration)}s-{int(args.imu_rate)}hz")
        simulate("car-s1", ds, seed=args.seed, duration_s=args.duration, imu_rate_hz=args.imu_rate)
    pin = ["taskset", "-c", "0"] if shutil.which("taskset") else []
    cmd = pin + [sys.executable, __file__, "--one", ds] + (["--without", ",".join(without)] if without else [])
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"{r['duration_s'] / 60:.0f} min, {r['imu_samples']} IMU samples, {r['keyframes']} keyframes, "
          f"one core{' (taskset -c 0)' if pin else ''}; sensors {', '.join(r['sensors'])}; {r['states']} error states:")
    print(f"  EKF filter                    {r['rtf_filter']:8.0f}x real time")
    print(f"  EKF incl. building the Problem {r['rtf_filter_with_problem']:7.0f}x real time")
    print(f"  RTS backward pass             {r['rtf_rts_pass']:8.0f}x real time")
    print(f"  EKF + RTS, all stages         {r['rtf_total']:8.0f}x real time")
    print(f"  keyframe history {r['history_mb']:.0f} MB, peak RSS {r['peak_rss_mb']:.0f} MB, "
          f"process CPU time {r['cpu_s']:.1f} s (1-min load average of the machine: {os.getloadavg()[0]:.2f})")
    need = r["duration_s"] / 120.0
    print(f"target: the recording filtered in under 2 min (>= {need:.0f}x): "
          f"{'met' if r['rtf_filter_with_problem'] >= need else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
