"""Camera: tracked features as GTSAM smart projection factors (landmarks eliminated), visual-inertial.

Every feature track becomes one ``gtsam.SmartProjectionPoseFactorCal3_S2`` on the body poses ``X(i)``
of the keyframes at its frames, with the body-to-camera extrinsic as ``body_P_sensor``; GTSAM
triangulates the landmark and eliminates it (Schur complement) inside the factor, in C++.  Pixels are
undistorted with OpenCV first (:class:`fgnav.vision.camera.CameraModel`), so the factor uses an ideal
pinhole with the same focal lengths.  The scale comes from the IMU and GNSS of the same graph.

Robustness and degeneracy, checked at the current estimate each time the factors are rebuilt (by the
windowed initialisation and by every outer relinearisation):

- the track is triangulated (linear least squares on the rays); observations whose reprojection error
  exceeds ``outlier_sigma`` sigmas are dropped one at a time, worst first (wrong matches);
- a track with fewer than ``min_views`` remaining views, a largest angle between its rays below
  ``min_parallax_deg`` (no triangulation from tiny parallax: a car standing still or a point far ahead),
  a landmark behind a camera or farther than ``max_range_m`` gives no factor;
- the rest get an IRLS Huber weight on their RMS whitened reprojection error (the factor's isotropic
  sigma is ``sigma_px / sqrt(w)``), and GTSAM's ``ZERO_ON_DEGENERACY`` guards the triangulations the
  optimiser does itself.
"""
from __future__ import annotations

import gtsam
import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import X

from .blocks import SensorBlock
from .keyframes import index_of
from .linear import robust_weight

#: a frame needs this many tracks seen zupt.window_s earlier to say whether the image stands still
MIN_FLOW_TRACKS = 10


def triangulate(R_wc: np.ndarray, c_w: np.ndarray, xn: np.ndarray) -> tuple[np.ndarray, float]:
    """Linear least-squares point closest to the rays ``c_w + s R_wc xn`` and the largest ray angle [deg].

    ``R_wc`` (n,3,3), ``c_w`` (n,3), ``xn`` (n,3) normalised image coordinates (z = 1).
    """
    d = np.einsum("nij,nj->ni", R_wc, xn)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    A = P.sum(axis=0)
    b = np.einsum("nij,nj->i", P, c_w)
    cosmin = float(np.clip((d @ d.T).min(), -1.0, 1.0))
    try:
        Xw = np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        Xw = np.full(3, np.nan)
    return Xw, float(np.degrees(np.arccos(cosmin)))


