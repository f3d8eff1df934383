"""Ideal (error-free) strapdown IMU output, exact with respect to fgnav's Earth model.

Instantaneous values in the body frame (FLU), with ``R = R_nb`` and ENU vectors::

    omega_ib^b = omega_nb^b + R^T (omega_ie^n + omega_en^n)
    f^b        = R^T ( dv_n/dt + (2 omega_ie^n + omega_en^n) x v_n - g_n(lat, h) )

``omega_en^n = [-v_N/(M+h), v_E/(N+h), v_E tan(lat)/(N+h)]`` is the transport rate,
``omega_ie^n`` the Earth rate (:func:`fgnav.earth.earth_rate_n`) and ``g_n`` normal gravity
including the centrifugal term (:func:`fgnav.earth.gravity_n`).  ``omega_nb^b`` comes from the
analytic Euler-angle rates of the trajectory.

A sample at ``t_k`` holds the *mean* of these over ``(t_k - dt, t_k]`` (Gauss-Legendre quadrature,
exact for polynomials of degree ``2 n - 1`` in time), the convention of fgnav's ``imu.csv``.
"""
from __future__ import annotations

import numpy as np

from ..earth import earth_rate_n, gravity_n, radii_of_curvature
from .trajectory import Kinematics, Trajectory


def _rotate_to_body(R_nb, x_n):
    return np.einsum("nji,nj->ni", R_nb, x_n)


def transport_rate_n(lat_rad, h_m, v_n) -> np.ndarray:
    """Rate of the local-level frame relative to the Earth, ENU axes [rad/s], shape (N, 3)."""
    m, n = radii_of_curvature(np.degrees(lat_rad))
    return np.stack([-v_n[:, 1] / (m + h_m), v_n[:, 0] / (n + h_m), v_n[:, 0] * np.tan(lat_rad) / (n + h_m)], axis=-1)


def body_rates(kin: Kinematics) -> dict[str, np.ndarray]:
    """Instantaneous inertial quantities of the body, shape (N, 3) each.

    Returns
    -------
    dict
        ``omega_ib_b`` (gyro, rad/s), ``f_b`` (specific force, m/s^2), ``omega_eb_b`` (body rate
        relative to the Earth, rad/s), all in body axes (FLU); ``R_nb`` (N, 3, 3).
    """
    lat_deg = kin.lat_deg
    R = kin.R_nb
    w_ie = earth_rate_n(lat_deg)
    w_en = transport_rate_n(kin.lat_rad, kin.h_m, kin.v_n)
    w_nb_b = kin.omega_nb_b
    f_n = kin.dv_n + np.cross(2.0 * w_ie + w_en, kin.v_n) - gravity_n(lat_deg, kin.h_m)
    return {
        "omega_ib_b": w_nb_b + _rotate_to_body(R, w_ie + w_en),
        "f_b": _rotate_to_body(R, f_n),
        "omega_eb_b": w_nb_b + _rotate_to_body(R, w_en),
        "R_nb": R,
    }


def ideal_imu(traj: Trajectory, t_s, dt_s: float, n_nodes: int = 4, chunk: int = 20000):
    """Mean angular rate and specific force over ``(t_s[k] - dt_s, t_s[k]]`` for every sample.

    Parameters
    ----------
    traj : Trajectory
    t_s : (K,) array
        Sample times (end of each integration interval) [s].
    dt_s : float
        Integration interval of every sample [s] (the sampling period).
    n_nodes : int
        Gauss-Legendre nodes per interval.
    chunk : int
        Samples processed at once (bounds the memory).

    Returns
    -------
    gyro_radps, accel_mps2 : (K, 3) ndarray
        Body frame (FLU).
    """
    t_s = np.asarray(t_s, float)
    x, w = np.polynomial.legendre.leggauss(n_nodes)
    offs = -dt_s + 0.5 * (x + 1.0) * dt_s
    wq = 0.5 * w  # mean = sum(wq * f(node))
    gyro = np.empty((len(t_s), 3))
    accel = np.empty((len(t_s), 3))
    for i0 in range(0, len(t_s), chunk):
        tk = t_s[i0:i0 + chunk]
        nodes = (tk[:, None] + offs[None, :]).ravel()
        r = body_rates(traj.kinematics(nodes))
        gyro[i0:i0 + chunk] = np.einsum("q,kqi->ki", wq, r["omega_ib_b"].reshape(len(tk), n_nodes, 3))
        accel[i0:i0 + chunk] = np.einsum("q,kqi->ki", wq, r["f_b"].reshape(len(tk), n_nodes, 3))
    return gyro, accel
