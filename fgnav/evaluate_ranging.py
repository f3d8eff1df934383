"""Accuracy figures of range-beacon runs: horizontal errors against a reference, optionally after a
rigid alignment (range-only SLAM estimates the map in the frame of its first pose), and beacon errors.

The alignment is evo's Umeyama (least-squares rotation and translation, no scale, no reflection) in
the horizontal plane; a mirrored map therefore shows as a large error instead of being hidden.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from evo.core.geometry import umeyama_alignment

from .evaluate import interpolate_truth
from .recording import Truth


def reference_w(truth: Truth, frame, t_s: np.ndarray, max_gap_s: float = 1.0):
    """Reference positions in the working frame at ``t_s``: ``(mask, p_w (N,3))``."""
    mask, lat, lon, h, _, _ = interpolate_truth(truth, np.asarray(t_s, float), max_gap_s)
    p = np.full((len(t_s), 3), np.nan)
    if mask.any():
        p[mask] = frame.geodetic_to_w(lat[mask], lon[mask], h[mask])
    return mask, p


def horizontal_errors(traj: pd.DataFrame, truth: Truth, frame, align: bool = False, max_gap_s: float = 1.0) -> dict:
    """Horizontal errors of ``trajectory.csv`` content against ``truth`` [m].

    Returns ``rms_m``, ``max_m``, ``n``, the errors ``err_m`` and, with ``align``, the rotation angle
    [deg] and translation of the alignment (estimate -> reference).
    """
    t = traj["t_s"].to_numpy(float)
    mask, ref = reference_w(truth, frame, t, max_gap_s)
    est = traj[["e_m", "n_m"]].to_numpy(float)[mask]
    ref = ref[mask, :2]
    out = {}
    if align:
        R, tr, _ = umeyama_alignment(est.T, ref.T, with_scale=False)
        est = (R @ est.T).T + tr
        out.update(align_rotation_deg=float(np.degrees(np.arctan2(R[1, 0], R[0, 0]))), align_translation_m=tr.tolist())
        out["_align"] = (R, tr)
    e = np.hypot(*(est - ref).T)
    out.update(rms_m=float(np.sqrt(np.mean(e**2))), max_m=float(np.max(e)), n=int(len(e)), err_m=e)
    return out


def beacon_errors(beacons: pd.DataFrame, truth_xy: dict, align=None) -> dict:
    """Horizontal error of each estimated beacon [m] against ``truth_xy`` (id -> (e, n)), after ``align``."""
    out = {}
    for _, r in beacons.iterrows():
        i = int(r["beacon_id"])
        if i not in truth_xy or not np.isfinite(r["e_m"]):
            continue
        xy = np.array([r["e_m"], r["n_m"]])
        if align is not None:
            R, tr = align
            xy = R @ xy + tr
        out[i] = float(np.hypot(*(xy - np.asarray(truth_xy[i], float))))
    return out


#: snapshot estimators compared in the S6 table (name -> description)
SNAPSHOT_METHODS = {
    "least_squares": "plain least squares, per epoch",
    "raim": "least squares with subset rejection (RAIM-like FDE), per epoch",
    "robust_gnc": "fgnav's robust kernel with GNC (IRLS) on one epoch",
    "bayes": "Bayesian sum over outlier hypotheses (reference), per epoch",
}


def snapshot_table(rec, kernel: str = "gm", threshold: float = 3.0, side: str = "any", exactly_one: bool = False,
                   outlier_span_m: float = 3000.0) -> pd.DataFrame:
    """Per-epoch fixes of every snapshot estimator for a range recording with positioned beacons.

    Returns one row per epoch and method: ``t_s, method, e_m, n_m, u_m, used`` (working frame).
    """
    from . import multilateration as ml

    st = rec.streams["ranges"]
    cfg = st.config
    dims, clock = int(cfg.dimensions), cfg.measurement == "toa"
    if cfg.measurement == "tdoa":
        raise ValueError("snapshot comparison supports range and toa measurements")
    B = np.array([b.position_w(rec.frame) for b in st.beacons])
    rows = []
    t_ep, inv = np.unique(st.t_s, return_inverse=True)
    for m, t in enumerate(t_ep):
        k = np.flatnonzero(inv == m)
        pts, z, s = B[st.beacon[k]], st.range_m[k], st.sigma_m[k]
        fixes = {
            "least_squares": ml.least_squares_fix(pts, z, s, dims, clock, side=side),
            "raim": ml.raim_fix(pts, z, s, dims, clock, side=side),
            "robust_gnc": ml.robust_fix(pts, z, s, dims, clock, kernel=kernel, threshold=threshold, gnc=True, side=side),
            "bayes": ml.bayes_fix(pts, z, s, dims, clock, exactly_one=exactly_one, outlier_span_m=outlier_span_m, side=side),
        }
        for name, f in fixes.items():
            x = np.full(3, np.nan)
            if f.ok:
                x[:dims] = f.x
            rows.append({"t_s": float(t), "method": name, "e_m": x[0], "n_m": x[1], "u_m": x[2], "ok": bool(f.ok)})
    return pd.DataFrame(rows)


def comparison_table(rec, snapshots: pd.DataFrame, solutions: dict) -> pd.DataFrame:
    """Horizontal RMS / max / 95th percentile of each snapshot method and of fgnav solutions.

    ``solutions`` maps a label to a ``trajectory.csv`` table; only the range epochs are scored.
    """
    out = []
    for name, g in snapshots.groupby("method", sort=False):
        t = g["t_s"].to_numpy()
        mask, ref = reference_w(rec.truth, rec.frame, t)
        ok = mask & g["ok"].to_numpy()
        e = np.hypot(g["e_m"].to_numpy()[ok] - ref[ok, 0], g["n_m"].to_numpy()[ok] - ref[ok, 1])
        out.append({"method": name, "description": SNAPSHOT_METHODS.get(name, name), "epochs": int(ok.sum()),
                    "failed": int((~g["ok"]).sum()), "horiz_rms_m": float(np.sqrt(np.mean(e**2))),
                    "horiz_p95_m": float(np.percentile(e, 95)), "horiz_max_m": float(e.max())})
    t_ep = np.unique(rec.streams["ranges"].t_s)
    for label, traj in solutions.items():
        tt = traj["t_s"].to_numpy()
        sel = np.isin(tt, t_ep)
        mask, ref = reference_w(rec.truth, rec.frame, tt[sel])
        est = traj[["e_m", "n_m"]].to_numpy()[sel][mask]
        e = np.hypot(*(est - ref[mask, :2]).T)
        out.append({"method": label, "description": label, "epochs": int(mask.sum()), "failed": 0,
                    "horiz_rms_m": float(np.sqrt(np.mean(e**2))), "horiz_p95_m": float(np.percentile(e, 95)),
                    "horiz_max_m": float(e.max())})
    return pd.DataFrame(out)


def consistency_over_seeds(preset: str, seeds, options=None, t_from_s: float = 0.0, workdir=None, **overrides) -> dict:
    """NEES of position (and velocity, attitude) over independent simulated runs of ``preset``.

    Each seed is simulated into ``workdir`` (a temporary folder by default), smoothed with ``options``
    and compared with its truth; the NEES at the keyframes after ``t_from_s`` (common to every seed)
    goes into :func:`fgnav.evaluate.anees_consistency`.  Returns the test per state group plus the
    per-seed horizontal RMS.
    """
    import tempfile
    from pathlib import Path

    from .evaluate import anees_consistency, error_table
    from .io.dataset import read_dataset
    from .options import RunOptions
    from .pipeline import run
    from .sim import simulate

    tmp = tempfile.TemporaryDirectory() if workdir is None else None
    base = Path(workdir if workdir is not None else tmp.name)
    nees = {"position": [], "velocity": [], "attitude": []}
    rms, t_common = [], None
    try:
        for seed in seeds:
            folder = simulate(preset, base / f"seed{seed}", seed=int(seed), **overrides)
            rec = read_dataset(folder)
            opt = (options or RunOptions()).model_copy(deep=True)
            opt.progress = False
            sol, _ = run(rec, None, opt)
            e = error_table(sol.navigation_table(), rec.truth)
            e = e[e["t_s"] >= t_from_s].reset_index(drop=True)
            t_common = e["t_s"].to_numpy() if t_common is None else t_common
            if len(e) != len(t_common) or not np.allclose(e["t_s"].to_numpy(), t_common):
                raise ValueError(f"seed {seed}: keyframes differ from the first seed's")
            for g in nees:
                if f"nees_{g}" in e:
                    nees[g].append(e[f"nees_{g}"].to_numpy())
            rms.append(float(np.sqrt(np.mean(e["err_e_m"] ** 2 + e["err_n_m"] ** 2))))
    finally:
        if tmp is not None:
            tmp.cleanup()
    out = {g: anees_consistency(np.array(v), 3) for g, v in nees.items() if v}
    out["horiz_rms_m"] = rms
    return out
