"""A GPS-like satellite constellation: where the satellites are seen from a site, for simulated phases.

Walker-type constellation of circular orbits (default 24 satellites in 6 planes, 55 deg
inclination, semi-major axis 26 559.7 km, i.e. a half sidereal day), propagated in an inertial frame
and rotated into ECEF with the Earth rate.  Only the directions matter here (satellites 20 000 km
away: the line of sight is the same for both antennas of a vehicle), so no perturbations, no clock.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..earth import GM_M3PS2, OMEGA_IE_RADPS, R_en


@dataclass(frozen=True)
class Constellation:
    """Orbits of a GPS-like constellation.

    Attributes
    ----------
    planes : int
        Orbital planes (right ascensions equally spaced).
    per_plane : int
        Satellites per plane (equally spaced in argument of latitude).
    inclination_deg : float
    semi_major_axis_m : float
    phasing : int
        Walker phasing factor: the slots of plane ``k`` are shifted by ``k * phasing * 360 / N`` deg.
    epoch_s : float
        Constellation time at the dataset's ``t = 0`` [s] (which part of the day is simulated).
    """

    planes: int = 6
    per_plane: int = 4
    inclination_deg: float = 55.0
    semi_major_axis_m: float = 26_559_700.0
    phasing: int = 1
    epoch_s: float = 20_000.0

    @property
    def n_sat(self) -> int:
        return self.planes * self.per_plane

    def positions_ecef(self, t_s) -> np.ndarray:
        """Satellite positions (T, N, 3) in ECEF [m] at times ``t_s`` (T,)."""
        t = np.asarray(t_s, float)[:, None] + self.epoch_s
        n = np.sqrt(GM_M3PS2 / self.semi_major_axis_m**3)
        k = np.repeat(np.arange(self.planes), self.per_plane)
        j = np.tile(np.arange(self.per_plane), self.planes)
        raan = 2 * np.pi * k / self.planes
        u0 = 2 * np.pi * j / self.per_plane + 2 * np.pi * k * self.phasing / self.n_sat
        u = u0[None, :] + n * t
        inc = np.radians(self.inclination_deg)
        cu, su, cO, sO = np.cos(u), np.sin(u), np.cos(raan), np.sin(raan)
        x = cu * cO - su * np.cos(inc) * sO
        y = cu * sO + su * np.cos(inc) * cO
        z = su * np.sin(inc)
        th = OMEGA_IE_RADPS * t  # ECI -> ECEF: rotate by -theta about z
        xe = np.cos(th) * x + np.sin(th) * y
        ye = -np.sin(th) * x + np.cos(th) * y
        return self.semi_major_axis_m * np.stack([xe, ye, np.broadcast_to(z, xe.shape)], axis=-1)

    def look_angles(self, t_s, p_e, lat_deg, lon_deg) -> tuple[np.ndarray, np.ndarray]:
        """Azimuth and elevation [rad] of every satellite seen from ECEF points ``p_e`` (T, 3), each ``(T, N)``."""
        sat = self.positions_ecef(t_s)
        d = sat - np.asarray(p_e, float)[:, None, :]
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        enu = np.einsum("tji,tnj->tni", R_en(lat_deg, lon_deg), d)
        az = np.mod(np.arctan2(enu[..., 0], enu[..., 1]), 2 * np.pi)
        el = np.arcsin(np.clip(enu[..., 2], -1.0, 1.0))
        return az, el
