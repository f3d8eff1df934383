"""Factor-graph smoother of a target track (CV or CTRV), with marginal covariances.

Variables: ``T(k)`` the target state at epoch ``k`` (a vector, see :mod:`fgnav.tracking.models`).

Factors, all ``JacobianFactor``s in ``LinearContainerFactor``s (C++ inside the optimiser, see
:mod:`fgnav.graph.linear`):

- the prior of the first epoch (the same as the EKF's);
- motion: ``x_{k+1} - f(x_k, dt)`` whitened by the process noise ``Q_k`` -- exactly linear for CV
  (built once), linearised and rebuilt by the outer loop for CTRV;
- camera ground point: ``p_k - z`` whitened by its back-projected covariance (exactly linear, built once);
- lidar range, bearing, range rate: linearised, rebuilt by the outer loop, with IRLS Huber weights.

The outer loop (LM on the linearised graph, relinearise, refresh the weights) stops when no state moves
by more than ``tol_sigma`` of its own measurement-level scale; at convergence the estimate is a
stationary point of the exact non-linear cost, and the marginals come from QR on the final Jacobians.
Initial values: the EKF's filtered track.
"""
from __future__ import annotations

import time

import gtsam
import numpy as np

from ..graph.linear import linear_container, robust_weight
from ..solvers.marginals import QrMarginals
from .ekf import TrackEstimate, run_ekf
from .measurements import TargetMeasurements, initial_state
from .models import LidarMeasurementModel, wrap


def T(k: int) -> int:
    """Key of the target state at epoch ``k``."""
    return gtsam.symbol("t", int(k))


def _whitener(C):
    """``W`` with ``W^T W = C^-1`` (``W = L^-1``, ``C = L L^T``)."""
    L = np.linalg.cholesky(C)
    return np.linalg.solve(L, np.eye(len(C)))


