"""Odometer and vehicle-motion measurement models: forward speed, non-holonomic constraint, distance.

Plain numpy, vectorised over epochs, shared by the factor graph (linear factors relinearised by the
outer loop, :mod:`fgnav.graph.odometer_block`, :mod:`fgnav.graph.nhc_block`) and the Kalman baselines.

Frames
------
``b``  body (IMU) frame, FLU.
``v``  vehicle frame: x along the vehicle's longitudinal axis -- the direction its wheels roll, the
       odometer's axis, along which the velocity lies when the vehicle neither slips sideways nor
       jumps (non-holonomic constraint) -- y left, z up.  Its axes in the body frame are
       ``R_bv = Rz(-psi_m) Ry(-theta_m)``: the vehicle axis points ``theta_m`` above and ``psi_m``
       to the right of the IMU's x axis (the signs of pitch and heading).  The roll between the two
       frames is not modelled (it only mixes two zero velocity components).

State convention (GTSAM's ``Pose3``): attitude ``R_wb Exp(dtheta)``, position ``p_w + R_wb dp``,
velocity ``v_w + dv`` in the working frame; calibration ``c = [k, theta_m, psi_m]`` additive.

Velocity of a point at lever arm ``l_b`` (body frame) in vehicle axes::

    u_b = R_wb^T v_w + omega_eb_b x l_b,     omega_eb_b = omega_ib_b - R_wb^T omega_ie_w
    u_v = R_vb u_b

- odometer: ``u_v[0] = (1 + k) s`` with ``s`` the measured speed (k: scale-factor error);
- non-holonomic constraint: ``u_v[1] = u_v[2] = 0``.

``omega_ib_b`` is the bias-corrected gyro at the epoch, treated as known (as for the GNSS velocity).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..transform import skew

_EX, _EY, _EZ = np.eye(3)


def R_vb(theta_rad, psi_rad) -> np.ndarray:
    """Rotation from body to vehicle axes, ``Ry(theta) Rz(psi)``, for mounting pitch/heading [rad].

    Broadcasts over leading dimensions of the angles; returns ``(..., 3, 3)``.
    """
    th, ps = np.broadcast_arrays(np.asarray(theta_rad, float), np.asarray(psi_rad, float))
    ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    # the product written out and filled in place (nested np.stack costs ~50 us a call; the online
    # mode evaluates the vehicle models at every keyframe: measured hot path)
    out = np.empty(th.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = ct * cp, -ct * sp, st
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = sp, cp, 0.0
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = -st * cp, st * sp, ct
    return out


def vehicle_axis_b(theta_rad: float, psi_rad: float) -> np.ndarray:
    """The vehicle's x axis in body coordinates (unit vector)."""
    return R_vb(theta_rad, psi_rad)[0]


@dataclass(frozen=True)
class VehicleVelocityModel:
    """Velocity of a point of the vehicle in vehicle axes, and its Jacobians.

    Parameters
    ----------
    lever_b : (3,) float
        The point (odometer measurement point, or the point that does not slip) in the body frame [m].
    """

    lever_b: np.ndarray

    def point_velocity_b(self, R_wb, v_w, omega_ib_b, omega_ie_w) -> np.ndarray:
        """``u_b = R^T v + omega_eb x l`` [m/s], ``(N, 3)``."""
        w_eb = omega_ib_b - np.einsum("nji,j->ni", R_wb, omega_ie_w)
        return np.einsum("nji,nj->ni", R_wb, v_w) + np.cross(w_eb, self.lever_b)

    def velocity_v(self, R_wb, v_w, omega_ib_b, omega_ie_w, theta, psi) -> np.ndarray:
        """``u_v`` [m/s], ``(N, 3)``; ``theta``, ``psi`` mounting angles [rad] (scalars or (N,))."""
        u_b = self.point_velocity_b(R_wb, v_w, omega_ib_b, omega_ie_w)
        return np.einsum("nij,nj->ni", np.broadcast_to(R_vb(theta, psi), (len(u_b), 3, 3)), u_b)

    def jacobians(self, R_wb, v_w, omega_ib_b, omega_ie_w, theta, psi):
        """Jacobians of :meth:`velocity_v` w.r.t. ``dtheta`` (attitude), ``dv`` and ``[theta_m, psi_m]``.

        Returns
        -------
        J_rot, J_vel : (N, 3, 3)
        J_mount : (N, 3, 2)
        """
        n = len(R_wb)
        v_b = np.einsum("nji,nj->ni", R_wb, v_w)
        w_ie_b = np.einsum("nji,j->ni", R_wb, omega_ie_w)
        u_b = self.point_velocity_b(R_wb, v_w, omega_ib_b, omega_ie_w)
        A = np.broadcast_to(R_vb(theta, psi), (n, 3, 3))
        J_ub_rot = skew(v_b) + skew(self.lever_b) @ skew(w_ie_b)
        J_rot = A @ J_ub_rot
        J_vel = A @ np.swapaxes(R_wb, 1, 2)
        th, ps = np.broadcast_to(np.asarray(theta, float), (n,)), np.broadcast_to(np.asarray(psi, float), (n,))
        Ry = R_vb(th, np.zeros(n))
        Rz = R_vb(np.zeros(n), ps)
        d_theta = np.einsum("nij,jk,nkl,nl->ni", Ry, skew(_EY), Rz, u_b)
        d_psi = np.einsum("nij,jk,nk->ni", A, skew(_EZ), u_b)
        return J_rot, J_vel, np.stack([d_theta, d_psi], axis=-1)


