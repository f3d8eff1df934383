"""Pieces of an inertial backbone that need no problem: the IMU bias process as exactly linear factors
and the longest IMU gap bridged -- shared by the primary IMU's backbone (:mod:`fgnav.graph.problem`),
the online smoother's and a second IMU's (:mod:`fgnav.graph.second_imu_block`).
"""
from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import M

from .linear import linear_container

#: longest IMU gap the preintegration bridges by holding the next sample [s]
MAX_IMU_GAP_S = 1.0


def _zero_bias_values(keys) -> gtsam.Values:
    lin = gtsam.Values()
    for k in keys:
        lin.insert(k, gtsam.imuBias.ConstantBias())
    return lin


def bias_prior_factors(bias_proc, use_M: bool, key_first: int, key_on: int | None = None) -> list:
    """Priors of the IMU bias at its first node (and of the turn-on part ``M(0)`` when Gauss-Markov).

    The first node's deviation from the turn-on mean (Gauss-Markov) or the bias itself (random walk)
    has the process sigma; ``M(0)`` has the turn-on sigma.  Exactly linear factors.  ``key_on``: the
    turn-on key of another IMU's bias (default ``M(0)``).
    """
    bp = bias_proc
    mk = M(0) if key_on is None else key_on
    gm = bp.is_gauss_markov.astype(float)
    s_first = np.where(bp.is_gauss_markov, bp.sigma, bp.sigma0)
    if use_M:
        lin = _zero_bias_values([key_first, mk])
        return [linear_container([key_first, mk], [np.diag(1 / s_first), np.diag(-gm / s_first)], np.zeros(6), lin),
                linear_container([mk], [np.diag(1 / bp.sigma0)], np.zeros(6), lin)]
    return [linear_container([key_first], [np.diag(1 / s_first)], np.zeros(6), _zero_bias_values([key_first]))]


def bias_process_factor(bias_proc, use_M: bool, dt_s: float, key_prev: int, key_next: int, key_on: int | None = None):
    """The bias process between two nodes ``dt_s`` apart: ``B_next - phi B_prev - (1 - phi) M = w``.

    Exactly linear (a ``JacobianFactor`` in a ``LinearContainerFactor``); ``M(0)`` (or ``key_on``)
    enters for the Gauss-Markov components only.
    """
    bp = bias_proc
    gm = bp.is_gauss_markov.astype(float)
    phi, sw = bp.transition(float(dt_s))
    keys = [key_next, key_prev]
    blocks = [np.diag(1 / sw), np.diag(-phi / sw)]
    if use_M:
        keys.append(M(0) if key_on is None else key_on)
        blocks.append(np.diag(-(1 - phi) * gm / sw))
    return linear_container(keys, blocks, np.zeros(6), _zero_bias_values(keys))
