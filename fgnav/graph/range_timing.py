"""Ranges at their own time stamps: which keyframe states each range ties to, and the pose at its stamp.

Two timings (``ranging.ranges.timing``, docs/ranges.md#ranges-at-their-own-time-stamps):

- ``keyframe``: every range epoch is a keyframe and each range ties to that keyframe's pose;
- ``interpolate``: keyframes on a regular grid of ``keyframe_interval_s``; a range stamped between
  keyframes ``i`` and ``i + 1`` ties to both poses and velocities through the motion model
  (:func:`fgnav.graph.interpolation.interpolate`: the constant-velocity model's conditional mean; with
  an IMU, the interpolation of the preintegrated motion), and the ranges of one interval form one
  ``JacobianFactor`` (rows stacked) in a ``LinearContainerFactor``, like a grouped fix;
- ``auto`` (default): ``interpolate`` when the range epochs come more often than the grid (a radio
  ranging to one anchor at a time, each at its own stamp), ``keyframe`` otherwise (epochs a second
  apart, or grouped epochs at the grid's rate cost no more as keyframes and are exact there).

Why: libRSF-style recordings (each anchor at its own stamp) made one keyframe per range; the cost grew
with the number of ranges instead of the duration (docs/ranges.md has the measured figures).

:class:`RangeTimeline` is a collaborator of :class:`fgnav.graph.range_block.RangeBlock` with its own
state (the timing chosen and, once the keyframes are known, the per-measurement keyframe indices); the
block asks it and builds the factors.
"""
from __future__ import annotations

import numpy as np
from gtsam.symbol_shorthand import V, X

from .interpolation import interpolate

#: a stamp closer than this to a keyframe (as a fraction of the interval) is taken at the keyframe
_AT_KEYFRAME = 1e-9


