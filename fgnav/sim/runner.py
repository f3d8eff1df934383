"""Run a scenario: truth, ideal IMU, sensor errors, GNSS; write the dataset folder."""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import DatasetConfig, GnssConfig, ImuConfig, Origin, TruthConfig
from ..errors import ConfigError
from ..io.dataset import imu_frame, write_dataset
from ..recording import GnssStream, Truth
from .gnss import nominal_epochs, simulate_gnss
from .imu import ideal_imu
from .imu_errors import ImuErrors, measure, realise_errors
from .presets import PRESETS
from .readme import render_readme
from .scenario import Route, Scenario
from .trajectory import Trajectory

log = logging.getLogger("fgnav")

#: extra files written next to the dataset
IMU_BIAS_FILE = "truth_imu_bias.csv"
GNSS_ERRORS_FILE = "truth_gnss_errors.csv"


@dataclass
class Simulation:
    """Everything one run produced, in memory (SI units; body frame FLU unless stated).

    Attributes
    ----------
    scenario : Scenario
    route : Route
    trajectory : Trajectory
    seed : int
    imu_t_s : (K,) sample times [s]
    gyro_ideal_b, accel_ideal_b : (K, 3)
        Error-free mean rates [rad/s] and specific forces [m/s^2], body frame.
    gyro_s, accel_s : (K, 3)
        Sensor output as written to ``imu.csv`` (sensor axes).
    imu_errors : ImuErrors or None
    gnss : GnssStream
    gnss_errors : pandas.DataFrame
        Content of ``truth_gnss_errors.csv``.
    truth : Truth
    imu_bias : pandas.DataFrame
        Content of ``truth_imu_bias.csv`` (1 Hz, body frame).
    """

    scenario: Scenario
    route: Route
    trajectory: Trajectory
    seed: int
    imu_t_s: np.ndarray
    gyro_ideal_b: np.ndarray
    accel_ideal_b: np.ndarray
    gyro_s: np.ndarray
    accel_s: np.ndarray
    imu_errors: ImuErrors | None
    gnss: GnssStream
    gnss_errors: pd.DataFrame
    truth: Truth
    imu_bias: pd.DataFrame
    #: outputs of the scenario's further sensors (:class:`fgnav.sim.sensors.SensorOutput`)
    extras: list = field(default_factory=list)


def resolve(preset, duration_s=None, imu_rate_hz=None, **overrides) -> Scenario:
    """The scenario for a preset name (or a :class:`Scenario`) with overrides applied."""
    if isinstance(preset, Scenario):
        scenario = preset
    else:
        try:
            scenario = PRESETS[preset]
        except KeyError:
            raise ConfigError(f"unknown preset {preset!r}; available: {', '.join(sorted(PRESETS))}") from None
    if duration_s is not None:
        overrides["duration_s"] = float(duration_s)
    if imu_rate_hz is not None:
        overrides["imu_rate_hz"] = float(imu_rate_hz)
    return scenario.with_overrides(**overrides) if overrides else scenario


def sample_times(rate_hz: float, duration_s: float) -> np.ndarray:
    """``k / rate_hz`` for ``k = 0 ... round(duration_s * rate_hz)`` [s]."""
    return np.arange(int(round(duration_s * rate_hz)) + 1) / rate_hz


def _no_stage(name: str) -> None:
    return None


def run(scenario: Scenario, seed: int = 0, stage=_no_stage) -> Simulation:
    """Simulate a scenario in memory (see :func:`simulate` to write it); ``stage(name)`` is called as
    each stage starts (the progress bar of ``fgnav simulate``)."""
    stage("trajectory")
    route = scenario.route()
    k_fix = float(route.scale.get("manoeuvre_factor", 1.0))
    if k_fix < 1.0:
        # measured on car-s1 with an error-free 100 Hz IMU: at 240 s (factor 0.067: 90 deg junction turns
        # in 0.7 s, 2 g) the mechanisation's integration error held pitch 0.04 deg off, 3 times the
        # smoother's sigma; at 400 s (0.11) and 600 s (1.0) errors stayed within sigma
        log.warning("%s: %g s is too short for the route's manoeuvres, which run %.1f times faster than "
                    "nominal (turns and speed changes beyond a real vehicle's); %s", scenario.name,
                    float(scenario.duration_s), 1.0 / k_fix,
                    "consistency figures of such runs are not representative" if k_fix < 0.1 else
                    "use it for quick checks, not for accuracy figures")
    D = float(scenario.duration_s)
    imu = scenario.imu
    traj = scenario.make_trajectory(route, D, max(1.0, 2.0 / imu.rate_hz), seed)
    t = sample_times(imu.rate_hz, D)
    stage("IMU")
    gyro_b, accel_b = ideal_imu(traj, t, 1.0 / imu.rate_hz)
    errors = realise_errors(imu, t, seed) if imu.errors else None
    gyro_s, accel_s = measure(imu, gyro_b, accel_b, errors)

    stage("GNSS")
    events = route.events if scenario.gnss_events is None else tuple(scenario.gnss_events)
    gnss, gnss_err = simulate_gnss(scenario.gnss, traj, D, events, seed)

    t_truth = np.union1d(sample_times(scenario.truth_rate_hz, D), nominal_epochs(scenario.gnss.rate_hz, D))
    truth = traj.truth(t_truth)

    idx = np.unique(np.clip(np.round(np.arange(int(np.floor(D + 1e-9)) + 1) * imu.rate_hz).astype(np.int64), 0, len(t) - 1))
    R_bs = imu.R_bs
    if errors is None:
        bg = ba = np.zeros((len(idx), 3))
    else:
        bg, ba = errors.gyro_bias_s[idx] @ R_bs.T, errors.accel_bias_s[idx] @ R_bs.T
    imu_bias = pd.DataFrame({
        "t_s": t[idx],
        "bgx_radps": bg[:, 0], "bgy_radps": bg[:, 1], "bgz_radps": bg[:, 2],
        "bax_mps2": ba[:, 0], "bay_mps2": ba[:, 1], "baz_mps2": ba[:, 2],
    })
    sim = Simulation(scenario, route, traj, int(seed), t, gyro_b, accel_b, gyro_s, accel_s, errors,
                     gnss, gnss_err, truth, imu_bias)
    stage("other sensors")
    sim.extras = [sensor.simulate(sim, seed) for sensor in scenario.sensors]
    return sim


