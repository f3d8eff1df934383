"""A short simulated car-s1 with its odometer, simulated once per test session (about 5 s)."""
from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

#: 10 minutes at 50 Hz: 25 s first stop, town and highway with turns, two outages, a mid stop, a final stop
DURATION_S = 600.0
IMU_RATE_HZ = 50.0


@functools.cache
def short_car_s1(form: str = "pulses", seed: int = 0) -> Path:
    """Folder of a 600 s car-s1 simulation whose odometer has the given form."""
    from fgnav.sim import PRESETS, simulate
    from fgnav.sim.odometer import OdometerSim

    root = Path(tempfile.mkdtemp(prefix="fgnav-odo-test-"))
    atexit.register(shutil.rmtree, root, True)
    scenario = PRESETS["car-s1"].with_overrides(sensors=(OdometerSim(form=form),))
    return simulate(scenario, root / f"car-s1-{form}", seed=seed, duration_s=DURATION_S, imu_rate_hz=IMU_RATE_HZ)
