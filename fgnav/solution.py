"""The result of a run: states, marginal covariances, residuals and diagnostics.

Writers, evaluation and plots read only a :class:`Solution`; it knows nothing of GTSAM.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .earth import LocalFrame
from .transform import R_nb_to_euler, euler_jacobian_body

NAV_COLUMNS = (
    "t_s", "lat_deg", "lon_deg", "h_m", "e_m", "n_m", "u_m", "ve_mps", "vn_mps", "vu_mps",
    "roll_deg", "pitch_deg", "heading_deg",
    "sigma_e_m", "sigma_n_m", "sigma_u_m", "sigma_ve_mps", "sigma_vn_mps", "sigma_vu_mps",
    "sigma_roll_deg", "sigma_pitch_deg", "sigma_heading_deg",
    "rho_en", "rho_eu", "rho_nu", "rho_ve_vn", "rho_ve_vu", "rho_vn_vu",
    "rho_roll_pitch", "rho_roll_heading", "rho_pitch_heading",
)

#: (group, component names, sigma columns, correlation columns) of trajectory.csv
COV_GROUPS = {
    "position": (("e_m", "n_m", "u_m"), ("sigma_e_m", "sigma_n_m", "sigma_u_m"), ("rho_en", "rho_eu", "rho_nu")),
    "velocity": (("ve_mps", "vn_mps", "vu_mps"), ("sigma_ve_mps", "sigma_vn_mps", "sigma_vu_mps"),
                 ("rho_ve_vn", "rho_ve_vu", "rho_vn_vu")),
    "attitude": (("roll_deg", "pitch_deg", "heading_deg"), ("sigma_roll_deg", "sigma_pitch_deg", "sigma_heading_deg"),
                 ("rho_roll_pitch", "rho_roll_heading", "rho_pitch_heading")),
}


def _sigma_rho(P):
    """Sigmas (K,3) and correlations (K,3) [01, 02, 12] of covariances (K,3,3)."""
    s = np.sqrt(np.maximum(np.einsum("kii->ki", P), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.stack([P[:, 0, 1] / (s[:, 0] * s[:, 1]), P[:, 0, 2] / (s[:, 0] * s[:, 2]), P[:, 1, 2] / (s[:, 1] * s[:, 2])], axis=1)
    return s, rho


def covariance_from_table(tab, group: str) -> np.ndarray:
    """Rebuild the (K,3,3) covariance of a state group from ``trajectory.csv`` sigma and rho columns."""
    _, sig_cols, rho_cols = COV_GROUPS[group]
    s = tab[list(sig_cols)].to_numpy(float)
    r = tab[list(rho_cols)].to_numpy(float)
    P = np.einsum("ki,kj->kij", s, s)
    P[:, 0, 1] *= r[:, 0]
    P[:, 1, 0] *= r[:, 0]
    P[:, 0, 2] *= r[:, 1]
    P[:, 2, 0] *= r[:, 1]
    P[:, 1, 2] *= r[:, 2]
    P[:, 2, 1] *= r[:, 2]
    return P


@dataclass
class Solution:
    """Smoothed (or filtered) navigation solution at keyframes.

    Attributes
    ----------
    frame : LocalFrame
        Working frame ``w`` (Earth-fixed, ENU axes at the origin).
    t_s : (K,) float
        Keyframe times [s].
    R_wb, p_w, v_w : (K,3,3), (K,3), (K,3)
        Attitude, position of the IMU and velocity in ``w``.
    P_pose : (K,6,6) float or None
        Marginal covariance of the pose in GTSAM's ``Pose3`` tangent space: ``[rotation, translation]``,
        both in body axes (``R Exp(d_theta)``, ``p + R d_p``).
    P_vel : (K,3,3) float or None
        Marginal covariance of ``v_w``.
    t_bias, bias, P_bias : (J,), (J,6), (J,6,6)
        IMU bias nodes ``[accel m/s^2, gyro rad/s]`` (body) with covariances.
    """

    frame: LocalFrame
    t_s: np.ndarray
    R_wb: np.ndarray
    p_w: np.ndarray
    v_w: np.ndarray
    P_pose: np.ndarray | None
    P_vel: np.ndarray | None
    t_bias: np.ndarray
    bias: np.ndarray
    P_bias: np.ndarray | None
    #: further output tables by file stem, from the sensor blocks (``gnss_residuals``, ``gnss_bias``, ...)
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    method: str = "batch"
    alignment: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    diagnostics: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.t_s)

    # ---------------------------------------------------------------- derived quantities
    def geodetic(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(lat_deg, lon_deg, h_m)`` of the IMU at each keyframe."""
        return self.frame.w_to_geodetic(self.p_w)

    def R_nw(self) -> np.ndarray:
        """Rotation from ``w`` to local-level ENU at each keyframe's position, (K,3,3)."""
        lat, lon, _ = self.geodetic()
        return np.swapaxes(self.frame.R_wn(lat, lon), -1, -2)

    def R_nb(self) -> np.ndarray:
        """Attitude against local level at the current position, (K,3,3)."""
        return self.R_nw() @ self.R_wb

    def v_n(self) -> np.ndarray:
        """Velocity in local-level ENU at the current position [m/s], (K,3)."""
        return np.einsum("kij,kj->ki", self.R_nw(), self.v_w)

    def cov_pos_n(self) -> np.ndarray | None:
        """Position covariance in local ENU [m^2], (K,3,3)."""
        if self.P_pose is None:
            return None
        A = self.R_nw() @ self.R_wb
        return A @ self.P_pose[:, 3:, 3:] @ np.swapaxes(A, -1, -2)

    def cov_pos_w(self) -> np.ndarray | None:
        """Position covariance in the working frame [m^2], (K,3,3)."""
        if self.P_pose is None:
            return None
        return self.R_wb @ self.P_pose[:, 3:, 3:] @ np.swapaxes(self.R_wb, -1, -2)

    def cov_vel_n(self) -> np.ndarray | None:
        """Velocity covariance in local ENU [m^2/s^2], (K,3,3)."""
        if self.P_vel is None:
            return None
        A = self.R_nw()
        return A @ self.P_vel @ np.swapaxes(A, -1, -2)

    def cov_att_body(self) -> np.ndarray | None:
        """Attitude covariance in the body tangent space [rad^2], (K,3,3)."""
        return None if self.P_pose is None else self.P_pose[:, :3, :3]

    def navigation_table(self) -> pd.DataFrame:
        """One row per keyframe with the columns of ``trajectory.csv`` (see :data:`NAV_COLUMNS`)."""
        lat, lon, h = self.geodetic()
        R_nb = self.R_nb()
        roll, pitch, heading = R_nb_to_euler(R_nb)
        v = self.v_n()
        data = {
            "t_s": self.t_s, "lat_deg": lat, "lon_deg": lon, "h_m": h,
            "e_m": self.p_w[:, 0], "n_m": self.p_w[:, 1], "u_m": self.p_w[:, 2],
            "ve_mps": v[:, 0], "vn_mps": v[:, 1], "vu_mps": v[:, 2],
            "roll_deg": roll, "pitch_deg": pitch, "heading_deg": heading,
        }
        K = len(self.t_s)
        nan3 = np.full((K, 3), np.nan)
        Pp, Pv = self.cov_pos_n(), self.cov_vel_n()
        Pe = None
        if self.P_pose is not None:
            J = euler_jacobian_body(R_nb)
            Pe = J @ self.P_pose[:, :3, :3] @ np.swapaxes(J, -1, -2) * np.degrees(1.0) ** 2
        for group, P in (("position", Pp), ("velocity", Pv), ("attitude", Pe)):
            s, rho = _sigma_rho(P) if P is not None else (nan3, nan3)
            _, sig_cols, rho_cols = COV_GROUPS[group]
            for i in range(3):
                data[sig_cols[i]] = s[:, i]
                data[rho_cols[i]] = rho[:, i]
        return pd.DataFrame(data, columns=list(NAV_COLUMNS))

    def bias_table(self) -> pd.DataFrame:
        """IMU bias nodes with 1-sigma: accelerometer [m/s^2] and gyro [deg/h] in body axes."""
        deg_h = np.degrees(1.0) * 3600.0
        data = {"t_s": self.t_bias}
        sig = np.sqrt(np.einsum("jii->ji", self.P_bias)) if self.P_bias is not None else np.full_like(self.bias, np.nan)
        for i, ax in enumerate("xyz"):
            data[f"ba{ax}_mps2"] = self.bias[:, i]
        for i, ax in enumerate("xyz"):
            data[f"bg{ax}_deg_per_h"] = self.bias[:, 3 + i] * deg_h
        for i, ax in enumerate("xyz"):
            data[f"sigma_ba{ax}_mps2"] = sig[:, i]
        for i, ax in enumerate("xyz"):
            data[f"sigma_bg{ax}_deg_per_h"] = sig[:, 3 + i] * deg_h
        return pd.DataFrame(data)


