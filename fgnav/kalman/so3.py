"""Batched rotation helpers for the filter's hot path (plain numpy, no per-call scipy overhead).

:mod:`fgnav.transform` has the general helpers (scipy based); these are the few the filter calls
thousands of times on small batches, where a closed-form Rodrigues formula is several times faster.
"""
from __future__ import annotations

import numpy as np

from ..transform import skew


def exp_batch(theta: np.ndarray) -> np.ndarray:
    """Rotation matrices ``Exp(theta)`` of rotation vectors [rad], ``(N, 3) -> (N, 3, 3)``.

    Rodrigues' formula with Taylor series below 1e-4 rad (exact to rounding for any angle).
    """
    theta = np.asarray(theta, dtype=float)
    a2 = np.einsum("ni,ni->n", theta, theta)
    a = np.sqrt(a2)
    small = a < 1e-4
    safe = np.where(small, 1.0, a)
    s = np.where(small, 1.0 - a2 / 6.0, np.sin(safe) / safe)
    c = np.where(small, 0.5 - a2 / 24.0, (1.0 - np.cos(safe)) / np.where(small, 1.0, a2))
    K = skew(theta)
    out = s[:, None, None] * K + c[:, None, None] * (K @ K)
    out[:, 0, 0] += 1.0
    out[:, 1, 1] += 1.0
    out[:, 2, 2] += 1.0
    return out


def exp(theta: np.ndarray) -> np.ndarray:
    """``Exp(theta)`` of one rotation vector [rad], ``(3,) -> (3, 3)``."""
    return exp_batch(np.asarray(theta, float)[None])[0]


def log(R: np.ndarray) -> np.ndarray:
    """Rotation vector [rad] of one rotation matrix (angles below pi)."""
    R = np.asarray(R, dtype=float)
    c = np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0)
    a = np.arccos(c)
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if a < 1e-6:
        return w * (1.0 + a * a / 6.0)
    return w * (a / np.sin(a))


def rotation_about(axis_unit: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """``Exp(axis * angle)`` for one fixed unit axis and many angles, ``(N,) -> (N, 3, 3)``."""
    K = skew(axis_unit)
    K2 = K @ K
    angle = np.asarray(angle, float)
    return np.eye(3) + np.sin(angle)[:, None, None] * K + (1.0 - np.cos(angle))[:, None, None] * K2


def cumulative_product(D: np.ndarray) -> np.ndarray:
    """Inclusive prefix product ``G_k = D_0 D_1 ... D_k`` of ``(N, 3, 3)`` matrices.

    Hillis-Steele scan: ``ceil(log2 N)`` batched matrix products instead of ``N`` Python-level ones.
    """
    G = np.array(D, dtype=float, copy=True)
    n = len(G)
    s = 1
    while s < n:
        G[s:] = G[:-s] @ G[s:]  # the right-hand side is evaluated before the assignment
        s *= 2
    return G


def orthonormalise(R: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix to ``R`` (polar decomposition through the SVD)."""
    u, _, vt = np.linalg.svd(R)
    return u @ vt
