"""Initial attitude, automatically: levelling, gyrocompassing, dual-antenna baseline, GNSS course.

The alignment only starts the smoother: its result seeds the initial guess and the (loose) prior on
the first state; the smoother then estimates the attitude from all the data (with zero-velocity
constraints on stops, :mod:`fgnav.graph.zupt_block`).

Roll and pitch
--------------
From the accelerometers while the vehicle stands (*levelling*), or, for gyros that see the Earth
rate, from the same fit that gives the heading (below).  Without a stationary start they start level
and are estimated in motion.

Heading, in order of preference (``attitude.alignment.heading: auto``; each method's predicted
accuracy decides)
--------------------------------------------------------------------------------------------------
- **Dual-antenna baseline**: the measured azimuth of the baseline, at standstill or in motion, over
  the first epochs (carried back to the start with the gyro), robustly averaged.
- **Gyrocompassing** (static, gyros good enough to see the Earth rate): the *inertial-frame* method.
  The gyros track every rotation of the body (sway, vibration, people moving) exactly, so the
  specific force is integrated in the body frame frozen at the start in inertial space,
  ``V_b0(t) = sum C_{b0 b(t)} dv``.  Standing on the rotating Earth, that integral is
  ``V_b0(t) = c1 t + c2 (1 - cos(W t)) / W`` (plus a term of relative size ``(W t)^2 / 6``, which
  lies in the north-up plane and is dropped), with ``c1 = g up_b0`` and
  ``c2 = g cos(lat) east_b0``: gravity's direction turns eastwards with the Earth.  A least-squares
  fit of ``c1, c2`` over the whole static period gives up and east in the start body frame, hence
  the full attitude, and ``|c2| / |c1| = cos(lat)`` a latitude estimate (the check against the GNSS
  latitude).  Integration is a low-pass filter (engine vibration averages out) and the disturbance
  motion enters only as the bounded change of velocity, never as a rate.  Accuracy is bounded by
  the east gyro error: ``sigma_heading = sqrt(sigma_bias^2 + ARW^2 / T) / (W cos(lat))``.
  The *plain averaging* method (the mean specific force and the mean gyro rate, then the analytic
  triad) is computed alongside for comparison: on a swaying base the mean rate holds the sway's net
  rotation divided by ``T``, which can be many times the Earth rate.
- **GNSS course**: the course over ground at the first moving epochs, carried back with the gyro.
- **None**: a static MEMS IMU without a baseline.  Heading is *unobservable until motion*: the
  alignment says so, starts the heading at 0 deg with the loose prior, and the diagnostics report the
  smoothed heading's marginal against that prior.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import gtsam
import numpy as np

from .earth import OMEGA_IE_RADPS, earth_rate_n
from .errors import InitialisationError
from .transform import R_nb_to_euler, euler_to_R_nb, wrap_deg

log = logging.getLogger("fgnav")

#: correlation time assumed for a dual-antenna receiver's baseline errors (multipath) [s]
BASELINE_CORR_S = 30.0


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
        Predicted accuracy of each angle [deg] (the prior's sigma when the heading is unobservable).
    static_until_s : float or None
        End of the initial stationary period, when there was one.
    gyro_bias_guess_radps : (3,) float
        Gyro bias seen while static (zero when not static or for gyros that see the Earth rate);
        used for the initial guess only.
    method : str
        How roll/pitch and heading were found (one sentence).
    heading_method : str
        ``"baseline"``, ``"gyrocompass"``, ``"course"`` or ``"none"``.
    heading_observable : bool
        False when no method could find the heading (static MEMS without a baseline).
    details : dict
        Method-specific figures (latitude estimate, the plain-averaging comparison, epochs used).
    """

    t_s: float
    R_nb: np.ndarray
    rph_deg: np.ndarray
    sigma_rph_deg: np.ndarray
    static_until_s: float | None
    gyro_bias_guess_radps: np.ndarray
    method: str
    notes: list[str] = field(default_factory=list)
    heading_method: str = "course"
    heading_observable: bool = True
    details: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {
            "t_s": self.t_s,
            "roll_deg": float(self.rph_deg[0]),
            "pitch_deg": float(self.rph_deg[1]),
            "heading_deg": float(self.rph_deg[2]),
            "sigma_roll_pitch_heading_deg": [float(x) for x in self.sigma_rph_deg],
            "static_until_s": self.static_until_s,
            "method": self.method,
            "heading_method": self.heading_method,
            "heading_observable": self.heading_observable,
            "details": self.details,
            "notes": self.notes,
        }


