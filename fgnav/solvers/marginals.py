"""Marginal covariances through a QR-eliminated Bayes tree.

``gtsam.Marginals`` eliminates with Cholesky on the Hessian, which squares the condition number:
on real data (a 10 Hz phone GNSS with a modelled receiver bias: absolute position known to metres,
relative motion to millimetres) it raised IndeterminantLinearSystem on a well-posed problem.  QR on
the whitened Jacobian does not square it; on problems where both work they agree to 1e-8.

All marginals in one pass (:meth:`QrMarginals.covariance` after the first call).  A query per
variable (``marginalFactor``) builds each key's shortcut to the root; here the tree is walked once
from the roots, and each clique's joint covariance (frontals F and separator S) follows from its
conditional ``R x_F + S x_S = d`` (unit noise after QR on the whitened Jacobian) and the joint of its
parent, which holds every separator key (Kaess & Dellaert, "Covariance recovery from a square root
information matrix", 2009)::

    A = R^-1 S                      (triangular solve)
    Sigma_FS = -A Sigma_SS
    Sigma_FF = R^-1 R^-T + A Sigma_SS A^T

No inverse is formed other than ``R^-1`` by a triangular solve against the identity.  Measured
against the per-variable QR marginals (largest difference over all variables, relative to the largest
entry of each matrix): 4.3e-11 on the 10 min demo (1 859 variables; 0.08 s of CPU instead of 0.34 s),
4.1e-11 on 1 h of car-s1 at 200 Hz with the odometer (11 067 variables; 0.55 s instead of 2.55 s),
4.3e-11 on the phone-GNSS-like case of ``tests/test_marginals.py`` (absolute position to metres,
relative motion to 0.1 mm, where ``gtsam.Marginals`` fails).  A clique whose result is not positive
definite (Cholesky fails), whose conditional has a non-unit noise model, or whose parent fell back, is
answered by the per-variable query instead (``fallback_keys`` lists them); none did in those cases.
"""
from __future__ import annotations

import gtsam
import numpy as np
from scipy.linalg.blas import dtrsm
from scipy.linalg.lapack import dpotrf, dpotri
from threadpoolctl import threadpool_limits


class QrMarginals:
    """Marginal covariances of a linearised graph, eliminated once with QR (COLAMD ordering).

    ``bulk=True`` (the default) computes every variable's marginal in one pass over the Bayes tree on
    the first query; ``bulk=False`` answers each query with its own ``marginalFactor`` (cheaper when
    only one or two variables are asked for).
    """

    def __init__(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, bulk: bool = True):
        lin = graph.linearize(values)
        self._tree = lin.eliminateMultifrontal(gtsam.Ordering.OrderingType.COLAMD, gtsam.EliminateQR)
        zero = values.zeroVectors()
        self._dim_of = {k: zero.at(k).shape[0] for k in values.keys()}  # each variable's tangent dimension
        self._bulk = bulk
        self._cache: dict[int, np.ndarray] | None = None
        self.fallback_keys: list[int] = []

    def covariance(self, key: int) -> np.ndarray:
        """Marginal covariance of one variable, in its tangent space."""
        if self._bulk:
            if self._cache is None:
                # the cliques are small (tens of rows): a threaded BLAS only adds wake-ups, and under load
                # (2 cores, 8 processes) it made each 9x33 triangular solve take 5 ms instead of 20 us
                with threadpool_limits(limits=1, user_api="blas"):
                    self._cache = self._all()
            cov = self._cache.get(key)
            if cov is not None:
                return cov.copy()
        return self._single(key)

    def _single(self, key: int) -> np.ndarray:
        info = self._tree.marginalFactor(key, gtsam.EliminateQR).information()
        c = np.linalg.cholesky(info)
        ci = np.linalg.solve(c, np.eye(len(info)))
        return ci.T @ ci

    def _all(self) -> dict[int, np.ndarray]:
        """Every frontal variable's marginal, top-down from the roots (see the module docstring)."""
        out: dict[int, np.ndarray] = {}
        # each entry: clique, and its parent's joint (keys, offsets, covariance) or None when unknown
        stack = [(c, None) for c in self._tree.roots()]
        while stack:
            clique, parent = stack.pop()
            joint = self._clique_joint(clique, parent)
            if joint is None:  # fallback: per-variable queries for this clique's frontals, and below
                for k in self._frontal_keys(clique, parent):
                    self.fallback_keys.append(k)
                    out[k] = self._single(k)
            else:
                keys, offs, sigma, nf = joint
                for k in keys[:nf]:
                    o, d = offs[k]
                    out[k] = sigma[o:o + d, o:o + d].copy()
            for i in range(clique.nrChildren()):
                stack.append((clique[i], joint))
        return out

    def _frontal_keys(self, clique, parent) -> list[int]:
        cond = clique.conditional()
        keys = list(cond.keys())
        nF_dim = cond.R().shape[0]
        out, dim = [], 0
        for k in keys:
            if dim >= nF_dim:
                break
            out.append(k)
            dim += self._dim_of[k]
        return out

    def _clique_joint(self, clique, parent):
        """(keys, {key: (offset, dim)}, joint covariance, number of frontal keys), or None on a failed check.

        Written for the per-clique overhead (a walk has 11 000 cliques of tens of rows): LAPACK's
        ``dpotri`` gives ``R^-1 R^-T`` in one call, ``dpotrf`` is the positive-definiteness check, the
        variables' dimensions are looked up once per graph.  On the 630 s two-foot walk (11 267 cliques)
        this pass took 1.1-1.3 s of CPU instead of 1.6 s, the covariances within 1e-9 (relative) of the
        previous version's; the agreement with the per-variable queries is ``tests/test_marginals.py``.
        """
        cond = clique.conditional()
        model = cond.get_model()
        if model is not None and not model.isUnit():
            return None
        keys = cond.keys()
        R = cond.R()
        nF_dim = R.shape[0]
        dims = self._dim_of
        offs, o, nf = {}, 0, 0
        for k in keys:
            d = dims[k]
            offs[k] = (o, d)
            o += d
            if o <= nF_dim:
                nf += 1
        rinv2, info = dpotri(R)  # R^-1 R^-T in the upper triangle (R upper: R^T R is its Cholesky form)
        if info != 0:
            return None
        sig_ff = np.triu(rinv2) + np.triu(rinv2, 1).T
        n = o
        sigma = np.empty((n, n))
        if n > nF_dim:
            if parent is None:
                return None
            _, poffs, psigma, _ = parent
            idx = np.array([i for k in keys[nf:] for i in range(poffs[k][0], poffs[k][0] + poffs[k][1])])
            sig_ss = psigma[idx[:, None], idx]
            A = dtrsm(1.0, R, cond.S())  # R^-1 S (R upper, left side)
            sig_fs = -A @ sig_ss
            sig_ff = sig_ff - sig_fs @ A.T
            sigma[:nF_dim, nF_dim:] = sig_fs
            sigma[nF_dim:, :nF_dim] = sig_fs.T
            sigma[nF_dim:, nF_dim:] = sig_ss
        sig_ff = 0.5 * (sig_ff + sig_ff.T)
        sigma[:nF_dim, :nF_dim] = sig_ff
        _, info = dpotrf(sig_ff)
        if info != 0:
            return None
        return keys, offs, sigma, nf
