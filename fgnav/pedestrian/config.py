"""The ``pedestrian`` section of ``dataset.yaml``: foot-mounted IMUs, their start, closure (docs/pedestrian.md).

Its own pydantic models (strict like :mod:`fgnav.config`'s, not importing it, so that
:mod:`fgnav.config` can import this module at its top).  Frames and units as everywhere in fgnav:
positions in the working frame (ENU at the dataset origin) [m], heading clockwise from north [deg].
"""
from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FootConfig(_Strict):
    """One foot-mounted IMU (same IMU model as the dataset's ``imu`` section: rate, axes, noise).

    ``start_enu_m`` is where the foot stands during the starting standstill (the gauge of a walk
    without GNSS: the smoother holds it there within ``start_sigma_m``); ``start_heading_deg`` its
    heading then (None: unknown, the track's orientation is then arbitrary and held at 0).
    """

    name: str = Field(pattern=r"^[a-z][a-z0-9_]*$")
    imu_file: str
    truth_file: str | None = None
    start_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_heading_deg: float | None = None
    #: the foot's magnetometer table (``t_s, mx_b_uT, my_b_uT, mz_b_uT``, body axes x forward, y left,
    #: z up), used when the ``magnetometer`` section states the local field
    mag_file: str | None = None
    #: its hard-iron offset as calibrated, body axes [uT] (subtracted from the readings)
    mag_hard_iron_uT: tuple[float, float, float] = (0.0, 0.0, 0.0)


def field_enu_uT(declination_deg: float, inclination_deg: float, intensity_uT: float) -> np.ndarray:
    """The geomagnetic field vector in ENU [uT] from its declination (east of north), inclination (down) and intensity."""
    dec, inc = np.radians(declination_deg), np.radians(inclination_deg)
    return intensity_uT * np.array([np.cos(inc) * np.sin(dec), np.cos(inc) * np.cos(dec), -np.sin(inc)])


class MagnetometerConfig(_Strict):
    """The local geomagnetic field (e.g. the WMM at the site) and how well a stance's mean field is known.

    ``declination_deg``: magnetic north east of true north; ``inclination_deg``: the field's dip below
    the horizontal (positive down, northern hemisphere); ``intensity_uT``: its magnitude.
    ``sigma_uT``: error of one stance's mean reading, per axis, beyond the sensor's white noise (the
    unmodelled indoor field, the calibration); ``noise_uT``: the sensor's white noise per reading and axis,
    which a stance's mean of ``n`` readings has divided by ``sqrt(n)``: each stance's factor has the sigma
    ``sqrt(sigma_uT^2 + noise_uT^2 / n)``; ``robust_k``: the Cauchy kernel's threshold in sigmas (indoor
    disturbances are rejected).
    """

    declination_deg: float = Field(ge=-180, le=180)
    inclination_deg: float = Field(ge=-90, le=90)
    intensity_uT: float = Field(gt=0)
    sigma_uT: float = Field(default=1.0, ge=0)
    noise_uT: float = Field(default=0.0, ge=0)
    robust_k: float = Field(default=2.0, gt=0)

    @model_validator(mode="after")
    def _some_error(self):
        if self.sigma_uT == 0.0 and self.noise_uT == 0.0:
            raise ValueError("pedestrian.magnetometer: sigma_uT and noise_uT are both 0 (a stance's mean reading "
                             "would be exact); state at least one")
        return self

    def stance_sigma_uT(self, counts: np.ndarray) -> np.ndarray:
        """Sigma of each stance's mean reading, per axis [uT], from its number of readings ``counts``."""
        n = np.maximum(np.asarray(counts, float), 1.0)
        return np.sqrt(self.sigma_uT ** 2 + self.noise_uT ** 2 / n)

    def field_w_uT(self) -> np.ndarray:
        """The field in the working frame (ENU) [uT] (the walk's extent ignored: indoor walks)."""
        return field_enu_uT(self.declination_deg, self.inclination_deg, self.intensity_uT)


class StanceModel(_Strict):
    """How still the walker's foot is in stance: the smoother's zero-velocity and hold factors (None: the
    defaults of :class:`fgnav.pedestrian.backbone.WalkOptions`, sized for a real foot).

    ``speed_sigma_mps``: the foot's velocity at a stance keyframe; ``hold_deg_per_sqrt_s`` and
    ``hold_m_per_sqrt_s``: its turning and sliding over a stance, random walks; ``trim_s``: each stance
    shortened at both ends (a foot that rolls heel to toe, or a heel strike still ringing);
    ``standstill_gyro_bias``: the gyro bias taken from the quiet part of the starting standstill (a prior
    as tight as that standstill says) instead of learnt from the walk's stances.
    """

    speed_sigma_mps: float | None = Field(default=None, gt=0)
    hold_deg_per_sqrt_s: float | None = Field(default=None, gt=0)
    hold_m_per_sqrt_s: float | None = Field(default=None, gt=0)
    trim_s: float | None = Field(default=None, ge=0)
    standstill_gyro_bias: bool | None = None


class PedestrianConfig(_Strict):
    """Foot-mounted IMUs (one or two feet) and what is known of the walk.

    ``closed_loop``: the walk ends where it began (each foot's last standstill at its first one's
    place); ``closure_sigma_m`` how well [m].  ``start_sigma_m`` and ``start_heading_sigma_deg``: how
    well the starting spot and heading are known.  ``max_foot_separation_m``: the largest horizontal
    distance between the feet (two feet: the moving foot's mid-swing against the standing foot).
    ``stance``: how still a foot is in stance (:class:`StanceModel`); ``mid_swing_distance_m``: the
    feet's distance when they pass, a two-sided factor beside the bound.
    ``flat_floor``: every stance's height held at the first one's within ``flat_floor_sigma_m``.
    """

    feet: list[FootConfig] = Field(min_length=1, max_length=2)
    closed_loop: bool = False
    closure_sigma_m: float = Field(default=0.05, gt=0)
    start_sigma_m: float = Field(default=0.01, gt=0)
    start_heading_sigma_deg: float = Field(default=1.0, gt=0)
    max_foot_separation_m: float = Field(default=0.9, gt=0)
    stance: StanceModel | None = None  #: None: fgnav's defaults
    #: two feet: their distance at the moving foot's mid-swing (the feet pass side by side), and how well;
    #: None: only the bound (docs/pedestrian.md, Two feet)
    mid_swing_distance_m: float | None = Field(default=None, gt=0)
    mid_swing_distance_sigma_m: float = Field(default=0.15, gt=0)
    #: the walk is on one flat floor: every stance at the first stance's (declared) height
    flat_floor: bool = False
    flat_floor_sigma_m: float = Field(default=0.01, gt=0)
    #: the local field, for the feet that have a ``mag_file``
    magnetometer: MagnetometerConfig | None = None

    @model_validator(mode="after")
    def _distinct(self):
        names = [f.name for f in self.feet]
        if len(set(names)) != len(names):
            raise ValueError(f"pedestrian.feet: foot names must differ, got {names}")
        if self.magnetometer is None and any(f.mag_file for f in self.feet):
            raise ValueError("pedestrian: a foot has a mag_file but the local field is not stated "
                             "(pedestrian.magnetometer: declination_deg, inclination_deg, intensity_uT)")
        files = [f.imu_file for f in self.feet]
        if len(set(files)) != len(files):
            raise ValueError(f"pedestrian.feet: each foot needs its own imu_file, got {files}")
        return self
