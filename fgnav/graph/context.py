"""What a sensor block is handed when it attaches: the keyframes and everything it may read of the
problem (:class:`BlockContext`).

A block depends on this and on its own data only: it never reads another block.  What blocks share is
the problem's, offered here: the vehicle calibration (odometer scale factor and mounting angles, used by
the odometer and the non-holonomic constraint), the speed evidence of every block (for stop detection),
a rough position along the recording (for frame rotations).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from gtsam.symbol_shorthand import B

from ..earth import LocalFrame
from ..options import RunOptions
from ..recording import ImuStream


@dataclass
class BlockContext:
    """The keyframes and the problem-wide facts a block attaches to.

    Attributes
    ----------
    t_kf : (K,) float
        Keyframe times [s], increasing.
    node_of : (K-1,) int
        IMU-bias node of each keyframe interval (the smoother's own numbers in an online window).
    t_origin : float or None
        Start of the stream's time grids (IMU-bias and calibration nodes) in an online window; None in a
        whole problem, whose grids start at its first keyframe.
    imu : ImuStream or None
        The IMU samples covering the keyframes (None without an IMU).
    frame : LocalFrame
    opt : RunOptions
    vehicle : VehicleCalibration or None
        The vehicle's calibration states (:mod:`fgnav.graph.vehicle`) when the vehicle has an odometer
        or a non-holonomic constraint.
    speed_evidence : (t_s, speed_mps)
        Every block's measured ground speeds, for stationary detection.
    position_guess : callable(t_s) -> (N, 3) or None
        A rough trajectory in the working frame (the GNSS antenna's fixes interpolated), or None.
    pims : list of gtsam.PreintegratedImuMeasurements or None
        The backbone's preintegration of every keyframe interval (set by the inertial problem once it
        has built them, after the blocks attached; None in an online window and without an IMU).
    """

    t_kf: np.ndarray
    node_of: np.ndarray
    t_origin: float | None
    imu: ImuStream | None
    frame: LocalFrame
    opt: RunOptions
    vehicle: object | None = None
    speed_evidence: tuple = (np.empty(0), np.empty(0))
    position_guess: Callable | None = None
    pims: list | None = None

    @property
    def K(self) -> int:
        return len(self.t_kf)

    def bias_key_of_kf(self, i: int) -> int:
        """Bias node key used by the interval starting at keyframe ``i``."""
        return B(int(self.node_of[min(i, self.K - 2)]))

    def gyro_at(self, values, t_s: np.ndarray, kf: np.ndarray) -> np.ndarray:
        """Bias-corrected gyro rate at times ``t_s``: the sample covering each time minus the bias node of keyframe ``kf``."""
        imu = self.imu
        k = np.clip(np.searchsorted(imu.t_s, t_s, side="left"), 0, len(imu.t_s) - 1)
        w_ib = imu.gyro_radps[k].copy()
        for n, i in enumerate(kf):
            w_ib[n] -= values.atConstantBias(self.bias_key_of_kf(int(i))).gyroscope()
        return w_ib

    def corrected_gyro(self, values, kf: np.ndarray) -> np.ndarray:
        """Bias-corrected gyro at keyframes ``kf`` (as :meth:`gyro_at`, one bias lookup per node)."""
        imu = self.imu
        kf = np.asarray(kf, int)
        k = np.clip(np.searchsorted(imu.t_s, self.t_kf[kf], side="left"), 0, len(imu.t_s) - 1)
        nodes = self.node_of[np.minimum(kf, self.K - 2)]
        u, inv = np.unique(nodes, return_inverse=True)
        bias = np.array([values.atConstantBias(B(int(j))).gyroscope() for j in u]).reshape(-1, 3)
        return imu.gyro_radps[k] - bias[inv]
