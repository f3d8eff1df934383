"""Reference kinematics from a GNSS velocity track, and sensor-to-body alignment.

These are the quantities a converter compares an IMU with to find its axes, mounting and clock
offset:

- the course rate (rate of change of the direction of travel) from ENU velocities;
- the along-track specific force (what a forward-pointing accelerometer reads);
- the specific force in a car body frame built from the velocity direction;
- the rotation between two sets of vectors (Wahba's problem, solved by SVD).

Frames: ENU navigation frame, FLU body frame (x forward, y left, z up); angles in radians unless
a name ends in ``_deg``.  Gravity is WGS84 normal gravity from :mod:`fgnav.earth`.
"""
from __future__ import annotations

import numpy as np

from ...earth import normal_gravity
from ...transform import euler_to_R_nb


def central_difference(t_s, x, max_gap_s: float | None = None, span: int = 1) -> np.ndarray:
    """Central difference ``(x[k+s] - x[k-s]) / (t[k+s] - t[k-s])``; NaN at the ends and over gaps.

    Parameters
    ----------
    t_s : (N,) array_like
        Epochs [s].
    x : (N,) or (N, M) array_like
        Values.
    max_gap_s : float, optional
        Where ``t[k+s] - t[k-s]`` exceeds this, the result is NaN (default: ``2 s + 0.5`` median
        intervals).
    span : int
        ``s``, the number of epochs on each side (a wider span averages noise over
        ``[t[k-s], t[k+s]]``).
    """
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(x, dtype=float)
    s = int(span)
    out = np.full(x.shape, np.nan)
    if len(t) < 2 * s + 1:
        return out
    dt = t[2 * s:] - t[:-2 * s]
    if max_gap_s is None:
        max_gap_s = (2 * s + 0.5) * float(np.median(np.diff(t)))
    d = (x[2 * s:] - x[:-2 * s]) / (dt.reshape((-1,) + (1,) * (x.ndim - 1)))
    d[dt > max_gap_s] = np.nan
    out[s:-s] = d
    return out


def course_deg(vel_enu) -> np.ndarray:
    """Direction of horizontal travel, clockwise from north [deg] in [0, 360)."""
    v = np.asarray(vel_enu, dtype=float)
    return np.mod(np.degrees(np.arctan2(v[:, 0], v[:, 1])), 360.0)


def course_rate_up_radps(t_s, vel_enu, min_speed_mps: float = 2.0, max_gap_s: float | None = None,
                         span: int = 1) -> np.ndarray:
    """Rate of turn about the local up axis from a GNSS velocity track [rad/s], counter-clockwise positive.

    The course (direction of the horizontal velocity) is differenced centrally over ``span``
    epochs each side, so the value at epoch ``k`` is the mean turn rate over
    ``[t[k-span], t[k+span]]``.  It is what an up-pointing gyro
    reads for a car that does not skid (minus the Earth rate, ~1e-5 rad/s).  NaN where the
    horizontal speed at ``k-1``, ``k`` or ``k+1`` is below ``min_speed_mps`` (course undefined).
    """
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(vel_enu, dtype=float)
    crs = np.radians(course_deg(v))
    crs = np.unwrap(crs)
    rate_cw = central_difference(t, crs, max_gap_s, span)
    sp = np.hypot(v[:, 0], v[:, 1])
    slow = sp < min_speed_mps
    bad = slow.copy()
    for j in range(1, int(span) + 1):
        bad[j:] |= slow[:-j]
        bad[:-j] |= slow[j:]
    out = -rate_cw
    out[bad] = np.nan
    return out


def along_track_specific_force_mps2(t_s, vel_enu, lat_deg, h_m, min_speed_mps: float = 2.0,
                                    max_gap_s: float | None = None, span: int = 1) -> np.ndarray:
    """What a forward-pointing accelerometer reads on a car following a GNSS velocity track [m/s^2].

    ``d|v|/dt + g * v_up / |v|``: the tangential acceleration plus the component of gravity's
    reaction along a road of grade ``v_up / |v|``.  Central differences (mean over
    ``[t[k-span], t[k+span]]``); NaN below ``min_speed_mps``.  Where ``v_up`` is NaN (no
    vertical velocity) the grade term is left out.
    """
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(vel_enu, dtype=float)
    vu = np.nan_to_num(v[:, 2])
    speed = np.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2 + vu**2)
    dspeed = central_difference(t, speed, max_gap_s, span)
    g = normal_gravity(lat_deg, h_m)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = dspeed + g * vu / speed
    f[speed < min_speed_mps] = np.nan
    return f