# ---------------------------------------------------------------------------------- building blocks

def level(f_b) -> tuple[float, float]:
    """Roll and pitch [deg] from the mean specific force ``f_b`` [m/s^2] of a body at rest (FLU)."""
    fx, fy, fz = np.asarray(f_b, dtype=float)
    return float(np.degrees(np.arctan2(fy, fz))), float(np.degrees(np.arctan2(fx, np.hypot(fy, fz))))


def triad_R_nb(up_b, east_hint_b) -> np.ndarray:
    """``R_nb`` from the up direction and a vector with an eastward component, both in body axes."""
    u = np.asarray(up_b, float) / np.linalg.norm(up_b)
    e = np.asarray(east_hint_b, float)
    e = e - (e @ u) * u
    e /= np.linalg.norm(e)
    n = np.cross(u, e)
    return np.vstack([e, n, u])  # rows: the ENU axes in body coordinates


def gyrocompass_plain(f_mean_b, w_mean_b) -> tuple[np.ndarray, float]:
    """Plain averaging: analytic gyrocompassing from the mean specific force and mean gyro rate.

    Returns ``(R_nb, latitude_deg)``: up along ``f``, east along ``w x up``; latitude
    ``atan2(w . up, |w_horizontal|)``.
    """
    f, w = np.asarray(f_mean_b, float), np.asarray(w_mean_b, float)
    u = f / np.linalg.norm(f)
    R = triad_R_nb(u, np.cross(w, u))
    wu = float(w @ u)
    lat = float(np.degrees(np.arctan2(wu, np.linalg.norm(w - wu * u))))
    return R, lat


def gravity_integral_n0(t_rel_s, lat_deg: float, g_mps2: float) -> np.ndarray:
    """Specific force of a body at rest on the Earth integrated in the start navigation frame frozen in inertial space.

    ``V_n0(t) = g [t u + (1 - cos(W t)) / W (a x u) + (t - sin(W t) / W) a x (a x u)]`` with ``u`` up
    and ``a = [0, cos(lat), sin(lat)]`` the Earth's axis (ENU), shape ``(K, 3)`` [m/s].
    """
    t = np.asarray(t_rel_s, float)[:, None]
    W = OMEGA_IE_RADPS
    lat = np.radians(lat_deg)
    u = np.array([0.0, 0.0, 1.0])
    a = np.array([0.0, np.cos(lat), np.sin(lat)])
    axu = np.cross(a, u)
    return g_mps2 * (t * u + (1.0 - np.cos(W * t)) / W * axu + (t - np.sin(W * t) / W) * np.cross(a, axu))


