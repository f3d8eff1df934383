"""Synthetic lidar riding on a simulated trajectory: open3d ``RaycastingScene`` on a synthetic scene.

Scenes (:func:`street_mesh`, :func:`corridor_mesh`) are triangle meshes in the working frame built
along the route: a street is a ground plane with building blocks of random width, depth and height on
both sides, gaps between them and poles at the kerb (every direction constrained); a corridor is two
plain parallel walls with floor and ceiling (nothing constrains the motion along it: the degenerate
case).  A scan is a set of rays from the lidar (pose from the truth and the lidar-to-body extrinsic)
at ``elevations_deg`` x ``azimuth_step_deg``; returns get white range noise.  With ``sweep=True`` the
lidar rotates: each azimuth fires at its own time within the scan period from the pose at that time,
and the points are given in the lidar frame of their firing time, as a real rotating lidar delivers
them (motion distortion), with that time offset in a fourth column ``t_rel_s``.

Files: ``scans/NNNNNN.npy`` (float32, ``x, y, z[, t_rel_s]`` in the lidar frame, metres), ``scans.csv``
(``t_s, file``: the scan's end time, which is also the frame of reference of a deskewed scan).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..config import LidarExtrinsics, LidarStreamConfig
from ..extras import require_extra
from ..transform import axes_to_R_bs
from .camera import body_poses_w
from .rng import stream
from .sensors import SensorOutput, SensorSim


def _box(center, size, yaw):
    o3d = require_extra("open3d")  # fgnav[lidar]

    m = o3d.geometry.TriangleMesh.create_box(*size)
    m.translate(-np.asarray(size) / 2)
    c, s = np.cos(yaw), np.sin(yaw)
    m.rotate(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), center=np.zeros(3))
    m.translate(np.asarray(center))
    return m


def _route_samples(R_wb, p_w, v_w, dt, spacing_m):
    speed = np.linalg.norm(v_w, axis=1)
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dt)])
    marks = np.arange(0.0, dist[-1] + spacing_m, spacing_m)
    return np.clip(np.searchsorted(dist, marks), 0, len(p_w) - 1)


def street_mesh(R_wb, p_w, v_w, dt, rng, width_m=8.0, ground_z_m=-1.0):
    """Street along the route: ground, building blocks on both sides with gaps, kerb poles."""
    o3d = require_extra("open3d")  # fgnav[lidar]

    mesh = o3d.geometry.TriangleMesh()
    idx = _route_samples(R_wb, p_w, v_w, dt, 6.0)
    for i in idx:
        fwd, left = R_wb[i][:, 0].copy(), R_wb[i][:, 1].copy()
        fwd[2] = left[2] = 0.0
        fwd /= np.linalg.norm(fwd)
        left /= np.linalg.norm(left)
        yaw = np.arctan2(fwd[1], fwd[0])
        base = p_w[i] + np.array([0.0, 0.0, ground_z_m])
        mesh += _box(base + np.array([0, 0, -0.05]), (8.0, 2 * width_m + 30.0, 0.1), yaw)  # ground tile
        for side in (1.0, -1.0):
            if rng.random() < 0.75:  # a building, else a gap
                depth = rng.uniform(4.0, 12.0)
                h = rng.uniform(4.0, 15.0)
                off = width_m + rng.uniform(0.0, 4.0) + depth / 2
                along = rng.uniform(3.0, 6.0)
                mesh += _box(base + side * off * left + np.array([0, 0, h / 2]), (along, depth, h), yaw)
            if rng.random() < 0.3:  # a pole at the kerb
                mesh += _box(base + side * (width_m - 1.0) * left + rng.uniform(-2, 2) * fwd + np.array([0, 0, 2.0]),
                             (0.3, 0.3, 4.0), yaw)
    return mesh


def corridor_mesh(R_wb, p_w, v_w, dt, rng, half_width_m=1.5, ground_z_m=-1.0, height_m=3.0):
    """Two plain parallel walls with floor and ceiling along the route (degenerate along its axis)."""
    o3d = require_extra("open3d")  # fgnav[lidar]

    mesh = o3d.geometry.TriangleMesh()
    idx = _route_samples(R_wb, p_w, v_w, dt, 4.0)
    for i in idx:
        fwd, left = R_wb[i][:, 0].copy(), R_wb[i][:, 1].copy()
        fwd[2] = left[2] = 0.0
        yaw = np.arctan2(fwd[1], fwd[0])
        left /= np.linalg.norm(left)
        base = p_w[i] + np.array([0.0, 0.0, ground_z_m])
        mesh += _box(base + np.array([0, 0, -0.05]), (4.4, 2 * half_width_m, 0.1), yaw)
        mesh += _box(base + np.array([0, 0, height_m + 0.05]), (4.4, 2 * half_width_m, 0.1), yaw)
        for side in (1.0, -1.0):
            mesh += _box(base + side * (half_width_m + 0.05) * left + np.array([0, 0, height_m / 2]), (4.4, 0.1, height_m), yaw)
    return mesh


@dataclass(frozen=True)
class LidarSim(SensorSim):
    """A lidar (16-beam rotating by default; ``elevations_deg=(0,)`` gives a 2-D scanner).

    Attributes (chosen)
    ----------
    rate_hz : float
        Scans per second (10 Hz).
    elevations_deg : tuple
        Beam elevations (VLP-16-like: -15 to +15 deg every 2 deg).
    azimuth_step_deg : float
    max_range_m, range_sigma_m : float
    position_b_m, axes : the lidar-to-body extrinsic (on the roof, axes FLU)
    sweep : bool
        Rotating lidar with motion distortion (points at their firing times), see the module docstring.
    scene : {"street", "corridor"}
    """

    key: str = "lidar"
    rate_hz: float = 10.0
    elevations_deg: tuple = tuple(float(e) for e in range(-15, 16, 2))
    azimuth_step_deg: float = 0.8
    max_range_m: float = 60.0
    range_sigma_m: float = 0.02
    position_b_m: tuple = (0.5, 0.0, 1.8)
    axes: str = "FLU"
    sweep: bool = False
    scene: str = "street"

    def build_scene(self, sim, seed):
        D = float(sim.scenario.duration_s)
        dt = 0.1
        t = np.arange(0.0, D + 1e-9, dt)
        R_wb, p_w, v_w = body_poses_w(sim, t)
        rng = stream(seed, "lidar.scene")
        make = {"street": street_mesh, "corridor": corridor_mesh}[self.scene]
        return make(R_wb, p_w, v_w, dt, rng)

    def simulate(self, sim, seed: int) -> SensorOutput:
        o3d = require_extra("open3d")  # fgnav[lidar]

        mesh = self.build_scene(sim, seed)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
        D = float(sim.scenario.duration_s)
        period = 1.0 / self.rate_hz
        t_scan = np.arange(1, int(np.floor(D * self.rate_hz)) + 1) * period  # end times of the sweeps
        el = np.radians(np.asarray(self.elevations_deg, float))
        az = np.radians(np.arange(-180.0, 180.0, self.azimuth_step_deg))
        A, E = np.meshgrid(az, el, indexing="ij")
        dirs_l = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
        # firing time of each ray relative to the scan end (the sweep runs over the whole period)
        t_rel = ((A.reshape(-1) + np.pi) / (2 * np.pi) - 1.0) * period if self.sweep else np.zeros(len(dirs_l))
        R_bl = axes_to_R_bs(self.axes)
        l_b = np.asarray(self.position_b_m, float)
        rng = stream(seed, "lidar.noise")
        files, tables = [], {}
        for k, te in enumerate(t_scan):
            if self.sweep:
                tu, inv = np.unique(np.round(te + t_rel, 9), return_inverse=True)
                R_wb, p_w, _ = body_poses_w(sim, tu)
                R_wl = (R_wb @ R_bl)[inv]
                o_w = (p_w + R_wb @ l_b)[inv]
            else:
                R_wb, p_w, _ = body_poses_w(sim, np.array([te]))
                R_wl = np.broadcast_to(R_wb[0] @ R_bl, (len(dirs_l), 3, 3))
                o_w = np.broadcast_to(p_w[0] + R_wb[0] @ l_b, (len(dirs_l), 3))
            d_w = np.einsum("nij,nj->ni", R_wl, dirs_l)
            rays = o3d.core.Tensor(np.hstack([o_w, d_w]).astype(np.float32))
            hit = scene.cast_rays(rays)["t_hit"].numpy().astype(float)
            ok = np.isfinite(hit) & (hit < self.max_range_m) & (hit > 0.5)
            r = hit[ok] + rng.normal(0.0, self.range_sigma_m, int(ok.sum()))
            pts = dirs_l[ok] * r[:, None]
            arr = np.column_stack([pts, t_rel[ok]]) if self.sweep else pts
            name = f"scans/{k:06d}.npy"
            tables[name] = arr.astype(np.float32)
            files.append(name)
        index = pd.DataFrame({"t_s": t_scan, "file": files})
        section = LidarStreamConfig(file="scans.csv", format="index",
                                    extrinsics=LidarExtrinsics(position_b_m=tuple(float(x) for x in l_b), axes=self.axes),
                                    rate_hz=self.rate_hz, range_sigma_m=self.range_sigma_m, max_range_m=self.max_range_m)
        readme = (
            "### Lidar (synthetic)\n\n"
            f"{len(self.elevations_deg)}-beam lidar at {list(l_b)} m (body, axes {self.axes}), {self.rate_hz:g} Hz, azimuth step "
            f"{self.azimuth_step_deg:g} deg, elevations {min(self.elevations_deg):g} to {max(self.elevations_deg):g} deg, range "
            f"0.5-{self.max_range_m:g} m with {self.range_sigma_m:g} m white noise; scene: {self.scene} mesh along the route "
            f"(open3d RaycastingScene). {'Rotating sweep with motion distortion (t_rel_s column).' if self.sweep else 'Each scan is instantaneous.'} "
            f"{len(files)} scans in scans/ indexed by scans.csv.\n"
        )
        return SensorOutput(self.key, section, {"scans.csv": index, **tables}, readme)
