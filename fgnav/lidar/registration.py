"""Scan registration with information matrices from the registration cost, and degeneracy detection.

Both registrations minimise point-to-plane (in 2-D: point-to-line) distances
``r_i = n_i . (T q_i - p_i)`` between source points ``q_i`` and their nearest target points ``p_i``
with target normals ``n_i``.  The relative pose is parametrised as GTSAM does, ``T = T0 Exp(xi)``
(``Pose2``: ``xi = (x, y, theta)``; ``Pose3``: ``xi = (omega, v)``), so the information matrix is

    H = sum_i w_i J_i^T J_i / sigma^2,     J_i = d r_i / d xi,

the Fisher information of the (robustly weighted) least-squares cost at the solution -- the inverse of
the Gauss-Newton covariance -- with ``sigma^2`` the weighted residual variance of the fit (never below
``sigma_floor_m^2``, the sensor's own range noise).  It is what a ``BetweenFactorPose2/3`` of the
result gets, so a scan that sees only two parallel walls (a corridor) contributes nothing along them:

- degeneracy: the eigenvalues of ``H`` (rotation scaled by the scan's radius of gyration, so that the
  units are comparable) below ``degeneracy_ratio`` times the largest mark directions the scan does not
  constrain; the solver does not move along them (the update is projected onto the well-constrained
  subspace, "solution remapping" of Zhang et al. 2016) and the factor's information there is floored to
  ``1 / sigma_free^2`` (practically nothing), so odometry or the IMU decides those directions.

The 2-D registration is a small Gauss-Newton on ``(x, y, theta)`` with :class:`scipy.spatial.cKDTree`
neighbours (open3d's ICP estimates six degrees of freedom, which a planar scan does not determine).  The
3-D one is open3d's ICP (point-to-plane, or generalised ICP) for the estimate; its information matrix is
computed here from open3d's correspondences.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..extras import require_extra
from ..transform import skew


@dataclass(frozen=True)
class RegistrationOptions:
    """Settings of one registration.

    Attributes
    ----------
    max_correspondence_m : float
        Nearest neighbours farther than this are no correspondence [m].
    max_iterations : int
    huber_m : float
        Huber threshold on the point-to-plane residual [m] (IRLS weights).
    sigma_floor_m : float
        Smallest residual sigma used in the information matrix (the sensor's range noise) [m].
    degeneracy_ratio : float
        Eigenvalue of the scaled information, relative to the largest, below which a direction counts
        as unconstrained (0.01: a sigma ten times the best direction's).  Noisy normals alone give a
        plain corridor's axis a few tenths of a percent (a normal tilted by ``t`` rad adds ``t^2``).
    sigma_free : float
        Sigma given to unconstrained directions in the information matrix (m or rad).
    normal_neighbours : int
        Points used for each normal (PCA of the neighbourhood).
    min_planarity : float
        A neighbourhood whose smallest/largest eigenvalue ratio exceeds this has no reliable normal.
    min_inliers : int
        Fewer correspondences than this: the registration failed.
    """

    max_correspondence_m: float = 0.5
    max_iterations: int = 30
    huber_m: float = 0.1
    sigma_floor_m: float = 0.01
    degeneracy_ratio: float = 0.01
    sigma_free: float = 100.0
    normal_neighbours: int = 5
    min_planarity: float = 0.1
    min_inliers: int = 20


@dataclass
class Registration:
    """Result of registering a source scan onto a target.

    Attributes
    ----------
    T : (3,) for 2-D ``(x_m, y_m, theta_rad)``, or (4, 4) for 3-D
        Pose of the source scan in the target's frame (``p_target = T p_source``).
    information : (3, 3) or (6, 6)
        Information matrix of ``T`` in GTSAM's tangent convention (``Pose2``: x, y, theta; ``Pose3``:
        rotation then translation, both in the source frame), degenerate directions floored.
    sigma_m : float
        Residual sigma used [m].
    inliers : int
        Correspondences in the final iteration.
    rmse_m : float
        RMS point-to-plane residual of the inliers [m].
    degenerate : (k, d) float
        Unit vectors (in the scaled tangent space) of the unconstrained directions (k may be 0).
    eigenvalues : (d,) float
        Eigenvalues of the scaled information, ascending.
    converged : bool
    iterations : int
    """

    T: np.ndarray
    information: np.ndarray
    sigma_m: float
    inliers: int
    rmse_m: float
    degenerate: np.ndarray
    eigenvalues: np.ndarray
    converged: bool
    iterations: int

    @property
    def is_degenerate(self) -> bool:
        return len(self.degenerate) > 0

    @property
    def ok(self) -> bool:
        return self.converged and self.inliers > 0


# ------------------------------------------------------------------------------------------- 2-D
def normals_2d(points: np.ndarray, k: int = 8, tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals ``(N, 2)`` of 2-D points from the PCA of their ``k`` nearest neighbours, and the
    planarity (smallest / largest eigenvalue of the neighbourhood covariance, 0 for a straight line)."""
    tree = cKDTree(points) if tree is None else tree
    k = min(k, len(points))
    _, nb = tree.query(points, k=k)
    q = points[nb] - points[nb].mean(axis=1, keepdims=True)
    C = np.einsum("nki,nkj->nij", q, q) / k
    w, V = np.linalg.eigh(C)
    planarity = w[:, 0] / np.maximum(w[:, 1], 1e-300)
    return V[:, :, 0], planarity


def _rot2(th):
    c, s = np.cos(th), np.sin(th)
    return np.array([[c, -s], [s, c]])


def _pose2_exp(xi):
    """``Exp`` of Pose2 tangent ``(vx, vy, w)`` as ``(x, y, theta)`` (GTSAM's Pose2 expmap)."""
    vx, vy, w = xi
    if abs(w) < 1e-9:
        return np.array([vx, vy, w])
    s, c = np.sin(w), np.cos(w)
    V = np.array([[s, -(1 - c)], [1 - c, s]]) / w
    t = V @ np.array([vx, vy])
    return np.array([t[0], t[1], w])


def _compose2(a, b):
    R = _rot2(a[2])
    t = a[:2] + R @ b[:2]
    return np.array([t[0], t[1], np.arctan2(np.sin(a[2] + b[2]), np.cos(a[2] + b[2]))])


class Target2D:
    """A 2-D target scan (or local map) prepared for registration: KD-tree and normals."""

    def __init__(self, points: np.ndarray, opt: RegistrationOptions):
        self.points = np.asarray(points, float)
        self.tree = cKDTree(self.points)
        self.normals, planarity = normals_2d(self.points, opt.normal_neighbours, self.tree)
        self.good = planarity < opt.min_planarity


def _degeneracy(A: np.ndarray, scale: np.ndarray, ratio: float):
    """Eigen-analysis of ``A`` in units made comparable by ``scale`` (``A_s = S A S``)."""
    S = np.diag(scale)
    w, V = np.linalg.eigh(S @ A @ S)
    bad = w < ratio * max(w[-1], 1e-300)
    return w, V, bad


def residuals_2d(T, q, p, n) -> np.ndarray:
    """Point-to-line residuals ``n . (R q + t - p)`` of source points ``q`` at pose ``T = (x, y, theta)``."""
    R = _rot2(T[2])
    return np.einsum("ni,ni->n", n, q @ R.T + T[:2] - p)


def jacobian_2d(T, q, n) -> np.ndarray:
    """Jacobian ``(N, 3)`` of :func:`residuals_2d` w.r.t. the Pose2 tangent ``xi`` of ``T Exp(xi)``."""
    nR = n @ _rot2(T[2])
    return np.column_stack([nR[:, 0], nR[:, 1], -nR[:, 0] * q[:, 1] + nR[:, 1] * q[:, 0]])


def residuals_3d(T, q, p, n) -> np.ndarray:
    """Point-to-plane residuals ``n . (R q + t - p)`` at the 4x4 pose ``T``."""
    return np.einsum("ni,ni->n", n, q @ T[:3, :3].T + T[:3, 3] - p)


def jacobian_3d(T, q, n) -> np.ndarray:
    """Jacobian ``(N, 6)`` of :func:`residuals_3d` w.r.t. the Pose3 tangent ``(omega, v)`` of ``T Exp(xi)``."""
    nR = n @ T[:3, :3]
    return np.column_stack([-np.einsum("ni,nij->nj", nR, skew(q)), nR])


def register_2d(source: np.ndarray, target, T0=(0.0, 0.0, 0.0), opt: RegistrationOptions = RegistrationOptions()) -> Registration:
    """Point-to-line ICP of 2-D ``source`` points onto ``target`` (points or a :class:`Target2D`).

    Parameters
    ----------
    source : (N, 2) float
        Source points in the source frame [m].
    target : (M, 2) float or Target2D
    T0 : (3,) float
        Initial guess of the source pose in the target frame ``(x_m, y_m, theta_rad)`` (odometry).
    """
    tgt = target if isinstance(target, Target2D) else Target2D(target, opt)
    q = np.asarray(source, float)
    T = np.asarray(T0, float).copy()
    radius = float(np.sqrt(np.mean(np.sum((q - q.mean(axis=0)) ** 2, axis=1)))) if len(q) else 1.0
    scale = np.array([1.0, 1.0, 1.0 / max(radius, 1e-3)])  # rotation in metres at the radius of gyration
    converged, it = False, 0
    r = w = J = None
    bad = np.zeros(3, bool)
    for it in range(1, opt.max_iterations + 1):
        R = _rot2(T[2])
        pw = q @ R.T + T[:2]
        if it <= opt.max_iterations // 2:
            # nearest neighbours; in the second half the correspondences are frozen, so that the
            # Gauss-Newton iteration converges instead of cycling between two neighbour sets
            d, j = tgt.tree.query(pw, distance_upper_bound=opt.max_correspondence_m)
            m = np.isfinite(d)
            m[m] &= tgt.good[j[m]]
            if m.sum() < opt.min_inliers:
                return _failed(T, 3, it)
        n = tgt.normals[j[m]]
        r = np.einsum("ni,ni->n", n, pw[m] - tgt.points[j[m]])
        J = jacobian_2d(T, q[m], n)
        a = np.abs(r)
        w = np.where(a <= opt.huber_m, 1.0, opt.huber_m / np.maximum(a, 1e-300))
        A = (J * w[:, None]).T @ J
        b = (J * w[:, None]).T @ r
        ev, V, bad = _degeneracy(A, scale, opt.degeneracy_ratio)
        # Gauss-Newton step in the well-constrained subspace only (solution remapping)
        S = np.diag(scale)
        bs = V.T @ (S @ b)
        step_s = np.where(bad, 0.0, -bs / np.where(bad, 1.0, ev))
        xi = S @ (V @ step_s)
        T = _compose2(T, _pose2_exp(xi))
        if np.linalg.norm(xi[:2]) < 1e-4 and abs(xi[2]) < 1e-5:
            converged = True
            break
    return _result(T, r, w, J, scale, opt, converged, it)


def _failed(T, dim, it):
    return Registration(T, np.zeros((dim, dim)), np.nan, 0, np.nan, np.eye(dim), np.zeros(dim), False, it)


def _result(T, r, w, J, scale, opt, converged, it) -> Registration:
    dof = J.shape[1]
    sw = float(w.sum())
    sigma2 = float(np.sum(w * r**2) / max(sw - dof, 1.0))
    sigma2 = max(sigma2, opt.sigma_floor_m**2)
    H = (J * w[:, None]).T @ J / sigma2
    ev, V, bad = _degeneracy(H, scale, opt.degeneracy_ratio)
    # floor the unconstrained directions: information 1/sigma_free^2 (in the scaled units)
    floor = 1.0 / opt.sigma_free**2
    ev_f = np.maximum(ev, floor)
    ev_f = np.where(bad, floor, ev_f)
    Sinv = np.diag(1.0 / scale)
    H_f = Sinv @ (V * ev_f) @ V.T @ Sinv
    inl = np.abs(r) <= opt.max_correspondence_m
    rmse = float(np.sqrt(np.mean(r[inl] ** 2))) if inl.any() else np.nan
    return Registration(T, 0.5 * (H_f + H_f.T), float(np.sqrt(sigma2)), int(len(r)), rmse, V[:, bad].T, ev, converged, it)


# ------------------------------------------------------------------------------------------- 3-D
def _o3d_cloud(points, normals=None):
    o3d = require_extra("open3d")  # fgnav[lidar]

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=float)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(normals, dtype=float))
    return pc