class TargetSmoother:
    """Batch smoother of one target's track.

    Parameters
    ----------
    model : CVModel or CTRVModel
    meas : TargetMeasurements
    robust_threshold : float
        Huber threshold on the whitened lidar residual norm [sigmas].
    """

    def __init__(self, model, meas: TargetMeasurements, robust_threshold: float = 3.0,
                 max_outer: int = 20, tol_sigma: float = 1e-4):
        self.model = model
        self.m = meas
        self.robust_threshold = robust_threshold
        self.max_outer = max_outer
        self.tol_sigma = tol_sigma
        self.lidar = LidarMeasurementModel()
        self.w_lidar = np.ones(len(meas.lid_k))
        self._zero = gtsam.Values()
        for k in range(meas.K):
            self._zero.insert(T(k), np.zeros(model.dim))
        self._static = self._static_factors()

    # ------------------------------------------------------------------ factors
    def _static_factors(self) -> list:
        m, d = self.m, self.model.dim
        x0, P0 = initial_state(self.model, m)
        W0 = _whitener(P0)
        out = [linear_container([T(0)], [W0], -W0 @ x0, self._zero)]
        H = np.zeros((2, d))
        H[:, :2] = np.eye(2)
        for i, k in enumerate(m.cam_k):
            W = _whitener(m.cam_R_w[i])
            out.append(linear_container([T(k)], [W @ H], -W @ m.cam_z_w[i], self._zero))
        if self.model.name == "cv":  # exactly linear motion: built once
            for k in range(m.K - 1):
                dt = m.t_s[k + 1] - m.t_s[k]
                W = _whitener(self.model.Q(None, dt))
                F = self.model.F(None, dt)
                out.append(linear_container([T(k + 1), T(k)], [W, -W @ F], np.zeros(d), self._zero))
        return out

    def _values(self, X) -> gtsam.Values:
        v = gtsam.Values()
        for k, x in enumerate(X):
            v.insert(T(k), np.asarray(x, float))
        return v

    def lidar_residuals(self, X):
        """Whitened lidar residuals (Ml, 3) (0 where absent), Jacobians w.r.t. the state (Ml, 3, d), rows."""
        m, mod = self.m, self.model
        n = len(m.lid_k)
        r = np.zeros((n, 3))
        J = np.zeros((n, 3, mod.dim))
        rows = np.isfinite(m.lid_z)
        for i, k in enumerate(m.lid_k):
            x = X[k]
            p, v = mod.position(x), mod.velocity(x)
            h = self.lidar.predict(p, v, m.lid_l_w[i], m.lid_psi[i], m.lid_vl_w[i])
            Jp, Jv = self.lidar.jacobians(p, v, m.lid_l_w[i], m.lid_psi[i], m.lid_vl_w[i])
            e = h - np.where(rows[i], m.lid_z[i], h)
            e[1] = wrap(e[1])
            r[i] = e / m.lid_sigma
            Ji = Jv @ mod.dvelocity(x)
            Ji[:, :2] += Jp
            J[i] = Ji / m.lid_sigma[:, None]
        return r, J, rows

    def linearized_factors(self, X, values) -> list:
        m, mod = self.m, self.model
        out = []
        r, J, rows = self.lidar_residuals(X)
        for i, k in enumerate(m.lid_k):
            sw = np.sqrt(self.w_lidar[i])
            rr = rows[i]
            out.append(linear_container([T(k)], [J[i][rr] * sw], r[i][rr] * sw, values))
        if mod.name != "cv":
            for k in range(m.K - 1):
                dt = m.t_s[k + 1] - m.t_s[k]
                W = _whitener(mod.Q(X[k], dt))
                e = X[k + 1] - mod.predict(X[k], dt)
                for a in mod.angle_rows:
                    e[a] = wrap(e[a])
                out.append(linear_container([T(k + 1), T(k)], [W, -W @ mod.F(X[k], dt)], W @ e, values))
        return out

    def update_weights(self, X) -> float:
        r, _, rows = self.lidar_residuals(X)
        w = robust_weight(np.linalg.norm(np.where(rows, r, 0.0), axis=1), "huber", self.robust_threshold)
        change = float(np.max(np.abs(w - self.w_lidar))) if len(w) else 0.0
        self.w_lidar = w
        return change

    def graph(self, X) -> gtsam.NonlinearFactorGraph:
        values = self._values(X)
        g = gtsam.NonlinearFactorGraph()
        for f in self._static:
            g.add(f)
        for f in self.linearized_factors(X, values):
            g.add(f)
        return g

    # ------------------------------------------------------------------ solve
    def solve(self, initial: TrackEstimate | None = None, marginals: bool = True) -> TrackEstimate:
        t0 = time.perf_counter()
        init = initial if initial is not None else run_ekf(self.model, self.m)
        X = init.x.copy()
        scale = np.sqrt(np.maximum(np.einsum("kii->ki", init.P), 1e-12))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(50)
        params.setRelativeErrorTol(1e-10)
        outer = 0
        self.update_weights(X)
        for outer in range(1, self.max_outer + 1):  # noqa: B007 - the count is reported after the loop
            g = self.graph(X)
            res = gtsam.LevenbergMarquardtOptimizer(g, self._values(X), params).optimize()
            Xn = np.array([res.atVector(T(k)) for k in range(self.m.K)])
            for a in self.model.angle_rows:
                Xn[:, a] = wrap(Xn[:, a])
            dx = Xn - X
            for a in self.model.angle_rows:
                dx[:, a] = wrap(dx[:, a])
            X = Xn
            dw = self.update_weights(X)
            if np.max(np.abs(dx) / scale) < self.tol_sigma and dw < 1e-4:
                break
        g = self.graph(X)
        P = None
        if marginals:
            mg = QrMarginals(g, self._values(X))
            P = np.array([mg.covariance(T(k)) for k in range(self.m.K)])
        return TrackEstimate(self.m.t_s.copy(), X, P, self.model, "smoother",
                             {"outer_iterations": outer, "seconds": time.perf_counter() - t0,
                              "error": float(g.error(self._values(X))),
                              "lidar_downweighted": int((self.w_lidar < 1).sum())})
