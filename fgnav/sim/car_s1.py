"""The S1 road car preset (``car-s1``): 1 h, 36 km out and back with stops, U-turns and GNSS outages,
a MEMS IMU, GNSS and a pulse odometer."""
from __future__ import annotations

import re
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ConfigError
from .gnss import GnssEvent, GnssSpec
from .imu_errors import ImuSpec
from .motion import InitialMotion, MotionProfile, Segment
from .odometer import OdometerSim
from .scenario import Route, Scenario
from .second_imu import SecondImuSim
from .trajectory import VehicleModel

# --- car-s1 ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Item:
    seg: Segment
    scalable: bool


class _LegBuilder:
    """Builds segments from target speeds / grades (absolute) and course changes (relative)."""

    def __init__(self, speed=0.0, grade_pct=0.0, crossfall_deg=0.0):
        self.v, self.grade, self.cf = speed, grade_pct, crossfall_deg
        self.items: list[_Item] = []

    def add(self, T, speed=None, dcourse=0.0, grade=None, crossfall=None, label="", tag="", scalable=False):
        v1 = self.v if speed is None else speed
        g1 = self.grade if grade is None else grade
        c1 = self.cf if crossfall is None else crossfall
        dgamma = np.degrees(np.arctan(g1 / 100.0) - np.arctan(self.grade / 100.0))
        self.items.append(_Item(Segment(T, v1 - self.v, dcourse, dgamma, c1 - self.cf, label, tag), scalable))
        self.v, self.grade, self.cf = v1, g1, c1
        return self


_MIRRORED_WORDS = {
    "accelerating": "decelerating", "accelerate": "slow down", "slow down": "accelerate",
    "turn right": "turn left", "turn left": "turn right", "hill up": "hill down", "uphill": "downhill",
    "downhill": "uphill", "on-ramp": "off-ramp", "off-ramp": "on-ramp", "(traffic)": "(end of traffic)",
}


def _mirror_label(label: str) -> str:
    """Label of a segment driven the other way (accelerate <-> slow down, left <-> right, ...)."""
    parts = [label]
    for a, b in _MIRRORED_WORDS.items():  # split on each phrase so a replacement is never replaced again
        new = []
        for x in parts:
            if isinstance(x, tuple):
                new.append(x)
                continue
            pieces = x.split(a)
            for i, piece in enumerate(pieces):
                if i:
                    new.append((b,))
                new.append(piece)
        parts = new
    return "".join(x[0] if isinstance(x, tuple) else x for x in parts)


def _mirror(items: list[_Item]) -> list[_Item]:
    """The way back along the same road: reversed order, turns and speed/crossfall changes negated.

    Grade changes keep their sign (a climb seen backwards is a descent whose grade still increases).
    """
    out = []
    for it in reversed(items):
        s = it.seg
        out.append(_Item(Segment(s.duration_s, -s.dspeed_mps, -s.dcourse_deg, s.dgamma_deg, -s.dcrossfall_deg,
                                 _mirror_label(s.label), s.tag + "_back" if s.tag else ""), it.scalable))
    return out


