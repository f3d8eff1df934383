"""Relative error per distance travelled (RPE over 100 m and 1 km), as the odometry community reports it.

This is evo's RPE (``evo.core.metrics.RPE``, delta unit metres, all pairs), not a new implementation:
for every keyframe ``i`` the pair ``(i, j)`` whose reference path length from ``i`` is closest to
``delta`` (within 10 %) is taken, and the error is the relative pose of the estimate against that of the
reference, ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``; its translation part [m] and rotation angle [deg] are
summarised. It is what ``evo_rpe tum truth.tum trajectory.tum --delta 100 --delta_unit m --all_pairs``
prints on the files of ``fgnav export-truth --at`` (docs/outputs.md).

``trans_pct`` is the mean translation error as a percentage of ``delta`` (KITTI's "translational error
[%]"), ``rot_deg_per_100m`` the mean rotation error per 100 m (KITTI reports deg/m).

The poses are built from the same interpolated reference as :func:`fgnav.evaluate.error_table`, in a
working frame at the first reference sample (RPE is independent of that choice: a relative pose does
not change when both trajectories move together).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .earth import LocalFrame
from .recording import Truth
from .transform import euler_to_R_nb

#: path lengths of the relative errors [m]
DELTAS_M = (100.0, 1000.0)
#: the choice for a shorter path (a room, a corridor): the two longest of these within half the path
SHORT_DELTAS_M = (1.0, 10.0, 100.0, 1000.0)


def deltas_for_path(length_m: float) -> tuple[float, ...]:
    """:data:`DELTAS_M`, or for a path shorter than 2 km the two longest of :data:`SHORT_DELTAS_M` within
    half of it (an indoor flight of 40 m: 1 m and 10 m; RPE over 100 m would have no pair)."""
    if length_m >= 2.0 * DELTAS_M[-1]:
        return DELTAS_M
    fit = [d for d in SHORT_DELTAS_M if d <= 0.5 * length_m]
    return tuple(fit[-2:]) if fit else (SHORT_DELTAS_M[0],)


def _poses(t_s, p_w, R_wb):
    from evo.core.trajectory import PoseTrajectory3D
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R_wb).as_quat()
    return PoseTrajectory3D(positions_xyz=p_w, orientations_quat_wxyz=q[:, [3, 0, 1, 2]], timestamps=t_s)


def relative_errors(t_s, p_ref_w, R_ref_wb, p_est_w, R_est_wb, deltas_m=DELTAS_M) -> dict:
    """evo's RPE per distance of an estimate against a reference at the same times (same frame).

    Returns ``{"100m": {...}, "1000m": {...}}``; each entry has ``pairs``, ``trans_rmse_m``,
    ``trans_mean_m``, ``trans_max_m``, ``trans_pct``, ``rot_rmse_deg``, ``rot_mean_deg``,
    ``rot_deg_per_100m``, or is ``None`` when the reference path is shorter than ``delta``.
    """
    from evo.core import metrics
    from evo.core.filters import FilterException
    from evo.core.units import Unit

    ref, est = _poses(t_s, p_ref_w, R_ref_wb), _poses(t_s, p_est_w, R_est_wb)
    out: dict = {}
    for d in deltas_m:
        res = {}
        for rel, key in ((metrics.PoseRelation.translation_part, "trans"), (metrics.PoseRelation.rotation_angle_deg, "rot")):
            rpe = metrics.RPE(rel, delta=float(d), delta_unit=Unit.meters, all_pairs=True)
            try:
                rpe.process_data((ref, est))
            except (FilterException, metrics.MetricsException):  # no pair of keyframes that far apart
                res = None
                break
            st = rpe.get_all_statistics()
            res["pairs"] = int(len(rpe.error))
            unit = "m" if key == "trans" else "deg"
            res[f"{key}_rmse_{unit}"] = float(st["rmse"])
            res[f"{key}_mean_{unit}"] = float(st["mean"])
            res[f"{key}_max_{unit}"] = float(st["max"])
        if res is not None:
            res["trans_pct"] = 100.0 * res["trans_mean_m"] / d
            res["rot_deg_per_100m"] = res["rot_mean_deg"] * 100.0 / d
        out[f"{d:g}m"] = res
    return out


def rpe_per_distance(traj: pd.DataFrame, truth: Truth, interpolate_truth, max_gap_s: float = 1.0,
                     deltas_m=DELTAS_M) -> dict | None:
    """RPE of a ``trajectory.csv`` table against a reference (``None`` when the reference has no attitude).

    ``deltas_m`` None: :func:`deltas_for_path` of the reference's path length.

    ``interpolate_truth`` is :func:`fgnav.evaluate.interpolate_truth` (passed in: evaluate calls this)."""
    if truth.rph_deg is None:
        return None
    t = traj["t_s"].to_numpy(float)
    mask, lat, lon, h, _, R_nb = interpolate_truth(truth, t, max_gap_s)
    if mask.sum() < 2:
        return None
    tr = traj[mask]
    frame = LocalFrame(float(truth.lat_deg[0]), float(truth.lon_deg[0]), float(truth.h_m[0]))
    p_ref = frame.geodetic_to_w(lat[mask], lon[mask], h[mask])
    R_ref = frame.R_wn(lat[mask], lon[mask]) @ R_nb[mask]
    la, lo = tr["lat_deg"].to_numpy(float), tr["lon_deg"].to_numpy(float)
    p_est = frame.geodetic_to_w(la, lo, tr["h_m"].to_numpy(float))
    R_est = frame.R_wn(la, lo) @ euler_to_R_nb(*(tr[c].to_numpy(float) for c in ("roll_deg", "pitch_deg", "heading_deg")))
    if deltas_m is None:
        deltas_m = deltas_for_path(float(np.sum(np.linalg.norm(np.diff(p_ref, axis=0), axis=1))))
    return relative_errors(t[mask], p_ref, R_ref, p_est, R_est, deltas_m)


def format_rpe(rpe: dict | None) -> str:
    """One line per distance, e.g. ``RPE over 100 m: 0.153 m RMS (0.14 %), 0.021 deg per 100 m, 512 pairs``."""
    if not rpe:
        return "RPE per distance: - (the reference has no attitude)"
    lines = []
    for key, r in rpe.items():
        d = key[:-1]
        if r is None:
            lines.append(f"RPE over {d} m: - (the reference path is shorter)")
        else:
            lines.append(f"RPE over {d} m: translation {r['trans_rmse_m']:.3f} m RMS, mean {r['trans_pct']:.3f} % of the "
                         f"distance; rotation {r['rot_rmse_deg']:.4f} deg RMS ({r['rot_deg_per_100m']:.4f} deg per 100 m); "
                         f"{r['pairs']} pairs")
    return "\n".join(lines)
