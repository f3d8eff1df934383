"""Stationary detection: when is the vehicle standing still?

Used for zero-velocity and heading-hold factors (:mod:`fgnav.graph.zupt_block`) and for levelling in
the alignment.  The IMU alone cannot tell a parked car with its engine running from one cruising at
constant speed on a smooth road, so speed evidence (GNSS speed, odometer) decides where it exists;
the IMU decides only where no speed sensor speaks.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StationaryDetector:
    """Thresholds of the detector.

    Attributes
    ----------
    window_s : float
        Length of the test windows [s].
    max_speed_mps : float
        A speed measurement above this in a window means moving.
    gyro_floor_radps, accel_floor_mps2 : float
        Vibration allowance on the change of window-mean gyro rate and specific force between
        neighbouring windows (engine running, wind, people moving); the white-noise part is added
        from the IMU's noise densities.
    gyro_std_radps, accel_std_mps2 : float
        When the recording has no speed sensor at all, the within-window scatter must also stay
        below these plus three white-noise sigmas (a crude SHOE test: a moving vehicle vibrates).
    min_duration_s : float
        Shorter stationary stretches are ignored.
    max_gap_s : float
        Speed measurements count for a window up to this far before and after it [s].
    """

    window_s: float = 0.5
    max_speed_mps: float = 0.2
    gyro_floor_radps: float = np.radians(0.2)
    accel_floor_mps2: float = 0.05
    gyro_std_radps: float = np.radians(0.5)
    accel_std_mps2: float = 0.1
    min_duration_s: float = 2.0
    max_gap_s: float = 1.5

    def windows(self, imu, noise, speed_t=(), speed=()) -> tuple[np.ndarray, np.ndarray]:
        """Per-window ``(t_start, t_end)`` bounds (W, 2) and a stationary flag (W,)."""
        rate = 1.0 / float(np.median(imu.dt_s))
        n = max(int(round(self.window_s * rate)), 5)
        nw = len(imu.t_s) // n
        if nw < 2:
            return np.empty((0, 2)), np.zeros(0, bool)
        g = imu.gyro_radps[: nw * n].reshape(nw, n, 3)
        a = imu.accel_mps2[: nw * n].reshape(nw, n, 3)
        gm, am = g.mean(axis=1), a.mean(axis=1)
        sg = noise.gyro_white_radps_sqrt_hz * np.sqrt(rate)  # per-sample white sigma
        sa = noise.accel_white_mps2_sqrt_hz * np.sqrt(rate)
        thr_g = 5 * sg / np.sqrt(n) + self.gyro_floor_radps
        thr_a = 5 * sa / np.sqrt(n) + self.accel_floor_mps2
        d_g = np.abs(np.diff(gm, axis=0)).max(axis=1)
        d_a = np.abs(np.diff(am, axis=0)).max(axis=1)
        ok = (d_g < thr_g) & (d_a < thr_a)  # ok[k]: windows k and k+1 agree
        steady = np.ones(nw, bool)  # a window agrees with both neighbours
        steady[1:] &= ok
        steady[:-1] &= ok
        t_idx = np.arange(nw) * n
        bounds = np.column_stack([imu.t_s[t_idx] - imu.dt_s[t_idx], imu.t_s[t_idx + n - 1]])
        speed_t, speed = np.asarray(speed_t, float), np.asarray(speed, float)
        quiet = (g.std(axis=1).max(axis=1) < self.gyro_std_radps + 3 * sg) & (a.std(axis=1).max(axis=1) < self.accel_std_mps2 + 3 * sa)
        if len(speed_t) == 0:  # no speed sensor at all: the IMU alone decides
            return bounds, steady & quiet
        order = np.argsort(speed_t)
        speed_t, speed = speed_t[order], speed[order]
        # a window is slow when the speed measurements around it, no more than max_gap_s away on
        # each side, are all below max_speed; with no measurement that close it counts as moving
        # (in a GNSS outage a cruising car on a smooth road looks stationary to an IMU)
        lo = np.searchsorted(speed_t, bounds[:, 0] - self.max_gap_s, side="left")
        hi = np.searchsorted(speed_t, bounds[:, 1] + self.max_gap_s, side="right")
        before = np.searchsorted(speed_t, bounds[:, 0], side="left") > lo
        after = np.searchsorted(speed_t, bounds[:, 1], side="right") < hi
        fast = speed > self.max_speed_mps
        n_fast = np.concatenate([[0], np.cumsum(fast)])
        slow = before & after & (n_fast[hi] - n_fast[lo] == 0)
        still = steady & slow
        return bounds, still

    def intervals(self, imu, noise, speed_t=(), speed=()) -> list[tuple[float, float]]:
        """Stationary intervals ``(t_start_s, t_end_s)`` of at least ``min_duration_s``."""
        bounds, still = self.windows(imu, noise, speed_t, speed)
        out = []
        w = 0
        while w < len(still):
            if still[w]:
                e = w
                while e + 1 < len(still) and still[e + 1]:
                    e += 1
                a, b = float(bounds[w, 0]), float(bounds[e, 1])
                if b - a >= self.min_duration_s:
                    out.append((a, b))
                w = e + 1
            else:
                w += 1
        return out
