"""Actual-error covariance of an estimator whose assumed noise differs from the true one.

Covariance (sensitivity) analysis with a truth model and a filter model (Gelb, *Applied Optimal
Estimation*, 1974, ch. 7; Maybeck, *Stochastic Models, Estimation and Control* vol. 1, 1979, ch. 6):
the least-squares estimator weights its rows with the *assumed* noise, so with the whitened Jacobian
``J`` its own covariance is ``P = (J^T J)^-1``.  When the true noise of the whitened rows has
covariance ``S`` (``S = diag((sigma_true / sigma_assumed)^2)`` for white true noise), the estimate
``dx = P J^T r`` has the *actual* covariance::

    P_actual = P J^T S J P = P - P J_d^T (I - S_d) J_d P

where ``d`` are the rows whose true noise differs (all others have ``S = I``).  A known error
*signal* ``u_d`` on those rows (the same in every run, e.g. the lateral slip a simulated car makes on
its route) adds the deterministic bias ``b = P J_d^T u_d / sigma_assumed``, and the mean squared error
is ``P_actual + b b^T``.

Only the diagonal blocks of the keyframe states are wanted.  ``H = J^T J`` is assembled sparse from
the linearised graph, scaled to unit diagonal and factorised once (``scipy.sparse.linalg.splu``, the
fill-reducing ``MMD_AT_PLUS_A`` ordering of a symmetric matrix); ``W = P J_d^T`` is solved for
``CHUNK`` rows ``d`` at a time and only its keyframe rows are kept, so memory stays at
``n x CHUNK``.  The equilibration is there because positions (m), attitude (rad) and biases (m/s^2)
make ``H``'s diagonal span many decades; the relative change of the diagonal blocks that this
correction makes is checked against a dense inverse in ``tests/test_covariance.py``.
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ..errors import SolveError

#: right-hand sides per sparse solve: W is n x CHUNK doubles (10 000 x 256 = 20 MB)
CHUNK = 256


@dataclass
class Rows:
    """Whitened rows ``d`` of the estimator (assumed noise) whose true noise differs.

    ``A`` (m, n) sparse: the rows of ``J`` in the column layout of :class:`System`; ``s`` (m,): the
    true variance over the assumed one, per row (0: the row is exact); ``u`` (m,) or None: a known
    error signal on those rows, already divided by the assumed sigma.
    """

    A: sp.csr_matrix
    s: np.ndarray
    u: np.ndarray | None = None


class System:
    """``H = J^T J`` of a linearised graph as a sparse matrix, with the column of every variable.

    Parameters
    ----------
    lin : gtsam.GaussianFactorGraph
        Whitened (unit-noise) factors, as ``NonlinearFactorGraph.linearize`` gives them.
    values : gtsam.Values
        The linearisation point (gives the variables and their dimensions).
    """

    def __init__(self, lin: gtsam.GaussianFactorGraph, values: gtsam.Values):
        dims = values.zeroVectors()
        self.offset: dict[int, tuple[int, int]] = {}
        o = 0
        for k in values.keys():
            d = dims.at(k).shape[0]
            self.offset[k] = (o, d)
            o += d
        self.n = o
        rows, cols, vals = [], [], []
        for i in range(lin.size()):
            f = lin.at(i)
            if f is None:
                continue
            if isinstance(f, gtsam.JacobianFactor) and f.isConstrained():
                raise SolveError("the actual-error covariance needs unconstrained factors; a factor has a constrained (sigma 0) row")
            info = np.asarray(f.information())
            idx = np.concatenate([np.arange(self.offset[k][0], sum(self.offset[k])) for k in f.keys()])
            rows.append(np.repeat(idx, len(idx)))
            cols.append(np.tile(idx, len(idx)))
            vals.append(info.ravel())
        self.H = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(self.n, self.n))

    def columns(self, key: int) -> np.ndarray:
        o, d = self.offset[key]
        return np.arange(o, o + d)

    def factor_rows(self, factors, rows_of_factor: list[int]) -> sp.csr_matrix:
        """The given rows of each of ``factors`` (linearised, whitened), as one sparse (m, n) matrix."""
        data, ri, ci = [], [], []
        m = 0
        for f in factors:
            A, _ = f.jacobian()
            idx = np.concatenate([self.columns(k) for k in f.keys()])
            for r in rows_of_factor:
                data.append(A[r])
                ri.append(np.full(len(idx), m))
                ci.append(idx)
                m += 1
        return sp.csr_matrix((np.concatenate(data), (np.concatenate(ri), np.concatenate(ci))), shape=(m, self.n))


def correction_blocks(system: System, rows: Rows, blocks: np.ndarray, chunk: int = CHUNK):
    """``(C, b)``: per block of columns ``blocks`` (K, q), ``C_k = [P J_d^T (I - S_d) J_d P]_kk`` (K, q, q)
    and the bias ``b_k = [P J_d^T u_d]_k`` (K, q) (zeros without a signal).

    ``P_actual_kk = P_kk - C_k`` and the mean squared error is ``P_actual_kk + b_k b_k^T``.
    """
    H = system.H
    dinv = 1.0 / np.sqrt(H.diagonal())
    if not np.all(np.isfinite(dinv)):
        raise SolveError("the actual-error covariance: a variable has no information (zero diagonal)")
    D = sp.diags(dinv)
    lu = splu((D @ H @ D).tocsc(), permc_spec="MMD_AT_PLUS_A")
    K, q = blocks.shape
    C = np.zeros((K, q, q))
    At = (rows.A @ D).T.tocsc()  # scaled J_d^T: W = D (D H D)^-1 D J_d^T
    flat = blocks.ravel()
    w = 1.0 - rows.s
    for c0 in range(0, At.shape[1], chunk):
        c1 = min(c0 + chunk, At.shape[1])
        Wc = (lu.solve(At[:, c0:c1].toarray()) * dinv[:, None])[flat].reshape(K, q, c1 - c0)
        C += np.einsum("kim,m,kjm->kij", Wc, w[c0:c1], Wc, optimize=True)
    b = np.zeros((K, q))
    if rows.u is not None:
        b = (lu.solve(At @ rows.u) * dinv)[flat].reshape(K, q)
    return C, b
