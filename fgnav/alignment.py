"""Initial attitude without a given one: levelling while static, heading from the GNSS course.

The alignment only starts the smoother: its result seeds the initial guess and the (loose) prior on
the first state; the smoother then estimates the attitude from all the data.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import gtsam
import numpy as np

from .errors import InitialisationError
from .transform import euler_to_R_nb, R_nb_to_euler, wrap_deg

log = logging.getLogger("fgnav")


@dataclass
class Alignment:
    """Result of the initial alignment at the first keyframe.

    Attributes
    ----------
    t_s : float
        Time of the aligned state [s].
    R_nb : (3, 3) float
        Attitude against local level at the start.
    rph_deg : (3,) float
        The same as roll, pitch, heading [deg].
    sigma_rph_deg : (3,) float
        Rough accuracy of each angle [deg].
    static_until_s : float or None
        End of the initial stationary period, when there was one.
    gyro_bias_guess_radps : (3,) float
        Gyro bias seen while static (zero when not static); used for the initial guess only.
    method : str
        How roll/pitch and heading were found.
    """

    t_s: float
    R_nb: np.ndarray
    rph_deg: np.ndarray
    sigma_rph_deg: np.ndarray
    static_until_s: float | None
    gyro_bias_guess_radps: np.ndarray
    method: str
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {
            "t_s": self.t_s,
            "roll_deg": float(self.rph_deg[0]),
            "pitch_deg": float(self.rph_deg[1]),
            "heading_deg": float(self.rph_deg[2]),
            "sigma_roll_pitch_heading_deg": [float(x) for x in self.sigma_rph_deg],
            "static_until_s": self.static_until_s,
            "method": self.method,
            "notes": self.notes,
        }


def level(f_b) -> tuple[float, float]:
    """Roll and pitch [deg] from the mean specific force ``f_b`` [m/s^2] of a body at rest (FLU)."""
    fx, fy, fz = np.asarray(f_b, dtype=float)
    return float(np.degrees(np.arctan2(fy, fz))), float(np.degrees(np.arctan2(fx, np.hypot(fy, fz))))


def gnss_horizontal_speed(gnss_t, z_w, vel_n) -> np.ndarray:
    """Horizontal speed at GNSS epochs [m/s]: from velocity when given, else position differences."""
    if vel_n is not None:
        return np.hypot(vel_n[:, 0], vel_n[:, 1])
    if len(gnss_t) < 2:
        return np.zeros(len(gnss_t))
    v = np.gradient(z_w[:, :2], gnss_t, axis=0)
    return np.hypot(v[:, 0], v[:, 1])


def gnss_course_deg(gnss_t, z_w, vel_n) -> np.ndarray:
    """Course over ground at GNSS epochs [deg clockwise from north]."""
    if vel_n is not None:
        v = vel_n[:, :2]
    else:
        v = np.gradient(z_w[:, :2], gnss_t, axis=0)
    return np.mod(np.degrees(np.arctan2(v[:, 0], v[:, 1])), 360.0)


def static_start(imu, noise, gnss_t, gnss_speed, window_s: float = 0.5) -> float | None:
    """End time of the stationary period at the start of the recording, or None.

    A window is stationary when its *mean* gyro rate and specific force stay within a few
    noise-sigmas of the first window's (engine vibration averages out; a moving vehicle's mean
    rates and specific force change), and no GNSS epoch inside it moves faster than 0.3 m/s.
    """
    rate = 1.0 / float(np.median(imu.dt_s))
    n = max(int(round(window_s * rate)), 5)
    sg = noise.gyro_white_radps_sqrt_hz * np.sqrt(rate / n)
    sa = noise.accel_white_mps2_sqrt_hz * np.sqrt(rate / n)
    thr_g, thr_a = 5 * sg + np.radians(0.2), 5 * sa + 0.05
    t0 = imu.t_s[0]
    nw = (len(imu.t_s) - 1) // n
    if nw < 2:
        return None
    g = imu.gyro_radps[: nw * n].reshape(nw, n, 3).mean(axis=1)
    a = imu.accel_mps2[: nw * n].reshape(nw, n, 3).mean(axis=1)
    end = None
    for w in range(nw):
        ok = np.all(np.abs(g[w] - g[0]) < thr_g) and np.all(np.abs(a[w] - a[0]) < thr_a)
        ta, tb = imu.t_s[w * n], imu.t_s[w * n + n - 1]
        m = (gnss_t >= ta) & (gnss_t <= tb)
        if m.any() and gnss_speed[m].max() > 0.3:
            ok = False
        if not ok:
            break
        end = tb
    if end is None or end - t0 < 1.0:
        return None
    return float(end)


def align(problem, chain_attitude) -> Alignment:
    """Align the first keyframe of ``problem``.

    Parameters
    ----------
    problem : fgnav.graph.problem.Problem
    chain_attitude : callable ``(R_wb0, gyro_bias, i_end) -> (i_end+1, 3, 3)``
        Propagates an attitude through the keyframes with the preintegrated gyro (Earth rate
        included), used to carry the GNSS course back to the start.
    """
    imu, gd, frame = problem.imu, problem.gnss.gd, problem.frame
    noise = problem.rec.config.imu.noise
    opt = problem.opt.init
    speed = gnss_horizontal_speed(gd.t_s, gd.z_w, gd.vel_n)
    course = gnss_course_deg(gd.t_s, gd.z_w, gd.vel_n)
    t0 = float(problem.t_kf[0])
    notes = []

    t_static = static_start(imu, noise, gd.t_s, speed)
    if t_static is not None:
        m = imu.t_s <= t_static
        roll, pitch = level(imu.accel_mps2[m].mean(axis=0))
        gyro_mean = imu.gyro_radps[m].mean(axis=0)
        sig_level = np.degrees(noise.accel_bias_initial_sigma_mps2 / 9.8)
        method = f"levelling over the {t_static - t0:.0f} s stationary start"
    else:
        roll = pitch = 0.0
        gyro_mean = np.zeros(3)
        sig_level = opt.prior_attitude_deg
        method = "no stationary start: roll and pitch start at zero (level) and are estimated in motion"
        notes.append("no initial stationary period found; roll/pitch initialised level")

    moving = np.flatnonzero(speed > opt.min_course_speed_mps)
    if len(moving) == 0:
        raise InitialisationError(
            f"heading cannot be initialised: the GNSS speed never exceeds {opt.min_course_speed_mps} m/s "
            f"(maximum {speed.max():.2f} m/s), and without motion a MEMS IMU and single-antenna GNSS "
            "cannot tell heading (a dual-antenna baseline or gyrocompassing is needed)"
        )
    use = moving[: 5]
    use = use[gd.t_s[use] - gd.t_s[use[0]] <= 10.0]
    lat0, lon0, _ = frame.w_to_geodetic(gd.z_w[0])
    R_wn0 = frame.R_wn(lat0, lon0)

    def gyro_bias_guess(R_nb):
        if t_static is None:
            return np.zeros(3)
        w_ie_n = np.array([0.0, 7.292115e-5 * np.cos(np.radians(lat0)), 7.292115e-5 * np.sin(np.radians(lat0))])
        return gyro_mean - R_nb.T @ w_ie_n

    R_nb = euler_to_R_nb(roll, pitch, 0.0)
    for _ in range(2):  # second pass: the gyro-bias guess with the right heading's Earth rate
        bg = gyro_bias_guess(R_nb)
        R_chain = chain_attitude(R_wn0 @ R_nb, bg, int(gd.kf[use[-1]]))
        heads = []
        for m in use:
            Rw = R_chain[int(gd.kf[m])]
            la, lo, _ = frame.w_to_geodetic(gd.z_w[m])
            heads.append(R_nb_to_euler(frame.R_wn(la, lo).T @ Rw)[2])
        offset = wrap_deg(course[use] - np.array(heads))
        off = float(np.degrees(np.angle(np.mean(np.exp(1j * np.radians(offset))))))
        r0, p0, h0 = R_nb_to_euler(R_nb)
        R_nb = euler_to_R_nb(r0, p0, np.mod(h0 + off, 360.0))
    rph = np.array(R_nb_to_euler(R_nb))
    sv = float(np.median(gd.sigma_v[use, 0])) if gd.sigma_v is not None else 0.5
    sig_head = np.degrees(sv / max(float(speed[use].mean()), 0.1)) + 1.0  # course noise + sideslip allowance
    method += f"; heading from the GNSS course at t = {gd.t_s[use[0]]:.1f} s carried back with the gyro"
    log.info("alignment: roll %.2f pitch %.2f heading %.2f deg (%s)", *rph, method)
    return Alignment(
        t0, R_nb, rph, np.array([sig_level, sig_level, sig_head]), t_static, gyro_bias_guess(R_nb), method, notes
    )


def nav_state(R_wb, p_w, v_w) -> gtsam.NavState:
    """GTSAM NavState from numpy attitude, position and velocity."""
    return gtsam.NavState(gtsam.Rot3(R_wb), np.asarray(p_w, float), np.asarray(v_w, float))
