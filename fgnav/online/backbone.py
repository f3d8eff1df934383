"""The inertial backbone as keyframes arrive: the new keyframe's predicted state, the ``ImuFactor`` to it
and, when a bias node begins, the bias process factor (the batch problem's own functions)."""
from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from ..alignment import nav_state
from ..graph.problem import bias_process_factor


class Backbone:
    """Builds the backbone factors of each new keyframe interval.

    Parameters
    ----------
    imu_model : fgnav.sensors.imu.ImuModel
    frame : LocalFrame
    """

    def __init__(self, imu_model, frame):
        self.imu_model = imu_model
        self.frame = frame
        self.use_M = bool(imu_model.bias.is_gauss_markov.any())
        self.reset()

    def reset(self) -> None:
        self._gravity = None  # (p0, g0, J) of the gravity model around the last exact evaluation

    def extend(self, s, imu, kf_last, t_new: float, new_values: gtsam.Values, factors: list) -> None:
        """Add keyframe ``t_new`` after ``kf_last`` to smoother state ``s``: its initial values go to
        ``new_values``, the backbone factors to ``factors`` (preintegration of the buffered ``imu`` over
        ``(t_last, t_new]``, gravity at the predicted midpoint)."""
        est = s.estimate
        j = s.node_of(kf_last.t)  # node of the interval kf_last -> new
        new_node = not est.exists(B(j))
        if new_node:
            j_prev = max(n for n in s.node_t if n < j and est.exists(B(n)))
            new_values.insert(B(j), est.atConstantBias(B(j_prev)))
            factors.append(bias_process_factor(self.imu_model.bias, self.use_M, kf_last.t - s.node_t[j_prev], B(j_prev), B(j)))
        bias = new_values.atConstantBias(B(j)) if new_node else est.atConstantBias(B(j))
        seg = imu.samples_between(kf_last.t, t_new)
        pose = est.atPose3(X(kf_last.g))
        p0, R0, v0 = pose.translation(), pose.rotation().matrix(), est.atVector(V(kf_last.g))
        g0 = s.g_last if s.g_last is not None else self.gravity_at(p0, p0)
        pims, params = self.imu_model.preintegrate(seg, np.array([kf_last.t, t_new]), g0[None], [gtsam.imuBias.ConstantBias()])
        pim = pims[0]
        ns = pim.predict(nav_state(R0, p0, v0), bias)
        g_mid = self.gravity_at(p0, 0.5 * (p0 + ns.position()))
        params[0].n_gravity = g_mid
        ns = pim.predict(nav_state(R0, p0, v0), bias)
        s.g_last = g_mid
        g_new = s.g_next
        new_values.insert(X(g_new), gtsam.Pose3(ns.attitude(), ns.position()))
        new_values.insert(V(g_new), ns.velocity())
        factors.append(gtsam.ImuFactor(X(kf_last.g), V(kf_last.g), X(g_new), V(g_new), B(j), pim))
        # the smoother's bookkeeping before the blocks look at the window
        if new_node:
            s.node_t[j] = kf_last.t
        s.add_keyframe(t_new)
        s.set_time(X(g_new), t_new)
        s.set_time(V(g_new), t_new)
        s.set_time(B(j), t_new)

    def gravity_at(self, p_start: np.ndarray, p_mid: np.ndarray) -> np.ndarray:
        """:meth:`ImuModel.gtsam_gravity` for one interval, from a first-order model refreshed every
        200 m: exact evaluations cost a millisecond each (WGS84 geodetic conversion) and gravity is
        smooth enough (second derivative ~5e-13 s^-2 m^-1) for the linearisation error to stay below
        1e-8 m/s^2, under the batch path's refresh tolerance (1e-7 m/s^2)."""
        c = self._gravity
        if c is None or np.linalg.norm(p_mid - c[0]) > 200.0 or np.linalg.norm(p_start - c[0]) > 200.0:
            d = 50.0
            pts = p_mid + np.vstack([np.zeros(3), d * np.eye(3)])
            g = self.imu_model.frame.gravity_w(pts)
            J = (g[1:] - g[0]).T / d
            self._gravity = c = (p_mid.copy(), g[0], J)
        w = self.frame.omega_ie_w
        return c[1] + c[2] @ (p_mid - c[0]) + np.cross(w, np.cross(w, p_start))
