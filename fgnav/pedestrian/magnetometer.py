"""Magnetometer heading for a walking foot, and the declared flat floor (docs/pedestrian.md).

**Magnetometer.** A foot stands still for ~0.5 s every step: its mean magnetometer reading over the
stance is one measurement of the field in its body frame, ``m_b = R_wb^T m_w + hard_iron_b``, with
``m_w`` the local field stated in ``pedestrian.magnetometer`` (declination, inclination, intensity).
It becomes GTSAM's C++ ``MagPoseFactorPose3`` (``bM = scale * bRn * direction + bias``, the rotation of
the pose, the hard-iron offset as the known bias) at the stance's middle keyframe, under a Cauchy
kernel: indoors the field is bent by steel and wiring near the floor, and a stance on such a spot
reads a field tens of uT off, which the kernel down-weights instead of turning the foot.  The factor
constrains all three angles; roll and pitch are already held by the accelerometers, so what it adds is
the heading, which nothing else observes between the start and the end of a walk.  Why the stance mean:
the foot is still, the sensor noise averages over ~100 samples, and one factor per step keeps the graph
as it was (no new keyframes).

**Flat floor.** ``PoseTranslationPrior3D`` (C++) at every stance's middle keyframe: the height (the
working frame's up axis) at the first stance's declared one (``feet[].start_enu_m[2]``) within
``flat_floor_sigma_m``, east and north free (1 km).  The residual is the world-frame translation, so the
foot's tilt does not enter.  Held at the declared height rather than tied to the first stance's
estimate: the first stance is itself held there by the start gauge within ``start_sigma_m``, and a prior
needs no new C++ factor.
"""
from __future__ import annotations

from pathlib import Path

import gtsam
import numpy as np

from ..errors import DataError
from ..tables import TableSpec, read_rows

MAG_COLUMNS = ("t_s", "mx_b_uT", "my_b_uT", "mz_b_uT")
#: east and north left free by the flat-floor prior [m]
_FREE_M = 1e3


def read_mag(path) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s (N,), m_b_uT (N, 3))`` from a ``mag_<foot>.csv`` (body axes x forward, y left, z up) [s, uT]."""
    path = Path(path)
    rows = read_rows(path, TableSpec(required=MAG_COLUMNS), "magnetometer")
    for c in MAG_COLUMNS[1:]:
        # the AK8963's range is +-4800 uT; the Earth's field is 25-65 uT: a reading in gauss or nT is
        # off by 100 or 1000 and is refused as a whole below, a single wild value is a glitch
        rows.flag_outside(c, -5000.0, 5000.0, "beyond any magnetometer's range (uT expected)")
    rows.settle()
    t = rows["t_s"]
    m = np.column_stack([rows[c] for c in MAG_COLUMNS[1:]])
    norm = np.median(np.linalg.norm(m, axis=1)) if len(m) else 0.0
    if not 5.0 < norm < 500.0:
        raise DataError(path, f"median field magnitude {norm:.4g}: the Earth's field is 25-65 uT; "
                              "the columns must be in uT (gauss x 100, nT / 1000)", field="mx_b_uT")
    return t, m


def stance_means(t_s: np.ndarray, m_b: np.ndarray, stances) -> tuple[np.ndarray, np.ndarray]:
    """Mean reading over every stance ``(start_s, end_s)`` and its number of samples (0: none)."""
    t_s = np.asarray(t_s)
    lo = np.searchsorted(t_s, [a for a, _ in stances], side="left")
    hi = np.searchsorted(t_s, [b for _, b in stances], side="right")
    csum = np.vstack([np.zeros(3), np.cumsum(m_b, axis=0)])
    n = hi - lo
    mean = (csum[hi] - csum[lo]) / np.maximum(n, 1)[:, None]
    return mean, n


def stance_middle_keyframes(stance_of_kf: np.ndarray) -> np.ndarray:
    """Index of the middle keyframe of every stance (``stance_of_kf``: stance index per keyframe, -1 in swings)."""
    n = int(stance_of_kf.max()) + 1
    out = np.empty(n, int)
    for s in range(n):
        idx = np.flatnonzero(stance_of_kf == s)
        out[s] = idx[len(idx) // 2]
    return out


#: a stance's reading counts as an inlier for the sigmas when its whitened residual (3 axes) is within
#: the chi-square 99 % point of 3 degrees of freedom
INLIER_NORM = 3.368


def mag_factors(X, stance_of_kf, means, counts, field_w_uT, hard_iron_b_uT, sigma_uT, robust_k: float | None):
    """``MagPoseFactorPose3`` at every stance's middle keyframe with a reading (``X``: index -> pose key).

    ``sigma_uT``: one sigma for every stance, or one per stance (``MagnetometerConfig.stance_sigma_uT``);
    ``robust_k`` None: Gaussian factors (:func:`inlier_factors`).
    """
    g = gtsam.NonlinearFactorGraph()
    F = float(np.linalg.norm(field_w_uT))
    direction = np.asarray(field_w_uT, float) / F
    sig = np.broadcast_to(np.asarray(sigma_uT, float), (len(counts),))
    kernel = None if robust_k is None else gtsam.noiseModel.mEstimator.Cauchy(robust_k)
    bias = np.asarray(hard_iron_b_uT, float)
    for s, i in enumerate(stance_middle_keyframes(stance_of_kf)):
        if counts[s] > 0:
            noise = gtsam.noiseModel.Isotropic.Sigma(3, float(sig[s]))
            if kernel is not None:
                noise = gtsam.noiseModel.Robust.Create(kernel, noise)
            g.add(gtsam.MagPoseFactorPose3(X(i), means[s], F, direction, bias, noise))
    return g


def inlier_factors(gaussian: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> gtsam.NonlinearFactorGraph:
    """The Gaussian magnetometer factors whose stance reads the declared field at the solution (whitened
    residual within :data:`INLIER_NORM`), for the marginals.

    Why: the solve uses the Cauchy kernel, and GTSAM's marginals take its IRLS weight at the solution,
    ``1 / (1 + |e|^2 / k^2)`` of the whitened 3-axis residual: for a reading that fits (``|e|^2`` about 3)
    that is 0.57 at k = 2, so the sigmas counted each good stance as half of one.  On straight-93 (20
    seeds) the attitude's largest principal axis (heading) came out at 0.6 of its sigma, position and
    velocity conservative with it.  The inliers count in full here; a disturbed stance (outside) not at all.
    """
    out = gtsam.NonlinearFactorGraph()
    for n in range(gaussian.size()):
        f = gaussian.at(n)
        if 2.0 * f.error(values) <= INLIER_NORM ** 2:
            out.add(f)
    return out


def flat_floor_factors(X, stance_of_kf, height_m: float, sigma_m: float):
    """``PoseTranslationPrior3D`` on the height of every stance's middle keyframe (module docstring)."""
    g = gtsam.NonlinearFactorGraph()
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([_FREE_M, _FREE_M, sigma_m]))
    for i in stance_middle_keyframes(stance_of_kf):
        g.add(gtsam.PoseTranslationPrior3D(X(i), np.array([0.0, 0.0, height_m]), noise))
    return g
