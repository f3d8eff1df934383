"""GNSS gross errors caught before the solve: the track against the dataset origin, its own velocities,
the gyro, and itself.

A robust kernel bounds the pull of a bad epoch on a solution that starts near the truth; it cannot undo a
start that the bad epochs chose.  Measured on the 600 s demo drive: with the longitude sign flipped for
the whole file, the solver converges to a mirrored world (4 100 km off, exit 0, 1.4 m sigma); with 30 %
of the epochs moved 1 km north, LM follows them to 6.6 m RMS while the clean run gives 0.88 m.  Each of
these is plain before any graph exists, so this module looks first:

1. **Conventions** (whole file): positions far from the origin declared in ``dataset.yaml``; position
   differences that disagree with the receiver's own velocities; a track that turns the other way than
   the gyro says (a mirror image).  Each is tested against the usual slips -- longitude or latitude sign
   flipped, latitude and longitude swapped -- and the run stops with a :class:`~fgnav.errors.DataError`
   that names the one that explains the data.
2. **Epochs** (per row): every epoch is checked against its neighbours in time (each pair's displacement
   against what their velocities, or a speed bound, allow).  An epoch inconsistent with most of its
   neighbours is rejected before the solve and listed; a part of the file that jumps away and stays
   there is either explained by a slip (and the run stops naming the first line) or, when it is a small
   minority, rejected like single outliers.

Everything here is vectorised numpy over the epochs (the screening of the 10 min demo drive takes
10-40 ms; the time of every run is in ``summary.json``, ``integrity.elapsed_s``).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..earth import LocalFrame
from ..errors import DataError
from ..masks import true_runs
from ..options import IntegrityOptions
from ..recording import GnssStream, ImuStream

#: the usual slips, as functions of (lat, lon) -> (lat, lon)
SLIPS = {
    "the longitude sign is flipped": lambda la, lo: (la, -lo),
    "the latitude sign is flipped": lambda la, lo: (-la, lo),
    "latitude and longitude are swapped": lambda la, lo: (lo, la),
}


@dataclass
class ScreeningOptions:
    """Thresholds of the screening.  The two a user sets are :class:`fgnav.options.IntegrityOptions`
    fields, whose defaults these are; the others are the method's own."""

    #: positions further than this from the declared origin are implausible [m]
    max_origin_distance_m: float = IntegrityOptions.model_fields["max_origin_distance_m"].default
    #: speed bound when the file has no velocities [m/s]
    max_speed_mps: float = IntegrityOptions.model_fields["max_speed_mps"].default
    #: jerk bound of the vehicle [m/s^3]: the mean of two epochs' velocities predicts their
    #: displacement to within ``jerk dt^3 / 12`` (the trapezoid rule's error)
    max_jerk_mps3: float = 2.0
    #: with velocities, only epoch pairs at most this far apart vote [s] (beyond, the jerk slack
    #: hides offsets of tens of metres)
    max_pair_dt_s: float = 3.0
    #: neighbours on each side an epoch is checked against
    neighbours: int = 5
    #: an epoch consistent with fewer than this share of its neighbours is an outlier
    min_consistent_share: float = 0.5
    #: a consistent block of more than this share of epochs away from the main one stops the run
    max_minority_share: float = 0.05


@dataclass
class ScreeningReport:
    """What the screening did: epochs rejected (index into the input stream, time, file line, reason)."""

    rejected: list[dict] = field(default_factory=list)
    checks: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0

    @property
    def n_rejected(self) -> int:
        return len(self.rejected)


def _positions_m(g: GnssStream) -> np.ndarray:
    """The fixes in the working frame of their median fix (ENU axes there) [m], (N, 3)."""
    frame = LocalFrame(float(np.median(g.lat_deg)), float(np.median(g.lon_deg)), float(np.median(g.h_m)))
    return frame.geodetic_to_w(g.lat_deg, g.lon_deg, g.h_m)


