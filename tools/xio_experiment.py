#!/usr/bin/env python3
"""Controlled experiment on one x-io walk: the upstream method and fgnav's smoother on the same samples,
one thing changed at a time (docs/pedestrian.md, Real walks).

Starting from the upstream method as its script runs it (tools/xio_walks.py ``upstream_method``), each
row changes one thing toward fgnav and prints the end error (3-D and horizontal; the walk is closed):

- (a reading fgnav does not do, for scale) every line taken as one sample at the nominal 400 Hz;
- U1 the file's repeated lines dropped (they repeat stamp and values: a sample logged twice);
- U2 fgnav's samples: repeated lines dropped and the lost samples bridged by interpolation, as
  ``fgnav run`` reads the file (``imu.columns``, deg/s and g declared);
- U3 g: 9.80665 m/s^2 per g (fgnav's unit) and the local normal gravity instead of the script's 9.81;
- U4 the stance mask: fgnav's SHOE stances (with the stance model's trim) instead of the upstream's
  |a| > 3 m/s^2 motion mask;
- U5 the gyro bias: Fusion fed the gyro minus the smoother's bias nodes instead of its own ``Bias``;
- U6 the attitude: the smoother's (its keyframes, propagated by the bias-corrected gyro) instead of
  Fusion's;

then fgnav's own end error (``--without closure``) for each stance model.  U5 and U6 use the smoother
of each stance model.  ``--walk`` picks the walk (models were chosen on ``short_walk``).

    PYTHONPATH=. .venv/bin/python tools/xio_experiment.py --out /tmp/xio-exp [--walk short_walk]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import xio_walks as xw  # the tool beside this one


def smoother_attitude(t_kf_s, R_wb, t_s, dt_s, gyro_radps, bg_radps) -> np.ndarray:
    """``R_wb`` at every sample: from the last keyframe at or before it, the bias-corrected gyro integrated
    (the product of each sample's own rotation, the part of a sample after the keyframe only)."""
    from scipy.spatial.transform import Rotation

    j = np.clip(np.searchsorted(t_kf_s, t_s, side="right") - 1, 0, len(t_kf_s) - 1)
    d = np.minimum(dt_s, t_s - t_kf_s[j])  # the part of each sample after its keyframe
    step = Rotation.from_rotvec((gyro_radps - bg_radps) * d[:, None]).as_matrix()
    out = np.empty((len(t_s), 3, 3))
    for k in range(len(t_s)):
        out[k] = (R_wb[j[k]] if k == 0 or j[k] != j[k - 1] else out[k - 1]) @ step[k]
    return out


def line(label: str, r: dict) -> str:
    return (f"| {label} | {r['end_3d_m']:.3f} ({100 * r['end_3d_m'] / r['walked_m']:.2f} %) | {r['end_h_m']:.3f} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="folder for the walk's dataset.yaml files")
    ap.add_argument("--walk", default="short_walk", choices=["short_walk", "long_walk"])
    a = ap.parse_args()
    csv = xw.SHARED / f"{a.walk}.csv"
    if not csv.is_file():
        print(f"skipped: {csv} not present (../shared/data is not part of a user's clone)")
        return 0
    from fgnav.io.dataset import read_dataset
    from fgnav.pedestrian.stance import detect_stance
    from fgnav.pedestrian.walk import WalkSettings, solve_walk, walk_options

    out = Path(a.out)
    recs = {}
    for name in ("rolling_foot", "standstill_bias", "rolling_standstill"):
        ds = out / f"{a.walk}-{name}"
        ds.mkdir(parents=True, exist_ok=True)
        (ds / "dataset.yaml").write_text(yaml.safe_dump(xw.dataset_yaml(csv, xw.MODELS[name][0]), sort_keys=False))
        recs[name] = read_dataset(ds, with_truth=False)
    rec = recs["rolling_foot"]
    imu = rec.imu
    t, dt = imu.t_s, imu.dt_s
    rows = ["| step | end 3-D m (% of walked) | end horizontal m |", "|---|---|---|"]
    rows.append(line("U0 upstream method, the file's rows as they are", xw.upstream_method(csv)))
    raw = pd.read_csv(csv).to_numpy(float)
    t_uniform = np.arange(len(raw)) / 400.0  # what a reader that trusts the nominal rate would take
    _, acc = xw.fusion_attitude(t_uniform, raw[:, 1:4], raw[:, 4:7])
    rows.append(line("(not fgnav's) every line as one sample 1/400 s after the last, stamps ignored",
                     xw.integrate_detrended(t_uniform, 9.81 * acc, xw.upstream_moving(9.81 * acc))))
    keep = np.concatenate([[True], np.diff(raw[:, 0]) > 0])
    r1 = raw[keep]
    _, acc = xw.fusion_attitude(r1[:, 0], r1[:, 1:4], r1[:, 4:7])
    rows.append(line(f"U1 repeated lines dropped ({int((~keep).sum())})", xw.integrate_detrended(
        r1[:, 0], 9.81 * acc, xw.upstream_moving(9.81 * acc))))
    f_g, w_dps = imu.accel_mps2 / 9.80665, np.degrees(imu.gyro_radps)
    R_nwu, acc = xw.fusion_attitude(t, w_dps, f_g)
    rows.append(line(f"U2 fgnav's samples (repeats dropped, {len(t) - int(keep.sum())} lost samples bridged)",
                     xw.integrate_detrended(t, 9.81 * acc, xw.upstream_moving(9.81 * acc))))
    g_local = float(np.linalg.norm(rec.frame.gravity_w(np.zeros(3))))
    acc3 = np.einsum("kij,kj->ki", R_nwu, imu.accel_mps2) - [0.0, 0.0, g_local]
    rows.append(line(f"U3 + 9.80665 m/s^2 per g, local gravity {g_local:.4f} m/s^2", xw.integrate_detrended(
        t, acc3, xw.upstream_moving(acc3))))
    for name in ("rolling_foot", "rolling_standstill"):
        shoe = walk_options(recs[name]).shoe
        still = detect_stance(t, imu.gyro_radps, imu.accel_mps2, shoe)
        rows.append(line(f"U4 + fgnav's SHOE stances as the mask (trim {shoe.trim_s:g} s)",
                         xw.integrate_detrended(t, acc3, ~still)))
    fg_rows = []
    C = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # ENU -> NWU
    for name, r in recs.items():
        res = solve_walk(r, walk_options(r), WalkSettings(closure=False, marginals=False))
        sol = res.solutions["foot"]
        j = np.clip(np.searchsorted(sol.t_bias, t, side="right") - 1, 0, len(sol.t_bias) - 1)
        bg = sol.bias[j, 3:]
        R5, _ = xw.fusion_attitude(t, w_dps, f_g, bias_dps=np.degrees(bg))
        acc5 = np.einsum("kij,kj->ki", R5, imu.accel_mps2) - [0.0, 0.0, g_local]
        rows.append(line(f"U5 U3 with the gyro bias of fgnav's {name} smoother in Fusion", xw.integrate_detrended(
            t, acc5, xw.upstream_moving(acc5))))
        R6 = C @ smoother_attitude(sol.t_s, sol.R_wb, t, dt, imu.gyro_radps, bg)
        acc6 = np.einsum("kij,kj->ki", R6, imu.accel_mps2) - [0.0, 0.0, g_local]
        rows.append(line(f"U6 U3 with the attitude of fgnav's {name} smoother", xw.integrate_detrended(
            t, acc6, xw.upstream_moving(acc6))))
        d = sol.p_w[-1] - sol.p_w[0]
        walked = float(np.sum(np.linalg.norm(np.diff(sol.p_w[:, :2], axis=0), axis=1)))
        fg_rows.append(line(f"fgnav {name}, `--without closure` (gyro bias at the start "
                            f"{np.round(np.degrees(sol.bias[0, 3:]), 3).tolist()} deg/s)",
                            {"end_3d_m": float(np.linalg.norm(d)), "end_h_m": float(np.hypot(d[0], d[1])), "walked_m": walked}))
    print("\n".join(rows + fg_rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
