"""Must-show (docs/camera-lidar.md): lidar odometry on the synthetic lidar (open3d ray casting on a street mesh).

Simulates car-s1 (180 s) with a 16-beam lidar at 10 Hz (fgnav.sim.lidar.LidarSim), then compares on
relations taken from the truth (pose pairs 1 s and 10 s apart, the benchmark's metric in 3-D:
translation norm and rotation angle of ``delta_est^-1 delta_true``):

- lidar odometry alone: every second scan registered against a local map (open3d point-to-plane
  ICP, constant-velocity initial guess), chained;
- fgnav IMU + GNSS with GNSS withheld for 100 s, without the lidar;
- fgnav IMU + GNSS + lidar relative-pose factors (fgnav.graph.lidar_block), same outage.

Throughput: scans registered per second on one core, as a ratio to the lidar rate:

    taskset -c 0 .venv/bin/python tools/lidar_synthetic.py
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from fgnav.evaluate import evaluate, interpolate_truth
from fgnav.io.dataset import read_dataset
from fgnav.lidar.odometry import LidarOdometry3D, LidarOdometry3DOptions
from fgnav.options import RunOptions
from fgnav.pipeline import run
from fgnav.sim import runner
from fgnav.sim.car_s1 import CarS1
from fgnav.sim.lidar import LidarSim
from fgnav.transform import log_so3


def truth_poses(rec, t):
    _, lat, lon, h, _, R = interpolate_truth(rec.truth, t)
    return rec.frame.R_wn(lat, lon) @ R, rec.frame.geodetic_to_w(lat, lon, h)


def rel_errors(R_est, p_est, R_ref, p_ref, lag):
    """Translation [m] and rotation [deg] errors of the relative poses ``lag`` samples apart."""
    tr, rot = [], []
    for i in range(len(p_est) - lag):
        j = i + lag
        dR_e, dp_e = R_est[i].T @ R_est[j], R_est[i].T @ (p_est[j] - p_est[i])
        dR_r, dp_r = R_ref[i].T @ R_ref[j], R_ref[i].T @ (p_ref[j] - p_ref[i])
        E = dR_r.T @ dR_e
        tr.append(np.linalg.norm(dR_r.T @ (dp_e - dp_r)))
        rot.append(np.degrees(np.linalg.norm(log_so3(E))))
    return np.array(tr), np.array(rot)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", help="existing simulated dataset (default: simulate one)")
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--outage", type=float, nargs=2, default=(60.0, 100.0))
    args = ap.parse_args()
    tmp = None
    if args.dataset:
        folder = args.dataset
    else:
        tmp = tempfile.TemporaryDirectory()
        folder = tmp.name
        t0 = time.perf_counter()
        runner.write(runner.run(CarS1(duration_s=args.duration, sensors=(LidarSim(),)), seed=0), folder)
        print(f"simulated car-s1 {args.duration:g} s with the synthetic lidar in {time.perf_counter() - t0:.0f} s")
    rec = read_dataset(folder)
    sc = rec.streams["lidar"]
    T_bl = np.eye(4)
    T_bl[:3, :3], T_bl[:3, 3] = sc.R_bl, sc.t_bl
    # ---- lidar odometry alone, every second scan (5 Hz), chained
    idx = np.arange(1, len(sc), 2)  # scans at 0.2, 0.4, ... s: every whole second is one
    lo = LidarOdometry3D(LidarOdometry3DOptions(mode="map", map_scans=4))
    f = lo.run([sc.points(int(k))[0] for k in idx])
    print(f"lidar odometry: {len(f)} of {len(idx) - 1} registrations; {(len(idx) - 1) / lo.seconds:.1f} scans registered "
          f"per second = {(len(idx) - 1) / lo.seconds / (1 / np.median(np.diff(sc.t_s))):.2f}x the lidar rate "
          f"(cores {os.sched_getaffinity(0)}); degenerate {sum(r.registration.is_degenerate for r in f)}")
    T = [np.eye(4)]
    steps = {r.j: r.xyt for r in f}
    for k in range(1, len(idx)):
        T.append(T[-1] @ steps.get(k, np.eye(4)))
    T_wb = np.array([Tl @ np.linalg.inv(T_bl) for Tl in T])
    t_lid = sc.t_s[idx]
    # ---- fgnav with and without the lidar, GNSS withheld
    sols = {}
    for label, without in (("fgnav IMU+GNSS", ["lidar"]), ("fgnav IMU+GNSS+lidar", [])):
        opt = RunOptions(without=without, progress=False)
        opt.gnss.outages = [tuple(args.outage)]
        t0 = time.perf_counter()
        sol, summ = run(rec, options=opt)
        a, d = args.outage
        m, _ = evaluate(sol.navigation_table(), rec.truth, [(a, a + d)])
        sols[label] = sol
        print(f"{label}: {time.perf_counter() - t0:.0f} s; outage max horizontal error {m['outages'][0]['max_horiz_m']:.2f} m, "
              f"vertical {m['outages'][0]['max_vert_m']:.2f} m; ANEES position {m['anees_position']:.2f}, attitude {m['anees_attitude']:.2f}; "
              + ", ".join(f"{k} {v}" for k, v in summ["factors"].items() if k.startswith("lidar")))
    # ---- relations on a 1 s grid
    grid = np.arange(np.ceil(t_lid[0]), np.floor(min(t_lid[-1], rec.t_end_s)) + 1e-9, 1.0)
    est = {}
    common = np.intersect1d(grid, np.round(t_lid, 9))
    for sol in sols.values():
        common = np.intersect1d(common, np.round(sol.t_s, 9))  # grid times that are keyframes of every solution
    grid = common
    assert np.allclose(np.diff(grid), 1.0), "every whole second must be a keyframe of every solution"
    R_ref, p_ref = truth_poses(rec, grid)
    est = {}
    k = np.searchsorted(np.round(t_lid, 9), grid)
    est["lidar odometry alone"] = (T_wb[k][:, :3, :3], T_wb[k][:, :3, 3])
    for label, sol in sols.items():
        i = np.searchsorted(np.round(sol.t_s, 9), grid)
        est[label] = (sol.R_wb[i], sol.p_w[i])
    a, d = args.outage
    inside = (grid >= a) & (grid <= a + d)
    for lag in (1, 10):
        print(f"\nrelations {lag} s apart ({len(grid) - lag} on the whole-second grid; 'outage': those starting in it)")
        print(f"  {'':24s}{'trans abs mean m':>17s}{'std':>8s}{'rot abs mean deg':>18s}{'std':>8s}{'outage: trans':>15s}{'rot':>8s}")
        for label, (R, p) in est.items():
            tr, rot = rel_errors(R, p, R_ref, p_ref, lag)
            m = inside[: len(tr)]
            print(f"  {label:24s}{tr.mean():17.4f}{tr.std():8.4f}{rot.mean():18.4f}{rot.std():8.4f}{tr[m].mean():15.4f}{rot[m].mean():8.4f}")


if __name__ == "__main__":
    main()