@dataclass(frozen=True)
class OdometerSpeedModel:
    """Forward speed of the measurement point: ``u_v[0] - (1 + k) s`` (whitened by the caller).

    Parameters
    ----------
    lever_b : (3,) float
        Measurement point in the body frame [m] (rear-axle centre for a rear-wheel odometer).
    """

    lever_b: np.ndarray

    @property
    def velocity(self) -> VehicleVelocityModel:
        return VehicleVelocityModel(np.asarray(self.lever_b, float))

    def residual(self, R_wb, v_w, omega_ib_b, omega_ie_w, calib, s_mps) -> np.ndarray:
        """Predicted minus measured forward speed [m/s], ``(N,)``; ``calib`` (N, 3) = [k, theta_m, psi_m]."""
        c = np.asarray(calib, float)
        u_v = self.velocity.velocity_v(R_wb, v_w, omega_ib_b, omega_ie_w, c[:, 1], c[:, 2])
        return u_v[:, 0] - (1.0 + c[:, 0]) * s_mps

    def jacobians(self, R_wb, v_w, omega_ib_b, omega_ie_w, calib, s_mps):
        """Jacobians w.r.t. ``dtheta`` (N,3), ``dv`` (N,3) and the calibration ``[k, theta_m, psi_m]`` (N,3)."""
        c = np.asarray(calib, float)
        Jr, Jv, Jm = self.velocity.jacobians(R_wb, v_w, omega_ib_b, omega_ie_w, c[:, 1], c[:, 2])
        Jc = np.column_stack([-np.asarray(s_mps, float), Jm[:, 0, 0], Jm[:, 0, 1]])
        return Jr[:, 0], Jv[:, 0], Jc


@dataclass(frozen=True)
class NonHolonomicModel:
    """Lateral and vertical velocity of the non-slipping point in vehicle axes: ``u_v[1:3]`` (zero).

    Parameters
    ----------
    lever_b : (3,) float
        The point that does not slip sideways (rear-axle centre of a front-steered car), body frame [m].
    """

    lever_b: np.ndarray

    @property
    def velocity(self) -> VehicleVelocityModel:
        return VehicleVelocityModel(np.asarray(self.lever_b, float))

    def residual(self, R_wb, v_w, omega_ib_b, omega_ie_w, mount) -> np.ndarray:
        """``[u_v_y, u_v_z]`` [m/s], ``(N, 2)``; ``mount`` (N, 2) = [theta_m, psi_m] [rad]."""
        m = np.asarray(mount, float)
        return self.velocity.velocity_v(R_wb, v_w, omega_ib_b, omega_ie_w, m[:, 0], m[:, 1])[:, 1:]

    def jacobians(self, R_wb, v_w, omega_ib_b, omega_ie_w, mount):
        """Jacobians w.r.t. ``dtheta`` (N,2,3), ``dv`` (N,2,3) and ``[theta_m, psi_m]`` (N,2,2)."""
        m = np.asarray(mount, float)
        Jr, Jv, Jm = self.velocity.jacobians(R_wb, v_w, omega_ib_b, omega_ie_w, m[:, 0], m[:, 1])
        return Jr[:, 1:], Jv[:, 1:], Jm[:, 1:]


