"""Preset ``mav-indoor``: a micro aerial vehicle flying in a room, with an IMU and a camera and nothing else.

What it writes (no GNSS):

- ``imu.csv``: a MEMS IMU at 200 Hz (EuRoC's ADIS16448 class of figures, below);
- ``features.csv`` + ``camera.yaml``: a forward camera at 20 Hz in its own conventions (OpenCV axes x right,
  y down, z along the optical axis; the mount slightly pitched down and off the IMU), a radial-tangential
  (or equidistant, ``lens="equidistant"``) lens, 0.7 px pixel noise; features as measured (distorted)
  pixels, or with ``coordinates="normalised"`` as undistorted normalised coordinates ``x_norm, y_norm``
  (what a front end that undistorts writes; on a wide-angle lens some fall outside the pixel grid);
- ``truth.csv``, ``truth_imu_bias.csv``, ``truth_features.csv`` (landmark and outlier flag of every
  observation), ``truth_landmarks.csv``.

Motion: ``static_s`` at rest (the start a VIO system initialises on), then a smooth Lissajous flight
(C2 quintic ramp into it) of about 1 m/s with yaw swings and a few degrees of roll and pitch, so every
axis of the IMU is excited.  Every quantity is analytic (values and two derivatives), so the ideal IMU
of :mod:`fgnav.sim.imu` is exact.

Tracks (a KLT-style front end, modelled): the walls, floor and ceiling carry random texture points; a
frame keeps the tracks whose point is still in view and not lost (probability ``p_lost`` per frame)
and tops them up to ``tracks_per_frame`` from the visible untracked points (a lost point found again gets
a new id).  A wrong match (probability ``p_outlier`` per observation) moves the observation 5-40 px in a
random direction.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from ..config import CameraStreamConfig, DatasetConfig, ImuConfig, Origin, TruthConfig
from ..earth import radii_of_curvature
from ..io import atomic
from ..io.dataset import imu_frame, write_dataset
from ..recording import Truth
from ..vision.camera import CameraConfig, CameraModel, camera_axes_tilted, dump_camera_config
from .imu import ideal_imu
from .imu_errors import ImuSpec, measure, realise_errors
from .rng import stream
from .scenario import Route, Scenario
from .trajectory import Kinematics

#: MAV-class MEMS figures (EuRoC's ADIS16448 datasheet densities: gyro 1.7e-4 rad/s/sqrt(Hz) = 0.58
#: deg/sqrt(h), accel 2e-3 m/s^2/sqrt(Hz) = 0.12 m/s/sqrt(h)); turn-on biases assumed
MAV_MEMS = dict(
    rate_hz=200.0,
    gyro_arw_deg_per_sqrt_h=0.58,
    accel_vrw_mps_per_sqrt_h=0.12,
    gyro_bias_initial_sigma_deg_per_h=300.0,
    accel_bias_initial_sigma_mps2=0.05,
    gyro_bias_instability_deg_per_h=10.0,
    gyro_bias_corr_time_s=300.0,
    accel_bias_instability_mps2=0.002,
    accel_bias_corr_time_s=300.0,
)


def smooth_ramp(t, t0: float, T: float):
    """Quintic ramp 0 -> 1 over ``[t0, t0 + T]`` and its two derivatives (C2: starts and ends at rest)."""
    s = np.clip((np.asarray(t, float) - t0) / T, 0.0, 1.0)
    inside = (s > 0) & (s < 1)
    w = 10 * s**3 - 15 * s**4 + 6 * s**5
    dw = np.where(inside, (30 * s**2 - 60 * s**3 + 30 * s**4) / T, 0.0)
    ddw = np.where(inside, (60 * s - 180 * s**2 + 120 * s**3) / T**2, 0.0)
    return w, dw, ddw


class MavFlight:
    """True motion of the MAV's IMU (duck-types :class:`fgnav.sim.trajectory.Trajectory`).

    Each channel is ``x(t) = w(t) A sin(omega (t - t_s) + phi) - w(t) A sin(phi)`` with ``w`` the ramp
    (:func:`smooth_ramp`) from the end of the static start; positions in local ENU metres about the start,
    heading and tilts in radians.
    """

    def __init__(self, lat0_deg, lon0_deg, h0_m, heading0_deg: float, static_s: float, ramp_s: float,
                 channels: dict[str, tuple[float, float, float]]):
        self.lat0, self.lon0, self.h0 = np.radians(lat0_deg), np.radians(lon0_deg), float(h0_m)
        self.psi0 = np.radians(heading0_deg)
        self.ts, self.T = float(static_s), float(ramp_s)
        self.ch = channels  # name -> (amplitude, omega rad/s, phase rad)
        M, N = radii_of_curvature(float(lat0_deg))
        self.M, self.N = float(M), float(N)

    def _channel(self, name, t):
        A, om, ph = self.ch[name]
        w, dw, ddw = smooth_ramp(t, self.ts, self.T)
        tau = t - self.ts
        f = A * (np.sin(om * tau + ph) - np.sin(ph))
        df = A * om * np.cos(om * tau + ph)
        ddf = -A * om**2 * np.sin(om * tau + ph)
        return w * f, dw * f + w * df, ddw * f + 2 * dw * df + w * ddf

    def position_w(self, t) -> np.ndarray:
        """ENU position about the start [m] (N, 3)."""
        t = np.asarray(t, float).ravel()
        return np.column_stack([self._channel(c, t)[0] for c in ("e", "n", "u")])

    def kinematics(self, t) -> Kinematics:
        t = np.asarray(t, float).ravel()
        e, n, u = (self._channel(c, t) for c in ("e", "n", "u"))
        r, p, y = (self._channel(c, t) for c in ("roll", "pitch", "yaw"))
        h = self.h0 + u[0]
        lat = self.lat0 + n[0] / (self.M + self.h0)
        lon = self.lon0 + e[0] / ((self.N + self.h0) * np.cos(self.lat0))
        v_n = np.column_stack([e[1], n[1], u[1]])
        dv_n = np.column_stack([e[2], n[2], u[2]])
        rph = np.column_stack([r[0], p[0], self.psi0 + y[0]])
        drph = np.column_stack([r[1], p[1], y[1]])
        return Kinematics(t, lat, lon, h, v_n, dv_n, rph, drph)

    def truth(self, t) -> Truth:
        return self.kinematics(t).truth()

    def distance_m(self, t0: float, t1: float, step_s: float = 0.01) -> float:
        t = np.arange(t0, t1 + 1e-9, step_s)
        return float(np.trapezoid(np.linalg.norm(self.kinematics(t).v_n, axis=1), t))

    def poses_w(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``R_wb`` (N, 3, 3) and ``p_w`` (N, 3) in the working frame (ENU at the start) at ``t``."""
        from ..transform import euler_to_R_nb

        rph = np.degrees(self.kinematics(t).rph_rad)
        return euler_to_R_nb(rph[:, 0], rph[:, 1], rph[:, 2]), self.position_w(t)


