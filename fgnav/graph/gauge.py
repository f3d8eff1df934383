"""The gauge of a recording that nothing anchors absolutely: visual-inertial odometry without GNSS.

An IMU and a camera observe motion *relative* to the start: position and the heading about gravity
are unobservable (four directions of the gauge); roll and pitch come from gravity, the scale from the
accelerometers.  As the VIO literature does (Zhang, Gallego, Rebecq and Scaramuzza 2018, "On the
comparison of gauge freedom handling in optimization-based visual-inertial state estimation": a prior on
the first pose's position and yaw; VINS-Mono fixes the same four), the gauge is fixed at the start:

- the first body position is the working frame's origin and its heading is ``heading_deg`` (0 unless the
  user knows better), both held by a tight prior on ``X(0)`` (``POSITION_SIGMA_M``, ``YAW_SIGMA_DEG``);
- roll and pitch get only a loose prior (``init.prior_attitude_deg``): gravity in the IMU factors decides
  them; the initial guess levels the accelerometers over the static start;
- the velocity starts at zero on a static start (the zero-velocity sigma), else with a loose prior.

The rotation sigmas of ``PriorFactorPose3`` are about the *body* axes, so the tight one is about body z:
the yaw about gravity only while the start is nearly level (a 5 deg tilt leaks ``sin(5 deg)`` = 9 % of
the yaw sigma into roll/pitch, which are loose anyway).  Marginal covariances are then relative to the
start: position sigma grows from zero, as the error of an odometry does; compare them with the truth in
the same gauge (``fgnav evaluate --align start``).

The heading is arbitrary, so the Earth rate enters the preintegration along an assumed north: up to
``15 deg/h x cos(lat)`` misdirected, which the gyro bias states absorb (MEMS biases are 10-1000 times
larger).  Measured on ``mav-indoor`` (docs/camera-lidar.md).
"""
from __future__ import annotations

import gtsam
import numpy as np

from ..alignment import Alignment, level, static_start
from ..earth import earth_rate_n
from ..errors import ConfigError
from ..transform import euler_to_R_nb

#: prior sigma of the first position [m] and of its heading [deg]: the gauge, not a measurement
POSITION_SIGMA_M = 1e-3
YAW_SIGMA_DEG = 1e-3


def needs_gauge(problem) -> bool:
    """True when the problem has no GNSS but a sensor that measures relative motion only (VIO: ``relative_only``
    in :data:`fgnav.registry.SENSORS`)."""
    from .. import registry

    relative = {s.name for s in registry.SENSORS if s.relative_only}
    names = {b.name for b in problem.blocks}
    return problem.block("gnss") is None and bool(names & relative)


def refuse_online(rec, options) -> None:
    """The online mode's start-up aligns on GNSS: odometry without it is offline only (a ConfigError, exit 2,
    instead of a failure deep in the start-up)."""
    from .. import registry

    relative = [s.name for s in registry.SENSORS if s.relative_only and s.name in rec.streams and s.name not in options.without]
    if relative and (rec.gnss is None or "gnss" in options.without):
        raise ConfigError(f"--mode online: {' and '.join(relative)} with the IMU and no GNSS (odometry with the gauge at "
                          "the start) runs offline only; leave out --mode online (docs/camera-lidar.md#limits-of-vio-without-gnss)")


class StartGauge:
    """The start-of-trajectory gauge of a :class:`~fgnav.graph.problem.Problem` (see the module docstring).

    Parameters
    ----------
    problem : Problem
        Its IMU, noise figures and options are read.
    heading_deg : float
        Heading given to the first pose [deg] (the gauge's choice).
    """

    def __init__(self, problem, heading_deg: float = 0.0):
        self.p = problem
        self.heading_deg = float(heading_deg)

    def position_guess(self, t_s) -> np.ndarray:
        """Positions [m] for gravity before any estimate: the start (a room or a few km: gravity varies
        by 3e-6 m/s^2 per metre of height, below a MEMS accelerometer's noise)."""
        return np.zeros((len(np.atleast_1d(t_s)), 3))

    def alignment(self) -> Alignment:
        """Levelling on the static start (IMU alone: no speed sensor speaks); heading the gauge's."""
        p = self.p
        imu, noise = p.imu, p.rec.config.imu.noise
        t_static = static_start(imu, noise, np.empty(0), np.empty(0), window_s=p.opt.zupt.window_s)
        t0 = float(p.t_kf[0])
        notes = []
        if t_static is None:
            sel = imu.t_s <= t0 + 0.5
            notes.append("no static start: roll and pitch levelled on the first 0.5 s as if at rest, velocity "
                         "unknown (loose prior); a VIO start should stand still for a few seconds")
        else:
            sel = imu.t_s <= t_static
        f_b, w_b = imu.accel_mps2[sel].mean(axis=0), imu.gyro_radps[sel].mean(axis=0)
        roll, pitch = level(f_b)
        R_nb = euler_to_R_nb(roll, pitch, self.heading_deg)
        # mean gyro at rest minus the Earth rate along the assumed north (see the module docstring)
        lat_deg = p.rec.config.origin.lat_deg if p.rec.config.origin is not None else 0.0
        bg = w_b - R_nb.T @ earth_rate_n(lat_deg) if t_static is not None else np.zeros(3)
        tilt_sig = p.opt.init.prior_attitude_deg
        return Alignment(t0, R_nb, np.array([roll, pitch, self.heading_deg]),
                         np.array([tilt_sig, tilt_sig, YAW_SIGMA_DEG]), t_static, bg,
                         "levelled on the static start (IMU); position and heading fixed at the start (gauge)",
                         notes=notes, heading_method="gauge", heading_observable=False,
                         details={"gauge": "start", "heading_deg": self.heading_deg})

    def first_state(self, al: Alignment):
        """``(R_wb, p_w, v_w, bias)`` at the first keyframe: the working frame's origin, at rest."""
        R_wb = self.p.frame.R_wn(*self.p.frame.w_to_geodetic(np.zeros(3))[:2]) @ al.R_nb
        bias = gtsam.imuBias.ConstantBias(np.zeros(3), al.gyro_bias_guess_radps)
        return R_wb, np.zeros(3), np.zeros(3), bias

    def pose_prior_sigmas(self) -> np.ndarray:
        """Sigmas of the prior on ``X(0)`` (GTSAM's Pose3 tangent: rotation about body x, y, z, then position)."""
        tilt = np.radians(self.p.opt.init.prior_attitude_deg)
        return np.array([tilt, tilt, np.radians(YAW_SIGMA_DEG)] + [POSITION_SIGMA_M] * 3)
