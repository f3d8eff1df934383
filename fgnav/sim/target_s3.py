"""Preset ``target-s3``: S3's rig (a stationary car mock-up with a mono camera and a 2-D lidar) tracking a
moving target on the ground plane.

The rig stands still for the whole run (its IMU and GNSS are simulated as for any scenario).  The
target runs two cases one after the other, each as its own target id:

- id 1, *line*: constant velocity along a straight line across the camera's view (CV);
- id 2, *arc*: constant speed and constant turn rate, three quarters of a circle (CTRV).

Sensors (:class:`TargetObserverSim`): a camera 1 m above the ground (30 Hz, 640x480, f = 500 px,
pitched 25 deg down) gives the pixel of the target's tracked point (on the plane ``plane_z_b_m``); a
level 2-D lidar (Hokuyo UST-10LX class, 40 Hz, half a period out of phase with the camera) gives the range,
bearing and range rate of the target's centre.  The lidar sits at S3's calibrated offset from the
camera, ``dx = 0.151 m, dy = 0.015 m`` (body axes).  S3 gives no noise figures; the ones chosen are in
:class:`TargetObserverSim` and in the dataset's README.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..config import FixedRigPose, TargetLidarMount, TargetNoise, TargetTrackingConfig
from ..errors import ConfigError
from ..tracking.data import rot2
from ..vision.camera import CameraConfig, CameraModel, camera_axes_tilted
from .motion import InitialMotion, MotionProfile, Segment
from .rng import stream
from .scenario import Route, Scenario
from .sensors import SensorOutput, SensorSim

#: S3's calibrated camera-to-lidar offset (body axes) [m]
S3_LIDAR_FROM_CAMERA_M = (0.151, 0.015)


@dataclass(frozen=True)
class TargetCase:
    """One target run: start time, duration, start point and velocity in the rig's body frame, turn rate.

    Positions and velocities are body-frame ``(x forward, y left)`` at the start [m, m/s]; ``turn_radps``
    is counter-clockwise (0: straight line).
    """

    target_id: int
    label: str
    t0_s: float
    duration_s: float
    p0_b_m: tuple[float, float]
    v0_b_mps: tuple[float, float]
    turn_radps: float = 0.0

    def state(self, t):
        """Body-frame position and velocity ``(N, 2)`` at times ``t`` (within the case)."""
        tau = np.asarray(t, float) - self.t0_s
        p0, v0 = np.array(self.p0_b_m), np.array(self.v0_b_mps)
        w = self.turn_radps
        if abs(w) < 1e-12:
            return p0 + tau[:, None] * v0, np.tile(v0, (len(tau), 1))
        R = rot2(w * tau)
        v = np.einsum("nij,j->ni", R, v0)
        # p = p0 + integral of R(w s) v0 ds = p0 + (1/w) J^-1 (R(w tau) - I) v0 with J = [[0,-1],[1,0]]
        Jinv = np.array([[0.0, 1.0], [-1.0, 0.0]])
        p = p0 + (np.einsum("ij,nj->ni", Jinv, v - v0)) / w
        return p, v


def default_cases() -> tuple:
    line = TargetCase(1, "line (CV)", 5.0, 10.0, (3.2, -1.0), (-0.08, 0.2))
    speed, radius = 0.25, 0.8
    arc = TargetCase(2, "arc (CTRV)", 20.0, 15.0, (2.8, -radius), (speed, 0.0), speed / radius)
    return (line, arc)


@dataclass(frozen=True)
class TargetObserverSim(SensorSim):
    """Camera + 2-D lidar detections of the targets, with their truth.

    Attributes (all chosen; S3 gives no noise figures)
    ----------
    camera_rate_hz, lidar_rate_hz : float
        30 Hz camera, 40 Hz lidar (UST-10LX scan rate); lidar stamps shifted by half a lidar period.
    camera_t_b_m, camera_pitch_down_deg : camera 1 m above the body origin (at ground level), 25 deg down.
    pixel_sigma_px : float
        1 px: detector centroid noise.
    range_sigma_m, bearing_sigma_deg : float
        0.02 m (UST-10LX accuracy +-40 mm as 2 sigma) and 0.25 deg (its angular resolution).
    range_rate_sigma_mps : float
        0.1 m/s: a range rate from a local fit over a few scans.
    plane_z_b_m : float
        Height of the tracked point (e.g. a marker on a small robot) [m].
    p_detect_camera, p_detect_lidar : float
        Detection probabilities per frame / scan (missed detections).
    p_outlier_lidar : float
        Probability that a lidar detection is clutter: range off by +-(0.3..1) m, bearing by +-(1..3) deg.
    """

    key: str = "target_tracking"
    cases: tuple = field(default_factory=default_cases)
    camera_rate_hz: float = 30.0
    lidar_rate_hz: float = 40.0
    camera_t_b_m: tuple = (0.30, 0.0, 1.0)
    camera_pitch_down_deg: float = 25.0
    lidar_z_b_m: float = 0.3
    plane_z_b_m: float = 0.05
    pixel_sigma_px: float = 1.0
    range_sigma_m: float = 0.02
    bearing_sigma_deg: float = 0.25
    range_rate_sigma_mps: float = 0.1
    p_detect_camera: float = 0.95
    p_detect_lidar: float = 0.95
    p_outlier_lidar: float = 0.01
    truth_rate_hz: float = 100.0

    def camera_config(self) -> CameraConfig:
        R = camera_axes_tilted(self.camera_pitch_down_deg)
        return CameraConfig.model_validate({
            "image_size_px": [640, 480],
            "intrinsics": {"fx_px": 500.0, "fy_px": 500.0, "cx_px": 320.0, "cy_px": 240.0},
            "distortion": {"model": "radtan", "coefficients": [-0.05, 0.01, 0.0, 0.0]},
            "extrinsics": {"axes": R.tolist(), "t_bc_m": list(self.camera_t_b_m)},
            "pixel_sigma_px": self.pixel_sigma_px,
        })

    def lidar_position_b(self) -> tuple:
        c = self.camera_t_b_m
        return (c[0] + S3_LIDAR_FROM_CAMERA_M[0], c[1] + S3_LIDAR_FROM_CAMERA_M[1], self.lidar_z_b_m)

    def simulate(self, sim, seed: int) -> SensorOutput:
        sc = sim.scenario
        D = float(sc.duration_s)
        for c in self.cases:
            if c.t0_s + c.duration_s > D:
                raise ConfigError(f"target case {c.label} ends at {c.t0_s + c.duration_s:g} s, after the run ({D:g} s)")
        heading = float(sc.initial_heading_deg)
        yaw = np.radians(90.0 - heading)
        Rwb = rot2(yaw)
        cam = CameraModel.from_config(self.camera_config())
        l_b = np.array(self.lidar_position_b())
        rng_c, rng_l = stream(seed, "target_tracking.camera"), stream(seed, "target_tracking.lidar")
        rng_d, rng_o = stream(seed, "target_tracking.detection"), stream(seed, "target_tracking.outliers")
        cam_rows, lid_rows, truth_rows = [], [], []
        for c in self.cases:
            t_end = c.t0_s + c.duration_s
            # camera frames
            tc = np.arange(np.ceil(c.t0_s * self.camera_rate_hz), np.floor(t_end * self.camera_rate_hz) + 1) / self.camera_rate_hz
            p_b, _ = c.state(tc)
            P_b = np.column_stack([p_b, np.full(len(tc), self.plane_z_b_m)])
            pc = cam.body_to_camera(P_b)
            uv = cam.project(pc) + rng_c.normal(0.0, self.pixel_sigma_px, (len(tc), 2))
            keep = (pc[:, 2] > 0.1) & cam.in_image(uv) & (rng_d.random(len(tc)) < self.p_detect_camera)
            cam_rows.append(pd.DataFrame({"t_s": tc[keep], "target_id": c.target_id, "u_px": uv[keep, 0], "v_px": uv[keep, 1]}))
            # lidar scans, half a period after the camera grid
            ph = 0.5 / self.lidar_rate_hz
            k0, k1 = np.ceil((c.t0_s - ph) * self.lidar_rate_hz), np.floor((t_end - ph) * self.lidar_rate_hz)
            tl = np.arange(k0, k1 + 1) / self.lidar_rate_hz + ph
            p_b, v_b = c.state(tl)
            d = p_b - l_b[:2]
            r = np.hypot(d[:, 0], d[:, 1])
            b = np.arctan2(d[:, 1], d[:, 0])
            rr = np.einsum("ni,ni->n", d, v_b) / r
            n = len(tl)
            r_m = r + rng_l.normal(0.0, self.range_sigma_m, n)
            b_m = b + rng_l.normal(0.0, np.radians(self.bearing_sigma_deg), n)
            rr_m = rr + rng_l.normal(0.0, self.range_rate_sigma_mps, n)
            out = rng_o.random(n) < self.p_outlier_lidar
            sgn = np.where(rng_o.random((n, 2)) < 0.5, -1.0, 1.0)
            r_m = np.where(out, r_m + sgn[:, 0] * rng_o.uniform(0.3, 1.0, n), r_m)
            b_m = np.where(out, b_m + sgn[:, 1] * np.radians(rng_o.uniform(1.0, 3.0, n)), b_m)
            keep = rng_d.random(n) < self.p_detect_lidar
            lid_rows.append(pd.DataFrame({"t_s": tl[keep], "target_id": c.target_id, "range_m": r_m[keep],
                                          "bearing_rad": b_m[keep], "range_rate_mps": rr_m[keep]}))
            tt = np.arange(np.ceil(c.t0_s * self.truth_rate_hz), np.floor(t_end * self.truth_rate_hz) + 1) / self.truth_rate_hz
            p_b, v_b = c.state(tt)
            p_w, v_w = p_b @ Rwb.T, v_b @ Rwb.T
            truth_rows.append(pd.DataFrame({"t_s": tt, "target_id": c.target_id, "e_m": p_w[:, 0], "n_m": p_w[:, 1],
                                            "ve_mps": v_w[:, 0], "vn_mps": v_w[:, 1]}))

        def merge(rows):
            return pd.concat(rows, ignore_index=True).sort_values(["t_s", "target_id"], kind="stable").reset_index(drop=True)

        cfg = TargetTrackingConfig(
            file="target_camera.csv", lidar_file="target_lidar.csv", camera=self.camera_config().model_dump(mode="json"),
            lidar=TargetLidarMount(position_b_m=tuple(float(x) for x in l_b), yaw_deg=0.0), plane_z_b_m=self.plane_z_b_m,
            noise=TargetNoise(pixel_sigma_px=self.pixel_sigma_px, range_sigma_m=self.range_sigma_m,
                              bearing_sigma_deg=self.bearing_sigma_deg, range_rate_sigma_mps=self.range_rate_sigma_mps),
            rig=FixedRigPose(e_m=0.0, n_m=0.0, heading_deg=heading), truth_file="truth_target.csv")
        readme = (
            "### Target tracking (S3)\n\n"
            f"Fixed rig (heading {heading:g} deg) with a camera ({self.camera_rate_hz:g} Hz, 640x480, f = 500 px, radial "
            f"distortion k1 = -0.05, k2 = 0.01; {self.camera_t_b_m[2]:g} m above the ground, pitched {self.camera_pitch_down_deg:g} deg "
            f"down) and a level 2-D lidar ({self.lidar_rate_hz:g} Hz) at the S3 offset dx = 0.151 m, dy = 0.015 m from the camera. "
            "Targets: " + "; ".join(f"id {c.target_id} {c.label} from {c.t0_s:g} s for {c.duration_s:g} s" for c in self.cases) + ".\n\n"
            f"Noise (chosen; S3 gives none): pixel {self.pixel_sigma_px:g} px, range {self.range_sigma_m:g} m, bearing "
            f"{self.bearing_sigma_deg:g} deg, range rate {self.range_rate_sigma_mps:g} m/s, all white; detection probabilities "
            f"{self.p_detect_camera:g} (camera) and {self.p_detect_lidar:g} (lidar); lidar clutter with probability "
            f"{self.p_outlier_lidar:g} (range off by 0.3-1 m, bearing by 1-3 deg). Tracked point on the plane "
            f"z_b = {self.plane_z_b_m:g} m. Files: target_camera.csv, target_lidar.csv, truth_target.csv ({self.truth_rate_hz:g} Hz).\n"
        )
        return SensorOutput(self.key, cfg, {"target_camera.csv": merge(cam_rows), "target_lidar.csv": merge(lid_rows),
                                            "truth_target.csv": merge(truth_rows)}, readme)


@dataclass(frozen=True)
class TargetS3(Scenario):
    """S3: a stationary rig observing a target (a line, then an arc); see the module docstring."""

    name: str = "target-s3"
    description: str = "S3: fixed rig with camera and 2-D lidar tracking a moving target (CV line, CTRV arc)"
    origin_lat_deg: float = 55.70
    origin_lon_deg: float = 37.53
    origin_h_m: float = 150.0
    duration_s: float = 40.0
    truth_rate_hz: float = 10.0
    initial_heading_deg: float = 60.0
    sensors: tuple = (TargetObserverSim(),)

    def route(self) -> Route:
        profile = MotionProfile([Segment(float(self.duration_s), label="stationary rig", tag="still")],
                                InitialMotion(course_deg=self.initial_heading_deg))
        return Route(profile, (), {"still": (0.0, float(self.duration_s))}, {})

    def assumptions(self) -> list[str]:
        return ["The rig never moves; its IMU and GNSS are simulated as for any scenario and are not needed by "
                "the tracker, which takes the surveyed rig pose from dataset.yaml (target_tracking.rig)."]
