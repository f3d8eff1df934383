"""Simulated odometer: speed, distance increments, pulse counts or wheel speeds of a road vehicle.

The odometer measures the forward speed of its measurement point ``l_b`` (body frame) along the
vehicle's longitudinal axis (the trajectory's vehicle frame, which the IMU is mounted in with the
scenario's ``vehicle.mount_pitch_deg`` / ``mount_heading_deg``; see :mod:`fgnav.sim.trajectory`)::

    u_true = e_x . R_vb (R_nb^T v_n + omega_eb_b x l_b)           (fgnav.sensors.odometer)
    s      = u_true / (1 + k(t)) + slip(t) [+ n]

- ``k``: the scale-factor error in fgnav's convention (true = (1 + k) x measured): a constant
  ``scale_factor`` plus an optional random walk;
- ``slip``: wheel-slip spikes (spin or lock), Poisson in time while moving faster than 2 m/s, a
  raised-cosine bump of random sign, size and duration;
- ``n``: white noise of each speed sample (speed and wheel forms), none while standing (a speed sensor
  reads 0 at rest);
- pulse form: the measured distance (the integral of ``s``, 4-point Gauss-Legendre per sample) counted
  in pulses of ``metres_per_pulse`` from a random phase (quantisation); distance form: the increments
  rounded to ``distance_resolution_m``;
- wheel form: each wheel at ``l_b`` plus its offset in vehicle axes (rear wheels at +-track/2, front
  wheels a wheelbase ahead); a rear wheel measures its forward speed, a steered front wheel the
  magnitude of its horizontal velocity in vehicle axes.

Random streams: ``odometer.scale_rw``, ``odometer.white``, ``odometer.slip``, ``odometer.pulse_phase``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..config import OdometerConfig, OdometerScaleFactor
from .gnss import nominal_epochs
from .imu import body_rates
from .rng import random_walk, stream
from .sensors import SensorOutput, SensorSim

#: truth file of the odometer
TRUTH_FILE = "truth_odometer.csv"


def _R_vb(pitch_rad: float, heading_rad: float) -> np.ndarray:
    ct, st, cp, sp = np.cos(pitch_rad), np.sin(pitch_rad), np.cos(heading_rad), np.sin(heading_rad)
    return np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]]) @ np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class OdometerSim(SensorSim):
    """A vehicle odometer (see the module docstring).

    Attributes
    ----------
    form : {"pulses", "speed", "distance", "wheels"}
        What ``odometer.csv`` holds.
    rate_hz : float
        Output rate (samples at ``k / rate_hz``).
    lever_arm_b_m : tuple of 3 float
        Measurement point in the body frame [m] (rear-axle centre).
    scale_factor : float
        True scale-factor error ``k`` (true speed = (1 + k) x measured), constant part.
    scale_rw_per_sqrt_h : float
        Its random walk (0: constant).
    speed_noise_mps : float
        White noise of a speed sample (speed and wheel forms) [m/s].
    metres_per_pulse : float
        Nominal pulse size (pulse form) [m].
    distance_resolution_m : float
        Rounding of the distance increments (distance form) [m].
    slip_rate_per_h : float
        Mean number of wheel-slip spikes per hour of driving.
    slip_speed_mps, slip_duration_s : tuple of 2 float
        Ranges of a spike's peak (random sign) [m/s] and length [s].
    track_m, wheelbase_m : float
        Wheel positions for the wheel form [m].
    prior_scale_sigma, prior_scale_rw_per_sqrt_h, prior_mounting_sigma_deg : float
        The calibration priors written to ``dataset.yaml`` (what a user would state).
    """

    form: str = "pulses"
    rate_hz: float = 10.0
    lever_arm_b_m: tuple = (-1.1, 0.0, -0.4)
    scale_factor: float = 0.005
    scale_rw_per_sqrt_h: float = 0.0
    speed_noise_mps: float = 0.02
    metres_per_pulse: float = 0.02
    distance_resolution_m: float = 0.001
    slip_rate_per_h: float = 12.0
    slip_speed_mps: tuple = (0.5, 2.0)
    slip_duration_s: tuple = (0.3, 1.0)
    track_m: float = 1.6
    wheelbase_m: float = 2.7
    prior_scale_sigma: float = 0.02
    prior_scale_rw_per_sqrt_h: float = 0.002
    prior_mounting_sigma_deg: float = 2.0

    def __post_init__(self):
        if self.form not in ("pulses", "speed", "distance", "wheels"):
            raise ValueError(f"odometer form must be pulses, speed, distance or wheels, got {self.form!r}")
        if not self.rate_hz > 0:
            raise ValueError(f"odometer rate_hz must be positive, got {self.rate_hz}")

    # ------------------------------------------------------------------ truth
    def _forward_speeds(self, sim, t, offsets_v=None) -> np.ndarray:
        """True forward speed of the point (and of points offset in vehicle axes), ``(N,)`` or ``(N, W)``."""
        veh = sim.scenario.vehicle
        A = _R_vb(np.radians(veh.mount_pitch_deg), np.radians(veh.mount_heading_deg))
        kin = sim.trajectory.kinematics(t)
        r = body_rates(kin)
        v_b = np.einsum("nji,nj->ni", r["R_nb"], kin.v_n)
        l_b = np.asarray(self.lever_arm_b_m, float)
        if offsets_v is None:
            u = v_b + np.cross(r["omega_eb_b"], l_b)
            return (u @ A.T)[:, 0]
        out = []
        for d_v, steered in offsets_v:
            lw = l_b + A.T @ np.asarray(d_v, float)
            u_v = (v_b + np.cross(r["omega_eb_b"], lw)) @ A.T
            out.append(np.hypot(u_v[:, 0], u_v[:, 1]) * np.sign(u_v[:, 0]) if steered else u_v[:, 0])
        return np.column_stack(out)

    def _scale(self, t, seed) -> np.ndarray:
        k = np.full(len(t), self.scale_factor)
        if self.scale_rw_per_sqrt_h > 0:
            k = k + random_walk(stream(seed, "odometer.scale_rw"), t, self.scale_rw_per_sqrt_h / 60.0)
        return k

    def _slip(self, sim, t, seed) -> np.ndarray:
        """Extra apparent speed of the wheel-slip spikes at times ``t`` [m/s]."""
        rng = stream(seed, "odometer.slip")
        D = float(sim.scenario.duration_s)
        n = rng.poisson(self.slip_rate_per_h * D / 3600.0)
        t0 = np.sort(rng.uniform(0.0, D, n))
        amp = rng.uniform(*self.slip_speed_mps, n) * rng.choice([-1.0, 1.0], n)
        dur = rng.uniform(*self.slip_duration_s, n)
        # spikes only while driving: the speed at each spike's start decides
        moving = self._forward_speeds(sim, t0) > 2.0 if n else np.zeros(0, bool)
        out = np.zeros(np.shape(t))
        for a, d, T in zip(t0[moving], amp[moving], dur[moving], strict=True):
            m = (t >= a) & (t <= a + T)
            out[m] += d * 0.5 * (1.0 - np.cos(2 * np.pi * (t[m] - a) / T))
        return out

    # ------------------------------------------------------------------ measurement
    def simulate(self, sim, seed: int) -> SensorOutput:
        D = float(sim.scenario.duration_s)
        t = nominal_epochs(self.rate_hz, D)
        dt = 1.0 / self.rate_hz
        cols = {"t_s": t}
        rng_w = stream(seed, "odometer.white")
        u_true = self._forward_speeds(sim, t)
        k = self._scale(t, seed)
        slip = self._slip(sim, t, seed)
        if self.form in ("pulses", "distance"):
            x, wq = np.polynomial.legendre.leggauss(4)
            nodes = (t[:, None] - dt + 0.5 * (x + 1.0)[None, :] * dt)
            un = self._forward_speeds(sim, nodes.ravel()).reshape(nodes.shape)
            kn = np.interp(nodes.ravel(), t, k).reshape(nodes.shape)
            sn = self._slip(sim, nodes.ravel(), seed).reshape(nodes.shape)
            inc = (0.5 * dt) * ((un / (1.0 + kn) + sn) @ wq)  # measured distance over each sample
            if self.form == "pulses":
                q = self.metres_per_pulse
                phase = stream(seed, "odometer.pulse_phase").uniform(0.0, q)
                c = np.floor((phase + np.cumsum(inc)) / q)
                cols["pulses"] = np.diff(np.concatenate([[np.floor(phase / q)], c])).astype(np.int64)
            else:
                r = self.distance_resolution_m
                c = np.round(np.cumsum(inc) / r) * r
                cols["distance_m"] = np.diff(np.concatenate([[0.0], c]))
        elif self.form == "speed":
            s = u_true / (1.0 + k) + slip
            noise = rng_w.standard_normal(len(t)) * self.speed_noise_mps
            cols["speed_mps"] = np.where(np.abs(u_true) > 1e-3, s + noise, 0.0)
        else:
            h, L = 0.5 * self.track_m, self.wheelbase_m
            wheels = [((L, h, 0.0), True), ((L, -h, 0.0), True), ((0.0, h, 0.0), False), ((0.0, -h, 0.0), False)]
            u = self._forward_speeds(sim, t, wheels)
            noise = rng_w.standard_normal(u.shape) * self.speed_noise_mps
            meas = np.where(np.abs(u) > 1e-3, u / (1.0 + k[:, None]) + slip[:, None] + noise, 0.0)
            for j, c in enumerate(("fl_mps", "fr_mps", "rl_mps", "rr_mps")):
                cols[c] = meas[:, j]
        table = pd.DataFrame(cols)
        veh = sim.scenario.vehicle
        truth = pd.DataFrame({"t_s": t, "speed_true_mps": u_true, "scale_factor": k, "slip_mps": slip,
                              "mount_pitch_deg": veh.mount_pitch_deg, "mount_heading_deg": veh.mount_heading_deg})
        cfg = OdometerConfig(
            file="odometer.csv", rate_hz=self.rate_hz, wheels="rear",
            metres_per_pulse=self.metres_per_pulse if self.form == "pulses" else None,
            lever_arm_b_m=tuple(float(x) for x in self.lever_arm_b_m), nhc_point_b_m=(0.0, 0.0, 0.0),
            mounting_sigma_deg=self.prior_mounting_sigma_deg,
            speed_sigma_mps=self.speed_noise_mps,
            distance_sigma_m=self.distance_resolution_m / np.sqrt(12.0) if self.form == "distance" else 0.0,
            scale_factor=OdometerScaleFactor(initial_sigma=self.prior_scale_sigma, rw_per_sqrt_h=self.prior_scale_rw_per_sqrt_h),
        )
        n_slip = int(np.sum(np.diff(np.concatenate([[0], (np.abs(slip) > 0).astype(int)])) == 1))
        readme = (
            f"Odometer ({self.form}, {self.rate_hz:g} Hz, `odometer.csv`): forward speed of the point "
            f"{list(self.lever_arm_b_m)} m (body frame) along the vehicle's axis, which points "
            f"{veh.mount_pitch_deg:g} deg up and {veh.mount_heading_deg:g} deg clockwise from the IMU's x axis "
            f"(vehicle.mount_pitch_deg / mount_heading_deg; dataset.yaml states 0 +- {self.prior_mounting_sigma_deg:g} deg). "
            f"True scale-factor error k = {self.scale_factor:+g} (true speed = (1 + k) x measured"
            + (f", plus a random walk of {self.scale_rw_per_sqrt_h:g}/sqrt(h)" if self.scale_rw_per_sqrt_h > 0 else "")
            + f"); prior N(0, {self.prior_scale_sigma:g}^2) with a random walk of {self.prior_scale_rw_per_sqrt_h:g}/sqrt(h). "
            + {"pulses": f"Pulses of {self.metres_per_pulse:g} m counted from a random phase (quantisation). ",
               "distance": f"Distance increments rounded to {self.distance_resolution_m:g} m. ",
               "speed": f"White speed noise {self.speed_noise_mps:g} m/s per sample (0 at rest). ",
               "wheels": f"Four wheel speeds (track {self.track_m:g} m, wheelbase {self.wheelbase_m:g} m; front wheels "
                         f"steered), white noise {self.speed_noise_mps:g} m/s each. "}[self.form]
            + f"Wheel-slip spikes: {n_slip} (rate {self.slip_rate_per_h:g}/h while faster than 2 m/s, peak "
            f"{self.slip_speed_mps[0]:g}-{self.slip_speed_mps[1]:g} m/s of random sign, {self.slip_duration_s[0]:g}-"
            f"{self.slip_duration_s[1]:g} s). The vehicle obeys the non-holonomic constraint at the IMU (body origin, "
            f"dataset.yaml odometer.nhc_point_b_m) up to its lateral slip of {veh.slip_deg_per_mps2:g} deg per m/s^2 of "
            f"lateral acceleration. `{TRUTH_FILE}`: true forward speed of the point, k(t), slip, mounting angles."
        )
        return SensorOutput("odometer", cfg, {"odometer.csv": table, TRUTH_FILE: truth}, readme)