class Target3D:
    """A 3-D target scan (or local map) for registration: open3d cloud with normals.

    Normals come from the PCA of each point's neighbours within ``normal_radius_m`` (at most
    ``2 * normal_neighbours + 6``); only points whose neighbourhood is a plane are kept: smallest
    eigenvalue below ``min_planarity`` times the middle one (flat), and the middle one not negligible
    next to the largest (not a line -- a single ring of a multi-beam lidar on the ground is a line, and
    its "normal" would be arbitrary).
    """

    def __init__(self, points: np.ndarray, opt: RegistrationOptions, normal_radius_m: float = 1.0):
        o3d = require_extra("open3d")  # fgnav[lidar]

        pts = np.asarray(points, float)
        pc = _o3d_cloud(pts)
        k = min(2 * opt.normal_neighbours + 6, len(pts))
        # neighbourhood covariances in C++ (open3d), eigen-decomposed here
        pc.estimate_covariances(o3d.geometry.KDTreeSearchParamHybrid(radius=normal_radius_m, max_nn=k))
        C = np.asarray(pc.covariances)
        ev, V = np.linalg.eigh(C)
        good = (ev[:, 0] < opt.min_planarity * np.maximum(ev[:, 1], 1e-300)) & (ev[:, 1] > 0.05 * ev[:, 2])
        self.points = pts[good]
        self.normals = V[good][:, :, 0]
        self.cloud = _o3d_cloud(self.points, self.normals)