@dataclass(frozen=True)
class DistanceModel:
    """Path length of the measurement point over a window of keyframes: ``L - (1 + k) D``.

    ``L = sum_i |q_{i+1} - q_i| f(alpha_i)`` with ``q_i = p_i + R_i l_b`` (the point's positions at the
    keyframes) and ``f(alpha) = (alpha/2) / sin(alpha/2)`` the ratio of a circular arc to its chord
    for the direction change ``alpha_i`` over the interval (from the gyro; a known constant of the
    measurement).  With 1 s keyframes the arc-chord correction is below 1 mm per interval on roads.

    Parameters
    ----------
    lever_b : (3,) float
        Measurement point in the body frame [m].
    """

    lever_b: np.ndarray

    @staticmethod
    def arc_factor(alpha_rad) -> np.ndarray:
        """Arc length over chord length for a circular arc turning by ``alpha`` [rad]."""
        h = 0.5 * np.asarray(alpha_rad, float)
        return np.where(np.abs(h) < 1e-6, 1.0 + h * h / 6.0, h / np.where(np.abs(h) < 1e-6, 1.0, np.sin(h)))

    def points(self, R_wb, p_w) -> np.ndarray:
        """Positions of the measurement point ``q = p + R l`` in ``w`` [m], ``(N, 3)``."""
        return p_w + R_wb @ self.lever_b

    def path_length(self, R_wb, p_w, alpha_rad) -> float:
        """``L`` [m] for poses ``(N,3,3)``, ``(N,3)`` and the ``N-1`` direction changes."""
        d = np.diff(self.points(R_wb, p_w), axis=0)
        return float(np.sum(np.linalg.norm(d, axis=1) * self.arc_factor(alpha_rad)))

    def residual(self, R_wb, p_w, alpha_rad, k: float, D_m: float) -> float:
        """``L - (1 + k) D`` [m]."""
        return self.path_length(R_wb, p_w, alpha_rad) - (1.0 + k) * D_m

    def jacobians(self, R_wb, p_w, alpha_rad, D_m: float):
        """Jacobians of :meth:`residual` w.r.t. each pose ``[dtheta, dp]`` ``(N, 6)`` and ``k`` (scalar)."""
        q = self.points(R_wb, p_w)
        d = np.diff(q, axis=0)
        nrm = np.linalg.norm(d, axis=1)
        u = np.where(nrm[:, None] > 1e-9, d / np.maximum(nrm, 1e-9)[:, None], 0.0) * self.arc_factor(alpha_rad)[:, None]
        g = np.zeros_like(q)  # dL/dq_i
        g[:-1] -= u
        g[1:] += u
        J_rot = -np.einsum("ni,nij,jk->nk", g, R_wb, skew(self.lever_b))
        J_pos = np.einsum("ni,nij->nj", g, R_wb)
        return np.hstack([J_rot, J_pos]), -D_m


# --- measurements at keyframes ----------------------------------------------------------------------

