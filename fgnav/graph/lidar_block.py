"""Lidar: relative-pose factors from scan registration, with information from the registration cost.

The scans nearest to a grid of ``scan_interval_s`` become keyframes; each consecutive pair is registered once
(open3d ICP point-to-plane or generalised ICP, scan-to-scan or scan-to-local-map, see
:mod:`fgnav.lidar.registration` and :mod:`fgnav.lidar.odometry`), the first time the optimiser's
estimate covers both keyframes: that estimate (IMU dead reckoning in the windowed initialisation, GNSS
where there is any) is the registration's initial guess, and places the previous scans of the local map.

The result enters as a ``gtsam.BetweenFactorPose3`` of the body poses, ``T_b1b2 = T_bl T_l1l2 T_bl^-1``
with the information moved into the body frame by the adjoint of the lidar-to-body extrinsic, under a
Huber kernel (C++ factors).  Directions a scan does not constrain (a corridor's axis) carry practically
no information, so the IMU decides them.  Rotating lidars' sweeps are deskewed with the gyro and the
estimated velocity when ``deskew`` is on and the scans carry per-point times.
"""
from __future__ import annotations

import gtsam
import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import V, X

from ..lidar.odometry import deskew, voxel_down
from ..lidar.registration import RegistrationOptions, Target3D, register_3d
from .blocks import SensorBlock
from .keyframes import index_of


def _pose(T) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3(T[:3, :3]), T[:3, 3])


