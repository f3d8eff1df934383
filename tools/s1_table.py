#!/usr/bin/env python3
"""The S1 table recomputed by fgnav on car-s1, next to the published one, in one command.

    .venv/bin/python tools/s1_table.py [--workdir /tmp/fgnav-s1] [--seed 0] [--after 1200]

Simulates car-s1 (default seed, 1 h, 100 Hz IMU, pulse odometer) unless ``--dataset`` is given, smooths
it in the configurations of S1 and prints RMS errors (east = "lon", north = "lat", up = "height",
heading, roll, pitch) against the simulation's truth, beside S1's figures against a NovAtel SPAN:

- INS+GNSS+odometer: every sensor (odometer speed with scale factor and mounting angles, the
  non-holonomic constraint, zero velocity on stops);
- INS+GNSS: without odometer and non-holonomic constraint (S1's configuration);
- INS+odometer: GNSS only until ``--after`` (default 1200 s: the 10 min first stop and 10 min of
  driving; GNSS cannot give a heading before the car moves), then odometer, constraints and IMU alone
  for the remaining 30 km.  S1's own INS+odometer run had no GNSS after the initial alignment
  (``--also-alignment-only`` adds that run: GNSS until 630 s, the end of the 30 s straight).

Then: the drift of the GNSS-free run against what the odometer's calibration implies, the
calibration (scale factor, mounting angles) against the simulated truth with its estimability, and
the estimability (S9) of heading on the long first stop and of roll on a straight road without GNSS.
Outputs of every run are kept under ``--workdir``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

#: S1, Table: RMS against a NovAtel SPAN reference (lon m, lat m, height m, heading deg, roll deg, pitch deg)
PUBLISHED = {
    "INS+GNSS+odometer": (1.17, 0.95, 1.31, 1.44, 0.07, 0.08),
    "INS+GNSS": (3.16, 1.48, 1.40, 2.28, 0.14, 0.16),
    "INS+odometer": (1245, 559, 159, 7.90, 2.98, 1.06),
}


def _rms(x):
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x[np.isfinite(x)] ** 2)))


def run_config(rec, name: str, options: dict, out: Path) -> dict:
    from fgnav.evaluate import evaluate
    from fgnav.options import RunOptions
    from fgnav.pipeline import run

    opt = RunOptions.model_validate({"progress": False, **options})
    t0 = time.perf_counter()
    sol, summary = run(rec, out, opt)
    m, err = evaluate(sol.navigation_table(), rec.truth)
    err.to_csv(out / "errors.csv", index=False)
    return {"name": name, "options": options, "seconds": time.perf_counter() - t0, "metrics": m, "errors": err, "sol": sol,
            "rms": (_rms(err.err_e_m), _rms(err.err_n_m), _rms(err.err_u_m), m["heading_rms_deg"], m["roll_rms_deg"], m["pitch_rms_deg"])}


def drift_report(rec, res: dict, after: float) -> list[str]:
    """Horizontal error of the GNSS-free part against the odometer calibration's own prediction."""
    err, sol = res["errors"], res["sol"]
    tr = rec.truth
    speed = np.linalg.norm(tr.vel_enu_mps, axis=1)
    moving_t = tr.t_s[speed > 0.1]
    t_end = float(moving_t.max())  # the end of the drive (the final stop follows)
    m = (tr.t_s >= after) & (tr.t_s <= t_end)
    dist = float(np.trapezoid(speed[m], tr.t_s[m]))
    k = int(np.argmin(np.abs(err.t_s.to_numpy() - t_end)))
    row = err.iloc[k]
    # along-track at the end of the drive: the direction of travel just before stopping
    j = int(np.searchsorted(tr.t_s, t_end - 5.0))
    d = tr.vel_enu_mps[j, :2] / np.linalg.norm(tr.vel_enu_mps[j, :2])
    along = float(row.err_e_m * d[0] + row.err_n_m * d[1])
    cross = float(-row.err_e_m * d[1] + row.err_n_m * d[0])
    cal = sol.tables["odometer_calibration"]
    i = int(np.searchsorted(cal.t_s.to_numpy(), after, side="right")) - 1
    sk_after = float(cal.sigma_scale_factor.iloc[i])
    truth_k = float(pd.read_csv(Path(rec.source) / "truth_odometer.csv").scale_factor.mean())
    # path length travelled after T, estimated vs true: what the odometer's scale factor governs
    # (the route is out-and-back, so a scale error largely cancels in the final position)
    traj_all = sol.navigation_table()
    te = traj_all.t_s.to_numpy()
    me = (te >= after) & (te <= t_end)
    v_est = np.linalg.norm(traj_all[["ve_mps", "vn_mps", "vu_mps"]].to_numpy()[me], axis=1)
    v_tru = np.linalg.norm(np.column_stack([np.interp(te[me], tr.t_s, tr.vel_enu_mps[:, c]) for c in range(3)]), axis=1)
    path_err = float(np.trapezoid(v_est, te[me]) - np.trapezoid(v_tru, te[me]))
    node_k = cal.scale_factor.to_numpy()[(cal.t_s.to_numpy() >= after) & (cal.t_s.to_numpy() <= t_end)]
    k_err = float(np.mean(node_k) - truth_k)
    traj = sol.navigation_table()
    q = int(np.argmin(np.abs(traj.t_s.to_numpy() - t_end)))
    sig_h = float(np.hypot(traj.sigma_e_m.iloc[q], traj.sigma_n_m.iloc[q]))
    h = np.hypot(err.err_e_m, err.err_n_m).to_numpy()
    after_mask = err.t_s.to_numpy() > after
    nees = err.nees_position.to_numpy()[after_mask]
    return [
        f"  GNSS withheld after {after:.0f} s: {dist / 1e3:.1f} km driven without GNSS until the final stop at {t_end:.0f} s",
        f"  horizontal error: RMS {_rms(h[after_mask]):.1f} m, max {h[after_mask].max():.1f} m; at the end of the drive "
        f"{np.hypot(along, cross):.1f} m ({along:+.1f} m along track, {cross:+.1f} m across)",
        f"  path length after {after:.0f} s: estimated minus true {path_err:+.1f} m; the odometer's calibration predicts "
        f"(k_est - k_true) x distance = {k_err:+.2e} x {dist / 1e3:.1f} km = {k_err * dist:+.1f} m, with the scale factor's "
        f"sigma at {after:.0f} s ({sk_after:.2e}) {sk_after * dist:.1f} m (1 sigma)",
        f"  the rest of the position error is heading: the smoother's own horizontal 1-sigma at the end is {sig_h:.1f} m",
        f"  consistency of the GNSS-free part: position ANEES {np.nanmean(nees) / 3:.2f}, "
        f"{100 * np.mean(np.abs(err.err_e_m.to_numpy()[after_mask]) <= 3 * traj.set_index('t_s').loc[err.t_s[after_mask], 'sigma_e_m'].to_numpy()):.1f} % "
        "of east errors within 3 sigma",
    ]


