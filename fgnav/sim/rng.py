"""Reproducible random streams and the random processes of the sensor error models.

Every error source draws from its own stream, derived from the run's seed and the source's *name*
(``numpy.random.SeedSequence(seed, spawn_key=(crc32(name),))`` feeding a ``PCG64``), so adding a
sensor or an error source later never changes the numbers drawn by the others.
"""
from __future__ import annotations

import zlib

import numpy as np
from scipy.signal import lfilter


def stream(seed: int, name: str) -> np.random.Generator:
    """Independent generator for the error source ``name`` of a run with ``seed``."""
    key = zlib.crc32(name.encode("utf-8"))
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(key,))))


def gauss_markov(rng: np.random.Generator, t_s, sigma, tau_s, shape=()) -> np.ndarray:
    """First-order Gauss-Markov process sampled at times ``t_s``, exact discretisation.

    ``b_0 ~ N(0, sigma^2)`` (stationary start) and ``b_{k+1} = phi_k b_k + sqrt(1 - phi_k^2) sigma w_k``
    with ``phi_k = exp(-(t_{k+1} - t_k) / tau)`` and ``w_k ~ N(0, 1)``: the exact transition of the
    continuous process ``b' = -b / tau + sqrt(2 sigma^2 / tau) w(t)`` over any (possibly uneven)
    interval, so its variance is ``sigma^2`` and its autocorrelation ``exp(-|dt| / tau)`` exactly.

    Parameters
    ----------
    rng : numpy.random.Generator
    t_s : (N,) array
        Increasing sample times [s].
    sigma : float or array broadcastable to ``shape``
        Stationary standard deviation (any unit).
    tau_s : float
        Correlation time [s] (``inf`` gives a random constant).
    shape : tuple
        Shape of each sample (e.g. ``(3,)`` for three independent axes).

    Returns
    -------
    ndarray, shape ``(N,) + shape``
    """
    t_s = np.asarray(t_s, float)
    n = len(t_s)
    sigma = np.broadcast_to(np.asarray(sigma, float), shape)
    w = rng.standard_normal((n,) + tuple(shape))
    out = np.empty_like(w)
    out[0] = sigma * w[0]
    if n == 1:
        return out
    dt = np.diff(t_s)
    if not np.isfinite(tau_s):
        out[1:] = out[0]
        return out
    phi = np.exp(-dt / tau_s)
    q = np.sqrt(-np.expm1(-2.0 * dt / tau_s))  # sqrt(1 - phi^2), accurate for dt << tau
    if np.allclose(dt, dt[0], rtol=1e-9, atol=0.0):
        # uniform steps: a one-pole filter along the time axis
        p = float(phi[0])
        x = w[1:] * q[0]
        zi = (p * w[0])[None, ...] if np.ndim(w[0]) else np.array([p * w[0]])
        unit = lfilter([1.0], [1.0, -p], x, axis=0, zi=zi)[0]
        out[1:] = sigma * unit
        return out
    unit = np.empty_like(w)
    unit[0] = w[0]
    for k in range(1, n):  # uneven steps (e.g. GNSS epochs): a short explicit recursion
        unit[k] = phi[k - 1] * unit[k - 1] + q[k - 1] * w[k]
    return sigma * unit


def random_walk(rng: np.random.Generator, t_s, density, shape=()) -> np.ndarray:
    """Random walk starting at 0: increments ``N(0, density^2 * dt)`` (``density`` in unit/sqrt(s))."""
    t_s = np.asarray(t_s, float)
    w = rng.standard_normal((len(t_s),) + tuple(shape))
    w[0] = 0.0
    dt = np.concatenate([[0.0], np.diff(t_s)]).reshape((-1,) + (1,) * len(shape))
    return np.cumsum(w * np.sqrt(dt), axis=0) * np.broadcast_to(np.asarray(density, float), shape)