def wahba(v_n, v_b) -> np.ndarray:
    """Rotation ``R`` (body to navigation) minimising ``sum |v_n - R v_b|^2`` (SVD solution)."""
    B = np.asarray(v_n, float).T @ np.asarray(v_b, float)
    U, _, Vt = np.linalg.svd(B)
    d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def inertial_frame_fit(t_rel_s, V_b0, lat_deg: float, g_mps2: float) -> tuple[np.ndarray, float]:
    """Attitude at the start from the integrated specific force (see the module docstring).

    Parameters
    ----------
    t_rel_s : (K,) float
        Times since the start of the static period [s].
    V_b0 : (K, 3) float
        Specific force integrated in the start body frame (frozen in inertial space) [m/s].
    lat_deg, g_mps2 : float
        Latitude (from GNSS) and gravity of the site.

    Returns
    -------
    R_nb0 : (3, 3)
        Attitude at the start: the rotation that maps ``V_b0(t)`` onto the model
        :func:`gravity_integral_n0` up to a constant offset (the unknown velocity at the start):
        Wahba's problem on the centred vectors of all times.
    cos_lat : float
        Latitude check, independent of the GNSS latitude (only its hemisphere is used): ``|c2 perp. c1| / |c1|``
        of the fit ``V_b0(t) = c1 t + c2 (1 - cos(W t)) / W + c0``, refined by the latitude whose full
        model fits ``V_b0`` best.
    """
    t = np.asarray(t_rel_s, float)
    V = np.asarray(V_b0, float)
    Vn = gravity_integral_n0(t, lat_deg, g_mps2)
    # centred (Kabsch): the unknown velocity at the start (sway, people moving) is a constant offset
    R = wahba(Vn - Vn.mean(axis=0), V - V.mean(axis=0))
    W = OMEGA_IE_RADPS
    A = np.column_stack([t, (1.0 - np.cos(W * t)) / W, np.ones_like(t)])
    c, *_ = np.linalg.lstsq(A, V, rcond=None)
    u = c[0] / np.linalg.norm(c[0])
    c2p = c[1] - (c[1] @ u) * u
    cos0 = float(np.clip(np.linalg.norm(c2p) / np.linalg.norm(c[0]), 0.0, 1.0))
    # refine |lat| with the full model (the third term): the latitude whose model fits best, centred
    from scipy.optimize import minimize_scalar

    Vc = V - V.mean(axis=0)
    sgn = 1.0 if lat_deg >= 0 else -1.0

    def cost(lat_abs):
        m = gravity_integral_n0(t, sgn * lat_abs, g_mps2)
        m -= m.mean(axis=0)
        Rl = wahba(m, Vc)
        return float(np.sum((m - Vc @ Rl.T) ** 2))

    l0 = float(np.degrees(np.arccos(cos0)))
    res = minimize_scalar(cost, bounds=(max(l0 - 3.0, 0.0), min(l0 + 3.0, 90.0)), method="bounded",
                          options={"xatol": 1e-6})
    return R, float(np.cos(np.radians(res.x)))


def integrate_in_start_frame(pims) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chain preintegrated intervals: ``(C_b0_bk (K,3,3), V_b0 (K,3), t_rel (K,))`` at the keyframes.

    Uses each interval's body rotation and velocity increment (``deltaRij``, ``deltaVij``: gyro and
    accelerometer only, no gravity, no Earth rate) -- the same integration the smoother uses.
    """
    n = len(pims) + 1
    C = np.empty((n, 3, 3))
    V = np.zeros((n, 3))
    t = np.zeros(n)
    C[0] = np.eye(3)
    for k, pim in enumerate(pims):
        V[k + 1] = V[k] + C[k] @ pim.deltaVij()
        C[k + 1] = C[k] @ pim.deltaRij().matrix()
        t[k + 1] = t[k] + pim.deltaTij()
    return C, V, t


def gyrocompass_sigma_deg(noise, duration_s: float, lat_deg: float) -> float:
    """Predicted heading sigma of static gyrocompassing [deg].

    ``sqrt(sigma_b^2 + ARW^2 / T) / (W cos(lat))`` from the east gyro error (turn-on and stationary
    Gauss-Markov bias, white noise averaged over ``T``), plus the tilt error from the accelerometer
    bias resolved through the vertical Earth rate, ``(sigma_ba / g) tan(lat)``.
    """
    s0, sp, tau = noise.bias_process("gyro")
    sb = np.hypot(s0, sp if np.isfinite(tau) else sp * np.sqrt(max(duration_s, 1.0)))
    arw = noise.gyro_white_radps_sqrt_hz / np.sqrt(max(duration_s, 1.0))
    c = np.cos(np.radians(lat_deg))
    if c < 0.05:
        return 180.0
    a0, ap, _ = noise.bias_process("accel")
    tilt = np.hypot(a0, ap) / 9.8 * abs(np.tan(np.radians(lat_deg)))
    return float(np.degrees(np.hypot(np.hypot(sb, arw) / (OMEGA_IE_RADPS * c), tilt)))


def gnss_horizontal_speed(gnss_t, z_w, vel_n) -> np.ndarray:
    """Horizontal speed at GNSS epochs [m/s]: from velocity when given, else position differences."""
    if vel_n is not None:
        return np.hypot(vel_n[:, 0], vel_n[:, 1])
    if len(gnss_t) < 2:
        return np.zeros(len(gnss_t))
    v = np.gradient(z_w[:, :2], gnss_t, axis=0)
    return np.hypot(v[:, 0], v[:, 1])


def gnss_course_deg(gnss_t, z_w, vel_n) -> np.ndarray:
    """Course over ground at GNSS epochs [deg clockwise from north] (NaN for a single fix without velocity)."""
    if vel_n is not None:
        v = vel_n[:, :2]
    elif len(gnss_t) < 2:
        return np.full(len(gnss_t), np.nan)
    else:
        v = np.gradient(z_w[:, :2], gnss_t, axis=0)
    return np.mod(np.degrees(np.arctan2(v[:, 0], v[:, 1])), 360.0)


def static_start(imu, noise, gnss_t, gnss_speed, window_s: float = 0.5, reference: str = "first") -> float | None:
    """End time of the stationary period at the start of the recording, or None.

    A window is stationary when its *mean* gyro rate and specific force stay within a few
    noise-sigmas of the first window's (engine vibration averages out; a moving vehicle's mean
    rates and specific force change), and no GNSS epoch inside it moves faster than 0.3 m/s.
    Longer windows (a few seconds) also average out a swaying base (wind); with ``reference="previous"``
    each window is compared with the one before, so a slow change of the mean tilt (people boarding,
    shifting their weight) is allowed while a vehicle pulling away is not.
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
        r = 0 if reference == "first" else max(w - 1, 0)
        ok = np.all(np.abs(g[w] - g[r]) < thr_g) and np.all(np.abs(a[w] - a[r]) < thr_a)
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