def calibration_report(rec, res: dict) -> list[str]:
    truth = pd.read_csv(Path(rec.source) / "truth_odometer.csv")
    cal = res["sol"].tables["calibration"].set_index("name")
    rows = [("odometer.scale_factor", float(truth.scale_factor.mean()), ""),
            ("odometer.mounting_pitch", float(truth.mount_pitch_deg.iloc[0]), " deg"),
            ("odometer.mounting_heading", float(truth.mount_heading_deg.iloc[0]), " deg")]
    out = [f"  {'state':28s} {'true':>10s} {'estimate':>10s} {'sigma':>9s} {'z':>6s} {'mu':>6s}"]
    for name, tv, unit in rows:
        r = cal.loc[name]
        out.append(f"  {name:28s} {tv:10.5g} {r.estimate:10.5g} {r.sigma:9.2g} {(r.estimate - tv) / r.sigma:+6.2f} "
                   f"{r.estimability:6.3f}{unit}")
    return out


def observability(rec, options: dict, windows: list[tuple[str, float, float]]) -> list[str]:
    """S9 estimability of roll/pitch/heading from the data of each window alone (5 deg prior)."""
    from fgnav.graph.initial import WindowedInitializer
    from fgnav.graph.problem import Problem
    from fgnav.options import RunOptions
    from fgnav.solvers.batch import levenberg_marquardt
    from fgnav.solvers.estimability import attitude_estimability

    opt = RunOptions.model_validate({"progress": False, **options})
    p = Problem(rec, opt)
    values = WindowedInitializer(p).run(lambda g, v: levenberg_marquardt(p, g, v, opt.solver)[0])
    out = []
    for label, a, b in windows:
        i0, i1 = int(np.searchsorted(p.t_kf, a)), int(np.searchsorted(p.t_kf, b))
        r = attitude_estimability(p, values, i0, i1, 5.0)
        mu, sg = r["estimability"], r["sigma_post_deg"]
        out.append(f"  {label:58s} roll {mu[0]:.3f} ({sg[0]:.3f} deg)  pitch {mu[1]:.3f} ({sg[1]:.3f})  heading {mu[2]:.3f} ({sg[2]:.3f})")
    return out


