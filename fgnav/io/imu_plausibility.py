"""Physics checks on an IMU stream before the solve: units, axes, column order and gaps.

A wrong unit or axis convention does not make the solver fail cleanly: a car's gyro in deg/s passes
every column check and the smoother diverges (or ends in a singular system), an accelerometer with
z down gives a solution upside down. The IMU itself says what its units and axes are, from physics
that holds for every vehicle fgnav navigates (cars, carts, ships, AUVs, robots, a static base):

- **At rest** the specific force is normal gravity (WGS84, at the dataset's origin) pointing up,
  and the gyro sees the Earth rate (15 deg/h) plus its bias. Rest is found from the data: windows
  whose mean rates and specific force do not change (:class:`fgnav.motion.StationaryDetector`),
  confirmed by a speed sensor (GNSS velocity or positions, odometer); without one, the gravity
  and axis checks use the whole recording and the gyro is checked in motion only.
- **In motion** a gyro integrated about the up direction (measured by the accelerometer) turns
  with the GNSS course over ground, one for one; and no vehicle turns a full revolution per second
  for a second.

Each finding is a :class:`~fgnav.errors.DataError` naming the file, the field and the likely fix.
The bounds (module constants) are chosen from IMU grades and vehicle dynamics, with margins that
pass the real recordings in ``../shared/data`` (the rtklib drive's MEMS unit reads 1.4 % high at
rest, its gyro 0.18 deg/s); see docs/dataset-format.md, "IMU plausibility".
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from itertools import permutations, product

import numpy as np

from ..earth import OMEGA_IE_RADPS, normal_gravity
from ..errors import DataError
from ..motion import StationaryDetector
from ..transform import axes_to_R_bs

log = logging.getLogger("fgnav")

#: the columns of ``imu.csv`` by ``imu.format`` (docs/dataset-format.md; read by fgnav.io.dataset)
IMU_RATE_COLUMNS = ("t_s", "wx_radps", "wy_radps", "wz_radps", "ax_mps2", "ay_mps2", "az_mps2")
IMU_INCREMENT_COLUMNS = ("t_s", "dthx_rad", "dthy_rad", "dthz_rad", "dvx_mps", "dvy_mps", "dvz_mps")

G0_MPS2 = 9.80665  #: standard gravity, the "g" of accelerometers that report in g [m/s^2]
#: specific force at rest may differ from normal gravity by this share: a consumer MEMS accelerometer
#: has a scale error of up to ~1-3 % and a bias of up to ~0.1 m/s^2 (the rtklib drive reads +1.4 %)
REST_GRAVITY_TOLERANCE = 0.05
#: the same for the median over the whole recording when it never stands still (motion adds to it)
MOTION_GRAVITY_TOLERANCE = 0.15
#: largest gyro turn-on bias accepted at rest whatever the declared bias prior: consumer MEMS gyros
#: have up to ~1 deg/s after power-on (automotive and tactical ones 0.01-0.1 deg/s) [rad/s]
MAX_GYRO_BIAS_RADPS = np.radians(1.0)
#: ... or this many declared turn-on bias sigmas (``gyro_bias_initial_sigma_deg_per_h``), if larger
BIAS_SIGMAS = 5.0
#: no vehicle turns a full revolution per second for a whole second: a car's deg/s read as rad/s does
MAX_SUSTAINED_RATE_RADPS = 2.0 * np.pi
#: body tilt from level beyond which gravity is "on the wrong axis" (no vehicle stands at 60 deg)
MAX_TILT_DEG = 60.0
#: gyro heading change / GNSS course change outside this band is a unit or axis error (1 when right;
#: 57.3 for deg/s, the sample period for increments given as rates, negative for a flipped yaw axis)
TURN_RATIO_BAND = (0.3, 3.0)
#: GNSS course is used where the speed exceeds this (course is noise at walking speed) [m/s]
MIN_COURSE_SPEED_MPS = 3.0
#: ... and only when the vehicle turns at least this much in all [deg], in blocks of TURN_BLOCK_S that
#: each turn by more than TURN_MIN_BLOCK_DEG (far above the course noise of a few degrees)
MIN_TOTAL_TURN_DEG = 60.0
TURN_BLOCK_S = 5.0
#: a course change between two GNSS epochs larger than this is not used (wrap-around ambiguity) [deg]
MAX_COURSE_STEP_DEG = 45.0
TURN_MIN_BLOCK_DEG = 15.0


def _empty() -> np.ndarray:
    return np.empty(0)


@dataclass(frozen=True)
class Evidence:
    """What the other streams say about the motion (all optional, empty arrays when absent).

    Attributes
    ----------
    speed_t_s, speed_mps : (M,) float
        Times and horizontal speeds from GNSS velocity or the odometer (rest detection).
    course_t_s, course_rad, course_speed_mps : (K,) float
        GNSS course over ground (clockwise from north) and speed at its epochs.
    """

    speed_t_s: np.ndarray = field(default_factory=_empty)
    speed_mps: np.ndarray = field(default_factory=_empty)
    course_t_s: np.ndarray = field(default_factory=_empty)
    course_rad: np.ndarray = field(default_factory=_empty)
    course_speed_mps: np.ndarray = field(default_factory=_empty)


def check_imu(path, imu, cfg, lat_deg: float, h_m: float, evidence: Evidence | None = None) -> list[str]:
    """Check an IMU stream (body frame, SI units as read) against physics; raise :class:`DataError`.

    Parameters
    ----------
    path : path-like
        The IMU file (for messages).
    imu : fgnav.recording.ImuStream
        Rates and specific force in the body frame (after ``imu.axes``).
    cfg : fgnav.config.ImuConfig
        Declared format, rate, axes and noise.
    lat_deg, h_m : float
        The dataset's origin, where normal gravity is evaluated.
    evidence : Evidence, optional
        Speeds and GNSS course from the other streams.

    Returns
    -------
    list of str
        Notes (what was checked, on how many rest windows).
    """
    ev = evidence or Evidence()
    cols = _columns(cfg)
    g = float(normal_gravity(lat_deg, h_m))
    w, f = imu.gyro_radps, imu.accel_mps2
    wn, fn = np.linalg.norm(w, axis=1), np.linalg.norm(f, axis=1)
    if len(wn) < 10:
        return []
    med_w, med_f = float(np.median(wn)), float(np.median(fn))
    if abs(med_w / g - 1.0) < 0.15 and med_f < 0.2 * g:
        raise DataError(path, f"the gyro columns hold gravity-sized values (median |w| = {med_w:.3g}, normal gravity "
                              f"{g:.4g} m/s^2) and the accelerometer columns small ones (median |f| = {med_f:.3g}): "
                              f"the gyro and accelerometer columns are swapped; put the rates in {', '.join(cols[1:4])} "
                              f"and the specific force in {', '.join(cols[4:7])}", field=cols[1])
    rest = _rest_windows(imu, cfg, ev)
    notes = []
    if rest.any():
        f_rest = imu_windows(f, imu, rest)
        ratio = float(np.median(np.linalg.norm(f_rest, axis=1))) / g
        _check_gravity(path, ratio, g, cfg, cols, REST_GRAVITY_TOLERANCE, "at rest")
        up_b = f_rest.mean(axis=0)
        notes.append(f"{path}: IMU at rest in {int(rest.sum())} window(s): specific force {ratio:.4f} x normal gravity")
    else:
        _check_gravity(path, med_f / g, g, cfg, cols, MOTION_GRAVITY_TOLERANCE, "over the recording (never at rest)")
        up_b = f.mean(axis=0)
    _check_up(path, up_b, cfg, cols)
    up_b = up_b / np.linalg.norm(up_b)
    if rest.any():
        _check_rest_gyro(path, imu_windows(w, imu, rest), imu_window_bounds(imu, rest), cfg, cols)
    _check_sustained_rate(path, imu, cols)
    _check_turns(path, imu, up_b, ev, cols)
    return notes


# --- the checks --------------------------------------------------------------------------------------

def _check_gravity(path, ratio: float, g: float, cfg, cols, tol: float, where: str) -> None:
    if abs(ratio - 1.0) <= tol:
        return
    dt = 1.0 / cfg.rate_hz
    said = f"the specific force {where} is {ratio * g:.4g} m/s^2, {ratio:.4g} x normal gravity ({g:.4g} m/s^2 here)"
    if abs(ratio * G0_MPS2 - 1.0) < 0.2:  # about 1/g0 of gravity: in g
        fix = f"the accelerometer looks like it is in g: multiply {', '.join(cols[4:7])} by {G0_MPS2} to get m/s^2"
    elif cfg.format == "rate" and abs(ratio / dt - 1.0) < 0.2:
        fix = (f"that is gravity times the sample period ({dt:g} s): the file holds increments (m/s per sample), "
               "not rates; set imu.format: increment and name the columns dthx_rad, ..., dvz_mps")
    elif cfg.format == "increment" and abs(ratio * dt - 1.0) < 0.2:
        fix = (f"that is gravity divided by the sample period ({dt:g} s): the file holds rates (m/s^2), not "
               "increments; set imu.format: rate and name the columns wx_radps, ..., az_mps2")
    else:
        fix = (f"an accelerometer reads gravity within {100 * REST_GRAVITY_TOLERANCE:g} % at rest; check its unit "
               f"(m/s^2) and scale, and imu.rate_hz")
    raise DataError(path, f"{said}: {fix}", field=cols[4])


def _check_up(path, up_b, cfg, cols) -> None:
    """At rest (or on average) gravity must point along body +z (up) within ``MAX_TILT_DEG``."""
    u = up_b / np.linalg.norm(up_b)
    tilt = float(np.degrees(np.arccos(np.clip(u[2], -1.0, 1.0))))
    if tilt <= MAX_TILT_DEG:
        return
    R_bs = axes_to_R_bs(cfg.axes)
    u_s = R_bs.T @ u  # in the sensor's own axes, as the file holds them
    j = int(np.argmax(np.abs(u_s)))
    sign = "+" if u_s[j] > 0 else "-"
    points = "up" if u_s[j] > 0 else "down"
    declared = cfg.axes if isinstance(cfg.axes, str) else "the matrix given"
    hint = _axes_suggestion(j, u_s[j] > 0, cfg.axes)
    if sign == "-" and j == 2 and isinstance(cfg.axes, str) and cfg.axes.upper()[2] == "U":
        what = "the data have z down (an FRD / NED-style body frame)"
    else:
        what = f"the sensor's {'xyz'[j]} axis points {points} at rest"
    raise DataError(path, f"gravity reads on sensor axis {sign}{'xyz'[j]} ({tilt:.0f} deg from body up with imu.axes: "
                          f"{declared}): {what}; declare imu.axes: {hint} in dataset.yaml (the letters say where the "
                          "sensor's x, y, z point: F/B, L/R, U/D), or convert the data to x forward, y left, z up",
                    field=cols[4 + j])


def _axes_suggestion(j: int, up: bool, declared) -> str:
    """Right-handed axis letters with sensor axis ``j`` up (or down), closest to the declared ones."""
    want = "U" if up else "D"
    dec = declared.upper() if isinstance(declared, str) else "FLU"
    best = []
    for perm in permutations(range(3)):
        for signs in product((1, -1), repeat=3):
            letters = "".join(("FLU"[p] if s > 0 else "BRD"[p]) for p, s in zip(perm, signs, strict=True))
            if letters[j] != want:
                continue
            try:
                axes_to_R_bs(letters)
            except ValueError:
                continue
            same = sum(a == b for a, b in zip(letters, dec, strict=True))
            keeps_forward = "F" in dec and letters.find("F") == dec.find("F")  # forward matters most
            best.append((-(same + 0.5 * keeps_forward), letters))
    best.sort()
    return " or ".join(b[1] for b in best[:2])


def _check_rest_gyro(path, w_rest, bounds, cfg, cols) -> None:
    sig_b0 = np.radians(cfg.noise.gyro_bias_initial_sigma_deg_per_h / 3600.0)
    bound = OMEGA_IE_RADPS + max(MAX_GYRO_BIAS_RADPS, BIAS_SIGMAS * sig_b0)
    mag = np.linalg.norm(w_rest, axis=1)
    k = int(np.argmax(mag))
    if mag[k] <= bound:
        return
    j = int(np.argmax(np.abs(w_rest[k])))
    raise DataError(
        path,
        f"at rest ({bounds[k, 0]:.2f}-{bounds[k, 1]:.2f} s) the gyro reads {np.degrees(mag[k]):.3g} deg/s, more than "
        f"the Earth rate ({np.degrees(OMEGA_IE_RADPS) * 3600:.0f} deg/h) plus the largest plausible turn-on bias "
        f"({np.degrees(bound - OMEGA_IE_RADPS):.3g} deg/s): the data look like deg/s (multiply by pi/180 to get rad/s), "
        "or the bias is larger than imu.noise.gyro_bias_initial_sigma_deg_per_h declares (remove it, or declare it)",
        field=cols[1 + j])


def _check_sustained_rate(path, imu, cols) -> None:
    n = max(round(1.0 / float(np.median(imu.dt_s))), 1)
    m = len(imu.t_s) // n
    if m == 0:
        return
    W = imu.gyro_radps[: m * n].reshape(m, n, 3).mean(axis=1)
    k = int(np.argmax(np.abs(W).max(axis=1)))
    j = int(np.argmax(np.abs(W[k])))
    if abs(W[k, j]) <= MAX_SUSTAINED_RATE_RADPS:
        return
    raise DataError(
        path,
        f"the gyro turns at {W[k, j]:.3g} rad/s ({abs(W[k, j]) / (2 * np.pi):.2g} revolutions per second) for a whole "
        f"second around t = {imu.t_s[k * n]:.2f} s, faster than any vehicle: the data look like deg/s "
        "(multiply by pi/180 to get rad/s)", field=cols[1 + j])


def _check_turns(path, imu, up_b, ev: Evidence, cols) -> None:
    """The gyro's heading change about the measured up direction against the GNSS course change."""
    t, c, v = ev.course_t_s, ev.course_rad, ev.course_speed_mps
    if len(t) < 3:
        return
    yaw_rate = imu.gyro_radps @ up_b  # counter-clockwise about up
    cum = np.concatenate([[0.0], np.cumsum(yaw_rate * imu.dt_s)])
    t_edges = np.concatenate([[imu.t_s[0] - imu.dt_s[0]], imu.t_s])
    inside = (t >= t_edges[0]) & (t <= t_edges[-1])
    t, c, v = t[inside], c[inside], v[inside]
    if len(t) < 3:
        return
    psi = np.interp(t, t_edges, cum)
    dt = np.diff(t)
    ok = (v[:-1] > MIN_COURSE_SPEED_MPS) & (v[1:] > MIN_COURSE_SPEED_MPS) & (dt <= 2.0)
    d_c = np.angle(np.exp(1j * np.diff(c)))  # clockwise, wrapped per interval
    d_g = -np.diff(psi)  # clockwise, as the course
    # a course change near 180 deg between epochs is ambiguous (a U-turn at 160 deg/s in a compressed
    # simulation read as -200 deg): only intervals the GNSS resolves count
    ok &= np.abs(d_c) < np.radians(MAX_COURSE_STEP_DEG)
    # blocks of TURN_BLOCK_S of consecutive good intervals: the course noise of one epoch (degrees at a
    # few m/s) averages out, and only blocks that turn by TURN_MIN_BLOCK_DEG count
    bin_ = np.floor((t[:-1] - t[0]) / TURN_BLOCK_S)  # of each interval
    block = np.cumsum(np.concatenate([[True], (bin_[1:] != bin_[:-1]) | ~ok[:-1]])) - 1
    d_course = np.bincount(block[ok], weights=d_c[ok])
    d_gyro = np.bincount(block[ok], weights=d_g[ok])
    turning = np.abs(d_course) > np.radians(TURN_MIN_BLOCK_DEG)
    d_course, d_gyro = d_course[turning], d_gyro[turning]
    if len(d_course) < 3 or np.degrees(np.abs(d_course).sum()) < MIN_TOTAL_TURN_DEG:
        return
    ratio = float(d_gyro @ d_course / (d_course @ d_course))
    log.debug("%s: gyro heading change / GNSS course change = %.4f over %d turns", path, ratio, len(d_course))
    lo, hi = TURN_RATIO_BAND
    if lo <= ratio <= hi:
        return
    if ratio > hi:
        fix = (f"{ratio:.3g} is close to 180/pi = 57.3: the gyro looks like deg/s (multiply by pi/180 to get rad/s)"
               if abs(ratio / np.degrees(1.0) - 1.0) < 0.3 else "check the gyro's unit (rad/s)")
    elif ratio < -lo:
        fix = ("the gyro turns the other way from the GNSS track: either its axes do not match the accelerometer's "
               "(a yaw axis with the wrong sign; check imu.axes and the gyro columns' signs) or the GNSS track is a "
               "mirror image (a latitude or longitude sign flipped, or the two swapped in gnss.csv)")
    else:
        fix = ("the gyro hardly sees the turns: its unit (rad/s, or increments given as rates) or the axis order of "
               "the gyro columns is wrong")
    raise DataError(path, f"over {len(d_course)} turns in motion ({np.degrees(np.abs(d_course).sum()):.0f} deg in all) the gyro's heading change is {ratio:.3g} times "
                          f"the GNSS course change (1 when right): {fix}", field=cols[3])


