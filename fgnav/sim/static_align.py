"""Preset ``static-align-s10``: a navigation-grade IMU standing on a vehicle with engine vibration and sway.

The vehicle is parked (GNSS sees it standing), but its body is never still:

- **wind sway**: roll, pitch (and a little yaw) as sums of sinusoids of random frequency (0.25-2 Hz),
  phase and amplitude, scaled to the given RMS;
- **crew moving**: at Poisson times, a step of the mean roll and pitch (people boarding, shifting
  their weight) followed by the damped oscillation of the suspension (1.5 Hz, damping ratio 0.3);
- **engine vibration**: angular vibration about the three axes and linear vibration (vertical,
  lateral) at distinct frequencies between 24 and 49 Hz;
- the IMU sits ``pivot_height_m`` above the roll/pitch pivot, so the sway also moves it
  (millimetres).

Every motion is analytic (values and derivatives in closed form), so the ideal IMU of
:mod:`fgnav.sim.imu` is exact: the gyros see the disturbance rates, the accelerometers the
disturbance accelerations.  Distinct frequencies per axis keep the motion free of secular coning and
sculling (which a real strapdown algorithm handles with sub-sample corrections).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..earth import radii_of_curvature
from ..recording import Truth
from .gnss import GnssSpec
from .imu_errors import ImuSpec
from .motion import InitialMotion, MotionProfile, Segment
from .rng import stream
from .scenario import Route, Scenario
from .trajectory import Kinematics, VehicleModel

#: navigation-grade (ring-laser-gyro class, e.g. HG9900) figures: 0.003 deg/h gyro bias, 0.002 deg/sqrt(h)
#: ARW, 25 micro-g accelerometer bias
NAV_GRADE = dict(
    rate_hz=200.0,
    gyro_arw_deg_per_sqrt_h=0.002,
    accel_vrw_mps_per_sqrt_h=0.01,
    gyro_bias_initial_sigma_deg_per_h=0.003,
    accel_bias_initial_sigma_mps2=2.5e-4,
    gyro_bias_instability_deg_per_h=0.001,
    gyro_bias_corr_time_s=3600.0,
    accel_bias_instability_mps2=5e-5,
    accel_bias_corr_time_s=3600.0,
)


class Wave:
    """``x(t) = sum A sin(w t + phi) + sum_k D_k s((t - t_k))`` with ``s`` a damped step response.

    ``s(tau) = 1 - exp(-a tau) (cos(wd tau) + a / wd sin(wd tau))`` for ``tau > 0`` (0 before), with
    ``a = zeta wn``, ``wd = wn sqrt(1 - zeta^2)``: continuous with a continuous first derivative.
    """

    def __init__(self, amp=(), omega=(), phase=(), step_t=(), step_size=(), wn: float = 2 * np.pi * 1.5, zeta: float = 0.3):
        self.A, self.w, self.p = (np.asarray(x, float) for x in (amp, omega, phase))
        self.tk, self.dk = np.asarray(step_t, float), np.asarray(step_size, float)
        self.wn, self.zeta = wn, zeta

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, x', x'')`` at times ``t`` (1-D)."""
        t = np.asarray(t, float)[:, None]
        arg = self.w[None, :] * t + self.p[None, :]
        s, c = np.sin(arg), np.cos(arg)
        x = (self.A * s).sum(axis=1)
        dx = (self.A * self.w * c).sum(axis=1)
        ddx = -(self.A * self.w**2 * s).sum(axis=1)
        if len(self.tk):
            a = self.zeta * self.wn
            wd = self.wn * np.sqrt(1 - self.zeta**2)
            tau = t - self.tk[None, :]
            on = tau > 0
            tau = np.where(on, tau, 0.0)
            e = np.exp(-a * tau)
            cs, sn = np.cos(wd * tau), np.sin(wd * tau)
            k = self.wn**2 / wd
            x = x + (np.where(on, 1 - e * (cs + a / wd * sn), 0.0) * self.dk).sum(axis=1)
            dx = dx + (np.where(on, k * e * sn, 0.0) * self.dk).sum(axis=1)
            ddx = ddx + (np.where(on, k * e * (wd * cs - a * sn), 0.0) * self.dk).sum(axis=1)
        return x, dx, ddx


