"""S5 preset ``auv-transponders-s5``: an AUV with a tactical-grade IMU ranging to two seabed transponders.

The AUV starts at the surface with GNSS (150 s transit at 3.5 m/s: the GNSS course aligns the
heading), then slows to 2 m/s, dives to about 50 m and flies a lawnmower survey (200 s legs, 180-degree
turns).  Under water there is no GNSS: only the IMU, a pressure depth sensor (0.1 m, 1 Hz) and
acoustic two-way ranges to two transponders of known position on the seabed (100 m deep), every 2 s
to both, 0.3 m noise, from a transducer 0.3 m forward and 0.2 m below the IMU.  Two ranges fix a
circle, not a point: without the depth sensor the inertial vertical channel slides along it (the
smoother then fits the ranges with tens of metres of vertical and horizontal error; measured on 3 of
20 seeds), so the AUV carries one, as real ones do.  The sound speed is known only to 2000 ppm: the range scale
factor is a state (true value drawn from its prior).  S5 checks consistency: the smoothed position
error within its own 3 sigma (NEES over seeds within the chi-square bounds).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .depth import DepthSensorSim
from .gnss import GnssEvent, GnssSpec
from .imu_errors import ImuSpec
from .motion import InitialMotion, MotionProfile, Segment
from .ranges import RangeSensorSim
from .scenario import Route, Scenario
from .trajectory import VehicleModel

#: tactical-grade IMU (FOG-class gyros, quartz-class accelerometers)
TACTICAL_IMU = dict(
    rate_hz=100.0, gyro_arw_deg_per_sqrt_h=0.02, accel_vrw_mps_per_sqrt_h=0.03,
    gyro_bias_initial_sigma_deg_per_h=1.0, accel_bias_initial_sigma_mps2=5e-4,
    gyro_bias_instability_deg_per_h=0.05, gyro_bias_corr_time_s=3600.0,
    accel_bias_instability_mps2=5e-5, accel_bias_corr_time_s=3600.0,
)

#: (id, east, north, up) of the transponders in the working frame [m]
S5_TRANSPONDERS = ((1, 200.0, 900.0, -95.0), (2, 1000.0, 300.0, -95.0))

#: when the AUV leaves the surface [s]
S5_DIVE_S = 150.0


def _s5_ranges() -> RangeSensorSim:
    return RangeSensorSim(beacons=S5_TRANSPONDERS, measurement="range", dims=3, rate_hz=0.5, schedule="all",
                          sigma_m=0.3, lever_arm_b_m=(0.3, 0.0, -0.2), scale_per="sensor", scale_sigma_ppm=2000.0)


@dataclass(frozen=True)
class AuvTranspondersS5(Scenario):
    """S5: AUV with IMU, GNSS at the surface only, two-way ranges to two seabed transponders."""

    name: str = "auv-transponders-s5"
    description: str = "simulated AUV: tactical IMU, GNSS at the surface, ranges to two seabed transponders (S5)"
    origin_lat_deg: float = 43.2
    origin_lon_deg: float = 5.3
    origin_h_m: float = 0.0
    duration_s: float = 1200.0
    truth_rate_hz: float = 10.0
    vehicle: VehicleModel = field(default_factory=lambda: VehicleModel(roll_deg_per_mps2=0.0, slip_deg_per_mps2=0.0))
    imu: ImuSpec = field(default_factory=lambda: ImuSpec(**TACTICAL_IMU))
    gnss: GnssSpec = field(default_factory=lambda: GnssSpec(
        rate_hz=1.0, lever_arm_b_m=(0.0, 0.0, 0.6), sigma_horizontal_m=1.0, sigma_vertical_m=2.0, sigma_velocity_mps=0.05,
        bias_sigma_e_m=0.0, bias_sigma_n_m=0.0, bias_sigma_u_m=0.0, outlier_probability=0.0, nsat=10))
    sensors: tuple = field(default_factory=lambda: (_s5_ranges(), DepthSensorSim(rate_hz=1.0, sigma_m=0.1,
                                                                               lever_arm_b_m=(-0.5, 0.0, 0.0))))
    dive_s: float = S5_DIVE_S

    def route(self) -> Route:
        segs = [Segment(self.dive_s, label="surface transit (GNSS)", tag="surface"),
                Segment(30.0, dspeed_mps=-1.5, dgamma_deg=-10.0, label="slow down, dive"),
                Segment(120.0, label="descent at 10 deg"),
                Segment(30.0, dgamma_deg=10.0, dcourse_deg=45.0, label="level off, turn onto the survey line")]
        t = sum(s.duration_s for s in segs)
        sign = -1.0
        while t < self.duration_s + 1.0:
            segs.append(Segment(200.0, label="survey leg"))
            segs.append(Segment(60.0, dcourse_deg=180.0 * sign, label="180-degree turn"))
            sign = -sign
            t += 260.0
        profile = MotionProfile(segs, InitialMotion(speed_mps=3.5, course_deg=45.0))
        events = (GnssEvent(self.dive_s, self.duration_s - self.dive_s + 1.0, 0, 1.0, "submerged: no GNSS"),)
        return Route(profile, events, {"surface": (0.0, self.dive_s), "submerged": (self.dive_s, self.duration_s)}, {})

    def assumptions(self) -> list[str]:
        i = self.imu
        return [f"tactical-grade IMU: gyro ARW {i.gyro_arw_deg_per_sqrt_h:g} deg/sqrt(h), bias "
                f"{i.gyro_bias_initial_sigma_deg_per_h:g} deg/h turn-on + {i.gyro_bias_instability_deg_per_h:g} deg/h "
                f"Gauss-Markov; accelerometer VRW {i.accel_vrw_mps_per_sqrt_h:g} m/s/sqrt(h), bias "
                f"{i.accel_bias_initial_sigma_mps2:g} m/s^2",
                f"GNSS only at the surface (first {self.dive_s:g} s), 1 m horizontal / 2 m vertical noise, no bias",
                "two transponders on the seabed at known positions; two-way acoustic ranges every 2 s, 0.3 m noise, "
                "a sound-speed (scale factor) error drawn from N(0, 2000 ppm)",
                "pressure depth sensor 0.5 m behind the IMU, 0.1 m noise, 1 Hz, datum the surface (origin height)"]
