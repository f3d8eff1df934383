"""IMU model: preintegration in the Earth-fixed working frame, and the bias process.

The preintegration is GTSAM's (Forster et al.); what is fgnav's own is how it is fed:

- each keyframe interval gets its own ``PreintegrationParams`` whose gravity is the WGS84 normal
  gravity at the interval's position, rotated into the working frame, and whose Coriolis rate is the
  Earth rate in the working frame.  Normal gravity already holds the centrifugal acceleration about
  the Earth's axis, but GTSAM 4.3's ``predict`` always adds ``-Omega x (Omega x p)`` about the
  *working frame's* origin (there is no switch in Python); the gravity handed to GTSAM therefore
  carries ``+Omega x (Omega x p_i)`` to cancel it (:meth:`ImuModel.gtsam_gravity`).  This is the exact
  mechanisation in an Earth-fixed frame; the gravity of a params object can be refreshed in place
  when the position estimate moves.
- an IMU sample is the mean over ``(t[k-1], t[k]]``; intervals between keyframes are cut exactly at
  the keyframe times, so a sample straddling a keyframe is split in two (no rounding of epochs).
- GTSAM integrates a sample's specific force with the attitude at the start of the sample, which
  drops ``(omega x f) dt^2 / 2`` per sample (2 mm/s per second in a sharp turn at 200 Hz, measured by
  the simulator's tests); fgnav adds that term to the specific force it feeds (``f + (omega x f) dt/2``).
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from ..config import ImuNoise
from ..earth import LocalFrame
from ..recording import ImuStream

#: integration (position) noise added by GTSAM's preintegration; tiny, for numerical conditioning
_INTEGRATION_VAR = 1e-12


@dataclass(frozen=True)
class BiasProcess:
    """Per-axis bias process for the six bias components ``[accel xyz, gyro xyz]`` (GTSAM order).

    Attributes
    ----------
    sigma0 : (6,) float
        Turn-on (constant part) standard deviation [m/s^2, rad/s].
    sigma : (6,) float
        Gauss-Markov stationary sigma, or random-walk density [unit/sqrt(s)] when ``tau_s`` is inf.
    tau_s : (6,) float
        Correlation times [s]; ``inf`` for a random walk.
    """

    sigma0: np.ndarray
    sigma: np.ndarray
    tau_s: np.ndarray

    @classmethod
    def from_noise(cls, noise: ImuNoise) -> BiasProcess:
        a0, a, ta = noise.bias_process("accel")
        g0, g, tg = noise.bias_process("gyro")
        return cls(np.array([a0] * 3 + [g0] * 3), np.array([a] * 3 + [g] * 3), np.array([ta] * 3 + [tg] * 3))

    @property
    def is_gauss_markov(self) -> np.ndarray:
        return np.isfinite(self.tau_s)

    def transition(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(phi, sigma_w)`` of ``b(t+dt) = phi * b(t) + w`` per component (deviation from the turn-on mean)."""
        gm = self.is_gauss_markov
        phi = np.where(gm, np.exp(-dt_s / np.where(gm, self.tau_s, 1.0)), 1.0)
        var = np.where(gm, self.sigma**2 * (1.0 - phi**2), self.sigma**2 * dt_s)
        return phi, np.sqrt(np.maximum(var, 1e-30))

    def initial_sigma(self) -> np.ndarray:
        """Total prior sigma of the bias at the first node (turn-on and, for Gauss-Markov, stationary part)."""
        return np.sqrt(self.sigma0**2 + np.where(self.is_gauss_markov, self.sigma**2, 0.0))


