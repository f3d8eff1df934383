"""Marginal covariances through a QR-eliminated Bayes tree.

``gtsam.Marginals`` eliminates with Cholesky on the Hessian, which squares the condition number:
on real data (a 10 Hz phone GNSS with a modelled receiver bias: absolute position known to metres,
relative motion to millimetres) it raised IndeterminantLinearSystem on a well-posed problem.  QR on
the whitened Jacobian does not square it; on problems where both work they agree to 1e-8.
"""
from __future__ import annotations

import gtsam
import numpy as np


class QrMarginals:
    """Marginal covariances of a linearised graph, eliminated once with QR (COLAMD ordering)."""

    def __init__(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values):
        lin = graph.linearize(values)
        self._tree = lin.eliminateMultifrontal(gtsam.Ordering.OrderingType.COLAMD, gtsam.EliminateQR)

    def covariance(self, key: int) -> np.ndarray:
        """Marginal covariance of one variable, in its tangent space."""
        info = self._tree.marginalFactor(key, gtsam.EliminateQR).information()
        c = np.linalg.cholesky(info)
        ci = np.linalg.solve(c, np.eye(len(info)))
        return ci.T @ ci
