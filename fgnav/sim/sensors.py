"""Simulated aiding sensors beyond IMU and GNSS: the interface a new sensor's simulator implements.

A scenario lists its extra sensors in ``Scenario.sensors``; after the truth, the IMU and the GNSS are
simulated, :func:`fgnav.sim.runner.run` calls each one's :meth:`SensorSim.simulate` with the
in-memory :class:`~fgnav.sim.runner.Simulation` (trajectory, truth, ideal body rates) and writes what
it returns: its ``dataset.yaml`` section, its data file(s), its truth file(s) and a README paragraph.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd
from pydantic import BaseModel


@dataclass
class SensorOutput:
    """What one simulated sensor adds to a dataset.

    Attributes
    ----------
    key : str
        Its top-level key in ``dataset.yaml`` (a field of :class:`fgnav.config.DatasetConfig`).
    config : pydantic model
        That section (file name, lever arm, noise, calibration priors ...).
    tables : dict of str to DataFrame
        Files to write: the data file named in ``config`` and any ``truth_*.csv``.
    readme : str
        Markdown paragraph for the dataset's README: the model, its parameters and assumptions.
    """

    key: str
    config: BaseModel
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    readme: str = ""


class SensorSim:
    """Base of a simulated sensor (a frozen dataclass in practice, so scenarios stay hashable)."""

    def simulate(self, sim, seed: int) -> SensorOutput:  # pragma: no cover - interface
        """Measure the truth of ``sim`` (a :class:`fgnav.sim.runner.Simulation`) with this sensor.

        Draw random numbers only from :func:`fgnav.sim.rng.stream` with names of the form
        ``"<key>.<error source>"`` so other sensors' data do not change.
        """
        raise NotImplementedError
