"""A simulated second IMU rigidly mounted on the vehicle (docs/multi-imu.md): the same grade as the
scenario's IMU, its own error draws, a known lever arm and mounting rotation.

At a point ``r`` (primary body axes ``a``) of a rigid body turning at ``omega = omega_ib^a``::

    omega_b = R_ab^T omega
    f_b     = R_ab^T ( f_a + d(omega)/dt x r + omega x (omega x r) - R_aw (g_w(p_b) - g_w(p_a)) )

(``g_w`` normal gravity in the working frame, ``p_b = p_a + R_wa r``).  A sample is the mean over
its period, as the primary's (:func:`fgnav.sim.imu.ideal_imu`): ``omega`` and the centripetal term by
the same Gauss-Legendre nodes, the angular-acceleration term exactly as ``(omega(t_k) - omega(t_k -
dt)) / dt x r`` (the mean of a derivative).  The errors are drawn by
:func:`fgnav.sim.imu_errors.realise_errors` from a seed of their own (stream ``second_imu.seed``), so
nothing is shared with the primary's errors and the primary's data do not change.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..earth import LocalFrame
from ..io.dataset import imu_frame, truth_frame
from ..recording import Truth
from ..second_imu import SecondImuConfig
from ..transform import R_nb_to_euler
from .imu import body_rates
from .imu_errors import measure, realise_errors
from .rng import stream
from .sensors import SensorOutput, SensorSim


def _frames(frame: LocalFrame, kin):
    """``p_w`` and ``R_wa`` of the primary body at the kinematics' times."""
    lat, lon = kin.lat_deg, np.degrees(kin.lon_rad)
    p_w = frame.geodetic_to_w(lat, lon, kin.h_m)
    R_wa = frame.R_wn(lat, lon) @ kin.R_nb
    return p_w, R_wa


def ideal_second_imu(traj, frame: LocalFrame, t_s, dt_s: float, lever_a_m, R_ab, n_nodes: int = 4, chunk: int = 20000):
    """Mean angular rate and specific force of the second body over ``(t_s[k] - dt_s, t_s[k]]``, its axes.

    Returns ``gyro_radps, accel_mps2`` ``(K, 3)`` (module docstring for the model).
    """
    t_s = np.asarray(t_s, float)
    r = np.asarray(lever_a_m, float)
    x, w = np.polynomial.legendre.leggauss(n_nodes)
    offs = -dt_s + 0.5 * (x + 1.0) * dt_s
    wq = 0.5 * w
    gyro = np.empty((len(t_s), 3))
    accel = np.empty((len(t_s), 3))
    for i0 in range(0, len(t_s), chunk):
        tk = t_s[i0:i0 + chunk]
        n = len(tk)
        nodes = (tk[:, None] + offs[None, :]).ravel()
        kin = traj.kinematics(nodes)
        rates = body_rates(kin)
        om = rates["omega_ib_b"]
        p_w, R_wa = _frames(frame, kin)
        dg_a = np.einsum("nji,nj->ni", R_wa, frame.gravity_w(p_w + np.einsum("nij,j->ni", R_wa, r)) - frame.gravity_w(p_w))
        f = rates["f_b"] + np.cross(om, np.cross(om, r)) - dg_a
        w_mean = np.einsum("q,kqi->ki", wq, om.reshape(n, n_nodes, 3))
        f_mean = np.einsum("q,kqi->ki", wq, f.reshape(n, n_nodes, 3))
        om1 = body_rates(traj.kinematics(tk))["omega_ib_b"]
        om0 = body_rates(traj.kinematics(tk - dt_s))["omega_ib_b"]
        f_mean += np.cross((om1 - om0) / dt_s, r)
        gyro[i0:i0 + n] = w_mean @ R_ab  # rows: R_ab^T x
        accel[i0:i0 + n] = f_mean @ R_ab
    return gyro, accel


def second_body_truth(traj, frame: LocalFrame, t_s, lever_a_m, R_ab) -> Truth:
    """The second body's true position (its origin), velocity and attitude at times ``t_s``."""
    kin = traj.kinematics(np.asarray(t_s, float))
    r = np.asarray(lever_a_m, float)
    p_w, R_wa = _frames(frame, kin)
    pb_w = p_w + np.einsum("nij,j->ni", R_wa, r)
    lat, lon, h = frame.w_to_geodetic(pb_w)
    R_nw = np.swapaxes(frame.R_wn(lat, lon), -1, -2)
    R_na = R_nw @ R_wa
    v_n = kin.v_n + np.einsum("nij,nj->ni", R_na, np.cross(body_rates(kin)["omega_eb_b"], r))
    roll, pitch, heading = R_nb_to_euler(R_na @ R_ab)
    return Truth(kin.t_s, lat, lon, h, v_n, np.column_stack([roll, pitch, heading]))


