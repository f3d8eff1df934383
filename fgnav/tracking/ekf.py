"""S3's estimator: an extended Kalman filter with asynchronous camera and lidar updates.

At every epoch of :class:`~fgnav.tracking.measurements.TargetMeasurements` the state is predicted
with the motion model, then updated with the camera ground point and/or the lidar's range, bearing and
range rate (sequentially, in that order).  A lidar reading whose normalised innovation squared exceeds
the chi-square 99.9 % point is rejected (clutter); camera points are never gated.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from .measurements import TargetMeasurements, initial_state
from .models import LidarMeasurementModel, wrap


@dataclass
class TrackEstimate:
    """States ``x`` (K, d) and covariances ``P`` (K, d, d) at the measurement epochs ``t_s``."""

    t_s: np.ndarray
    x: np.ndarray
    P: np.ndarray
    model: object
    method: str
    stats: dict

    def position(self):
        return self.model.position(self.x)

    def velocity(self):
        return self.model.velocity(self.x)


def _update(x, P, r, H, R):
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T
    x = x - K @ r
    IKH = np.eye(len(x)) - K @ H
    P = IKH @ P @ IKH.T + K @ R @ K.T  # Joseph form
    return x, 0.5 * (P + P.T), float(r @ np.linalg.solve(S, r))


def run_ekf(model, m: TargetMeasurements, gate_prob: float = 0.999) -> TrackEstimate:
    """Forward EKF over all epochs; returns the filtered states and covariances."""
    lid = LidarMeasurementModel()
    x, P = initial_state(model, m)
    X = np.empty((m.K, model.dim))
    PP = np.empty((m.K, model.dim, model.dim))
    cam_at = {int(k): i for i, k in enumerate(m.cam_k)}
    lid_at = {int(k): i for i, k in enumerate(m.lid_k)}
    rejected = 0
    for k in range(m.K):
        if k > 0:
            dt = m.t_s[k] - m.t_s[k - 1]
            F = model.F(x, dt)
            Q = model.Q(x, dt)
            x = model.predict(x, dt)
            P = F @ P @ F.T + Q
        if k in cam_at:
            i = cam_at[k]
            H = np.zeros((2, model.dim))
            H[:, :2] = np.eye(2)
            x, P, _ = _update(x, P, model.position(x) - m.cam_z_w[i], H, m.cam_R_w[i])
        if k in lid_at:
            i = lid_at[k]
            z = m.lid_z[i]
            rows = np.isfinite(z)
            p, v = model.position(x), model.velocity(x)
            h = lid.predict(p, v, m.lid_l_w[i], m.lid_psi[i], m.lid_vl_w[i])
            Jp, Jv = lid.jacobians(p, v, m.lid_l_w[i], m.lid_psi[i], m.lid_vl_w[i])
            H = np.zeros((3, model.dim))
            H[:, :2] = Jp
            H += Jv @ model.dvelocity(x)
            r = h - z
            r[1] = wrap(r[1])
            R = np.diag(m.lid_sigma**2)
            r, H, R = r[rows], H[rows], R[np.ix_(rows, rows)]
            S = H @ P @ H.T + R
            nis = float(r @ np.linalg.solve(S, r))
            if nis <= stats.chi2.ppf(gate_prob, int(rows.sum())):
                x, P, _ = _update(x, P, r, H, R)
            else:
                rejected += 1
        for a in model.angle_rows:
            x[a] = wrap(x[a])
        X[k], PP[k] = x, P
    return TrackEstimate(m.t_s.copy(), X, PP, model, "ekf", {"lidar_rejected": rejected})