# --- rest windows ----------------------------------------------------------------------------------

_DETECTOR = StationaryDetector()


def _rest_windows(imu, cfg, ev: Evidence) -> np.ndarray:
    """Stationary flag per window of :data:`_DETECTOR`, only where a speed sensor confirms the stop.

    Without any speed sensor no window counts as rest: an IMU on a vehicle cruising smoothly (and any
    simulated one) looks as still as a parked one, and a rest check there would raise false alarms
    (a converter's synthetic drive turning at 11 deg/s at constant speed did)."""
    if len(ev.speed_t_s) == 0:
        return np.zeros(len(imu.t_s) // _window_shape(imu)[0], bool)
    _, still = _DETECTOR.windows(imu, cfg.noise, ev.speed_t_s, ev.speed_mps)
    return still


def _window_shape(imu) -> tuple[int, int]:
    rate = 1.0 / float(np.median(imu.dt_s))
    n = max(round(_DETECTOR.window_s * rate), 5)
    return n, len(imu.t_s) // n


def imu_windows(x, imu, mask) -> np.ndarray:
    """Window means of ``x`` (N, 3) over the windows where ``mask`` holds."""
    n, m = _window_shape(imu)
    return x[: m * n].reshape(m, n, 3).mean(axis=1)[mask[:m]]


def imu_window_bounds(imu, mask) -> np.ndarray:
    n, m = _window_shape(imu)
    k = np.arange(m)[mask[:m]] * n
    return np.column_stack([imu.t_s[k] - imu.dt_s[k], imu.t_s[k + n - 1]])


def _columns(cfg) -> tuple[str, ...]:
    return IMU_RATE_COLUMNS if cfg.format == "rate" else IMU_INCREMENT_COLUMNS


# --- gaps ----------------------------------------------------------------------------------------------

#: longest interval between two samples that is bridged by interpolation [s] (a few lost samples):
#: over 0.1 s the rates of a road vehicle change little (steering and braking act over ~0.5 s),
#: so a straight line between the samples either side is close to what was lost
MAX_BRIDGE_S = 0.1
#: longest interval the smoothers themselves bridge (``fgnav.graph.problem.MAX_IMU_GAP_S``: batch
#: holds the next sample, the online mode re-anchors); between the two, a gap is an error [s]
SOLVER_GAP_S = 1.0


def bridge_gaps(path, t, a, b, lines, rate_hz: float, stream: str = "imu"):
    """Fill short gaps in IMU samples by linear interpolation; fail on longer ones the solver would hold.

    Parameters
    ----------
    t : (N,) float
        Sample times (end of each sample's interval).
    a, b : (N, 3) float
        Mean rate and specific force of each sample (increments already divided by their period).
    lines : (N,) int
        File line of each sample.

    Returns
    -------
    t, a, b : arrays with the inserted samples
    notes : list of str
    """
    nominal = 1.0 / rate_hz
    d = np.diff(t)
    gap = np.flatnonzero(d > 1.5 * nominal)
    if not len(gap):
        return t, a, b, []
    limit = max(MAX_BRIDGE_S, 2.0 * nominal)
    mid = gap[(d[gap] > limit) & (d[gap] <= SOLVER_GAP_S)]
    if len(mid):
        k = int(mid[0])
        raise DataError(path, f"{stream} data missing for {d[k]:.3f} s between t = {t[k]:.3f} s and t = {t[k + 1]:.3f} s "
                              f"({round(d[k] / nominal) - 1} samples): longer than the {limit:g} s fgnav bridges "
                              "by interpolation, and the smoother would hold the rates across it; split the recording "
                              "at the gap, or give the missing samples", line=int(lines[k + 1]), field="t_s")
    notes = []
    long = gap[d[gap] > SOLVER_GAP_S]
    if len(long):
        first = ", ".join(f"{d[k]:.3g} s before line {lines[k + 1]}" for k in long[:3])
        msg = f"{path}: {len(long)} gap(s) longer than {SOLVER_GAP_S:g} s in {stream} data, left to the solver: {first}"
        log.warning(msg)
        notes.append(msg)
    short = gap[d[gap] <= limit]
    if not len(short):
        return t, a, b, notes
    ins_t, ins_at = [], []
    for k in short:
        m = round(d[k] / nominal) - 1
        if m < 1:
            continue
        ins_t.append(t[k] + d[k] * np.arange(1, m + 1) / (m + 1))
        ins_at.append(np.full(m, k + 1))
    if ins_t:
        tt, at = np.concatenate(ins_t), np.concatenate(ins_at)
        a_new = np.column_stack([np.interp(tt, t, a[:, i]) for i in range(3)])
        b_new = np.column_stack([np.interp(tt, t, b[:, i]) for i in range(3)])
        t = np.insert(t, at, tt)
        a = np.insert(a, at, a_new, axis=0)
        b = np.insert(b, at, b_new, axis=0)
    lines_txt = ", ".join(str(int(lines[k + 1])) for k in short[:5]) + (", ..." if len(short) > 5 else "")
    msg = (f"{path}: {len(short)} short gap(s) in {stream} data (longest {d[short].max():.3g} s, before line(s) "
           f"{lines_txt}) bridged by linear interpolation of the rates and specific force ({sum(map(len, ins_t))} "
           "sample(s) inserted)")
    log.warning(msg)
    notes.append(msg)
    return t, a, b, notes
