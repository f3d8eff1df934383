"""Simulated ranges to beacons (two-way range, TOA with unknown emission time, TDOA): a :class:`SensorSim`.

True geometry from the scenario's trajectory (antenna lever arm included) and the model of
:mod:`fgnav.sensors.ranges`: ``z = (1 + s) rho + o (+ c_epoch) + n (+ outlier)``.  Random numbers come
from named streams ``ranges.<source>`` (:mod:`fgnav.sim.rng`), so the other sensors' data do not
change when the ranges do.  The written ``dataset.yaml`` section holds the beacons inline and the
priors of the offset and scale states; the true values go to ``truth_ranges.csv`` (per measurement:
geometric range, offset, scale, clock term, outlier) and ``truth_range_calibration.csv``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..config import BeaconEntry, BeaconsFile, RangeOffsetConfig, RangeScaleConfig, RangesConfig
from ..earth import LocalFrame
from .rng import stream
from .sensors import SensorOutput, SensorSim


@dataclass(frozen=True)
class RangeSensorSim(SensorSim):
    """A ranging sensor on the vehicle and its beacons.

    Attributes
    ----------
    beacons : tuple of (id, e_m, n_m, u_m)
        Beacon positions in the working frame (ENU at the dataset origin) [m].
    measurement : str
        ``range``, ``toa`` (unknown emission time per epoch) or ``tdoa`` (differences to the first beacon).
    dims : int
        3 or 2 (horizontal ranges).
    rate_hz : float
        Epoch rate; ``schedule`` says which beacons each epoch measures.
    schedule : str
        ``all`` (every beacon at every epoch) or ``cycle`` (one beacon per epoch, in turn).
    sigma_m : float
        White range noise, also the reported sigma [m].
    lever_arm_b_m : tuple of 3 float
        Ranging antenna in the body frame [m].
    offset_per, offset_sigma_m, scale_per, scale_sigma_ppm
        Calibration model written to ``dataset.yaml``; true values drawn from ``N(0, sigma^2)`` (per
        sensor or per beacon) unless ``offset_m`` / ``scale_ppm`` fix them.
    offset_m, scale_ppm : float or None
        True offset [m] and scale factor [ppm] of the sensor (None: drawn).
    clock_max_m : float
        TOA: the emission-time term of each epoch is uniform in ``[0, clock_max_m]`` [m].
    outliers : str
        ``none``, ``one_per_epoch`` (S6: one measurement of every epoch, at a random beacon) or
        ``random`` (each measurement with probability ``outlier_probability``).
    outlier_m : float
        Size of an outlier [m] (positive: non-line-of-sight delays lengthen ranges).
    outlier_probability : float
    start_s : float
        First epoch [s].
    """

    beacons: tuple = ()
    measurement: str = "range"
    dims: int = 3
    rate_hz: float = 1.0
    schedule: str = "all"
    sigma_m: float = 1.0
    lever_arm_b_m: tuple = (0.0, 0.0, 0.0)
    offset_per: str = "none"
    offset_sigma_m: float = 1.0
    scale_per: str = "none"
    scale_sigma_ppm: float = 1000.0
    offset_m: float | None = None
    scale_ppm: float | None = None
    clock_max_m: float = 3000.0
    outliers: str = "none"
    outlier_m: float = 300.0
    outlier_probability: float = 0.0
    start_s: float = 0.0

    def __post_init__(self):
        if self.measurement not in ("range", "toa", "tdoa"):
            raise ValueError(f"ranges measurement must be range, toa or tdoa, got {self.measurement!r}")
        if self.schedule not in ("all", "cycle"):
            raise ValueError(f"ranges schedule must be all or cycle, got {self.schedule!r}")
        if self.outliers not in ("none", "one_per_epoch", "random"):
            raise ValueError(f"ranges outliers must be none, one_per_epoch or random, got {self.outliers!r}")
        if len(self.beacons) < 2:
            raise ValueError("ranges need at least two beacons")
        if not self.sigma_m > 0:
            raise ValueError("ranges sigma_m must be positive")

    # ------------------------------------------------------------------ measurement
    def _calibration(self, seed: int, nb: int):
        rng = stream(seed, "ranges.calibration")
        off = np.zeros(nb)
        sc = np.zeros(nb)
        if self.offset_per != "none":
            draw = rng.normal(0.0, self.offset_sigma_m, nb if self.offset_per == "beacon" else 1)
            off[:] = draw if self.offset_per == "beacon" else draw[0]
            if self.offset_m is not None:
                off[:] = self.offset_m
        if self.scale_per != "none":
            draw = rng.normal(0.0, self.scale_sigma_ppm * 1e-6, nb if self.scale_per == "beacon" else 1)
            sc[:] = draw if self.scale_per == "beacon" else draw[0]
            if self.scale_ppm is not None:
                sc[:] = self.scale_ppm * 1e-6
        return off, sc

    def geometry(self, traj, t_s: np.ndarray, frame: LocalFrame) -> np.ndarray:
        """True antenna positions in the working frame of ``frame`` at ``t_s`` [m], ``(N, 3)``."""
        kin = traj.kinematics(t_s)
        p_w = frame.geodetic_to_w(kin.lat_deg, kin.lon_deg, kin.h_m)
        R_wb = frame.R_wn(kin.lat_deg, kin.lon_deg) @ kin.R_nb
        return p_w + R_wb @ np.asarray(self.lever_arm_b_m, float)

    def measure(self, traj, t_end_s: float, seed: int, frame: LocalFrame):
        """``(ranges table, truth table, calibration truth)`` for epochs up to ``t_end_s``; beacons and
        antenna in the working frame of ``frame`` (the dataset origin)."""
        ids = np.array([int(b[0]) for b in self.beacons])
        B = np.array([b[1:4] for b in self.beacons], float)
        nb = len(ids)
        t_ep = self.start_s + np.arange(int(np.floor((t_end_s - self.start_s) * self.rate_hz + 1e-9)) + 1) / self.rate_hz
        a = self.geometry(traj, t_ep, frame)
        if self.measurement == "tdoa":
            cols = np.arange(1, nb)
        else:
            cols = np.arange(nb)
        if self.schedule == "all":
            ep = np.repeat(np.arange(len(t_ep)), len(cols))
            bj = np.tile(cols, len(t_ep))
        else:
            ep = np.arange(len(t_ep))
            bj = cols[ep % len(cols)]
        mask = np.array([1.0, 1.0, 1.0 if self.dims == 3 else 0.0])
        rho = np.linalg.norm((a[ep] - B[bj]) * mask, axis=1)
        off, sc = self._calibration(seed, nb)
        n = len(ep)
        noise = stream(seed, "ranges.noise").normal(0.0, self.sigma_m, n)
        clock = np.zeros(n)
        if self.measurement == "toa":
            c_ep = stream(seed, "ranges.clock").uniform(0.0, self.clock_max_m, len(t_ep))
            clock = c_ep[ep]
        if self.measurement == "tdoa":
            rho_ref = np.linalg.norm((a[ep] - B[0]) * mask, axis=1)
            z = (1.0 + sc[bj]) * (rho - rho_ref) + off[bj] - off[0] + noise
        else:
            rho_ref = np.full(n, np.nan)
            z = (1.0 + sc[bj]) * rho + off[bj] + clock + noise
        outlier = np.zeros(n, bool)
        orng = stream(seed, "ranges.outliers")
        if self.outliers == "one_per_epoch":
            per = len(cols) if self.schedule == "all" else 1
            pick = orng.integers(0, per, len(t_ep))
            outlier[np.arange(len(t_ep)) * per + pick] = True
        elif self.outliers == "random":
            outlier = orng.random(n) < self.outlier_probability
        z = z + np.where(outlier, self.outlier_m, 0.0)
        tab = pd.DataFrame({"t_s": t_ep[ep], "beacon_id": ids[bj], "range_m": z, "sigma_m": self.sigma_m})
        if self.measurement == "tdoa":
            tab["ref_beacon_id"] = ids[0]
        truth = pd.DataFrame({"t_s": t_ep[ep], "beacon_id": ids[bj], "rho_m": rho, "rho_ref_m": rho_ref,
                              "offset_m": off[bj], "scale_ppm": sc[bj] * 1e6, "clock_m": clock, "noise_m": noise,
                              "outlier": outlier.astype(int)})
        cal = pd.DataFrame({"beacon_id": ids, "offset_m": off, "scale_ppm": sc * 1e6})
        return tab, truth, cal

    def config(self) -> RangesConfig:
        """The ``ranges`` section of ``dataset.yaml`` (beacons inline)."""
        entries = [BeaconEntry(id=int(b[0]), e_m=float(b[1]), n_m=float(b[2]), u_m=float(b[3])) for b in self.beacons]
        return RangesConfig(
            file="ranges.csv", measurement=self.measurement, dimensions=self.dims,
            beacons=BeaconsFile(lever_arm_b_m=tuple(float(x) for x in self.lever_arm_b_m), beacons=entries),
            offset=RangeOffsetConfig(per=self.offset_per, sigma_m=self.offset_sigma_m),
            scale=RangeScaleConfig(per=self.scale_per, sigma_ppm=self.scale_sigma_ppm),
        )

    def simulate(self, sim, seed: int) -> SensorOutput:
        sc = sim.scenario
        frame = LocalFrame(sc.origin_lat_deg, sc.origin_lon_deg, sc.origin_h_m)
        tab, truth, cal = self.measure(sim.trajectory, float(sc.duration_s), seed, frame)
        return SensorOutput("ranges", self.config(),
                            {"ranges.csv": tab, "truth_ranges.csv": truth, "truth_range_calibration.csv": cal},
                            self.readme(int(truth["outlier"].sum()), len(tab)))

    def readme(self, n_out: int, n: int) -> str:
        kind = {"range": "two-way ranges", "toa": "times of arrival with an unknown emission time (one per epoch)",
                "tdoa": f"range differences to beacon {self.beacons[0][0]}"}[self.measurement]
        return (f"## Ranges\n\n{n} {kind} ({self.dims}-D) to {len(self.beacons)} beacons at {self.rate_hz:g} Hz "
                f"({self.schedule} beacons per epoch), white noise {self.sigma_m:g} m, antenna lever arm "
                f"{list(self.lever_arm_b_m)} m; {n_out} outliers of +{self.outlier_m:g} m ({self.outliers}). Offset "
                f"({self.offset_per}, prior sigma {self.offset_sigma_m:g} m) and scale factor ({self.scale_per}, prior "
                f"sigma {self.scale_sigma_ppm:g} ppm) drawn from their priors; true values in "
                "`truth_range_calibration.csv`, every measurement's truth in `truth_ranges.csv`.\n")
