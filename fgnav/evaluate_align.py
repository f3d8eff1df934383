"""The reference moved into the estimate's frame before the errors: what an odometry's accuracy is quoted after.

Visual-inertial odometry without GNSS knows neither its absolute position nor its heading (the gauge,
:mod:`fgnav.graph.gauge`), so its errors are those left after the best rigid motion of the reference onto
the estimate (the absolute trajectory error, ATE; Zhang and Scaramuzza 2018, "A tutorial on quantitative
trajectory evaluation for visual(-inertial) odometry"):

- ``se3``: rotation and translation (Umeyama without scale, evo's :func:`evo.core.geometry.umeyama_alignment`);
- ``4dof``: translation and yaw only, what VIO actually leaves free (roll and pitch are observable from
  gravity): the closed-form yaw of the horizontal cross-covariance (Umeyama restricted to rotations about up);
- ``start``: the gauge itself, the reference's first pose (position and heading) put on the estimate's
  first pose; the only one under which the solution's marginal covariances (relative to the start) and the
  errors mean the same thing, so NEES is computed with it.

The aligned reference is a :class:`~fgnav.recording.Truth` again (positions, velocities and attitudes
rotated), so every figure of :func:`fgnav.evaluate.evaluate` (errors, NEES, RPE) follows it.  Positions are
taken in a local ENU frame at the reference's first sample (rotating a room-sized or a few-km trajectory
there and back is exact to the frame's curvature, 1e-7 per km).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd

from .earth import LocalFrame
from .recording import Truth
from .transform import R_nb_to_euler, euler_to_R_nb

ALIGNMENTS = ("none", "start", "se3", "4dof")
ATTITUDE = ("roll_deg", "pitch_deg", "heading_deg")


def _rz(yaw_rad: float) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _yaw_w(R_wb: np.ndarray) -> np.ndarray:
    """Angle of the body x axis about the working frame's up, counter-clockwise from east [rad]."""
    return np.arctan2(R_wb[..., 1, 0], R_wb[..., 0, 0])


