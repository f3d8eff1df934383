"""Lidar odometry: consecutive scans registered scan-to-scan or scan-to-local-map, each result a
relative-pose measurement with the information matrix of its registration (see
:mod:`fgnav.lidar.registration`).

Points are first moved into the body (robot) frame with the lidar-to-body extrinsic ``T_bl``, so the
relative poses are those of the body.  In ``"map"`` mode scan ``k`` is registered against the union of
the previous ``map_scans`` scans, placed with the poses estimated so far and expressed in the frame of
scan ``k-1`` (voxel-thinned); in ``"scan"`` mode against scan ``k-1`` alone.  The initial guess is the
odometry increment (wheel odometry, or the IMU).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..extras import require_extra
from .registration import Registration, RegistrationOptions, Target2D, _compose2, register_2d


def between2(a, b) -> np.ndarray:
    """``a^-1 b`` of planar poses ``(x, y, theta)`` (single poses or ``(N, 3)`` arrays)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    dth = np.arctan2(np.sin(b[..., 2] - a[..., 2]), np.cos(b[..., 2] - a[..., 2]))
    return np.stack([c * dx + s * dy, -s * dx + c * dy, dth], axis=-1)


def transform2(T, pts) -> np.ndarray:
    """Points ``(N, 2)`` moved by the planar pose ``T = (x, y, theta)``."""
    c, s = np.cos(T[2]), np.sin(T[2])
    return pts @ np.array([[c, s], [-s, c]]) + T[:2]