def straight_and_turning_windows(rec, after: float, length_s: float = 60.0):
    """A straight and a turning window of ``length_s`` while driving after ``after`` (from the truth)."""
    tr = rec.truth
    t = tr.t_s
    speed = np.linalg.norm(tr.vel_enu_mps, axis=1)
    head = np.unwrap(np.radians(tr.rph_deg[:, 2]))
    best_s = best_t = None
    for a in np.arange(after + 10.0, t.max() - length_s, 5.0):
        m = (t >= a) & (t <= a + length_s)
        if speed[m].min() < 5.0:
            continue
        turn = float(np.degrees(np.ptp(head[m])))
        if best_s is None or turn < best_s[0]:
            best_s = (turn, a)
        if best_t is None or turn > best_t[0]:
            best_t = (turn, a)
    return best_s, best_t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", help="car-s1 dataset folder (default: simulate it into the work folder)")
    ap.add_argument("--workdir", default="/tmp/fgnav-s1", help="where datasets and outputs go")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--after", type=float, default=1200.0, help="GNSS withheld after this time in the INS+odometer run [s]")
    ap.add_argument("--also-alignment-only", action="store_true", help="add the S1-like run with GNSS until 630 s")
    ap.add_argument("--no-observability", action="store_true", help="skip the window estimability section")
    a = ap.parse_args()

    from fgnav.io.dataset import read_dataset
    from fgnav.sim import simulate

    work = Path(a.workdir)
    ds = Path(a.dataset) if a.dataset else work / f"car-s1-seed{a.seed}"
    if not (ds / "dataset.yaml").is_file():
        print(f"simulating car-s1 (seed {a.seed}) into {ds} ...", flush=True)
        simulate("car-s1", ds, seed=a.seed)
    rec = read_dataset(ds)
    free = {"aiding": {"withhold_after_s": {"gnss": a.after}}, "solver": {"max_iterations": 10, "max_outer_iterations": 20}}
    configs = [("INS+GNSS+odometer", {}), ("INS+GNSS", {"without": ["odometer", "nhc"]}),
               ("INS+odometer", free)]
    labels = {"INS+odometer": f"INS+odometer (GNSS until {a.after:.0f} s)"}
    if a.also_alignment_only:
        configs.append(("INS+odometer, S1-like", {"aiding": {"withhold_after_s": {"gnss": 630.0}}, "solver": {"max_iterations": 10, "max_outer_iterations": 20}}))
        labels["INS+odometer, S1-like"] = "INS+odometer (GNSS until 630 s)"
    results = []
    for name, options in configs:
        out = work / "out" / name.replace("+", "_").replace(" ", "_").replace(",", "")
        print(f"running {name} ({json.dumps(options)}) ...", flush=True)
        results.append(run_config(rec, name, options, out))

    print()
    print(f"S1 table on car-s1 (seed {a.seed}, {rec.t_end_s - rec.t_start_s:.0f} s): RMS errors, fgnav (simulated truth) | "
          "S1 published (NovAtel SPAN reference)")
    hdr = f"{'configuration':38s} {'lon m':>8s} {'lat m':>8s} {'height m':>9s} {'heading':>8s} {'roll':>7s} {'pitch':>7s}   time"
    print(hdr)
    for r in results:
        v = r["rms"]
        print(f"{labels.get(r['name'], r['name']):38s} {v[0]:8.2f} {v[1]:8.2f} {v[2]:9.2f} {v[3]:8.3f} {v[4]:7.4f} {v[5]:7.4f}   {r['seconds']:.0f} s")
        pub = PUBLISHED.get(r["name"].split(",")[0])
        if pub is not None:
            print(f"{'  S1 published':38s} {pub[0]:8.2f} {pub[1]:8.2f} {pub[2]:9.2f} {pub[3]:8.2f} {pub[4]:7.2f} {pub[5]:7.2f}")
    print("(lon, lat, height: east, north, up errors; heading, roll, pitch in deg)")
    for r in results:
        m = r["metrics"]
        print(f"  {labels.get(r['name'], r['name']):36s} ANEES position {m['anees_position']:.2f}, velocity {m['anees_velocity']:.2f}, "
              f"attitude {m['anees_attitude']:.2f}")
    print()
    print("Drift without GNSS against the odometer's calibration:")
    for r in results:
        if "withhold_after_s" in r["options"].get("aiding", {}):
            print(f" {labels.get(r['name'], r['name'])}")
            print("\n".join(drift_report(rec, r, r["options"]["aiding"]["withhold_after_s"]["gnss"])))
    print()
    print("Calibration against the simulated truth (z = (estimate - truth) / sigma; mu = 1 - sigma/prior sigma):")
    for r in results:
        if r["name"] != "INS+GNSS":
            print(f" {labels.get(r['name'], r['name'])}")
            print("\n".join(calibration_report(rec, r)))
    if not a.no_observability:
        print()
        print("Estimability (S9) of the attitude from one window of data alone, 5 deg prior on its first state "
          "(mu, and the posterior sigma):")
        st, tu = straight_and_turning_windows(rec, a.after)
        fs = float(rec.truth.t_s[np.flatnonzero(np.linalg.norm(rec.truth.vel_enu_mps, axis=1) > 0.01)[0]])
        print("\n".join(observability(rec, {}, [(f"first stop {100:.0f}-{fs - 100:.0f} s, GNSS+IMU+ZUPT", 100.0, fs - 100.0)])))
        print("\n".join(observability(rec, free, [
            (f"straight road {st[1]:.0f}-{st[1] + 60:.0f} s (turn {st[0]:.1f} deg), no GNSS", st[1], st[1] + 60.0),
            (f"turning road {tu[1]:.0f}-{tu[1] + 60:.0f} s (turn {tu[0]:.0f} deg), no GNSS", tu[1], tu[1] + 60.0)])))
        ab = rec.config.imu.noise.accel_bias_initial_sigma_mps2
        print(f"  (on the straight, roll is known only as well as the lateral accelerometer bias prior allows, "
              f"{ab:g} m/s^2 / g = {np.degrees(ab / 9.81):.3f} deg: S1's weak roll; a turn separates the two)")
    print()
    print("How the simulated sensors differ from S1's: see docs/odometer.md (ideal road: no multipath, no gravity "
          "anomaly, exactly known noise models; the odometer's scale error is constant; S1's reference is itself a "
          "SPAN system with its own errors).")
    print(f"outputs of every run: {work / 'out'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
