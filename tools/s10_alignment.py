#!/usr/bin/env python3
"""The S10 figure: static alignment of a navigation-grade IMU on a disturbed base, over many seeds (docs/baseline-and-alignment.md).

    .venv/bin/python tools/s10_alignment.py --seeds 20            # alignment and smoother, 2 processes
    .venv/bin/python tools/s10_alignment.py --seeds 40 --no-smoother

For every seed, ``static-align-s10`` is simulated (engine vibration, wind sway, crew moving) and
the heading error is measured, in the same run, for

- plain averaging: the mean specific force and mean gyro rate over the static period, analytic
  gyrocompassing (what a textbook coarse alignment does);
- fgnav's alignment: the inertial-frame fit (:func:`fgnav.alignment.inertial_frame_fit`);
- fgnav's smoother (``fgnav run`` with default options), refining the alignment with every factor.

Errors are at the end of the static period (the state handed to navigation); plain averaging's
single attitude is used there as it would be.  Printed: RMS over seeds, and the predicted sigma.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def _wrap(x):
    return (np.asarray(x) + 180.0) % 360.0 - 180.0


def one_seed(seed: int, duration_s: float, smoother: bool, zupt_window_s: float | None,
             zupt_sigma_rotation_deg: float | None = None) -> dict:
    from fgnav.alignment import align
    from fgnav.evaluate import error_table, interpolate_truth
    from fgnav.graph.initial import chain_attitude
    from fgnav.graph.problem import Problem
    from fgnav.io.dataset import read_dataset
    from fgnav.options import RunOptions
    from fgnav.pipeline import run
    from fgnav.sim import simulate
    from fgnav.transform import R_nb_to_euler

    with tempfile.TemporaryDirectory(prefix="fgnav-s10-") as tmp:
        ds = simulate("static-align-s10", Path(tmp) / "ds", seed=seed, duration_s=duration_s)
        rec = read_dataset(ds)
    opts = RunOptions(progress=False)
    if zupt_window_s:
        opts.zupt.window_s = zupt_window_s
    if zupt_sigma_rotation_deg:
        opts.zupt.sigma_rotation_deg = zupt_sigma_rotation_deg
    p = Problem(rec, opts)
    al = align(p, lambda R, bg, i: chain_attitude(p, R, bg, i))
    g = al.details["gyrocompass"]
    t_end = float(p.t_kf[-1])
    _, lat, lon, _, _, R_true = interpolate_truth(rec.truth, np.array([p.t_kf[0], t_end]))
    true_rph = np.stack(R_nb_to_euler(R_true), axis=1)
    R_chain = chain_attitude(p, p.frame.R_wn(lat[0], lon[0]) @ al.R_nb, np.zeros(3), p.K - 1)
    fg_end = np.array(R_nb_to_euler(p.frame.R_wn(lat[1], lon[1]).T @ R_chain[-1]))
    out = {
        "seed": seed, "static_s": g["static_s"], "predicted_sigma_deg": g["predicted_sigma_heading_deg"],
        "plain_heading_err_deg": float(_wrap(g["plain_average"]["heading_deg"] - true_rph[1, 2])),
        "plain_roll_err_deg": float(g["plain_average"]["roll_deg"] - true_rph[1, 0]),
        "align_heading_err_deg": float(_wrap(fg_end[2] - true_rph[1, 2])),
        "align_heading_err_t0_deg": float(_wrap(al.rph_deg[2] - true_rph[0, 2])),
        "align_roll_err_deg": float(fg_end[0] - true_rph[1, 0]),
        "latitude_error_deg": g["latitude_error_deg"], "plain_latitude_error_deg": g["plain_average"]["latitude_estimate_deg"] - g["latitude_gnss_deg"],
    }
    if smoother:
        sol, summary = run(rec, None, opts)
        err = error_table(sol.navigation_table(), rec.truth)
        tab = sol.navigation_table()
        out.update(smoother_heading_err_deg=float(err.err_heading_deg.iloc[-1]),
                   smoother_heading_rms_time_deg=float(np.sqrt(np.mean(err.err_heading_deg**2))),
                   smoother_sigma_heading_deg=float(tab.sigma_heading_deg.iloc[-1]),
                   smoother_roll_err_deg=float(err.err_roll_deg.iloc[-1]),
                   zero_velocity_factors=int(summary["factors"].get("zero_velocity", 0)))
    return out


def realized_limit(seeds, duration_s: float) -> np.ndarray:
    """Heading error each seed's realised gyro errors impose on any static alignment [deg].

    ``-e_E / (W cos(lat))``, ``e_E`` the east component of the gyro's total error (bias and white
    noise) averaged over the static period: the part of the Earth rate no method can tell from a bias.
    Drawn from the simulator's own error streams (no trajectory needed).
    """
    from fgnav.earth import OMEGA_IE_RADPS
    from fgnav.sim import resolve
    from fgnav.sim.imu_errors import realise_errors
    from fgnav.sim.runner import sample_times
    from fgnav.transform import euler_to_R_nb

    sc = resolve("static-align-s10", duration_s=duration_s)
    t = sample_times(sc.imu.rate_hz, duration_s)
    R = euler_to_R_nb(sc.roll_deg, sc.pitch_deg, sc.heading_deg) @ sc.imu.R_bs
    m = t <= duration_s - 6.0  # the static period found by the alignment ends one 5 s window early
    out = []
    for seed in seeds:
        e = realise_errors(sc.imu, t, seed)
        e_n = R @ (e.gyro_white_s + e.gyro_bias_s)[m].mean(axis=0)
        out.append(-np.degrees(e_n[0] / (OMEGA_IE_RADPS * np.cos(np.radians(sc.origin_lat_deg)))))
    return np.array(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=1200.0)
    ap.add_argument("--no-smoother", action="store_true")
    ap.add_argument("--zupt-window", type=float, default=None, help="ZUPT detector window [s] (default: fgnav's)")
    ap.add_argument("--zupt-sigma-rotation", type=float, default=None, help="heading-hold sigma [deg] (default: fgnav's)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--realized-only", action="store_true",
                    help="only the heading error each seed's realised gyro errors impose (fast, no simulation)")
    a = ap.parse_args()
    seeds = range(a.first_seed, a.first_seed + a.seeds)
    lim = realized_limit(seeds, a.duration)
    if a.realized_only:
        print(f"seeds {a.first_seed}-{a.first_seed + a.seeds - 1}: RMS of the heading error the realised gyro errors impose "
              f"(east error / Earth rate): {np.sqrt(np.mean(lim**2)):.4f} deg")
        return 0
    with ProcessPoolExecutor(a.workers) as ex:
        rows = list(ex.map(one_seed, seeds, [a.duration] * a.seeds, [not a.no_smoother] * a.seeds, [a.zupt_window] * a.seeds,
                           [a.zupt_sigma_rotation] * a.seeds))
    def rms(k):
        return float(np.sqrt(np.mean([r[k] ** 2 for r in rows])))
    print(f"static-align-s10: {a.seeds} seeds x {a.duration:.0f} s, navigation-grade IMU, engine vibration, wind sway, crew moving")
    print(f"{'method':38s} {'heading RMS deg':>16s} {'max |err| deg':>14s} {'roll RMS deg':>13s}")
    lines = [("plain averaging (mean f, mean w)", "plain_heading_err_deg", "plain_roll_err_deg"),
             ("fgnav alignment (inertial-frame fit)", "align_heading_err_deg", "align_roll_err_deg")]
    if not a.no_smoother:
        lines.append(("fgnav smoother", "smoother_heading_err_deg", "smoother_roll_err_deg"))
    for name, k, kr in lines:
        print(f"{name:38s} {rms(k):16.4f} {max(abs(r[k]) for r in rows):14.4f} {rms(kr):13.4f}")
    print(f"predicted sigma (gyro bias and noise / Earth rate): {np.mean([r['predicted_sigma_deg'] for r in rows]):.4f} deg")
    if not a.no_smoother:
        print(f"smoother's own mean 1-sigma: {np.mean([r['smoother_sigma_heading_deg'] for r in rows]):.4f} deg; "
              f"heading RMS over time and seeds {np.sqrt(np.mean([r['smoother_heading_rms_time_deg'] ** 2 for r in rows])):.4f} deg; "
              f"zero-velocity factors per run {np.mean([r['zero_velocity_factors'] for r in rows]):.0f}")
    print(f"limit set by these seeds' realised gyro errors (east error / Earth rate): RMS {np.sqrt(np.mean(lim**2)):.4f} deg")
    print(f"latitude check RMS error: inertial-frame {rms('latitude_error_deg'):.3f} deg, plain {rms('plain_latitude_error_deg'):.3f} deg")
    print("per seed (heading errors deg: plain, alignment" + ("" if a.no_smoother else ", smoother") + ", realised limit):")
    for r, li in zip(rows, lim, strict=True):
        print(f"  {r['seed']:3d}: {r['plain_heading_err_deg']:+8.3f} {r['align_heading_err_deg']:+8.4f}"
              + ("" if a.no_smoother else f" {r['smoother_heading_err_deg']:+8.4f}") + f" {li:+8.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