def rigid_alignment(p_ref: np.ndarray, p_est: np.ndarray, mode: str, R_ref0=None, R_est0=None) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` with ``p_est ~ R p_ref + t`` for ``mode`` (module docstring); ``R_*0`` the first attitudes (``start``)."""
    if mode == "se3":
        from evo.core.geometry import GeometryException, umeyama_alignment

        try:
            R, t, _ = umeyama_alignment(p_ref.T, p_est.T, with_scale=False)
        except GeometryException as exc:  # points on a line: the rotation about it is free
            raise ValueError(f"se3 alignment not determined: {exc}") from None
        return R, t
    if mode == "4dof":
        mr, me = p_ref.mean(axis=0), p_est.mean(axis=0)
        H = (p_ref - mr)[:, :2].T @ (p_est - me)[:, :2]  # sum x y^T, horizontal
        R = _rz(np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1]))
        return R, me - R @ mr
    if mode == "start":
        R = _rz(float(_yaw_w(R_est0) - _yaw_w(R_ref0)))
        return R, p_est[0] - R @ p_ref[0]
    return np.eye(3), np.zeros(3)


def align_truth(traj: pd.DataFrame, truth: Truth, mode: str, interpolate_truth, max_gap_s: float = 1.0) -> tuple[Truth, dict]:
    """The reference moved onto the estimate (``mode`` in :data:`ALIGNMENTS`) and the ATE after it.

    ``interpolate_truth`` is :func:`fgnav.evaluate.interpolate_truth` (passed in: evaluate calls this).
    Returns ``(truth, ate)``; ``ate``: ``align``, ``rotation_deg`` (of the alignment), ``trans_rmse_m``
    (3-D position), ``rot_rmse_deg`` (attitude angle, when the reference has attitude), ``epochs``.
    """
    t = traj["t_s"].to_numpy(float)
    mask, lat, lon, h, _, R_nb = interpolate_truth(truth, t, max_gap_s)
    if mask.sum() < 3:
        raise ValueError("fewer than three epochs of the trajectory have a reference: nothing to align")
    frame = LocalFrame(float(truth.lat_deg[0]), float(truth.lon_deg[0]), float(truth.h_m[0]))
    tr = traj[mask]
    p_ref = frame.geodetic_to_w(lat[mask], lon[mask], h[mask])
    la, lo = tr["lat_deg"].to_numpy(float), tr["lon_deg"].to_numpy(float)
    p_est = frame.geodetic_to_w(la, lo, tr["h_m"].to_numpy(float))
    att = all(c in tr for c in ATTITUDE)  # a walk's trajectory has positions only
    R_est = frame.R_wn(la, lo) @ euler_to_R_nb(*(tr[c].to_numpy(float) for c in ATTITUDE)) if att else None
    R_ref = frame.R_wn(lat[mask], lon[mask]) @ R_nb[mask] if R_nb is not None and att else None
    if mode == "start" and R_ref is None:
        raise ValueError("--align start needs the attitude (roll_deg, pitch_deg, heading_deg) of both trajectories")
    R, tv = rigid_alignment(p_ref, p_est, mode, None if R_ref is None else R_ref[0], None if R_est is None else R_est[0])
    # the whole reference, moved
    p_all = frame.geodetic_to_w(truth.lat_deg, truth.lon_deg, truth.h_m) @ R.T + tv
    lat2, lon2, h2 = frame.w_to_geodetic(p_all)
    vel = None if truth.vel_enu_mps is None else truth.vel_enu_mps @ R.T
    rph = None
    if truth.rph_deg is not None:
        R_wb = frame.R_wn(truth.lat_deg, truth.lon_deg) @ euler_to_R_nb(*truth.rph_deg.T)
        R_nb2 = np.swapaxes(frame.R_wn(lat2, lon2), -1, -2) @ (R @ R_wb)
        rph = np.column_stack(R_nb_to_euler(R_nb2))
        rph[:, 2] = np.mod(rph[:, 2], 360.0)
    moved = replace(truth, lat_deg=np.asarray(lat2, float), lon_deg=np.asarray(lon2, float), h_m=np.asarray(h2, float),
                    vel_enu_mps=vel, rph_deg=rph)
    d = p_est - (p_ref @ R.T + tv)
    ate = {"align": mode, "epochs": int(mask.sum()), "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))),
           "trans_rmse_m": float(np.sqrt(np.mean(np.sum(d**2, axis=1)))), "rot_rmse_deg": None}
    if R_ref is not None:
        E = np.swapaxes(R @ R_ref, -1, -2) @ R_est
        ang = np.arccos(np.clip((np.trace(E, axis1=1, axis2=2) - 1) / 2, -1, 1))
        ate["rot_rmse_deg"] = float(np.degrees(np.sqrt(np.mean(ang**2))))
    return moved, ate


def ate_all(traj: pd.DataFrame, truth: Truth, interpolate_truth, max_gap_s: float = 1.0) -> dict:
    """ATE under every alignment (``start``, ``se3``, ``4dof``; ``start`` needs the attitude of both)."""
    out = {}
    for mode in ALIGNMENTS[1:]:
        if mode == "start" and (truth.rph_deg is None or not all(c in traj for c in ATTITUDE)):
            continue
        try:
            out[mode] = align_truth(traj, truth, mode, interpolate_truth, max_gap_s)[1]
        except ValueError:  # a straight path leaves the SE(3) alignment undetermined: no figure for it
            continue
    return out


def format_ate(ate: dict | None) -> str:
    """One line per alignment, e.g. ``ATE after se3 alignment: 0.031 m, 0.21 deg (800 epochs)``."""
    if not ate:
        return "ATE: -"
    lines = []
    for mode, a in ate.items():
        rot = "-" if a["rot_rmse_deg"] is None else f"{a['rot_rmse_deg']:.3f} deg"
        lines.append(f"ATE after {mode} alignment: {a['trans_rmse_m']:.4f} m, {rot} RMS ({a['epochs']} epochs; "
                     f"reference turned {a['rotation_deg']:.2f} deg)")
    return "\n".join(lines)
