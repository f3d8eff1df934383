"""Simulated GNSS receiver solution: antenna position and velocity with realistic errors.

Antenna (lever arm ``l_b`` in the body frame, FLU)::

    p_ant = p + R_nb l_b                       (added in ECEF with the local ENU axes)
    v_ant = v_n + R_nb (omega_eb^b x l_b),     omega_eb^b = omega_ib^b - R_nb^T omega_ie^n

Errors in local ENU at the antenna, per epoch::

    e = b_gm(t) + k(t) * w + o(t)

- ``b_gm``: slow receiver bias, first-order Gauss-Markov per axis (sigma_e/n/u, tau), exact
  discretisation on the nominal epoch grid, stationary start;
- ``w``: white noise ``N(0, diag(sigma_h, sigma_h, sigma_v)^2)``; velocity noise ``N(0, sigma_vel^2)``
  per component;
- ``k``: 1, or the noise factor of a degradation window (reported sigmas are multiplied too);
- ``o``: rare outliers, probability ``p`` per epoch, a horizontal jump of uniform size in
  ``[outlier_min_m, outlier_max_m]`` and uniform direction; the reported sigma is unchanged.

Epochs lie at exact multiples of the period (``m / rate_hz``, same time base as the IMU); epochs in
outage windows (``t0 <= t < t0 + duration``, including 0-satellite degradations) are not delivered.
All random numbers are drawn on the full nominal grid, so the schedule of outages does not change
the errors of the other epochs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..config import GnssBias
from ..earth import R_en, ecef_to_geodetic, geodetic_to_ecef
from ..recording import GnssStream
from .imu import body_rates
from .rng import gauss_markov, stream
from .trajectory import Trajectory


@dataclass(frozen=True)
class GnssEvent:
    """A window of degraded or missing GNSS solutions.

    Attributes
    ----------
    t0_s, duration_s : float
        Start and length [s]; epochs with ``t0 <= t < t0 + duration`` are affected.
    nsat : int
        Satellites during the window; 0 means no solution (no epochs delivered).
    noise_factor : float
        Multiplies the white noise and the reported sigmas (degraded solutions, quality 2).
    label : str
        Description for the README.
    """

    t0_s: float
    duration_s: float
    nsat: int = 0
    noise_factor: float = 1.0
    label: str = "outage"

    @property
    def t1_s(self) -> float:
        return self.t0_s + self.duration_s

    @property
    def is_outage(self) -> bool:
        return self.nsat == 0


@dataclass(frozen=True)
class GnssSpec:
    """A simulated GNSS receiver (single-frequency code solution, position and velocity).

    Attributes
    ----------
    rate_hz : float
        Solution rate; epochs at ``m / rate_hz``.
    lever_arm_b_m : tuple of 3 float
        Antenna phase centre in the body frame (FLU) [m].
    errors : bool
        False gives exact antenna positions and velocities (the reported sigmas stay as below).
    velocity : bool
        Also deliver the velocity (``ve_mps, vn_mps, vu_mps, sigma_v_mps``).
    sigma_horizontal_m, sigma_vertical_m : float
        White position noise per horizontal axis and vertical [m]; also the reported sigmas.
    sigma_velocity_mps : float
        White velocity noise per component [m/s]; also the reported sigma.
    bias_sigma_e_m, bias_sigma_n_m, bias_sigma_u_m : float
        Stationary sigma of the slow position bias [m] (0 for none).
    bias_corr_time_s : float
        Its correlation time [s].
    outlier_probability : float
        Probability of an outlier per epoch.
    outlier_min_m, outlier_max_m : float
        Range of the horizontal outlier jump [m].
    nsat : int
        Satellites in normal conditions.
    """

    rate_hz: float = 1.0
    lever_arm_b_m: tuple = (0.5, 0.0, 1.3)
    errors: bool = True
    velocity: bool = True
    sigma_horizontal_m: float = 0.5
    sigma_vertical_m: float = 1.0
    sigma_velocity_mps: float = 0.05
    bias_sigma_e_m: float = 1.0
    bias_sigma_n_m: float = 1.0
    bias_sigma_u_m: float = 1.5
    bias_corr_time_s: float = 600.0
    outlier_probability: float = 0.002
    outlier_min_m: float = 5.0
    outlier_max_m: float = 20.0
    nsat: int = 12

    def __post_init__(self):
        if not self.rate_hz > 0:
            raise ValueError(f"gnss rate_hz must be positive, got {self.rate_hz}")
        if len(self.lever_arm_b_m) != 3:
            raise ValueError("gnss lever_arm_b_m needs three components (FLU, metres)")
        for k in ("sigma_horizontal_m", "sigma_vertical_m", "sigma_velocity_mps"):
            if not getattr(self, k) > 0:
                raise ValueError(f"gnss {k} must be positive (it is also the reported sigma)")
        if not 0.0 <= self.outlier_probability <= 1.0:
            raise ValueError("gnss outlier_probability must be within [0, 1]")

    @property
    def bias_sigma_enu_m(self) -> np.ndarray:
        return np.array([self.bias_sigma_e_m, self.bias_sigma_n_m, self.bias_sigma_u_m], float)

    @property
    def position_bias(self) -> GnssBias | None:
        """The ``gnss.position_bias`` block of ``dataset.yaml`` (None when there is no bias)."""
        s = self.bias_sigma_enu_m
        if not np.all(s > 0):
            return None
        return GnssBias(sigma_e_m=s[0], sigma_n_m=s[1], sigma_u_m=s[2], corr_time_s=self.bias_corr_time_s)


def nominal_epochs(rate_hz: float, t_end_s: float) -> np.ndarray:
    """Epochs ``m / rate_hz`` for ``m = 0, 1, ...`` up to ``t_end_s`` (inclusive) [s]."""
    m = np.arange(int(np.floor(t_end_s * rate_hz + 1e-9)) + 1)
    return m / rate_hz


def antenna_state(traj: Trajectory, t_s, lever_arm_b_m):
    """True antenna position (ECEF, geodetic) and ENU velocity at the antenna.

    Returns
    -------
    p_e : (N, 3) ECEF [m]
    lat_deg, lon_deg, h_m : (N,)
    v_n : (N, 3) velocity in the ENU axes at the antenna [m/s]
    """
    kin = traj.kinematics(t_s)
    rates = body_rates(kin)
    R = rates["R_nb"]
    l_b = np.asarray(lever_arm_b_m, float)
    R_en_body = R_en(kin.lat_deg, kin.lon_deg)
    p_e = geodetic_to_ecef(kin.lat_deg, kin.lon_deg, kin.h_m) + np.einsum("nij,nj->ni", R_en_body, R @ l_b)
    lat, lon, h = ecef_to_geodetic(p_e)
    v_n_body = kin.v_n + np.einsum("nij,nj->ni", R, np.cross(rates["omega_eb_b"], l_b))
    v_e = np.einsum("nij,nj->ni", R_en_body, v_n_body)
    v_n = np.einsum("nji,nj->ni", R_en(lat, lon), v_e)
    return p_e, lat, lon, h, v_n


def simulate_gnss(spec: GnssSpec, traj: Trajectory, t_end_s: float, events, seed: int):
    """GNSS solutions and their true errors.

    Parameters
    ----------
    spec : GnssSpec
    traj : Trajectory
    t_end_s : float
        Last possible epoch [s].
    events : sequence of GnssEvent
    seed : int

    Returns
    -------
    stream : GnssStream
        Delivered epochs (as written to ``gnss.csv``).
    errors : pandas.DataFrame
        ``t_s, bias_e_m, bias_n_m, bias_u_m, outlier, err_e_m, err_n_m, err_u_m`` (+ velocity errors
        ``err_ve_mps, err_vn_mps, err_vu_mps``) for the delivered epochs (``truth_gnss_errors.csv``).
    """
    t = nominal_epochs(spec.rate_hz, t_end_s)
    n = len(t)
    sig_w = np.array([spec.sigma_horizontal_m, spec.sigma_horizontal_m, spec.sigma_vertical_m])
    # every source drawn on the full nominal grid, each from its own stream
    bias = gauss_markov(stream(seed, "gnss.position_bias"), t, spec.bias_sigma_enu_m, spec.bias_corr_time_s, (3,))
    white_p = stream(seed, "gnss.white_position").standard_normal((n, 3)) * sig_w
    white_v = stream(seed, "gnss.white_velocity").standard_normal((n, 3)) * spec.sigma_velocity_mps
    rng_o = stream(seed, "gnss.outlier")
    is_outlier = rng_o.random(n) < spec.outlier_probability
    size = rng_o.uniform(spec.outlier_min_m, spec.outlier_max_m, n)
    azim = rng_o.uniform(0.0, 2.0 * np.pi, n)
    outlier = np.where(is_outlier[:, None], np.stack([size * np.sin(azim), size * np.cos(azim), np.zeros(n)], -1), 0.0)

    keep = np.ones(n, bool)
    factor = np.ones(n)
    nsat = np.full(n, int(spec.nsat))
    quality = np.ones(n, np.int64)
    for ev in events:
        inside = (t >= ev.t0_s) & (t < ev.t1_s)
        if ev.is_outage:
            keep &= ~inside
        else:
            factor[inside] = np.maximum(factor[inside], ev.noise_factor)
            nsat[inside] = np.minimum(nsat[inside], ev.nsat)
            quality[inside] = 2
    if not spec.errors:
        bias[:] = 0.0
        white_p[:] = 0.0
        white_v[:] = 0.0
        outlier[:] = 0.0
        is_outlier[:] = False
    err = bias + factor[:, None] * white_p + outlier
    verr = factor[:, None] * white_v

    t, err, verr, bias, factor = t[keep], err[keep], verr[keep], bias[keep], factor[keep]
    nsat, quality, is_outlier = nsat[keep], quality[keep], is_outlier[keep]
    p_e, lat, lon, h, v_n = antenna_state(traj, t, spec.lever_arm_b_m)
    p_meas = p_e + np.einsum("nij,nj->ni", R_en(lat, lon), err)
    lat_m, lon_m, h_m = ecef_to_geodetic(p_meas)
    sig = factor[:, None] * sig_w[None, :]
    vel = sv = None
    if spec.velocity:
        vel = v_n + verr
        sv = np.repeat((factor * spec.sigma_velocity_mps)[:, None], 3, axis=1)
    gnss = GnssStream(t, lat_m, lon_m, h_m, sig, vel, sv, quality, nsat)
    table = pd.DataFrame({
        "t_s": t,
        "bias_e_m": bias[:, 0], "bias_n_m": bias[:, 1], "bias_u_m": bias[:, 2],
        "outlier": is_outlier.astype(np.int64),
        "err_e_m": err[:, 0], "err_n_m": err[:, 1], "err_u_m": err[:, 2],
    })
    if spec.velocity:
        table["err_ve_mps"], table["err_vn_mps"], table["err_vu_mps"] = verr[:, 0], verr[:, 1], verr[:, 2]
    return gnss, table
