"""Non-holonomic constraint: the vehicle neither slips sideways nor leaves the road (a sensor block).

At every keyframe the velocity of the non-slipping point (rear-axle centre of a front-steered car) has
no lateral and no vertical component in vehicle axes (:class:`fgnav.sensors.odometer.NonHolonomicModel`),
each with its own sigma (``options.aiding.nhc``).  Linearised factors on ``X(i), V(i)`` and the
mounting angles, rebuilt by the outer loop with IRLS robust weights (skids, kerbs).

The mounting angles (pitch and heading of the vehicle axis relative to the IMU) are the problem's vehicle
calibration (:mod:`fgnav.graph.vehicle`: the ``O(j)`` nodes shared with the odometer when one is in use,
else a constant ``N(0) = [theta_m, psi_m]``), handed to the block in its
:class:`~fgnav.graph.context.BlockContext`; the block reads nothing of the odometer.  Usable with or
without an odometer.

Observability (docs/odometer.md): with GNSS velocity the constraint fixes the direction of travel in the
body frame, so the mounting angles become estimable as soon as the vehicle moves; the IMU's own pitch
comes from gravity, its heading from GNSS and turns, so the three are not degenerate.  Roll between
vehicle and IMU only mixes the two zero components and is not modelled.
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import V, X

from ..sensors.odometer import NonHolonomicModel
from .blocks import SensorBlock
from .linear import robust_weight, unit_noise


@dataclass
class NhcResiduals:
    """Whitened residuals ``r`` (n, 2) of the constrained keyframes ``kf`` (n,) and their Jacobians on
    the body rotation ``J_rot`` (n, 2, 3), the velocity ``v_w`` ``J_vel`` (n, 2, 3) and the mounting
    angles ``J_mount`` (n, 2, 2)."""

    r: np.ndarray
    J_rot: np.ndarray
    J_vel: np.ndarray
    J_mount: np.ndarray
    kf: np.ndarray


@dataclass(frozen=True)
class NhcKalmanView:
    """What the Kalman baselines use of the constraint: the model, the constrained keyframes ``kf``, the
    lateral and vertical sigmas [m/s] and the robust kernel."""

    model: NonHolonomicModel
    kf: np.ndarray
    sigma: np.ndarray
    robust: str


class NhcBlock(SensorBlock):
    """Zero lateral and vertical velocity of the vehicle at every keyframe.

    Parameters
    ----------
    rec : Recording
    options : RunOptions
        ``options.aiding.nhc`` (sigmas, point, robust kernel).
    """

    name = "nhc"

    def __init__(self, rec, options):
        self.opt = options.aiding.nhc
        odo = rec.config.odometer
        if self.opt.point_b_m is not None:
            point = self.opt.point_b_m
        elif odo is not None:
            point = odo.nhc_point_b_m if odo.nhc_point_b_m is not None else odo.lever_arm_b_m
        else:
            point = (0.0, 0.0, 0.0)
        self.point_b = np.asarray(point, float)
        self.model = NonHolonomicModel(self.point_b)
        self.sigma = np.array([self.opt.sigma_lateral_mps, self.opt.sigma_vertical_mps])
        self.after_s = options.aiding.withhold_after_s.get("nhc")

    def attach(self, ctx) -> None:
        super().attach(ctx)
        self.vehicle = ctx.vehicle
        t = ctx.t_kf
        self.kf = np.arange(ctx.K) if self.after_s is None else np.flatnonzero(t <= self.after_s)
        self.weights = np.ones(len(self.kf))

    def online_delay_s(self) -> float:
        """The vehicle calibration's: the rows are on its mounting angles, whose node (with the
        odometer's scale factor, determined only by the odometer's rows and the node process) goes into
        the smoother with that delay; earlier, the constraint's rows alone leave it undetermined."""
        return self.vehicle.online_delay_s()

    def due_range(self, t0_s: float, t1_s: float) -> tuple[int, int] | None:
        """One factor per keyframe."""
        return self.keyframe_span(t0_s, t1_s, back=0)

    # ------------------------------------------------------------------ measurements
    def residuals(self, values, m: np.ndarray) -> NhcResiduals:
        """Whitened residuals and Jacobians for the constrained keyframes ``self.kf[m]``."""
        ctx = self.ctx
        kf = self.kf[m]
        poses = [values.atPose3(X(int(i))) for i in kf]
        R = np.array([q.rotation().matrix() for q in poses]).reshape(-1, 3, 3)
        v = np.array([values.atVector(V(int(i))) for i in kf]).reshape(-1, 3)
        w = ctx.corrected_gyro(values, kf)
        mount = self.vehicle.mount_at(values, kf)
        w_ie = ctx.frame.omega_ie_w
        r = self.model.residual(R, v, w, w_ie, mount) / self.sigma
        Jr, Jv, Jm = self.model.jacobians(R, v, w, w_ie, mount)
        s = self.sigma[None, :, None]
        return NhcResiduals(r, Jr / s, Jv / s, Jm / s, kf)

    def linearized_factors(self, values, i0: int, i1: int) -> list:
        m = np.flatnonzero((self.kf >= i0) & (self.kf <= i1))
        if len(m) == 0:
            return []
        r = self.residuals(values, m)
        sw = np.sqrt(self.weights[m])[:, None, None]
        A_x = np.zeros((len(m), 2, 6))
        A_x[:, :, :3] = r.J_rot * sw
        A_v = r.J_vel * sw
        cal = self.vehicle.prior_mean.shape[0]  # the calibration state: [k, theta, psi] or [theta, psi]
        A_m = np.zeros((len(m), 2, cal))
        A_m[:, :, self.vehicle.mount_slice] = r.J_mount * sw
        b = r.r * sw[:, :, 0]
        noise = unit_noise(2)
        out = []
        for k in range(len(m)):
            i = int(r.kf[k])
            jf = gtsam.JacobianFactor(X(i), A_x[k], V(i), A_v[k], self.vehicle.key(i), A_m[k], -b[k], noise)
            out.append(gtsam.LinearContainerFactor(jf, values))
        return out

    def update_weights(self, values) -> float:
        if len(self.kf) == 0:
            return 0.0
        r = self.residuals(values, np.arange(len(self.kf))).r
        w = robust_weight(np.linalg.norm(r, axis=1), self.opt.robust, self.opt.robust_threshold)
        change = float(np.max(np.abs(w - self.weights)))
        self.weights = w
        return change

    def linearization_point(self, values) -> np.ndarray | None:
        """Velocity of the point in vehicle axes (the Jacobians depend on all of it), in sigmas."""
        if len(self.kf) == 0:
            return None
        kf = self.kf
        R = np.array([values.atPose3(X(int(i))).rotation().matrix() for i in kf])
        v = np.array([values.atVector(V(int(i))) for i in kf])
        w = self.ctx.corrected_gyro(values, kf)
        mount = self.vehicle.mount_at(values, kf)
        u = self.model.velocity.velocity_v(R, v, w, self.ctx.frame.omega_ie_w, mount[:, 0], mount[:, 1])
        return u / self.sigma.min()

    # ------------------------------------------------------------------ outputs
    def factor_counts(self) -> dict[str, int]:
        return {"non_holonomic": int(len(self.kf))}

    def kalman_view(self) -> NhcKalmanView:
        """The constrained keyframes for the Kalman baselines (:mod:`fgnav.kalman.aiding`)."""
        return NhcKalmanView(self.model, self.kf, self.sigma, self.opt.robust)

    def tables(self, values, marginals) -> dict[str, pd.DataFrame]:
        """``nhc_residuals``: lateral and vertical velocity residuals (sigmas) and robust weights per keyframe."""
        if len(self.kf) == 0:
            return {}
        r = self.residuals(values, np.arange(len(self.kf))).r
        return {"nhc_residuals": pd.DataFrame({"t_s": self.ctx.t_kf[self.kf], "lateral_sigma": r[:, 0],
                                               "vertical_sigma": r[:, 1], "weight": self.weights})}
