"""Dual-antenna GNSS baseline models: the direction of the antenna baseline, and single-difference phases.

A dual-antenna receiver measures the vector from its master to its slave antenna.  Its length is
known, so the measurement is a *direction*: two angles, azimuth (clockwise from north) and elevation
(above the local horizon), in local-level ENU at the epoch.  The rotation of the body about the
baseline itself never changes that direction: it is unobservable from the baseline alone.

Both models are plain numpy, vectorised over epochs, in GTSAM's ``Pose3`` convention (attitude
``R_wb Exp(dtheta)``, body-frame ``dtheta``); ``C_wn`` rotates local ENU at the epoch into the
working frame ``w``.

Tangent basis of a direction
----------------------------
For ``u = [cos(el) sin(az), cos(el) cos(az), sin(el)]`` (ENU) the unit vectors

    e_az = [cos(az), -sin(az), 0]          (direction of increasing azimuth)
    e_el = [-sin(el) sin(az), -sin(el) cos(az), cos(el)]   (increasing elevation)

span the tangent plane, and a small change of the angles moves ``u`` by
``du = cos(el) d_az e_az + d_el e_el``.  So a measured direction with angle sigmas ``sigma_az``,
``sigma_el`` has the tangent-plane covariance ``diag((cos(el) sigma_az)^2, sigma_el^2)`` in the basis
``(e_az, e_el)``: the azimuth's sigma scaled by ``cos(elevation)``.  Near the zenith the azimuth
carries no information, as it must.

Residual
--------
:class:`BaselineDirectionModel` uses the same 2-D error as GTSAM's ``AttitudeFactorPose3``
(``B^T (R_wb b_b)``, ``B`` the ``Unit3.basis()`` of the *measured* direction in ``w``); the error is
then expressed in ``(e_az, e_el)`` by the 2x2 rotation ``T = B^T [e_az e_el]_w`` and whitened by the
angle sigmas.  For small errors its components are ``cos(el) d_az / (cos(el) sigma_az)`` and
``d_el / sigma_el``.

Single-difference carrier phase
-------------------------------
:class:`CarrierPhaseModel`: for a satellite with line-of-sight unit vector ``e_s`` (ENU, from the
antennas to the satellite), the phase of the master minus that of the slave is, in cycles,

    phi_s = e_s . (R_nb b_b) / lambda + N_s + noise,

``N_s`` an unknown integer.  fgnav uses only its fractional part: the residual is
``wrap(phi_pred - phi_meas)`` into ``[-0.5, 0.5)`` cycles, evaluated at the attitude predicted by the
IMU (and refined by the smoother), so no integer is ever resolved.  That is right while the predicted
baseline is within half a wavelength along every line of sight (for 0.5 m, about 11 deg of attitude).
A receiver line bias (cable delays) is assumed calibrated.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..transform import skew

#: GPS L1 carrier wavelength [m] (c / 1575.42 MHz)
GPS_L1_WAVELENGTH_M = 299792458.0 / 1575.42e6


def direction_enu(az_rad, el_rad) -> np.ndarray:
    """Unit vector (ENU) of an azimuth (clockwise from north) and elevation [rad], shape ``(..., 3)``."""
    az, el = np.broadcast_arrays(np.asarray(az_rad, float), np.asarray(el_rad, float))
    ce = np.cos(el)
    return np.stack([ce * np.sin(az), ce * np.cos(az), np.sin(el)], axis=-1)


def azimuth_elevation(u_n) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth in [0, 2 pi) and elevation [rad] of ENU vectors ``(..., 3)`` (any length)."""
    u = np.asarray(u_n, float)
    az = np.mod(np.arctan2(u[..., 0], u[..., 1]), 2.0 * np.pi)
    el = np.arctan2(u[..., 2], np.hypot(u[..., 0], u[..., 1]))
    return az, el


def tangent_basis_enu(az_rad, el_rad) -> np.ndarray:
    """``[e_az, e_el]`` as columns, shape ``(..., 3, 2)`` (see the module docstring)."""
    az, el = np.broadcast_arrays(np.asarray(az_rad, float), np.asarray(el_rad, float))
    sa, ca, se, ce = np.sin(az), np.cos(az), np.sin(el), np.cos(el)
    e_az = np.stack([ca, -sa, np.zeros_like(az)], axis=-1)
    e_el = np.stack([-se * sa, -se * ca, ce], axis=-1)
    return np.stack([e_az, e_el], axis=-1)


