"""Must-show (docs/camera-lidar.md): S3 target tracking on the target-s3 preset, smoother against S3's EKF.

For each seed: simulate target-s3 (a CV straight line, then a CTRV arc), track each target with the
factor-graph smoother and with the EKF (same models, same measurements, same prior), and compare the
RMS position errors in the rig's axes (x forward, y left) with S3's published figures.  Also the
consistency of the smoother (ANEES of the 2-D position, fraction of errors within 3 sigma) and the
throughput (measurement epochs smoothed per second).

    .venv/bin/python tools/target_s3.py --seeds 10
"""
from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from fgnav.sim import runner
from fgnav.sim.target_s3 import TargetS3
from fgnav.tracking.track import read_tracking, track_errors, track_target

PUBLISHED = {1: (0.0017, 0.0064), 2: (0.0061, 0.0103)}  # S3: CV line x, y; CTRV arc x, y [m]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    args = ap.parse_args()
    res = {}
    for seed in range(args.seeds):
        with tempfile.TemporaryDirectory() as tmp:
            runner.write(runner.run(TargetS3(), seed=seed), tmp)
            inp = read_tracking(tmp)
            for tid in inp.target_ids():
                for model in ("cv", "ctrv"):
                    t0 = time.perf_counter()
                    sm, ekf = track_target(inp, tid, model)
                    sec = time.perf_counter() - t0
                    es, _, _ = track_errors(sm, inp.truth.of(tid), inp.rig)
                    ee, _, _ = track_errors(ekf, inp.truth.of(tid), inp.rig)
                    res.setdefault((tid, model), []).append((es, ee, len(sm.t_s) / sec))
    names = {1: "CV straight line", 2: "CTRV arc"}
    print(f"target-s3, {args.seeds} seeds: RMS of the position error in the rig's axes [mm] (mean over seeds)\n")
    print(f"{'case':18s}{'model':7s}{'smoother x':>11s}{'y':>7s}{'EKF x':>8s}{'y':>7s}{'published x':>13s}{'y':>7s}"
          f"{'ANEES':>7s}{'in 3s':>7s}{'epochs/s':>10s}")
    for (tid, model), rows in sorted(res.items()):
        s = {k: np.mean([r[0][k] for r in rows]) for k in ("rms_x_m", "rms_y_m", "anees_pos", "within_3sigma")}
        e = {k: np.mean([r[1][k] for r in rows]) for k in ("rms_x_m", "rms_y_m")}
        rate = np.mean([r[2] for r in rows])
        px, py = PUBLISHED[tid]
        print(f"{names[tid]:18s}{model:7s}{1e3 * s['rms_x_m']:11.2f}{1e3 * s['rms_y_m']:7.2f}{1e3 * e['rms_x_m']:8.2f}"
              f"{1e3 * e['rms_y_m']:7.2f}{1e3 * px:13.1f}{1e3 * py:7.1f}{s['anees_pos']:7.2f}{100 * s['within_3sigma']:6.1f}%"
              f"{rate:10.0f}")
    print("\nS3's figures used the camera itself as the reference, so they are not errors against a truth.")


if __name__ == "__main__":
    main()
