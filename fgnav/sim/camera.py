"""Synthetic camera riding on a simulated trajectory: 3-D landmarks projected with noise, lost tracks
and outlier matches, written as ``features.csv`` (see :mod:`fgnav.vision.features`).

Landmarks are scattered beside the route (every ``spacing_m`` of travel, one on each side at a random
lateral offset, along-track jitter and height); a frame sees those in front of the camera within
``max_range_m`` whose projection falls inside the image.  A landmark keeps its track id while it stays
visible; with probability ``p_lost`` per frame its track is lost, and when it is seen again it gets a
new id (as a real tracker would).  With probability ``p_outlier`` an observation is a wrong match: a
uniformly random pixel under the same track id.  Pixel noise is white, ``pixel_sigma_px`` per axis.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from ..config import CameraStreamConfig
from ..earth import LocalFrame
from ..vision.camera import CameraConfig, CameraModel
from .rng import stream
from .sensors import SensorOutput, SensorSim


def body_poses_w(sim, t_s):
    """True body attitude ``R_wb`` (N,3,3) and position ``p_w`` (N,3) in the working frame at ``t_s``."""
    sc = sim.scenario
    fr = LocalFrame(sc.origin_lat_deg, sc.origin_lon_deg, sc.origin_h_m)
    k = sim.trajectory.kinematics(t_s)
    p_w = fr.geodetic_to_w(k.lat_deg, k.lon_deg, k.h_m)
    R_wb = fr.R_wn(k.lat_deg, k.lon_deg) @ k.R_nb
    v_w = np.einsum("nij,nj->ni", fr.R_wn(k.lat_deg, k.lon_deg), k.v_n)
    return R_wb, p_w, v_w


@dataclass(frozen=True)
class CameraSim(SensorSim):
    """A forward-looking camera delivering tracked features (all figures chosen, documented in the README).

    Attributes
    ----------
    rate_hz : float
        Frame (keyframe) rate; 2 Hz by default, the rate of a front end's keyframes.
    fx_px, size_px, distortion : intrinsics (640x480, f = 450 px, mild radial-tangential distortion)
    t_bc_m : camera position in the body frame [m]; axes RDF (looking forward, level)
    pixel_sigma_px : float
    spacing_m, lateral_m, height_m : landmark layout beside the route [m]
    max_range_m : float
    p_lost, p_outlier : float
    time_offset_s : float
        Written into the calibration; the camera's stamps are ``t - time_offset_s``.
    """

    key: str = "camera"
    rate_hz: float = 2.0
    fx_px: float = 450.0
    size_px: tuple = (640, 480)
    distortion: tuple = (-0.08, 0.02, 0.0005, -0.0003)
    t_bc_m: tuple = (1.5, 0.0, 1.3)
    pixel_sigma_px: float = 1.0
    spacing_m: float = 4.0
    lateral_m: tuple = (4.0, 25.0)
    height_m: tuple = (-1.0, 8.0)
    max_range_m: float = 80.0
    p_lost: float = 0.05
    p_outlier: float = 0.01
    time_offset_s: float = 0.0

    def camera_config(self) -> CameraConfig:
        w, h = self.size_px
        return CameraConfig.model_validate({
            "image_size_px": [w, h],
            "intrinsics": {"fx_px": self.fx_px, "fy_px": self.fx_px, "cx_px": w / 2, "cy_px": h / 2},
            "distortion": {"model": "radtan", "coefficients": list(self.distortion)},
            "extrinsics": {"axes": "RDF", "t_bc_m": list(self.t_bc_m)},
            "time_offset_s": self.time_offset_s, "pixel_sigma_px": self.pixel_sigma_px,
        })

    def landmarks(self, sim, seed: int) -> np.ndarray:
        """Landmark positions ``(L, 3)`` in the working frame beside the route."""
        D = float(sim.scenario.duration_s)
        t = np.arange(0.0, D + 1e-9, 0.1)
        R_wb, p_w, v_w = body_poses_w(sim, t)
        speed = np.linalg.norm(v_w, axis=1)
        dist = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * 0.1)])
        marks = np.arange(0.0, dist[-1], self.spacing_m)
        idx = np.clip(np.searchsorted(dist, marks), 0, len(t) - 1)
        rng = stream(seed, "camera.landmarks")
        fwd = R_wb[idx][:, :, 0]
        left = R_wb[idx][:, :, 1]
        up = np.array([0.0, 0.0, 1.0])
        out = []
        for side in (1.0, -1.0):
            n = len(idx)
            lat = side * rng.uniform(*self.lateral_m, n)
            along = rng.uniform(-0.5, 0.5, n) * self.spacing_m
            hgt = rng.uniform(*self.height_m, n)
            out.append(p_w[idx] + lat[:, None] * left + along[:, None] * fwd + hgt[:, None] * up)
        # a few landmarks around the start so that a stationary start sees something
        n0 = 40
        ang = rng.uniform(-0.6, 0.6, n0)
        rr = rng.uniform(10.0, 60.0, n0)
        f0, l0 = R_wb[0][:, 0], R_wb[0][:, 1]
        out.append(p_w[0] + (rr * np.cos(ang))[:, None] * f0 + (rr * np.sin(ang))[:, None] * l0
                   + rng.uniform(*self.height_m, n0)[:, None] * up)
        return np.vstack(out)

    def simulate(self, sim, seed: int) -> SensorOutput:
        cfg = self.camera_config()
        cam = CameraModel.from_config(cfg)
        L = self.landmarks(sim, seed)
        tree = cKDTree(L)
        D = float(sim.scenario.duration_s)
        t = np.arange(int(np.floor(D * self.rate_hz)) + 1) / self.rate_hz
        R_wb, p_w, _ = body_poses_w(sim, t)
        rng_n, rng_l, rng_o = stream(seed, "camera.noise"), stream(seed, "camera.lost"), stream(seed, "camera.outliers")
        track_of = np.full(len(L), -1)
        next_id = 0
        rows_t, rows_id, rows_uv, rows_out, rows_lm = [], [], [], [], []
        w, h = cam.size_px
        for k, tk in enumerate(t):
            R_wc = R_wb[k] @ cam.R_bc
            c_w = p_w[k] + R_wb[k] @ cam.t_bc
            near = np.array(tree.query_ball_point(c_w, self.max_range_m), dtype=int)
            seen = np.zeros(len(L), bool)
            if len(near):
                pc = (L[near] - c_w) @ R_wc
                front = pc[:, 2] > 1.0
                near, pc = near[front], pc[front]
                uv = cam.project(pc) if len(pc) else np.empty((0, 2))
                vis = cam.in_image(uv, margin_px=2.0)
                near, uv = near[vis], uv[vis]
                seen[near] = True
            lost = track_of >= 0
            lost &= ~seen | (rng_l.random(len(L)) < self.p_lost)
            track_of[lost] = -1
            if not len(near):
                continue
            new = track_of[near] < 0
            track_of[near[new]] = next_id + np.arange(int(new.sum()))
            next_id += int(new.sum())
            z = uv + rng_n.normal(0.0, self.pixel_sigma_px, uv.shape)
            out = rng_o.random(len(near)) < self.p_outlier
            z[out] = rng_o.uniform([0.0, 0.0], [w - 1.0, h - 1.0], (int(out.sum()), 2))
            rows_t.append(np.full(len(near), tk - cam.time_offset_s))
            rows_id.append(track_of[near])
            rows_uv.append(z)
            rows_out.append(out)
            rows_lm.append(near)
        tt, ids, uv = np.concatenate(rows_t), np.concatenate(rows_id), np.vstack(rows_uv)
        order = np.lexsort((ids, tt))
        feats = pd.DataFrame({"t_s": tt[order], "track_id": ids[order], "u_px": uv[order, 0], "v_px": uv[order, 1]})
        truth = pd.DataFrame({"t_s": tt[order], "track_id": ids[order], "landmark_id": np.concatenate(rows_lm)[order],
                              "outlier": np.concatenate(rows_out)[order].astype(int)})
        lms = pd.DataFrame({"landmark_id": np.arange(len(L)), "e_m": L[:, 0], "n_m": L[:, 1], "u_m": L[:, 2]})
        section = CameraStreamConfig(file="features.csv", calibration=None, model=cfg.model_dump(mode="json"), rate_hz=self.rate_hz)
        per_frame = feats.groupby("t_s").size()
        readme = (
            "### Camera (synthetic)\n\n"
            f"Forward-looking camera at {list(self.t_bc_m)} m (body), {w}x{h} px, f = {self.fx_px:g} px, radial-tangential "
            f"distortion {list(self.distortion)}, {self.rate_hz:g} Hz frames. {len(L)} landmarks beside the route "
            f"(every {self.spacing_m:g} m of travel on each side, {self.lateral_m[0]:g}-{self.lateral_m[1]:g} m lateral, "
            f"heights {self.height_m[0]:g}-{self.height_m[1]:g} m), seen up to {self.max_range_m:g} m. Pixel noise "
            f"{self.pixel_sigma_px:g} px (white); a track is lost with probability {self.p_lost:g} per frame (re-detected "
            f"under a new id); wrong matches (uniform random pixel) with probability {self.p_outlier:g}. "
            f"{len(feats)} observations in {next_id} tracks, median {int(per_frame.median())} per frame. "
            "Truth: truth_landmarks.csv, truth_features.csv (landmark and outlier flag of every observation).\n"
        )
        return SensorOutput(self.key, section, {"features.csv": feats, "truth_features.csv": truth, "truth_landmarks.csv": lms}, readme)
