"""Differential-drive wheel odometry as a sensor block: one ``BetweenFactorPose3`` per keyframe interval.

The planar increment of the axle frame and its covariance (:mod:`fgnav.sensors.wheels`) become a
relative-pose factor between the body poses ``X(i)`` and ``X(i+1)``, conjugated by the axle's lever
arm (``T_bo M T_bo^-1``, covariance through the adjoint).  Height, roll, pitch and sideways slip get
the planar-motion sigmas of :class:`fgnav.options.WheelOptions` per metre travelled.  GTSAM C++
factors, built once (the model is exact in the relative pose).
"""
from __future__ import annotations

import gtsam
import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import X

from ..sensors.wheels import increment_pose_covariance, integrate
from .blocks import SensorBlock


class WheelBlock(SensorBlock):
    """Wheel odometry of a differential-drive vehicle.

    Parameters
    ----------
    rec : Recording
        ``rec.streams["wheels"]`` is a :class:`fgnav.io.wheels.WheelStream`.
    options : RunOptions
    """

    name = "wheels"
    #: the block measures rotation between keyframes (the kinematic backbone then needs no attitude process)
    constrains_rotation = True

    def __init__(self, rec, options):
        self.stream = rec.streams["wheels"]
        self.opt = options.ranging.wheels
        self.T_bo = gtsam.Pose3(gtsam.Rot3(), np.asarray(self.stream.lever_b, float))

    def attach(self, ctx) -> None:
        super().attach(ctx)
        w, o = self.stream, self.opt
        t = ctx.t_kf
        self.increments = []
        self._factors = []
        self._rel = []
        Ad = self.T_bo.AdjointMap()
        T_ob = self.T_bo.inverse()
        for i in range(ctx.K - 1):
            inc = integrate(w.t_s, w.dt_s, w.v_left_mps, w.v_right_mps, w.sigma_left_mps, w.sigma_right_mps,
                            w.track_width_m, float(t[i]), float(t[i + 1]))
            self.increments.append(inc)
            if inc.samples == 0:
                self._factors.append(None)
                self._rel.append(None)
                continue
            dist = inc.distance_m
            sl = max(o.sigma_lateral_m_per_m * dist, o.sigma_floor_m)
            sv = max(o.sigma_vertical_m_per_m * dist, o.sigma_floor_m)
            st = max(np.radians(o.sigma_tilt_deg_per_m) * dist, o.sigma_floor_m)
            cov_o = increment_pose_covariance(inc, sl, sv, st)
            M = gtsam.Pose3(gtsam.Rot3.Yaw(inc.psi_rad), np.array([inc.xy_m[0], inc.xy_m[1], 0.0]))
            M_b = self.T_bo.compose(M).compose(T_ob)
            cov_b = Ad @ cov_o @ Ad.T
            cov_b = 0.5 * (cov_b + cov_b.T) + np.eye(6) * 1e-18
            self._rel.append(M_b)
            self._factors.append(gtsam.BetweenFactorPose3(X(i), X(i + 1), M_b, gtsam.noiseModel.Gaussian.Covariance(cov_b)))

    def relative_pose(self, i: int) -> gtsam.Pose3 | None:
        """Measured body motion from keyframe ``i`` to ``i+1`` (None when no sample covers it)."""
        return self._rel[i] if 0 <= i < len(self._rel) else None

    def static_factors(self, i0: int, i1: int, first_window: bool) -> list:
        return [f for f in self._factors[i0:i1] if f is not None]

    def speed_evidence(self) -> tuple[np.ndarray, np.ndarray]:
        return self.stream.t_s, np.abs(self.stream.speed_mps)

    def factor_counts(self) -> dict[str, int]:
        return {"wheel_odometry": sum(f is not None for f in self._factors)}

    def tables(self, values, marginals) -> dict[str, pd.DataFrame]:
        """``wheel_residuals``: whitened residual norm of each interval's relative-pose factor."""
        rows = []
        for i, f in enumerate(self._factors):
            if f is None or not (values.exists(X(i)) and values.exists(X(i + 1))):
                continue
            e = float(np.sqrt(2.0 * f.error(values)))
            rows.append({"t_s": float(self.ctx.t_kf[i + 1]), "sensor": "wheels", "residual_sigma": e,
                         "dof": 6, "weight": 1.0})
        return {"wheel_residuals": pd.DataFrame(rows, columns=["t_s", "sensor", "residual_sigma", "dof", "weight"])}
