"""Non-holonomic constraint: the vehicle neither slips sideways nor leaves the road (a sensor block).

At every keyframe the velocity of the non-slipping point (rear-axle centre of a front-steered car) has
no lateral and no vertical component in vehicle axes (:class:`fgnav.sensors.odometer.NonHolonomicModel`),
each with its own sigma (``options.aiding.nhc``).  Linearised factors on ``X(i), V(i)`` and the
mounting angles, rebuilt by the outer loop with IRLS robust weights (skids, kerbs).

The mounting angles (pitch and heading of the vehicle axis relative to the IMU) are shared with the
odometer when there is one (the ``O(j)`` calibration nodes of :mod:`fgnav.graph.odometer_block`); without
one this block owns a constant ``N(0) = [theta_m, psi_m]`` with the prior of ``dataset.yaml``'s odometer
section or ``nhc.mounting_sigma_deg``.  Usable with or without an odometer.

Observability (docs/odometer.md): with GNSS velocity the constraint fixes the direction of travel in the
body frame, so the mounting angles become estimable as soon as the vehicle moves; the IMU's own pitch
comes from gravity, its heading from GNSS and turns, so the three are not degenerate.  Roll between
vehicle and IMU only mixes the two zero components and is not modelled.
"""
from __future__ import annotations

import gtsam
import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import N, V, X