def register_3d(source: np.ndarray, target, T0=None, opt: RegistrationOptions = RegistrationOptions(),
                method: str = "point_to_plane") -> Registration:
    """open3d ICP of 3-D ``source`` points onto ``target``; information from the point-to-plane cost.

    Parameters
    ----------
    source : (N, 3) float
        Source points in the source frame [m].
    target : (M, 3) float or Target3D
    T0 : (4, 4) float, optional
        Initial guess of the source pose in the target frame.
    method : {"point_to_plane", "gicp"}
        open3d's point-to-plane ICP (Huber loss) or generalised ICP.
    """
    o3d = require_extra("open3d")  # fgnav[lidar]

    reg = o3d.pipelines.registration
    tgt = target if isinstance(target, Target3D) else Target3D(target, opt)
    q = np.asarray(source, float)
    src = _o3d_cloud(q)
    T0 = np.eye(4) if T0 is None else np.asarray(T0, float)
    crit = reg.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=opt.max_iterations)
    if method == "gicp":
        src.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(max(opt.normal_neighbours, 10)))
        res = reg.registration_generalized_icp(src, tgt.cloud, opt.max_correspondence_m, T0,
                                               reg.TransformationEstimationForGeneralizedICP(), crit)
    elif method == "point_to_plane":
        est = reg.TransformationEstimationPointToPlane(reg.HuberLoss(k=opt.huber_m))
        res = reg.registration_icp(src, tgt.cloud, opt.max_correspondence_m, T0, est, crit)
    else:
        raise ValueError(f"unknown registration method {method!r}; use 'point_to_plane' or 'gicp'")
    T = np.asarray(res.transformation).copy()
    corr = np.asarray(res.correspondence_set)
    if len(corr) < opt.min_inliers:
        return _failed(T, 6, opt.max_iterations)
    qi = q[corr[:, 0]]
    p = tgt.points[corr[:, 1]]
    n = tgt.normals[corr[:, 1]]
    r = residuals_3d(T, qi, p, n)
    J = jacobian_3d(T, qi, n)
    a = np.abs(r)
    w = np.where(a <= opt.huber_m, 1.0, opt.huber_m / np.maximum(a, 1e-300))
    radius = float(np.sqrt(np.mean(np.sum((q - q.mean(axis=0)) ** 2, axis=1))))
    scale = np.concatenate([np.full(3, 1.0 / max(radius, 1e-3)), np.ones(3)])
    out = _result(T, r, w, J, scale, opt, True, opt.max_iterations)
    return out


def pose3_matrix(R_ts, t_ts) -> np.ndarray:
    """4x4 homogeneous matrix of a rotation and translation."""
    T = np.eye(4)
    T[:3, :3] = R_ts
    T[:3, 3] = t_ts
    return T

