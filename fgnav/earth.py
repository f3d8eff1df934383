"""Earth model: WGS84 geodesy, normal gravity, Earth rotation and fgnav's working frame.

Frames
------
- ``e``: ECEF (WGS84), metres.
- ``n``: local-level ENU at the *current* position (east, north, up).
- ``w``: fgnav's working frame -- an Earth-fixed Cartesian frame whose axes are ENU at the dataset
  origin and whose origin is that point.  It is ECEF rotated and shifted, so mechanisation in it is
  exact anywhere on Earth: gravity is evaluated at the true position and rotated into ``w``, and the
  Earth rate is a constant vector in ``w``.  Coordinates ``p_w`` are the ``e, n, u`` columns of
  fgnav's outputs (tangent-plane coordinates at the origin).

Geodetic <-> ECEF conversions use :mod:`pymap3d`; the rotation matrices and gravity are written
here because they are a few lines of closed-form WGS84 formulas.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d

# WGS84 defining constants
A_M = 6378137.0  #: semi-major axis [m]
F = 1.0 / 298.257223563  #: flattening
E2 = F * (2.0 - F)  #: first eccentricity squared
B_M = A_M * (1.0 - F)  #: semi-minor axis [m]
OMEGA_IE_RADPS = 7.292115e-5  #: Earth rotation rate [rad/s]
GM_M3PS2 = 3.986004418e14  #: gravitational constant [m^3/s^2]

# Somigliana normal gravity constants (WGS84)
GAMMA_E_MPS2 = 9.7803253359  #: normal gravity at the equator [m/s^2]
GAMMA_P_MPS2 = 9.8321849378  #: normal gravity at the pole [m/s^2]
_K_SOMIGLIANA = (B_M * GAMMA_P_MPS2) / (A_M * GAMMA_E_MPS2) - 1.0
_M_GRAV = OMEGA_IE_RADPS**2 * A_M**2 * B_M / GM_M3PS2

_ELL = pymap3d.Ellipsoid.from_name("wgs84")


def geodetic_to_ecef(lat_deg, lon_deg, h_m) -> np.ndarray:
    """Geodetic WGS84 (deg, deg, m) to ECEF position [m], shape ``(..., 3)``."""
    x, y, z = pymap3d.geodetic2ecef(lat_deg, lon_deg, h_m, ell=_ELL, deg=True)
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1).astype(float)


def ecef_to_geodetic(p_e) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ECEF position [m] ``(..., 3)`` to geodetic ``(lat_deg, lon_deg, h_m)``."""
    p_e = np.asarray(p_e, dtype=float)
    lat, lon, h = pymap3d.ecef2geodetic(p_e[..., 0], p_e[..., 1], p_e[..., 2], ell=_ELL, deg=True)
    return np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)


def R_en(lat_deg, lon_deg) -> np.ndarray:
    """Rotation from local-level ENU to ECEF at the given latitude/longitude, shape ``(..., 3, 3)``.

    Columns are the east, north and up unit vectors expressed in ECEF.
    """
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    zero = np.zeros_like(sl)
    east = np.stack([-so, co, zero], axis=-1)
    north = np.stack([-sl * co, -sl * so, cl], axis=-1)
    up = np.stack([cl * co, cl * so, sl], axis=-1)
    return np.stack([east, north, up], axis=-1)


def radii_of_curvature(lat_deg) -> tuple[np.ndarray, np.ndarray]:
    """Meridian (north-south) and transverse (east-west) radii of curvature ``(M, N)`` [m]."""
    s2 = np.sin(np.radians(np.asarray(lat_deg, dtype=float))) ** 2
    d = 1.0 - E2 * s2
    n = A_M / np.sqrt(d)
    m = A_M * (1.0 - E2) / d**1.5
    return m, n


