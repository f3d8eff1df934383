"""Pressure depth: the depth of a sensor below a datum height (water surface), plain numpy.

``depth = h_datum - h(a_w)`` with ``a_w = p_w + R_wb l_b`` the sensor's position and ``h`` its WGS84
ellipsoidal height; to first order ``d depth / d a_w = -up_w`` (the local vertical at the sensor in the
working frame).  State convention as everywhere (GTSAM's Pose3: ``R_wb Exp(dtheta)``, ``p_w + R_wb dp``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..transform import skew


@dataclass(frozen=True)
class DepthModel:
    """Depth of a pressure sensor at lever arm ``lever_b`` below the datum ``datum_h_m`` (ellipsoidal) [m]."""

    lever_b: np.ndarray
    datum_h_m: float

    def residual(self, R_wb, p_w, z_m, frame) -> np.ndarray:
        """Predicted minus measured depth [m], ``(N,)``."""
        a = np.asarray(p_w, float) + np.asarray(R_wb, float) @ np.asarray(self.lever_b, float)
        _, _, h = frame.w_to_geodetic(a)
        return (self.datum_h_m - h) - np.asarray(z_m, float)

    def jacobians(self, R_wb, p_w, frame) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians of :meth:`residual` w.r.t. ``dtheta`` and ``dp``, each ``(N, 3)``."""
        R_wb = np.asarray(R_wb, float)
        a = np.asarray(p_w, float) + R_wb @ np.asarray(self.lever_b, float)
        up = frame.R_wn_at(a)[..., :, 2]
        uR = -np.einsum("ni,nij->nj", up, R_wb)
        return -(uR @ skew(np.asarray(self.lever_b, float))), uR
