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
from .pedestrian.config import PedestrianConfig
from .second_imu import SecondImuConfig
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


class ImuColumns(_Strict):
    """Which header column of the IMU file holds which quantity, for a file as its logger wrote it
    (``Time (s)``, ``Gyroscope X (deg/s)``, ...); its units are ``ImuConfig.time_unit`` /
    ``gyro_unit`` / ``accel_unit`` (docs/dataset-format.md#a-loggers-own-imu-table)."""

    t_s: str
    gyro_x: str
    gyro_y: str
    gyro_z: str
    accel_x: str
    accel_y: str
    accel_z: str

    @model_validator(mode="after")
    def _distinct(self):
        names = list(self.model_dump().values())
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"each quantity needs its own column; {dup} named twice")
        return self


#: SI factor of each declared IMU unit and the format (rate or increment) it belongs to
IMU_TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
IMU_GYRO_UNITS = {"rad/s": (1.0, "rate"), "deg/s": (DEG, "rate"), "rad": (1.0, "increment"), "deg": (DEG, "increment")}
#: 1 g is standard gravity, 9.80665 m/s^2 (what accelerometer data sheets mean by g)
IMU_ACCEL_UNITS = {"m/s^2": (1.0, "rate"), "g": (9.80665, "rate"), "m/s": (1.0, "increment")}


class ImuConfig(_Strict):
    """Inertial measurement unit.

    ``columns`` (with ``time_unit``, ``gyro_unit``, ``accel_unit``) reads a logger's own table as it
    is; without it the file has ``imu.csv``'s columns, whose names carry their SI units.
    """

    file: str = "imu.csv"
    format: Literal["rate", "increment"] = "rate"
    rate_hz: float = Field(gt=0)
    axes: str | list[list[float]] = "FLU"
    noise: ImuNoise
    columns: ImuColumns | None = None
    time_unit: Literal["s", "ms", "us", "ns"] | None = None
    gyro_unit: Literal["rad/s", "deg/s", "rad", "deg"] | None = None
    accel_unit: Literal["m/s^2", "g", "m/s"] | None = None

    @field_validator("axes")
    @classmethod
    def _valid_axes(cls, v):
        axes_to_R_bs(v)  # raises ValueError with a clear message
        return v

    @model_validator(mode="after")
    def _units_fit(self):
        units = {"time_unit": self.time_unit, "gyro_unit": self.gyro_unit, "accel_unit": self.accel_unit}
        if self.columns is None:
            given = [k for k, v in units.items() if v is not None]
            if given:
                raise ValueError(f"{', '.join(given)} given without imu.columns: the columns of an imu.csv carry "
                                 "their units in their names (wx_radps, ax_mps2); declare imu.columns to read a "
                                 "table in other units")
            return self
        for key, table in (("gyro_unit", IMU_GYRO_UNITS), ("accel_unit", IMU_ACCEL_UNITS)):
            u = units[key]
            if u is not None and table[u][1] != self.format:
                fits = [k for k, (_, f) in table.items() if f == self.format]
                raise ValueError(f"{key} {u!r} is a{'n' if table[u][1] == 'increment' else ''} {table[u][1]} but "
                                 f"imu.format is {self.format!r}: use one of {fits} or set imu.format")
        return self

    def si_scales(self) -> tuple[float, float, float]:
        """Factors from the file's time, gyro and accelerometer units to s, rad(/s), m/s(^2)."""
        g = self.gyro_unit or ("rad/s" if self.format == "rate" else "rad")
        a = self.accel_unit or ("m/s^2" if self.format == "rate" else "m/s")
        return IMU_TIME_UNITS[self.time_unit or "s"], IMU_GYRO_UNITS[g][0], IMU_ACCEL_UNITS[a][0]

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
    imu: ImuConfig | None = None  # required unless the vehicle has no IMU (ranges / wheel odometry: docs/ranges.md)
    gnss: GnssConfig | None = None
    truth: TruthConfig | None = None
    ranges: RangesConfig | None = None  # range beacons (docs/ranges.md)
    wheels: WheelOdometryConfig | None = None  # differential-drive wheel odometry (docs/ranges.md)
    depth: DepthConfig | None = None  # pressure depth of an AUV (docs/ranges.md)
    baseline: BaselineConfig | None = None  # dual-antenna GNSS baseline (docs/baseline-and-alignment.md)
    camera: CameraStreamConfig | None = None  # camera features (docs/camera-lidar.md)
    lidar: LidarStreamConfig | None = None  # lidar scans (docs/camera-lidar.md)
    target_tracking: TargetTrackingConfig | None = None  # S3 target tracking (docs/camera-lidar.md)
    odometer: OdometerConfig | None = None  # odometer: speed, distance, pulses, wheel speeds (docs/odometer.md)
    pedestrian: PedestrianConfig | None = None  # foot-mounted IMUs, closure (docs/pedestrian.md)
    second_imu: SecondImuConfig | None = None  # a second IMU on the same vehicle (docs/multi-imu.md)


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


