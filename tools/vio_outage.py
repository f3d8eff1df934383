"""Must-show (docs/camera-lidar.md): visual-inertial odometry over a GNSS outage on the synthetic camera.

Simulates car-s1 (600 s) with the synthetic camera (fgnav.sim.camera.CameraSim) for several seeds,
withholds GNSS over the outages, smooths with and without the camera, and prints

- the drift in % of the distance travelled in each outage: the largest horizontal error change
  relative to the error at the last keyframe before the outage, divided by the true distance;
- the consistency: ANEES per degree of freedom of position and attitude over the outage keyframes,
  pooled over the seeds, against the chi-square 95 % bounds (fgnav.evaluate.anees_consistency).

    .venv/bin/python tools/vio_outage.py --seeds 5
"""
from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from fgnav.evaluate import anees_consistency, error_table
from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions
from fgnav.pipeline import run
from fgnav.sim import runner
from fgnav.sim.camera import CameraSim
from fgnav.sim.car_s1 import CarS1


def outage_stats(errors, traj_t, outage, truth):
    a, d = outage
    t = errors["t_s"].to_numpy()
    e = errors[["err_e_m", "err_n_m"]].to_numpy()
    before = np.flatnonzero(t <= a)[-1]
    m = (t > a) & (t <= a + d)
    drift = np.linalg.norm(e[m] - e[before], axis=1).max()
    tt = truth.t_s
    v = np.linalg.norm(truth.vel_enu_mps[:, :2], axis=1)
    mm = (tt >= a) & (tt <= a + d)
    dist = float(np.trapezoid(v[mm], tt[mm]))
    return drift, dist, m


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--outage", type=float, nargs=2, action="append", metavar=("START", "DURATION"))
    args = ap.parse_args()
    outages = [tuple(o) for o in args.outage] if args.outage else [(120.0, 60.0), (330.0, 60.0)]
    rows = {}
    nees = {"camera": {"position": [], "attitude": []}, "no camera": {"position": [], "attitude": []}}
    for seed in range(args.seeds):
        with tempfile.TemporaryDirectory() as tmp:
            sim = runner.run(CarS1(duration_s=args.duration, sensors=(CameraSim(),)), seed=seed)
            runner.write(sim, tmp)
            rec = read_dataset(tmp)
            for label, without in (("camera", []), ("no camera", ["camera"])):
                opt = RunOptions(without=without, progress=False)
                opt.gnss.outages = list(outages)
                t0 = time.perf_counter()
                sol, summary = run(rec, options=opt)
                sec = time.perf_counter() - t0
                traj = sol.navigation_table()
                err = error_table(traj, rec.truth)
                masks = []
                for o in outages:
                    drift, dist, m = outage_stats(err, traj["t_s"], o, rec.truth)
                    rows.setdefault((label, o), []).append((drift, dist))
                    masks.append(m)
                m_all = np.any(masks, axis=0)
                for g in ("position", "attitude"):
                    nees[label][g].append((err["t_s"].to_numpy()[m_all], err[f"nees_{g}"].to_numpy()[m_all]))
                f = summary["factors"]
                print(f"seed {seed} {label:9s}: {sec:5.1f} s, tracks {f.get('camera_tracks', 0)}, "
                      f"degenerate {f.get('camera_tracks_degenerate', 0)}, outliers {f.get('camera_outliers', 0)}; "
                      + ", ".join(f"drift {d:.2f} m / {L:.0f} m" for d, L in (r[-1] for k, r in rows.items() if k[0] == label)), flush=True)
    print()
    print(f"{'':10s} {'outage':>14s} {'distance m':>11s} {'drift m (mean)':>15s} {'drift % of distance':>20s}")
    for (label, o), r in rows.items():
        d = np.array(r)
        pct = 100 * d[:, 0] / d[:, 1]
        print(f"{label:10s} {o[0]:6.0f}+{o[1]:<6.0f} {d[:, 1].mean():11.0f} {d[:, 0].mean():15.2f} "
              f"{pct.mean():10.3f} (max {pct.max():.3f})")
    print()
    for label in nees:
        for g in ("position", "attitude"):
            runs = nees[label][g]
            common = runs[0][0]
            for t, _ in runs[1:]:
                common = np.intersect1d(common, t)
            x = np.array([v[np.isin(t, common)] for t, v in runs])  # the outage keyframes every run has
            c = anees_consistency(x, 3)
            print(f"{label:10s} {g:9s} ANEES/dof over the outages {c['anees']:.2f}, 95 % bounds "
                  f"[{c['bounds'][0]:.2f}, {c['bounds'][1]:.2f}] ({c['runs']} runs x {c['epochs']} epochs), "
                  f"epochs inside {100 * c['epoch_fraction_inside']:.0f} %")


if __name__ == "__main__":
    main()
