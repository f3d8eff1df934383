"""The ``second_imu`` section of ``dataset.yaml``: a second IMU rigidly mounted on the vehicle (docs/multi-imu.md).

Its own pydantic model (strict like :mod:`fgnav.config`'s, not importing it, so that
:mod:`fgnav.config` can import this module at its top, as it does :mod:`fgnav.pedestrian.config`).

Frames: ``a`` is the primary IMU's body frame (the dataset's ``imu``, x forward, y left, z up), ``b``
the second IMU's body frame (its sensor axes after its own ``axes``).  The mounting is the pose of
``b`` in ``a``, ``T_ab = (R_ab, lever_arm_b_m)``: a vector with coordinates ``x_b`` in the second
body's axes has coordinates ``R_ab x_b`` in the primary's, and the second IMU's origin is at
``lever_arm_b_m`` in the primary's axes.  ``R_ab = Rz(yaw) Ry(pitch) Rx(roll)`` with
``rotation_b_deg = (roll, pitch, yaw)``, right-handed rotations about the primary's x, y, z axes.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator
from scipy.spatial.transform import Rotation

from .errors import ConfigError
from .transform import axes_to_R_bs


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SecondImuConfig(_Strict):
    """A second IMU on the same rigid body as the dataset's ``imu`` (same format, rate, units and noise
    model unless stated here).

    Attributes
    ----------
    name : str
        The second body's name: its outputs are ``trajectory_<name>.csv`` and ``imu_bias_<name>.csv``.
    file : str
        Its IMU table, read by the same reader with the same checks as ``imu.csv``.
    rate_hz : float or None
        Its sampling rate (None: the primary's ``imu.rate_hz``).
    axes : str or 3x3 or None
        Its sensor axes in its own body frame ``b`` (None: the primary's ``imu.axes``).
    lever_arm_b_m : 3 floats
        Its origin in the primary body frame ``a`` [m].
    rotation_b_deg : 3 floats
        ``(roll, pitch, yaw)`` of its body frame in the primary's [deg] (module docstring).
    mounting_sigma_m, mounting_sigma_deg : float
        How rigidly the two bodies hold their declared pose at any one instant (flex, vibration), the
        sigma of the rigid-body factor at every keyframe [m, deg].  A constant error of the declared
        mounting is not what this models (docs/multi-imu.md, Limits).
    """

    name: str = Field(pattern=r"^[a-z][a-z0-9_]*$")
    file: str
    rate_hz: float | None = Field(default=None, gt=0)
    axes: str | list[list[float]] | None = None
    lever_arm_b_m: tuple[float, float, float]
    rotation_b_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mounting_sigma_m: float = Field(default=0.001, gt=0)
    mounting_sigma_deg: float = Field(default=0.01, gt=0)

    @field_validator("axes")
    @classmethod
    def _valid_axes(cls, v):
        if v is not None:
            axes_to_R_bs(v)  # raises ValueError with a clear message
        return v

    @property
    def R_ab(self) -> np.ndarray:
        """Rotation from the second body's axes to the primary's."""
        roll, pitch, yaw = self.rotation_b_deg
        return Rotation.from_euler("ZYX", [yaw, pitch, roll], degrees=True).as_matrix()

    @property
    def lever_a_m(self) -> np.ndarray:
        return np.asarray(self.lever_arm_b_m, dtype=float)

    def imu_section(self, primary):
        """The primary's ``imu`` section (an :class:`fgnav.config.ImuConfig`) with this IMU's file, rate and axes:
        what :func:`fgnav.io.dataset.read_imu` reads this IMU's table with."""
        update = {"file": self.file}
        if self.rate_hz is not None:
            update["rate_hz"] = self.rate_hz
        if self.axes is not None:
            update["axes"] = self.axes
        return primary.model_validate({**primary.model_dump(), **update})


def bodies_summary(cfg) -> dict | None:
    """``summary.json``'s ``bodies`` section of a dataset (an :class:`fgnav.config.DatasetConfig`) with a
    second IMU: each body's IMU file and output file, the mounting; None with one IMU."""
    sec = cfg.second_imu
    if sec is None:
        return None
    return {
        "primary": {"imu_file": cfg.imu.file, "trajectory": "trajectory.csv", "imu_bias": "imu_bias.csv"},
        sec.name: {"imu_file": sec.file, "trajectory": f"trajectory_{sec.name}.csv",
                   "imu_bias": f"imu_bias_{sec.name}.csv", "lever_arm_b_m": list(sec.lever_arm_b_m),
                   "rotation_b_deg": list(sec.rotation_b_deg), "mounting_sigma_m": sec.mounting_sigma_m,
                   "mounting_sigma_deg": sec.mounting_sigma_deg},
    }


#: why the online mode and the Kalman baselines do not take a second IMU (docs/multi-imu.md)
OFFLINE_ONLY = ("a second IMU (dataset.yaml second_imu) is smoothed offline only; leave it out with "
                "--without second_imu (docs/multi-imu.md)")


def online_recording(rec, options):
    """The recording the online mode replays: refused with a second IMU, which the fixed-lag smoother
    does not carry, unless ``--without second_imu`` leaves it out (then its stream is dropped)."""
    if "second_imu" not in rec.streams:
        return rec
    if "second_imu" not in options.without:
        raise ConfigError(f"--mode online: {OFFLINE_ONLY}")
    return replace(rec, streams={k: v for k, v in rec.streams.items() if k != "second_imu"})