def voxel_thin(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point (the mean) per square voxel of side ``voxel_m``."""
    if voxel_m <= 0 or len(points) == 0:
        return points
    key = np.floor(points / voxel_m).astype(np.int64)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    out = np.zeros((len(cnt), points.shape[1]))
    np.add.at(out, inv.ravel(), points)
    return out / cnt[:, None]


@dataclass(frozen=True)
class LidarOdometryOptions:
    """Lidar odometry front end.

    Attributes
    ----------
    mode : {"map", "scan"}
        Register against a local map of the last ``map_scans`` scans, or against the previous scan.
    map_scans : int
    voxel_m : float
        Voxel size of the local map [m].
    max_range_m : float
        Returns farther than this are dropped (sparse, long-range returns make poor normals) [m].
    registration : RegistrationOptions
    """

    mode: str = "map"
    map_scans: int = 10
    voxel_m: float = 0.05
    max_range_m: float = 30.0
    registration: RegistrationOptions = field(default_factory=RegistrationOptions)


@dataclass
class RelativePose:
    """One lidar relative-pose measurement: pose of scan ``j`` in the frame of scan ``i`` (body frames)."""

    i: int
    j: int
    xyt: np.ndarray
    information: np.ndarray
    registration: Registration


class LidarOdometry2D:
    """Scan-to-scan / scan-to-map lidar odometry for a 2-D laser.

    Parameters
    ----------
    options : LidarOdometryOptions
    T_bl : (3,) float
        Lidar pose in the body frame ``(x_m, y_m, theta_rad)`` (the extrinsic).
    """

    def __init__(self, options: LidarOdometryOptions = LidarOdometryOptions(), T_bl=(0.0, 0.0, 0.0)):
        self.opt = options
        self.T_bl = np.asarray(T_bl, float)
        self.seconds = 0.0

    def body_points(self, pts_l: np.ndarray) -> np.ndarray:
        """Lidar points moved into the body frame (beyond ``max_range_m`` dropped)."""
        keep = np.hypot(pts_l[:, 0], pts_l[:, 1]) <= self.opt.max_range_m
        return transform2(self.T_bl, pts_l[keep])

    def run(self, scans, odom_rel) -> list[RelativePose]:
        """Register every scan against its predecessor (or local map).

        Parameters
        ----------
        scans : sequence of (M_k, 2) float
            Points of each scan in the lidar frame [m].
        odom_rel : (N-1, 3) float
            Odometry increments of the body, pose ``k`` in the frame of pose ``k-1`` (initial guesses).

        Returns
        -------
        list of RelativePose
            One per pair ``(k-1, k)`` whose registration converged with enough correspondences.
        """
        t0 = time.perf_counter()
        o = self.opt
        body = [self.body_points(np.asarray(s, float)) for s in scans]
        pose = [np.zeros(3)]  # chained estimate (odometry where registration fails)
        out = []
        for k in range(1, len(body)):
            guess = np.asarray(odom_rel[k - 1], float)
            if o.mode == "map":
                lo = max(0, k - o.map_scans)
                ref = pose[k - 1]
                pts = np.vstack([transform2(between2(ref, pose[j]), body[j]) for j in range(lo, k)])
                pts = voxel_thin(pts, o.voxel_m)
            elif o.mode == "scan":
                pts = body[k - 1]
            else:
                raise ValueError(f"unknown lidar odometry mode {o.mode!r}; use 'map' or 'scan'")
            reg = None
            if len(pts) >= o.registration.min_inliers and len(body[k]) >= o.registration.min_inliers:
                reg = register_2d(body[k], Target2D(pts, o.registration), guess, o.registration)
            if reg is not None and reg.ok:
                out.append(RelativePose(k - 1, k, reg.T.copy(), reg.information, reg))
                step = reg.T
            else:
                step = guess
            pose.append(_compose2(pose[k - 1], step))
        self.seconds = time.perf_counter() - t0
        return out


# ------------------------------------------------------------------------------------------- 3-D
def voxel_down(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """open3d voxel down-sampling of ``(N, 3)`` points (one point per voxel)."""
    o3d = require_extra("open3d")  # fgnav[lidar]

    if voxel_m <= 0 or len(points) == 0:
        return points
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, float)))
    return np.asarray(pc.voxel_down_sample(voxel_m).points)


def deskew(points: np.ndarray, t_rel_s: np.ndarray, omega_l: np.ndarray, v_l: np.ndarray) -> np.ndarray:
    """Motion-distortion correction of a rotating lidar's sweep.

    Each point was measured at ``t_rel_s`` (<= 0) before the scan time in the lidar frame of that
    moment; with the lidar's angular rate ``omega_l`` [rad/s] (from the gyro: ``R_bl^T omega_b``) and
    velocity ``v_l`` [m/s] (lidar frame) constant over the sweep, the lidar pose at ``tau`` relative to
    the scan time is ``(Exp(omega tau), v tau)`` (to first order in the translation), and the point in
    the scan-time frame is ``Exp(omega tau) p + v tau``.
    """
    from ..transform import exp_so3

    tau = np.asarray(t_rel_s, float)
    R = exp_so3(np.outer(tau, omega_l))
    return np.einsum("nij,nj->ni", R, points) + tau[:, None] * np.asarray(v_l, float)


@dataclass(frozen=True)
class LidarOdometry3DOptions:
    """3-D lidar odometry front end (see :class:`LidarOdometry3D`)."""

    mode: str = "map"
    map_scans: int = 5
    voxel_m: float = 0.3
    map_voxel_m: float = 0.3
    method: str = "point_to_plane"
    registration: RegistrationOptions = field(default_factory=lambda: RegistrationOptions(max_correspondence_m=1.0, huber_m=0.1, max_iterations=30))


class LidarOdometry3D:
    """Consecutive 3-D scans registered with open3d (scan-to-scan or scan-to-local-map).

    Results are relative poses of the *lidar* frames, ``T_{k-1,k}`` (4x4), with their 6x6 information
    (GTSAM ``Pose3`` tangent order: rotation, translation).  The initial guess of each registration is
    ``guess(k)`` when given (e.g. from the IMU), else the previous result (constant velocity).
    """

    def __init__(self, options: LidarOdometry3DOptions = LidarOdometry3DOptions()):
        self.opt = options
        self.seconds = 0.0

    def run(self, scans, guess=None) -> list:
        from .registration import Target3D, register_3d

        t0 = time.perf_counter()
        o = self.opt
        clouds = [voxel_down(np.asarray(s, float), o.voxel_m) for s in scans]
        poses = [np.eye(4)]
        out = []
        prev = np.eye(4)
        for k in range(1, len(clouds)):
            T0 = guess(k) if guess is not None else prev
            if o.mode == "map":
                ref_inv = np.linalg.inv(poses[k - 1])
                pts = []
                for j in range(max(0, k - o.map_scans), k):
                    Tj = ref_inv @ poses[j]
                    pts.append(clouds[j] @ Tj[:3, :3].T + Tj[:3, 3])
                tgt_pts = voxel_down(np.vstack(pts), o.map_voxel_m)
            elif o.mode == "scan":
                tgt_pts = clouds[k - 1]
            else:
                raise ValueError(f"unknown lidar odometry mode {o.mode!r}; use 'map' or 'scan'")
            reg = None
            if len(tgt_pts) >= o.registration.min_inliers and len(clouds[k]) >= o.registration.min_inliers:
                reg = register_3d(clouds[k], Target3D(tgt_pts, o.registration), T0, o.registration, method=o.method)
            if reg is not None and reg.ok:
                out.append(RelativePose(k - 1, k, reg.T.copy(), reg.information, reg))
                step = reg.T
            else:
                step = T0
            prev = step
            poses.append(poses[k - 1] @ step)
        self.seconds = time.perf_counter() - t0
        return out
