"""Zero-velocity and heading-hold constraints while the vehicle stands still (ZUPT / ZARU).

Stationary intervals come from :class:`fgnav.motion.StationaryDetector` with the speed evidence the
problem gathers from every block (GNSS speed, odometer; :class:`~fgnav.graph.context.BlockContext`).  At every keyframe inside an interval the velocity is zero
(``PriorFactorVector`` on ``V(i)``), and between consecutive such keyframes the pose does not change
(``BetweenFactorPose3`` with identity: no rotation, no displacement in the Earth-fixed frame).  The
heading hold is what lets a MEMS gyro's vertical bias be estimated on a stop, where the heading itself
stays unobservable.  Both are GTSAM C++ factors, built once.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import gtsam
import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import V, X

from ..motion import StationaryDetector
from .blocks import SensorBlock


@dataclass(frozen=True)
class ZuptKalmanView:
    """What the Kalman baselines use of the stationary constraints: the keyframes standing still
    ``kf_still``, the consecutive still pairs ``(i, i+1)`` (``pairs``: ``i``), the sigmas."""

    kf_still: np.ndarray
    pairs: np.ndarray
    sigma_velocity_mps: float
    sigma_rotation_deg: float


class ZuptBlock(SensorBlock):
    """Stationary constraints for a :class:`~fgnav.graph.problem.Problem`.

    Parameters
    ----------
    rec : Recording
    options : RunOptions
        ``options.zupt`` holds the sigmas and the detector's thresholds.
    """

    name = "zupt"

    def __init__(self, rec, options):
        self.opt = options.zupt
        self.detector = StationaryDetector(
            window_s=self.opt.window_s, max_speed_mps=self.opt.max_speed_mps, min_duration_s=self.opt.min_duration_s)
        self.rec = rec
        #: a GNSS receiver is part of the set-up even when a stretch of the stream has no fix from it
        #: (an online window inside an outage): then no speed evidence means "moving", not "IMU decides"
        self._gnss_configured = rec.config.gnss is not None and "gnss" not in options.without
        c = rec.config
        if c.camera is not None and c.gnss is None and c.odometer is None and c.wheels is None:
            # the camera's cue alone (VIO: one per frame, each about the last window_s, fgnav.graph.camera_block)
            # speaks for its own window, not for the 1.5 s around it that a 1 Hz receiver's speed needs
            self.detector = replace(self.detector, max_gap_s=self.opt.window_s)

    def attach(self, ctx) -> None:
        super().attach(ctx)
        t, v = ctx.speed_evidence  # every block's (GNSS speed, odometer, wheels)
        if len(t) == 0 and self._gnss_configured:
            t, v = np.array([-np.inf]), np.zeros(1)  # a silent speed sensor: nothing counts as slow
        self.intervals = self.detector.intervals(ctx.imu, self.rec.config.imu.noise, t, v)
        margin = self.opt.edge_margin_s
        tk = ctx.t_kf
        inside = np.zeros(ctx.K, int) - 1
        for n, (a, b) in enumerate(self.intervals):
            inside[(tk >= a + margin) & (tk <= b - margin)] = n
        self.kf_still = np.flatnonzero(inside >= 0)
        same = (inside[:-1] >= 0) & (inside[:-1] == inside[1:])
        self.pairs = np.flatnonzero(same)  # (i, i+1) both still, same interval
        self._v_noise = gtsam.noiseModel.Isotropic.Sigma(3, self.opt.sigma_velocity_mps)
        self._hold_sigmas = np.array([np.radians(self.opt.sigma_rotation_deg)] * 3 + [self.opt.sigma_translation_m] * 3)

    def kalman_view(self) -> ZuptKalmanView:
        """The stationary keyframes for the Kalman baselines (:class:`fgnav.kalman.updates.StationaryMeasurements`)."""
        return ZuptKalmanView(self.kf_still, self.pairs, self.opt.sigma_velocity_mps, self.opt.sigma_rotation_deg)

    def online_delay_s(self) -> float:
        """When a keyframe's stop decision is final (online mode) [s].

        A keyframe at ``t`` is constrained when the still windows around it reach ``edge_margin_s``
        past it and the stop lasts ``min_duration_s``, i.e. up to ``t + max(margin, min_duration - margin)``;
        the window covering that time is itself final once its successor window and the speed
        measurements up to ``max_gap_s`` after it have arrived.
        """
        d = self.detector
        reach = max(self.opt.edge_margin_s, self.opt.min_duration_s - self.opt.edge_margin_s)
        return reach + d.window_s + max(d.window_s, d.max_gap_s)

    def due_range(self, t0_s: float, t1_s: float) -> tuple[int, int] | None:
        """Zero velocity at one keyframe, heading hold between two consecutive ones."""
        return self.keyframe_span(t0_s, t1_s, back=1)

    def static_factors(self, i0: int, i1: int, first_window: bool) -> list:
        out = []
        zero = np.zeros(3)
        for i in self.kf_still[(self.kf_still >= i0) & (self.kf_still <= i1)]:
            out.append(gtsam.PriorFactorVector(V(int(i)), zero, self._v_noise))
        t = self.ctx.t_kf
        for i in self.pairs[(self.pairs >= i0) & (self.pairs < i1)]:
            # a random walk: sigma per sqrt(second), so that a stop holds the attitude equally firmly
            # whatever the keyframe rate (per pair, 10 Hz keyframes let the heading drift sqrt(10) times
            # further over a 600 s stop than 1 s keyframes: 1.6 deg against 0.4 deg online, measured)
            noise = gtsam.noiseModel.Diagonal.Sigmas(self._hold_sigmas * np.sqrt(max(t[i + 1] - t[i], 1e-3)))
            out.append(gtsam.BetweenFactorPose3(X(int(i)), X(int(i) + 1), gtsam.Pose3(), noise))
        return out

    def factor_counts(self) -> dict[str, int]:
        return {"zero_velocity": len(self.kf_still), "heading_hold": len(self.pairs)}

    def tables(self, values, marginals) -> dict[str, pd.DataFrame]:
        """``stationary``: the detected stationary intervals."""
        iv = np.array(self.intervals, float).reshape(-1, 2)
        return {"stationary": pd.DataFrame({"t_start_s": iv[:, 0], "t_end_s": iv[:, 1], "duration_s": iv[:, 1] - iv[:, 0]})}