# --- dual-antenna GNSS baseline (docs/baseline-and-alignment.md) -----------------------------------------------------------

class BaselinePhaseConfig(_Strict):
    """Single-difference carrier phases of the two antennas (``baseline_phase.csv``), used modulo one cycle.

    Phase sigma per satellite: ``sqrt(sigma_cycles^2 + (multipath_cycles * cos^4(3 el))^2)`` below
    30 deg elevation, ``sigma_cycles`` above.
    """

    file: str = "baseline_phase.csv"
    wavelength_m: float = Field(default=299792458.0 / 1575.42e6, gt=0)  #: GPS L1
    sigma_cycles: float = Field(default=0.05, gt=0)
    multipath_cycles: float = Field(default=0.1, ge=0)
    #: satellites below this elevation are not used [deg]
    elevation_mask_deg: float = Field(default=10.0, ge=0, lt=90)


class BaselineConfig(_Strict):
    """Dual-antenna GNSS receiver: direction of the antenna baseline (``baseline.csv``).

    ``baseline_b_m`` is the vector from the master to the slave antenna in the body frame (FLU) [m].
    When the file gives no sigmas, ``sigma = default_sigma_deg_m / length`` [deg] for each angle
    (the S4 rule, about 0.1 deg for a 1 m baseline).
    """

    file: str = "baseline.csv"
    baseline_b_m: tuple[float, float, float]
    rate_hz: float | None = Field(default=None, gt=0)
    default_sigma_deg_m: float = Field(default=0.1, gt=0)
    phase: BaselinePhaseConfig | None = None

    @field_validator("baseline_b_m")
    @classmethod
    def _nonzero(cls, v):
        n = float(np.linalg.norm(v))
        if not n > 0.01:
            raise ValueError(f"baseline length is {n:.4g} m: the vector from master to slave antenna must be at least 1 cm")
        return v

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.baseline_b_m))


# --- camera, lidar, target tracking (docs/camera-lidar.md: fgnav.vision, fgnav.lidar, fgnav.tracking) -----------

class CameraStreamConfig(_Strict):
    """A camera's tracked features (``features.csv``: ``t_s, track_id, u_px, v_px``) and its calibration.

    ``calibration`` names a ``camera.yaml`` beside ``dataset.yaml``; ``model`` gives the same content
    inline (validated by :class:`fgnav.vision.camera.CameraConfig` when read).
    """

    file: str = "features.csv"
    calibration: str | None = "camera.yaml"
    model: dict | None = None
    rate_hz: float | None = Field(default=None, gt=0)


class LidarExtrinsics(_Strict):
    """Lidar pose in the body frame: origin ``position_b_m`` [m] and axes (letters or a 3x3 ``R_bl``)."""

    position_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axes: str | list[list[float]] = "FLU"

    @field_validator("axes")
    @classmethod
    def _valid_axes(cls, v):
        axes_to_R_bs(v)
        return v


