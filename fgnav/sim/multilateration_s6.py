"""S6 preset ``multilateration-s6``: an aircraft located by six ground stations from times of arrival.

Six stations on a ring of 3-4.5 km radius receive the aircraft's transmissions; the emission time is
unknown (TOA: one unknown clock term per epoch, uniform in [0, 3000] m).  The aircraft flies a
racetrack at 2000 m above the stations' datum at 80 m/s (straight legs of 2.5 km, 180-degree turns of
1 km radius, banked into the turn).  Positioning is horizontal (2-D): the aircraft's height comes
from its barometric altitude, and times of arrival at ground stations determine it poorly anyway
(the vertical and the emission time are nearly collinear for stations all below the target: a
3-D TOA fix from these six stations has a VDOP near 8).  Every epoch (1 Hz) has six ranges with 30 m
white noise and one +300 m outlier at a random station.  The vehicle has no IMU: the dataset
holds ``ranges.csv`` (beacons inline in ``dataset.yaml``) and ``truth.csv`` only, plus
``options.yaml`` with the motion model and robust settings used for the S6 table.

The simulator's IMU/GNSS runner does not apply: :meth:`MultilaterationS6.simulate_dataset` writes the
dataset (``fgnav.sim.simulate`` calls it).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..config import DatasetConfig, Origin, TruthConfig
from ..earth import LocalFrame
from ..io import atomic
from ..io.dataset import write_dataset
from .motion import InitialMotion, MotionProfile, Segment
from .ranges import RangeSensorSim
from .scenario import Route, Scenario
from .trajectory import Trajectory, VehicleModel

#: (id, east, north, up) of the six stations in the working frame [m]: a ring of 3-4.5 km radius
S6_STATIONS = (
    (1, 3446.8, 607.8, 120.0),
    (2, 1436.5, 3946.7, 40.0),
    (3, -2121.3, 2121.3, 300.0),
    (4, -3742.3, -659.9, 80.0),
    (5, -1539.1, -4228.6, 220.0),
    (6, 2056.9, -2451.3, 0.0),
)

#: run options used for the S6 table (also written to the dataset's options.yaml)
S6_OPTIONS = {
    "ranging": {
        # Tukey's biweight at its 95 %-efficiency constant, annealed by graduated non-convexity
        "ranges": {"robust": "tukey", "robust_threshold": 4.685, "gnc": True},
        # an aircraft: 180-degree turns at 6.4 m/s^2 lateral acceleration (2-D: the height is held)
        "kinematic": {"accel_h_mps2_per_sqrt_hz": 3.0},
    },
    "solver": {"max_outer_iterations": 20},
}


@dataclass(frozen=True)
class MultilaterationS6(Scenario):
    """S6: TOA multilateration of an aircraft by six ground stations, one 300 m outlier per epoch.

    Attributes
    ----------
    altitude_m : float
        Flight height above the origin [m].
    speed_mps : float
    stations : tuple
        ``(id, e_m, n_m, u_m)`` per station.
    sigma_m, outlier_m : float
        Range noise and outlier size [m].
    rate_hz : float
        Epoch rate [Hz].
    """

    name: str = "multilateration-s6"
    description: str = "simulated aircraft located by TOA multilateration from six ground stations (S6)"
    origin_lat_deg: float = 47.0
    origin_lon_deg: float = 8.0
    origin_h_m: float = 400.0
    duration_s: float = 600.0
    truth_rate_hz: float = 1.0
    vehicle: VehicleModel = field(default_factory=lambda: VehicleModel(roll_deg_per_mps2=-np.degrees(1.0) / 9.80665))
    altitude_m: float = 2000.0
    speed_mps: float = 80.0
    straight_m: float = 2500.0
    turn_radius_m: float = 1000.0
    stations: tuple = S6_STATIONS
    sigma_m: float = 30.0
    outlier_m: float = 300.0
    rate_hz: float = 1.0
    #: ``toa`` (S6) or ``tdoa`` (differences to station 1) / ``range`` (two-way), for variants
    measurement: str = "toa"
    #: ``one_per_epoch`` (S6), ``none``
    outliers: str = "one_per_epoch"

    def range_sensor(self) -> RangeSensorSim:
        return RangeSensorSim(beacons=self.stations, measurement=self.measurement, dims=2, rate_hz=self.rate_hz,
                              schedule="all", sigma_m=self.sigma_m, outliers=self.outliers, outlier_m=self.outlier_m,
                              clock_max_m=3000.0)

    def route(self) -> Route:
        T_straight = self.straight_m / self.speed_mps
        T_turn = np.pi * self.turn_radius_m / self.speed_mps
        segs, t = [], 0.0
        while t < self.duration_s + 1.0:
            segs.append(Segment(T_straight, label="straight leg"))
            segs.append(Segment(T_turn, dcourse_deg=-180.0, label="180-degree turn (left)"))
            t += T_straight + T_turn
        profile = MotionProfile(segs, InitialMotion(speed_mps=self.speed_mps, course_deg=90.0))
        return Route(profile, (), {}, {})

    def trajectory(self) -> Trajectory:
        frame = LocalFrame(self.origin_lat_deg, self.origin_lon_deg, self.origin_h_m)
        lat, lon, h = frame.w_to_geodetic(np.array([-0.5 * self.straight_m, -self.turn_radius_m, self.altitude_m]))
        return Trajectory(self.route().profile, float(lat), float(lon), float(h), self.vehicle, t_end_s=self.duration_s)

    def assumptions(self) -> list[str]:
        return [f"stations {[s[0] for s in self.stations]} on a ring of 3-4.5 km; aircraft at {self.altitude_m:g} m, "
                f"{self.speed_mps:g} m/s racetrack (legs {self.straight_m:g} m, turn radius {self.turn_radius_m:g} m, banked); "
                "horizontal (2-D) multilateration (height from the barometric altitude); TOA with an emission time uniform in "
                f"[0, 10] us (3000 m) per epoch; noise {self.sigma_m:g} m; one +{self.outlier_m:g} m outlier per epoch "
                "at a uniformly chosen station"]

    def simulate_dataset(self, out_dir, seed: int = 0) -> Path:
        """Write the S6 dataset (no IMU): ``dataset.yaml``, ``ranges.csv``, ``truth.csv``, truths, options."""
        out = Path(out_dir)
        traj = self.trajectory()
        frame = LocalFrame(self.origin_lat_deg, self.origin_lon_deg, self.origin_h_m)
        sensor = self.range_sensor()
        tab, truth_r, cal = sensor.measure(traj, self.duration_s, seed, frame)
        t_truth = np.arange(int(np.floor(self.duration_s * self.truth_rate_hz + 1e-9)) + 1) / self.truth_rate_hz
        truth = traj.truth(np.union1d(t_truth, np.unique(tab["t_s"].to_numpy())))
        cfg = DatasetConfig(
            name=self.name, description=self.description,
            origin=Origin(lat_deg=self.origin_lat_deg, lon_deg=self.origin_lon_deg, h_m=self.origin_h_m),
            ranges=sensor.config(), truth=TruthConfig(file="truth.csv", description="exact simulated aircraft position"),
        )
        readme = "\n".join([f"# {self.name} (simulated)\n", f"{self.description}.\n",
                            f"Generated by `fgnav.sim.simulate({self.name!r}, seed={seed})`, {self.duration_s:g} s.\n",
                            "## Assumptions\n", *[f"- {a}" for a in self.assumptions()], "",
                            sensor.readme(int(truth_r["outlier"].sum()), len(tab)),
                            "Run with `fgnav run DATASET --out OUT --options DATASET/options.yaml` (motion model of an "
                            "aircraft, Tukey kernel with graduated non-convexity).\n"])
        write_dataset(out, cfg, None, truth=truth,
                      extra_tables={"ranges.csv": tab, "truth_ranges.csv": truth_r}, readme=readme)
        atomic.write_text(out / "options.yaml", yaml.safe_dump(S6_OPTIONS, sort_keys=False))
        return out
