"""Exact discretisation of ``dx = F x dt + G dw`` (Van Loan) and the steady state of filter and smoother.

Van Loan (1978): with ``M = [[-F, Qc], [0, F^T]] dt`` and ``E = expm(M)``, the transition matrix is
``Phi = E[n:, n:]^T`` and the discrete process covariance ``Qd = Phi E[:n, n:]``, exact for any step
(no ``Qc dt`` approximation).  ``scipy.linalg.expm`` does the matrix exponential.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm, solve_discrete_are, solve_discrete_lyapunov


def van_loan(F: np.ndarray, Qc: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Qd)`` over a step ``dt_s`` for continuous dynamics ``F`` and noise intensity ``Qc = G Qw G^T``."""
    n = F.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = Qc
    M[n:, n:] = F.T
    E = expm(M * dt_s)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T)


def steady_state(Phi: np.ndarray, Qd: np.ndarray, H: np.ndarray, R: np.ndarray):
    """Steady covariances of a time-invariant system measured every step: ``(P_prior, P_filter, P_smoother)``.

    ``P_prior`` solves the discrete algebraic Riccati equation (``scipy.linalg.solve_discrete_are``),
    ``P_filter = P_prior - P_prior H^T (H P_prior H^T + R)^-1 H P_prior``; the RTS smoother's fixed point
    ``P_s = P_f + J (P_s - P_prior) J^T`` with ``J = P_f Phi^T P_prior^-1`` is a Stein equation
    (``solve_discrete_lyapunov``).  Returns None when no steady state exists (not detectable or
    stabilisable, or a state that the data determine exactly in the limit: the solvers fail then).
    """
    try:
        Pp = solve_discrete_are(Phi.T, H.T, Qd, R)
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not np.all(np.isfinite(Pp)):
        return None
    Pp = 0.5 * (Pp + Pp.T)
    S = H @ Pp @ H.T + R
    K = Pp @ H.T @ np.linalg.inv(S)
    Pf = Pp - K @ S @ K.T
    Pf = 0.5 * (Pf + Pf.T)
    try:
        J = Pf @ Phi.T @ np.linalg.inv(Pp)
        Ps = solve_discrete_lyapunov(J, Pf - J @ Pp @ J.T)
    except (np.linalg.LinAlgError, ValueError):
        return Pp, Pf, None
    return Pp, Pf, 0.5 * (Ps + Ps.T)
