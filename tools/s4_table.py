#!/usr/bin/env python3
"""The S4 table on ``dual-antenna-s4``, and the tunnel check (docs/baseline-and-alignment.md).

    .venv/bin/python tools/s4_table.py                 # track, both baselines, angles and phases; town
    .venv/bin/python tools/s4_table.py --only track    # just the table

Track (cart, 14 runs on 120 m): azimuth and elevation RMS of the baseline direction from the GNSS
receiver alone (its ``baseline.csv``) and from fgnav's smoother (the smoothed attitude applied to the
body baseline), for 0.15 m and 0.5 m, next to S4's published EKF figures.  RMS over the 14 runs (the
cart moving on the track) and over the whole recording.

Town (car, 50 s tunnel, GNSS outliers up to 10 m): the largest step of heading and roll between
consecutive outputs around the reacquisition (minus the true step), and what was flagged.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

PUBLISHED_EKF = {0.15: (0.35, 0.05), 0.5: (0.18, 0.05)}  #: S4: azimuth, elevation RMS [deg]


def _wrap(x):
    return (np.asarray(x) + 180.0) % 360.0 - 180.0


def smoothed_angles(sol, baseline_b, t_s):
    """Azimuth and elevation [deg] of the body baseline under the smoothed attitude at times ``t_s`` (keyframes)."""
    from fgnav.sensors.baseline import azimuth_elevation

    i = np.searchsorted(sol.t_s, t_s)
    assert np.allclose(sol.t_s[i], t_s), "baseline epochs must be keyframes"
    u = sol.R_nb()[i] @ (np.asarray(baseline_b, float) / np.linalg.norm(baseline_b))
    az, el = azimuth_elevation(u)
    return np.degrees(az), np.degrees(el)


def rms(x) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x**2)))


def run_case(site: str, length: float, seed: int, use: str, tmp: Path, duration=None, out=None):
    from fgnav.io.dataset import read_dataset
    from fgnav.options import RunOptions
    from fgnav.pipeline import run
    from fgnav.sim import resolve, write
    from fgnav.sim import run as simulate_in_memory

    sc = resolve("dual-antenna-s4", duration_s=duration, site=site, baseline_length_m=length)
    sim = simulate_in_memory(sc, seed)
    ds = write(sim, tmp / f"{site}-{length}-{seed}")
    rec = read_dataset(ds)
    t0 = time.perf_counter()
    sol, summary = run(rec, out, RunOptions(progress=False, attitude={"baseline": {"use": use}}))
    elapsed = time.perf_counter() - t0
    truth = pd.read_csv(ds / "truth_baseline.csv")
    az, el = smoothed_angles(sol, rec.config.baseline.baseline_b_m, truth.t_s.to_numpy())
    e_az = _wrap(az - truth.azimuth_deg.to_numpy())
    e_el = el - truth.elevation_deg.to_numpy()
    runs = sim.route.marks.get("runs")
    on = np.zeros(len(truth), bool)
    for a, b in runs or [(truth.t_s.iloc[0], truth.t_s.iloc[-1])]:
        on |= (truth.t_s.to_numpy() >= a) & (truth.t_s.to_numpy() <= b)
    res = {
        "site": site, "length_m": length, "use": use, "seed": seed, "elapsed_s": elapsed, "epochs": len(truth),
        "gnss_az_rms_deg": rms(truth.err_az_deg[on]), "gnss_el_rms_deg": rms(truth.err_el_deg[on]),
        "fgnav_az_rms_deg": rms(e_az[on]), "fgnav_el_rms_deg": rms(e_el[on]),
        "gnss_az_rms_all_deg": rms(truth.err_az_deg), "fgnav_az_rms_all_deg": rms(e_az),
        "gnss_el_rms_all_deg": rms(truth.err_el_deg), "fgnav_el_rms_all_deg": rms(e_el),
        "jumps_true": int(pd.Series(truth.jump.to_numpy()).diff().fillna(truth.jump.iloc[0]).gt(0).sum()),
        "outliers_true": int(truth.outlier.sum()),
    }
    return res, sol, summary, rec, sim, truth


def tunnel_report(sol, summary, rec, sim, truth) -> dict:
    """Largest heading/roll step between consecutive outputs within 10 s of the tunnel exit, against the truth's."""
    from fgnav.evaluate import interpolate_truth
    from fgnav.transform import R_nb_to_euler

    a, b = sim.route.marks["tunnel"]
    tab = sol.navigation_table()
    t = tab.t_s.to_numpy()
    m = (t >= b - 10.0) & (t <= b + 10.0)
    idx = np.flatnonzero(m)
    _, _, _, _, _, R = interpolate_truth(rec.truth, t[idx])
    tr = np.stack(R_nb_to_euler(R), axis=1)
    out = {"tunnel_s": [a, b]}
    for k, name in ((2, "heading"), (0, "roll")):
        est = tab[f"{name}_deg"].to_numpy()[idx]
        d_est = _wrap(np.diff(est))
        d_tru = _wrap(np.diff(tr[:, k]))
        out[f"max_step_{name}_deg"] = float(np.max(np.abs(d_est)))
        out[f"max_step_{name}_minus_true_deg"] = float(np.max(np.abs(d_est - d_tru)))
        err = _wrap(est - tr[:, k])
        out[f"{name}_error_range_deg"] = [float(err.min()), float(err.max())]
    ev = sol.tables.get("baseline_events")
    out["baseline_events"] = {"jumps": int((ev.kind == "jump").sum()), "outliers": int((ev.kind == "outlier").sum())} if ev is not None else {}
    out["baseline_true"] = {"jump_epochs": int(truth.jump.sum()), "outlier_epochs": int(truth.outlier.sum())}
    gr = sol.tables["gnss_residuals"]
    ge = pd.read_csv(Path(rec.source) / "truth_gnss_errors.csv")
    flagged = gr.pos_weight.to_numpy() < 1.0
    true_out = ge.outlier.to_numpy().astype(bool)
    out["gnss_outliers"] = {"true": int(true_out.sum()), "flagged": int(flagged.sum()),
                            "true_flagged": int((flagged & true_out).sum())}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", choices=["track", "town"], default=None)
    ap.add_argument("--no-phases", action="store_true", help="skip the carrier-phase runs")
    ap.add_argument("--duration", type=float, default=None, help="cut the route (quick checks)")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="fgnav-s4-") as tmp:
        tmp = Path(tmp)
        if a.only in (None, "track"):
            for L in (0.15, 0.5):
                for use in ("angles",) + (() if a.no_phases else ("phases",)):
                    r, *_ = run_case("track", L, a.seed, use, tmp, a.duration)
                    rows.append(r)
                    print(f"  track {L} m {use}: {r['elapsed_s']:.1f} s", file=sys.stderr)
            print(f"dual-antenna-s4, track: cart, {14} runs on 120 m, seed {a.seed}; RMS over the runs [deg]\n")
            print(f"{'baseline':>9s} {'input':>7s} | {'GNSS-only az':>12s} {'el':>6s} | {'fgnav az':>9s} {'el':>6s} | "
                  f"{'S4 EKF az':>9s} {'el':>6s} | {'fgnav az, whole run':>19s}")
            for r in rows:
                pa, pe = PUBLISHED_EKF[r["length_m"]]
                print(f"{r['length_m']:8.2f}m {r['use']:>7s} | {r['gnss_az_rms_deg']:12.3f} {r['gnss_el_rms_deg']:6.3f} | "
                      f"{r['fgnav_az_rms_deg']:9.3f} {r['fgnav_el_rms_deg']:6.3f} | {pa:9.2f} {pe:6.2f} | {r['fgnav_az_rms_all_deg']:19.3f}")
            print()
        if a.only in (None, "town"):
            for L in (0.15, 0.5):
                r, sol, summary, rec, sim, truth = run_case("town", L, a.seed, "angles", tmp, a.duration)
                tr = tunnel_report(sol, summary, rec, sim, truth)
                print(f"dual-antenna-s4, town, {L} m, seed {a.seed}: tunnel {tr['tunnel_s'][0]:.0f}-{tr['tunnel_s'][1]:.0f} s; "
                      f"azimuth RMS GNSS-only {r['gnss_az_rms_all_deg']:.3f}, fgnav {r['fgnav_az_rms_all_deg']:.3f} deg")
                print(f"  within 10 s of the exit: largest step between consecutive outputs heading "
                      f"{tr['max_step_heading_deg']:.4f} deg (minus the true step: {tr['max_step_heading_minus_true_deg']:.4f}), "
                      f"roll {tr['max_step_roll_deg']:.4f} deg (minus true: {tr['max_step_roll_minus_true_deg']:.4f}); "
                      f"heading error range {tr['heading_error_range_deg'][0]:+.3f}..{tr['heading_error_range_deg'][1]:+.3f} deg")
                print(f"  flagged: baseline {tr['baseline_events']} (true: {tr['baseline_true']}); GNSS outliers "
                      f"{tr['gnss_outliers']['true_flagged']} of {tr['gnss_outliers']['true']} down-weighted, "
                      f"{tr['gnss_outliers']['flagged']} epochs down-weighted in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