def solution_from_values(frame: LocalFrame, t_s: np.ndarray, values, X, V, B, n_bias: int, t_bias: np.ndarray,
                         marginals=None, method: str = "batch") -> Solution:
    """A backbone's estimates read out of GTSAM ``values``: ``X(i)`` poses and ``V(i)`` velocities at the
    keyframes ``t_s``, ``B(j)`` the ``n_bias`` bias nodes at ``t_bias`` (``X``, ``V``, ``B``: key
    functions), with their marginal covariances when ``marginals`` (anything with ``covariance(key)``)."""
    K = len(t_s)
    poses = [values.atPose3(X(i)) for i in range(K)]
    R = np.array([q.rotation().matrix() for q in poses])
    p = np.array([q.translation() for q in poses])
    v = np.array([values.atVector(V(i)) for i in range(K)])
    bias = np.array([values.atConstantBias(B(j)).vector() for j in range(n_bias)]).reshape(n_bias, 6)
    P_pose = P_vel = P_bias = None
    if marginals is not None:
        P_pose = np.array([marginals.covariance(X(i)) for i in range(K)])
        P_vel = np.array([marginals.covariance(V(i)) for i in range(K)])
        P_bias = np.array([marginals.covariance(B(j)) for j in range(n_bias)])
    return Solution(frame, t_s, R, p, v, P_pose, P_vel, t_bias, bias, P_bias, method=method)
