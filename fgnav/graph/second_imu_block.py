"""A second IMU rigidly mounted on the vehicle: its own inertial backbone on the primary's keyframes,
tied to the primary's by the rigid-body constraint (docs/multi-imu.md).

Variables (GTSAM symbols; the primary's are ``X, V, B, M``, :mod:`fgnav.graph.problem`)
--------------------------------------------------------------------------------------
``Y(i)``  pose ``(R_wb, p_w)`` of the second body at the primary's keyframe ``i`` (Pose3)
``U(i)``  its velocity ``v_w`` [m/s]
``Z(j)``  its IMU bias node ``j`` ([accel m/s^2, gyro rad/s], its body axes), the primary's node spans
``H(0)``  its turn-on bias, when a bias component is Gauss-Markov

Factors
-------
- ``gtsam.ImuFactor`` between consecutive keyframes from its own samples
  (:meth:`fgnav.sensors.imu.ImuModel.preintegrate`, the primary's noise model and mechanisation);
- its bias process and turn-on priors, exactly linear (the primary's functions on its own keys), with
  its own errors: nothing is shared with the primary's bias;
- the rigid body at every keyframe: ``BetweenFactorPose3(X(i), Y(i), T_ab)``, sigma the declared
  ``mounting_sigma_deg`` / ``mounting_sigma_m``.

All of them enter the whole problem only: the initialisation solves the primary alone, as with one
IMU, and the second body starts from it (:meth:`SecondImuBlock._whole`, :meth:`SecondImuBlock.insert_initial`).

Why the velocities are not tied as well (``v_b = v_a + R_wa (omega_a x lever)``, which GTSAM has no
C++ factor for): the poses tied at every keyframe tie them through each body's preintegrated
velocity and position increments; on car-s1 the second body's velocity agrees with the primary's
carried through the lever arm within its sigma at 10 Hz and 1 Hz keyframes (docs/multi-imu.md,
measured there).  GNSS, odometer and the non-holonomic constraint stay on the primary body.
"""
from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from ..errors import ConfigError, DataError
from ..second_imu import OFFLINE_ONLY
from ..sensors.imu import ImuModel
from ..solution import Solution, solution_from_values
from .blocks import SensorBlock
from .imu_backbone import MAX_IMU_GAP_S, bias_prior_factors, bias_process_factor

CHR_POSE, CHR_VEL, CHR_BIAS, CHR_TURN_ON = "y", "u", "z", "h"


def Y(i: int) -> int:
    return gtsam.symbol(CHR_POSE, int(i))


def U(i: int) -> int:
    return gtsam.symbol(CHR_VEL, int(i))


def Z(j: int) -> int:
    return gtsam.symbol(CHR_BIAS, int(j))


H0 = gtsam.symbol(CHR_TURN_ON, 0)


def _put(values, key: int, value) -> None:
    if values.exists(key):
        values.update(key, value)
    else:
        values.insert(key, value)


def _span_means(imu, t_edges: np.ndarray) -> np.ndarray:
    """Mean gyro rate [rad/s] of the samples ending in each span ``[t_edges[j], t_edges[j+1])``, ``(J, 3)``."""
    k = np.searchsorted(imu.t_s, t_edges, side="left")
    c = np.vstack([np.zeros((1, 3)), np.cumsum(imu.gyro_radps, axis=0)])
    n = np.maximum(np.diff(k), 1)[:, None]
    return (c[k[1:]] - c[k[:-1]]) / n


