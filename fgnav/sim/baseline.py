"""Simulated dual-antenna GNSS receiver: single-difference carrier phases and the baseline direction.

For every epoch (``rate_hz``, same time base as the IMU) and every satellite of a GPS-like
constellation (:mod:`fgnav.sim.constellation`) above the elevation mask, the master-minus-slave
carrier phase in cycles is

    phi_s = e_s . (R_nb b_b) / lambda + N_s + n + m_s(t)

- ``e_s``: line of sight to the satellite (ENU), ``b_b`` the baseline in the body frame, ``R_nb``
  the true attitude;
- ``N_s``: an arbitrary integer per satellite (what an ambiguity is), uniform in [-5, 5];
- ``n``: white noise, ``N(0, sigma_cycles^2)`` (0.05 cycles, S4);
- ``m_s``: multipath below 30 deg elevation, ``multipath_cycles * cos^4(3 el)`` (0.1 cycles, S4) times
  a sinusoid of random period (60-300 s) and phase per satellite.

The receiver's own baseline direction (``baseline.csv``) is what it computes from the same phases
with the integers known: a weighted least-squares baseline vector, its azimuth and elevation, and
their sigmas from the least-squares covariance.  On top of that the receiver output has
*artifacts* the phases do not: heading jumps (the azimuth offset by 1-2 deg for 5-20 s, Poisson in
time) and outliers (single epochs several sigmas off).  Inside GNSS outages (the scenario's
0-satellite events, a tunnel) there is nothing.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..config import BaselineConfig, BaselinePhaseConfig
from ..earth import geodetic_to_ecef
from ..sensors.baseline import (
    GPS_L1_WAVELENGTH_M,
    azimuth_elevation,
    direction_enu,
    phase_sigma_cycles,
    tangent_basis_enu,
)
from .constellation import Constellation
from .gnss import nominal_epochs
from .rng import stream
from .sensors import SensorOutput, SensorSim


@dataclass(frozen=True)
class BaselineSim(SensorSim):
    """A dual-antenna receiver (see the module docstring).

    Attributes
    ----------
    baseline_b_m : tuple of 3 float
        Master to slave antenna, body frame (FLU) [m].
    rate_hz : float
        Output rate of phases and angles.
    sigma_cycles, multipath_cycles, elevation_mask_deg, wavelength_m
        Phase model (S4 figures by default).
    phases : bool
        Also write ``baseline_phase.csv`` (and its ``dataset.yaml`` section).
    jump_rate_per_h : float
        Mean number of heading jumps per hour of output.
    jump_size_deg, jump_duration_s : tuple of 2 float
        Ranges of the jump magnitude (random sign) and duration.
    outlier_probability : float
        Per epoch.
    outlier_sigmas : tuple of 2 float
        Range of an outlier's size in its own sigmas (azimuth and elevation, random signs).
    constellation : Constellation
    """

    baseline_b_m: tuple = (0.5, 0.0, 0.0)
    rate_hz: float = 5.0
    sigma_cycles: float = 0.05
    multipath_cycles: float = 0.1
    elevation_mask_deg: float = 10.0
    wavelength_m: float = GPS_L1_WAVELENGTH_M
    phases: bool = True
    #: False: exact phases and angles (no noise, multipath, jumps or outliers); the reported sigmas stay nominal
    errors: bool = True
    jump_rate_per_h: float = 12.0
    jump_size_deg: tuple = (1.0, 2.0)
    jump_duration_s: tuple = (5.0, 20.0)
    #: jumps at given times in addition to the random ones: ``(t0_s, duration_s, size_deg)``
    scheduled_jumps: tuple = ()
    outlier_probability: float = 0.004
    outlier_sigmas: tuple = (6.0, 15.0)
    constellation: Constellation = field(default_factory=Constellation)

    def _outages(self, sim):
        sc = sim.scenario
        events = sim.route.events if sc.gnss_events is None else tuple(sc.gnss_events)
        return [(e.t0_s, e.t1_s) for e in events if e.is_outage]

    def simulate(self, sim, seed: int) -> SensorOutput:
        D = float(sim.scenario.duration_s)
        t = nominal_epochs(self.rate_hz, D)
        keep = np.ones(len(t), bool)
        for a, b in self._outages(sim):
            keep &= ~((t >= a) & (t < b))
        kin = sim.trajectory.kinematics(t)
        R_nb = kin.R_nb
        b_b = np.asarray(self.baseline_b_m, float)
        L = float(np.linalg.norm(b_b))
        b_n = R_nb @ b_b
        p_e = geodetic_to_ecef(kin.lat_deg, kin.lon_deg, kin.h_m)
        az_s, el_s = self.constellation.look_angles(t, p_e, kin.lat_deg, kin.lon_deg)
        T, N = az_s.shape
        los = direction_enu(az_s, el_s)  # (T, N, 3)
        vis = el_s >= np.radians(self.elevation_mask_deg)

        rng_n = stream(seed, "baseline.phase_noise")
        rng_m = stream(seed, "baseline.multipath")
        rng_a = stream(seed, "baseline.ambiguity")
        white = rng_n.standard_normal((T, N)) * self.sigma_cycles
        period = rng_m.uniform(60.0, 300.0, N)
        phase0 = rng_m.uniform(0.0, 2 * np.pi, N)
        mp_amp = np.where(el_s < np.radians(30.0), self.multipath_cycles * np.cos(3.0 * el_s) ** 4, 0.0)
        mp = mp_amp * np.sin(2 * np.pi * t[:, None] / period[None, :] + phase0[None, :])
        amb = rng_a.integers(-5, 6, N)
        geom = np.einsum("tni,ti->tn", los, b_n) / self.wavelength_m
        if not self.errors:
            white, mp = np.zeros_like(white), np.zeros_like(mp)
        err_cycles = white + mp
        phi = geom + amb[None, :] + err_cycles

        # the receiver: weighted least squares of the baseline vector with the integers known
        sig = phase_sigma_cycles(el_s, self.sigma_cycles, self.multipath_cycles) * self.wavelength_m
        y = (phi - amb[None, :]) * self.wavelength_m
        w = np.where(vis, 1.0 / sig**2, 0.0)
        Nmat = np.einsum("tn,tni,tnj->tij", w, los, los)
        rhs = np.einsum("tn,tni,tn->ti", w, los, y)
        enough = vis.sum(axis=1) >= 3
        keep &= enough
        Nmat[~enough] = np.eye(3)
        P = np.linalg.inv(Nmat)
        b_hat = np.einsum("tij,tj->ti", P, rhs)
        az, el = azimuth_elevation(b_hat)
        E = tangent_basis_enu(az, el)
        Pt = np.swapaxes(E, 1, 2) @ P @ E / (np.linalg.norm(b_hat, axis=1) ** 2)[:, None, None]
        s_az = np.sqrt(Pt[:, 0, 0]) / np.maximum(np.cos(el), 1e-6)
        s_el = np.sqrt(Pt[:, 1, 1])
        az_true, el_true = azimuth_elevation(b_n)

        # receiver artifacts: heading jumps and outliers
        rng_j = stream(seed, "baseline.jumps")
        n_j = rng_j.poisson(self.jump_rate_per_h * D / 3600.0)
        jump = np.zeros(T)
        jump_rows = []
        draws = [(rng_j.uniform(0.0, D), rng_j.uniform(*self.jump_duration_s),
                  rng_j.uniform(*self.jump_size_deg) * rng_j.choice([-1.0, 1.0])) for _ in range(n_j)]
        for t0, dur, size in sorted(draws + [tuple(map(float, j)) for j in self.scheduled_jumps]):
            inside = (t >= t0) & (t < t0 + dur)
            jump[inside] += np.radians(size)
            jump_rows.append((t0, dur, size))
        rng_o = stream(seed, "baseline.outliers")
        is_out = rng_o.random(T) < self.outlier_probability
        if not self.errors:
            jump[:] = 0.0
            jump_rows = []
            is_out[:] = False
        k_az = rng_o.uniform(*self.outlier_sigmas, T) * rng_o.choice([-1.0, 1.0], T)
        k_el = rng_o.uniform(*self.outlier_sigmas, T) * rng_o.choice([-1.0, 1.0], T)
        az_out = np.mod(az + jump + np.where(is_out, k_az * s_az, 0.0), 2 * np.pi)
        el_out = np.clip(el + np.where(is_out, k_el * s_el, 0.0), -np.pi / 2, np.pi / 2)

        k = keep
        table = pd.DataFrame({"t_s": t[k], "azimuth_deg": np.degrees(az_out[k]), "elevation_deg": np.degrees(el_out[k]),
                              "sigma_az_deg": np.degrees(s_az[k]), "sigma_el_deg": np.degrees(s_el[k])})

        def wrap(x):
            return np.mod(x + np.pi, 2 * np.pi) - np.pi

        truth = pd.DataFrame({"t_s": t[k], "azimuth_deg": np.degrees(az_true[k]), "elevation_deg": np.degrees(el_true[k]),
                              "err_az_deg": np.degrees(wrap(az_out - az_true))[k], "err_el_deg": np.degrees(el_out - el_true)[k],
                              "err_az_receiver_deg": np.degrees(wrap(az - az_true))[k],
                              "err_el_receiver_deg": np.degrees(el - el_true)[k],
                              "jump": (jump != 0)[k].astype(np.int64), "outlier": is_out[k].astype(np.int64)})
        tables = {"baseline.csv": table, "truth_baseline.csv": truth}
        phase_cfg = None
        if self.phases:
            tt, ss = np.nonzero(vis & k[:, None])
            tables["baseline_phase.csv"] = pd.DataFrame({
                "t_s": t[tt], "sat": ss + 1, "az_deg": np.degrees(az_s[tt, ss]), "el_deg": np.degrees(el_s[tt, ss]),
                "phase_cycles": phi[tt, ss]})
            tables["truth_baseline_phase.csv"] = pd.DataFrame({
                "t_s": t[tt], "sat": ss + 1, "ambiguity": amb[ss], "noise_cycles": white[tt, ss], "multipath_cycles": mp[tt, ss]})
            phase_cfg = BaselinePhaseConfig(file="baseline_phase.csv", wavelength_m=self.wavelength_m,
                                            sigma_cycles=self.sigma_cycles, multipath_cycles=self.multipath_cycles,
                                            elevation_mask_deg=self.elevation_mask_deg)
        cfg = BaselineConfig(file="baseline.csv", baseline_b_m=tuple(float(x) for x in b_b), rate_hz=self.rate_hz, phase=phase_cfg)
        nv = vis[k].sum(axis=1)
        readme = (
            f"Dual-antenna receiver, baseline {list(b_b)} m (FLU, master to slave, length {L:.3f} m), {self.rate_hz:g} Hz. "
            f"Single-difference carrier phases of a GPS-like constellation ({self.constellation.n_sat} satellites, "
            f"{self.constellation.planes} planes, {self.constellation.inclination_deg:g} deg), elevation mask "
            f"{self.elevation_mask_deg:g} deg, {nv.min() if len(nv) else 0}-{nv.max() if len(nv) else 0} satellites "
            f"in view: phi = e.(R_nb b)/lambda + N + n + m with lambda = {self.wavelength_m:.6f} m, white noise "
            f"{self.sigma_cycles:g} cycles, multipath {self.multipath_cycles:g} cycles x cos^4(3 el) below 30 deg "
            "(sinusoid of random 60-300 s period and phase per satellite), integers N uniform in [-5, 5], no line "
            "bias (calibrated). `baseline.csv`: the receiver's azimuth/elevation from a weighted least-squares "
            "baseline with the integers known, sigmas from its covariance, plus artifacts the phases do not have: "
            f"{len(jump_rows)} heading jumps ({self.jump_size_deg[0]:g}-{self.jump_size_deg[1]:g} deg for "
            f"{self.jump_duration_s[0]:g}-{self.jump_duration_s[1]:g} s) and {int(is_out[k].sum())} outliers "
            f"({self.outlier_sigmas[0]:g}-{self.outlier_sigmas[1]:g} sigma). Nothing inside GNSS outages. "
            "`truth_baseline.csv`: true angles, the output's errors, the receiver's errors before artifacts, jump and "
            "outlier flags; `truth_baseline_phase.csv`: integers, noise and multipath of every phase. Random streams: "
            "baseline.{phase_noise, multipath, ambiguity, jumps, outliers}."
        )
        if jump_rows:
            readme += " Jumps (t0 s, duration s, size deg): " + ", ".join(f"({a:.1f}, {b:.1f}, {c:+.2f})" for a, b, c in jump_rows) + "."
        return SensorOutput("baseline", cfg, tables, readme)
