"""How many of the simulated wrong matches the camera block prunes at the solution (docs/camera-lidar.md).

Re-runs the block's track check (``CameraBlock._check_tracks``: triangulation, pruning above
``camera.outlier_sigma``) at the poses of a finished run and compares its inlier mask with the
simulator's ``truth_features.csv`` outlier flags.

    PYTHONPATH=. .venv/bin/python tools/vio_outliers.py DATASET OUT
"""
from __future__ import annotations

import argparse
from pathlib import Path

import gtsam
import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import X

from fgnav.graph.problem import Problem
from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions
from fgnav.transform import euler_to_R_nb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("out")
    a = ap.parse_args()
    rec = read_dataset(a.dataset, with_truth=False)
    p = Problem(rec, RunOptions())
    cb = p.block("camera")
    tr = pd.read_csv(Path(a.out) / "trajectory.csv")
    R = p.frame.R_wn(tr.lat_deg.values, tr.lon_deg.values) @ euler_to_R_nb(tr.roll_deg.values, tr.pitch_deg.values, tr.heading_deg.values)
    v = gtsam.Values()
    for i in range(p.K):
        v.insert(X(i), gtsam.Pose3(gtsam.Rot3(R[i]), tr[["e_m", "n_m", "u_m"]].values[i]))
    use, status, _ = cb._check_tracks(v, np.ones(len(cb.t_obs), bool))
    tf = pd.read_csv(Path(a.dataset) / "truth_features.csv").assign(t_s=lambda d: d.t_s.round(6))
    m = pd.DataFrame({"t_s": np.round(cb.t_obs, 6), "track_id": cb.track}).merge(tf, on=["t_s", "track_id"], how="left")
    wrong = m.outlier.to_numpy().astype(bool)
    used = (status == 1)[np.searchsorted(cb.track_ids, cb.track)]
    print(f"{len(wrong)} observations in the keyframes, {wrong.sum()} wrong matches ({100 * wrong.mean():.1f} %)")
    print(f"in the tracks used: {(wrong & used).sum()} wrong matches, {(wrong & used & ~use).sum()} pruned; "
          f"{(~wrong & used).sum()} right ones, {(~wrong & used & ~use).sum()} pruned")
    print(f"wrong matches in tracks not used (too few views, no parallax): {(wrong & ~used).sum()}")


if __name__ == "__main__":
    main()
