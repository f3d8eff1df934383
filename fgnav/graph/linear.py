"""Linear factors built from GTSAM primitives, and robust weights.

Two kinds of measurement enter the graph through ``gtsam.JacobianFactor`` wrapped in a
``gtsam.LinearContainerFactor`` (evaluated in C++, no Python callback inside the optimiser):

- models that are exactly linear in the state, such as the Gauss-Markov bias processes: built once;
- models whose only non-linearity is small and smooth (a lever arm rotated by the attitude): built at
  the current estimate and rebuilt between optimiser runs until the linearisation point stops
  moving ("outer relinearisation").  At convergence the solution is a stationary point of the
  exact non-linear cost, and the marginals use the final Jacobians.  This replaces a Python
  ``CustomFactor``, measured 30-50x slower inside the optimiser on this machine.
"""
from __future__ import annotations

import gtsam
import numpy as np

_UNIT = {}


def unit_noise(dim: int):
    """Unit noise model of dimension ``dim`` (cached)."""
    m = _UNIT.get(dim)
    if m is None:
        m = _UNIT[dim] = gtsam.noiseModel.Unit.Create(dim)
    return m


def jacobian_factor(keys, blocks, b) -> gtsam.JacobianFactor:
    """Whitened Jacobian factor ``|| sum_i blocks[i] dx_i - b ||^2`` on any number of keys."""
    b = np.ascontiguousarray(b, dtype=float)
    noise = unit_noise(len(b))
    if len(keys) == 1:
        return gtsam.JacobianFactor(keys[0], blocks[0], b, noise)
    if len(keys) == 2:
        return gtsam.JacobianFactor(keys[0], blocks[0], keys[1], blocks[1], b, noise)
    if len(keys) == 3:
        return gtsam.JacobianFactor(keys[0], blocks[0], keys[1], blocks[1], keys[2], blocks[2], b, noise)
    if len(keys) > 3:
        return _jacobian_factor_many(keys, blocks, b)
    raise ValueError("jacobian_factor needs at least one key")


#: symbol character of the auxiliary variables eliminated by :func:`_jacobian_factor_many`
_AUX_CHR = "~"


def _jacobian_factor_many(keys, blocks, b) -> gtsam.JacobianFactor:
    """Jacobian factor on four or more keys (GTSAM's Python constructors stop at three).

    The sum is chained through auxiliary variables held by hard constraints,
    ``z_0 = A_0 x_0 + A_1 x_1``, ``z_j = z_{j-1} + A_{j+1} x_{j+1}``, and the last factor
    ``z + A_{n-2} x_{n-2} + A_{n-1} x_{n-1} - b`` has unit noise; eliminating the ``z`` (QR with
    constrained rows) leaves exactly ``|| sum_i A_i x_i - b ||^2`` on the original keys (tested to
    round-off).  It costs about 0.1 ms per factor.
    """
    m = len(b)
    eye = np.eye(m)
    con = gtsam.noiseModel.Constrained.All(m)
    aux = [gtsam.symbol(_AUX_CHR, j) for j in range(len(keys) - 3)]
    g = gtsam.GaussianFactorGraph()
    g.add(gtsam.JacobianFactor(aux[0], -eye, keys[0], blocks[0], keys[1], blocks[1], np.zeros(m), con))
    for j in range(1, len(aux)):
        g.add(gtsam.JacobianFactor(aux[j], -eye, aux[j - 1], eye, keys[j + 1], blocks[j + 1], np.zeros(m), con))
    g.add(gtsam.JacobianFactor(aux[-1], eye, keys[-2], blocks[-2], keys[-1], blocks[-1], b, unit_noise(m)))
    _, rest = g.eliminatePartialSequential(gtsam.Ordering(aux), gtsam.EliminateQR)
    return gtsam.JacobianFactor(rest.at(0))


def linear_container(keys, blocks, residual, values) -> gtsam.LinearContainerFactor:
    """Linear factor at linearisation point ``values`` for a whitened ``residual`` = h(x0) - z.

    ``blocks`` are the whitened Jacobians of the residual; the factor's error at ``x`` is
    ``0.5 || sum_i blocks[i] Local(x0_i, x_i) + residual ||^2``.
    """
    return gtsam.LinearContainerFactor(jacobian_factor(keys, blocks, -np.asarray(residual)), values)


#: robust kernels known to :func:`robust_weight`
ROBUST_KERNELS = ("none", "huber", "cauchy", "tukey", "gm")


def robust_weight(d, kind: str, k: float) -> np.ndarray:
    """IRLS weight ``psi(d)/d`` of a whitened residual norm ``d`` for the kernel ``kind``.

    ``"none"`` gives 1; ``"huber"`` 1 inside ``k`` and ``k/d`` beyond; ``"cauchy"`` ``1/(1+(d/k)^2)``;
    ``"tukey"`` (biweight) ``(1-(d/k)^2)^2`` inside ``k`` and 0 beyond; ``"gm"`` (Geman-McClure)
    ``(k^2/(k^2+d^2))^2``.  Huber is convex; Cauchy, Tukey and Geman-McClure redescend (an outlier far
    enough out gets almost no weight) and need a good start or graduated non-convexity
    (:class:`fgnav.graph.robust.RobustKernel`).
    """
    d = np.asarray(d, dtype=float)
    if kind == "none":
        return np.ones_like(d)
    if kind == "huber":
        return np.where(d <= k, 1.0, k / np.maximum(d, 1e-300))
    if kind == "cauchy":
        return 1.0 / (1.0 + (d / k) ** 2)
    if kind == "tukey":
        return np.where(d < k, (1.0 - np.minimum(d / k, 1.0) ** 2) ** 2, 0.0)
    if kind == "gm":
        return (k * k / (k * k + d * d)) ** 2
    raise ValueError(f"unknown robust kernel {kind!r}; known: {', '.join(ROBUST_KERNELS)}")