class LidarStreamConfig(_Strict):
    """Lidar scans: ``scans.csv`` (``t_s, file``) indexing ``.npy`` / ``.ply`` / ``.pcd`` point files
    (lidar frame, metres), or a CARMEN log (``format: carmen``)."""

    file: str = "scans.csv"
    format: Literal["index", "carmen"] = "index"
    extrinsics: LidarExtrinsics = Field(default_factory=LidarExtrinsics)
    rate_hz: float | None = Field(default=None, gt=0)
    range_sigma_m: float = Field(default=0.02, gt=0)
    #: per-point time offsets within a sweep are in a ``t_rel_s`` column of each point file, when present
    max_range_m: float = Field(default=100.0, gt=0)


class TargetLidarMount(_Strict):
    """2-D lidar of a tracking rig: position in the body frame [m] and yaw of its x axis [deg, CCW]."""

    position_b_m: tuple[float, float, float]
    yaw_deg: float = 0.0


class TargetNoise(_Strict):
    """1-sigma of the tracking sensors (the simulator's figures; chosen, S3 gives none)."""

    pixel_sigma_px: float = Field(default=1.0, gt=0)
    range_sigma_m: float = Field(default=0.02, gt=0)
    bearing_sigma_deg: float = Field(default=0.25, gt=0)
    range_rate_sigma_mps: float = Field(default=0.1, gt=0)


class FixedRigPose(_Strict):
    """Surveyed pose of a fixed rig: body origin in the working frame [m], heading [deg, CW from north]."""

    e_m: float = 0.0
    n_m: float = 0.0
    heading_deg: float = 0.0


class TargetTrackingConfig(_Strict):
    """S3 target tracking: camera detections (``file``: ``t_s, target_id, u_px, v_px``), lidar detections
    (``lidar_file``: ``t_s, target_id, range_m, bearing_rad[, range_rate_mps]``), the rig's camera
    (``camera``: content of a ``camera.yaml``) and lidar, the plane of the tracked point (``plane_z_b_m``,
    body frame), and the rig pose (``rig``: fixed; absent: moving, navigated by fgnav)."""

    file: str = "target_camera.csv"
    lidar_file: str | None = "target_lidar.csv"
    camera: dict
    lidar: TargetLidarMount
    plane_z_b_m: float
    noise: TargetNoise = Field(default_factory=TargetNoise)
    rig: FixedRigPose | None = None
    truth_file: str | None = None


# --- range beacons and differential-drive wheel odometry (docs/ranges.md) ----------------------------------

class RangeOffsetConfig(_Strict):
    """Range offset (antenna and electronics delay) estimated as a state: prior mean 0, sigma ``sigma_m``.

    ``per``: ``none`` (not modelled), ``sensor`` (one for the ranging sensor) or ``beacon`` (one per beacon).
    """

    per: Literal["none", "sensor", "beacon"] = "none"
    sigma_m: float = Field(default=1.0, gt=0)


class RangeScaleConfig(_Strict):
    """Range scale factor (sound speed, clock rate, propagation speed) estimated as a state.

    The measured range is ``(1 + s) rho``; ``s`` has prior mean 0 and sigma ``sigma_ppm`` (1e-6).
    The prior is 10 % by default: real ranging reads several percent long or short (GTSAM's Plaza sets
    6-7 %), and a tight prior makes the offset and the beacons absorb it.  On by default (one scale for
    the sensor): a dataset that does not mention it still finds a several-percent error
    (docs/ranges.md#range-calibration-defaults); ``per: none`` turns it off.
    """

    per: Literal["none", "sensor", "beacon"] = "sensor"
    sigma_ppm: float = Field(default=100000.0, gt=0)