def _origin_distance_m(lat, lon, lat0, lon0) -> np.ndarray:
    """Great-circle distance of each point from the origin [m] (haversine)."""
    p1, p2 = np.radians(lat0), np.radians(lat)
    dl = np.radians(lon - lon0)
    a = np.sin((p2 - p1) / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    return 2 * 6371000.0 * np.arcsin(np.sqrt(np.clip(a, 0.0, 1.0)))


def _line(index, lines) -> int | None:
    return None if lines is None else int(lines[index])


def check_origin(g: GnssStream, lat0: float, lon0: float, path, lines=None, opt: ScreeningOptions | None = None) -> str | None:
    """Stop when the fixes are far from the declared origin; name the slip that would bring them back."""
    opt = opt or ScreeningOptions()
    d = _origin_distance_m(g.lat_deg, g.lon_deg, lat0, lon0)
    med = float(np.median(d))
    if med <= opt.max_origin_distance_m:
        return f"fixes within {med / 1e3:.1f} km (median) of the declared origin"
    for slip, fn in SLIPS.items():
        la, lo = fn(g.lat_deg, g.lon_deg)
        if np.all(np.abs(la) <= 90) and float(np.median(_origin_distance_m(la, lo, lat0, lon0))) <= opt.max_origin_distance_m:
            raise DataError(path, f"the fixes are {med / 1e3:.0f} km from the origin declared in dataset.yaml "
                                  f"({lat0:.5f}, {lon0:.5f}); {slip} in the whole file? (with that undone they are "
                                  f"{np.median(_origin_distance_m(la, lo, lat0, lon0)) / 1e3:.1f} km from it)",
                            field="lat_deg/lon_deg")
    raise DataError(path, f"the fixes are {med / 1e3:.0f} km from the origin declared in dataset.yaml "
                          f"({lat0:.5f}, {lon0:.5f}): check the origin, or the file's coordinates", field="lat_deg/lon_deg")


def _velocity_agreement(p, t, v):
    """Share of epoch pairs whose position difference has the sign of the mean of their velocities, per
    horizontal axis, and crossed (east displacement against north velocity and the reverse).

    Returns ``(east, north, east_on_vn, north_on_ve, n)``: about 1, 1, 0.5, 0.5 for a consistent file.
    Signs, not a regression: a share is not moved by gross errors in a minority of the epochs.  Only
    pairs whose predicted displacement on the axis is above 1 m count.
    """
    dt = np.diff(t)
    ok = (dt > 0) & (dt <= 2.0) & np.all(np.isfinite(v[:-1, :2]), axis=1) & np.all(np.isfinite(v[1:, :2]), axis=1)
    dp = np.diff(p[:, :2], axis=0)[ok]
    dv = (0.5 * (v[:-1, :2] + v[1:, :2]) * dt[:, None])[ok]

    def share(a, b):
        m = np.abs(b) > 1.0
        return (float(np.mean(np.sign(a[m]) == np.sign(b[m]))), int(m.sum())) if m.sum() >= 10 else (np.nan, 0)

    (se, ne), (sn, nn), (sen, _), (sne, _) = (share(dp[:, 0], dv[:, 0]), share(dp[:, 1], dv[:, 1]),
                                               share(dp[:, 0], dv[:, 1]), share(dp[:, 1], dv[:, 0]))
    if ne + nn < 20:
        return None
    return se, sn, sen, sne, ne + nn


def check_velocities(g: GnssStream, path) -> str | None:
    """Stop when the track's own displacements disagree with the receiver's velocities in sign or axes."""
    if g.vel_enu_mps is None:
        return None
    res = _velocity_agreement(_positions_m(g), g.t_s, g.vel_enu_mps)
    if res is None:
        return None
    se, sn, sen, sne, n = res
    good = lambda x: not np.isfinite(x) or x > 0.6  # noqa: E731
    bad = lambda x: np.isfinite(x) and x < 0.4  # noqa: E731
    if good(se) and good(sn):
        return f"position differences agree with the velocities in sign ({100 * np.nanmin([se, sn]):.0f} % of {n} pairs)"
    if not (bad(se) or bad(sn)):
        return None  # part of the file only: the epoch screening finds where it starts
    guess = "check the velocity columns' axes and signs"
    if bad(se) and good(sn) and not (np.isfinite(sen) and sen > 0.6 and np.isfinite(sne) and sne > 0.6):
        guess = "the longitude sign is flipped in the whole file?"
    elif bad(sn) and good(se) and not (np.isfinite(sen) and sen > 0.6 and np.isfinite(sne) and sne > 0.6):
        guess = "the latitude sign is flipped in the whole file?"
    elif np.isfinite(sen) and np.isfinite(sne) and (sen > 0.6 or sen < 0.4) and (sne > 0.6 or sne < 0.4):
        guess = "latitude and longitude are swapped in the whole file (or the velocity columns ve_mps and vn_mps)?"
    raise DataError(path, f"the fixes move against the file's own velocities (east displacement has the east "
                          f"velocity's sign in {100 * se:.0f} % of the epoch pairs, north in {100 * sn:.0f} %; about "
                          f"100 % expected): {guess}", field="lat_deg/lon_deg")


def check_turns(g: GnssStream, imu: ImuStream | None, path) -> str | None:
    """Stop when the GNSS track turns the opposite way to the gyro: the track is a mirror image.

    The course comes from the velocities (or the position differences) where the horizontal speed is
    above 3 m/s; the turn of the body about its mean "up" (the direction of the mean specific force,
    which for a land vehicle is gravity's) is the gyro integrated over the same epoch pair.  A mirror
    (a sign flip of latitude or longitude, or the two swapped) changes the sign of every turn.
    """
    if imu is None or len(g) < 20 or len(imu) < 100:
        return None
    p = _positions_m(g)
    t = g.t_s
    if g.vel_enu_mps is not None and np.all(np.isfinite(g.vel_enu_mps[:, :2])):
        v = g.vel_enu_mps[:, :2]
    else:
        v = np.gradient(p[:, :2], t, axis=0)
    course = np.arctan2(v[:, 0], v[:, 1])  # clockwise from north
    fast = np.hypot(v[:, 0], v[:, 1]) > 3.0
    dt = np.diff(t)
    pair = fast[:-1] & fast[1:] & (dt > 0) & (dt <= 2.0)
    d_course = (np.diff(course) + np.pi) % (2 * np.pi) - np.pi
    # gyro turn about the mean up over each pair: cumulative integral interpolated at the GNSS epochs
    up_b = np.mean(imu.accel_mps2, axis=0)
    norm = np.linalg.norm(up_b)
    if norm < 1.0:
        return None
    yaw_rate = imu.gyro_radps @ (up_b / norm)
    cum = np.concatenate([[0.0], np.cumsum(yaw_rate[1:] * imu.dt_s[1:])])
    th = np.interp(t, imu.t_s, cum)
    d_gyro = np.diff(th)
    turning = pair & (np.abs(d_gyro) > np.radians(1.0) * dt) & (t[1:] <= imu.t_s[-1]) & (t[:-1] >= imu.t_s[0])
    a, b = -d_course[turning], d_gyro[turning]  # counter-clockwise turn from GNSS, and from the gyro
    if len(a) < 10 or np.degrees(np.sum(np.abs(b))) < 90.0:
        return None
    slope = float(np.sum(a * b) / np.sum(b * b))
    corr = float(np.corrcoef(a, b)[0, 1])
    if slope < -0.5 and corr < -0.5:
        raise DataError(path, f"the GNSS track turns the opposite way to the gyro over {len(a)} turning epoch pairs "
                              f"(slope {slope:.2f}, correlation {corr:.2f}; +1 expected): the track is a mirror image -- "
                              "a longitude or latitude sign flipped, or latitude and longitude swapped? "
                              "(or an IMU axis convention other than the one declared)", field="lat_deg/lon_deg")
    if slope > 0.5 and corr > 0.5:
        return f"track turns agree with the gyro (slope {slope:.2f}, correlation {corr:.2f}, {len(a)} pairs)"
    return f"track turns against the gyro inconclusive (slope {slope:.2f}, correlation {corr:.2f}, {len(a)} pairs)"


def _trapezoid_slack_m(dt_s, opt: ScreeningOptions):
    """Largest error [m] of the displacement the mean of two epochs' velocities predicts over ``dt_s``: the
    trapezoid rule's ``jerk dt^3 / 12`` at the vehicle's jerk bound."""
    return opt.max_jerk_mps3 * dt_s ** 3 / 12.0


def _pair_consistency(p, t, sig, v, sig_v, k: int, opt: ScreeningOptions):
    """``ok[i, m]``: epoch i consistent with epoch i+m+1 (m < k); ``valid[i, m]`` where that pair exists."""
    N = len(t)
    ok = np.zeros((N, k), bool)
    valid = np.zeros((N, k), bool)
    for m in range(1, k + 1):
        i = np.arange(N - m)
        j = i + m
        dt = t[j] - t[i]
        dp = p[j] - p[i]
        var = sig[i] ** 2 + sig[j] ** 2
        if v is not None:
            vv = 0.5 * (v[i] + v[j])
            fin = np.isfinite(vv)
            pred = np.where(fin, vv * dt[:, None], 0.0)
            sv2 = np.where(fin, (0.5 * (sig_v[i] + sig_v[j]) * dt[:, None]) ** 2, 0.0)
            slack = np.where(fin, _trapezoid_slack_m(dt[:, None], opt), opt.max_speed_mps * dt[:, None])
            miss = np.abs(dp - pred) - slack
            thr = 4.0 * np.sqrt(var + sv2) + 3.0
            good = np.all(miss <= thr, axis=1)
            informative = ~np.all(fin, axis=1) | (dt <= opt.max_pair_dt_s)
        else:
            d = np.linalg.norm(dp[:, :2], axis=1)
            good = d <= opt.max_speed_mps * dt + 4.0 * np.sqrt(var[:, 0] + var[:, 1]) + 3.0
            good &= np.abs(dp[:, 2]) <= 0.5 * opt.max_speed_mps * dt + 4.0 * np.sqrt(var[:, 2]) + 3.0
            informative = np.ones(len(i), bool)
        ok[i, m - 1] = good
        valid[i, m - 1] = informative
    return ok, valid


def screen_epochs(g: GnssStream, path, lines=None, opt: ScreeningOptions | None = None) -> tuple[np.ndarray, list[dict]]:
    """Epochs to keep (bool mask) and the rejected ones with reasons; stops on a persistent jump that a slip explains."""
    opt = opt or ScreeningOptions()
    N = len(g)
    keep = np.ones(N, bool)
    if N < 3:
        return keep, []
    p = _positions_m(g)
    sig = np.nan_to_num(g.sigma_enu_m, nan=10.0)
    v = g.vel_enu_mps
    sig_v = None
    if v is not None:
        sig_v = np.nan_to_num(g.sigma_vel_enu_mps, nan=1.0) if g.sigma_vel_enu_mps is not None else np.full_like(v, 0.5)
    k = min(opt.neighbours, N - 1)
    scale = scatter_factor(p, g.t_s, sig, v, sig_v, opt)
    if np.any(scale > 3.0):  # stated sigmas far too small: judge consistency on the measured scatter instead
        f = np.where(scale > 3.0, scale, 1.0)
        sig, sig_v = sig * f, None if sig_v is None else sig_v * f
    ok, valid = _pair_consistency(p, g.t_s, sig, v, sig_v, k, opt)
    inlier = np.ones(N, bool)
    for _ in range(2):  # second pass: votes of inliers only, so an outlier's neighbours are not blamed for it
        share, votes_ok, votes_n = _votes(ok, valid, inlier, k)
        # an epoch with no neighbour close enough in time to vote (fixes 10 s or more apart) is kept:
        # no evidence is not evidence against it (every epoch of a car-s1 drive thinned to one fix in
        # ten was rejected before this)
        inlier = (share >= opt.min_consistent_share) | (votes_n == 0)
    outliers = np.flatnonzero(~inlier)
    rejected = [_rejection(g, int(i), lines, f"inconsistent with {votes_n[i] - votes_ok[i]:.0f} of its "
                                             f"{votes_n[i]:.0f} neighbours in time") for i in outliers]
    # persistent jumps: consecutive inliers that disagree split the inliers into blocks; the main track
    # chains the blocks that continue it, the others are displaced
    idx = np.flatnonzero(inlier)
    if len(idx) >= 2:
        sub = lambda a: None if a is None else a[idx]  # noqa: E731
        ok1, _ = _pair_consistency(p[idx], g.t_s[idx], sig[idx], sub(v), sub(sig_v), 1, opt)
        breaks = np.flatnonzero(~ok1[:-1, 0]) + 1
        starts = np.concatenate([[0], breaks])
        ends = np.concatenate([breaks, [len(idx)]])
        if len(starts) > 1:
            on_track = _chain(p[idx], g.t_s[idx], sig[idx], sub(v), sub(sig_v), starts, ends, opt)
            _check_blocks(g, idx, starts, ends, on_track, path, lines, opt)
            for b in np.flatnonzero(~on_track):
                for i in idx[starts[b]:ends[b]]:
                    inlier[i] = False
                    rejected.append(_rejection(g, int(i), lines, "in a stretch displaced from the rest of the track"))
    rejected.sort(key=lambda r: r["t_s"])
    return inlier, rejected


def _votes(ok, valid, inlier, k):
    """Share of consistent pairs per epoch among its pairs with inlier partners, both directions in time."""
    N = len(inlier)
    votes_ok = np.zeros(N)
    votes_n = np.zeros(N)
    for m in range(1, k + 1):
        pair = valid[: N - m, m - 1]
        good = ok[: N - m, m - 1]
        fwd = pair & inlier[m:]  # epoch i, partner i + m
        votes_ok[: N - m] += good & fwd
        votes_n[: N - m] += fwd
        bwd = pair & inlier[: N - m]  # epoch i + m, partner i
        votes_ok[m:] += good & bwd
        votes_n[m:] += bwd
    return votes_ok / np.maximum(votes_n, 1), votes_ok, votes_n


def _chain(p, t, sig, v, sig_v, starts, ends, opt) -> np.ndarray:
    """Blocks on the main track: from the largest block, each next block continues the track if its
    epochs next to the junction are consistent with the track's (forward, then backward in time).

    The junction is judged on up to 3 epochs either side, so that one bad epoch there does not cut the
    track; the track's side takes its epochs from every block already chained, not only from the last
    one.  Measured on a clean simulated drive (car-s1, seed 21): an 8 m fix right after a 5 s outage
    survived the vote at a tie (3 of its 6 neighbours), formed a block of its own, was chained, and
    then was the only epoch the first 157 s of the drive were tested against -- which stopped the run.
    """
    nb = len(starts)
    sizes = ends - starts
    main = int(np.argmax(sizes))
    on = np.zeros(nb, bool)
    on[main] = True

    def consistent(a, b):
        """Most pairs across the junction agree (``a``, ``b``: epoch indices either side)."""
        votes = []
        for i in a:
            for j in b:
                sl = [min(i, j), max(i, j)]
                ok, _ = _pair_consistency(p[sl], t[sl], sig[sl], None if v is None else v[sl],
                                          None if sig_v is None else sig_v[sl], 1, opt)
                votes.append(bool(ok[0, 0]))
        return np.mean(votes) >= 0.5

    track = list(range(starts[main], ends[main]))  # epochs on the track, in time order
    for b in range(main + 1, nb):
        if consistent(track[-3:], range(starts[b], min(starts[b] + 3, ends[b]))):
            on[b] = True
            track.extend(range(starts[b], ends[b]))
    track = list(range(starts[main], ends[main]))
    for b in range(main - 1, -1, -1):  # backwards: the block's end against the track's start
        if consistent(range(max(ends[b] - 3, starts[b]), ends[b]), track[:3]):
            on[b] = True
            track[:0] = range(starts[b], ends[b])
    return on


def scatter_factor(p, t, sig, v, sig_v, opt: ScreeningOptions) -> np.ndarray:
    """Robust scatter of consecutive epochs' misfit over its stated sigma, per axis e, n, u (about 1, or
    less when the errors are correlated in time; 40 on an axis whose stated sigma is 40x too small)."""
    dt = np.diff(t)
    ok = (dt > 0) & (dt <= 2.0)
    if ok.sum() < 10:
        return np.ones(3)
    var = (sig[:-1] ** 2 + sig[1:] ** 2)[ok]
    dp = np.diff(p, axis=0)[ok]
    if v is not None and np.all(np.isfinite(v)):
        dp = dp - (0.5 * (v[:-1] + v[1:]) * dt[:, None])[ok]
        var = var + ((0.5 * (sig_v[:-1] + sig_v[1:]) * dt[:, None]) ** 2)[ok]
    elif len(p) > 3:  # second differences without velocities
        ok2 = ok[1:] & ok[:-1]
        dp = np.diff(p, 2, axis=0)[ok2]
        var = (sig[:-2] ** 2 + 4 * sig[1:-1] ** 2 + sig[2:] ** 2)[ok2]
    r = np.abs(dp) / np.sqrt(var)
    # the lower quartile, not the median: with 30 % of the epochs gross errors, half the consecutive
    # pairs hold one; 0.3186 is the lower quartile of |N(0, 1)|
    return np.percentile(r, 25, axis=0) / 0.3186


def _rejection(g, i, lines, reason) -> dict:
    return {"t_s": float(g.t_s[i]), "line": _line(i, lines), "reason": reason}


def _travel_bound_m(g: GnssStream, i: int, j: int, opt: ScreeningOptions) -> float:
    """Largest horizontal distance the vehicle can cover between epochs ``i`` and ``j`` [m]: their mean
    speed (or the speed bound without velocities) over the time between them."""
    dt = abs(float(g.t_s[j] - g.t_s[i]))
    v = g.vel_enu_mps
    if v is not None and np.all(np.isfinite(v[[i, j], :2])):
        return float(np.hypot(*(0.5 * (v[i, :2] + v[j, :2])))) * dt + _trapezoid_slack_m(dt, opt)
    return opt.max_speed_mps * dt


def _check_blocks(g, idx, starts, ends, on_track, path, lines, opt):
    """A block away from the main track: a slip (stop, naming it), a large minority (stop), or outliers."""
    N = len(g)
    for b in range(len(starts)):
        if on_track[b]:
            continue
        n_b = ends[b] - starts[b]
        if n_b / N <= opt.max_minority_share:
            continue
        first = idx[starts[b]]
        # is the block the main track with a slip? test the slips on the block's epoch at the junction
        # (its first, or its last when it opens the file) against the track's epoch next to it in time
        blk, prev = (first, idx[starts[b] - 1]) if starts[b] > 0 else (idx[ends[b] - 1], idx[ends[b]])
        lat0, lon0 = float(g.lat_deg[prev]), float(g.lon_deg[prev])
        jump = float(_origin_distance_m(np.array([g.lat_deg[blk]]), np.array([g.lon_deg[blk]]), lat0, lon0)[0])
        jump -= _travel_bound_m(g, blk, prev, opt)  # what the motion between the two epochs explains
        if jump < 1.0e3:  # a slip moves fixes by far more (except within 1 km of the equator or meridian 0)
            continue
        where = f"from line {_line(first, lines)} on" if lines is not None else f"from t = {g.t_s[first]:.3f} s on"
        last = idx[ends[b] - 1]
        for slip, fn in SLIPS.items():
            la, lo = fn(np.array([g.lat_deg[blk]]), np.array([g.lon_deg[blk]]))
            if abs(la[0]) <= 90 and _origin_distance_m(la, lo, lat0, lon0)[0] < max(200.0, 0.1 * jump):
                raise DataError(path, f"{slip} {where} (a jump of {jump / 1e3:.1f} km at t = {g.t_s[first]:.3f} s, "
                                      f"{n_b} epochs up to t = {g.t_s[last]:.3f} s)?", line=_line(first, lines),
                                field="lat_deg/lon_deg")
        if n_b / N > 0.2:
            raise DataError(path, f"the track jumps by {jump / 1e3:.3f} km {where} (t = {g.t_s[first]:.3f} s) and stays "
                                  f"there for {n_b} epochs ({100 * n_b / N:.0f} % of the file): the two parts cannot both "
                                  "be right; check the file", line=_line(first, lines), field="lat_deg/lon_deg")


def _explain_by_slip(g: GnssStream, bad: np.ndarray, path, lines, opt: ScreeningOptions) -> None:
    """Many epochs rejected: stop if undoing a slip on them makes them consistent (naming where it starts)."""
    for slip, fn in SLIPS.items():
        la, lo = fn(g.lat_deg[bad], g.lon_deg[bad])
        if np.any(np.abs(la) > 90):
            continue
        lat, lon = g.lat_deg.copy(), g.lon_deg.copy()
        lat[bad], lon[bad] = la, lo
        g2 = replace(g, lat_deg=lat, lon_deg=lon)
        keep2, _ = screen_epochs(g2, path, lines, opt)
        if np.mean(~keep2) <= opt.max_minority_share:
            ib = np.flatnonzero(bad)
            first, last = int(ib[0]), int(ib[-1])
            span = "in the whole file" if len(ib) >= 0.95 * len(g) else (
                f"from line {_line(first, lines)} on" if lines is not None else f"from t = {g.t_s[first]:.3f} s on")
            raise DataError(path, f"{slip} {span}? ({len(ib)} epochs from t = {g.t_s[first]:.3f} s to "
                                  f"{g.t_s[last]:.3f} s disagree with their neighbours and agree once that is undone)",
                            line=None if span == "in the whole file" else _line(first, lines), field="lat_deg/lon_deg")


def screen(g: GnssStream, imu: ImuStream | None, path, origin_latlon=None, lines=None,
           opt: ScreeningOptions | None = None) -> tuple[np.ndarray, ScreeningReport]:
    """All checks in order; returns the mask of epochs to keep and the report (raises on a slip).

    ``lines`` are the file line numbers of the epochs (for messages), ``origin_latlon`` the origin
    declared in ``dataset.yaml`` (None when the origin is the first fix).
    """
    opt = opt or ScreeningOptions()
    rep = ScreeningReport()
    if origin_latlon is not None:
        rep.checks.append(check_origin(g, origin_latlon[0], origin_latlon[1], path, lines, opt))
    msg = check_velocities(g, path)  # whole-file slips first: sign shares are not moved by a minority of gross errors
    if msg:
        rep.checks.append(msg)
    keep, rejected = screen_epochs(g, path, lines, opt)
    share_bad = float(np.mean(~keep)) if len(keep) else 0.0
    if share_bad > 0.2:
        _explain_by_slip(g, ~keep, path, lines, opt)
    for a, b in (r for r in true_runs(~keep) if r[1] - r[0] >= 10):  # a long rejected stretch: a slip from a line on?
        stretch = np.zeros(len(keep), bool)
        stretch[a:b] = True
        _explain_by_slip(g, stretch, path, lines, opt)
        if share_bad > 0.5:
            raise DataError(path, f"{100 * share_bad:.0f} % of the GNSS epochs disagree with their neighbours in time "
                                  "(position jumps their velocities or a speed bound cannot explain): the track cannot "
                                  "be trusted; check the file", field="lat_deg/lon_deg")
    kept = g.select(keep)
    msg = check_turns(kept, imu, path)
    if msg:
        rep.checks.append(msg)
    rep.rejected = rejected
    rep.checks.append(f"{int((~keep).sum())} of {len(keep)} epochs rejected as gross errors")
    return keep, rep
