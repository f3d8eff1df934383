"""Time bases and time alignment for the real-data converters.

- GPS time (GPST) calendar stamps to GPS week / seconds of week;
- UTC (Unix milliseconds) to GPST with the leap-second table;
- sampling statistics (rate, jitter, gaps) and a regular-grid fit of jittery time tags;
- the time-offset estimator: cross-correlation of two signals of the same quantity sampled on
  different clocks (e.g. a gyro's yaw rate against the GNSS course rate), refined with a
  parabolic fit of the correlation peak.

Everything here is in seconds unless a name says otherwise; nothing here knows about frames.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: GPS time origin (1980-01-06 00:00:00 GPST)
GPS_EPOCH = np.datetime64("1980-01-06T00:00:00", "ns")
#: seconds in a GPS week
WEEK_S = 604800.0
#: Unix time (UTC, s) of the GPS epoch
GPS_EPOCH_UNIX_S = 315964800.0

#: GPS - UTC [s] from each UTC date on (IERS Bulletin C); 18 s since 2017-01-01
_LEAP_SECONDS = (
    ("1981-07-01", 1), ("1982-07-01", 2), ("1983-07-01", 3), ("1985-07-01", 4), ("1988-01-01", 5),
    ("1990-01-01", 6), ("1991-01-01", 7), ("1992-07-01", 8), ("1993-07-01", 9), ("1994-07-01", 10),
    ("1996-01-01", 11), ("1997-07-01", 12), ("1999-01-01", 13), ("2006-01-01", 14), ("2009-01-01", 15),
    ("2012-07-01", 16), ("2015-07-01", 17), ("2017-01-01", 18),
)


def gpst_to_week_tow(date, time) -> tuple[np.ndarray, np.ndarray]:
    """GPS-time calendar stamps to GPS week and seconds of week.

    Parameters
    ----------
    date : str or array_like of str
        Dates as RTKLIB writes them, ``YYYY/MM/DD`` (``-`` also accepted).
    time : str or array_like of str
        Times of day ``HH:MM:SS.sss`` (any number of decimals, up to nanoseconds).

    Returns
    -------
    week : (N,) int ndarray
        GPS week number (continuous count from 1980-01-06, no 1024-week rollover).
    tow_s : (N,) float ndarray
        Seconds of week [s], in [0, 604800).

    Notes
    -----
    The stamps are taken as GPS time (no leap seconds are applied): RTKLIB's ``GPST`` column.
    """
    d = np.atleast_1d(np.asarray(date, dtype=str))
    t = np.atleast_1d(np.asarray(time, dtype=str))
    iso = np.char.add(np.char.add(np.char.replace(d, "/", "-"), "T"), t)
    try:
        stamps = iso.astype("datetime64[ns]")
    except ValueError as exc:
        raise ValueError(f"not a GPST date/time stamp: {exc}") from None
    ns = (stamps - GPS_EPOCH).astype(np.int64)
    week_ns = int(WEEK_S) * 1_000_000_000
    week = ns // week_ns
    tow = (ns - week * week_ns).astype(np.float64) * 1e-9
    return week.astype(np.int64), tow


def gps_leap_seconds(unix_s) -> np.ndarray:
    """GPS - UTC [s] at the given UTC instants (Unix seconds); table valid from 1981 on."""
    u = np.asarray(unix_s, dtype=float)
    out = np.zeros(u.shape)
    for date, n in _LEAP_SECONDS:
        t0 = (np.datetime64(date, "s") - np.datetime64("1970-01-01", "s")).astype(np.int64)
        out = np.where(u >= t0, float(n), out)
    return out


def utc_ms_to_gpst_week_tow(unix_ms) -> tuple[np.ndarray, np.ndarray]:
    """UTC Unix time [ms] to GPS week and seconds of week (leap seconds applied)."""
    u = np.asarray(unix_ms, dtype=float) * 1e-3
    gps_s = u - GPS_EPOCH_UNIX_S + gps_leap_seconds(u)
    week = np.floor(gps_s / WEEK_S)
    return week.astype(np.int64), gps_s - week * WEEK_S


# --- sampling ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class SamplingStats:
    """How a time column is sampled.

    Attributes
    ----------
    n : int
        Number of samples.
    duration_s : float
        Last minus first stamp [s].
    mean_rate_hz : float
        ``(n - 1) / duration_s``.
    median_dt_s, min_dt_s, max_dt_s, std_dt_s : float
        Statistics of the sample intervals [s].
    n_gaps : int
        Intervals longer than 1.5 median intervals.
    """

    n: int
    duration_s: float
    mean_rate_hz: float
    median_dt_s: float
    min_dt_s: float
    max_dt_s: float
    std_dt_s: float
    n_gaps: int

    def describe(self) -> str:
        return (
            f"{self.n} samples over {self.duration_s:.3f} s, mean {self.mean_rate_hz:.4f} Hz, interval median "
            f"{self.median_dt_s * 1e3:.3f} ms (min {self.min_dt_s * 1e3:.3f}, max {self.max_dt_s * 1e3:.3f}, "
            f"std {self.std_dt_s * 1e3:.3f} ms), {self.n_gaps} gap(s) > 1.5 intervals"
        )


def sampling_stats(t_s) -> SamplingStats:
    """Rate, jitter and gaps of a time column [s]."""
    t = np.asarray(t_s, dtype=float)
    d = np.diff(t)
    med = float(np.median(d))
    return SamplingStats(
        n=len(t), duration_s=float(t[-1] - t[0]), mean_rate_hz=float((len(t) - 1) / (t[-1] - t[0])),
        median_dt_s=med, min_dt_s=float(d.min()), max_dt_s=float(d.max()), std_dt_s=float(d.std()),
        n_gaps=int(np.sum(d > 1.5 * med)),
    )


def fit_regular_grid(t_s) -> tuple[np.ndarray, float, float]:
    """Least-squares straight line ``t_k = t0 + k * period`` through jittery time tags.

    For a sensor sampled by its own steady clock but time-tagged on arrival (jitter, quantised
    tags), the fitted grid is a better sample time than the tag.  Only meaningful when no sample
    is missing (check :func:`sampling_stats` for gaps first).

    Returns
    -------
    t_fit : (N,) ndarray
        Regular stamps [s].
    period_s : float
        Fitted sample period [s].
    max_residual_s : float
        Largest ``|t_s - t_fit|`` [s].
    """
    t = np.asarray(t_s, dtype=float)
    k = np.arange(len(t), dtype=float)
    A = np.column_stack([np.ones_like(k), k])
    (t0, period), *_ = np.linalg.lstsq(A, t - t[0], rcond=None)
    t_fit = t[0] + t0 + period * k
    return t_fit, float(period), float(np.max(np.abs(t - t_fit)))


def centered_mean(t_s, y, half_width_s: float) -> np.ndarray:
    """Zero-phase moving mean of ``y`` over ``[t - h, t + h]`` at each sample time.

    ``y[k]`` is treated as the mean over ``(t[k-1], t[k]]`` (fgnav's IMU sample convention): the
    running integral is piecewise linear and interpolated at ``t +- h``, so the result has no
    delay.  Used to give an IMU signal the same averaging as a central difference of GNSS
    velocity over ``+-h``.

    Parameters
    ----------
    t_s : (N,) array_like
        Sample times [s], increasing.
    y : (N,) or (N, M) array_like
        Samples (rates or specific forces).
    half_width_s : float
        Half width ``h`` of the window [s].
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    dt = np.empty_like(t)
    dt[1:] = np.diff(t)
    dt[0] = dt[1] if len(t) > 1 else 0.0
    y2 = y.reshape(len(t), -1)
    nan = ~np.isfinite(y2)
    integral = np.vstack([np.zeros((1, y2.shape[1])), np.cumsum(np.where(nan, 0.0, y2) * dt[:, None], axis=0)])
    n_nan = np.vstack([np.zeros((1, y2.shape[1])), np.cumsum(nan, axis=0)])
    tt = np.concatenate([[t[0] - dt[0]], t])
    lo = np.clip(t - half_width_s, tt[0], tt[-1])
    hi = np.clip(t + half_width_s, tt[0], tt[-1])
    # index ranges of the samples touching each window (for the NaN test)
    i_lo = np.searchsorted(tt, lo, side="right") - 1
    i_hi = np.searchsorted(tt, hi, side="left")
    out = np.empty_like(y2)
    for j in range(y2.shape[1]):
        out[:, j] = (np.interp(hi, tt, integral[:, j]) - np.interp(lo, tt, integral[:, j])) / np.maximum(hi - lo, 1e-12)
        touched = n_nan[np.clip(i_hi, 0, len(tt) - 1), j] - n_nan[np.clip(i_lo, 0, len(tt) - 1), j]
        out[touched > 0, j] = np.nan
    return out.reshape(y.shape)


# --- time-offset estimation --------------------------------------------------------------------

@dataclass(frozen=True)
class OffsetEstimate:
    """Result of :func:`estimate_time_offset`.

    Attributes
    ----------
    offset_s : float
        Offset to **add** to the signal's clock to get the reference clock [s]:
        ``t_ref = t_sig + offset_s``.
    correlation : float
        Pearson correlation of the two signals at the offset (negative when ``signed=False`` found
        the best match with one signal inverted).
    n_used : int
        Reference samples that entered the correlation at the offset.
    offsets_s, correlations : ndarray
        The coarse correlation curve (for plots and diagnostics).
    peak_width_s : float
        Width of the correlation peak at half its height [s] (a sharpness indicator).
    """

    offset_s: float
    correlation: float
    n_used: int
    offsets_s: np.ndarray = field(repr=False)
    correlations: np.ndarray = field(repr=False)
    peak_width_s: float = float("nan")


def _corr_at(offset, t_ref, y_ref, t_sig, y_sig, min_samples):
    ts = t_ref - offset
    inside = (ts >= t_sig[0]) & (ts <= t_sig[-1])
    n = int(inside.sum())
    if n < min_samples:
        return np.nan, n
    a = y_ref[inside]
    b = np.interp(ts[inside], t_sig, y_sig)
    a = a - a.mean()
    b = b - b.mean()
    den = np.sqrt(np.dot(a, a) * np.dot(b, b))
    if den == 0:
        return np.nan, n
    return float(np.dot(a, b) / den), n


def estimate_time_offset(
    t_ref,
    y_ref,
    t_sig,
    y_sig,
    search_s: tuple[float, float],
    step_s: float | None = None,
    refine_step_s: float = 1e-3,
    signed: bool = True,
    min_samples: int = 20,
) -> OffsetEstimate:
    """Estimate the clock offset between two signals of the same physical quantity.

    Finds ``offset`` maximising the correlation between ``y_ref(t_ref)`` and
    ``y_sig(t_ref - offset)`` (``y_sig`` linearly interpolated), first on a coarse grid over
    ``search_s``, then by a least-squares parabola through the correlation evaluated on a
    ``refine_step_s`` grid within +-15 % of the peak's width around the coarse peak (re-centred
    once on the parabola's vertex).

    Parameters
    ----------
    t_ref, y_ref : (N,) array_like
        Reference signal on the reference clock [s] (e.g. GNSS course rate at GNSS epochs).
        Samples where ``y_ref`` is NaN are ignored (mask what should not be used with NaN).
    t_sig, y_sig : (M,) array_like
        Signal on its own clock [s], densely sampled (e.g. a gyro axis at 100 Hz), increasing
        times.  Give it the same averaging as the reference (see :func:`centered_mean`).
    search_s : (float, float)
        Range of offsets to search [s].
    step_s : float, optional
        Coarse grid step [s]; default: the median interval of ``t_sig``.
    refine_step_s : float
        Smallest grid step [s] of the parabolic refinement (default 1 ms; the grid has at most
        ~200 points).
    signed : bool
        Maximise the correlation itself (True) or its absolute value (False, when the sign of
        the signal is not known yet).
    min_samples : int
        Least number of overlapping reference samples for an offset to be scored.

    Returns
    -------
    OffsetEstimate
        ``t_ref = t_sig + offset_s``.
    """
    t_ref = np.asarray(t_ref, dtype=float)
    y_ref = np.asarray(y_ref, dtype=float)
    t_sig = np.asarray(t_sig, dtype=float)
    y_sig = np.asarray(y_sig, dtype=float)
    ok = np.isfinite(y_ref) & np.isfinite(t_ref)
    t_ref, y_ref = t_ref[ok], y_ref[ok]
    oks = np.isfinite(y_sig)
    t_sig, y_sig = t_sig[oks], y_sig[oks]
    if len(t_ref) < min_samples or len(t_sig) < 2:
        raise ValueError(f"too few samples to estimate a time offset ({len(t_ref)} reference, {len(t_sig)} signal)")
    lo, hi = float(min(search_s)), float(max(search_s))
    step = float(step_s) if step_s is not None else float(np.median(np.diff(t_sig)))
    grid = np.arange(lo, hi + 0.5 * step, step)
    corr = np.array([_corr_at(d, t_ref, y_ref, t_sig, y_sig, min_samples)[0] for d in grid])
    score = corr if signed else np.abs(corr)
    if not np.isfinite(score).any():
        raise ValueError("the two signals never overlap within the searched offsets")
    k = int(np.nanargmax(score))
    sign = 1.0 if signed or corr[k] >= 0 else -1.0

    # width of the peak at half height (on the coarse curve)
    half = 0.5 * score[k]
    left = k
    while left > 0 and np.isfinite(score[left - 1]) and score[left - 1] > half:
        left -= 1
    right = k
    while right < len(score) - 1 and np.isfinite(score[right + 1]) and score[right + 1] > half:
        right += 1
    width = float((right - left + 1) * step)

    # refinement: least-squares parabola through the correlation on a fine grid around the peak.
    # A window of +-15 % of the peak width (at least +-3 coarse steps) averages out the small
    # wiggles that sample noise and linear interpolation put on the curve at the signal's period.
    half_win = max(3.0 * step, 0.15 * width)
    fine_step = max(refine_step_s, half_win / 100.0)
    best = float(grid[k])
    for _ in range(2):
        fine = np.arange(best - half_win, best + half_win + 0.5 * fine_step, fine_step)
        fc = np.array([_corr_at(d, t_ref, y_ref, t_sig, y_sig, min_samples)[0] for d in fine]) * sign
        ok = np.isfinite(fc)
        if ok.sum() < 5:
            break
        x = fine[ok] - best
        a2, a1, _ = np.polyfit(x, fc[ok], 2)
        if a2 < 0:
            vertex = -a1 / (2.0 * a2)
            new = best + float(np.clip(vertex, -half_win, half_win))
        else:
            new = float(fine[ok][np.argmax(fc[ok])])
        if abs(new - best) < fine_step:
            best = new
            break
        best = new
    c_best, n_best = _corr_at(best, t_ref, y_ref, t_sig, y_sig, min_samples)
    return OffsetEstimate(best, float(c_best), int(n_best), grid, corr, width)


def linear_fit(x, y) -> tuple[float, float, float]:
    """Least-squares ``y = slope * x + intercept``; returns ``(slope, intercept, correlation)``."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    A = np.column_stack([x, np.ones_like(x)])
    (slope, icpt), *_ = np.linalg.lstsq(A, y, rcond=None)
    r = float(np.corrcoef(x, y)[0, 1]) if len(x) > 2 else float("nan")
    return float(slope), float(icpt), r