def dataset_config(sim: Simulation) -> DatasetConfig:
    """``dataset.yaml`` of a run."""
    sc = sim.scenario
    return DatasetConfig(
        name=sc.name,
        description=sc.description,
        origin=Origin(lat_deg=sc.origin_lat_deg, lon_deg=sc.origin_lon_deg, h_m=sc.origin_h_m),
        imu=ImuConfig(file="imu.csv", format="rate", rate_hz=sc.imu.rate_hz, axes=sc.imu.yaml_axes, noise=sc.imu.noise),
        gnss=GnssConfig(file="gnss.csv", lever_arm_b_m=tuple(float(x) for x in sc.gnss.lever_arm_b_m),
                        rate_hz=sc.gnss.rate_hz, position_bias=sc.gnss.position_bias),
        truth=TruthConfig(file="truth.csv", description="exact simulated trajectory of the IMU (body origin)"),
        **{o.key: o.config for o in sim.extras},
    )


def write(sim: Simulation, out_dir) -> Path:
    """Write the dataset folder of a run (see ``README.md`` inside it)."""
    return write_dataset(
        out_dir,
        dataset_config(sim),
        imu_frame(sim.imu_t_s, sim.gyro_s, sim.accel_s),
        gnss=sim.gnss,
        truth=sim.truth,
        extra_tables={IMU_BIAS_FILE: sim.imu_bias, GNSS_ERRORS_FILE: sim.gnss_errors,
                      **{name: table for o in sim.extras for name, table in o.tables.items()}},
        readme=render_readme(sim),
    )


def simulate(preset: str, out_dir, seed: int = 0, duration_s: float | None = None,
             imu_rate_hz: float | None = None, progress: bool = False, **overrides) -> Path:
    """Simulate a preset and write a complete dataset folder.

    Parameters
    ----------
    preset : str or Scenario
        Name in :data:`fgnav.sim.PRESETS` (e.g. ``"car-s1"``) or a scenario object.
    out_dir : path-like
        Dataset folder to write (created; existing files of the same names are replaced).
    seed : int
        Seed of every random error (same seed => byte-identical files).
    duration_s : float, optional
        Length of the run [s] (scales the scenario; default: the preset's).
    imu_rate_hz : float, optional
        IMU sampling rate (default: the preset's).
    progress : bool
        A progress bar over the simulation's stages on stderr.
    **overrides
        Preset fields, e.g. ``gnss_rate_hz=5``, ``imu_axes="FRD"``, ``imu_errors=False``,
        ``gnss_events=()``, ``lever_arm_b_m=(0, 0, 1)``, ``gnss={"sigma_horizontal_m": 1.0}``.

    Returns
    -------
    pathlib.Path
        The dataset folder, readable by :func:`fgnav.io.dataset.read_dataset`; besides
        ``dataset.yaml``, ``imu.csv``, ``gnss.csv``, ``truth.csv`` and ``README.md`` it holds
        ``truth_imu_bias.csv`` and ``truth_gnss_errors.csv``.
    """
    from tqdm import tqdm

    scenario = resolve(preset, duration_s=duration_s, imu_rate_hz=imu_rate_hz, **overrides)
    stages = ("trajectory", "IMU", "GNSS", "other sensors", "writing")
    with tqdm(total=len(stages), desc=f"simulating {scenario.name}", unit="stage", disable=not progress,
              leave=False) as bar:
        def stage(name):
            bar.set_postfix_str(name)
            bar.update(stages.index(name) - bar.n)
        own = scenario.simulate_dataset(out_dir, seed)  # a scenario that writes its own dataset
        if own is not None:
            return own
        sim = run(scenario, seed, stage)
        stage("writing")
        path = write(sim, out_dir)
        bar.update(len(stages) - bar.n)
        return path