from ..sensors.odometer import NonHolonomicModel
from .blocks import SensorBlock
from .linear import robust_weight, unit_noise
from .odometer_block import corrected_gyro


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
        self.mount0 = np.radians([odo.mounting_pitch_deg, odo.mounting_heading_deg]) if odo is not None else np.zeros(2)
        sm = odo.mounting_sigma_deg if odo is not None else self.opt.mounting_sigma_deg
        self.sigma_mount = np.radians(sm)
        self.after_s = options.aiding.withhold_after_s.get("nhc")

    def attach(self, problem) -> None:
        super().attach(problem)
        odo = problem.block("odometer")
        self.odometer = odo if odo is not None and hasattr(odo, "calibration_key") else None
        t = problem.t_kf
        self.kf = np.arange(problem.K) if self.after_s is None else np.flatnonzero(t <= self.after_s)
        if self.odometer is not None:  # one factor per keyframe: the odometer's speed row joins ours (same keys)
            m = self.odometer._meas_at_kf[self.kf]
            self._odo_m = m
            self.odometer.merged[m[m >= 0]] = True
        self.weights = np.ones(len(self.kf))
        self._prior_noise = gtsam.noiseModel.Diagonal.Sigmas(np.full(2, self.sigma_mount))

    def online_delay_s(self) -> float:
        """The odometer's when its speed rows are stacked into these factors, else 0 (final at once)."""
        return self.odometer.online_delay_s() if self.odometer is not None else 0.0

    def due_range(self, t0_s: float, t1_s: float) -> tuple[int, int] | None:
        """One factor per keyframe."""
        return self.keyframe_span(t0_s, t1_s, back=0)

    # ------------------------------------------------------------------ mounting angles
    def _mount_key(self, i: int) -> int:
        return self.odometer.calibration_key(i) if self.odometer is not None else N(0)

    def _mount(self, values, kf) -> np.ndarray:
        if self.odometer is not None:
            return self.odometer.mount_at(values, kf)
        return np.broadcast_to(values.atVector(N(0)), (len(kf), 2))

    def key_kinds(self) -> dict[str, str]:
        return {"n": "vehicle mounting angles (non-holonomic constraint)"}

    def key_getters(self) -> dict[str, str]:
        return {"n": "atVector"}

    def insert_initial(self, values, i0: int, i1: int) -> None:
        if self.odometer is None and not values.exists(N(0)):
            values.insert(N(0), self.mount0.copy())

    def static_factors(self, i0: int, i1: int, first_window: bool) -> list:
        if self.odometer is None and first_window:
            return [gtsam.PriorFactorVector(N(0), self.mount0, self._prior_noise)]
        return []

    def window_priors(self, values, i0: int, i1: int) -> list:
        if self.odometer is None:
            return [gtsam.PriorFactorVector(N(0), values.atVector(N(0)), self._prior_noise)]
        return []

    # ------------------------------------------------------------------ measurements
    def residuals(self, values, m: np.ndarray) -> dict:
        """Whitened residuals ``(N, 2)`` and Jacobians for the constrained keyframes ``self.kf[m]``."""
        p = self.problem
        kf = self.kf[m]
        poses = [values.atPose3(X(int(i))) for i in kf]
        R = np.array([q.rotation().matrix() for q in poses]).reshape(-1, 3, 3)
        v = np.array([values.atVector(V(int(i))) for i in kf]).reshape(-1, 3)
        w = corrected_gyro(p, values, kf)
        mount = self._mount(values, kf)
        w_ie = p.frame.omega_ie_w
        r = self.model.residual(R, v, w, w_ie, mount) / self.sigma
        Jr, Jv, Jm = self.model.jacobians(R, v, w, w_ie, mount)
        s = self.sigma[None, :, None]
        return {"r": r, "Jr": Jr / s, "Jv": Jv / s, "Jm": Jm / s, "kf": kf}

    def linearized_factors(self, values, i0: int, i1: int) -> list:
        m = np.flatnonzero((self.kf >= i0) & (self.kf <= i1))
        if len(m) == 0:
            return []
        r = self.residuals(values, m)
        n = len(m)
        sw = np.sqrt(self.weights[m])
        A_x = np.zeros((n, 3, 6))
        A_x[:, 1:, :3] = r["Jr"] * sw[:, None, None]
        A_v = np.zeros((n, 3, 3))
        A_v[:, 1:] = r["Jv"] * sw[:, None, None]
        b = np.zeros((n, 3))
        b[:, 1:] = r["r"] * sw[:, None]
        if self.odometer is None:
            A_m = r["Jm"] * sw[:, None, None]
            A_x, A_v, b = A_x[:, 1:], A_v[:, 1:], b[:, 1:]
        else:  # the node holds [k, theta_m, psi_m]; row 0 carries the odometer's speed (zero where none)
            A_m = np.zeros((n, 3, 3))
            A_m[:, 1:, 1:] = r["Jm"] * sw[:, None, None]
            odo_m = self._odo_m[m]
            has = np.flatnonzero(odo_m >= 0)
            if len(has):
                rows = self.odometer.speed_rows(values, odo_m[has])
                A_x[has, 0] = rows["A_x"]
                A_v[has, 0] = rows["A_v"]
                A_m[has, 0] = rows["A_c"]
                b[has, 0] = rows["r"]
        noise = unit_noise(b.shape[1])
        kf = r["kf"]
        out = []
        for k in range(n):
            i = int(kf[k])
            jf = gtsam.JacobianFactor(X(i), A_x[k], V(i), A_v[k], self._mount_key(i), A_m[k], -b[k], noise)
            out.append(gtsam.LinearContainerFactor(jf, values))
        return out

    def update_weights(self, values) -> float:
        if len(self.kf) == 0:
            return 0.0
        r = self.residuals(values, np.arange(len(self.kf)))["r"]
        w = robust_weight(np.linalg.norm(r, axis=1), self.opt.robust, self.opt.robust_threshold)
        change = float(np.max(np.abs(w - self.weights)))
        self.weights = w
        return change

    def linearization_point(self, values) -> np.ndarray | None:
        """Velocity of the point in vehicle axes (the Jacobians depend on all of it), in sigmas."""
        if len(self.kf) == 0:
            return None
        p = self.problem
        kf = self.kf
        R = np.array([values.atPose3(X(int(i))).rotation().matrix() for i in kf])
        v = np.array([values.atVector(V(int(i))) for i in kf])
        w = corrected_gyro(p, values, kf)
        mount = self._mount(values, kf)
        u = self.model.velocity.velocity_v(R, v, w, p.frame.omega_ie_w, mount[:, 0], mount[:, 1])
        return u / self.sigma.min()

    # ------------------------------------------------------------------ outputs
    def factor_counts(self) -> dict[str, int]:
        return {"non_holonomic": int(len(self.kf))}

    def calibration_entries(self, values, marginals) -> list[dict]:
        """The constant mounting angles when this block owns them (else the odometer reports them)."""
        if self.odometer is not None:
            return []
        est = values.atVector(N(0))
        sig = np.sqrt(np.diag(marginals.covariance(N(0)))) if marginals is not None else np.full(2, np.nan)
        d = np.degrees(1.0)
        return [{"name": f"nhc.mounting_{c}", "unit": "deg", "estimate": np.array([est[i] * d]), "sigma": np.array([sig[i] * d]),
                 "prior_sigma": np.array([self.sigma_mount * d]), "t_s": np.array([self.problem.t_kf[0]]), "constant": True}
                for i, c in enumerate(("pitch", "heading"))]

    def tables(self, values, marginals) -> dict[str, pd.DataFrame]:
        """``nhc_residuals``: lateral and vertical velocity residuals (sigmas) and robust weights per keyframe."""
        if len(self.kf) == 0:
            return {}
        r = self.residuals(values, np.arange(len(self.kf)))["r"]
        return {"nhc_residuals": pd.DataFrame({"t_s": self.problem.t_kf[self.kf], "lateral_sigma": r[:, 0],
                                               "vertical_sigma": r[:, 1], "weight": self.weights})}
