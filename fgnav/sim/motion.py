"""Smooth motion profiles: a vehicle's speed, course, path angle and road crossfall as functions of time.

A profile is built from a list of :class:`Segment` s (stop, cruise, speed change, turn, grade
change, any combination at once).  Within a segment every quantity ``x`` that changes by ``delta``
over the duration ``T`` follows a raised-cosine *rate*

    x'(tau) = delta / T * (1 - cos(2 pi tau / T)),    0 <= tau <= T,

so rates start and end at zero with zero slope: accelerations, turn rates and grade rates have no
steps, nor do their first derivatives (jerk, yaw acceleration).  Each quantity is a
:class:`Channel` (initial value + sum of such ramps) that can be evaluated, with its first two time
derivatives, at any times.

Units are SI: seconds, m/s, radians.  The course ``chi`` is the direction of the horizontal
velocity, clockwise from north (like ``heading_deg``); the path angle ``gamma`` is the angle of the
velocity above the local horizontal (the road grade angle, ``tan(gamma) = grade``); the crossfall
is a roll angle of the road surface (right side down positive, fgnav's roll convention).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TWO_PI = 2.0 * np.pi

#: names of the channels of a :class:`MotionProfile`
CHANNELS = ("speed", "course", "gamma", "crossfall")


@dataclass(frozen=True)
class Ramp:
    """A raised-cosine change of one quantity.

    Attributes
    ----------
    t0_s : float
        Start time [s].
    duration_s : float
        Duration [s], > 0.
    delta : float
        Total change (SI unit of the channel).
    """

    t0_s: float
    duration_s: float
    delta: float


class Channel:
    """A scalar function of time: ``x(t) = x0 + sum_j delta_j * S((t - t0_j) / T_j)``.

    ``S(u) = u - sin(2 pi u) / (2 pi)`` on ``[0, 1]`` (0 before, 1 after) is the integral of the
    raised-cosine rate; ramps may overlap.

    Parameters
    ----------
    x0 : float
        Value before the first ramp.
    ramps : sequence of Ramp
    """

    def __init__(self, x0: float, ramps=()):
        ramps = [r for r in ramps if r.delta != 0.0]
        for r in ramps:
            if not r.duration_s > 0:
                raise ValueError(f"ramp duration must be positive, got {r.duration_s}")
        self.x0 = float(x0)
        self.t0 = np.array([r.t0_s for r in ramps], float)
        self.T = np.array([r.duration_s for r in ramps], float)
        self.delta = np.array([r.delta for r in ramps], float)
        self.t1 = self.t0 + self.T
        order = np.argsort(self.t1, kind="stable")
        self._t1_sorted = self.t1[order]
        self._done = np.concatenate([[0.0], np.cumsum(self.delta[order])])

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value and first two derivatives at times ``t`` (any shape, any order).

        Returns
        -------
        x, dx_dt, d2x_dt2 : ndarray, shape of ``t``
        """
        t = np.asarray(t, float)
        flat = t.ravel()
        order = np.argsort(flat, kind="stable")
        ts = flat[order]
        # completed ramps (t >= t1) contribute their full delta
        x = self.x0 + self._done[np.searchsorted(self._t1_sorted, ts, side="right")]
        dx = np.zeros_like(ts)
        ddx = np.zeros_like(ts)
        # active ramps (t0 < t < t1)
        i0s = np.searchsorted(ts, self.t0, side="right")
        i1s = np.searchsorted(ts, self.t1, side="left")
        for j in np.flatnonzero(i1s > i0s):
            i0, i1 = i0s[j], i1s[j]
            T, d = self.T[j], self.delta[j]
            u = (ts[i0:i1] - self.t0[j]) / T
            s, c = np.sin(TWO_PI * u), np.cos(TWO_PI * u)
            x[i0:i1] += d * (u - s / TWO_PI)
            dx[i0:i1] += d / T * (1.0 - c)
            ddx[i0:i1] += d / T**2 * TWO_PI * s
        out = []
        for a in (x, dx, ddx):
            b = np.empty_like(a)
            b[order] = a
            out.append(b.reshape(t.shape))
        return out[0], out[1], out[2]