def unit3_basis(u) -> np.ndarray:
    """GTSAM's ``Unit3::basis()`` of unit vectors ``u`` ``(N, 3)``, shape ``(N, 3, 2)``.

    GTSAM takes the axis of the smallest absolute component of ``u`` (x on ties), ``b1 = normalise(u x axis)``,
    ``b2 = u x b1``; computed here vectorised (and checked against GTSAM in the tests).
    """
    u = np.asarray(u, float)
    a = np.abs(u)
    axis = np.zeros_like(u)
    ix = (a[:, 0] <= a[:, 1]) & (a[:, 0] <= a[:, 2])
    iy = ~ix & (a[:, 1] <= a[:, 2])
    iz = ~ix & ~iy
    axis[ix, 0] = 1.0
    axis[iy, 1] = 1.0
    axis[iz, 2] = 1.0
    b1 = np.cross(u, axis)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    b2 = np.cross(u, b1)
    return np.stack([b1, b2], axis=-1)


@dataclass(frozen=True)
class BaselineMeasurements:
    """Baseline directions prepared for a model (arrays indexed by epoch).

    Attributes
    ----------
    u_w : (N, 3)
        Measured unit direction, master to slave antenna, in the working frame.
    T : (N, 2, 2)
        ``B^T [e_az e_el]_w``: from the ``(e_az, e_el)`` basis to GTSAM's ``Unit3`` basis of ``u_w``
        (orthogonal: both bases span the tangent plane).
    P_t : (N, 2, 2)
        Covariance in the ``(e_az, e_el)`` basis [rad^2]; ``diag((cos(el) sigma_az)^2, sigma_el^2)``
        for independent angle errors.
    W : (N, 2, 2)
        Whitening matrix, ``W P_t W^T = I``.
    el_rad : (N,)
        Measured elevation.
    """

    u_w: np.ndarray
    T: np.ndarray
    P_t: np.ndarray
    W: np.ndarray
    el_rad: np.ndarray

    @classmethod
    def from_angles(cls, az_rad, el_rad, P_t, C_wn) -> BaselineMeasurements:
        """From measured angles (local ENU at each epoch, ``C_wn`` (N,3,3)) and their tangent covariance ``P_t``."""
        az, el = np.asarray(az_rad, float), np.asarray(el_rad, float)
        u_w = np.einsum("nij,nj->ni", C_wn, direction_enu(az, el))
        E_w = C_wn @ tangent_basis_enu(az, el)
        B = unit3_basis(u_w)
        T = np.swapaxes(B, 1, 2) @ E_w
        P_t = np.asarray(P_t, float)
        W = np.linalg.inv(np.linalg.cholesky(P_t))
        return cls(u_w, T, P_t, W, el)

    @classmethod
    def from_sigmas(cls, az_rad, el_rad, sigma_az_rad, sigma_el_rad, C_wn) -> BaselineMeasurements:
        """From measured angles and independent angle sigmas [rad]."""
        el = np.asarray(el_rad, float)
        P = np.zeros((len(el), 2, 2))
        P[:, 0, 0] = (np.cos(el) * np.asarray(sigma_az_rad, float)) ** 2
        P[:, 1, 1] = np.asarray(sigma_el_rad, float) ** 2
        return cls.from_angles(az_rad, el, P, C_wn)

    def covariance_unit3(self) -> np.ndarray:
        """Covariance of the 2-D error in GTSAM's ``Unit3`` basis of ``u_w``, ``(N, 2, 2)`` [rad^2]."""
        return self.T @ self.P_t @ np.swapaxes(self.T, 1, 2)