@dataclass(frozen=True)
class SecondImuSim(SensorSim):
    """A second IMU of the scenario's grade (``Scenario.imu``: rate, axes, noise) at a known mounting.

    Attributes
    ----------
    name : str
        The second body's name (``imu_<name>.csv``, ``truth_<name>.csv``, ``truth_imu_bias_<name>.csv``).
    lever_arm_b_m : 3 floats
        Its origin in the primary body frame [m].
    rotation_b_deg : 3 floats
        ``(roll, pitch, yaw)`` of its body in the primary's [deg] (:mod:`fgnav.second_imu`).
    mounting_sigma_m, mounting_sigma_deg : float
        The rigid-body sigmas written to ``dataset.yaml``.
    """

    name: str = "rear"
    lever_arm_b_m: tuple = (-1.2, 0.4, 0.3)
    rotation_b_deg: tuple = (0.0, 0.0, 90.0)
    mounting_sigma_m: float = 0.001
    mounting_sigma_deg: float = 0.01

    def config(self) -> SecondImuConfig:
        return SecondImuConfig(name=self.name, file=f"imu_{self.name}.csv", lever_arm_b_m=tuple(self.lever_arm_b_m),
                               rotation_b_deg=tuple(self.rotation_b_deg), mounting_sigma_m=self.mounting_sigma_m,
                               mounting_sigma_deg=self.mounting_sigma_deg)

    def simulate(self, sim, seed: int) -> SensorOutput:
        sc = sim.scenario
        spec = sc.imu
        cfg = self.config()
        frame = LocalFrame(sc.origin_lat_deg, sc.origin_lon_deg, sc.origin_h_m)
        t = sim.imu_t_s
        gyro_b, accel_b = ideal_second_imu(sim.trajectory, frame, t, 1.0 / spec.rate_hz, cfg.lever_a_m, cfg.R_ab)
        own_seed = int(stream(seed, "second_imu.seed").integers(2**31))
        errors = realise_errors(spec, t, own_seed) if spec.errors else None
        gyro_s, accel_s = measure(spec, gyro_b, accel_b, errors)
        idx = np.unique(np.clip(np.round(np.arange(int(np.floor(t[-1] + 1e-9)) + 1) * spec.rate_hz).astype(np.int64),
                                0, len(t) - 1))
        R_bs = spec.R_bs
        bg = np.zeros((len(idx), 3)) if errors is None else errors.gyro_bias_s[idx] @ R_bs.T
        ba = np.zeros((len(idx), 3)) if errors is None else errors.accel_bias_s[idx] @ R_bs.T
        bias = pd.DataFrame({"t_s": t[idx], "bgx_radps": bg[:, 0], "bgy_radps": bg[:, 1], "bgz_radps": bg[:, 2],
                             "bax_mps2": ba[:, 0], "bay_mps2": ba[:, 1], "baz_mps2": ba[:, 2]})
        truth = second_body_truth(sim.trajectory, frame, sim.truth.t_s, cfg.lever_a_m, cfg.R_ab)
        readme = (f"Second IMU `{cfg.file}` (`second_imu` in dataset.yaml, docs/multi-imu.md): the same grade, rate "
                  f"and axes as `imu.csv`, its own error draws, rigidly mounted at {list(cfg.lever_arm_b_m)} m in the "
                  f"primary body frame with (roll, pitch, yaw) {list(cfg.rotation_b_deg)} deg; its true trajectory "
                  f"`truth_{self.name}.csv`, its true biases `truth_imu_bias_{self.name}.csv` (its body axes)"
                  f"{'' if errors is not None else ' (ideal: no errors)'}.")
        return SensorOutput("second_imu", cfg, {cfg.file: imu_frame(t, gyro_s, accel_s),
                                                f"truth_{self.name}.csv": truth_frame(truth),
                                                f"truth_imu_bias_{self.name}.csv": bias}, readme)