class LidarBlock(SensorBlock):
    """Lidar odometry factors for a :class:`~fgnav.graph.problem.Problem` (``rec.streams["lidar"]``)."""

    name = "lidar"

    def __init__(self, rec, options):
        self.opt = options.lidar
        sc = rec.streams["lidar"]
        self.scans = sc
        t0, t1 = rec.t_start_s, rec.t_end_s
        inside = np.flatnonzero((sc.t_s >= t0) & (sc.t_s <= t1))
        dt = self.opt.scan_interval_s
        if dt > 0 and len(inside):
            # the scan nearest to each multiple of scan_interval_s (keyframes on a regular grid of the time base)
            ts = sc.t_s[inside]
            grid = np.arange(np.ceil(ts[0] / dt) * dt, ts[-1] + 1e-9, dt)
            j = np.clip(np.searchsorted(ts, grid), 1, len(ts) - 1)
            j = np.where(np.abs(ts[j - 1] - grid) <= np.abs(ts[j] - grid), j - 1, j)
            self.sel = inside[np.unique(j)]
        else:
            self.sel = inside
        self.t_sel = sc.t_s[self.sel]
        self.T_bl = np.eye(4)
        self.T_bl[:3, :3], self.T_bl[:3, 3] = sc.R_bl, sc.t_bl
        self.P_bl = _pose(self.T_bl)
        self.Ad_bl = self.P_bl.AdjointMap()
        self.T_bl_inv = np.linalg.inv(self.T_bl)
        self.reg_opt = RegistrationOptions(max_correspondence_m=self.opt.max_correspondence_m, huber_m=self.opt.huber_m,
                                           sigma_floor_m=sc.range_sigma_m, max_iterations=self.opt.max_iterations)
        self.results: dict[int, object] = {}  # pair index n (scans n-1, n of the selection) -> Registration
        self._clouds: dict[int, np.ndarray] = {}
        self.seconds = 0.0

    def required_epochs(self) -> np.ndarray:
        return self.t_sel

    def attach(self, ctx) -> None:
        super().attach(ctx)
        self.kf = index_of(ctx.t_kf, self.t_sel)
        self.huber = gtsam.noiseModel.mEstimator.Huber.Create(self.opt.robust_threshold)

    # ------------------------------------------------------------------ scans
    def _cloud(self, n: int, values) -> np.ndarray:
        if n not in self._clouds:
            pts, t_rel = self.scans.points(int(self.sel[n]))
            if t_rel is not None and self.opt.deskew:
                i = int(self.kf[n])
                pose = values.atPose3(X(i))
                w_ib = self.ctx.gyro_at(values, np.array([self.t_sel[n]]), np.array([i]))[0]
                w_b = w_ib - pose.rotation().matrix().T @ self.ctx.frame.omega_ie_w
                v_b = pose.rotation().matrix().T @ values.atVector(V(i)) + np.cross(w_b, self.T_bl[:3, 3])
                R_bl = self.T_bl[:3, :3]
                pts = deskew(pts, t_rel, R_bl.T @ w_b, R_bl.T @ v_b)
            self._clouds[n] = voxel_down(pts, self.opt.voxel_m)
        return self._clouds[n]

    def _imu_relative(self, values, a: int, b: int) -> np.ndarray:
        """Body motion from keyframe ``a`` to ``b`` predicted by the preintegrated IMU from the estimate at
        ``a`` (attitude, velocity, bias): the registration's initial guess, immune to the GNSS noise
        that the initial positions of neighbouring keyframes carry."""
        p = self.ctx
        pose = values.atPose3(X(a))
        R, pw, vw = pose.rotation().matrix(), pose.translation(), values.atVector(V(a))
        for i in range(a, b):
            bkey = p.bias_key_of_kf(i)
            bias = values.atConstantBias(bkey) if values.exists(bkey) else gtsam.imuBias.ConstantBias()
            ns = p.pims[i].predict(gtsam.NavState(gtsam.Rot3(R), pw, vw), bias)
            R, pw, vw = ns.attitude().matrix(), ns.position(), ns.velocity()
        Tb = np.eye(4)
        Tb[:3, :3], Tb[:3, 3] = R, pw
        return np.linalg.inv(pose.matrix()) @ Tb

    def _register(self, values, n: int):
        import time

        t0 = time.perf_counter()
        guess = self.T_bl_inv @ self._imu_relative(values, int(self.kf[n - 1]), int(self.kf[n])) @ self.T_bl
        if self.opt.mode == "map":
            # previous scans placed with the chain of registered relative poses (the estimate's absolute
            # positions carry GNSS noise in the initialisation), the IMU's where a pair has none yet
            pts = [self._cloud(n - 1, values)]
            T = np.eye(4)  # pose of scan j in the frame of scan n-1
            for j in range(n - 2, max(-1, n - 1 - self.opt.map_scans), -1):
                if not values.exists(X(int(self.kf[j]))):
                    break
                r = self.results.get(j + 1)
                step = r.T if (r is not None and r.ok) else (
                    self.T_bl_inv @ self._imu_relative(values, int(self.kf[j]), int(self.kf[j + 1])) @ self.T_bl)
                T = T @ np.linalg.inv(step)
                pts.append(self._cloud(j, values) @ T[:3, :3].T + T[:3, 3])
            target = voxel_down(np.vstack(pts), self.opt.voxel_m)
        else:
            target = self._cloud(n - 1, values)
        reg = register_3d(self._cloud(n, values), Target3D(target, self.reg_opt), guess, self.reg_opt, method=self.opt.method)
        self.seconds += time.perf_counter() - t0
        return reg

    # ------------------------------------------------------------------ factors
    def linearized_factors(self, values, i0: int, i1: int) -> list:
        out = []
        for n in range(1, len(self.sel)):
            a, b = int(self.kf[n - 1]), int(self.kf[n])
            if a < i0 or b > i1 or not (values.exists(X(a)) and values.exists(X(b))):
                continue
            if n not in self.results:
                self.results[n] = self._register(values, n)
            reg = self.results[n]
            if not reg.ok:
                continue
            T_bb = self.T_bl @ reg.T @ np.linalg.inv(self.T_bl)
            Ainv = np.linalg.inv(self.Ad_bl)
            info_b = Ainv.T @ reg.information @ Ainv * self.opt.information_scale
            noise = gtsam.noiseModel.Robust.Create(self.huber, gtsam.noiseModel.Gaussian.Information(0.5 * (info_b + info_b.T)))
            out.append(gtsam.BetweenFactorPose3(X(a), X(b), _pose(T_bb), noise))
        return out

    def factor_counts(self) -> dict[str, int]:
        ok = [r for r in self.results.values() if r.ok]
        return {"lidar_relative_poses": len(ok), "lidar_degenerate": int(sum(r.is_degenerate for r in ok)),
                "lidar_failed": len(self.results) - len(ok)}

    def tables(self, values, marginals) -> dict[str, pd.DataFrame]:
        """``lidar_registrations``: per scan pair its inliers, residual sigma, degeneracy, 1-sigma."""
        rows = []
        for n, r in sorted(self.results.items()):
            sig = np.sqrt(np.diag(np.linalg.inv(r.information))) if r.ok else np.full(6, np.nan)
            rows.append({"t1_s": self.t_sel[n - 1], "t2_s": self.t_sel[n], "ok": r.ok, "inliers": r.inliers,
                         "rmse_m": r.rmse_m, "sigma_m": r.sigma_m, "degenerate_dims": len(r.degenerate),
                         **{f"sigma_{c}": s for c, s in zip(("rx_rad", "ry_rad", "rz_rad", "x_m", "y_m", "z_m"), sig, strict=False)}})
        return {"lidar_registrations": pd.DataFrame(rows)}