@dataclass(frozen=True)
class BaselineDirectionModel:
    """Direction of the body-fixed baseline ``b_b`` (master to slave antenna) seen in ``w``.

    Parameters
    ----------
    baseline_b : (3,) float
        Baseline vector in the body frame (FLU) [m]; only its direction enters the model.
    """

    baseline_b: np.ndarray

    @property
    def unit_b(self) -> np.ndarray:
        b = np.asarray(self.baseline_b, float)
        return b / np.linalg.norm(b)

    def predicted_w(self, R_wb) -> np.ndarray:
        """Predicted unit direction in ``w``, ``(N, 3)``."""
        return R_wb @ self.unit_b

    def error_unit3(self, R_wb, meas: BaselineMeasurements) -> np.ndarray:
        """GTSAM ``AttitudeFactorPose3`` error ``B^T R_wb b`` (N, 2), unwhitened [rad for small errors]."""
        B = unit3_basis(meas.u_w)
        return np.einsum("nji,nj->ni", B, self.predicted_w(R_wb))

    def tangent_error(self, R_wb, meas: BaselineMeasurements) -> np.ndarray:
        """Error in the ``(e_az, e_el)`` basis (N, 2) [rad]: ``(cos(el) d_az, d_el)`` for small errors."""
        return np.einsum("nji,nj->ni", meas.T, self.error_unit3(R_wb, meas))

    def residual(self, R_wb, meas: BaselineMeasurements) -> np.ndarray:
        """Whitened residual ``(N, 2)``; for independent angle errors ``(d_az / sigma_az, d_el / sigma_el)`` when small."""
        e = self.error_unit3(R_wb, meas)
        t = np.einsum("nji,nj->ni", meas.T, e)  # T is orthogonal: into the (e_az, e_el) basis
        return np.einsum("nij,nj->ni", meas.W, t)

    def jacobian(self, R_wb, meas: BaselineMeasurements) -> np.ndarray:
        """Jacobian of :meth:`residual` w.r.t. the body rotation ``dtheta``, ``(N, 2, 3)``.

        ``d(R Exp(dtheta) b) = -R [b]x dtheta``; its null space is ``b`` itself: the rotation about
        the baseline.
        """
        B = unit3_basis(meas.u_w)
        J_e = np.swapaxes(B, 1, 2) @ (-R_wb @ skew(self.unit_b))  # (N, 2, 3)
        return meas.W @ np.swapaxes(meas.T, 1, 2) @ J_e

def wrap_cycles(x) -> np.ndarray:
    """Wrap phases [cycles] into ``[-0.5, 0.5)``."""
    return np.mod(np.asarray(x, float) + 0.5, 1.0) - 0.5


def phase_sigma_cycles(el_rad, sigma_cycles: float, multipath_cycles: float) -> np.ndarray:
    """Sigma of a single-difference phase [cycles]: white noise and the multipath envelope.

    ``sqrt(sigma^2 + (m cos^4(3 el))^2)`` below 30 deg elevation, ``sigma`` above (the simulator's model).
    """
    el = np.asarray(el_rad, float)
    mp = np.where(el < np.radians(30.0), multipath_cycles * np.cos(3.0 * el) ** 4, 0.0)
    return np.sqrt(sigma_cycles**2 + mp**2)


@dataclass(frozen=True)
class CarrierPhaseModel:
    """Single-difference (master minus slave) carrier phase of one satellite, used modulo one cycle.

    Parameters
    ----------
    baseline_b : (3,) float
        Baseline vector in the body frame (FLU) [m] (its length matters here).
    wavelength_m : float
        Carrier wavelength [m].
    """

    baseline_b: np.ndarray
    wavelength_m: float = GPS_L1_WAVELENGTH_M

    def predicted_cycles(self, R_wb, los_w) -> np.ndarray:
        """``e_s . (R_wb b_b) / lambda`` [cycles] for rows of (R_wb (N,3,3), los_w (N,3))."""
        return np.einsum("ni,ni->n", los_w, R_wb @ np.asarray(self.baseline_b, float)) / self.wavelength_m

    def residual(self, R_wb, los_w, phase_cycles) -> np.ndarray:
        """Wrapped residual ``wrap(predicted - measured)`` [cycles], ``(N,)``."""
        return wrap_cycles(self.predicted_cycles(R_wb, los_w) - np.asarray(phase_cycles, float))

    def jacobian(self, R_wb, los_w) -> np.ndarray:
        """Jacobian of :meth:`residual` w.r.t. the body rotation ``dtheta`` [cycles/rad], ``(N, 3)``."""
        b = np.asarray(self.baseline_b, float)
        return -np.einsum("ni,nij,jk->nk", los_w, R_wb, skew(b)) / self.wavelength_m