@dataclass(frozen=True)
class Segment:
    """One stretch of motion; every change is a raised-cosine ramp over the whole segment.

    Attributes
    ----------
    duration_s : float
        Duration [s].
    dspeed_mps : float
        Change of speed (magnitude of the velocity) [m/s].
    dcourse_deg : float
        Change of course [deg], positive clockwise (a right turn).
    dgamma_deg : float
        Change of path (grade) angle [deg], positive nose up.
    dcrossfall_deg : float
        Change of road crossfall [deg], right side down positive.
    label : str
        What the segment is (for the README), e.g. ``"stop"``, ``"turn"``.
    tag : str
        Optional identifier used by scenarios to place events (outages...) on the segment.
    """

    duration_s: float
    dspeed_mps: float = 0.0
    dcourse_deg: float = 0.0
    dgamma_deg: float = 0.0
    dcrossfall_deg: float = 0.0
    label: str = ""
    tag: str = ""


@dataclass(frozen=True)
class InitialMotion:
    """State of the channels at the start of a profile (SI units except angles in degrees)."""

    speed_mps: float = 0.0
    course_deg: float = 0.0
    gamma_deg: float = 0.0
    crossfall_deg: float = 0.0


@dataclass
class MotionProfile:
    """Speed, course, path angle and crossfall channels built from consecutive segments.

    Parameters
    ----------
    segments : sequence of Segment
        Consecutive segments starting at ``t_start_s``.
    initial : InitialMotion
        Channel values at the start.
    t_start_s : float
        Start time of the first segment [s].

    Attributes
    ----------
    segment_start_s : ndarray
        Start time of every segment [s].
    t_end_s : float
        End of the last segment [s].
    channels : dict of str to Channel
        ``"speed"`` [m/s], ``"course"``, ``"gamma"``, ``"crossfall"`` [rad].
    """

    segments: list
    initial: InitialMotion = field(default_factory=InitialMotion)
    t_start_s: float = 0.0

    def __post_init__(self):
        self.segments = list(self.segments)
        durations = np.array([s.duration_s for s in self.segments], float)
        if len(durations) == 0 or np.any(durations <= 0):
            raise ValueError("a motion profile needs at least one segment, all with positive durations")
        self.segment_start_s = self.t_start_s + np.concatenate([[0.0], np.cumsum(durations)[:-1]])
        self.t_end_s = float(self.t_start_s + durations.sum())
        ramps = {c: [] for c in CHANNELS}
        for t0, s in zip(self.segment_start_s, self.segments, strict=False):
            ramps["speed"].append(Ramp(t0, s.duration_s, s.dspeed_mps))
            ramps["course"].append(Ramp(t0, s.duration_s, np.radians(s.dcourse_deg)))
            ramps["gamma"].append(Ramp(t0, s.duration_s, np.radians(s.dgamma_deg)))
            ramps["crossfall"].append(Ramp(t0, s.duration_s, np.radians(s.dcrossfall_deg)))
        ini = self.initial
        x0 = {
            "speed": ini.speed_mps,
            "course": np.radians(ini.course_deg),
            "gamma": np.radians(ini.gamma_deg),
            "crossfall": np.radians(ini.crossfall_deg),
        }
        self.channels = {c: Channel(x0[c], ramps[c]) for c in CHANNELS}
        # raised-cosine ramps are monotonic, so the speed extremes are at segment boundaries
        v_ends = ini.speed_mps + np.cumsum([s.dspeed_mps for s in self.segments])
        if ini.speed_mps < 0 or np.any(v_ends < -1e-9):
            k = int(np.argmax(v_ends < -1e-9))
            raise ValueError(f"speed becomes negative ({v_ends[k]:.3g} m/s) at the end of segment {k}")
        g_all = np.radians(ini.gamma_deg + np.cumsum([s.dgamma_deg for s in self.segments]))
        if np.any(np.abs(g_all) >= np.pi / 2):
            raise ValueError("path angle must stay within (-90, 90) deg")

    def segment_table(self) -> list[dict]:
        """Segments with their start/end times and channel values at their ends (for reports)."""
        rows = []
        v, chi, gam, cf = (self.initial.speed_mps, self.initial.course_deg, self.initial.gamma_deg,
                           self.initial.crossfall_deg)
        for t0, s in zip(self.segment_start_s, self.segments, strict=False):
            v, chi, gam, cf = v + s.dspeed_mps, chi + s.dcourse_deg, gam + s.dgamma_deg, cf + s.dcrossfall_deg
            rows.append(dict(t0_s=float(t0), t1_s=float(t0 + s.duration_s), label=s.label, tag=s.tag,
                             speed_end_mps=v, dcourse_deg=s.dcourse_deg, course_end_deg=chi % 360.0,
                             grade_end_pct=100.0 * np.tan(np.radians(gam)), crossfall_end_deg=cf))
        return rows
