"""Simulated pressure depth (a :class:`SensorSim`): depth of the sensor below the datum plus white noise."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..config import DepthConfig
from ..earth import R_en, ecef_to_geodetic, geodetic_to_ecef
from .rng import stream
from .sensors import SensorOutput, SensorSim


@dataclass(frozen=True)
class DepthSensorSim(SensorSim):
    """Pressure depth at ``rate_hz``, white noise ``sigma_m``, sensor at ``lever_arm_b_m``; datum = the
    scenario's origin height (the water surface)."""

    rate_hz: float = 1.0
    sigma_m: float = 0.1
    lever_arm_b_m: tuple = (0.0, 0.0, 0.0)

    def simulate(self, sim, seed: int) -> SensorOutput:
        sc = sim.scenario
        t = np.arange(int(np.floor(sc.duration_s * self.rate_hz + 1e-9)) + 1) / self.rate_hz
        kin = sim.trajectory.kinematics(t)
        l_n = np.einsum("nij,j->ni", kin.R_nb, np.asarray(self.lever_arm_b_m, float))
        p_e = geodetic_to_ecef(kin.lat_deg, kin.lon_deg, kin.h_m) + np.einsum("nij,nj->ni", R_en(kin.lat_deg, kin.lon_deg), l_n)
        _, _, h = ecef_to_geodetic(p_e)
        depth = sc.origin_h_m - h
        noise = stream(seed, "depth.noise").normal(0.0, self.sigma_m, len(t))
        tab = pd.DataFrame({"t_s": t, "depth_m": depth + noise, "sigma_m": self.sigma_m})
        cfg = DepthConfig(file="depth.csv", datum_h_m=float(sc.origin_h_m),
                          lever_arm_b_m=tuple(float(x) for x in self.lever_arm_b_m), rate_hz=self.rate_hz)
        readme = (f"## Depth\n\nPressure depth below {sc.origin_h_m:g} m (the surface) at {self.rate_hz:g} Hz, white noise "
                  f"{self.sigma_m:g} m, sensor at {list(self.lever_arm_b_m)} m; true depths in `truth_depth.csv`.\n")
        return SensorOutput("depth", cfg, {"depth.csv": tab, "truth_depth.csv": pd.DataFrame({"t_s": t, "depth_m": depth})},
                            readme)
