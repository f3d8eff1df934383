"""Pressure depth as a sensor block: one linearised factor per depth epoch (Huber-weighted, 5 sigma).

The model (:mod:`fgnav.sensors.depth`) is smooth and nearly linear; its factor is a ``JacobianFactor``
in a ``LinearContainerFactor`` rebuilt by the outer loop, like the GNSS factors.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import X

from ..sensors.depth import DepthModel
from .blocks import SensorBlock
from .keyframes import index_of
from .linear import linear_container, robust_weight

#: Huber threshold on whitened depth residuals [sigmas]
HUBER_K = 5.0


@dataclass(frozen=True)
class DepthKalmanView:
    """What the Kalman baselines use of the depth sensor: the model, the epochs' keyframes ``kf``, depths
    ``z`` [m] and sigmas [m], the frame, and the robust kernel (always Huber here)."""

    model: DepthModel
    kf: np.ndarray
    z: np.ndarray
    sigma: np.ndarray
    frame: object
    robust: str = "huber"


class DepthBlock(SensorBlock):
    """Depth below a datum (AUV pressure sensor)."""

    name = "depth"

    def __init__(self, rec, options):
        st = rec.streams["depth"]
        keep = (st.t_s >= rec.t_start_s) & (st.t_s <= rec.t_end_s)
        self.t_s, self.z, self.sigma = st.t_s[keep], st.depth_m[keep], st.sigma_m[keep]
        self.model = DepthModel(st.lever_b, st.datum_h_m)
        self.frame = rec.frame
        self.weights = np.ones(len(self.t_s))

    def required_epochs(self) -> np.ndarray:
        return self.t_s

    def attach(self, ctx) -> None:
        super().attach(ctx)
        self.kf = index_of(ctx.t_kf, self.t_s)

    def kalman_view(self) -> DepthKalmanView:
        """The depth epochs for the Kalman baselines (:mod:`fgnav.kalman.aiding`)."""
        return DepthKalmanView(self.model, self.kf, self.z, self.sigma, self.frame)

    def _eval(self, values, rows):
        poses = [values.atPose3(X(int(i))) for i in self.kf[rows]]
        R = np.array([q.rotation().matrix() for q in poses]).reshape(-1, 3, 3)
        p = np.array([q.translation() for q in poses]).reshape(-1, 3)
        r = self.model.residual(R, p, self.z[rows], self.frame)
        Jr, Jp = self.model.jacobians(R, p, self.frame)
        return r, np.hstack([Jr, Jp])

    def linearized_factors(self, values, i0: int, i1: int) -> list:
        rows = np.flatnonzero((self.kf >= i0) & (self.kf <= i1))
        if not len(rows):
            return []
        r, J = self._eval(values, rows)
        g = np.sqrt(self.weights[rows]) / self.sigma[rows]
        return [linear_container([X(int(self.kf[k]))], [J[n][None, :] * g[n]], np.array([r[n] * g[n]]), values)
                for n, k in enumerate(rows)]

    def update_weights(self, values) -> float:
        rows = np.arange(len(self.t_s))
        r, _ = self._eval(values, rows)
        w = robust_weight(np.abs(r) / self.sigma, "huber", HUBER_K)
        change = float(np.max(np.abs(w - self.weights))) if len(w) else 0.0
        self.weights = w
        return change

    def linearization_point(self, values):
        """Sensor positions in depth sigmas (what relinearising changes)."""
        poses = [values.atPose3(X(int(i))) for i in self.kf]
        a = np.array([q.translation() + q.rotation().matrix() @ self.model.lever_b for q in poses]).reshape(-1, 3)
        return a / float(np.min(self.sigma))

    def factor_counts(self) -> dict[str, int]:
        return {"depth": len(self.t_s)}

    def tables(self, values, marginals) -> dict[str, pd.DataFrame]:
        r, _ = self._eval(values, np.arange(len(self.t_s)))
        return {"depth_residuals": pd.DataFrame({"t_s": self.t_s, "sensor": "depth", "residual_m": r,
                                                 "residual_sigma": r / self.sigma, "weight": self.weights})}
