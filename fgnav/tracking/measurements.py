"""One target's measurements prepared for the estimators: epochs, camera ground points, lidar readings.

Every estimator (the smoother and the EKF) works on the same :class:`TargetMeasurements`: the epochs
are the union of the target's camera and lidar time stamps (each measurement ties to its own epoch
exactly, no interpolation), camera detections are already ground points in ``w`` with covariances from
the pixel noise, lidar detections keep their raw range / bearing / range rate with the lidar's pose at
the epoch.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .data import Detections, Rig, rot2
from .ground import PlaneBackProjector


@dataclass
class TargetMeasurements:
    """Measurements of one target (arrays indexed by epoch ``k`` unless stated).

    Attributes
    ----------
    t_s : (K,) epochs [s]
    cam_k : (Mc,) epoch index of each camera measurement
    cam_z_w : (Mc, 2) ground-plane position in ``w`` [m]
    cam_R_w : (Mc, 2, 2) its covariance [m^2]
    lid_k : (Ml,) epoch index of each lidar measurement
    lid_z : (Ml, 3) range [m], bearing [rad], range rate [m/s] (NaN where absent)
    lid_sigma : (3,) their sigmas
    lid_l_w, lid_vl_w : (Ml, 2) lidar position and velocity in ``w``; lid_psi : (Ml,) lidar yaw (CCW from east)
    """

    t_s: np.ndarray
    cam_k: np.ndarray
    cam_z_w: np.ndarray
    cam_R_w: np.ndarray
    lid_k: np.ndarray
    lid_z: np.ndarray
    lid_sigma: np.ndarray
    lid_l_w: np.ndarray
    lid_psi: np.ndarray
    lid_vl_w: np.ndarray

    @property
    def K(self) -> int:
        return len(self.t_s)


def prepare(camera_det: Detections | None, lidar_det: Detections | None, rig: Rig, ground: PlaneBackProjector,
            pixel_sigma_px: float, lidar_position_b: np.ndarray, lidar_yaw_b_rad: float,
            lidar_sigma: tuple[float, float, float]) -> TargetMeasurements:
    """Build :class:`TargetMeasurements` from one target's detections and the rig.

    Parameters
    ----------
    camera_det, lidar_det : Detections of one target (either may be None or empty)
    rig : Rig
        Body pose on the ground plane at any time.
    ground : pixel -> body ground point mapping (:class:`PlaneBackProjector` or :class:`GroundHomography`)
    lidar_position_b : (2,) or (3,) lidar position in the body frame [m]
    lidar_yaw_b_rad : yaw of the lidar's x axis in the body frame [rad, CCW]
    lidar_sigma : range [m], bearing [rad], range rate [m/s]
    """
    tc = camera_det.t_s if camera_det is not None else np.empty(0)
    tl = lidar_det.t_s if lidar_det is not None else np.empty(0)
    t = np.unique(np.concatenate([tc, tl]))
    if len(t) < 2:
        raise ValueError("a target needs at least two detection epochs")
    # camera: pixel -> body ground point -> w
    if len(tc):
        uv = np.column_stack([camera_det.values["u_px"], camera_det.values["v_px"]])
        p_b, C_b = ground.with_covariance(uv, pixel_sigma_px)
        ok = np.isfinite(p_b).all(axis=1) & np.isfinite(C_b).all(axis=(1, 2))
        tc, p_b, C_b = tc[ok], p_b[ok], C_b[ok]
        pr, yaw, _, _ = rig.at(tc)
        R = rot2(yaw)
        cam_z = pr + np.einsum("nij,nj->ni", R, p_b)
        cam_R = R @ C_b @ np.swapaxes(R, 1, 2)
        cam_k = np.searchsorted(t, tc)
    else:
        cam_z, cam_R, cam_k = np.empty((0, 2)), np.empty((0, 2, 2)), np.empty(0, int)
    if len(tl):
        z = np.column_stack([lidar_det.values["range_m"], lidar_det.values["bearing_rad"],
                             lidar_det.values.get("range_rate_mps", np.full(len(tl), np.nan))])
        pr, yaw, vr, wr = rig.at(tl)
        R = rot2(yaw)
        lb = np.asarray(lidar_position_b, float)[:2]
        l_w = pr + R @ lb
        # lidar velocity: rig velocity plus the turn rate's lever-arm term omega x (R l_b)
        rl = R @ lb
        vl_w = vr + wr[:, None] * np.column_stack([-rl[:, 1], rl[:, 0]])
        lid_k = np.searchsorted(t, tl)
        psi = yaw + lidar_yaw_b_rad
    else:
        z, l_w, vl_w, lid_k, psi = np.empty((0, 3)), np.empty((0, 2)), np.empty((0, 2)), np.empty(0, int), np.empty(0)
    return TargetMeasurements(t, cam_k, cam_z, cam_R, lid_k, z, np.asarray(lidar_sigma, float), l_w, psi, vl_w)


def initial_state(model, m: TargetMeasurements) -> tuple[np.ndarray, np.ndarray]:
    """Prior of the first epoch, shared by the smoother and the EKF: the first position measurement
    (camera ground point, else the lidar's) with its covariance, velocity zero with 1 m/s sigma
    (CTRV: course unknown, sigma pi; turn rate 0 with 1 rad/s)."""
    if len(m.cam_k):
        p0, P0 = m.cam_z_w[0], m.cam_R_w[0]
    else:
        r, b = m.lid_z[0, 0], m.lid_z[0, 1]
        a = m.lid_psi[0] + b
        p0 = m.lid_l_w[0] + r * np.array([np.cos(a), np.sin(a)])
        s = max(m.lid_sigma[0], r * m.lid_sigma[1])
        P0 = np.eye(2) * s**2
    if model.name == "cv":
        x0 = np.array([p0[0], p0[1], 0.0, 0.0])
        P = np.zeros((4, 4))
        P[:2, :2] = P0
        P[2:, 2:] = np.eye(2)
    else:
        x0 = np.array([p0[0], p0[1], 0.0, 0.0, 0.0])
        P = np.zeros((5, 5))
        P[:2, :2] = P0
        P[2, 2], P[3, 3], P[4, 4] = 1.0, np.pi**2, 1.0
    return x0, P
