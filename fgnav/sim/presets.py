"""The simulator's presets: name -> scenario (a frozen dataclass; see :meth:`Scenario.with_overrides
<fgnav.sim.scenario.Scenario.with_overrides>`).  A new preset is its own module plus one line here."""
from __future__ import annotations

from .auv_s5 import AuvTranspondersS5
from .car_s1 import CarS1
from .dual_antenna import DualAntennaS4
from .mav_indoor import MavIndoor
from .multilateration_s6 import MultilaterationS6
from .scenario import Scenario
from .static_align import StaticAlignS10
from .target_s3 import TargetS3
from .walk_s7 import WalkS7

PRESETS: dict[str, Scenario] = {
    "car-s1": CarS1(),  # S1 road car with odometer (docs/odometer.md)
    "multilateration-s6": MultilaterationS6(),  # S6 TOA multilateration with outliers (docs/ranges.md)
    "auv-transponders-s5": AuvTranspondersS5(),  # S5 AUV ranging to two transponders (docs/ranges.md)
    "dual-antenna-s4": DualAntennaS4(),  # S4 dual-antenna baseline (docs/baseline-and-alignment.md)
    "static-align-s10": StaticAlignS10(),  # S10 static alignment on a disturbed base (docs/baseline-and-alignment.md)
    "target-s3": TargetS3(),  # S3 target tracking (docs/camera-lidar.md)
    "walk-s7": WalkS7(),  # S7 pedestrian, foot-mounted IMUs, six closed walks (docs/pedestrian.md)
    "mav-indoor": MavIndoor(),  # indoor MAV, IMU + camera, no GNSS (docs/camera-lidar.md)
}
