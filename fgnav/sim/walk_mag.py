"""The magnetometer of a ``walk-s7`` foot: the AK8963 of the MPU-9250 in a local field with indoor disturbances.

The reading in the IMU's body frame (x forward, y left, z up) is

    m_b = R_wb^T (m_w + d_w(p)) + hard_iron_b + noise

- ``m_w``: the local geomagnetic field, from a declination, an inclination and an intensity (the
  preset's defaults are the order of the WMM's at its origin, Moscow: 11 deg east, 72 deg down, 52 uT;
  what matters is that the dataset declares the field the simulator used);
- ``d_w(p)``: indoor disturbances, a spatially varying field (steel and wiring in and near the floor):
  blobs ``a_k exp(-|p - c_k|^2 / (2 r^2))`` centred near the walked path, one per
  ``disturbance_spacing_m`` of path on average, each a random direction with magnitude
  ``disturbance_uT``, radius ``disturbance_radius_m``; a foot standing on one reads a field bent by up
  to that much, on every pass (the same spot gives the same error, as indoors);
- ``hard_iron_b``: a constant offset in the body frame (the magnitude given, a random direction per foot);
  the dataset declares it as calibrated (``feet[].mag_hard_iron_uT``);
- ``noise``: white, ``noise_uT`` per axis and sample.  The MPU-9250 datasheet (PS-MPU-9250A-01 rev 1.1,
  section 3.3) gives the AK8963's resolution, 0.15 uT/LSB at 16 bit, and its range, +-4800 uT, but no
  noise figure; 0.5 uT RMS (three LSB) is an assumption of that order.  100 Hz: the AK8963's continuous
  measurement mode 2.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..earth import LocalFrame
from ..pedestrian.config import field_enu_uT
from ..transform import euler_to_R_nb


@dataclass(frozen=True)
class MagSpec:
    """The simulated magnetometer and field (module docstring); units in the names."""

    rate_hz: float = 100.0
    noise_uT: float = 0.5
    declination_deg: float = 11.0
    inclination_deg: float = 72.0
    intensity_uT: float = 52.0
    hard_iron_uT: float = 0.0
    disturbance_uT: float = 0.0
    disturbance_spacing_m: float = 10.0
    disturbance_radius_m: float = 1.0

    def field_w_uT(self) -> np.ndarray:
        return field_enu_uT(self.declination_deg, self.inclination_deg, self.intensity_uT)


def disturbances(spec: MagSpec, path_en: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    """Blob centres ``(K, 2)`` [m] near the path (``path_en``: points along it) and their amplitudes ``(K, 3)`` [uT]."""
    if spec.disturbance_uT <= 0.0:
        return np.zeros((0, 2)), np.zeros((0, 3))
    length = float(np.linalg.norm(np.diff(path_en, axis=0), axis=1).sum())
    k = max(int(rng.poisson(length / spec.disturbance_spacing_m)), 1)
    centres = path_en[rng.integers(0, len(path_en), k)] + rng.normal(0.0, 0.5 * spec.disturbance_radius_m, (k, 2))
    d = rng.standard_normal((k, 3))
    return centres, spec.disturbance_uT * d / np.linalg.norm(d, axis=1, keepdims=True)


def magnetometer_table(spec: MagSpec, traj, frame: LocalFrame, blobs, hard_iron_b_uT, rng, duration_s: float,
                       errors: bool = True) -> pd.DataFrame:
    """``mag_<foot>.csv``: ``t_s, mx_b_uT, my_b_uT, mz_b_uT`` for one foot's trajectory."""
    t = np.arange(int(np.floor(duration_s * spec.rate_hz + 1e-9)) + 1) / spec.rate_hz
    tr = traj.truth(t)
    R_wb = frame.R_wn(tr.lat_deg, tr.lon_deg) @ euler_to_R_nb(tr.rph_deg[:, 0], tr.rph_deg[:, 1], tr.rph_deg[:, 2])
    m_w = np.tile(spec.field_w_uT(), (len(t), 1))
    centres, amp = blobs
    if len(centres):
        p = frame.geodetic_to_w(tr.lat_deg, tr.lon_deg, tr.h_m)[:, :2]
        r2 = ((p[:, None, :] - centres[None]) ** 2).sum(axis=2)
        m_w = m_w + np.exp(-0.5 * r2 / spec.disturbance_radius_m ** 2) @ amp
    m_b = np.einsum("kji,kj->ki", R_wb, m_w)
    if errors:
        m_b = m_b + np.asarray(hard_iron_b_uT) + rng.normal(0.0, spec.noise_uT, m_b.shape)
    return pd.DataFrame({"t_s": t, "mx_b_uT": m_b[:, 0], "my_b_uT": m_b[:, 1], "mz_b_uT": m_b[:, 2]})