@dataclass(frozen=True)
class Disturbances:
    """A disturbed base (see the module docstring); angles in degrees, accelerations in m/s^2."""

    sway_roll_rms_deg: float = 0.06
    sway_pitch_rms_deg: float = 0.03
    sway_yaw_rms_deg: float = 0.01
    sway_freq_hz: tuple = (0.25, 2.0)
    sway_components: int = 8
    crew_rate_per_h: float = 20.0
    crew_step_deg: tuple = (0.02, 0.1)
    engine_angular_deg: tuple = (0.003, 0.002, 0.001)  #: roll, pitch, yaw amplitude
    engine_angular_hz: tuple = (24.3, 31.7, 27.1)
    engine_linear_mps2: tuple = (0.0, 0.1, 0.3)  #: forward, left, up acceleration amplitude
    engine_linear_hz: tuple = (0.0, 36.9, 48.6)
    pivot_height_m: float = 1.0

    def waves(self, seed: int, t_end_s: float) -> dict[str, Wave]:
        """The disturbance of each channel: ``roll``, ``pitch``, ``yaw`` [rad], ``fwd``, ``left``, ``up`` [m]."""
        rng = stream(seed, "base.sway")
        rng_c = stream(seed, "base.crew")
        rng_e = stream(seed, "base.engine")
        out = {}
        n_c = rng_c.poisson(self.crew_rate_per_h * t_end_s / 3600.0)
        t_c = np.sort(rng_c.uniform(0.0, t_end_s, n_c))
        steps = {ax: rng_c.uniform(*self.crew_step_deg, n_c) * rng_c.choice([-1.0, 1.0], n_c) for ax in ("roll", "pitch")}
        for i, (ax, rms) in enumerate((("roll", self.sway_roll_rms_deg), ("pitch", self.sway_pitch_rms_deg), ("yaw", self.sway_yaw_rms_deg))):
            n = self.sway_components
            f = rng.uniform(*self.sway_freq_hz, n)
            a = rng.rayleigh(1.0, n)
            a *= np.radians(rms) * np.sqrt(2.0) / np.sqrt(np.sum(a**2))  # RMS of the sum = rms
            ph = rng.uniform(0, 2 * np.pi, n)
            amp = np.append(a, np.radians(self.engine_angular_deg[i]))
            om = np.append(2 * np.pi * f, 2 * np.pi * self.engine_angular_hz[i])
            ph = np.append(ph, rng_e.uniform(0, 2 * np.pi))
            st = np.radians(steps[ax]) if ax in steps else np.empty(0)
            out[ax] = Wave(amp, om, ph, t_c if ax in steps else np.empty(0), st)
        for i, ax in enumerate(("fwd", "left", "up")):
            acc, hz = self.engine_linear_mps2[i], self.engine_linear_hz[i]
            if acc > 0 and hz > 0:
                w = 2 * np.pi * hz
                out[ax] = Wave([acc / w**2], [w], [rng_e.uniform(0, 2 * np.pi)])
            else:
                out[ax] = Wave()
        return out


class DisturbedBase:
    """True motion of a parked vehicle's IMU on a disturbed base (duck-types :class:`fgnav.sim.trajectory.Trajectory`).

    Parameters
    ----------
    lat0_deg, lon0_deg, h0_m : float
        Mean IMU position.
    rph0_deg : (3,) float
        Mean roll, pitch, heading [deg].
    disturbances : Disturbances
    seed : int
    t_end_s : float
    """

    def __init__(self, lat0_deg, lon0_deg, h0_m, rph0_deg, disturbances: Disturbances, seed: int, t_end_s: float):
        self.lat0_deg, self.lon0_deg, self.h0_m = float(lat0_deg), float(lon0_deg), float(h0_m)
        self.rph0 = np.radians(np.asarray(rph0_deg, float))
        self.d = disturbances
        self.w = disturbances.waves(seed, t_end_s)
        self.t_end_s = float(t_end_s)
        self.M, self.N = (float(x) for x in radii_of_curvature(self.lat0_deg))

    def kinematics(self, t) -> Kinematics:
        t = np.asarray(t, float).ravel()
        r, dr, ddr = self.w["roll"](t)
        p, dp, ddp = self.w["pitch"](t)
        y, dy, _ = self.w["yaw"](t)
        h = self.d.pivot_height_m
        fwd = [-h * p, -h * dp, -h * ddp]  # nose up moves the IMU back, right side down moves it right
        left = [-h * r, -h * dr, -h * ddr]
        for k in range(3):
            fwd[k] = fwd[k] + self.w["fwd"](t)[k]
            left[k] = left[k] + self.w["left"](t)[k]
        up = self.w["up"](t)
        psi = self.rph0[2]
        f_n, l_n = np.array([np.sin(psi), np.cos(psi), 0.0]), np.array([-np.cos(psi), np.sin(psi), 0.0])
        d = [np.outer(fwd[k], f_n) + np.outer(left[k], l_n) + np.outer(up[k], [0, 0, 1.0]) for k in range(3)]
        lat = np.radians(self.lat0_deg) + d[0][:, 1] / (self.M + self.h0_m)
        lon = np.radians(self.lon0_deg) + d[0][:, 0] / ((self.N + self.h0_m) * np.cos(np.radians(self.lat0_deg)))
        rph = np.column_stack([self.rph0[0] + r, self.rph0[1] + p, self.rph0[2] + y])
        drph = np.column_stack([dr, dp, dy])
        return Kinematics(t, lat, lon, self.h0_m + d[0][:, 2], d[1], d[2], rph, drph)

    def truth(self, t) -> Truth:
        k = self.kinematics(t)
        rph = np.degrees(k.rph_rad)
        rph[:, 2] = np.mod(rph[:, 2], 360.0)
        return Truth(k.t_s, k.lat_deg, k.lon_deg, k.h_m, k.v_n, rph)

    def distance_m(self, t0: float, t1: float, step_s: float = 0.05) -> float:
        t = np.arange(t0, t1 + 1e-9, step_s)
        v = np.linalg.norm(self.kinematics(t).v_n, axis=1)
        return float(np.trapezoid(v, t))


