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
    """Whitened Jacobian factor ``|| sum_i blocks[i] dx_i - b ||^2`` on one to three keys."""
    b = np.ascontiguousarray(b, dtype=float)
    noise = unit_noise(len(b))
    if len(keys) == 1:
        return gtsam.JacobianFactor(keys[0], blocks[0], b, noise)
    if len(keys) == 2:
        return gtsam.JacobianFactor(keys[0], blocks[0], keys[1], blocks[1], b, noise)
    if len(keys) == 3:
        return gtsam.JacobianFactor(keys[0], blocks[0], keys[1], blocks[1], keys[2], blocks[2], b, noise)
    raise ValueError("jacobian_factor supports one to three keys")


def linear_container(keys, blocks, residual, values) -> gtsam.LinearContainerFactor:
    """Linear factor at linearisation point ``values`` for a whitened ``residual`` = h(x0) - z.

    ``blocks`` are the whitened Jacobians of the residual; the factor's error at ``x`` is
    ``0.5 || sum_i blocks[i] Local(x0_i, x_i) + residual ||^2``.
    """
    return gtsam.LinearContainerFactor(jacobian_factor(keys, blocks, -np.asarray(residual)), values)


def robust_weight(d, kind: str, k: float) -> np.ndarray:
    """IRLS weight ``psi(d)/d`` of a whitened residual norm ``d`` for the kernel ``kind``.

    ``"none"`` gives 1; ``"huber"`` 1 inside ``k`` and ``k/d`` beyond; ``"cauchy"`` ``1/(1+(d/k)^2)``.
    """
    d = np.asarray(d, dtype=float)
    if kind == "none":
        return np.ones_like(d)
    if kind == "huber":
        return np.where(d <= k, 1.0, k / np.maximum(d, 1e-300))
    if kind == "cauchy":
        return 1.0 / (1.0 + (d / k) ** 2)
    raise ValueError(f"unknown robust kernel {kind!r}")