def R_nb_from_velocity(vel_enu, roll_rad=None) -> np.ndarray:
    """Attitude of a car body (FLU) whose x axis points along the velocity, shape ``(N, 3, 3)``.

    Heading and pitch follow the velocity vector; roll is ``roll_rad`` (default zero: the car
    is taken as level across the track).  Rows with zero speed give NaN.
    """
    v = np.asarray(vel_enu, dtype=float)
    sp = np.linalg.norm(v, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        x = v / sp[:, None]
    up = np.array([0.0, 0.0, 1.0])
    y = np.cross(up, x)
    with np.errstate(invalid="ignore", divide="ignore"):
        y /= np.linalg.norm(y, axis=1)[:, None]
    z = np.cross(x, y)
    R = np.stack([x, y, z], axis=-1)
    if roll_rad is not None:
        r = np.asarray(roll_rad, dtype=float)
        c, s = np.cos(r), np.sin(r)
        Rx = np.zeros((len(v), 3, 3))
        Rx[:, 0, 0] = 1
        Rx[:, 1, 1], Rx[:, 1, 2], Rx[:, 2, 1], Rx[:, 2, 2] = c, -s, s, c
        R = R @ Rx
    return R


def body_specific_force_from_track(t_s, vel_enu, lat_deg, h_m, min_speed_mps: float = 2.0,
                                   max_gap_s: float | None = None) -> np.ndarray:
    """Specific force [m/s^2] in the FLU frame of a car following the velocity track, ``(N, 3)``.

    ``f_b = R_nb^T (dv/dt - g_n)`` with ``R_nb`` from :func:`R_nb_from_velocity` (no sideslip,
    no roll), ``dv/dt`` by central differences, ``g_n = (0, 0, -g)``.  NaN below
    ``min_speed_mps`` and over gaps.  Transport-rate and Coriolis terms (< 2e-3 m/s^2 at road
    speeds) are neglected.
    """
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(vel_enu, dtype=float)
    a = central_difference(t, v, max_gap_s)
    g = normal_gravity(lat_deg, h_m)
    f_n = a.copy()
    f_n[:, 2] += g
    R = R_nb_from_velocity(v)
    f_b = np.einsum("nji,nj->ni", R, f_n)
    f_b[np.linalg.norm(v, axis=1) < min_speed_mps] = np.nan
    return f_b


def wahba(u_target, u_source, weights=None) -> np.ndarray:
    """Rotation ``R`` minimising ``sum w |u_target - R u_source|^2`` (SVD solution of Wahba's problem).

    Parameters
    ----------
    u_target, u_source : (N, 3) array_like
        Paired vectors; rows with a NaN are skipped.
    weights : (N,) array_like, optional

    Returns
    -------
    (3, 3) ndarray
        Proper rotation (determinant +1) taking source-frame vectors into the target frame.
    """
    a = np.asarray(u_target, dtype=float)
    b = np.asarray(u_source, dtype=float)
    w = np.ones(len(a)) if weights is None else np.asarray(weights, dtype=float)
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1) & np.isfinite(w)
    B = (a[ok] * w[ok, None]).T @ b[ok]
    U, _, Vt = np.linalg.svd(B)
    d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def mount_angles_deg(R_bs) -> tuple[float, float, float]:
    """Mounting angles [deg] of a sensor frame in the body frame (both right-handed, FLU-like).

    ``R_bs = Rz(yaw) @ Ry(-pitch) @ Rx(roll)`` (fgnav's Euler sequence with the body frame in
    the role of the navigation frame): ``roll`` right side down positive, ``pitch`` the sensor's
    x axis up positive, ``yaw`` the sensor's x axis turned left (counter-clockwise seen from
    above) positive, in (-180, 180].
    """
    R = np.asarray(R_bs, dtype=float)
    roll = np.degrees(np.arctan2(R[2, 1], R[2, 2]))
    pitch = np.degrees(np.arcsin(np.clip(R[2, 0], -1.0, 1.0)))
    yaw = np.degrees(np.arctan2(R[1, 0], R[0, 0]))
    return float(roll), float(pitch), float(yaw)