def normal_gravity(lat_deg, h_m) -> np.ndarray:
    """Magnitude of WGS84 normal gravity [m/s^2] (gravitation plus centrifugal) at latitude/height.

    Somigliana's closed formula on the ellipsoid with the second-order free-air correction
    (NIMA TR8350.2, eq. 4-1 and 4-3); accurate to ~1e-6 m/s^2 below 20 km.
    """
    s2 = np.sin(np.radians(np.asarray(lat_deg, dtype=float))) ** 2
    h = np.asarray(h_m, dtype=float)
    g0 = GAMMA_E_MPS2 * (1.0 + _K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2 * s2)
    return g0 * (1.0 - 2.0 / A_M * (1.0 + F + _M_GRAV - 2.0 * F * s2) * h + 3.0 * h**2 / A_M**2)


def gravity_n(lat_deg, h_m) -> np.ndarray:
    """Normal gravity vector in local-level ENU [m/s^2], shape ``(..., 3)``.

    The deflection of the normal gravity vector from the ellipsoid normal above the ellipsoid
    (below 1e-7 rad at aircraft heights) is neglected.
    """
    g = normal_gravity(lat_deg, h_m)
    return np.stack([np.zeros_like(g), np.zeros_like(g), -g], axis=-1)


def earth_rate_n(lat_deg) -> np.ndarray:
    """Earth rotation rate expressed in local-level ENU [rad/s], shape ``(..., 3)``."""
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    return np.stack([np.zeros_like(lat), OMEGA_IE_RADPS * np.cos(lat), OMEGA_IE_RADPS * np.sin(lat)], axis=-1)


@dataclass(frozen=True)
class LocalFrame:
    """fgnav's working frame ``w``: ENU axes and origin at a fixed geodetic point.

    Parameters
    ----------
    lat0_deg, lon0_deg, h0_m
        Geodetic coordinates of the origin (WGS84).
    """

    lat0_deg: float
    lon0_deg: float
    h0_m: float

    @property
    def p0_e(self) -> np.ndarray:
        """Origin in ECEF [m]."""
        return geodetic_to_ecef(self.lat0_deg, self.lon0_deg, self.h0_m)

    @property
    def R_ew(self) -> np.ndarray:
        """Rotation from the working frame to ECEF."""
        return R_en(self.lat0_deg, self.lon0_deg)

    @property
    def omega_ie_w(self) -> np.ndarray:
        """Earth rotation rate in the working frame [rad/s] (constant)."""
        return self.R_ew.T @ np.array([0.0, 0.0, OMEGA_IE_RADPS])

    # --- positions -----------------------------------------------------------------------------
    def geodetic_to_w(self, lat_deg, lon_deg, h_m) -> np.ndarray:
        """Geodetic (deg, deg, m) to working-frame position ``p_w`` [m], shape ``(..., 3)``."""
        p_e = geodetic_to_ecef(lat_deg, lon_deg, h_m)
        return (p_e - self.p0_e) @ self.R_ew  # == R_ew.T @ (p_e - p0)

    def w_to_geodetic(self, p_w) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Working-frame position [m] to geodetic ``(lat_deg, lon_deg, h_m)``."""
        p_e = np.asarray(p_w, dtype=float) @ self.R_ew.T + self.p0_e
        return ecef_to_geodetic(p_e)

    # --- rotations -------------------------------------------------------------------------------
    def R_wn(self, lat_deg, lon_deg) -> np.ndarray:
        """Rotation from local-level ENU at (lat, lon) to the working frame, shape ``(..., 3, 3)``."""
        return self.R_ew.T @ R_en(lat_deg, lon_deg)

    def R_wn_at(self, p_w) -> np.ndarray:
        """Rotation from local-level ENU at working-frame position ``p_w`` to ``w``."""
        lat, lon, _ = self.w_to_geodetic(p_w)
        return self.R_wn(lat, lon)

    def gravity_w(self, p_w) -> np.ndarray:
        """Normal gravity vector in the working frame at position ``p_w`` [m/s^2], ``(..., 3)``."""
        lat, lon, h = self.w_to_geodetic(p_w)
        g_n = gravity_n(lat, h)
        return np.einsum("...ij,...j->...i", self.R_wn(lat, lon), g_n)
