"""IMU specification and error model: what a real sensor adds to the ideal rates and specific forces.

Measured value in the sensor's own axes ``s`` (per sensor, gyro or accelerometer)::

    y_s = Q( (I + S + M) x_s + b_turn_on + b_gm(t) + n )

- ``x_s = R_bs^T x_b``: the ideal body-frame value rotated into the sensor axes (``axes``);
- ``S = diag(s)``: scale-factor errors, random constants ``N(0, sf_ppm^2) * 1e-6`` per axis;
- ``M``: misalignment / non-orthogonality, random constant off-diagonal elements ``N(0, mis^2)``;
- ``b_turn_on``: random constant per axis, ``N(0, sigma_turn_on^2)``;
- ``b_gm``: first-order Gauss-Markov bias (``sigma``, ``tau``; exact discretisation, stationary
  start) or, instead, a random walk from 0 (``*_bias_rw_*``);
- ``n``: white noise, per-sample sigma ``density / sqrt(dt)`` (density = ARW or VRW);
- ``Q``: quantisation of the angle / velocity *increment* with the remainder carried to the next
  sample (as integrating IMUs do), so it adds no drift; off when the LSB is 0.

Scale factor, misalignment and quantisation default to off (fgnav's estimator does not model them).
Units in the field names: deg/sqrt(h), m/s/sqrt(h), deg/h, m/s^2, ppm, mrad, rad, m/s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import ImuNoise
from ..transform import axes_to_R_bs
from .rng import gauss_markov, random_walk, stream

#: default ADIS16488 figures measured in S1 (white noise, bias instability) plus our assumptions
ADIS16488_S1 = dict(
    gyro_arw_deg_per_sqrt_h=0.51,
    accel_vrw_mps_per_sqrt_h=0.24,
    gyro_bias_initial_sigma_deg_per_h=100.0,
    accel_bias_initial_sigma_mps2=0.02,
    gyro_bias_instability_deg_per_h=7.2,
    gyro_bias_corr_time_s=600.0,
    accel_bias_instability_mps2=0.0006,
    accel_bias_corr_time_s=600.0,
)


@dataclass(frozen=True)
class ImuSpec:
    """A simulated IMU: sampling, mounting and error figures.

    Attributes
    ----------
    rate_hz : float
        Sampling rate; sample ``k`` is at ``t = k / rate_hz`` and holds the mean over the previous period.
    axes : str or tuple
        Sensor axes in the body frame (``"FLU"``, ``"FRD"``, ... or a 3x3 ``R_bs``), as in ``dataset.yaml``.
    errors : bool
        False writes the ideal (error-free) IMU; the noise block of ``dataset.yaml`` still states the
        figures below (the estimator needs them) and the README says the data are ideal.
    gyro_arw_deg_per_sqrt_h, accel_vrw_mps_per_sqrt_h : float
        White-noise densities.
    gyro_bias_initial_sigma_deg_per_h, accel_bias_initial_sigma_mps2 : float
        Turn-on bias sigma.
    gyro_bias_instability_deg_per_h, gyro_bias_corr_time_s : float or None
        Gauss-Markov bias sigma and correlation time ...
    gyro_bias_rw_deg_per_h_per_sqrt_h : float or None
        ... or a bias random walk instead (give one of the two models).
    accel_bias_instability_mps2, accel_bias_corr_time_s, accel_bias_rw_mps2_per_sqrt_h
        Same for the accelerometers.
    gyro_scale_factor_ppm, accel_scale_factor_ppm : float
        1-sigma of the random constant scale-factor error per axis.
    gyro_misalignment_mrad, accel_misalignment_mrad : float
        1-sigma of each random constant off-diagonal coupling.
    gyro_quantization_rad, accel_quantization_mps : float
        LSB of the angle and velocity increments (0 = no quantisation).
    """

    rate_hz: float = 100.0
    axes: str | tuple = "FLU"
    errors: bool = True
    gyro_arw_deg_per_sqrt_h: float = ADIS16488_S1["gyro_arw_deg_per_sqrt_h"]
    accel_vrw_mps_per_sqrt_h: float = ADIS16488_S1["accel_vrw_mps_per_sqrt_h"]
    gyro_bias_initial_sigma_deg_per_h: float = ADIS16488_S1["gyro_bias_initial_sigma_deg_per_h"]
    accel_bias_initial_sigma_mps2: float = ADIS16488_S1["accel_bias_initial_sigma_mps2"]
    gyro_bias_instability_deg_per_h: float | None = ADIS16488_S1["gyro_bias_instability_deg_per_h"]
    gyro_bias_corr_time_s: float | None = ADIS16488_S1["gyro_bias_corr_time_s"]
    gyro_bias_rw_deg_per_h_per_sqrt_h: float | None = None
    accel_bias_instability_mps2: float | None = ADIS16488_S1["accel_bias_instability_mps2"]
    accel_bias_corr_time_s: float | None = ADIS16488_S1["accel_bias_corr_time_s"]
    accel_bias_rw_mps2_per_sqrt_h: float | None = None
    gyro_scale_factor_ppm: float = 0.0
    accel_scale_factor_ppm: float = 0.0
    gyro_misalignment_mrad: float = 0.0
    accel_misalignment_mrad: float = 0.0
    gyro_quantization_rad: float = 0.0
    accel_quantization_mps: float = 0.0

    def __post_init__(self):
        if not self.rate_hz > 0:
            raise ValueError(f"imu rate_hz must be positive, got {self.rate_hz}")
        axes_to_R_bs(self.axes if isinstance(self.axes, str) else np.asarray(self.axes, float))
        _ = self.noise  # validates the bias-model combination

    @property
    def R_bs(self) -> np.ndarray:
        """Rotation from the sensor axes to the body frame (FLU)."""
        return axes_to_R_bs(self.axes if isinstance(self.axes, str) else np.asarray(self.axes, float))

    @property
    def yaml_axes(self):
        """``axes`` as written to ``dataset.yaml``."""
        return self.axes if isinstance(self.axes, str) else [list(map(float, r)) for r in self.axes]

    @property
    def noise(self) -> ImuNoise:
        """The ``imu.noise`` block of ``dataset.yaml`` (exactly the simulated figures)."""
        keys = ImuNoise.model_fields.keys()
        return ImuNoise(**{k: getattr(self, k) for k in keys if getattr(self, k) is not None})


@dataclass(frozen=True)
class ImuErrors:
    """Realised errors of one run (sensor axes ``s`` unless stated).

    Attributes
    ----------
    gyro_bias_s, accel_bias_s : (K, 3)
        Total bias (turn-on + Gauss-Markov or random walk) at each sample [rad/s, m/s^2].
    gyro_white_s, accel_white_s : (K, 3)
        White noise of each sample.
    gyro_M, accel_M : (3, 3)
        ``I + S + M`` (scale factor and misalignment).
    """

    gyro_bias_s: np.ndarray
    accel_bias_s: np.ndarray
    gyro_white_s: np.ndarray
    accel_white_s: np.ndarray
    gyro_M: np.ndarray
    accel_M: np.ndarray


def white_sigma_per_sample(spec: ImuSpec) -> tuple[float, float]:
    """Per-sample white-noise sigmas ``(gyro rad/s, accel m/s^2)`` at ``spec.rate_hz``."""
    n = spec.noise
    root = np.sqrt(spec.rate_hz)  # density / sqrt(dt)
    return n.gyro_white_radps_sqrt_hz * root, n.accel_white_mps2_sqrt_hz * root


def _bias(spec: ImuSpec, sensor: str, t_s, seed: int) -> np.ndarray:
    s0, sp, tau = spec.noise.bias_process(sensor)
    turn_on = stream(seed, f"imu.{sensor}.turn_on").standard_normal(3) * s0
    rng = stream(seed, f"imu.{sensor}.bias_drift")
    if np.isfinite(tau):
        drift = gauss_markov(rng, t_s, sp, tau, (3,))
    else:
        drift = random_walk(rng, t_s, sp, (3,))
    return turn_on[None, :] + drift


def _coupling(seed: int, sensor: str, sf_ppm: float, mis_mrad: float) -> np.ndarray:
    sf = stream(seed, f"imu.{sensor}.scale_factor").standard_normal(3) * sf_ppm * 1e-6
    mis = stream(seed, f"imu.{sensor}.misalignment").standard_normal((3, 3)) * mis_mrad * 1e-3
    np.fill_diagonal(mis, 0.0)
    return np.eye(3) + np.diag(sf) + mis


def _quantise(x, dt: float, lsb: float) -> np.ndarray:
    if lsb <= 0:
        return x
    q = np.round(np.cumsum(x * dt, axis=0) / lsb) * lsb
    return np.diff(q, axis=0, prepend=np.zeros((1, x.shape[1]))) / dt


def realise_errors(spec: ImuSpec, t_s, seed: int) -> ImuErrors:
    """Draw every IMU error of a run (each source from its own named stream)."""
    t_s = np.asarray(t_s, float)
    sg, sa = white_sigma_per_sample(spec)
    n = len(t_s)
    return ImuErrors(
        gyro_bias_s=_bias(spec, "gyro", t_s, seed),
        accel_bias_s=_bias(spec, "accel", t_s, seed),
        gyro_white_s=stream(seed, "imu.gyro.white").standard_normal((n, 3)) * sg,
        accel_white_s=stream(seed, "imu.accel.white").standard_normal((n, 3)) * sa,
        gyro_M=_coupling(seed, "gyro", spec.gyro_scale_factor_ppm, spec.gyro_misalignment_mrad),
        accel_M=_coupling(seed, "accel", spec.accel_scale_factor_ppm, spec.accel_misalignment_mrad),
    )


def measure(spec: ImuSpec, gyro_b, accel_b, errors: ImuErrors | None):
    """Sensor output in the sensor's axes from ideal body-frame values.

    Parameters
    ----------
    spec : ImuSpec
    gyro_b, accel_b : (K, 3)
        Ideal mean rates [rad/s] and specific forces [m/s^2], body frame (FLU).
    errors : ImuErrors or None
        None gives the ideal output (only rotated into the sensor axes).

    Returns
    -------
    gyro_s, accel_s : (K, 3)
    """
    R_bs = spec.R_bs
    gyro_s = np.asarray(gyro_b) @ R_bs  # rows: R_bs^T @ x_b
    accel_s = np.asarray(accel_b) @ R_bs
    if errors is None:
        return gyro_s, accel_s
    dt = 1.0 / spec.rate_hz
    gyro_s = gyro_s @ errors.gyro_M.T + errors.gyro_bias_s + errors.gyro_white_s
    accel_s = accel_s @ errors.accel_M.T + errors.accel_bias_s + errors.accel_white_s
    return _quantise(gyro_s, dt, spec.gyro_quantization_rad), _quantise(accel_s, dt, spec.accel_quantization_mps)


__all__ = ["ImuSpec", "ImuErrors", "realise_errors", "measure", "white_sigma_per_sample"]