def nav_state(R_wb, p_w, v_w) -> gtsam.NavState:
    """GTSAM NavState from numpy attitude, position and velocity."""
    return gtsam.NavState(gtsam.Rot3(R_wb), np.asarray(p_w, float), np.asarray(v_w, float))


def _circular_mean_deg(x_deg, w=None) -> float:
    z = np.exp(1j * np.radians(np.asarray(x_deg, float)))
    return float(np.degrees(np.angle(np.average(z, weights=w))))


# ---------------------------------------------------------------------------------- the alignment

class _Aligner:
    """One alignment of a :class:`~fgnav.graph.problem.Problem` (see :func:`align`)."""

    def __init__(self, problem, chain_attitude):
        self.p = problem
        self.chain = chain_attitude
        self.imu, self.gd, self.frame = problem.imu, problem.gnss.gd, problem.frame
        self.noise = problem.rec.config.imu.noise
        self.opt = problem.opt.init
        self.aopt = problem.opt.attitude.alignment
        self.t0 = float(problem.t_kf[0])
        gd = self.gd
        self.speed = gnss_horizontal_speed(gd.t_s, gd.z_w, gd.vel_n)
        self.course = gnss_course_deg(gd.t_s, gd.z_w, gd.vel_n)
        self.lat0, self.lon0, _ = self.frame.w_to_geodetic(gd.z_w[0])
        self.R_wn0 = self.frame.R_wn(self.lat0, self.lon0)
        self.notes: list[str] = []
        self.details: dict = {}

    # -- static period --------------------------------------------------------------------------
    def static_period(self) -> tuple[float | None, bool]:
        """End of the stationary start and whether only the long-window (disturbed-base) test found it."""
        imu, gd = self.imu, self.gd
        short = static_start(imu, self.noise, gd.t_s, self.speed)
        W = self.aopt.static_window_s
        long_ = static_start(imu, self.noise, gd.t_s, self.speed, window_s=W, reference="previous")
        if long_ is not None:
            long_ -= W  # the last long window may hold the first second of motion
        if long_ is not None and long_ - self.t0 >= 2 * W and (short is None or long_ > short + W):
            return float(long_), True
        return short, False

    # -- heading sources ------------------------------------------------------------------------
    def _chain_heading(self, R_nb_start, epochs_kf, measure):
        """Rotate the start heading so that ``measure(R_nb at epoch k, k)`` (an offset in deg) vanishes on average.

        ``measure`` returns (offsets_deg, weights) for the chained attitudes at ``epochs_kf``.
        """
        R_nb = R_nb_start
        off = 0.0
        for _ in range(2):  # second pass: the gyro-bias guess with the right heading's Earth rate
            bg = self.gyro_bias_guess(R_nb)
            R_chain = self.chain(self.R_wn0 @ R_nb, bg, int(np.max(epochs_kf)))
            R_nb_ep = []
            for i in epochs_kf:
                la, lo, _ = self.frame.w_to_geodetic(self.p_kf_guess[int(i)])
                R_nb_ep.append(self.frame.R_wn(la, lo).T @ R_chain[int(i)])
            offs, w = measure(np.array(R_nb_ep))
            off = _circular_mean_deg(offs, w)
            r0, p0, h0 = R_nb_to_euler(R_nb)
            R_nb = euler_to_R_nb(r0, p0, np.mod(h0 + off, 360.0))
        return R_nb

    def gyro_bias_guess(self, R_nb):
        if self.t_static is None or self.gyrocompass_grade:
            return np.zeros(3)
        return self.gyro_mean - R_nb.T @ earth_rate_n(self.lat0)

    def heading_from_course(self, R_nb_level):
        if self.gd.vel_n is None:  # positions only: the chords between fixes, at any spacing
            return self.heading_from_chords(R_nb_level)
        gd, opt = self.gd, self.opt
        moving = np.flatnonzero(self.speed > opt.min_course_speed_mps)
        if len(moving) == 0:
            return None
        use = moving[:5]
        use = use[gd.t_s[use] - gd.t_s[use[0]] <= 10.0]

        def measure(R_nb_ep):
            heads = np.array([R_nb_to_euler(R)[2] for R in R_nb_ep])
            return wrap_deg(self.course[use] - heads), None

        R_nb = self._chain_heading(R_nb_level, gd.kf[use], measure)
        sv = float(np.median(gd.sigma_v[use, 0])) if gd.sigma_v is not None else 0.5
        sig = np.degrees(sv / max(float(self.speed[use].mean()), 0.1)) + 1.0  # course noise + sideslip allowance
        return R_nb, sig, f"heading from the GNSS course at t = {gd.t_s[use[0]]:.1f} s carried back with the gyro"

    def heading_from_chords(self, R_nb_level):
        """Heading from the chords between consecutive position fixes (no GNSS velocity), any spacing.

        A chord's direction is the mean of the direction of travel over it, weighted by speed; the gyro
        gives the heading's course over the chord, so the chord is compared with the mean chained heading
        over its keyframes (exact for a constant speed, whatever the turn).  Its sigma is the geometry's:
        position noise across the chord, ``sqrt(2) sigma_p / L``, and the speed profile the fixes do not
        show, at most the heading's range over the chord (counted as uniform, ``range / sqrt(12)``); plus
        1 deg for sideslip.  The chords' offsets are averaged with inverse-variance weights.
        """
        gd, opt = self.gd, self.opt
        if len(gd.t_s) < 2:
            return None
        d_n = np.einsum("nji,nj->ni", gd.C_wn[:-1], np.diff(gd.z_w, axis=0))[:, :2]
        length = np.hypot(d_n[:, 0], d_n[:, 1])
        h = np.diff(gd.t_s)
        moving = np.flatnonzero(length / h > opt.min_course_speed_mps)
        if len(moving) == 0:
            return None
        span = max(10.0, 2.0 * float(h[moving[0]]))  # the first chords of the motion (1 Hz: 10 s; sparse: 3)
        use = moving[:5]
        use = use[gd.t_s[use] - gd.t_s[use[0]] <= span]
        course = np.degrees(np.arctan2(d_n[use, 0], d_n[use, 1]))
        sig_noise = np.degrees(np.sqrt(2.0) * np.max(gd.sigma_p[use, :2], axis=1) / length[use])
        segs = [np.arange(int(gd.kf[m]), int(gd.kf[m + 1]) + 1) for m in use]
        kf_all = np.concatenate(segs)
        sig = np.empty(len(use))

        def measure(R_nb_ep):
            heads = np.array([R_nb_to_euler(R)[2] for R in R_nb_ep])
            offs, k = np.empty(len(use)), 0
            for c, seg in enumerate(segs):
                hd = heads[k:k + len(seg)]
                k += len(seg)
                tk = self.p.t_kf[seg]
                w = np.gradient(tk) if len(seg) > 1 else None  # each keyframe's share of the chord's time
                mean = _circular_mean_deg(hd, w)
                spread = wrap_deg(hd - mean)
                sig[c] = np.hypot(sig_noise[c], (spread.max() - spread.min()) / np.sqrt(12.0))
                offs[c] = wrap_deg(course[c] - mean)
            return offs, 1.0 / np.maximum(sig, 1e-3) ** 2

        R_nb = self._chain_heading(R_nb_level, kf_all, measure)
        sig_h = float(1.0 / np.sqrt(np.sum(1.0 / np.maximum(sig, 1e-3) ** 2))) + 1.0
        self.details["course_chords"] = {"chords": int(len(use)), "spacing_s": [float(x) for x in h[use]],
                                         "sigma_deg": [float(x) for x in sig]}
        return R_nb, sig_h, (f"heading from {len(use)} chord(s) between GNSS fixes from t = {gd.t_s[use[0]]:.1f} s "
                             f"carried back with the gyro")

    def heading_from_baseline(self, R_nb_level):
        bl = self.p.block("baseline")
        if bl is None:
            return None
        t = bl.t_s
        t_first = t[0]
        span_end = max(t_first + 10.0, self.t_static if self.t_static is not None else -np.inf)
        use = np.flatnonzero(t <= min(span_end, t_first + 60.0))
        if len(use) == 0:
            return None
        kf = np.clip(np.searchsorted(self.p.t_kf, t[use]), 0, self.p.K - 1)
        b = bl.model.unit_b
        sig_az = np.sqrt(bl.P_t[use, 0, 0]) / np.maximum(np.cos(bl.el[use]), 1e-6)
        az_meas = np.degrees(bl.az[use])
        keep = np.ones(len(use), bool)

        def measure(R_nb_ep):
            az_pred = np.degrees(np.arctan2(R_nb_ep @ b @ np.array([1.0, 0, 0]), R_nb_ep @ b @ np.array([0, 1.0, 0])))
            off = wrap_deg(az_meas - az_pred)
            med = _circular_mean_deg(off)  # robust start: reject epochs far from the bulk (outliers, jumps)
            d = np.abs(wrap_deg(off - np.median(wrap_deg(off - med)) - med))
            keep[:] = d < np.maximum(4.0 * np.degrees(sig_az), 0.5)
            if not keep.any():
                keep[:] = True
            return off[keep], 1.0 / sig_az[keep] ** 2

        R_nb = self._chain_heading(R_nb_level, kf, measure)
        # the receiver's errors (multipath) are correlated over tens of seconds: the mean of a span of T
        # seconds counts as at most 1 + T / BASELINE_CORR_S independent epochs
        n = int(keep.sum())
        span = float(t[use[keep]][-1] - t[use[keep]][0]) if n else 0.0
        n_eff = min(n, 1.0 + span / BASELINE_CORR_S)
        sig = float(np.degrees(np.sqrt(n / n_eff) / np.sqrt(np.sum(1.0 / sig_az[keep] ** 2))))
        self.details["baseline"] = {"epochs_used": int(keep.sum()), "epochs_rejected": int((~keep).sum()),
                                    "t_first_s": float(t[use[0]]), "t_last_s": float(t[use[-1]])}
        moving = self.t_static is None or t[use[-1]] > self.t_static
        return R_nb, sig, (f"heading from the dual-antenna baseline ({int(keep.sum())} epochs from t = {t[use[0]]:.1f} s"
                           f"{', moving' if moving else ', at standstill'}), carried back with the gyro")

    def gyrocompass(self):
        """Inertial-frame gyrocompassing over the static period, and plain averaging for comparison."""
        p = self.p
        i_end = int(np.searchsorted(p.t_kf, self.t_static, side="right")) - 1
        if i_end < 3:
            return None
        C, V, t_rel = integrate_in_start_frame(p.pims[:i_end])
        from .earth import normal_gravity

        g = float(normal_gravity(self.lat0, float(self.frame.w_to_geodetic(self.gd.z_w[0])[2])))
        R_nb0, cos_lat = inertial_frame_fit(t_rel, V, float(self.lat0), g)
        m = (self.imu.t_s > p.t_kf[0]) & (self.imu.t_s <= p.t_kf[i_end])
        R_plain, lat_plain = gyrocompass_plain(self.imu.accel_mps2[m].mean(axis=0), self.imu.gyro_radps[m].mean(axis=0))
        # latitude check: |cos(lat)| from the fit, the hemisphere from the vertical gyro rate (resolved in b0)
        up_b0 = R_nb0[2]
        ang = np.array([gtsam.Rot3.Logmap(pim.deltaRij()) for pim in p.pims[:i_end]])
        w_up = float(np.sum(np.einsum("kij,kj->ki", C[:-1], ang) @ up_b0) / t_rel[-1])
        lat_est = float(np.degrees(np.arccos(np.clip(cos_lat, 0.0, 1.0)))) * (1.0 if w_up >= 0 else -1.0)
        T = float(t_rel[-1])
        sig_h = gyrocompass_sigma_deg(self.noise, T, self.lat0)
        rph0 = np.array(R_nb_to_euler(R_nb0))
        rph_plain = np.array(R_nb_to_euler(R_plain))
        self.details["gyrocompass"] = {
            "method": "inertial-frame fit of the integrated specific force (disturbance-tolerant)",
            "static_s": T, "latitude_estimate_deg": lat_est, "latitude_gnss_deg": float(self.lat0),
            "latitude_error_deg": lat_est - float(self.lat0),
            "heading_deg": float(rph0[2]), "predicted_sigma_heading_deg": sig_h,
            "plain_average": {"roll_deg": float(rph_plain[0]), "pitch_deg": float(rph_plain[1]), "heading_deg": float(rph_plain[2]),
                              "latitude_estimate_deg": lat_plain,
                              "heading_difference_deg": float(wrap_deg(rph_plain[2] - rph0[2]))},
        }
        if abs(lat_est - self.lat0) > 5.0 + 3.0 * sig_h:
            self.notes.append(f"gyrocompassing: latitude estimate {lat_est:.2f} deg differs from the GNSS latitude "
                              f"{self.lat0:.2f} deg: the gyros may not see the Earth rate cleanly (check the IMU grade)")
        return R_nb0, sig_h, (f"gyrocompassing over the {T:.0f} s stationary start (inertial-frame fit; latitude "
                              f"check {lat_est:.2f} deg against {self.lat0:.2f} deg from GNSS)")

    def _refuse_single_fix(self) -> None:
        """No heading with a single fix while the IMU shows motion: refuse instead of a smoothed heading
        that is the prior's 0 deg (with one row of gnss.csv the run ended "OK" with a 4 km sigma).

        Raises
        ------
        InitialisationError
            Fewer than two fixes and no stationary period covering the recording.
        """
        gd, p = self.gd, self.p
        t_end = float(p.t_kf[-1])
        if len(gd.t_s) >= 2 or (self.t_static is not None and self.t_static >= t_end - 1.0):
            return
        src = p.rec.config.gnss.file  # the online start-up's recording is a buffer, not a folder
        moving = self.t0 if self.t_static is None else self.t_static
        raise InitialisationError(
            f"{src}: {len(gd.t_s)} GNSS fix in the IMU's span (t = {gd.t_s[0]:.1f} s) while the IMU shows the "
            f"vehicle moving from t = {moving:.1f} s: the heading needs the course between two fixes at least "
            f"(no dual-antenna baseline; the gyros cannot see the Earth rate); give the recording's fixes "
            f"(docs/initialisation.md)")

    # -- the decision -------------------------------------------------------------------------
    def run(self):
        p, imu, noise = self.p, self.imu, self.noise
        self.p_kf_guess = p.gnss.position_guess(p.t_kf)
        self.t_static, disturbed = self.static_period()
        T = (self.t_static - self.t0) if self.t_static is not None else 0.0
        self.gyrocompass_grade = (self.t_static is not None and
                                  gyrocompass_sigma_deg(noise, T, self.lat0) < self.aopt.max_gyrocompass_sigma_deg)
        if self.t_static is not None:
            m = imu.t_s <= self.t_static
            roll, pitch = level(imu.accel_mps2[m].mean(axis=0))
            self.gyro_mean = imu.gyro_radps[m].mean(axis=0)
            sig_level = float(np.degrees(np.hypot(*noise.bias_process("accel")[:2]) / 9.8))
            lev = f"levelling over the {T:.0f} s stationary start" + (" (disturbed base: long windows)" if disturbed else "")
        else:
            roll = pitch = 0.0
            self.gyro_mean = np.zeros(3)
            sig_level = self.opt.prior_attitude_deg
            lev = "no stationary start: roll and pitch start at zero (level) and are estimated in motion"
            self.notes.append("no initial stationary period found; roll/pitch initialised level")
        R_level = euler_to_R_nb(roll, pitch, 0.0)

        cands = {}
        want = self.aopt.heading
        if want in ("auto", "baseline"):
            r = self.heading_from_baseline(R_level)
            if r is not None:
                cands["baseline"] = r
        if want in ("auto", "gyrocompass") and self.t_static is not None and (self.gyrocompass_grade or want == "gyrocompass"):
            r = self.gyrocompass()
            if r is not None:
                cands["gyrocompass"] = r
        if want in ("auto", "course"):
            r = self.heading_from_course(R_level)
            if r is not None:
                cands["course"] = r
        if want != "auto" and want not in cands:
            self.notes.append(f"alignment.heading: {want} is not possible with these data; heading unobservable")
        if cands:
            name = min(cands, key=lambda k: cands[k][1])
            R_nb, sig_head, how = cands[name]
            if name == "gyrocompass":  # the fit gives roll and pitch too, immune to the disturbances
                method = how
                sig_rp = sig_level
            else:
                method = f"{lev}; {how}"
                sig_rp = sig_level
            observable = True
            self.details["candidates_sigma_heading_deg"] = {k: float(v[1]) for k, v in cands.items()}
        else:
            self._refuse_single_fix()
            name = "none"
            R_nb = R_level
            sig_head = self.opt.prior_attitude_deg
            sig_rp = sig_level
            observable = False
            method = (f"{lev}; heading unobservable until motion: the vehicle never moves, the gyros cannot see the "
                      f"Earth rate (predicted gyrocompassing sigma {gyrocompass_sigma_deg(noise, max(T, 1.0), self.lat0):.0f} deg) "
                      f"and there is no dual-antenna baseline; heading starts at 0 deg with the prior's "
                      f"{self.opt.prior_attitude_deg:g} deg sigma")
            self.notes.append("heading unobservable until motion (static MEMS IMU without a dual-antenna baseline)")
        rph = np.array(R_nb_to_euler(R_nb))
        log.info("alignment: roll %.2f pitch %.2f heading %.2f deg (%s)", *rph, method)
        return Alignment(self.t0, R_nb, rph, np.array([sig_rp, sig_rp, sig_head]), self.t_static,
                         self.gyro_bias_guess(R_nb), method, self.notes, name, observable, self.details)