class BeaconEntry(_Strict):
    """One beacon of ``beacons.yaml``: known, known with an uncertainty (sigmas), or unknown."""

    id: int
    e_m: float | None = None
    n_m: float | None = None
    u_m: float | None = None
    lat_deg: float | None = Field(default=None, ge=-90, le=90)
    lon_deg: float | None = Field(default=None, ge=-180, le=180)
    h_m: float | None = Field(default=None, ge=-12000, le=1e8)
    sigma_m: float | None = Field(default=None, gt=0)
    sigma_e_m: float | None = Field(default=None, gt=0)
    sigma_n_m: float | None = Field(default=None, gt=0)
    sigma_u_m: float | None = Field(default=None, gt=0)
    unknown: bool = False

    @model_validator(mode="after")
    def _consistent(self):
        enu = [self.e_m, self.n_m, self.u_m]
        geo = [self.lat_deg, self.lon_deg, self.h_m]
        has_enu = any(x is not None for x in enu)
        has_geo = any(x is not None for x in geo)
        sig3 = [self.sigma_e_m, self.sigma_n_m, self.sigma_u_m]
        if self.unknown:
            if has_enu or has_geo or self.sigma_m is not None or any(s is not None for s in sig3):
                raise ValueError("an unknown beacon takes no position and no sigma (it is estimated from the ranges); "
                                 "give a position with sigma_m for a beacon known with an uncertainty")
            return self
        if has_enu and has_geo:
            raise ValueError("give the position either in ENU (e_m, n_m, u_m) or geodetic (lat_deg, lon_deg, h_m), not both")
        if not has_enu and not has_geo:
            raise ValueError("position missing: give e_m, n_m[, u_m] or lat_deg, lon_deg, h_m, or unknown: true")
        if has_enu and (self.e_m is None or self.n_m is None):
            raise ValueError("ENU position needs e_m and n_m (and u_m for 3-D ranges)")
        if has_geo and any(x is None for x in geo):
            raise ValueError("geodetic position needs lat_deg, lon_deg and h_m")
        if self.sigma_m is not None and any(s is not None for s in sig3):
            raise ValueError("give either sigma_m (isotropic) or sigma_e_m, sigma_n_m, sigma_u_m, not both")
        if any(s is not None for s in sig3) and any(s is None for s in sig3):
            raise ValueError("per-axis sigmas need all of sigma_e_m, sigma_n_m, sigma_u_m")
        return self

    @property
    def status(self) -> str:
        """``known``, ``uncertain`` or ``unknown``."""
        if self.unknown:
            return "unknown"
        return "uncertain" if (self.sigma_m is not None or self.sigma_e_m is not None) else "known"


class BeaconsFile(_Strict):
    """Top level of ``beacons.yaml``."""

    lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    beacons: list[BeaconEntry] = Field(min_length=1)

    @model_validator(mode="after")
    def _unique_ids(self):
        ids = [b.id for b in self.beacons]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"beacon id(s) {dup} appear more than once")
        return self


class RangesConfig(_Strict):
    """Ranges to beacons (``ranges.csv``) and the beacons themselves (``beacons.yaml``).

    ``measurement``: ``range`` (two-way range), ``toa`` (time of arrival with an unknown emission time or
    receiver clock, one unknown per epoch, in metres) or ``tdoa`` (range difference to the reference
    beacon in the ``ref_beacon_id`` column).  ``dimensions``: 3 (spatial) or 2 (horizontal ranges).
    See docs/ranges.md.
    """

    file: str = "ranges.csv"
    beacons_file: str = "beacons.yaml"
    #: the beacons (and antenna lever arm) inline instead of in ``beacons_file`` (then not read)
    beacons: BeaconsFile | None = None
    measurement: Literal["range", "toa", "tdoa"] = "range"
    dimensions: Literal[2, 3] = 3
    offset: RangeOffsetConfig = Field(default_factory=RangeOffsetConfig)
    scale: RangeScaleConfig = Field(default_factory=RangeScaleConfig)
    #: default 1-sigma of a range when the file has no sigma_m column [m]
    sigma_m: float | None = Field(default=None, gt=0)


class DepthConfig(_Strict):
    """Pressure depth (``depth.csv``: ``t_s, depth_m[, sigma_m]``), metres below ``datum_h_m``.

    ``datum_h_m`` is the WGS84 ellipsoidal height of the zero-depth surface (the water surface);
    ``lever_arm_b_m`` the pressure sensor in the body frame (FLU).
    """

    file: str = "depth.csv"
    datum_h_m: float = 0.0
    sigma_m: float | None = Field(default=None, gt=0)
    lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rate_hz: float | None = Field(default=None, gt=0)