def _car_s1_out_leg() -> list[_Item]:
    b = _LegBuilder()
    # town: away from the car park, a junction, a hill
    b.add(20, speed=14, label="straight, accelerating", tag="straight")
    b.add(10, label="straight", tag="straight", scalable=True)
    b.add(6, speed=9, label="slow down")
    b.add(10, dcourse=90, label="turn right 90 deg (junction)")
    b.add(10, speed=13, label="accelerate")
    b.add(50, dcourse=-15, label="town road, curve", scalable=True)
    b.add(40, grade=2.0, label="hill up", scalable=True)
    b.add(40, dcourse=10, label="hill, curve", scalable=True)
    b.add(40, grade=0.0, label="hill top", scalable=True)
    b.add(8, speed=10, label="slow down")
    b.add(20, dcourse=-90, label="turn left 90 deg (junction)")
    b.add(10, speed=13, label="accelerate")
    b.add(60, label="town road", scalable=True)
    # highway
    b.add(20, speed=18, dcourse=-40, crossfall=0.6, label="on-ramp curve")
    b.add(15, speed=21, label="accelerate")
    b.add(90, label="highway straight", tag="hw_straight", scalable=True)
    b.add(60, dcourse=25, grade=-2.0, label="highway curve, downhill", scalable=True)
    b.add(40, label="highway downhill", scalable=True)
    b.add(30, grade=0.0, label="highway valley", scalable=True)
    b.add(20, speed=11, label="slow down (traffic)")
    b.add(90, dcourse=-30, label="highway curve, slow traffic", tag="hw_curve", scalable=True)
    b.add(90, label="slow traffic", scalable=True)
    b.add(20, speed=19, label="accelerate")
    b.add(40, grade=1.5, label="highway uphill", scalable=True)
    b.add(30, label="highway uphill", tag="hw_hill", scalable=True)
    b.add(40, grade=0.0, label="highway crest", scalable=True)
    b.add(10, speed=23, label="accelerate")
    b.add(60, dcourse=20, label="highway curve", tag="hw_curve2", scalable=True)
    b.add(15, speed=20, label="slow down")
    b.add(40, dcourse=15, label="highway S-curve", tag="s_curve", scalable=True)
    b.add(40, dcourse=-15, label="highway S-curve", tag="s_curve2", scalable=True)
    b.add(20, speed=12, dcourse=60, crossfall=0.0, label="off-ramp turn")
    # local road to the turning point
    b.add(10, speed=10, label="slow down")
    b.add(42, dcourse=-20, label="local road", scalable=True)
    b.add(8, speed=7, label="slow down")
    return b.items


#: GNSS schedule of every car-s1 lap: (host tag, start as a fraction of the host, duration s, nsat, factor, label)
_CAR_S1_EVENTS = (
    ("hw_straight", 0.3, 30.0, 0, 1.0, "scheduled outage (straight)"),
    ("hw_curve", 0.2, 60.0, 0, 1.0, "scheduled outage (curve)"),
    ("hw_curve2", 0.5, 4.0, 7, 3.0, "degradation: 7 satellites, 3x noise"),
    ("hw_curve2_back", 0.5, 4.0, 0, 1.0, "degradation: 0 satellites (no solution)"),
    ("s_curve2_back", 0.5, 60.0, 0, 1.0, "scheduled outage (S-curve, both directions)"),
)


def _stop(T, label, tag=""):
    return _Item(Segment(T, label=label, tag=tag), True)


def _fixed(T, **kw):
    return _Item(Segment(T, **kw), False)


def _turnarounds(v_turn: float) -> tuple[list[_Item], list[_Item]]:
    """U-turn at the far end (then the mid-route stop) and at home between laps (after a stop)."""
    far = [_fixed(20.0, dcourse_deg=-180.0, label="U-turn", tag="u_turn"),
           _fixed(6.0, dspeed_mps=-v_turn, label="stop"),
           _stop(60.0, "mid-route stop", "mid_stop"),
           _fixed(6.0, dspeed_mps=v_turn, label="pull away")]
    home = [_stop(60.0, "mid-route stop", "mid_stop"),
            _fixed(6.0, dspeed_mps=v_turn, label="pull away"),
            _fixed(20.0, dcourse_deg=-180.0, label="U-turn", tag="u_turn"),
            _fixed(6.0, dspeed_mps=-v_turn, label="stop")]
    return far, home


def _scaled(items: list[_Item], duration_s: float) -> tuple[list[Segment], float, float]:
    """Scale stops and cruise segments so that the total is ``duration_s``; manoeuvres keep their
    durations unless the run is too short for them, then everything shrinks alike."""
    F = sum(it.seg.duration_s for it in items if not it.scalable)
    S = sum(it.seg.duration_s for it in items if it.scalable)
    k_var, k_fix = (duration_s - F) / S, 1.0
    if k_var < 0.02:
        k_var = k_fix = duration_s / (F + S)
    segs = [replace(it.seg, duration_s=it.seg.duration_s * (k_var if it.scalable else k_fix)) for it in items]
    return segs, k_var, k_fix