def mount_matrix(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """Inverse of :func:`mount_angles_deg`: ``R_bs`` from roll, pitch (x up) and yaw (x left) [deg]."""
    return euler_to_R_nb(roll_deg, pitch_deg, 90.0 - yaw_deg)


def rotation_angle_deg(R) -> float:
    """Angle of a rotation matrix [deg]."""
    c = (np.trace(np.asarray(R, dtype=float)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


_LETTER_VECTORS = {"F": (1, 0, 0), "B": (-1, 0, 0), "L": (0, 1, 0), "R": (0, -1, 0), "U": (0, 0, 1), "D": (0, 0, -1)}


def identify_axes(t_imu, gyro_radps, accel_mps2, t_ref, yaw_rate_up_ref, along_track_ref, offset_s: float,
                  half_width_s: float) -> tuple[str, dict]:
    """Name the IMU's axes as body directions (F/B, L/R, U/D) from gravity, a turn and an acceleration.

    - up: the axis with the largest mean specific force (its sign: up or down);
    - check: that axis' gyro must turn with the GNSS course in the right-handed sense;
    - forward: of the two other axes, the one whose specific force correlates best with the
      along-track specific force (its sign: forward or back);
    - the third axis completes a right-handed frame.

    Parameters
    ----------
    t_imu : (M,) array_like
        IMU sample times on the IMU clock [s].
    gyro_radps, accel_mps2 : (M, 3) array_like
        IMU samples in the sensor's own axes [rad/s], [m/s^2].
    t_ref, yaw_rate_up_ref, along_track_ref : (N,) array_like
        GNSS epochs [s], course rate about up [rad/s] (:func:`course_rate_up_radps`) and
        along-track specific force [m/s^2] (:func:`along_track_specific_force_mps2`).
    offset_s : float
        ``t_ref = t_imu + offset_s``.
    half_width_s : float
        Half width of the averaging matched to the GNSS central differences [s].

    Returns
    -------
    letters : str
        e.g. ``"FRD"``: where the sensor's x, y, z axes point.
    evidence : dict
        ``mean_specific_force_mps2`` (per sensor axis), ``up_axis``, ``yaw_correlation``,
        ``yaw_scale`` (gyro / course rate), ``forward_axis``, ``forward_correlations`` (per
        horizontal axis), ``forward_scale``.

    Raises
    ------
    ValueError
        If the up axis' gyro turns against the course (a left-handed or sign-flipped gyro).
    """
    from .timing import centered_mean, linear_fit

    t_imu = np.asarray(t_imu, dtype=float)
    g = np.asarray(gyro_radps, dtype=float)
    a = np.asarray(accel_mps2, dtype=float)
    t_ref = np.asarray(t_ref, dtype=float)
    mean_f = a.mean(axis=0)
    iu = int(np.argmax(np.abs(mean_f)))
    su = 1.0 if mean_f[iu] > 0 else -1.0
    ts = t_ref - offset_s

    def at_ref(y):
        return np.interp(ts, t_imu, centered_mean(t_imu, y, half_width_s), left=np.nan, right=np.nan)

    gu = at_ref(su * g[:, iu])
    yaw_scale, _, yaw_corr = linear_fit(yaw_rate_up_ref, gu)
    if yaw_corr < 0:
        raise ValueError(
            f"the gyro about the up axis (sensor axis {'xyz'[iu]}) turns against the GNSS course "
            f"(correlation {yaw_corr:.3f}): gyro and accelerometer axes disagree in sign"
        )
    others = [i for i in range(3) if i != iu]
    fcorr = {}
    fscale = {}
    for i in others:
        s, _, r = linear_fit(along_track_ref, at_ref(a[:, i]))
        fcorr["xyz"[i]] = r
        fscale["xyz"[i]] = s
    i_f = max(others, key=lambda i: abs(fcorr["xyz"[i]]))
    sf = 1.0 if fcorr["xyz"[i_f]] > 0 else -1.0
    cols = [None, None, None]
    cols[iu] = "U" if su > 0 else "D"
    cols[i_f] = "F" if sf > 0 else "B"
    i_t = [i for i in others if i != i_f][0]
    for cand in ("L", "R"):
        cols[i_t] = cand
        R = np.array([_LETTER_VECTORS[c] for c in cols], dtype=float).T
        if np.linalg.det(R) > 0:
            break
    letters = "".join(cols)
    evidence = {
        "mean_specific_force_mps2": [float(x) for x in mean_f],
        "up_axis": f"{'+' if su > 0 else '-'}{'xyz'[iu]}",
        "yaw_correlation": float(yaw_corr),
        "yaw_scale": float(yaw_scale),
        "forward_axis": f"{'+' if sf > 0 else '-'}{'xyz'[i_f]}",
        "forward_correlations": fcorr,
        "forward_scale": float(abs(fscale["xyz"[i_f]])),
    }
    return letters, evidence


def allan_deviation(y, rate_hz: float, tau_s: float) -> np.ndarray:
    """Overlapping-free Allan deviation of each column of ``y`` at averaging time ``tau_s``.

    For white noise of density ``N`` (unit/sqrt(Hz)) the value at ``tau`` is ``N / sqrt(tau)``:
    at ``tau = 1 s`` it reads directly as the density (deg/s/sqrt(Hz) = ARW in deg/sqrt(s)).
    """
    y = np.asarray(y, dtype=float)
    y2 = y.reshape(len(y), -1)
    n = max(int(round(tau_s * rate_hz)), 1)
    m = len(y2) // n
    if m < 3:
        return np.full(y2.shape[1], np.nan)
    avg = y2[: m * n].reshape(m, n, -1).mean(axis=1)
    return np.sqrt(0.5 * np.mean(np.diff(avg, axis=0) ** 2, axis=0))


def longest_true_run(mask) -> tuple[int, int]:
    """``(start, stop)`` indices of the longest run of True in a boolean array (``stop`` exclusive)."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(int))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    if len(starts) == 0:
        return 0, 0
    k = int(np.argmax(stops - starts))
    return int(starts[k]), int(stops[k])
