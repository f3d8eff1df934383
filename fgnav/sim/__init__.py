"""Trajectory and sensor simulator: writes complete fgnav datasets with exact truth.

    from fgnav.sim import simulate
    folder = simulate("car-s1", "data/car-s1", seed=0, imu_rate_hz=200)

Modules, one concept each: :mod:`~fgnav.sim.motion` (smooth motion segments),
:mod:`~fgnav.sim.trajectory` (geodetic truth), :mod:`~fgnav.sim.imu` (ideal IMU),
:mod:`~fgnav.sim.imu_errors` (IMU specification and errors), :mod:`~fgnav.sim.gnss` (GNSS receiver),
:mod:`~fgnav.sim.rng` (random streams and processes), :mod:`~fgnav.sim.scenario` (the scenario base types), one module per preset and
:mod:`~fgnav.sim.presets` (the registry),
:mod:`~fgnav.sim.runner` (running and writing), :mod:`~fgnav.sim.readme` (dataset README).
"""
from .car_s1 import CarS1
from .gnss import GnssEvent, GnssSpec
from .imu_errors import ImuSpec
from .motion import InitialMotion, MotionProfile, Segment
from .presets import PRESETS
from .runner import Simulation, resolve, run, simulate, write
from .scenario import Scenario
from .trajectory import Trajectory, VehicleModel

__all__ = [
    "simulate", "PRESETS", "run", "write", "resolve", "Simulation",
    "Scenario", "CarS1", "ImuSpec", "GnssSpec", "GnssEvent",
    "Segment", "MotionProfile", "InitialMotion", "Trajectory", "VehicleModel",
]