class WheelOdometryConfig(_Strict):
    """Differential-drive wheel odometry (``odometer.csv``: ``t_s, v_left_mps, v_right_mps``).

    A sample at ``t_s[k]`` is the mean wheel speed over ``(t_s[k-1], t_s[k]]`` (the IMU convention);
    forward speed ``(v_l + v_r) / 2``, yaw rate ``(v_r - v_l) / track_width_m``.  ``sigma_wheel_mps`` is
    the 1-sigma of one sample of each wheel speed unless the file has ``sigma_v_left_mps`` and
    ``sigma_v_right_mps`` columns.  ``lever_arm_b_m``: centre of the wheel axle in the body frame (FLU).
    """

    file: str = "odometer.csv"
    track_width_m: float = Field(gt=0)
    sigma_wheel_mps: float | None = Field(default=None, gt=0)
    lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rate_hz: float | None = Field(default=None, gt=0)


# --- odometer (docs/odometer.md: fgnav.graph.odometer_block, fgnav.graph.nhc_block) ------------------------

class OdometerScaleFactor(_Strict):
    """Odometer scale-factor error ``k`` (true speed = (1 + k) x measured speed), estimated as a state.

    Prior ``N(0, initial_sigma^2)`` at the start, then a random walk (``rw_per_sqrt_h``, S1) or, with
    ``corr_time_s``, a first-order Gauss-Markov process of stationary sigma ``initial_sigma`` (S2).
    """

    initial_sigma: float = Field(default=0.02, gt=0)
    rw_per_sqrt_h: float = Field(default=0.002, ge=0)
    corr_time_s: float | None = Field(default=None, gt=0)


class OdometerConfig(_Strict):
    """Odometer (``odometer.csv``): forward speed, distance increments, pulse counts or wheel speeds.

    Columns decide the form: ``speed_mps``; ``distance_m`` (increment over ``(t[k-1], t[k]]``);
    ``pulses`` (count over the same interval, needs ``metres_per_pulse``); wheel speeds ``fl_mps,
    fr_mps, rl_mps, rr_mps`` (any of them; ``wheels`` says which make the speed).  ``use`` picks one
    when the file has several.  ``lever_arm_b_m``: measurement point in the body frame (FLU) [m]
    (rear-axle centre for rear wheels or a gearbox sensor).  ``nhc_point_b_m``: the point that does not
    slip sideways (rear-axle centre of a front-steered car) [m], for the non-holonomic constraint.
    ``mounting_*``: nominal pitch and heading of the vehicle's longitudinal axis relative to the IMU's
    x axis (nose-up and clockwise positive) [deg] and their prior sigma.
    """

    file: str = "odometer.csv"
    rate_hz: float | None = Field(default=None, gt=0)
    use: Literal["auto", "speed", "wheels", "distance", "pulses"] = "auto"
    wheels: Literal["rear", "front", "all"] = "rear"
    metres_per_pulse: float | None = Field(default=None, gt=0)
    lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    nhc_point_b_m: tuple[float, float, float] | None = None
    mounting_pitch_deg: float = Field(default=0.0, ge=-30, le=30)
    mounting_heading_deg: float = Field(default=0.0, ge=-30, le=30)
    mounting_sigma_deg: float = Field(default=2.0, gt=0)
    #: white noise of one speed sample [m/s] (speed and wheel forms)
    speed_sigma_mps: float = Field(default=0.05, gt=0)
    #: white noise of one cumulative-distance sample [m] (distance form; pulses add metres_per_pulse/sqrt(12))
    distance_sigma_m: float = Field(default=0.005, ge=0)
    #: correlation time of the speed errors (a filtered CAN speed) [s]; 0: white
    speed_corr_time_s: float = Field(default=0.0, ge=0)
    #: added to the time stamps (measurement latency) [s]
    time_offset_s: float = 0.0
    scale_factor: OdometerScaleFactor = Field(default_factory=OdometerScaleFactor)


DatasetConfig.model_rebuild()