@dataclass(frozen=True)
class StaticAlignS10(Scenario):
    """S10: navigation-grade IMU on a parked vehicle with engine vibration, wind sway and crew moving.

    Attributes
    ----------
    roll_deg, pitch_deg, heading_deg : float
        Mean attitude of the parked vehicle.
    disturbances : Disturbances
    """

    name: str = "static-align-s10"
    description: str = "simulated static alignment of a navigation-grade IMU on a disturbed base, S10 scenario"
    origin_lat_deg: float = 55.70
    origin_lon_deg: float = 37.53
    origin_h_m: float = 150.0
    duration_s: float = 1200.0
    truth_rate_hz: float = 10.0
    vehicle: VehicleModel = field(default_factory=VehicleModel)
    imu: ImuSpec = field(default_factory=lambda: ImuSpec(**NAV_GRADE))
    gnss: GnssSpec = field(default_factory=lambda: GnssSpec(lever_arm_b_m=(0.0, 0.0, 1.5), outlier_probability=0.0))
    roll_deg: float = 1.2
    pitch_deg: float = -0.8
    heading_deg: float = 123.4
    disturbances: Disturbances = field(default_factory=Disturbances)

    def route(self) -> Route:
        profile = MotionProfile([Segment(float(self.duration_s), label="parked, engine running, wind, crew moving", tag="parked")],
                                InitialMotion(course_deg=self.heading_deg))
        return Route(profile, (), {"parked": (0.0, float(self.duration_s))}, {})

    def make_trajectory(self, route, t_end_s, margin_s, seed) -> DisturbedBase:
        """The disturbed-base truth (called by :func:`fgnav.sim.runner.run`)."""
        return DisturbedBase(self.origin_lat_deg, self.origin_lon_deg, self.origin_h_m,
                             (self.roll_deg, self.pitch_deg, self.heading_deg), self.disturbances, seed, t_end_s + margin_s)

    def assumptions(self) -> list[str]:
        i, d = self.imu, self.disturbances
        return [
            f"Navigation-grade IMU (ring-laser-gyro class): gyro bias {i.gyro_bias_initial_sigma_deg_per_h:g} deg/h turn-on + "
            f"{i.gyro_bias_instability_deg_per_h:g} deg/h Gauss-Markov ({i.gyro_bias_corr_time_s:g} s), ARW "
            f"{i.gyro_arw_deg_per_sqrt_h:g} deg/sqrt(h); accelerometer bias {i.accel_bias_initial_sigma_mps2:g} m/s^2, "
            f"VRW {i.accel_vrw_mps_per_sqrt_h:g} m/s/sqrt(h); {i.rate_hz:g} Hz. S10's own IMU figures are not in the issue.",
            f"Wind sway RMS roll {d.sway_roll_rms_deg:g}, pitch {d.sway_pitch_rms_deg:g}, yaw {d.sway_yaw_rms_deg:g} deg "
            f"({d.sway_components} sinusoids per axis, {d.sway_freq_hz[0]:g}-{d.sway_freq_hz[1]:g} Hz); crew moving "
            f"{d.crew_rate_per_h:g} times per hour, roll/pitch steps of {d.crew_step_deg[0]:g}-{d.crew_step_deg[1]:g} deg "
            f"with a 1.5 Hz suspension response; engine angular vibration {list(d.engine_angular_deg)} deg at "
            f"{list(d.engine_angular_hz)} Hz, linear {list(d.engine_linear_mps2)} m/s^2 at {list(d.engine_linear_hz)} Hz; "
            f"IMU {d.pivot_height_m:g} m above the pivot.",
            "The base never moves on average: the truth's mean position is fixed; the GNSS antenna is static.",
        ]
