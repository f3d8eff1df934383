"""Preset ``dual-antenna-s4``: a dual-antenna GNSS receiver with a MEMS IMU (S4).

Two sites (field ``site``), each with a baseline of ``baseline_length_m`` along the body x axis:

- ``"track"`` (default): a cart on a straight 120 m track, 14 runs (7 out, 7 back, a slow U-turn at
  each end), after a 60 s standstill;
- ``"town"``: a car in town (junctions, traffic lights) through a 50 s tunnel (no GNSS, no baseline),
  with GNSS position outliers up to 10 m.

``fgnav simulate dual-antenna-s4 --set site=town --set baseline_length_m=0.15 --out ...``.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ConfigError
from .baseline import BaselineSim
from .gnss import GnssEvent, GnssSpec
from .imu_errors import ImuSpec
from .motion import InitialMotion, MotionProfile, Segment
from .scenario import Route, Scenario
from .trajectory import VehicleModel

TRACK_LENGTH_M = 120.0
TRACK_RUNS = 14


def _track_segments(speed: float) -> tuple[list[Segment], dict]:
    """Standstill, then 14 runs of exactly 120 m with U-turns between them."""
    T_acc = 6.0
    cruise = (TRACK_LENGTH_M - speed * T_acc) / speed  # a raised-cosine ramp covers v T / 2
    segs = [Segment(60.0, label="standstill", tag="standstill")]
    runs = []
    t = 60.0
    for k in range(TRACK_RUNS):
        run = [Segment(T_acc, dspeed_mps=speed, label=f"run {k + 1}: accelerate"),
               Segment(cruise, label=f"run {k + 1}: cruise"),
               Segment(T_acc, dspeed_mps=-speed, label=f"run {k + 1}: stop")]
        runs.append((t, t + sum(s.duration_s for s in run)))
        segs += run
        t = runs[-1][1]
        segs.append(Segment(8.0, label="stop at the end of the track"))
        t += 8.0
        if k < TRACK_RUNS - 1:
            turn = [Segment(3.0, dspeed_mps=0.8, label="pull away"),
                    Segment(12.0, dcourse_deg=180.0 if k % 2 == 0 else -180.0, label="U-turn"),
                    Segment(3.0, dspeed_mps=-0.8, label="stop"),
                    Segment(5.0, label="stop before the next run")]
            segs += turn
            t += sum(s.duration_s for s in turn)
    return segs, {"standstill": (0.0, 60.0), "runs": runs}


def _town_segments() -> tuple[list[Segment], dict]:
    """About 10 min in town with a 50 s tunnel."""
    s = []
    a = s.append
    a(Segment(30.0, label="standstill", tag="standstill"))
    a(Segment(10.0, dspeed_mps=10.0, label="accelerate"))
    a(Segment(25.0, label="street"))
    a(Segment(5.0, dspeed_mps=-5.0, label="slow down"))
    a(Segment(8.0, dcourse_deg=90.0, label="turn right 90 deg (junction)"))
    a(Segment(8.0, dspeed_mps=7.0, label="accelerate"))
    a(Segment(40.0, dcourse_deg=-10.0, label="avenue, gentle curve"))
    a(Segment(8.0, dspeed_mps=-12.0, label="stop (traffic light)"))
    a(Segment(20.0, label="waiting at the light", tag="light"))
    a(Segment(8.0, dspeed_mps=9.0, label="accelerate"))
    a(Segment(9.0, dcourse_deg=-90.0, label="turn left 90 deg"))
    a(Segment(6.0, dspeed_mps=4.0, label="accelerate"))
    a(Segment(20.0, label="approach to the tunnel"))
    a(Segment(50.0, dcourse_deg=25.0, dgamma_deg=0.0, label="tunnel (curving right)", tag="tunnel"))
    a(Segment(30.0, label="after the tunnel", tag="after_tunnel"))
    a(Segment(6.0, dspeed_mps=-6.0, label="slow down"))
    a(Segment(10.0, dcourse_deg=90.0, label="turn right 90 deg"))
    a(Segment(8.0, dspeed_mps=5.0, label="accelerate"))
    a(Segment(60.0, dcourse_deg=-30.0, label="town road, curves"))
    a(Segment(40.0, dcourse_deg=30.0, label="town road, curves"))
    a(Segment(10.0, dspeed_mps=-12.0, label="stop"))
    a(Segment(30.0, label="final stop", tag="final_stop"))
    t0 = np.concatenate([[0.0], np.cumsum([x.duration_s for x in s])])
    marks = {x.tag: (float(t0[i]), float(t0[i + 1])) for i, x in enumerate(s) if x.tag}
    return s, marks


@dataclass(frozen=True)
class DualAntennaS4(Scenario):
    """S4: dual-antenna GNSS (baseline along body x) + ADIS16488-class MEMS IMU.

    Attributes
    ----------
    site : str
        ``"track"`` (cart, 14 runs on a 120 m straight track) or ``"town"`` (car, 50 s tunnel).
    baseline_length_m : float
        Length of the baseline along body x (S4: 0.15 and 0.5 m).
    cart_speed_mps : float
        Cruise speed of the cart on the track.
    track_heading_deg : float
        Heading of the track (first run).
    baseline : BaselineSim
        The dual-antenna receiver (its ``baseline_b_m`` is set from ``baseline_length_m``).
    """

    name: str = "dual-antenna-s4"
    description: str = "simulated dual-antenna GNSS + MEMS IMU, S4 scenario"
    origin_lat_deg: float = 55.70
    origin_lon_deg: float = 37.53
    origin_h_m: float = 150.0
    duration_s: float = 0.0  # 0: the whole route
    truth_rate_hz: float = 10.0
    vehicle: VehicleModel = field(default_factory=lambda: VehicleModel(roll_deg_per_mps2=0.2, slip_deg_per_mps2=0.0))
    imu: ImuSpec = field(default_factory=ImuSpec)
    gnss: GnssSpec = field(default_factory=lambda: GnssSpec(lever_arm_b_m=(0.0, 0.0, 0.8), outlier_probability=0.0))
    site: str = "track"
    baseline_length_m: float = 0.5
    cart_speed_mps: float = 1.5
    track_heading_deg: float = 30.0
    town_heading_deg: float = 60.0
    baseline: BaselineSim = field(default_factory=BaselineSim)
    #: the route's own length, set when ``duration_s`` is 0 (kept so that a change of site recomputes it)
    auto_duration_s: float = 0.0

    def __post_init__(self):
        if self.site not in ("track", "town"):
            raise ConfigError(f"dual-antenna-s4: site must be 'track' or 'town', got {self.site!r}")
        if not self.baseline_length_m > 0.01:
            raise ConfigError("dual-antenna-s4: baseline_length_m must exceed 1 cm")
        bl = replace(self.baseline, baseline_b_m=(float(self.baseline_length_m), 0.0, 0.0))
        if self.site == "town" and not bl.scheduled_jumps:  # one heading jump before the tunnel, one after
            bl = replace(bl, scheduled_jumps=((110.0, 12.0, 1.5), (300.0, 15.0, -1.2)))
        object.__setattr__(self, "sensors", (bl,))
        if self.site == "town" and self.gnss.outlier_probability == 0.0:
            # town: GNSS position outliers up to 10 m (multipath between buildings)
            object.__setattr__(self, "gnss", replace(self.gnss, outlier_probability=0.02, outlier_min_m=3.0, outlier_max_m=10.0))
        segs, _ = self._segments()
        total = float(sum(s.duration_s for s in segs))
        if self.duration_s <= 0 or self.duration_s == self.auto_duration_s:  # the whole route of this site
            object.__setattr__(self, "duration_s", total)
            object.__setattr__(self, "auto_duration_s", total)

    def _segments(self):
        return _track_segments(self.cart_speed_mps) if self.site == "track" else _town_segments()

    def route(self) -> Route:
        segs, marks = self._segments()
        total = float(sum(s.duration_s for s in segs))
        if self.duration_s < total:  # shorter runs (tests): cut the route, keep its start
            out, t = [], 0.0
            for s in segs:
                if t >= self.duration_s:
                    break
                out.append(s)
                t += s.duration_s
            segs = out
        course = self.track_heading_deg if self.site == "track" else self.town_heading_deg
        profile = MotionProfile(segs, InitialMotion(course_deg=course))
        events = ()
        if self.site == "town":
            a, b = marks["tunnel"]
            events = (GnssEvent(a, b - a, 0, 1.0, "tunnel (no GNSS, no baseline)"),)
        return Route(profile, events, marks, {"site": self.site})

    def assumptions(self) -> list[str]:
        i, g, b = self.imu, self.gnss, self.sensors[0]
        return [
            f"Site {self.site!r}: " + ("a cart on a straight 120 m track, 14 runs at "
                                        f"{self.cart_speed_mps:g} m/s with slow U-turns (3 m radius) between them, after "
                                        "60 s at standstill" if self.site == "track" else
                                        "a car in town, 8-14 m/s, junctions and a traffic light, a 50 s tunnel without GNSS "
                                        "or baseline, GNSS position outliers up to 10 m"),
            f"MEMS IMU: ADIS16488-class figures of S1 (ARW {i.gyro_arw_deg_per_sqrt_h:g} deg/sqrt(h), bias instability "
            f"{i.gyro_bias_instability_deg_per_h:g} deg/h); the S4 IMU's own figures are not given in the issue.",
            f"Baseline {list(b.baseline_b_m)} m along body x (azimuth = heading, elevation = pitch; roll is the rotation "
            "about the baseline), phases as S4 (0.05 cycles, multipath 0.1 cycles cos^4(3 el) below 30 deg), "
            f"{b.rate_hz:g} Hz.",
            f"GNSS: {g.sigma_horizontal_m:g} m horizontal white noise, slow bias {g.bias_sigma_e_m:g} m, outliers "
            f"probability {g.outlier_probability:g} in [{g.outlier_min_m:g}, {g.outlier_max_m:g}] m; master antenna "
            f"lever arm {list(g.lever_arm_b_m)} m.",
        ]
