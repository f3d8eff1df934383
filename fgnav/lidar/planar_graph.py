"""A planar pose graph for robots without an IMU: wheel odometry and lidar relative poses (GTSAM Pose2).

This is the kinematic counterpart of :class:`fgnav.graph.problem.Problem`'s inertial backbone, for a
2-D laser + odometry robot such as the Radish ACES recording.

Variables: ``X(i)`` body pose ``(x_m, y_m, theta_rad)`` at scan ``i`` (``gtsam.Pose2``, odometry frame).
Factors (all GTSAM C++): a prior on ``X(0)`` (fixes the gauge), ``BetweenFactorPose2`` of the odometry
increments (diagonal sigmas growing with the distance and the turn), ``BetweenFactorPose2`` of every lidar
registration with its own information matrix (``noiseModel.Gaussian.Information``) under a Huber kernel.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X

from ..errors import UnderconstrainedError
from ..solvers.gtsam_errors import is_indeterminant


@dataclass(frozen=True)
class OdometryNoise:
    """Wheel-odometry error per increment: sigmas grow with the distance ``d`` and the turn ``|dtheta|``.

    ``sigma_xy = floor_m + per_m * d``, ``sigma_theta = floor_rad + per_rad * |dtheta| + per_m_rad * d``.
    """

    per_m: float = 0.05
    per_rad: float = 0.05
    per_m_rad: float = 0.02
    floor_m: float = 0.005
    floor_rad: float = 0.002

    def sigmas(self, rel: np.ndarray) -> np.ndarray:
        """Sigmas ``(N, 3)`` (m, m, rad) of increments ``rel`` (N, 3)."""
        d = np.hypot(rel[:, 0], rel[:, 1])
        sxy = self.floor_m + self.per_m * d
        sth = self.floor_rad + self.per_rad * np.abs(rel[:, 2]) + self.per_m_rad * d
        return np.column_stack([sxy, sxy, sth])


class PlanarPoseGraph:
    """Odometry + lidar relative poses on ``Pose2`` nodes, solved in batch with marginals.

    Parameters
    ----------
    t_s : (N,) float
        Node times [s].
    odom_rel : (N-1, 3) float
        Odometry increments (pose ``i+1`` in the frame of pose ``i``).
    odom_noise : OdometryNoise
    lidar : list of fgnav.lidar.odometry.RelativePose, optional
    robust_threshold : float
        Huber threshold of the lidar factors [sigmas].
    """

    def __init__(self, t_s, odom_rel, odom_noise: OdometryNoise = OdometryNoise(), lidar=(), robust_threshold: float = 3.0):
        self.t_s = np.asarray(t_s, float)
        self.K = len(self.t_s)
        self.odom_rel = np.asarray(odom_rel, float)
        self.odom_sigmas = odom_noise.sigmas(self.odom_rel)
        self.lidar = list(lidar)
        self.robust_threshold = robust_threshold
        self.stats: dict = {}

    def key_info(self, key: int) -> tuple[str, int, float]:
        """``(kind, index, t_s)`` of a variable, for diagnostics."""
        i = int(gtsam.Symbol(key).index())
        return "pose", i, float(self.t_s[i])

    def initial_values(self) -> gtsam.Values:
        """Dead-reckoned odometry from the origin."""
        v = gtsam.Values()
        p = gtsam.Pose2()
        v.insert(X(0), p)
        for i, d in enumerate(self.odom_rel):
            p = p.compose(gtsam.Pose2(*d))
            v.insert(X(i + 1), p)
        return v

    def graph(self, with_lidar: bool = True, with_odometry: bool = True) -> gtsam.NonlinearFactorGraph:
        g = gtsam.NonlinearFactorGraph()
        g.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
        covered = np.zeros(self.K - 1, bool)
        if with_lidar:
            huber = gtsam.noiseModel.mEstimator.Huber.Create(self.robust_threshold)
            for f in self.lidar:
                noise = gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Gaussian.Information(f.information))
                g.add(gtsam.BetweenFactorPose2(X(f.i), X(f.j), gtsam.Pose2(*f.xyt), noise))
                if f.j == f.i + 1:
                    covered[f.i] = True
        for i, d in enumerate(self.odom_rel):
            if with_odometry or not covered[i]:
                g.add(gtsam.BetweenFactorPose2(X(i), X(i + 1), gtsam.Pose2(*d), gtsam.noiseModel.Diagonal.Sigmas(self.odom_sigmas[i])))
        return g

    def solve(self, with_lidar: bool = True, with_odometry: bool = True, marginals: bool = True):
        """Batch LM; returns ``(xyt (N, 3), covariances (N, 3, 3) or None)``.

        Without odometry, intervals no lidar factor covers keep their odometry factor (otherwise the
        graph would fall apart there).
        """
        t0 = time.perf_counter()
        g = self.graph(with_lidar, with_odometry)
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(100)
        params.setRelativeErrorTol(1e-8)
        try:
            values = gtsam.LevenbergMarquardtOptimizer(g, self.initial_values(), params).optimize()
            xyt = np.array([[p.x(), p.y(), p.theta()] for p in (values.atPose2(X(i)) for i in range(self.K))])
            P = None
            if marginals:
                m = gtsam.Marginals(g, values)
                P = np.array([m.marginalCovariance(X(i)) for i in range(self.K)])
        except RuntimeError as exc:
            if is_indeterminant(exc):
                raise UnderconstrainedError(f"the planar pose graph is under-constrained: {str(exc).strip()[:200]}") from None
            raise
        self.stats = {"seconds": time.perf_counter() - t0, "factors": int(g.size()), "error": float(g.error(values))}
        return xyt, P
