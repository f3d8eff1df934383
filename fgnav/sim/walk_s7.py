"""Preset ``walk-s7``: a pedestrian with an MPU-9250-class IMU on each instep, the six closed walks of S7.

The walker's centre line is a closed path of straight lines and circular arcs (:class:`WalkPath`):
a racetrack for "straight there-and-back" (the U-turns of a corridor, radius ``u_turn_radius_m``),
a rounded rectangle for the room perimeter, an L-shaped corridor walked out and back.  The feet
stand on footprints ``lateral_separation_m / 2`` either side of it, a stride (two steps) apart; the
left foot's footprints are half a stride behind the right's, so the feet alternate.

A foot's motion (:class:`FootTrajectory`), per gait cycle ``stance_s + swing_s``:

- **stance**: the foot is flat and still on its footprint, except for the heel-strike shock: a damped
  ``heel_strike_hz`` oscillation of the foot's height, ``z = a x^3 exp(-x) sin(2 pi f tau)``
  (``x = tau / 10 ms``, ``tau`` since the heel strike), whose peak acceleration is
  ``heel_strike_peak_mps2``; the ``x^3`` start keeps position, velocity and acceleration continuous
  (the ideal IMU integrates the motion, so every shock is in the accelerometers *and* in the truth);
- **swing**: from one footprint to the next along a straight line, the progress with a speed profile
  ``(1 - x^4)^2`` (``x`` from -1 to 1 over the swing: zero speed and acceleration at both ends, a
  flat top: the peak speed is 1.41 times the mean, 4.9 m/s for a 1.4 m stride in 0.4 s), a lift
  ``h sin^4(pi u)``, a pitch ``-A sin(2 pi u) sin^2(pi u)`` (toes down after toe-off, up before heel
  strike) and the heading turned to the next footprint's with a quintic smoothstep.

Everything is closed-form to the second derivative, so :func:`fgnav.sim.imu.ideal_imu` gives IMU
samples consistent with the truth (``tests/test_pedestrian.py`` dead-reckons them with the
project's mechanisation).  The walk starts and ends with both feet standing side by side
(``standstill_s``); the stride is the nominal one adjusted so that the path is walked in a whole
number of strides; the path's size follows from the walk's S7 duration.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import DatasetConfig, ImuConfig, Origin, TruthConfig
from ..earth import LocalFrame, radii_of_curvature
from ..errors import ConfigError
from ..io.dataset import imu_frame, truth_frame, write_dataset
from ..pedestrian.config import FootConfig, MagnetometerConfig, PedestrianConfig, StanceModel
from ..recording import Truth
from .imu import ideal_imu
from .imu_errors import ImuSpec, measure, realise_errors
from .rng import stream
from .scenario import Route, Scenario
from .trajectory import Kinematics
from .walk_mag import MagSpec, disturbances, magnetometer_table

#: MPU-9250 (InvenSense datasheet PS-MPU-9250A-01): gyro rate noise 0.01 deg/s/sqrt(Hz) = 0.6 deg/sqrt(h),
#: accelerometer noise 300 ug/sqrt(Hz) = 0.177 m/s/sqrt(h); turn-on: initial zero-rate output +-5 deg/s and
#: zero-g offset +-60 mg taken as 3 sigma; bias instability (not in the datasheet): 20 deg/h and 1 mg as
#: Gauss-Markov processes of 300 s, the order of published Allan deviations of MPU-9250 units
MPU9250 = dict(
    rate_hz=200.0,
    gyro_arw_deg_per_sqrt_h=0.01 * 60.0,
    accel_vrw_mps_per_sqrt_h=300e-6 * 9.80665 * 60.0,
    gyro_bias_initial_sigma_deg_per_h=5.0 / 3.0 * 3600.0,
    accel_bias_initial_sigma_mps2=0.060 / 3.0 * 9.80665,
    gyro_bias_instability_deg_per_h=20.0,
    gyro_bias_corr_time_s=300.0,
    accel_bias_instability_mps2=1e-3 * 9.80665,
    accel_bias_corr_time_s=300.0,
)

#: the six S7 walks: name -> (shape, laps, duration [s]) (issue 18's table; docs/pedestrian.md)
WALKS = {
    "straight-93": ("racetrack", 1, 93.5),
    "straight-217": ("racetrack", 1, 216.7),
    "room-x2": ("room", 2, 245.5),
    "l-corridor-251": ("l-corridor", 1, 250.9),
    "l-corridor-333": ("l-corridor", 1, 332.8),
    "l-corridor-x2": ("l-corridor", 2, 630.1),
}


class WalkPath:
    """A path of constant-curvature pieces ``(length_m, heading_rate_deg_per_m)`` from the origin.

    Heading clockwise from north; a left turn has a negative heading rate.  ``at(s)`` gives the
    position (east, north) and heading of arc length ``s``.
    """

    def __init__(self, pieces, heading0_deg: float):
        self.length = np.array([p[0] for p in pieces], float)
        self.rate = np.radians([p[1] for p in pieces])
        self.s0 = np.concatenate([[0.0], np.cumsum(self.length)])
        psi = [np.radians(heading0_deg)]
        xy = [np.zeros(2)]
        for L, c in zip(self.length, self.rate, strict=True):
            p, q = self._advance(xy[-1], psi[-1], c, L)
            xy.append(p)
            psi.append(q)
        self.xy0, self.psi0 = np.array(xy), np.array(psi)

    @staticmethod
    def _advance(p0, psi0, c, s):
        psi = psi0 + c * s
        if np.ndim(s) == 0 and c == 0.0:
            return p0 + s * np.array([np.sin(psi0), np.cos(psi0)]), psi
        small = np.abs(c * s) < 1e-9
        cs = np.where(small, 1.0, c)
        de = np.where(small, s * np.sin(psi0), (np.cos(psi0) - np.cos(psi)) / cs)
        dn = np.where(small, s * np.cos(psi0), (np.sin(psi) - np.sin(psi0)) / cs)
        return p0 + np.stack([de, dn], axis=-1), psi

    @property
    def total_m(self) -> float:
        return float(self.s0[-1])

    def at(self, s) -> tuple[np.ndarray, np.ndarray]:
        """``(en (N, 2) [m], heading (N,) [rad])`` at arc lengths ``s``."""
        s = np.clip(np.asarray(s, float), 0.0, self.total_m)
        i = np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, len(self.length) - 1)
        ds = s - self.s0[i]
        c = self.rate[i]
        psi = self.psi0[i] + c * ds
        small = np.abs(c * ds) < 1e-12
        cs = np.where(c == 0.0, 1.0, c)
        p0 = self.xy0[i]
        de = np.where(small, ds * np.sin(self.psi0[i]), (np.cos(self.psi0[i]) - np.cos(psi)) / cs)
        dn = np.where(small, ds * np.cos(self.psi0[i]), (np.sin(psi) - np.sin(self.psi0[i])) / cs)
        return p0 + np.stack([de, dn], axis=-1), psi


def walk_path(shape: str, laps: int, length_m: float, heading0_deg: float, u_turn_radius_m: float = 0.8,
              corner_radius_m: float = 2.0) -> WalkPath:
    """The closed centre line of a walk of ``length_m`` (all laps) [m]."""
    r, R = u_turn_radius_m, corner_radius_m
    u_turn = (np.pi * r, -180.0 / (np.pi * r))

    def arc(radius, deg):  # deg < 0: left
        return (abs(np.radians(deg)) * radius, deg / (abs(np.radians(deg)) * radius))

    if shape == "racetrack":  # out, U-turn, back 2 r to the side, U-turn home
        fixed, rel = 2 * u_turn[0], np.array([1.0, 1.0])
        lap = lambda a: [(a, 0.0), u_turn, (a, 0.0), u_turn]  # noqa: E731
    elif shape == "room":  # a rounded rectangle, 1.5 : 1, four left corners
        fixed, rel = 4 * arc(R, -90)[0], np.array([1.5, 1.0, 1.5, 1.0])
        lap = lambda a: [(1.5 * a, 0.0), arc(R, -90), (a, 0.0), arc(R, -90), (1.5 * a, 0.0), arc(R, -90),  # noqa: E731
                         (a, 0.0), arc(R, -90)]
    elif shape == "l-corridor":  # out along a leg, left corner, second leg, U-turn, back (inside the corner), U-turn
        fixed = arc(R, -90)[0] + arc(R - 2 * r, 90)[0] + 2 * u_turn[0]
        rel = np.array([1.0, 1.0, 1.0, 1.0])
        lap = lambda a: [(a, 0.0), arc(R, -90), (a, 0.0), u_turn, (a, 0.0), arc(R - 2 * r, 90), (a, 0.0), u_turn]  # noqa: E731
    else:
        raise ConfigError(f"walk-s7: unknown walk shape {shape!r}; valid: racetrack, room, l-corridor")
    a = (length_m / laps - fixed) / rel.sum()
    if a <= 0.5:
        raise ConfigError(f"walk-s7: a {length_m:.0f} m {shape} walk in {laps} lap(s) is too short for its turns")
    return WalkPath(lap(a) * laps, heading0_deg)


@dataclass(frozen=True)
class Gait:
    """Timing and shape of the steps.

    Attributes
    ----------
    stance_s, swing_s : float
        Per foot and gait cycle: standing, then swinging [s] (the feet alternate half a cycle apart).
    stride_m : float
        Nominal stride (one foot's footprint to its next) [m].
    lateral_separation_m : float
        Distance between the feet, across the path [m].
    lift_m, pitch_amplitude_deg : float
        Foot lift and the pitch amplitude of a swing (peak pitch is 0.64 times it).
    heel_strike_peak_mps2, heel_strike_hz : float
        Peak vertical acceleration and frequency of the heel-strike shock.
    """

    stance_s: float = 0.6
    swing_s: float = 0.4
    stride_m: float = 1.4
    lateral_separation_m: float = 0.2
    lift_m: float = 0.10
    pitch_amplitude_deg: float = 35.0
    heel_strike_peak_mps2: float = 30.0
    heel_strike_hz: float = 30.0

    @property
    def cycle_s(self) -> float:
        return self.stance_s + self.swing_s


_F1 = 1.0 - 0.4 + 1.0 / 9.0  # integral of (1 - x^4)^2 over [0, 1]
_SHOCK_TAU_S = 0.01
_SHOCK_END_S = 0.3  # (x^3 e^-x at 30 tau: 6e-9 of its peak)


def _shock(tau, a, f_hz):
    """Heel-strike height ``a x^3 exp(-x) sin(2 pi f tau)`` (``x = tau / 10 ms``) and its two time derivatives."""
    x = tau / _SHOCK_TAU_S
    w = 2.0 * np.pi * f_hz
    e = np.exp(-x)
    G, dG, ddG = x ** 3 * e, (3 * x ** 2 - x ** 3) * e / _SHOCK_TAU_S, (6 * x - 6 * x ** 2 + x ** 3) * e / _SHOCK_TAU_S ** 2
    sw, cw = np.sin(w * tau), np.cos(w * tau)
    return a * G * sw, a * (dG * sw + G * w * cw), a * (ddG * sw + 2 * dG * w * cw - G * w * w * sw)


def _progress(u):
    """Swing progress 0 -> 1 and its first two derivatives with respect to ``u``."""
    x = 2.0 * u - 1.0
    F = lambda z: z - 0.4 * z ** 5 + z ** 9 / 9.0  # noqa: E731
    f = (1.0 - x ** 4) ** 2
    return (F(x) + _F1) / (2 * _F1), f / _F1, -16.0 * x ** 3 * (1.0 - x ** 4) / _F1


class FootTrajectory:
    """True motion of one foot (duck-types :class:`fgnav.sim.trajectory.Trajectory`).

    Parameters
    ----------
    footprints_en : (S+1, 2) float
        Footprints in order (east, north) [m] in the working frame.
    headings_rad : (S+1,) float
        The foot's heading on each footprint (unwrapped).
    swing_start_s : (S,) float
        Start of the swing from footprint ``k`` to ``k+1`` [s].
    gait : Gait
    lat0_deg, lon0_deg, h0_m : float
        The working frame's origin (the floor is at ``h0_m``).
    """

    def __init__(self, footprints_en, headings_rad, swing_start_s, gait: Gait, lat0_deg, lon0_deg, h0_m):
        self.fp = np.asarray(footprints_en, float)
        self.psi = np.asarray(headings_rad, float)
        self.t_sw = np.asarray(swing_start_s, float)
        self.g = gait
        self.lat0_deg, self.lon0_deg, self.h0_m = float(lat0_deg), float(lon0_deg), float(h0_m)
        M, N = radii_of_curvature(self.lat0_deg)
        self.M, self.N = float(M), float(N)
        # the shock's amplitude: its acceleration's peak (found on a 10 us grid) is the declared one
        _, _, acc = _shock(np.arange(0.0, _SHOCK_END_S, 1e-5), 1.0, gait.heel_strike_hz)
        self._shock_a = gait.heel_strike_peak_mps2 / float(np.abs(acc).max())

    def _enu(self, t):
        """Position, velocity, acceleration (N, 3) [m, m/s, m/s^2] in the working frame; pitch, heading and rates."""
        g = self.g
        T = g.swing_s
        k = np.searchsorted(self.t_sw, t, side="right") - 1  # last swing started
        u = np.where(k >= 0, (t - self.t_sw[np.maximum(k, 0)]) / T, 0.0)
        swinging = (k >= 0) & (u < 1.0)
        kk = np.maximum(k, 0)
        # standing: on footprint k+1 after swing k (k = -1: the first footprint)
        fp_i = np.where(k >= 0, kk + 1, 0)
        p = np.column_stack([self.fp[fp_i], np.zeros(len(t))])
        v = np.zeros((len(t), 3))
        a = np.zeros((len(t), 3))
        pitch = np.zeros(len(t))
        dpitch = np.zeros(len(t))
        head = self.psi[fp_i].copy()
        dhead = np.zeros(len(t))
        if swinging.any():
            s = swinging
            us = u[s]
            A, B = self.fp[kk[s]], self.fp[kk[s] + 1]
            P, dP, ddP = _progress(us)
            p[s, :2] = A + (B - A) * P[:, None]
            v[s, :2] = (B - A) * (dP / T)[:, None]
            a[s, :2] = (B - A) * (ddP / T ** 2)[:, None]
            sn, cs = np.sin(np.pi * us), np.cos(np.pi * us)
            p[s, 2] = g.lift_m * sn ** 4
            v[s, 2] = g.lift_m * 4 * np.pi * sn ** 3 * cs / T
            a[s, 2] = g.lift_m * 4 * np.pi ** 2 * (3 * sn ** 2 * cs ** 2 - sn ** 4) / T ** 2
            Ap = np.radians(g.pitch_amplitude_deg)
            s2 = np.sin(2 * np.pi * us)
            pitch[s] = -Ap * s2 * sn ** 2
            dpitch[s] = -Ap * np.pi * (2 * np.cos(2 * np.pi * us) * sn ** 2 + s2 * s2) / T
            S = us ** 3 * (10 - 15 * us + 6 * us ** 2)
            dS = 30 * us ** 2 * (1 - us) ** 2
            dpsi = self.psi[kk[s] + 1] - self.psi[kk[s]]
            head[s] = self.psi[kk[s]] + dpsi * S
            dhead[s] = dpsi * dS / T
        tau = t - (self.t_sw[kk] + T)
        shock = (k >= 0) & (tau >= 0.0) & (tau < _SHOCK_END_S)
        if shock.any():
            z, dz, ddz = _shock(tau[shock], self._shock_a, g.heel_strike_hz)
            p[shock, 2] += z
            v[shock, 2] += dz
            a[shock, 2] += ddz
        return p, v, a, pitch, dpitch, head, dhead

    def kinematics(self, t) -> Kinematics:
        t = np.asarray(t, float).ravel()
        p, v, a, pitch, dpitch, head, dhead = self._enu(t)
        lat = np.radians(self.lat0_deg) + p[:, 1] / (self.M + self.h0_m)
        lon = np.radians(self.lon0_deg) + p[:, 0] / ((self.N + self.h0_m) * np.cos(np.radians(self.lat0_deg)))
        rph = np.column_stack([np.zeros(len(t)), pitch, head])
        drph = np.column_stack([np.zeros(len(t)), dpitch, dhead])
        return Kinematics(t, lat, lon, self.h0_m + p[:, 2], v, a, rph, drph)

    def truth(self, t) -> Truth:
        k = self.kinematics(t)
        rph = np.degrees(k.rph_rad)
        rph[:, 2] = np.mod(rph[:, 2], 360.0)
        return Truth(k.t_s, k.lat_deg, k.lon_deg, k.h_m, k.v_n, rph)

    def distance_m(self, t0: float = -np.inf, t1: float = np.inf) -> float:
        """Horizontal distance walked between ``t0`` and ``t1`` (whole swings) [m]."""
        m = (self.t_sw >= t0) & (self.t_sw + self.g.swing_s <= t1)
        return float(np.linalg.norm(np.diff(self.fp, axis=0)[m], axis=1).sum())


#: What ``walk-s7``'s simulated feet do in stance, written into its ``dataset.yaml`` as a walker would
#: declare it (``declare_feet``; docs/pedestrian.md#the-walk-s7-preset), read off the simulator's truth:
#: the foot is still in stance horizontally and in rotation, and moves vertically only in the heel
#: strike's ringing (0.005 m/s RMS at the first keyframe of the stances SHOE finds), which a trim of
#: 0.05 s at both ends of each stance leaves out: the true velocity at the stance keyframes is then
#: 4e-5 m/s RMS (1.1e-4 at the first; l-corridor-x2, seed 0), declared as 1e-4 m/s; it does not slide
#: (0.0005 m/sqrt(s), a floor for a foot exactly still).  The rotation hold stays fgnav's default
#: (0.05 deg/sqrt(s)): a floor of 0.005 made the S7 table (no magnetometer) worse on four walks of six
#: (l-corridor-333 two feet 0.175 -> 0.321 m RMS).  The feet's distance at mid-swing comes from the gait
#: (:meth:`WalkS7.mid_swing_distance_m`)
WALKER_STANCE = {"speed_sigma_mps": 1e-4, "hold_m_per_sqrt_s": 0.0005, "trim_s": 0.05}


@dataclass(frozen=True)
class WalkS7(Scenario):
    """S7: a pedestrian's closed indoor walk, an MPU-9250-class IMU on each instep, no GNSS.

    Attributes
    ----------
    walk : str
        One of :data:`WALKS`; ``duration_s`` 0 takes its S7 duration.
    feet : tuple of str
        The feet written (``("left", "right")``, or one of them).
    gait : Gait
    standstill_s : float
        Both feet still at the start and (at least) at the end [s].
    heading_deg : float
        Direction of the first leg (clockwise from north).
    """

    name: str = "walk-s7"
    description: str = "simulated closed indoor walk, S7 scenario (foot-mounted MPU-9250-class IMUs, no GNSS)"
    origin_lat_deg: float = 55.70
    origin_lon_deg: float = 37.53
    origin_h_m: float = 150.0
    duration_s: float = 0.0
    truth_rate_hz: float = 200.0  # the IMU's: a swing turns the foot by 5 deg in 10 ms
    imu: ImuSpec = field(default_factory=lambda: ImuSpec(**MPU9250))
    walk: str = "straight-93"
    feet: tuple = ("left", "right")
    gait: Gait = field(default_factory=Gait)
    standstill_s: float = 10.0
    heading_deg: float = 30.0
    #: write ``mag_<foot>.csv`` and the field (``pedestrian.magnetometer``): the smoother then uses them
    magnetometer: bool = True
    #: declare the (simulated, flat) floor: ``pedestrian.flat_floor``
    flat_floor: bool = False
    #: declare what the simulated feet do (:data:`WALKER_STANCE`, the feet's distance at mid-swing, the magnetometer's noise) as a walker
    #: would; False: the pedestrian section without them (fgnav's defaults, docs/pedestrian.md#consistency)
    declare_feet: bool = True
    mag: MagSpec = field(default_factory=MagSpec)

    @property
    def walk_duration_s(self) -> float:
        if self.walk not in WALKS:
            raise ConfigError(f"walk-s7: unknown walk {self.walk!r}; valid: {', '.join(WALKS)}")
        return float(self.duration_s or WALKS[self.walk][2])

    def route(self) -> Route:
        return Route(None, (), {}, {})

    def plan(self) -> tuple[WalkPath, dict]:
        """The path and each foot's footprints, headings and swing start times."""
        shape, laps, _ = WALKS[self.walk] if self.walk in WALKS else (None, 0, 0)
        D, g = self.walk_duration_s, self.gait
        n = int(np.floor((D - 2 * self.standstill_s - g.swing_s) / g.cycle_s))
        if n < 4:
            raise ConfigError(f"walk-s7: {D:g} s leaves no time to walk after {self.standstill_s:g} s standstills")
        path = walk_path(shape, laps, n * g.stride_m, self.heading_deg)
        L = path.total_m / n
        t0 = self.standstill_s
        s_right = np.arange(n + 1) * L
        s_left = np.concatenate([[0.0], (np.arange(n) + 0.5) * L, [n * L]])
        sw_left = t0 + np.arange(n + 1) * g.cycle_s
        sw_right = t0 + np.arange(n) * g.cycle_s + 0.5 * g.cycle_s
        feet = {}
        for name, s, t_sw, side in (("left", s_left, sw_left, 1.0), ("right", s_right, sw_right, -1.0)):
            en, psi = path.at(s)
            left_normal = np.column_stack([-np.cos(psi), np.sin(psi)])
            feet[name] = (en + side * 0.5 * g.lateral_separation_m * left_normal, psi, t_sw)
        return path, feet

    @property
    def foot_names(self) -> tuple[str, ...]:
        """``feet`` as a tuple (``--set feet=left`` gives a string, ``left,right`` a comma-separated one)."""
        names = tuple(x.strip() for x in self.feet.split(",")) if isinstance(self.feet, str) else tuple(self.feet)
        if not names or not set(names) <= {"left", "right"} or len(set(names)) != len(names):
            raise ConfigError(f"walk-s7: feet must be left, right or both, got {self.feet!r}")
        return names

    def foot_trajectories(self) -> dict[str, FootTrajectory]:
        _, plan = self.plan()
        return {name: FootTrajectory(*plan[name], self.gait, self.origin_lat_deg, self.origin_lon_deg, self.origin_h_m)
                for name in self.foot_names}

    def assumptions(self) -> list[str]:
        i, g = self.imu, self.gait
        return [
            f"IMU: MPU-9250 datasheet noise (gyro 0.01 deg/s/sqrt(Hz) = {i.gyro_arw_deg_per_sqrt_h:g} deg/sqrt(h), "
            f"accelerometer 300 ug/sqrt(Hz) = {i.accel_vrw_mps_per_sqrt_h:.3g} m/s/sqrt(h)); turn-on biases "
            f"{i.gyro_bias_initial_sigma_deg_per_h / 3600:.3g} deg/s and {i.accel_bias_initial_sigma_mps2:.3g} m/s^2 "
            "(1 sigma: the datasheet's +-5 deg/s and +-60 mg as 3 sigma); bias instability "
            f"{i.gyro_bias_instability_deg_per_h:g} deg/h and {i.accel_bias_instability_mps2:.3g} m/s^2 as Gauss-Markov "
            f"processes of {i.gyro_bias_corr_time_s:g} s (not in the datasheet; the order of published Allan "
            f"deviations); {i.rate_hz:g} Hz; each foot's errors drawn independently.",
            f"Gait: stance {g.stance_s:g} s (foot flat and still but for the heel-strike shock, peak "
            f"{g.heel_strike_peak_mps2:g} m/s^2 at {g.heel_strike_hz:g} Hz), swing {g.swing_s:g} s, stride about "
            f"{g.stride_m:g} m (peak foot speed about {g.stride_m / _F1 / g.swing_s:.1f} m/s), lift {g.lift_m:g} m, "
            f"pitch up to {0.64 * g.pitch_amplitude_deg:.0f} deg, feet {g.lateral_separation_m:g} m apart; the left "
            "foot half a stride behind the right.",
            "The S7 walks' shapes (not their sizes) are from the issue: the path length is what the walker covers in "
            f"the S7 duration at this gait after {self.standstill_s:g} s standstills; the U-turns of a there-and-back "
            "are walked as a loop of 0.8 m radius, so that the walk ends where it began (closed).",
            "Flat floor, no GNSS."
            + (f" Magnetometer (AK8963) at {self.mag.rate_hz:g} Hz in the body frame, {self.mag.noise_uT:g} uT noise "
               f"(assumed), field {self.mag.intensity_uT:g} uT, declination {self.mag.declination_deg:g} deg, inclination "
               f"{self.mag.inclination_deg:g} deg (declared), hard iron {self.mag.hard_iron_uT:g} uT (declared as "
               f"calibrated), indoor disturbances {self.mag.disturbance_uT:g} uT (not declared; fgnav/sim/walk_mag.py)."
               if self.magnetometer else " No magnetometer."),
            "The declared start of each foot (dataset.yaml) is its true one with an error drawn within the stated "
            "sigmas (pedestrian.start_sigma_m horizontally, pedestrian.start_heading_sigma_deg), independently per foot.",
        ]

    def simulate_dataset(self, out_dir, seed: int = 0) -> Path:
        """Write the walk: ``imu_<foot>.csv``, ``truth_<foot>.csv``, ``truth_imu_bias_<foot>.csv``, README."""
        D = self.walk_duration_s
        spec = self.imu
        t = np.arange(int(round(D * spec.rate_hz)) + 1) / spec.rate_hz
        t_truth = np.arange(int(np.floor(D * self.truth_rate_hz + 1e-9)) + 1) / self.truth_rate_hz
        tables, feet_cfg, first = {}, [], None
        ped = PedestrianConfig(feet=[FootConfig(name="x", imu_file="x")], closed_loop=True)  # its default sigmas
        frame = LocalFrame(self.origin_lat_deg, self.origin_lon_deg, self.origin_h_m)
        path, _ = self.plan()
        blobs = disturbances(self.mag, path.at(np.linspace(0.0, path.total_m, 2000))[0], stream(seed, "walk.mag.field"))
        for n, (name, traj) in enumerate(self.foot_trajectories().items()):
            gyro_b, accel_b = ideal_imu(traj, t, 1.0 / spec.rate_hz)
            errors = realise_errors(spec, t, _foot_seed(seed, n)) if spec.errors else None
            gyro_s, accel_s = measure(spec, gyro_b, accel_b, errors)
            tables[f"imu_{name}.csv"] = imu_frame(t, gyro_s, accel_s)
            tables[f"truth_{name}.csv"] = truth_frame(traj.truth(t_truth))
            if errors is not None:
                idx = np.arange(0, len(t), int(spec.rate_hz))
                bg, ba = errors.gyro_bias_s[idx] @ spec.R_bs.T, errors.accel_bias_s[idx] @ spec.R_bs.T
                tables[f"truth_imu_bias_{name}.csv"] = pd.DataFrame(
                    {"t_s": t[idx], **{f"bg{a}_radps": bg[:, i] for i, a in enumerate("xyz")},
                     **{f"ba{a}_mps2": ba[:, i] for i, a in enumerate("xyz")}})
            # what a walker declares: the start spot and heading as measured, within the stated sigmas
            known = stream(seed, f"walk.{name}.start").standard_normal(3)
            start = np.append(traj.fp[0] + known[:2] * ped.start_sigma_m, 0.0)
            heading = np.degrees(traj.psi[0]) + known[2] * ped.start_heading_sigma_deg
            mag = {}
            if self.magnetometer:
                rng = stream(seed, f"walk.{name}.mag")
                d = rng.standard_normal(3)
                hard = (self.mag.hard_iron_uT if spec.errors else 0.0) * d / np.linalg.norm(d)
                tables[f"mag_{name}.csv"] = magnetometer_table(self.mag, traj, frame, blobs, hard, rng, D, spec.errors)
                mag = {"mag_file": f"mag_{name}.csv", "mag_hard_iron_uT": tuple(float(x) for x in hard)}
            feet_cfg.append(FootConfig(name=name, imu_file=f"imu_{name}.csv", truth_file=f"truth_{name}.csv",
                                       start_enu_m=tuple(float(x) for x in start), start_heading_deg=float(heading % 360.0),
                                       **mag))
            first = first or name
        cfg = DatasetConfig(
            name=self.name, description=f"{self.description}: {self.walk}",
            origin=Origin(lat_deg=self.origin_lat_deg, lon_deg=self.origin_lon_deg, h_m=self.origin_h_m),
            imu=ImuConfig(file=f"imu_{first}.csv", format="rate", rate_hz=spec.rate_hz, axes=spec.yaml_axes, noise=spec.noise),
            truth=TruthConfig(file=f"truth_{first}.csv", description=f"exact simulated trajectory of the {first} foot's IMU"),
            pedestrian=ped.model_copy(update={"feet": feet_cfg, "flat_floor": bool(self.flat_floor),
                                              "magnetometer": self._mag_declared(), **self._feet_declared()}),
        )
        imu_table = tables.pop(f"imu_{first}.csv")
        tables.pop(f"truth_{first}.csv")
        truth_first = self.foot_trajectories()[first].truth(t_truth)
        return write_dataset(out_dir, cfg, imu_table, truth=truth_first, extra_tables=tables,
                             readme=self._readme(seed, D))

    def mid_swing_distance_m(self) -> tuple[float, float]:
        """The feet's 3-D distance when the swinging foot passes the standing one, mean and standard
        deviation over the walk's swings [m], from the truth at each swing's middle: beside it
        (``lateral_separation_m`` across) at its full lift (``lift_m``), ``hypot(0.2, 0.1) = 0.224`` m on
        the straight, other on the turns (l-corridor-x2: 0.225 +- 0.024 m, straight-93 0.229 +- 0.044 m).
        The mean is declared, its sigma left at the default 0.15 m: the spread is a spike at 0.224 m and the
        turns, and with it as the sigma (0.024 m) the Huber kernel held the turns' steps in its linear
        part, where LM's model of it is poor: 50 iterations on l-corridor-x2 instead of 9, the same
        accuracy (horizontal RMS 0.058 m)."""
        tr = self.foot_trajectories()
        if len(tr) < 2:
            return float(np.hypot(self.gait.lateral_separation_m, self.gait.lift_m)), 0.0
        d = []
        for a, b in (("left", "right"), ("right", "left")):
            t = tr[a].t_sw + 0.5 * self.gait.swing_s
            d.append(np.linalg.norm(tr[a]._enu(t)[0] - tr[b]._enu(t)[0], axis=1))
        d = np.concatenate(d)
        return float(d.mean()), float(d.std())

    def _feet_declared(self) -> dict:
        """The pedestrian section's stance model and mid-swing distance (:data:`WALKER_STANCE`), or none."""
        if not self.declare_feet:
            return {}
        out = {"stance": StanceModel(**WALKER_STANCE)}
        if len(self.foot_names) == 2:
            out["mid_swing_distance_m"] = self.mid_swing_distance_m()[0]
        return out

    def _mag_declared(self) -> MagnetometerConfig | None:
        """The field the simulator used; declared, also the magnetometer's white noise (the simulator's
        ``MagSpec.noise_uT``, stated as the sensor's figure also when errors are off, as ``imu.noise`` is)
        and no further error of a stance's mean: the simulated field is the declared one (indoor
        disturbances, when simulated, are not declared: the kernel has them to reject)."""
        if not self.magnetometer:
            return None
        m = self.mag
        noise = {"sigma_uT": 0.0, "noise_uT": m.noise_uT} if self.declare_feet else {}
        return MagnetometerConfig(declination_deg=m.declination_deg, inclination_deg=m.inclination_deg,
                                  intensity_uT=m.intensity_uT, **noise)

    def _readme(self, seed: int, D: float) -> str:
        path, _ = self.plan()
        dist = {n: tr.distance_m() for n, tr in self.foot_trajectories().items()}
        return "\n".join([
            f"# {self.name}: {self.walk} (simulated)\n", f"{self.description}.\n",
            f"Generated by `fgnav.sim.simulate({self.name!r}, seed={seed}, walk={self.walk!r}, duration_s={D:g})`; "
            f"path {path.total_m:.1f} m, feet walked {', '.join(f'{n} {d:.1f} m' for n, d in dist.items())}; "
            "closed (ends where it began).\n",
            f"Files: `imu_<foot>.csv` ({self.imu.rate_hz:g} Hz rates, {self.imu.axes}), `truth_<foot>.csv` (the foot's IMU), "
            "`truth_imu_bias_<foot>.csv` (1 Hz), `mag_<foot>.csv` (magnetometer, uT, body axes x forward, y left, "
            "z up, when written); the `pedestrian` section of dataset.yaml names the feet, their "
            "starting spot and heading (docs/pedestrian.md).\n",
            "## Assumptions\n", *[f"- {a}" for a in self.assumptions()], "",
            "Run with `fgnav run DATASET --out OUT` (ZUPT smoother, both feet, closure).\n"])


def _foot_seed(seed: int, n: int) -> int:
    """Seed of foot ``n``'s IMU errors: the run's seed for the first, derived ones for the others."""
    return int(seed) if n == 0 else int(np.random.SeedSequence([int(seed), n]).generate_state(1)[0])