@dataclass(frozen=True)
class CarS1(Scenario):
    """S1: road-laboratory car, ADIS16488-class MEMS IMU + single-frequency GNSS, highway out-and-back.

    One lap (nominal 1 h): first stop 600 s, 30 s straight, town roads with two junction turns and a
    hill, highway (curves, hills of +-2 %, slow traffic, S-curves), off-ramp, local road, U-turn near
    30 min, 1 min stop, the same way back, final stop 600 s; 36.8 km.  Longer runs repeat the lap
    (with a U-turn and a 1 min stop at home between laps); shorter or longer runs scale the stops and
    cruise segments.

    Attributes
    ----------
    initial_heading_deg : float
        Heading of the car during the first stop and the first straight.
    min_duration_s : float
        Shortest run accepted.
    second_imu : str
        A second IMU of the same grade on the car, named so (``--set second_imu=rear``; "" none):
        ``imu_<name>.csv`` and its truth, the ``second_imu`` section (docs/multi-imu.md).
    second_imu_lever_arm_b_m, second_imu_rotation_b_deg : 3 floats
        Its mounting: origin in the primary body frame [m], (roll, pitch, yaw) [deg].
    """

    name: str = "car-s1"
    description: str = "simulated car drive, S1 scenario (MEMS IMU + GNSS, highway out-and-back)"
    origin_lat_deg: float = 55.70
    origin_lon_deg: float = 37.53
    origin_h_m: float = 150.0
    duration_s: float = 3600.0
    truth_rate_hz: float = 10.0
    # a small lateral slip and an IMU mounted about 1 deg off the vehicle axis; the odometer (docs/odometer.md)
    vehicle: VehicleModel = field(default_factory=lambda: VehicleModel(roll_deg_per_mps2=0.4, slip_deg_per_mps2=0.05,
                                                                       mount_pitch_deg=0.8, mount_heading_deg=-1.2))
    sensors: tuple = (OdometerSim(),)
    imu: ImuSpec = field(default_factory=ImuSpec)
    gnss: GnssSpec = field(default_factory=GnssSpec)
    gnss_events: tuple | None = None
    initial_heading_deg: float = 20.0
    min_duration_s: float = 120.0
    second_imu: str = ""
    second_imu_lever_arm_b_m: tuple = (-1.2, 0.4, 0.3)
    second_imu_rotation_b_deg: tuple = (0.0, 0.0, 90.0)

    def __post_init__(self):
        others = tuple(s for s in self.sensors if not isinstance(s, SecondImuSim))
        if not self.second_imu:
            object.__setattr__(self, "sensors", others)
            return
        if not re.fullmatch(r"[a-z][a-z0-9_]*", str(self.second_imu)):
            raise ConfigError(f"car-s1: second_imu names the second IMU's body (lower case letters, digits, _), "
                              f"got {self.second_imu!r}")
        mount = {"lever_arm_b_m": self.second_imu_lever_arm_b_m, "rotation_b_deg": self.second_imu_rotation_b_deg}
        for key, v in mount.items():
            mount[key] = tuple(float(x) for x in v)
            if len(mount[key]) != 3:
                raise ConfigError(f"car-s1: second_imu_{key} needs 3 numbers, got {list(v)}")
            object.__setattr__(self, f"second_imu_{key}", mount[key])
        object.__setattr__(self, "sensors", others + (SecondImuSim(name=str(self.second_imu), **mount),))

    def assumptions(self) -> list[str]:
        i, g, v = self.imu, self.gnss, self.vehicle
        bias = (f"first-order Gauss-Markov process with sigma = bias instability and correlation times "
                f"{i.gyro_bias_corr_time_s:g} s (gyro) / {i.accel_bias_corr_time_s:g} s (accel)"
                if i.gyro_bias_corr_time_s and i.accel_bias_corr_time_s else "random walk as configured")
        return [
            f"IMU white noise ({i.gyro_arw_deg_per_sqrt_h:g} deg/sqrt(h), {i.accel_vrw_mps_per_sqrt_h:g} m/s/sqrt(h)) "
            f"and bias instability ({i.gyro_bias_instability_deg_per_h} deg/h, {i.accel_bias_instability_mps2} m/s^2) "
            f"follow the S1 Allan figures of the ADIS16488; the bias instability is modelled as a {bias} "
            "(S1 gives no correlation time).",
            f"Turn-on biases (S1 gives none): gyro {i.gyro_bias_initial_sigma_deg_per_h:g} deg/h, accelerometer "
            f"{i.accel_bias_initial_sigma_mps2:g} m/s^2 (1 sigma per axis), typical of an uncalibrated "
            "ADIS16488-class unit; the same figures are the priors in dataset.yaml.",
            f"Scale factor ({i.gyro_scale_factor_ppm:g} / {i.accel_scale_factor_ppm:g} ppm), misalignment "
            f"({i.gyro_misalignment_mrad:g} / {i.accel_misalignment_mrad:g} mrad) and quantisation "
            f"({i.gyro_quantization_rad:g} rad / {i.accel_quantization_mps:g} m/s): 0 means off (the estimator "
            "does not model them yet).",
            f"GNSS white noise {g.sigma_horizontal_m:g} m horizontal, {g.sigma_vertical_m:g} m vertical, "
            f"{g.sigma_velocity_mps:g} m/s velocity; slow position bias as a Gauss-Markov process per ENU axis, "
            f"sigma {g.bias_sigma_e_m:g}/{g.bias_sigma_n_m:g}/{g.bias_sigma_u_m:g} m, tau {g.bias_corr_time_s:g} s, "
            "for S1's 'slow bias up to 2 m per 10 min'; reported sigmas are the white-noise sigmas (the bias "
            "is announced in dataset.yaml gnss.position_bias).",
            f"GNSS outliers: probability {g.outlier_probability:g} per epoch, horizontal jump uniform in "
            f"[{g.outlier_min_m:g}, {g.outlier_max_m:g}] m in a uniform direction, reported sigma unchanged.",
            f"{g.nsat} satellites in normal conditions; the degraded window reports 7 satellites, quality 2 and "
            "3x the noise and sigmas; the 0-satellite window delivers no epochs.",
            f"Body roll {v.roll_deg_per_mps2:g} deg per m/s^2 of lateral acceleration (right side down in a left "
            f"turn), highway crossfall 0.6 deg (right side down), lateral slip {v.slip_deg_per_mps2:g} deg per "
            "m/s^2 (0: the non-holonomic constraint holds exactly), pitch = road grade angle.",
            "The way back retraces the way out (same curves and hills in reverse, speeds mirrored) on the "
            "other carriageway after the U-turn.",
            f"Antenna lever arm {list(g.lever_arm_b_m)} m (FLU).",
        ]

    def route(self) -> Route:
        D = float(self.duration_s)
        if D < self.min_duration_s:
            raise ConfigError(f"car-s1 needs duration_s >= {self.min_duration_s:g} s, got {D:g}")
        out = _car_s1_out_leg()
        far, home = _turnarounds(sum(it.seg.dspeed_mps for it in out))
        lap = out + far + _mirror(out)
        lap_s = sum(it.seg.duration_s for it in lap)
        home_s = sum(it.seg.duration_s for it in home)
        n_laps = max(1, int(round((D - 1200.0 + home_s) / (lap_s + home_s))))
        items = [_stop(600.0, "first stop", "first_stop")]
        for k in range(n_laps):
            items += home if k else []
            items += [_Item(replace(it.seg, tag=f"{it.seg.tag}#{k}" if it.seg.tag else ""), it.scalable) for it in lap]
        items.append(_stop(600.0, "final stop", "final_stop"))
        segs, k_var, k_fix = _scaled(items, D)
        profile = MotionProfile(segs, InitialMotion(course_deg=self.initial_heading_deg))

        windows: dict[str, list] = {}
        for t0, s in zip(profile.segment_start_s, segs, strict=False):
            windows.setdefault(s.tag.split("#")[0], []).append((float(t0), float(t0 + s.duration_s)))
            if "#" in s.tag:
                windows.setdefault(s.tag, []).append((float(t0), float(t0 + s.duration_s)))
        events = []
        for k in range(n_laps):
            for tag, frac, dur, nsat, fac, label in _CAR_S1_EVENTS:
                (t0, t1), = windows[f"{tag}#{k}"]
                # outages shrink with the cruise segments, but never below the 4 s of the degradations
                dur = max(min(dur, 4.0), dur * min(1.0, k_var))
                events.append(GnssEvent(t0 + frac * (t1 - t0), dur, nsat, fac, label))
        straight = windows["straight#0"]
        marks = {
            "first_stop": windows["first_stop"][0],
            "straight": (straight[0][0], straight[-1][1]),
            "u_turns": sorted(windows["u_turn"]),
            "mid_stops": sorted(windows["mid_stop"]),
            "final_stop": windows["final_stop"][0],
        }
        scale = {"laps": n_laps, "cruise_and_stop_factor": k_var, "manoeuvre_factor": k_fix}
        return Route(profile, tuple(sorted(events, key=lambda e: e.t0_s)), marks, scale)