@dataclass(frozen=True)
class OdometerStream:
    """Odometer samples, as read (knowing nothing of factors).

    Attributes
    ----------
    t_s : (N,) float
        Sample times [s] (shifted by the configured time offset).
    kind : {"speed", "distance"}
        ``"speed"``: ``speed_mps`` holds instantaneous forward speeds (a speed column, or the chosen
        wheels' mean); ``"distance"``: ``distance_m`` holds the cumulative distance at each sample
        (from increments or pulse counts), starting at 0 before the first increment.
    speed_mps : (N,) float or None
    distance_m : (N,) float or None
        Cumulative distance at ``t_s`` (the increment of sample k covers ``(t_s[k-1], t_s[k]]``).
    sigma : float
        1-sigma of one sample: speed [m/s] or cumulative distance [m] (quantisation included).
    source : str
        Column(s) the stream came from (``speed_mps``, ``wheels rl, rr``, ``pulses``, ``distance_m``).
    wheels_mps : (N, 4) float or None
        Per-wheel speeds ``fl, fr, rl, rr`` (NaN where absent), when the file has them.
    metres_per_pulse : float or None
    corr_time_s : float
        Correlation time of the sample errors (a filtered CAN speed) [s]; 0: white.
    """

    t_s: np.ndarray
    kind: str
    speed_mps: np.ndarray | None
    distance_m: np.ndarray | None
    sigma: float
    source: str = ""
    wheels_mps: np.ndarray | None = None
    metres_per_pulse: float | None = None
    corr_time_s: float = 0.0

    def __len__(self) -> int:
        return len(self.t_s)

    def speeds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(t_s, speed_mps)``: sample speeds (increments over their intervals for distance data)."""
        if self.kind == "speed":
            return self.t_s, self.speed_mps
        d = np.diff(self.distance_m)
        dt = np.diff(self.t_s)
        return self.t_s[1:], d / dt

    def select(self, mask) -> OdometerStream:
        """Samples where ``mask`` holds (for distance data the cumulative values are kept)."""
        def s(a):
            return None if a is None else a[mask]
        return OdometerStream(self.t_s[mask], self.kind, s(self.speed_mps), s(self.distance_m), self.sigma,
                              self.source, s(self.wheels_mps), self.metres_per_pulse, self.corr_time_s)

    def distance_at(self, t_s) -> np.ndarray:
        """Cumulative distance interpolated at times ``t_s`` [m] (distance data only; NaN outside)."""
        if self.kind != "distance":
            raise ValueError("distance_at needs a distance or pulse odometer")
        return np.interp(t_s, self.t_s, self.distance_m, left=np.nan, right=np.nan)


@dataclass(frozen=True)
class KeyframeSpeeds:
    """Odometer speed at keyframe times (see :func:`keyframe_speeds`).

    Attributes
    ----------
    kf : (M,) int
        Keyframe indices with a measurement.
    speed_mps, sigma_mps : (M,) float
        Speed at the keyframe time and its 1-sigma [m/s].
    n_samples : (M,) int
        Samples used.
    """

    kf: np.ndarray
    speed_mps: np.ndarray
    sigma_mps: np.ndarray
    n_samples: np.ndarray


def _windows(t_kf: np.ndarray) -> np.ndarray:
    """Window bounds ``(K, 2)``: from the midpoint to the previous keyframe to the midpoint to the next."""
    mid = 0.5 * (t_kf[1:] + t_kf[:-1])
    lo = np.concatenate([[t_kf[0] - (mid[0] - t_kf[0]) if len(mid) else t_kf[0] - 0.5], mid])
    hi = np.concatenate([mid, [t_kf[-1] + (t_kf[-1] - mid[-1]) if len(mid) else t_kf[-1] + 0.5]])
    return np.column_stack([lo, hi])


def _poly_value_and_variance(tau, y, deg: int, which: int):
    """Least-squares polynomial of degree ``deg`` in ``tau``: coefficient ``which`` and its variance factor."""
    X = np.vander(tau, deg + 1, increasing=True)
    XtX = X.T @ X
    try:
        inv = np.linalg.inv(XtX)
    except np.linalg.LinAlgError:
        return np.nan, np.inf
    coef = inv @ (X.T @ y)
    return float(coef[which]), float(inv[which, which])


def keyframe_speeds(stream: OdometerStream, t_kf: np.ndarray, method: str = "window", min_samples: int = 3,
                    group_s: float | None = None) -> KeyframeSpeeds:
    """Odometer speed at each keyframe time, with the 1-sigma that implies.

    ``"window"`` (default): every sample belongs to its nearest keyframe; the samples of a keyframe's
    window (at most half an interval on either side) are fitted by least squares and the fit is
    evaluated at the keyframe time: a quadratic in time for speeds, a cubic for the cumulative
    distance (whose derivative is the speed), so a constant jerk leaves no bias, and an asymmetric
    window none either.  The variance is the exact least-squares variance for white sample errors
    of ``stream.sigma``; all samples are used once and the keyframe measurements are independent.
    Lower degrees are used when a window holds few samples.  When the sample errors are correlated
    over ``stream.corr_time_s = tau`` (a filtered CAN speed) the variance is inflated by the
    effective sample size, ``n / n_eff`` with ``n_eff = clip(W / tau, 1, n)`` over a window of length
    ``W``, and by ``max(1, tau / W)`` for the correlation between neighbouring windows.

    ``group_s`` (keyframes denser than the samples, e.g. 10 Hz keyframes and a 10 Hz odometer: a
    keyframe's own window would hold fewer than ``min_samples``): the samples are grouped on a fixed
    grid of absolute time, ``floor(t / group_s)`` -- the same groups in every window of a stream --
    and each group's fit is evaluated at the keyframe nearest its samples' mean time (inside them), so
    only some keyframes get a speed, every sample is still used once and the measurements stay
    independent.

    ``"interpolate"``: the speed linearly interpolated between the two samples around the keyframe
    (distance data: the increment straddling it), sigma of one sample; ignores the other samples.

    Returns
    -------
    KeyframeSpeeds
    """
    t, K = stream.t_s, len(t_kf)
    if method == "interpolate":
        ts, vs = stream.speeds()
        j = np.searchsorted(ts, t_kf)
        ok = (j > 0) & (j < len(ts))
        kf = np.flatnonzero(ok)
        j = j[ok]
        if stream.kind == "speed":
            w = (t_kf[kf] - ts[j - 1]) / (ts[j] - ts[j - 1])
            v = vs[j - 1] + w * (vs[j] - vs[j - 1])
            sig = np.full(len(kf), stream.sigma)
        else:
            v = vs[j]
            sig = np.full(len(kf), np.sqrt(2.0) * stream.sigma / np.diff(stream.t_s)[j])
        gap = (ts[j] - ts[j - 1]) if len(j) else np.empty(0)
        keep = gap <= 5.0 * np.median(np.diff(ts)) if len(ts) > 1 else np.ones(len(j), bool)
        return KeyframeSpeeds(kf[keep], v[keep], sig[keep], np.full(int(keep.sum()), 2))
    if method != "window":
        raise ValueError(f"unknown keyframe speed method {method!r}; use 'window' or 'interpolate'")
    y_all = stream.speed_mps if stream.kind == "speed" else stream.distance_m
    need = min_samples + (1 if stream.kind == "distance" else 0)

    def fit(a: int, b: int, t_eval: float):
        """Value and 1-sigma of the fit over samples ``a..b-1`` at ``t_eval`` (None: not usable)."""
        if stream.kind == "distance":
            a = max(a - 1, 0)  # the cumulative value at the start of the window's first increment
        m = b - a
        if m < need:
            return None
        tau = t[a:b] - t_eval
        span = float(tau[-1] - tau[0])
        if span <= 0 or tau[0] > 0 or tau[-1] < 0:
            return None  # the keyframe must lie inside its samples (no extrapolation)
        scale = max(span, 1e-6)
        x = tau / scale
        if stream.kind == "speed":
            deg = 2 if m >= 5 else 1
            val, var = _poly_value_and_variance(x, y_all[a:b], deg, 0)
            sig = stream.sigma * np.sqrt(var)
        else:
            deg = 3 if m >= 6 else 2
            val, var = _poly_value_and_variance(x, y_all[a:b], deg, 1)
            val /= scale
            sig = stream.sigma * np.sqrt(var) / scale
        if stream.corr_time_s > 0:
            n_eff = float(np.clip(span / stream.corr_time_s, 1.0, m))
            sig *= np.sqrt(m / n_eff * max(1.0, stream.corr_time_s / max(span, 1e-9)))
        if not np.isfinite(val) or not np.isfinite(sig):
            return None
        return val, sig, m

    kf, v, sg, n = [], [], [], []
    if group_s is not None and len(t) and K:
        g = np.floor(t / float(group_s)).astype(np.int64)
        _, first = np.unique(g, return_index=True)
        last = np.concatenate([first[1:], [len(t)]])
        used = set()
        for a, b in zip(first, last, strict=True):
            lo, hi = int(np.searchsorted(t_kf, t[a], side="left")), int(np.searchsorted(t_kf, t[b - 1], side="right"))
            if hi <= lo:
                continue  # no keyframe inside the group's samples
            c = float(np.mean(t[a:b]))
            i = lo + int(np.argmin(np.abs(t_kf[lo:hi] - c)))
            r = None if i in used else fit(int(a), int(b), float(t_kf[i]))
            if r is not None:
                used.add(i)
                kf.append(i)
                v.append(r[0])
                sg.append(r[1])
                n.append(r[2])
        order = np.argsort(kf, kind="stable")
        return KeyframeSpeeds(np.array(kf, int)[order], np.array(v, float)[order], np.array(sg, float)[order],
                              np.array(n, int)[order])
    bounds = _windows(t_kf)
    i0 = np.searchsorted(t, bounds[:, 0], side="right")
    i1 = np.searchsorted(t, bounds[:, 1], side="right")
    for i in range(K):
        r = fit(int(i0[i]), int(i1[i]), float(t_kf[i]))
        if r is not None:
            kf.append(i)
            v.append(r[0])
            sg.append(r[1])
            n.append(r[2])
    return KeyframeSpeeds(np.array(kf, int), np.array(v, float), np.array(sg, float), np.array(n, int))
