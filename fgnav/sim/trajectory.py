"""True trajectory of a vehicle on the WGS84 ellipsoid, from a :class:`~fgnav.sim.motion.MotionProfile`.

Velocity (local-level ENU, ``n``) follows from the profile in closed form::

    v_n = [v cos(gamma) sin(chi), v cos(gamma) cos(chi), v sin(gamma)]

Position is integrated in geodetic coordinates::

    lat' = v_N / (M + h),   lon' = v_E / ((N + h) cos(lat)),   h' = v_U

with the radii of curvature of :func:`fgnav.earth.radii_of_curvature`, on a fixed grid (Gauss-
Legendre quadrature in each step, Picard iteration for the weak dependence of the radii on the
position, converged to round-off).  Between grid points positions are interpolated with cubic
Hermite polynomials using the exact derivatives (interpolation error ~1e-9 m for road vehicles).

Attitude (fgnav conventions: ENU, FLU body, heading clockwise from north, pitch nose up, roll right
side down):

- heading = course + ``slip_deg_per_mps2`` * a_left (non-holonomic: the body x axis lies along the
  velocity when the slip gain is 0, the default);
- pitch = path angle (road grade angle);
- roll = ``roll_deg_per_mps2`` * a_left + road crossfall, with ``a_left = -v_h chi'`` the lateral
  (leftward) acceleration of the turn, so the right side goes down in a left turn.

These are the angles of the *vehicle* (its longitudinal axis, along which the non-holonomic
constraint holds); the body (IMU) frame is the vehicle frame turned by the constant mounting rotation
``R_vb = Ry(mount_pitch) Rz(mount_heading)`` (the vehicle axis points ``mount_pitch`` above and
``mount_heading`` to the right of the IMU's x axis; :func:`fgnav.sensors.odometer.R_vb`), exactly:
``R_nb = R_nv R_vb`` and ``omega_nb_b = R_vb^T omega_nv_v``.  With zero mounting angles (the
default) body and vehicle coincide.

The channels are constant before the first and after the last segment, so the trajectory extends
(straight, at constant speed) a little beyond the profile: IMU samples at ``t = 0`` integrate over
``(-dt, 0]``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..earth import radii_of_curvature
from ..recording import Truth
from ..transform import R_nb_to_euler, euler_to_R_nb
from .motion import MotionProfile


@dataclass(frozen=True)
class VehicleModel:
    """How the body is oriented relative to the velocity and the road.

    Attributes
    ----------
    roll_deg_per_mps2 : float
        Body roll per m/s^2 of lateral acceleration [deg/(m/s^2)]; positive = right side down in a
        left turn (a car body leaning out of the turn).  A coordinated-turn aircraft would use
        about ``-57.3 / 9.81`` (banking into the turn, small angles).
    slip_deg_per_mps2 : float
        Heading minus course per m/s^2 of leftward acceleration [deg/(m/s^2)]; 0 obeys the
        non-holonomic constraint exactly.
    mount_pitch_deg, mount_heading_deg : float
        Pitch (nose up) and heading (clockwise) of the vehicle's longitudinal axis relative to the
        IMU's x axis [deg]: how the IMU is mounted in the vehicle (0: aligned).
    """

    roll_deg_per_mps2: float = 0.4
    slip_deg_per_mps2: float = 0.0
    mount_pitch_deg: float = 0.0
    mount_heading_deg: float = 0.0


@dataclass(frozen=True)
class Kinematics:
    """True motion at given times.

    Attributes
    ----------
    t_s : (N,) float
    lat_rad, lon_rad, h_m : (N,) float
        Geodetic position of the body origin (the IMU).
    v_n : (N, 3) float
        Velocity, local-level ENU [m/s].
    dv_n : (N, 3) float
        Time derivative of the ENU velocity components [m/s^2].
    rph_rad : (N, 3) float
        Roll, pitch, heading [rad] (heading not wrapped).
    drph_radps : (N, 3) float
        Their time derivatives [rad/s].
    """

    t_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    v_n: np.ndarray
    dv_n: np.ndarray
    rph_rad: np.ndarray
    drph_radps: np.ndarray

    def truth(self) -> Truth:
        """The reference trajectory table (fgnav :class:`~fgnav.recording.Truth`; heading wrapped to [0, 360))."""
        rph = np.degrees(self.rph_rad)
        rph[:, 2] = np.mod(rph[:, 2], 360.0)
        return Truth(self.t_s, self.lat_deg, self.lon_deg, self.h_m, self.v_n, rph)

    @property
    def lat_deg(self) -> np.ndarray:
        return np.degrees(self.lat_rad)

    @property
    def lon_deg(self) -> np.ndarray:
        return np.degrees(self.lon_rad)

    @property
    def R_nb(self) -> np.ndarray:
        """Body-to-ENU rotation, shape (N, 3, 3)."""
        d = np.degrees(self.rph_rad)
        return euler_to_R_nb(d[:, 0], d[:, 1], d[:, 2])

    @property
    def omega_nb_b(self) -> np.ndarray:
        """Angular rate of the body relative to the local-level frame, body axes [rad/s], (N, 3).

        From the Euler-angle rates with ``R_nb = Rz(psi) Ry(-pitch) Rx(roll)``, ``psi = pi/2 - heading``.
        """
        r, p = self.rph_rad[:, 0], self.rph_rad[:, 1]
        dr, dp, dpsi = self.drph_radps[:, 0], self.drph_radps[:, 1], -self.drph_radps[:, 2]
        sr, cr, sp, cp = np.sin(r), np.cos(r), np.sin(p), np.cos(p)
        return np.stack([dr + dpsi * sp, dpsi * sr * cp - dp * cr, dpsi * cr * cp + dp * sr], axis=-1)


def _mounted(rph_v, drph_v, pitch_m, heading_m):
    """Euler angles and rates of the body (IMU) from those of the vehicle, exactly, for a constant mounting.

    ``R_nb = R_nv R_vb`` with ``R_vb = Ry(pitch_m) Rz(heading_m)``; ``omega_nb_b = R_vb^T omega_nv_v``; the
    body's Euler rates follow from ``omega_nb_b`` by inverting the kinematic relation of
    :attr:`Kinematics.omega_nb_b`.  Heading stays unwrapped (continuous with the vehicle's).
    """
    veh = Kinematics(None, None, None, None, None, None, rph_v, drph_v)
    ct, st, cp, sp = np.cos(pitch_m), np.sin(pitch_m), np.cos(heading_m), np.sin(heading_m)
    R_vb = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]]) @ np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
    R_nb = veh.R_nb @ R_vb
    roll, pitch, heading = (np.radians(x) for x in R_nb_to_euler(R_nb))
    heading = rph_v[:, 2] + np.angle(np.exp(1j * (heading - rph_v[:, 2])))
    w = veh.omega_nb_b @ R_vb  # rows: R_vb^T omega
    sr, cr, spi, cpi = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    dpsi = (w[:, 1] * sr + w[:, 2] * cr) / cpi
    dp = -w[:, 1] * cr + w[:, 2] * sr
    dr = w[:, 0] - dpsi * spi
    return np.stack([roll, pitch, heading], axis=-1), np.stack([dr, dp, -dpsi], axis=-1)


def _hermite(y, dy, h, idx, u):
    """Cubic Hermite interpolation on a uniform grid (values ``y``, derivatives ``dy``, step ``h``)."""
    u2, u3 = u * u, u * u * u
    return ((2 * u3 - 3 * u2 + 1) * y[idx] + (u3 - 2 * u2 + u) * h * dy[idx]
            + (-2 * u3 + 3 * u2) * y[idx + 1] + (u3 - u2) * h * dy[idx + 1])


class Trajectory:
    """True trajectory: motion profile + vehicle model + geodetic integration.

    Parameters
    ----------
    profile : MotionProfile
    lat0_deg, lon0_deg, h0_m : float
        Geodetic position of the body origin at ``profile.t_start_s``.
    vehicle : VehicleModel
    t_end_s : float, optional
        Last time the trajectory must cover (default: end of the profile).
    grid_rate_hz : float
        Rate of the position integration grid (positions at grid points are exact to round-off).
    margin_s : float
        Extra time covered before the start and after the end.
    """

    def __init__(self, profile: MotionProfile, lat0_deg: float, lon0_deg: float, h0_m: float,
                 vehicle: VehicleModel = VehicleModel(), t_end_s: float | None = None,
                 grid_rate_hz: float = 20.0, margin_s: float = 1.0):
        self.profile = profile
        self.vehicle = vehicle
        self.lat0_deg, self.lon0_deg, self.h0_m = float(lat0_deg), float(lon0_deg), float(h0_m)
        t_ref = profile.t_start_s
        t_end = max(profile.t_end_s, t_end_s if t_end_s is not None else -np.inf)
        self.t_end_s = float(t_end)
        rate = float(grid_rate_hz)
        k_pre = int(np.ceil(margin_s * rate))
        k_post = int(np.ceil((t_end - t_ref + margin_s) * rate))
        k = np.arange(-k_pre, k_post + 1)
        self._h = 1.0 / rate
        self._grid_t0 = t_ref - k_pre / rate
        self._i_ref = k_pre
        self.grid_t = t_ref + k / rate
        self._integrate()

    # --- construction ----------------------------------------------------------------------------
    def _velocity(self, t):
        ch = self.profile.channels
        v, dv, _ = ch["speed"](t)
        chi, dchi, ddchi = ch["course"](t)
        gam, dgam, _ = ch["gamma"](t)
        return v, dv, chi, dchi, ddchi, gam, dgam

    def _v_enu(self, t):
        v, _, chi, _, _, gam, _ = self._velocity(t)
        vh = v * np.cos(gam)
        return vh * np.sin(chi), vh * np.cos(chi), v * np.sin(gam)

    def _integrate(self):
        h = self._h
        x, w = np.polynomial.legendre.leggauss(5)
        nodes = self.grid_t[:-1, None] + (0.5 * (x + 1.0) * h)[None, :]
        wq = 0.5 * h * w
        ve_q, vn_q, vu_q = self._v_enu(nodes)
        ve_g, vn_g, vu_g = self._v_enu(self.grid_t)
        idx = np.broadcast_to(np.arange(len(self.grid_t) - 1)[:, None], nodes.shape)
        u = np.broadcast_to((0.5 * (x + 1.0))[None, :], nodes.shape)
        i_ref = self._i_ref

        def anchored(q, x0):
            cum = np.concatenate([[0.0], np.cumsum(q @ wq)])
            return x0 + (cum - cum[i_ref])

        hgt = anchored(vu_q, self.h0_m)
        h_q = _hermite(hgt, vu_g, h, idx, u)
        lat = np.full_like(self.grid_t, np.radians(self.lat0_deg))
        change = np.inf
        for _ in range(50):  # converges geometrically (factor ~ e^2 * distance / radius)
            m_g, _n = radii_of_curvature(np.degrees(lat))
            dlat = vn_g / (m_g + hgt)
            lat_q = _hermite(lat, dlat, h, idx, u)
            m_q, _n = radii_of_curvature(np.degrees(lat_q))
            new = anchored(vn_q / (m_q + h_q), np.radians(self.lat0_deg))
            previous, change = change, float(np.max(np.abs(new - lat)))
            lat = new
            if change == 0.0 or (change < 1e-13 and change >= previous):
                break  # at round-off
        if change > 1e-12:  # pragma: no cover - would need a trajectory through a pole
            raise RuntimeError(f"latitude integration did not converge (last change {change:.3g} rad)")
        m_g, n_g = radii_of_curvature(np.degrees(lat))
        dlat = vn_g / (m_g + hgt)
        lat_q = _hermite(lat, dlat, h, idx, u)
        _m, n_q = radii_of_curvature(np.degrees(lat_q))
        lon = anchored(ve_q / ((n_q + h_q) * np.cos(lat_q)), np.radians(self.lon0_deg))
        dlon = ve_g / ((n_g + hgt) * np.cos(lat))
        self._lat, self._dlat = lat, dlat
        self._lon, self._dlon = lon, dlon
        self._hgt, self._dhgt = hgt, vu_g

    # --- evaluation ------------------------------------------------------------------------------
    def position(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Geodetic position ``(lat_rad, lon_rad, h_m)`` at times ``t`` (same shape as ``t``)."""
        t = np.asarray(t, float)
        s = (t - self._grid_t0) / self._h
        if np.any(s < 0) or np.any(s > len(self.grid_t) - 1):
            raise ValueError(f"time outside the trajectory [{self.grid_t[0]:.3f}, {self.grid_t[-1]:.3f}] s")
        idx = np.clip(np.floor(s).astype(np.int64), 0, len(self.grid_t) - 2)
        # exact grid points are reproduced exactly (u = 0)
        u = np.clip(s - idx, 0.0, 1.0)
        h = self._h
        return (_hermite(self._lat, self._dlat, h, idx, u), _hermite(self._lon, self._dlon, h, idx, u),
                _hermite(self._hgt, self._dhgt, h, idx, u))

    def kinematics(self, t) -> Kinematics:
        """Position, velocity, attitude and their rates at times ``t`` (1-D array) [SI]."""
        t = np.asarray(t, float).ravel()
        lat, lon, hgt = self.position(t)
        v, dv, chi, dchi, ddchi, gam, dgam = self._velocity(t)
        cf, dcf, _ = self.profile.channels["crossfall"](t)
        cg, sg, cc, sc = np.cos(gam), np.sin(gam), np.cos(chi), np.sin(chi)
        vh = v * cg
        dvh = dv * cg - v * sg * dgam
        v_n = np.stack([vh * sc, vh * cc, v * sg], axis=-1)
        dv_n = np.stack([dvh * sc + vh * cc * dchi, dvh * cc - vh * sc * dchi, dv * sg + v * cg * dgam], axis=-1)
        a_left = -vh * dchi
        da_left = -(dvh * dchi + vh * ddchi)
        kr = np.radians(self.vehicle.roll_deg_per_mps2)
        ks = np.radians(self.vehicle.slip_deg_per_mps2)
        rph = np.stack([kr * a_left + cf, gam, chi + ks * a_left], axis=-1)
        drph = np.stack([kr * da_left + dcf, dgam, dchi + ks * da_left], axis=-1)
        if self.vehicle.mount_pitch_deg or self.vehicle.mount_heading_deg:
            rph, drph = _mounted(rph, drph, np.radians(self.vehicle.mount_pitch_deg), np.radians(self.vehicle.mount_heading_deg))
        return Kinematics(t, lat, lon, hgt, v_n, dv_n, rph, drph)

    def truth(self, t) -> Truth:
        """Reference trajectory table (fgnav :class:`~fgnav.recording.Truth`) at times ``t``."""
        return self.kinematics(t).truth()

    def distance_m(self, t0: float, t1: float, step_s: float = 0.05) -> float:
        """Distance travelled between ``t0`` and ``t1`` (integral of the speed) [m]."""
        n = max(2, int(np.ceil((t1 - t0) / step_s)) + 1)
        t = np.linspace(t0, t1, n)
        v, *_ = self.profile.channels["speed"](t)
        return float(np.trapezoid(v, t))