def align(problem, chain_attitude) -> Alignment:
    """Align the first keyframe of ``problem``.

    Parameters
    ----------
    problem : fgnav.graph.problem.Problem
    chain_attitude : callable ``(R_wb0, gyro_bias, i_end) -> (i_end+1, 3, 3)``
        Propagates an attitude through the keyframes with the preintegrated gyro (Earth rate
        included), used to carry the GNSS course or the baseline back to the start.
    """
    return _Aligner(problem, chain_attitude).run()


def alignment_diagnostics(al: Alignment | None, sol, options) -> list[str]:
    """Messages comparing the smoothed attitude at the start with the alignment (for ``summary.json``).

    Adds ``smoothed_sigma_rph_deg_t0`` to ``al.details``.  When the heading was unobservable, says
    whether its marginal stayed at the prior.
    """
    if al is None or sol.P_pose is None:
        return []
    from .transform import euler_jacobian_body

    R_nb0 = sol.R_nb()[0]
    J = euler_jacobian_body(R_nb0[None])[0]
    P = J @ sol.P_pose[0, :3, :3] @ J.T
    sig = np.degrees(np.sqrt(np.diag(P)))
    al.details["smoothed_sigma_rph_deg_t0"] = [float(x) for x in sig]
    if al.heading_method == "gauge":  # no GNSS: heading and position held at the start (fgnav.graph.gauge)
        return [f"gauge: position and heading ({R_nb_to_euler(R_nb0)[2]:.2f} deg) fixed at the start, as odometry "
                f"without GNSS must; sigmas are relative to the start (evaluate with --align; docs/camera-lidar.md)"]
    if not al.heading_observable:
        prior = options.init.prior_attitude_deg
        return [f"heading unobservable until motion: no motion, no baseline, gyros blind to the Earth rate; the smoothed "
                f"heading ({R_nb_to_euler(R_nb0)[2]:.2f} deg) is the prior's mean and its marginal sigma {sig[2]:.2f} deg "
                f"stays at the prior's {prior:g} deg (ratio {sig[2] / prior:.3f}); do not use it"]
    return [f"alignment: heading from {al.heading_method}, predicted sigma {al.sigma_rph_deg[2]:.3f} deg; smoothed "
            f"sigma at the start {sig[2]:.3f} deg (roll {sig[0]:.3f}, pitch {sig[1]:.3f})"]