def room_texture(room_m, density_per_m2: float, rng) -> np.ndarray:
    """Random texture points on the walls, floor and ceiling of a box ``((e0, e1), (n0, n1), (u0, u1))`` [m]."""
    (e0, e1), (n0, n1), (u0, u1) = room_m
    faces = [(0, e0), (0, e1), (1, n0), (1, n1), (2, u0), (2, u1)]
    lim = np.array([[e0, e1], [n0, n1], [u0, u1]])
    out = []
    for axis, val in faces:
        others = [a for a in range(3) if a != axis]
        area = np.prod([lim[a, 1] - lim[a, 0] for a in others])
        m = rng.poisson(density_per_m2 * area)
        P = np.empty((m, 3))
        P[:, axis] = val
        for a in others:
            P[:, a] = rng.uniform(lim[a, 0], lim[a, 1], m)
        out.append(P)
    return np.vstack(out)


@dataclass(frozen=True)
class MavIndoor(Scenario):
    """An indoor MAV flight with an IMU and a camera (see the module docstring).

    Attributes
    ----------
    static_s, ramp_s : float
        Rest at the start, then the ramp into the flight [s].
    room_m : box the MAV flies in, ENU about its start [m]
    texture_per_m2 : float
        Texture points per square metre of wall, floor and ceiling.
    rate_hz, size_px, fx_px, lens, distortion : camera frames and lens (``radtan``: OpenCV k1, k2, p1, p2;
        ``equidistant``: k1..k4)
    t_bc_m, pitch_down_deg : camera mount (optical centre in the body frame, tilt of the optical axis)
    pixel_sigma_px, tracks_per_frame, p_lost, p_outlier : the front end
    coordinates : ``pixels`` (u_px, v_px as measured) or ``normalised`` (undistorted x_norm, y_norm)
    """

    name: str = "mav-indoor"
    description: str = "simulated indoor MAV flight: MEMS IMU and a camera's feature tracks, no GNSS"
    origin_lat_deg: float = 47.3769
    origin_lon_deg: float = 8.5417
    origin_h_m: float = 410.0
    duration_s: float = 40.0
    truth_rate_hz: float = 100.0
    imu: ImuSpec = field(default_factory=lambda: ImuSpec(**MAV_MEMS))
    heading0_deg: float = 30.0
    static_s: float = 4.0
    ramp_s: float = 3.0
    room_m: tuple = ((-4.0, 4.0), (-3.0, 3.0), (-1.2, 2.0))
    texture_per_m2: float = 15.0
    rate_hz: float = 20.0
    size_px: tuple = (752, 480)
    fx_px: float = 458.0
    lens: Literal["radtan", "equidistant"] = "radtan"
    distortion: tuple = (-0.28, 0.074, 0.0002, 0.00002)
    t_bc_m: tuple = (0.07, -0.02, 0.01)
    pitch_down_deg: float = 5.0
    pixel_sigma_px: float = 0.7
    tracks_per_frame: int = 150
    p_lost: float = 0.03
    p_outlier: float = 0.05
    coordinates: Literal["pixels", "normalised"] = "pixels"

    def route(self) -> Route:
        return Route(None, (), {"static": (0.0, self.static_s)}, {})

    def flight(self) -> MavFlight:
        ch = {"e": (1.8, 2 * np.pi / 11.0, 0.0), "n": (1.3, 2 * np.pi / 7.0, 0.6), "u": (0.4, 2 * np.pi / 5.0, 0.0),
              "roll": (np.radians(4.0), 2 * np.pi / 3.1, 0.3), "pitch": (np.radians(3.0), 2 * np.pi / 3.7, 1.1),
              "yaw": (np.radians(40.0), 2 * np.pi / 13.0, 0.0)}
        return MavFlight(self.origin_lat_deg, self.origin_lon_deg, self.origin_h_m, self.heading0_deg,
                         self.static_s, self.ramp_s, ch)

    def camera_config(self) -> CameraConfig:
        w, h = self.size_px
        model = "fisheye" if self.lens == "equidistant" else "radtan"
        R_bc = camera_axes_tilted(self.pitch_down_deg)
        return CameraConfig.model_validate({
            "image_size_px": [w, h],
            "intrinsics": {"fx_px": self.fx_px, "fy_px": self.fx_px, "cx_px": w / 2, "cy_px": h / 2},
            "distortion": {"model": model, "coefficients": list(self.distortion)},
            "extrinsics": {"axes": R_bc.tolist(), "t_bc_m": list(self.t_bc_m)},
            "time_offset_s": 0.0, "pixel_sigma_px": self.pixel_sigma_px,
        })

    def features(self, traj: MavFlight, seed: int):
        """``(features, truth_features, landmarks)`` tables of the flight (see the module docstring)."""
        cam = CameraModel.from_config(self.camera_config())
        L = room_texture(self.room_m, self.texture_per_m2, stream(seed, "mav.texture"))
        t = np.arange(int(np.floor(self.duration_s * self.rate_hz + 1e-9)) + 1) / self.rate_hz
        R_wb, p_w = traj.poses_w(t)
        rng_n, rng_l, rng_o, rng_s = (stream(seed, f"mav.camera.{s}") for s in ("noise", "lost", "outliers", "spawn"))
        w, h = cam.size_px
        track_of = np.full(len(L), -1)
        next_id = 0
        rows = []
        for k, tk in enumerate(t):
            R_wc = R_wb[k] @ cam.R_bc
            c_w = p_w[k] + R_wb[k] @ cam.t_bc
            pc = (L - c_w) @ R_wc
            front = np.flatnonzero((pc[:, 2] > 0.3) & (np.linalg.norm(pc, axis=1) < 15.0))
            uv = cam.project(pc[front])
            vis = cam.in_image(uv, margin_px=3.0)
            visible, uv = front[vis], uv[vis]
            seen = np.zeros(len(L), bool)
            seen[visible] = True
            alive = track_of >= 0
            track_of[alive & (~seen | (rng_l.random(len(L)) < self.p_lost))] = -1
            tracked = visible[track_of[visible] >= 0]
            free = visible[track_of[visible] < 0]
            n_new = min(max(self.tracks_per_frame - len(tracked), 0), len(free))
            born = rng_s.choice(free, n_new, replace=False) if n_new else np.empty(0, int)
            track_of[born] = next_id + np.arange(n_new)
            next_id += n_new
            use = track_of[visible] >= 0
            lm, z = visible[use], uv[use] + rng_n.normal(0.0, self.pixel_sigma_px, (int(use.sum()), 2))
            out = rng_o.random(len(lm)) < self.p_outlier
            ang = rng_o.uniform(0, 2 * np.pi, int(out.sum()))
            mag = rng_o.uniform(5.0, 40.0, int(out.sum()))
            z[out] = np.clip(z[out] + mag[:, None] * np.column_stack([np.cos(ang), np.sin(ang)]), 0.0, [w - 1.0, h - 1.0])
            rows.append((np.full(len(lm), tk), track_of[lm], z, out, lm))
        tt, ids, uv, out, lm = (np.concatenate([r[i] for r in rows]) for i in range(5))
        order = np.lexsort((ids, tt))
        tt, ids, uv, out, lm = tt[order], ids[order], uv[order], out[order], lm[order]
        if self.coordinates == "normalised":
            xn = np.linalg.solve(cam.K, np.column_stack([cam.undistort(uv), np.ones(len(uv))]).T).T
            feats = pd.DataFrame({"t_s": tt, "track_id": ids, "x_norm": xn[:, 0] / xn[:, 2], "y_norm": xn[:, 1] / xn[:, 2]})
        else:
            feats = pd.DataFrame({"t_s": tt, "track_id": ids, "u_px": uv[:, 0], "v_px": uv[:, 1]})
        truth = pd.DataFrame({"t_s": tt, "track_id": ids, "landmark_id": lm, "outlier": out.astype(int)})
        lms = pd.DataFrame({"landmark_id": np.arange(len(L)), "e_m": L[:, 0], "n_m": L[:, 1], "u_m": L[:, 2]})
        return feats, truth, lms

    def simulate_dataset(self, out_dir, seed: int = 0) -> Path:
        traj = self.flight()
        spec = self.imu
        D = float(self.duration_s)
        t = np.arange(int(round(D * spec.rate_hz)) + 1) / spec.rate_hz
        gyro_b, accel_b = ideal_imu(traj, t, 1.0 / spec.rate_hz)
        errors = realise_errors(spec, t, seed) if spec.errors else None
        gyro_s, accel_s = measure(spec, gyro_b, accel_b, errors)
        t_truth = np.arange(int(np.floor(D * self.truth_rate_hz + 1e-9)) + 1) / self.truth_rate_hz
        feats, truth_feats, lms = self.features(traj, seed)
        tables = {"truth_features.csv": truth_feats, "truth_landmarks.csv": lms}
        if errors is not None:
            idx = np.arange(0, len(t), int(spec.rate_hz) // 10)  # 10 Hz
            bg, ba = errors.gyro_bias_s[idx] @ spec.R_bs.T, errors.accel_bias_s[idx] @ spec.R_bs.T
            tables["truth_imu_bias.csv"] = pd.DataFrame(
                {"t_s": t[idx], **{f"bg{a}_radps": bg[:, i] for i, a in enumerate("xyz")},
                 **{f"ba{a}_mps2": ba[:, i] for i, a in enumerate("xyz")}})
        tables["features.csv"] = feats
        cfg = DatasetConfig(
            name=self.name, description=self.description,
            origin=Origin(lat_deg=self.origin_lat_deg, lon_deg=self.origin_lon_deg, h_m=self.origin_h_m),
            imu=ImuConfig(file="imu.csv", format="rate", rate_hz=spec.rate_hz, axes=spec.yaml_axes, noise=spec.noise),
            truth=TruthConfig(file="truth.csv", description="exact simulated trajectory of the IMU (body origin)"),
            camera=CameraStreamConfig(file="features.csv", calibration="camera.yaml", rate_hz=self.rate_hz),
        )
        out = write_dataset(out_dir, cfg, imu_frame(t, gyro_s, accel_s), truth=traj.truth(t_truth),
                            extra_tables=tables, readme=self._readme(seed, traj, feats, truth_feats))
        atomic.write_text(Path(out_dir) / "camera.yaml", dump_camera_config(self.camera_config()))
        return out

    def _readme(self, seed, traj, feats, truth_feats) -> str:
        D = float(self.duration_s)
        per_frame = feats.groupby("t_s").size()
        lengths = feats.groupby("track_id").size()
        v = np.linalg.norm(traj.kinematics(np.arange(0, D, 0.05)).v_n, axis=1)
        i = self.imu
        return "\n".join([
            f"# {self.name} (simulated)\n", f"{self.description}.\n",
            f"Generated by `fgnav simulate {self.name} --seed {seed}`: {D:g} s, at rest for the first {self.static_s:g} s, "
            f"then a Lissajous flight in a {np.ptp(self.room_m[0]):g} x {np.ptp(self.room_m[1]):g} x {np.ptp(self.room_m[2]):g} m "
            f"room, {traj.distance_m(0.0, D):.1f} m flown, top speed {v.max():.2f} m/s. No GNSS.\n",
            f"- IMU {i.rate_hz:g} Hz (FLU): gyro ARW {i.gyro_arw_deg_per_sqrt_h:g} deg/sqrt(h), turn-on bias "
            f"{i.gyro_bias_initial_sigma_deg_per_h:g} deg/h; accel VRW {i.accel_vrw_mps_per_sqrt_h:g} m/s/sqrt(h), turn-on "
            f"bias {i.accel_bias_initial_sigma_mps2:g} m/s^2 (assumed, MAV-class MEMS).",
            f"- Camera {self.rate_hz:g} Hz, {self.size_px[0]}x{self.size_px[1]} px, f = {self.fx_px:g} px, {self.lens} lens "
            f"{list(self.distortion)}, OpenCV axes, pitched {self.pitch_down_deg:g} deg down, at {list(self.t_bc_m)} m "
            f"(camera.yaml). Pixel noise {self.pixel_sigma_px:g} px.",
            f"- Features ({self.coordinates}): {len(feats)} observations, {len(lengths)} tracks, median "
            f"{int(per_frame.median())} per frame, track length median {int(lengths.median())} frames (90 % "
            f"{int(lengths.quantile(0.9))}); wrong matches {truth_feats['outlier'].mean() * 100:.1f} % (5-40 px off).",
            "- Truth: truth.csv (IMU), truth_imu_bias.csv, truth_features.csv (landmark, outlier), truth_landmarks.csv.",
            "", "Run with `fgnav run DATASET --out OUT`; evaluate with `fgnav evaluate OUT --truth DATASET/truth.csv "
            "--align se3` (docs/camera-lidar.md).\n"])
