"""The scenario base types: a route (motion segments + GNSS event schedule) and the sensors that observe it.

A preset is a frozen dataclass subclassing :class:`Scenario` (one module each: :mod:`fgnav.sim.car_s1`,
...); :func:`fgnav.sim.simulate` takes its name from :data:`fgnav.sim.presets.PRESETS` and field
overrides.  New vehicles or sensors subclass :class:`Scenario` (a new ``route``) or add fields.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path

from ..errors import ConfigError
from .gnss import GnssSpec
from .imu_errors import ImuSpec
from .motion import MotionProfile
from .trajectory import Trajectory, VehicleModel


@dataclass(frozen=True)
class Route:
    """What a scenario drives.

    Attributes
    ----------
    profile : MotionProfile
    events : tuple of GnssEvent
        Default GNSS schedule (outages, degradations) for this route.
    marks : dict
        Named time windows ``(t0_s, t1_s)`` (lists of them for repeated items), for the README and
        the tests: ``first_stop``, ``straight``, ``u_turns``, ``mid_stops``, ``final_stop``.
    scale : dict
        How the nominal durations were scaled to the requested length.
    """

    profile: MotionProfile
    events: tuple
    marks: dict
    scale: dict


@dataclass(frozen=True)
class Scenario:
    """Base of all presets (sensors and site; subclasses define :meth:`route`).

    Attributes
    ----------
    name, description : str
    origin_lat_deg, origin_lon_deg, origin_h_m : float
        Start point of the vehicle (IMU) and origin of the working frame in ``dataset.yaml``.
    duration_s : float
        Length of the run [s]; time runs from 0 to ``duration_s``.
    truth_rate_hz : float
        Rate of ``truth.csv`` (every GNSS epoch is added to it).
    vehicle : VehicleModel
    imu : ImuSpec
    gnss : GnssSpec
    gnss_events : tuple of GnssEvent or None
        GNSS schedule; None takes the route's default schedule, ``()`` gives none.
    """

    name: str = "scenario"
    description: str = ""
    origin_lat_deg: float = 0.0
    origin_lon_deg: float = 0.0
    origin_h_m: float = 0.0
    duration_s: float = 600.0
    truth_rate_hz: float = 10.0
    vehicle: VehicleModel = field(default_factory=VehicleModel)
    imu: ImuSpec = field(default_factory=ImuSpec)
    gnss: GnssSpec = field(default_factory=GnssSpec)
    gnss_events: tuple | None = None
    #: further simulated sensors (:class:`fgnav.sim.sensors.SensorSim`), run after IMU and GNSS
    sensors: tuple = ()

    def route(self) -> Route:  # pragma: no cover - abstract
        raise NotImplementedError

    def assumptions(self) -> list[str]:
        """Modelling choices not dictated by the source experiment (for the README)."""
        return []

    def make_trajectory(self, route: Route, t_end_s: float, margin_s: float, seed: int):
        """The true motion of the body (a vehicle following ``route.profile``; a scenario may bring its own)."""
        return Trajectory(route.profile, self.origin_lat_deg, self.origin_lon_deg, self.origin_h_m, self.vehicle,
                          t_end_s=t_end_s, margin_s=margin_s)

    def simulate_dataset(self, out_dir, seed: int = 0) -> Path | None:
        """Simulate and write the dataset folder itself (a vehicle without IMU, whose dataset the runner's
        IMU/GNSS path cannot write), or None: the runner (:func:`fgnav.sim.runner.simulate`) writes it."""
        return None

    def with_overrides(self, **overrides) -> Scenario:
        """A copy with fields replaced.

        Keys may be top-level fields (``duration_s``), ``imu_<field>`` / ``gnss_<field>`` /
        ``vehicle_<field>`` for the nested specifications, a nested field name that is unique among
        them (``axes``, ``lever_arm_b_m``), or a nested specification given as a dict
        (``gnss={"rate_hz": 5}``).

        Raises
        ------
        fgnav.errors.ConfigError
            Unknown, ambiguous or invalid overrides.
        """
        top = {f.name: f for f in fields(self)}
        nested = {name: getattr(self, name) for name in top if is_dataclass(getattr(self, name))}
        new_top, new_nested = {}, {name: {} for name in nested}
        for key, value in overrides.items():
            if key in nested and isinstance(value, dict):
                new_nested[key].update(value)
            elif key in top:
                new_top[key] = value
            else:
                prefixed = [n for n in nested if key.startswith(n + "_") and key[len(n) + 1:] in _names(nested[n])]
                bare = [n for n in nested if key in _names(nested[n])]
                if prefixed:
                    new_nested[prefixed[0]][key[len(prefixed[0]) + 1:]] = value
                elif len(bare) == 1:
                    new_nested[bare[0]][key] = value
                elif len(bare) > 1:
                    raise ConfigError(f"override {key!r} is ambiguous; use one of {[f'{n}_{key}' for n in bare]}")
                else:
                    valid = sorted(set(top) | {f"{n}_{k}" for n in nested for k in _names(nested[n])})
                    raise ConfigError(f"unknown override {key!r} for preset {self.name!r}; valid names: {', '.join(valid)}")
        for name, changes in new_nested.items():
            if changes:
                base = new_top.get(name, nested[name])
                for k in changes:
                    if k not in _names(base):
                        raise ConfigError(f"unknown field {k!r} in {name}; valid: {', '.join(sorted(_names(base)))}")
                try:
                    new_top[name] = replace(base, **changes)
                except ValueError as exc:  # the specification's own checks
                    raise ConfigError(f"{name}: {exc}") from None
        return replace(self, **new_top)


def _names(obj) -> set[str]:
    return {f.name for f in fields(obj)}
