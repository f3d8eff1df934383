"""Schema of ``dataset.yaml`` (validated with pydantic; every key carries its unit in its name).

A dataset is a folder holding ``dataset.yaml`` and one CSV per stream; see ``docs/dataset-format.md``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import ConfigError
from .transform import axes_to_R_bs

DEG = np.pi / 180.0
DEG_PER_H = DEG / 3600.0  #: deg/h in rad/s


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Origin(_Strict):
    """Origin of the working frame (WGS84). Defaults to the first GNSS fix."""

    lat_deg: float = Field(ge=-90, le=90)
    lon_deg: float = Field(ge=-180, le=180)
    h_m: float = Field(ge=-1000, le=100000)


class ImuNoise(_Strict):
    """IMU error model.

    White noise: ``gyro_arw_deg_per_sqrt_h`` (angle random walk) and ``accel_vrw_mps_per_sqrt_h``
    (velocity random walk).  Bias: a constant turn-on part (``*_bias_initial_sigma_*``, the prior)
    plus either a first-order Gauss-Markov process (``*_bias_instability_*`` = its standard
    deviation, with ``*_bias_corr_time_s``) or a random walk (``*_bias_rw_*``).
    """

    gyro_arw_deg_per_sqrt_h: float = Field(gt=0)
    accel_vrw_mps_per_sqrt_h: float = Field(gt=0)
    gyro_bias_initial_sigma_deg_per_h: float = Field(gt=0)
    accel_bias_initial_sigma_mps2: float = Field(gt=0)
    gyro_bias_instability_deg_per_h: float | None = Field(default=None, ge=0)
    gyro_bias_corr_time_s: float | None = Field(default=None, gt=0)
    gyro_bias_rw_deg_per_h_per_sqrt_h: float | None = Field(default=None, ge=0)
    accel_bias_instability_mps2: float | None = Field(default=None, ge=0)
    accel_bias_corr_time_s: float | None = Field(default=None, gt=0)
    accel_bias_rw_mps2_per_sqrt_h: float | None = Field(default=None, ge=0)

    @model_validator(mode="after")
    def _one_bias_model_each(self):
        for s in ("gyro", "accel"):
            unit = "deg_per_h" if s == "gyro" else "mps2"
            inst = getattr(self, f"{s}_bias_instability_{unit}")
            tau = getattr(self, f"{s}_bias_corr_time_s")
            rw = getattr(self, f"{s}_bias_rw_{unit}_per_sqrt_h")
            gm = inst is not None or tau is not None
            if gm and (inst is None or tau is None):
                raise ValueError(
                    f"{s}: a Gauss-Markov bias needs both {s}_bias_instability_{unit} and {s}_bias_corr_time_s"
                )
            if gm and rw is not None:
                raise ValueError(f"{s}: give either a Gauss-Markov bias (instability + correlation time) or a random walk, not both")
            if not gm and rw is None:
                raise ValueError(
                    f"{s}: bias model missing; give {s}_bias_instability_{unit} with {s}_bias_corr_time_s, "
                    f"or {s}_bias_rw_{unit}_per_sqrt_h"
                )
        return self

    # SI views used by the models -----------------------------------------------------------------
    @property
    def gyro_white_radps_sqrt_hz(self) -> float:
        """Gyro white-noise density [rad/s/sqrt(Hz)] (= ARW in rad/sqrt(s))."""
        return self.gyro_arw_deg_per_sqrt_h * DEG / 60.0

    @property
    def accel_white_mps2_sqrt_hz(self) -> float:
        """Accelerometer white-noise density [m/s^2/sqrt(Hz)] (= VRW in m/s/sqrt(s))."""
        return self.accel_vrw_mps_per_sqrt_h / 60.0

    def bias_process(self, sensor: Literal["gyro", "accel"]) -> tuple[float, float, float]:
        """``(sigma_turn_on, sigma_process, tau_s)`` in SI (rad/s or m/s^2; ``tau_s = inf`` for a random walk).

        For a random walk ``sigma_process`` is the density [unit/sqrt(s)]; for Gauss-Markov it is the
        stationary standard deviation [unit].
        """
        if sensor == "gyro":
            s0 = self.gyro_bias_initial_sigma_deg_per_h * DEG_PER_H
            if self.gyro_bias_corr_time_s is not None:
                return s0, self.gyro_bias_instability_deg_per_h * DEG_PER_H, self.gyro_bias_corr_time_s
            return s0, self.gyro_bias_rw_deg_per_h_per_sqrt_h * DEG_PER_H / 60.0, float("inf")
        s0 = self.accel_bias_initial_sigma_mps2
        if self.accel_bias_corr_time_s is not None:
            return s0, self.accel_bias_instability_mps2, self.accel_bias_corr_time_s
        return s0, self.accel_bias_rw_mps2_per_sqrt_h / 60.0, float("inf")


class ImuConfig(_Strict):
    """Inertial measurement unit."""

    file: str = "imu.csv"
    format: Literal["rate", "increment"] = "rate"
    rate_hz: float = Field(gt=0)
    axes: str | list[list[float]] = "FLU"
    noise: ImuNoise

    @field_validator("axes")
    @classmethod
    def _valid_axes(cls, v):
        axes_to_R_bs(v)  # raises ValueError with a clear message
        return v

    @property
    def R_bs(self) -> np.ndarray:
        """Rotation from the IMU's own axes to the body frame (FLU)."""
        return axes_to_R_bs(self.axes)


class GnssBias(_Strict):
    """Slow GNSS position error (first-order Gauss-Markov per ENU axis), estimated as a state."""

    sigma_e_m: float = Field(gt=0)
    sigma_n_m: float = Field(gt=0)
    sigma_u_m: float = Field(gt=0)
    corr_time_s: float = Field(gt=0)


class GnssConfig(_Strict):
    """GNSS receiver solution (position, optionally velocity)."""

    file: str = "gnss.csv"
    lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rate_hz: float | None = Field(default=None, gt=0)
    position_bias: GnssBias | None = None


class TruthConfig(_Strict):
    """Reference trajectory (for evaluation only; never used by the estimator)."""

    file: str = "truth.csv"
    description: str = ""


class DatasetConfig(_Strict):
    """Top level of ``dataset.yaml``."""

    name: str
    description: str = ""
    origin: Origin | None = None
    imu: ImuConfig
    gnss: GnssConfig | None = None
    truth: TruthConfig | None = None


def _format_validation_error(path: Path, err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (check its spelling and unit suffix)"
        elif e["type"] == "missing":
            msg = "required key is missing"
        lines.append(f"{path}: field '{loc}': {msg}")
    return "\n".join(lines)


def load_dataset_config(path) -> DatasetConfig:
    """Read and validate ``dataset.yaml``; raise :class:`ConfigError` naming the file and field."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: dataset.yaml not found (a dataset is a folder with dataset.yaml and one CSV per stream)")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(raw).__name__}")
    try:
        return DatasetConfig.model_validate(raw)
    except ValidationError as err:
        raise ConfigError(_format_validation_error(path, err)) from None


def dump_dataset_config(cfg: DatasetConfig) -> str:
    """YAML text of a dataset configuration (keys in schema order, defaults omitted)."""
    data = cfg.model_dump(mode="json", exclude_none=True)
    return yaml.safe_dump(data, sort_keys=False)
