"""The textbook reference: the Kalman filter's Riccati recursion and the RTS smoother, in covariance form.

Written from the model's matrices, independently of the factor graph (:mod:`fgnav.covariance.graph`),
so that the two can check each other: predict ``P- = Phi P Phi^T + Qd``, update with the
measurements taken at the epoch one scalar at a time (Joseph form), and the RTS backward pass
``P_s,k = P_k + J_k (P_s,k+1 - P-_k+1) J_k^T`` with ``J_k = P_k Phi^T (P-_k+1)^-1``.
"""
from __future__ import annotations

import numpy as np


def kalman_rts(Phi, Qd, P0, h, r, on):
    """Filter and smoother covariances over the epochs of ``on``.

    Parameters
    ----------
    Phi, Qd : (n, n)
        One step of the discretised dynamics.
    P0 : (n, n)
        Covariance at epoch 0 before its measurements.
    h : (p, n), r : (p,)
        Measurement rows and sample variances.
    on : (N, p) bool
        Which measurements are taken at each epoch.

    Returns
    -------
    P_filter, P_smoother, gains : (N, n, n)
        ``gains[k]`` is the RTS gain ``J_k`` (zero at the last epoch).
    """
    N, n = on.shape[0], Phi.shape[0]
    Pf = np.empty((N, n, n))
    Pp = np.empty((N, n, n))
    P = P0.copy()
    eye = np.eye(n)
    for k in range(N):
        if k:
            P = Phi @ P @ Phi.T + Qd
        Pp[k] = P
        for j in np.flatnonzero(on[k]):
            hj = h[j]
            Ph = P @ hj
            K = Ph / (hj @ Ph + r[j])
            A = eye - np.outer(K, hj)
            P = A @ P @ A.T + r[j] * np.outer(K, K)
        Pf[k] = P
    Ps = np.empty_like(Pf)
    Ps[-1] = Pf[-1]
    gains = np.zeros_like(Pf)
    for k in range(N - 2, -1, -1):
        J = np.linalg.solve(Pp[k + 1], Phi @ Pf[k]).T  # P_k Phi^T (P-_k+1)^-1, P symmetric
        gains[k] = J
        Ps[k] = Pf[k] + J @ (Ps[k + 1] - Pp[k + 1]) @ J.T
    return Pf, Ps, gains