class SecondImuBlock(SensorBlock):
    """The second IMU's backbone and the rigid-body factors (module docstring).

    Parameters
    ----------
    rec : Recording
        With ``config.second_imu`` and its samples in ``streams["second_imu"]`` (its own body axes).
    options : RunOptions
    """

    name = "second_imu"

    def __init__(self, rec, options):
        if options.mode != "offline":
            raise ConfigError(f"--mode {options.mode}: {OFFLINE_ONLY}")
        self.cfg = rec.config.second_imu
        self.path = f"{rec.source}/{self.cfg.file}"
        self.imu = rec.streams["second_imu"]
        self.model = ImuModel(rec.config.imu.noise, rec.frame)
        self.bias_proc = self.model.bias
        self.use_M = bool(self.bias_proc.is_gauss_markov.any())
        self.T_ab = gtsam.Pose3(gtsam.Rot3(self.cfg.R_ab), self.cfg.lever_a_m)
        sig = np.array([np.radians(self.cfg.mounting_sigma_deg)] * 3 + [self.cfg.mounting_sigma_m] * 3)
        self.rigid_noise = gtsam.noiseModel.Diagonal.Sigmas(sig)
        self._gyro_means = None

    # ------------------------------------------------------------------ attach
    def attach(self, ctx) -> None:
        super().attach(ctx)
        t = ctx.t_kf
        self.K = len(t)
        self._check_coverage(t)
        self.node_of = np.asarray(ctx.node_of, int)
        self.J = int(self.node_of.max()) + 1
        self.node_kf = np.array([int(np.flatnonzero(self.node_of == j)[0]) for j in range(self.J)])
        self.t_node = t[self.node_kf]
        p = ctx.position_guess(t)
        g = self.model.gtsam_gravity(p[:-1], 0.5 * (p[:-1] + p[1:]))
        zero = gtsam.imuBias.ConstantBias()
        self.pims, self.params = self.model.preintegrate(self.imu, t, g, [zero] * (self.K - 1))
        self._imu_factors = [gtsam.ImuFactor(Y(i), U(i), Y(i + 1), U(i + 1), Z(int(self.node_of[i])), self.pims[i])
                             for i in range(self.K - 1)]
        self._bias_factors = [(0, f) for f in bias_prior_factors(self.bias_proc, self.use_M, Z(0), H0)]
        for j in range(self.J - 1):
            dt = float(self.t_node[j + 1] - self.t_node[j])
            f = bias_process_factor(self.bias_proc, self.use_M, dt, Z(j), Z(j + 1), H0)
            self._bias_factors.append((int(self.node_kf[j + 1]), f))

    def _check_coverage(self, t_kf: np.ndarray) -> None:
        """The second IMU's samples cover every keyframe interval of the primary, without long gaps."""
        imu = self.imu
        if imu.t_s[0] - imu.dt_s[0] > t_kf[0] + 1e-9 or imu.t_s[-1] < t_kf[-1] - 1e-9:
            raise DataError(self.path, f"the second IMU's samples span [{imu.t_s[0]:.3f}, {imu.t_s[-1]:.3f}] s, which "
                                       f"does not cover the primary IMU's [{t_kf[0]:.3f}, {t_kf[-1]:.3f}] s: the two "
                                       "IMUs must share a time base and a span", field="t_s")
        gap = np.flatnonzero(imu.dt_s[1:] > MAX_IMU_GAP_S) + 1
        if len(gap):
            k = int(gap[0])
            raise DataError(self.path, f"IMU data missing for {imu.dt_s[k]:.3f} s before t = {imu.t_s[k]:.3f} s",
                            line=k + 2, field="t_s")
        bad = np.flatnonzero(self.model.samples_per_interval(imu, t_kf) <= 0)
        if len(bad):
            i = int(bad[0])
            raise DataError(self.path, f"no sample between keyframes at t = {t_kf[i]:.3f} s and {t_kf[i + 1]:.3f} s",
                            field="t_s")

    # ------------------------------------------------------------------ values and factors
    def _whole(self, i0: int, i1: int) -> bool:
        """Whether keyframes ``i0..i1`` are the whole problem: the second IMU enters only then.

        The initialisation (its growing windows, the dead-reckoning pass's bias re-estimations) solves the
        primary alone, exactly as with one IMU: on car-s1 seed 3 (600 s, 60 s outages every 180 s) the
        windows with the second IMU in them, its later bias nodes started at zero, re-estimated the
        primary's biases three times where one IMU needed one, fell back to the growing windows and
        diverged (integrity failed); the global solve then starts from the primary's initial guess.
        """
        return i0 == 0 and i1 == self.K - 1

    def insert_initial(self, values, i0: int, i1: int) -> None:
        """From the primary's values (set again at every call: the initialisation's windows move them and do
        not solve these): ``Y(i) = X(i) T_ab``, ``U(i) = V(i) + R_wa (omega_a x lever)`` (the primary's
        raw gyro), and each bias node's gyro part from the rigid body's one angular rate,
        ``b_b = mean(w_b) - R_ab^T (mean(w_a) - b_a)`` over the node's span (:meth:`_gyro_bias_guess`)."""
        imu_a = self.ctx.imu
        lever = self.cfg.lever_a_m
        k = np.clip(np.searchsorted(imu_a.t_s, self.ctx.t_kf, side="left"), 0, len(imu_a.t_s) - 1)
        for i in range(i0, i1 + 1):
            pose = values.atPose3(X(i))
            R_wa = pose.rotation().matrix()
            _put(values, Y(i), pose.compose(self.T_ab))
            _put(values, U(i), values.atVector(V(i)) + R_wa @ np.cross(imu_a.gyro_radps[k[i]], lever))
        for j in range(self.J):
            if self.node_kf[j] <= i1:
                b_a = values.atConstantBias(B(j)).gyroscope() if values.exists(B(j)) else np.zeros(3)
                _put(values, Z(j), gtsam.imuBias.ConstantBias(np.zeros(3), self._gyro_bias_guess(j, b_a)))
        if self.use_M and not values.exists(H0):
            values.insert(H0, gtsam.imuBias.ConstantBias())

    def _gyro_bias_guess(self, j: int, b_a: np.ndarray) -> np.ndarray:
        """The second gyro's bias over node ``j`` given the primary's ``b_a``: both see one angular rate."""
        if self._gyro_means is None:
            t = np.append(self.t_node, self.ctx.t_kf[-1])
            self._gyro_means = (_span_means(self.ctx.imu, t), _span_means(self.imu, t))
        w_a, w_b = self._gyro_means
        return w_b[j] - self.cfg.R_ab.T @ (w_a[j] - b_a)

    def static_factors(self, i0: int, i1: int, first_window: bool) -> list:
        if not self._whole(i0, i1):
            return []
        out = list(self._imu_factors)
        out += [f for _, f in self._bias_factors]
        out += [gtsam.BetweenFactorPose3(X(i), Y(i), self.T_ab, self.rigid_noise) for i in range(self.K)]
        return out

    def linearized_factors(self, values, i0: int, i1: int) -> list:
        """No factors to relinearise; the gravity of the intervals is refreshed at the second body's positions (as
        the primary's are by :meth:`Problem.refresh_gravity <fgnav.graph.problem.Problem.refresh_gravity>`)."""
        if not self._whole(i0, i1):
            return []
        p = np.array([values.atPose3(Y(i)).translation() for i in range(self.K)])
        g = self.model.gtsam_gravity(p[:-1], 0.5 * (p[:-1] + p[1:]))
        for i in range(self.K - 1):
            self.params[i].n_gravity = g[i]
        return []

    # ------------------------------------------------------------------ outputs and bookkeeping
    def solution(self, values, marginals) -> Solution:
        """The second body's trajectory and bias nodes (with marginal covariances when ``marginals``)."""
        return solution_from_values(self.ctx.frame, self.ctx.t_kf.copy(), values, Y, U, Z, self.J, self.t_node.copy(),
                                    marginals)

    def tables(self, values, marginals) -> dict:
        sol = self.solution(values, marginals)
        return {f"trajectory_{self.cfg.name}": sol.navigation_table(), f"imu_bias_{self.cfg.name}": sol.bias_table()}

    def factor_counts(self) -> dict[str, int]:
        return {"second_imu_preintegrated": self.K - 1, "second_imu_bias_process": len(self._bias_factors),
                "rigid_body": self.K}

    def key_kinds(self) -> dict[str, str]:
        n = self.cfg.name
        return {CHR_POSE: f"pose of IMU {n}", CHR_VEL: f"velocity of IMU {n}", CHR_BIAS: f"IMU bias of {n}",
                CHR_TURN_ON: f"IMU turn-on bias of {n}"}

    def key_getters(self) -> dict[str, str]:
        return {CHR_POSE: "atPose3", CHR_VEL: "atVector", CHR_BIAS: "atConstantBias", CHR_TURN_ON: "atConstantBias"}

    def key_time(self, char: str, index: int) -> float | None:
        if char in (CHR_POSE, CHR_VEL):
            return float(self.ctx.t_kf[index])
        if char == CHR_BIAS:
            return float(self.t_node[index])
        return None