class RangeTimeline:
    """Keyframe policy and per-measurement keyframes of one range stream.

    Parameters
    ----------
    t_s : (N,) float
        Measurement stamps [s].
    epoch_t, epoch_of : (M,) float, (N,) int
        The distinct stamps and each measurement's index into them.
    timing : {"auto", "interpolate", "keyframe"}
    grid_s : float
        Keyframe interval when interpolating [s].

    Attributes
    ----------
    interpolated : bool
        The timing chosen.
    note : str or None
        Why ``auto`` chose to interpolate (for the block's notes).
    kf, kf2, s, dt : (N,) arrays, after :meth:`assign`
        Earlier and later keyframe of each measurement (equal at a keyframe), the fraction of the
        interval and its length [s].
    kf_near, kf_of_epoch : nearest keyframe of each measurement and of each epoch.
    fix_kf, fix_of : the keyframes of the snapshot-fix groups and each measurement's group.
    denser_than_grid : bool
        The median epoch spacing is below ``grid_s``.
    """

    def __init__(self, t_s: np.ndarray, epoch_t: np.ndarray, epoch_of: np.ndarray, timing: str, grid_s: float):
        self.t_s, self.epoch_t, self.epoch_of = t_s, epoch_t, epoch_of
        self.grid_s = float(grid_s)
        self.note = None
        spacing = float(np.median(np.diff(epoch_t))) if len(epoch_t) > 1 else np.inf
        #: the range epochs come more often than the grid
        self.denser_than_grid = spacing < self.grid_s * (1.0 - 1e-6)
        if timing == "auto":
            timing = "interpolate" if self.denser_than_grid else "keyframe"
            if timing == "interpolate":
                self.note = (f"ranges at their own time stamps (median epoch spacing {spacing:.3g} s), "
                             f"tied by the motion model to keyframes every {self.grid_s:g} s")
        self.interpolated = timing == "interpolate"

    def required_epochs(self) -> np.ndarray:
        """The keyframe times the ranges need: their epochs, or the grid over their span."""
        if not self.interpolated:
            return self.epoch_t
        t0, t1 = float(self.epoch_t[0]), float(self.epoch_t[-1])
        n = int(np.floor((t1 - t0) / self.grid_s + 1e-9))
        grid = t0 + self.grid_s * np.arange(n + 1)
        return grid if grid[-1] >= t1 - 1e-9 else np.append(grid, t1)

    def assign(self, t_kf: np.ndarray) -> None:
        """Per measurement: earlier keyframe ``kf``, later ``kf2`` (equal at a keyframe), fraction ``s``
        and interval ``dt``; ``kf_near`` the nearest keyframe (snapshot fixes, initial guesses)."""
        K = len(t_kf)
        t = self.t_s
        i = np.clip(np.searchsorted(t_kf, t, side="right") - 1, 0, K - 2)
        dt = t_kf[i + 1] - t_kf[i]
        s = (t - t_kf[i]) / dt
        at_i, at_j = s <= _AT_KEYFRAME, s >= 1.0 - _AT_KEYFRAME
        self.kf = np.where(at_j, i + 1, i)
        self.kf2 = np.where(at_i | at_j, self.kf, i + 1)
        self.s = np.where(at_i | at_j, 0.0, s)
        self.dt = dt
        self.kf_near = np.where(s < 0.5, i, i + 1)
        near_epoch = np.clip(np.searchsorted(t_kf, self.epoch_t), 1, K - 1)
        left = np.abs(self.epoch_t - t_kf[near_epoch - 1]) <= np.abs(t_kf[near_epoch] - self.epoch_t)
        self.kf_of_epoch = np.where(left, near_epoch - 1, near_epoch)
        # groups of simultaneous-enough ranges for snapshot fixes: the ranges nearest one keyframe of the
        # grid; a keyframe per range with epochs denser than the grid: the ranges of one grid interval, at
        # the keyframe nearest its centre (one range per epoch fixes nothing; the windows' initial guesses
        # then came from extrapolation alone, and a free range scale took them: docs/ranges.md)
        if self.interpolated:
            self.fix_kf, self.fix_of = np.unique(self.kf_near, return_inverse=True)
        elif self.denser_than_grid:
            cell = np.floor((t - self.epoch_t[0]) / self.grid_s + 1e-9).astype(np.int64)
            cells, self.fix_of = np.unique(cell, return_inverse=True)
            centre = self.epoch_t[0] + (cells + 0.5) * self.grid_s
            c = np.clip(np.searchsorted(t_kf, centre), 1, K - 1)
            self.fix_kf = np.where(np.abs(centre - t_kf[c - 1]) <= np.abs(t_kf[c] - centre), c - 1, c)
        else:
            self.fix_kf, self.fix_of = self.kf_of_epoch, self.epoch_of

    def have_states(self, values, rows: np.ndarray) -> np.ndarray:
        """Measurements ``rows`` whose keyframe states are in ``values``."""
        ok = np.array([values.exists(X(int(i))) for i in self.kf[rows]], bool)
        mid = self.kf2[rows] != self.kf[rows]
        for n in np.flatnonzero(mid & ok):
            i, j = int(self.kf[rows[n]]), int(self.kf2[rows[n]])
            ok[n] = values.exists(X(j)) and values.exists(V(i)) and values.exists(V(j))
        return ok

    def poses_at(self, values, rows: np.ndarray):
        """Attitudes ``(N,3,3)`` and positions ``(N,3)`` at the measurements' stamps, the mask of the
        interpolated ones and their interpolation Jacobians (:func:`~fgnav.graph.interpolation.interpolate`)."""
        i, j = self.kf[rows], self.kf2[rows]
        mid = i != j
        need = np.unique(np.concatenate([i, j]))
        at = np.searchsorted(need, i), np.searchsorted(need, j)
        poses = [values.atPose3(X(int(k))) for k in need]
        R_all = np.array([q.rotation().matrix() for q in poses]).reshape(-1, 3, 3)
        p_all = np.array([q.translation() for q in poses]).reshape(-1, 3)
        R, p = R_all[at[0]], p_all[at[0]]
        J = None
        if mid.any():
            with_v = np.unique(np.concatenate([i[mid], j[mid]]))
            v_all = np.zeros((len(need), 3))
            v_all[np.searchsorted(need, with_v)] = np.array([values.atVector(V(int(k))) for k in with_v]).reshape(-1, 3)
            a, b = at[0][mid], at[1][mid]
            Rt, pt, J = interpolate(R_all[a], p_all[a], v_all[a], R_all[b], p_all[b], v_all[b],
                                    self.s[rows][mid], self.dt[rows][mid])
            R[mid], p[mid] = Rt, pt
        return R, p, mid, J

    @staticmethod
    def chain(J_x: np.ndarray, R_t: np.ndarray, J: dict) -> dict:
        """Range Jacobians w.r.t. the pose at the stamp (``[dtheta, dp_body]``) chained to the two
        keyframes' poses and velocities (``x_i``, ``v_i``, ``x_j``, ``v_j``)."""
        J_w = np.hstack([J_x[:, :3], np.einsum("ni,nji->nj", J_x[:, 3:], R_t)])  # position in the working frame
        return {k: np.einsum("ni,nij->nj", J_w, v) for k, v in J.items()}

    def intervals(self, rows: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """The interpolated measurements ``rows`` grouped by keyframe interval: ``(i, positions in rows)``
        for the interval from keyframe ``i`` to ``i + 1``, in the order of ``rows`` within each group."""
        interval = self.kf[rows]
        order = np.argsort(interval, kind="stable")
        cuts = np.flatnonzero(np.diff(interval[order])) + 1
        return [(int(interval[grp[0]]), grp) for grp in np.split(order, cuts)]
