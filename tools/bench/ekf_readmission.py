"""EKF and GNSS after outages: GNSS-on horizontal RMS with and without the first epochs after each
outage, without gating, with S2's gate alone and with S2 and the re-admission of fgnav.kalman.readmission
-- the check that a gated filter does not hold its own drift when GNSS returns (if it does, the first
RMS is well above the second with S2 alone).

    python tools/bench/ekf_readmission.py DATASET [--every 180 --duration 60 --after 5]

Prints, per setting, the RMS over GNSS epochs, the same without the ``--after`` seconds after each
outage, their ratio, the worst post-outage error, the re-admitted epochs and the CPU time of the filter.
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def main(argv=None) -> int:
    from fgnav.evaluate import evaluate
    from fgnav.graph.problem import Problem
    from fgnav.io.dataset import read_dataset
    from fgnav.kalman import KalmanOptions
    from fgnav.kalman.ekf import run_ekf
    from fgnav.options import RunOptions
    from fgnav.pipeline import periodic_outages

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("--every", type=float, default=180.0)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--after", type=float, default=5.0, help="seconds after each outage left out of the second RMS")
    ap.add_argument("--without", default="", help="sensors left out, e.g. odometer,nhc (the IMU + GNSS core)")
    a = ap.parse_args(argv)
    rec = read_dataset(a.dataset)
    opt = RunOptions(progress=False)
    outages = periodic_outages(rec.t_start_s, rec.t_end_s, a.every, a.duration)
    opt.gnss.outages = outages
    opt.without = [w for w in a.without.split(",") if w]
    problem = Problem(rec, opt)
    t_gnss = problem.gnss.gd.t_s
    ends = np.array([s + d for s, d in outages])
    print(f"{a.dataset}: {rec.t_end_s - rec.t_start_s:.0f} s, {len(outages)} outages of {a.duration:g} s every {a.every:g} s"
          + (f", without {a.without}" if a.without else ""))
    print(f"{'gating':>14s} {'GNSS-on RMS m':>14s} {'without post':>13s} {'ratio':>6s} {'worst post m':>13s} "
          f"{'re-admitted':>11s} {'CPU s':>6s}")
    for name, ko in (("none", KalmanOptions(gating="none")), ("s2", KalmanOptions(gating="s2", readmission=False)),
                     ("s2+readmit", KalmanOptions(gating="s2", readmission=True))):
        c0 = time.process_time()
        sol = run_ekf(problem, ko)
        cpu = time.process_time() - c0
        n_re = len(sol.stats.get("gnss_readmitted_t_s", []))
        _, err = evaluate(sol.navigation_table(), rec.truth, [])
        at = np.isin(np.round(err["t_s"].to_numpy(), 6), np.round(t_gnss, 6))
        h = np.hypot(err["err_e_m"].to_numpy(), err["err_n_m"].to_numpy())
        t = err["t_s"].to_numpy()
        post = np.zeros(len(t), bool)
        for e in ends:
            post |= (t >= e) & (t < e + a.after)
        on, clean = h[at], h[at & ~post]
        r_on, r_clean = float(np.sqrt(np.mean(on ** 2))), float(np.sqrt(np.mean(clean ** 2)))
        worst = float(h[at & post].max()) if np.any(at & post) else float("nan")
        print(f"{name:>14s} {r_on:14.3f} {r_clean:13.3f} {r_on / r_clean:6.2f} {worst:13.2f} {n_re:11d} {cpu:6.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
