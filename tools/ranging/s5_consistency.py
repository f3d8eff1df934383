"""S5 consistency: NEES of the AUV's position over seeds against the chi-square bounds.

    .venv/bin/python tools/ranging/s5_consistency.py [--seeds 20] [--duration 1200]

Each seed simulates ``auv-transponders-s5`` (tactical IMU, GNSS for the first 150 s at the surface, then
two-way ranges to two seabed transponders with an unknown sound-speed scale factor) and smooths it with
the default options (outer loop up to 12 passes); NEES of the submerged keyframes.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from fgnav.evaluate_ranging import consistency_over_seeds
from fgnav.options import RunOptions
from fgnav.sim.auv_s5 import S5_DIVE_S


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--duration", type=float, default=1200.0)
    args = ap.parse_args(argv)
    opt = RunOptions()
    opt.solver.max_outer_iterations = 12
    t0 = time.perf_counter()
    r = consistency_over_seeds("auv-transponders-s5", range(args.seeds), opt, t_from_s=S5_DIVE_S, duration_s=args.duration)
    for g in ("position", "velocity", "attitude"):
        c = r[g]
        print(f"{g:9s} ANEES/dof {c['anees']:.3f}  95 % bounds [{c['bounds'][0]:.3f}, {c['bounds'][1]:.3f}] "
              f"({c['runs']} runs x 3 dof)  inside: {c['inside']}  epochs inside: {100 * c['epoch_fraction_inside']:.1f} %")
    h = np.array(r["horiz_rms_m"])
    print(f"submerged horizontal RMS per seed: median {np.median(h):.3f} m, max {h.max():.3f} m")
    print(json.dumps({g: r[g] for g in ("position", "velocity", "attitude")}))
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
