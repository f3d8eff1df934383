"""Must-show (docs/camera-lidar.md): lidar odometry on the Radish ACES recording (2-D laser + wheel odometry).

Registers every scan against a local map of the previous ones (fgnav.lidar.odometry.LidarOdometry2D),
fuses the lidar relative poses with the wheel odometry in a Pose2 graph (fgnav.lidar.planar_graph), and
prints the Kümmerle et al. relative errors on the benchmark's relations (aces.relations): odometry alone,
lidar odometry alone (registrations chained), and fgnav (both).  Throughput: scans registered per second,
as a ratio to the laser's rate; run it on one core:

    taskset -c 0 .venv/bin/python tools/aces_lidar.py
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from fgnav.lidar.carmen import read_carmen
from fgnav.lidar.odometry import LidarOdometry2D, LidarOdometryOptions, between2
from fgnav.lidar.planar_graph import PlanarPoseGraph
from fgnav.lidar.relations import Relations, read_relations, relative_errors


def main():
    ap = argparse.ArgumentParser()
    default = Path(os.environ.get("FGNAV_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data")) / "radish-aces-2dlidar"
    ap.add_argument("--data", default=str(default))
    ap.add_argument("--mode", default="map", choices=["map", "scan"])
    args = ap.parse_args()
    d = Path(args.data)
    t0 = time.perf_counter()
    log = read_carmen(d / "aces.clf.bz2")
    rel = read_relations(d / "aces.relations")
    t_read = time.perf_counter() - t0
    odo = between2(log.odom_xyt[:-1], log.odom_xyt[1:])
    lo = LidarOdometry2D(LidarOdometryOptions(mode=args.mode), log.laser_in_robot_xyt)
    f = lo.run([log.points(k) for k in range(len(log))], odo)
    rate = 1.0 / float(np.median(np.diff(log.t_s)))
    n_deg = sum(x.registration.is_degenerate for x in f)
    print(f"ACES: {len(log)} scans over {log.t_s[-1] - log.t_s[0]:.0f} s ({rate:.2f} Hz), read in {t_read:.1f} s; "
          f"{len(f)} registrations ({args.mode}), {n_deg} degenerate")
    print(f"throughput: {(len(log) - 1) / lo.seconds:.0f} scans registered per second = "
          f"{(len(log) - 1) / lo.seconds / rate:.0f}x the laser's rate (cores: {os.sched_getaffinity(0)})")
    g = PlanarPoseGraph(log.t_s, odo, lidar=f)
    xyt, P = g.solve(marginals=False)
    print(f"pose graph: {g.K} poses, {g.stats['factors']} factors, solved in {g.stats['seconds']:.1f} s")
    lid, _ = g.solve(with_odometry=False, marginals=False)
    sets = {"all relations": np.ones(len(rel), bool), "relations < 5 s apart": (rel.t2_s - rel.t1_s) < 5.0,
            "relations >= 5 s apart": (rel.t2_s - rel.t1_s) >= 5.0}
    for name, m in sets.items():
        r_sub = Relations(rel.t1_s[m], rel.t2_s[m], rel.xyt[m])
        print(f"\n{name} ({int(m.sum())}):  translational [m] abs mean +- std | squared mean; rotational [deg] abs mean +- std | squared mean")
        for label, x in (("wheel odometry", log.odom_xyt), ("lidar odometry", lid), ("fgnav (both)", xyt)):
            e = relative_errors(log.t_s, x, r_sub)
            print(f"  {label:15s} {e['trans_abs_mean_m']:.4f} +- {e['trans_abs_std_m']:.4f} | {e['trans_sq_mean_m2']:.4f}   "
                  f"{e['rot_abs_mean_deg']:.3f} +- {e['rot_abs_std_deg']:.3f} | {e['rot_sq_mean_deg2']:.3f}")


if __name__ == "__main__":
    main()