class ImuModel:
    """One IMU: its white noise for preintegration and its bias process.

    Parameters
    ----------
    noise : ImuNoise
        Noise configuration from ``dataset.yaml``.
    frame : LocalFrame
        Working frame (gravity and Earth rate are expressed in it).
    """

    def __init__(self, noise: ImuNoise, frame: LocalFrame):
        self.noise = noise
        self.frame = frame
        self.bias = BiasProcess.from_noise(noise)
        self._acc_cov = np.eye(3) * noise.accel_white_mps2_sqrt_hz**2
        self._gyro_cov = np.eye(3) * noise.gyro_white_radps_sqrt_hz**2
        self._omega_ie_w = frame.omega_ie_w

    def params(self, g_w: np.ndarray) -> gtsam.PreintegrationParams:
        """Preintegration parameters with gravity ``g_w`` [m/s^2] in the working frame."""
        p = gtsam.PreintegrationParams(np.asarray(g_w, dtype=float))
        p.setAccelerometerCovariance(self._acc_cov)
        p.setGyroscopeCovariance(self._gyro_cov)
        p.setIntegrationCovariance(np.eye(3) * _INTEGRATION_VAR)
        p.setOmegaCoriolis(self._omega_ie_w)
        return p

    def gtsam_gravity(self, p_start_w: np.ndarray, p_mid_w: np.ndarray) -> np.ndarray:
        """Gravity to give GTSAM for intervals starting at ``p_start_w`` and centred on ``p_mid_w``, ``(N, 3)``.

        Normal gravity at the midpoint plus ``Omega x (Omega x p_start)``, which cancels the
        centrifugal term GTSAM's ``predict`` adds about the working-frame origin.
        """
        w = self._omega_ie_w
        return self.frame.gravity_w(p_mid_w) + np.cross(w, np.cross(w, p_start_w))

    def preintegrate(
        self, imu: ImuStream, t_kf: np.ndarray, g_w: np.ndarray, bias_hat: list[gtsam.imuBias.ConstantBias]
    ) -> tuple[list[gtsam.PreintegratedImuMeasurements], list[gtsam.PreintegrationParams]]:
        """Preintegrate the IMU between consecutive keyframes.

        Parameters
        ----------
        imu : ImuStream
            Samples (means over their intervals).
        t_kf : (K,) float
            Keyframe times [s], increasing, inside the IMU span.
        g_w : (K-1, 3) float
            Gravity for each interval, working frame [m/s^2].
        bias_hat : list of K-1 ConstantBias
            Bias linearisation point of each interval.

        Returns
        -------
        pims : list of PreintegratedImuMeasurements, one per interval
        params : list of PreintegrationParams, one per interval, shared with the pims (setting a
            params object's ``n_gravity`` changes what its factor predicts)
        """
        t_end = imu.t_s
        t_beg = imu.t_s - imu.dt_s
        gyro = imu.gyro_radps
        half_wxf = 0.5 * np.cross(imu.gyro_radps, imu.accel_mps2)  # rotation within a sample, per second
        acc = imu.accel_mps2 + half_wxf * imu.dt_s[:, None]
        pims, params = [], []
        k = int(np.searchsorted(t_end, t_kf[0], side="right"))  # first sample ending after t_kf[0]
        n = len(t_end)
        for i in range(len(t_kf) - 1):
            ta, tb = t_kf[i], t_kf[i + 1]
            prm = self.params(g_w[i])
            pim = gtsam.PreintegratedImuMeasurements(prm, bias_hat[i])
            integrate = pim.integrateMeasurement
            # hot path: one GTSAM call per sample; the Python overhead is ~0.3 us of ~1.5 us total
            while k < n:
                if t_beg[k] >= ta and t_end[k] <= tb:  # whole sample inside the interval
                    integrate(acc[k], gyro[k], imu.dt_s[k])
                else:  # a sample split at a keyframe: the part inside, with its own rotation term
                    lo = t_beg[k] if t_beg[k] > ta else ta
                    hi = t_end[k] if t_end[k] < tb else tb
                    if hi > lo:
                        d = hi - lo
                        integrate(imu.accel_mps2[k] + half_wxf[k] * d, gyro[k], d)
                if t_end[k] > tb:
                    break  # this sample continues into the next interval
                k += 1
            pims.append(pim)
            params.append(prm)
        return pims, params

    def samples_per_interval(self, imu: ImuStream, t_kf: np.ndarray) -> np.ndarray:
        """Number of IMU samples overlapping each keyframe interval (0 flags an IMU gap)."""
        t_beg = imu.t_s - imu.dt_s
        first = np.searchsorted(imu.t_s, t_kf[:-1], side="right")
        last = np.searchsorted(t_beg, t_kf[1:], side="left")
        return last - first