class CameraBlock(SensorBlock):
    """Tracked features of one camera (``rec.streams["camera"]``).

    Parameters
    ----------
    rec : Recording
    options : RunOptions
        ``options.camera``: :class:`fgnav.options.CameraOptions`.
    """

    name = "camera"

    def __init__(self, rec, options):
        self.opt = options.camera
        fs = rec.streams["camera"]
        cam = fs.camera
        t0, t1 = rec.t_start_s, rec.t_end_s
        keep = (fs.t_s >= t0) & (fs.t_s <= t1)
        frames = np.unique(fs.t_s[keep])
        if self.opt.frame_interval_s > 0 and len(frames):
            sel = [frames[0]]
            for t in frames[1:]:
                if t - sel[-1] >= self.opt.frame_interval_s - 1e-9:
                    sel.append(t)
            frames = np.array(sel)
        keep &= np.isin(fs.t_s, frames)
        self.t_frames = frames
        self.t_obs = fs.t_s[keep]
        self.track = fs.track_id[keep]
        # ideal pinhole pixels (normalised input is undistorted already: fgnav.vision.features)
        self.uv = fs.uv_px[keep] if fs.undistorted else cam.undistort(fs.uv_px[keep])
        self.camera = cam
        self.sigma_px = cam.pixel_sigma_px
        K = cam.K
        self.K = gtsam.Cal3_S2(K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2])
        self.xn = np.column_stack([self.uv, np.ones(len(self.uv))]) @ np.linalg.inv(K).T
        self.body_P_cam = gtsam.Pose3(gtsam.Rot3(cam.R_bc), cam.t_bc)
        order = np.lexsort((self.t_obs, self.track))
        ids, start = np.unique(self.track[order], return_index=True)
        self.tracks = np.split(order, start[1:])  # observation indices of each track, in time order
        self._order, self._starts = order, start
        self._track_of_sorted = np.repeat(np.arange(len(start)), np.diff(np.append(start, len(order))))
        self.track_ids = ids
        self.inlier = np.ones(len(self.t_obs), bool)
        self.weight = np.ones(len(self.tracks))
        self.status = np.zeros(len(self.tracks), int)  # 0 unused, 1 used, 2 degenerate, 3 too few views
        params = gtsam.SmartProjectionParams()
        params.setDegeneracyMode(gtsam.DegeneracyMode.ZERO_ON_DEGENERACY)
        params.setLinearizationMode(gtsam.LinearizationMode.JACOBIAN_SVD)  # Jacobian factors: QR marginals need them
        params.setLandmarkDistanceThreshold(self.opt.max_range_m)
        params.setDynamicOutlierRejectionThreshold(self.opt.outlier_sigma * self.sigma_px)
        self.params = params
        self._flow_t, self._flow_speed = self._standstill_evidence(options.zupt.window_s)
        self._last_check = None  # (window, R_wc, c_w, result) of the last _check_tracks

    # ------------------------------------------------------------------ setup
    def required_epochs(self) -> np.ndarray:
        return self.t_frames

    def speed_evidence(self) -> tuple[np.ndarray, np.ndarray]:
        """The camera's half of the standstill detector: 0 m/s where the image stands still, +inf where it moves.

        The image stands still at a frame when the median displacement of the tracks seen both there and
        ``lag_s`` earlier (the stop detector's window, ``zupt.window_s``) is below
        ``camera.standstill_flow_sigma`` pixel sigmas (noise alone gives a median of 1.67 sigmas: the
        Rayleigh median of a difference of two noisy pixels); a frame with fewer than
        ``MIN_FLOW_TRACKS`` such tracks says nothing.  The IMU must agree
        (:class:`fgnav.motion.StationaryDetector`: a window is still only when its speed evidence is all
        slow and its IMU means steady), so a hovering MAV in front of a blank wall is not taken for a stop.
        The camera measures no speed in m/s, hence only the two values.
        """
        return self._flow_t, self._flow_speed

    def _standstill_evidence(self, lag_s: float) -> tuple[np.ndarray, np.ndarray]:
        frames = self.t_frames
        if len(frames) < 2:
            return np.empty(0), np.empty(0)
        dt = float(np.median(np.diff(frames)))
        lag = max(int(round(lag_s / dt)), 1)
        f_idx = np.searchsorted(frames, self.t_obs)
        key = self.track.astype(np.int64) * (len(frames) + lag + 1) + f_idx
        order = np.argsort(key)
        # observation of the same track lag frames earlier
        prev = np.searchsorted(key[order], key - lag)
        prev = np.clip(prev, 0, len(order) - 1)
        j = order[prev]
        ok = (key[j] == key - lag)
        flow = np.where(ok, np.linalg.norm(self.uv - self.uv[j], axis=1), np.nan)
        df = pd.DataFrame({"f": f_idx[ok], "flow": flow[ok]})
        g = df.groupby("f")["flow"].agg(["median", "size"])
        g = g[g["size"] >= MIN_FLOW_TRACKS]
        still = g["median"].to_numpy() < self.opt.standstill_flow_sigma * self.sigma_px
        return frames[g.index.to_numpy()], np.where(still, 0.0, np.inf)

    def attach(self, ctx) -> None:
        super().attach(ctx)
        self.kf_obs = index_of(ctx.t_kf, self.t_obs)

    # ------------------------------------------------------------------ geometry at an estimate
    def _camera_poses(self, values, kfs) -> tuple[np.ndarray, np.ndarray]:
        """``R_wc`` (K, 3, 3) and ``c_w`` (K, 3) of the keyframes ``kfs`` at ``values`` (others zero)."""
        R_wc = np.zeros((self.ctx.K, 3, 3))
        c_w = np.zeros((self.ctx.K, 3))
        for i in kfs:
            pose = values.atPose3(X(int(i)))
            R = pose.rotation().matrix()
            R_wc[i] = R @ self.camera.R_bc
            c_w[i] = pose.translation() + R @ self.camera.t_bc
        return R_wc, c_w

    def _check_tracks(self, values, in_window: np.ndarray):
        """Inliers and status of every track at ``values``, using only observations in ``in_window``.

        Vectorised over all tracks (observations sorted by track): each round triangulates the tracks
        still being pruned with their current inliers, then drops the worst observation of each track
        whose reprojection error exceeds ``outlier_sigma``; rounds stop when none is dropped.  Only the
        tracks that lost an observation are triangulated again (the first round holds all of them, the
        second about a fifth with 5 % wrong matches).  The result at the last poses and window is kept:
        the outer loop asks for the weights and then for the factors at the same estimate.

        Returns ``(use (n_obs,) bool, status (n_tracks,) int, rms (n_tracks,) float)``; status 1 usable,
        2 degenerate (parallax, depth, range, singular), 3 too few views, 0 no observation in the window.
        """
        kf = self.kf_obs
        full_order = self._order
        order = full_order[in_window[full_order]]  # in-window observations, sorted by track
        kfs = np.unique(kf[order])
        R_wc, c_w = self._camera_poses(values, kfs)
        cached = self._last_check
        if (cached is not None and np.array_equal(cached[0], in_window) and np.array_equal(cached[1], R_wc)
                and np.array_equal(cached[2], c_w)):
            return cached[3]
        out = self._check_tracks_at(R_wc, c_w, order, in_window)
        self._last_check = (in_window.copy(), R_wc, c_w, out)
        return out

    def _check_tracks_at(self, R_wc, c_w, order, in_window):
        o = self.opt
        kf = self.kf_obs
        nT_all = len(self._starts)
        out_use = np.zeros(len(self.t_obs), bool)
        status_all = np.zeros(nT_all, int)
        rms_all = np.full(nT_all, np.nan)
        if len(order) == 0:
            return out_use, status_all, rms_all
        tr_sorted = self._track_of_sorted[in_window[self._order]]
        starts = np.flatnonzero(np.r_[True, tr_sorted[1:] != tr_sorted[:-1]])
        tracks_here = tr_sorted[starts]
        nT = len(starts)
        track_of = np.repeat(np.arange(nT), np.diff(np.append(starts, len(order))))
        Rs, cs = R_wc[kf[order]], c_w[kf[order]]
        use = np.ones(len(order), bool)
        d = np.einsum("nij,nj->ni", Rs, self.xn[order])
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        Pc = np.einsum("nij,nj->ni", P, cs)
        fx, fy, px, py = self.K.fx(), self.K.fy(), self.K.px(), self.K.py()
        uv_obs = self.uv[order]
        ok = np.zeros(nT, bool)
        parallax = np.zeros(nT)
        Xw = np.zeros((nT, 3))
        err = np.full(len(order), np.inf)
        front = np.zeros(len(order), bool)
        active = np.ones(nT, bool)
        for _ in range(20):
            sel = np.flatnonzero(active[track_of])  # observations of the tracks still pruned, sorted by track
            t_sel = track_of[sel]
            st = np.flatnonzero(np.r_[True, t_sel[1:] != t_sel[:-1]])
            trk = t_sel[st]  # the active tracks, in order
            loc = np.repeat(np.arange(len(st)), np.diff(np.append(st, len(sel))))
            u_s, P_s, Pc_s, d_s, cs_s, Rs_s = use[sel], P[sel], Pc[sel], d[sel], cs[sel], Rs[sel]
            cnt = np.add.reduceat(u_s.astype(int), st)
            A = np.add.reduceat(np.where(u_s[:, None, None], P_s, 0.0), st)
            bb = np.add.reduceat(np.where(u_s[:, None], Pc_s, 0.0), st)
            ok_s = cnt >= o.min_views
            A[~ok_s] = np.eye(3)
            ok_s &= np.abs(np.linalg.det(A)) > 1e-12
            # parallax: twice the largest angle between a ray and the track's mean ray (about the largest
            # angle between two rays); a track below min_parallax_deg is degenerate, never pruned
            dm = np.add.reduceat(np.where(u_s[:, None], d_s, 0.0), st)
            dm /= np.maximum(np.linalg.norm(dm, axis=1, keepdims=True), 1e-300)
            cosang = np.where(u_s, np.einsum("ni,ni->n", d_s, dm[loc]), 1.0)
            par_s = 2.0 * np.degrees(np.arccos(np.clip(np.minimum.reduceat(cosang, st), -1, 1)))
            ok_s &= par_s >= o.min_parallax_deg
            A[~ok_s] = np.eye(3)
            X_s = np.linalg.solve(A, bb[:, :, None])[:, :, 0]
            # re-solve with each ray weighted by 1 / distance^2 (angular, reprojection-like errors instead
            # of metric ones, so a near camera counts as much as a far one) times a Cauchy weight on its
            # reprojection error (so one wrong match cannot drag the point before it is pruned)
            for _ in range(4):
                Xo = X_s[loc]
                dist2 = np.maximum(np.sum((Xo - cs_s) ** 2, axis=1), 1e-6)
                pc = np.einsum("nji,nj->ni", Rs_s, Xo - cs_s)
                z = np.where(pc[:, 2] > 0.1, pc[:, 2], 1.0)
                e_px = np.hypot(fx * pc[:, 0] / z + px - uv_obs[sel, 0], fy * pc[:, 1] / z + py - uv_obs[sel, 1])
                e_px = np.where(pc[:, 2] > 0.1, e_px, 1e6)
                cauchy = 1.0 / (1.0 + (e_px / (o.outlier_sigma * self.sigma_px)) ** 2)
                wr = np.where(u_s, cauchy / dist2, 0.0)
                A2 = np.add.reduceat(P_s * wr[:, None, None], st)
                b2 = np.add.reduceat(Pc_s * wr[:, None], st)
                A2[~ok_s] = np.eye(3)
                X_s = np.linalg.solve(A2, b2[:, :, None])[:, :, 0]
            Xo = X_s[loc]
            pc = np.einsum("nji,nj->ni", Rs_s, Xo - cs_s)
            fr = pc[:, 2] > 0.1
            z = np.where(fr, pc[:, 2], 1.0)
            uv = np.column_stack([fx * pc[:, 0] / z + px, fy * pc[:, 1] / z + py])
            e_s = np.where(fr, np.linalg.norm(uv - uv_obs[sel], axis=1) / self.sigma_px, np.inf)
            ok[trk], parallax[trk], Xw[trk] = ok_s, par_s, X_s
            err[sel], front[sel] = e_s, fr
            e_use = np.where(u_s, e_s, -1.0)
            worst = np.maximum.reduceat(e_use, st)
            drop = ok_s & (worst > o.outlier_sigma)
            if not drop.any():
                break
            # drop the worst observation of each such track
            is_worst = u_s & drop[loc] & (e_use == worst[loc])
            idx = np.flatnonzero(is_worst)
            _, keep_first = np.unique(loc[idx], return_index=True)
            use[sel[idx[keep_first]]] = False
            active[:] = False
            active[trk[drop]] = True
        cnt = np.add.reduceat(use.astype(int), starts)
        dist = np.where(use, np.linalg.norm(Xw[track_of] - cs, axis=1), 0.0)
        far = np.maximum.reduceat(dist, starts) > o.max_range_m
        behind = np.add.reduceat((use & ~front).astype(int), starts) > 0
        sq = np.add.reduceat(np.where(use & front, err, 0.0) ** 2, starts)
        rms = np.sqrt(sq / np.maximum(cnt, 1))
        status = np.where(cnt < o.min_views, 3, np.where(~ok | (parallax < o.min_parallax_deg) | far | behind, 2, 1))
        out_use[order] = use
        status_all[tracks_here] = status
        rms_all[tracks_here] = rms
        return out_use, status_all, rms_all

    # ------------------------------------------------------------------ factors
    def linearized_factors(self, values, i0: int, i1: int) -> list:
        inwin = (self.kf_obs >= i0) & (self.kf_obs <= i1)
        use, status, _ = self._check_tracks(values, inwin)
        out = []
        for n in np.flatnonzero(status == 1):
            obs = self.tracks[n]
            obs = obs[use[obs]]
            noise = gtsam.noiseModel.Isotropic.Sigma(2, self.sigma_px / np.sqrt(self.weight[n]))
            f = gtsam.SmartProjectionPoseFactorCal3_S2(noise, self.K, self.body_P_cam, self.params)
            for j in obs:
                f.add(self.uv[j], X(int(self.kf_obs[j])))
            out.append(f)
        return out

    def update_weights(self, values) -> float:
        """Outlier masks, statuses and Huber weights of every track at ``values``; the largest change."""
        o = self.opt
        use, status, rms = self._check_tracks(values, np.ones(len(self.t_obs), bool))
        w = np.where(status == 1, robust_weight(rms, o.robust, o.robust_threshold), 1.0)
        flipped = bool(np.any(use != self.inlier) or np.any(status != self.status))
        change = max(float(np.max(np.abs(w - self.weight))) if len(w) else 0.0, 1.0 if flipped else 0.0)
        self.inlier, self.status, self.weight = use, status, w
        return change

    def factor_counts(self) -> dict[str, int]:
        used = self.status == 1
        n_obs = int(sum(int(self.inlier[self.tracks[n]].sum()) for n in np.flatnonzero(used)))
        return {"camera_tracks": int(used.sum()), "camera_observations": n_obs,
                "camera_tracks_degenerate": int((self.status == 2).sum()), "camera_outliers": int((~self.inlier).sum())}

    def tracks_per_keyframe(self) -> np.ndarray:
        """Tracks in the factors at each keyframe (K,): used tracks with an inlier view there (one view
        per track and frame: the reader refuses a track twice in a frame)."""
        K = self.ctx.K
        used = np.zeros(len(self.t_obs), bool)
        for n in np.flatnonzero(self.status == 1):
            obs = self.tracks[n]
            used[obs] = self.inlier[obs]
        return np.bincount(self.kf_obs[used], minlength=K)

    def tables(self, values, marginals) -> dict[str, pd.DataFrame]:
        """``camera_tracks``: per track its views, inliers, status and weight; ``camera_keyframes``: per camera
        keyframe the tracks in its factors (what the integrity check of odometry without GNSS reads)."""
        n_tracks = self.tracks_per_keyframe()
        cam_kf = np.unique(self.kf_obs)
        per_kf = pd.DataFrame({"t_s": self.ctx.t_kf[cam_kf], "tracks": n_tracks[cam_kf]})
        n_views = np.array([len(t) for t in self.tracks])
        n_in = np.array([int(self.inlier[t].sum()) for t in self.tracks])
        t_first = np.array([self.t_obs[t[0]] for t in self.tracks])
        names = np.array(["unused", "used", "degenerate", "too few views"])
        return {"camera_tracks": pd.DataFrame({"track_id": self.track_ids, "t_first_s": t_first, "views": n_views,
                                               "inliers": n_in, "status": names[self.status], "weight": self.weight}),
                "camera_keyframes": per_kf}
