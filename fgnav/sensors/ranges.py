"""Range measurements to beacons: two-way range, time of arrival (TOA) and time difference (TDOA).

Plain numpy, vectorised over measurements, shared by the factor graph (:mod:`fgnav.graph.range_block`
turns them into linear factors rebuilt by the outer loop) and by snapshot estimators
(:mod:`fgnav.multilateration`).

Geometry (working frame ``w``, metres)
--------------------------------------
The ranging antenna sits at ``a_w = p_w + R_wb l_b`` (lever arm ``l_b`` in the body frame, FLU).
The geometric range to a beacon at ``b_w`` is ``rho = |H (a_w - b_w)|`` with ``H = I`` in 3-D and the
horizontal projection (east, north) in 2-D (the beacons' and the vehicle's heights then play no part).

Measurement models (all in metres)
----------------------------------
- range: ``z = (1 + s) rho + o + n``, with a range offset ``o`` (antenna and electronics delay) and a
  scale factor ``s`` (dimensionless; sound speed for acoustics, clock rate or propagation speed for
  radio), per beacon or per sensor;
- TOA: ``z = (1 + s) rho + o + c + n`` with ``c`` the unknown emission time (or receiver clock
  offset) times the propagation speed, one per epoch, shared by all beacons measured at that epoch;
- TDOA: ``z = (1 + s)(rho_1 - rho_2) + o_1 - o_2 + n`` between beacon 1 and the reference beacon 2
  (the emission time cancels; a per-sensor offset does too).

State convention (GTSAM's ``Pose3``): attitude ``R_wb Exp(dtheta)``, position ``p_w + R_wb dp``;
beacon positions ``b_w + db``.  Residuals are predicted minus measured.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..transform import skew

#: smallest geometric range used in the unit vector (a vehicle exactly on a beacon) [m]
_RHO_MIN = 1e-9


@dataclass(frozen=True)
class RangeModel:
    """Range from the ranging antenna to beacons.

    Parameters
    ----------
    lever_b : (3,) float
        Ranging antenna in the body frame [m].
    dims : int
        3 for spatial ranges, 2 for horizontal ranges.
    """

    lever_b: np.ndarray
    dims: int = 3

    def __post_init__(self):
        if self.dims not in (2, 3):
            raise ValueError(f"range dimensions must be 2 or 3, got {self.dims}")

    def _mask(self) -> np.ndarray:
        return np.array([1.0, 1.0, 1.0 if self.dims == 3 else 0.0])

    def antenna_w(self, R_wb, p_w) -> np.ndarray:
        """Antenna positions in ``w`` [m], ``(N, 3)``, for attitudes ``(N, 3, 3)`` and positions ``(N, 3)``."""
        return np.asarray(p_w, float) + np.asarray(R_wb, float) @ np.asarray(self.lever_b, float)

    def geometry(self, R_wb, p_w, b_w) -> tuple[np.ndarray, np.ndarray]:
        """Geometric ranges ``rho`` ``(N,)`` [m] and unit vectors ``u_w`` ``(N, 3)`` from beacon to antenna.

        In 2-D the vertical component of ``u_w`` is zero.
        """
        d = (self.antenna_w(R_wb, p_w) - np.asarray(b_w, float)) * self._mask()
        rho = np.linalg.norm(d, axis=-1)
        u = d / np.maximum(rho, _RHO_MIN)[..., None]
        return rho, u

    def residual(self, R_wb, p_w, b_w, z_m, offset_m=0.0, scale=0.0, clock_m=0.0) -> np.ndarray:
        """Predicted minus measured range [m], ``(N,)`` (TOA: ``clock_m`` is the emission-time term)."""
        rho, _ = self.geometry(R_wb, p_w, b_w)
        return (1.0 + np.asarray(scale, float)) * rho + offset_m + clock_m - np.asarray(z_m, float)

    def jacobians(self, R_wb, p_w, b_w, scale=0.0) -> dict[str, np.ndarray]:
        """Jacobians of :meth:`residual`.

        Returns
        -------
        dict
            ``rot`` (N,3) w.r.t. ``dtheta``; ``pos`` (N,3) w.r.t. ``dp`` (body axes); ``beacon`` (N,3)
            w.r.t. ``db`` (working frame); ``scale`` (N,) = ``rho``; ``offset`` and ``clock`` (N,) = 1.
        """
        R_wb = np.asarray(R_wb, float)
        rho, u = self.geometry(R_wb, p_w, b_w)
        g = (1.0 + np.asarray(scale, float))
        g = np.broadcast_to(g, rho.shape)[..., None]
        uR = np.einsum("ni,nij->nj", u, R_wb)  # u^T R
        return {
            "rot": -g * (uR @ skew(np.asarray(self.lever_b, float))),
            "pos": g * uR,
            "beacon": -g * u,
            "scale": rho,
            "offset": np.ones_like(rho),
            "clock": np.ones_like(rho),
        }


@dataclass(frozen=True)
class TdoaModel:
    """Range difference ``rho_1 - rho_2`` between a beacon and a reference beacon.

    Parameters
    ----------
    ranges : RangeModel
        Antenna lever arm and dimensions.
    """

    ranges: RangeModel

    def residual(self, R_wb, p_w, b1_w, b2_w, z_m, offset1_m=0.0, offset2_m=0.0, scale=0.0) -> np.ndarray:
        """Predicted minus measured range difference [m], ``(N,)``."""
        r1, _ = self.ranges.geometry(R_wb, p_w, b1_w)
        r2, _ = self.ranges.geometry(R_wb, p_w, b2_w)
        return (1.0 + np.asarray(scale, float)) * (r1 - r2) + offset1_m - offset2_m - np.asarray(z_m, float)

    def jacobians(self, R_wb, p_w, b1_w, b2_w, scale=0.0) -> dict[str, np.ndarray]:
        """Jacobians of :meth:`residual`: ``rot``, ``pos``, ``beacon1``, ``beacon2`` (N,3), ``scale``
        (N,) = ``rho_1 - rho_2``, ``offset1`` = 1, ``offset2`` = -1."""
        j1 = self.ranges.jacobians(R_wb, p_w, b1_w, scale)
        j2 = self.ranges.jacobians(R_wb, p_w, b2_w, scale)
        return {
            "rot": j1["rot"] - j2["rot"],
            "pos": j1["pos"] - j2["pos"],
            "beacon1": j1["beacon"],
            "beacon2": -j2["beacon"],
            "scale": j1["scale"] - j2["scale"],
            "offset1": np.ones_like(j1["scale"]),
            "offset2": -np.ones_like(j1["scale"]),
        }


def dilution_of_precision(P_enu_clock: np.ndarray, sigma_m: float) -> dict[str, float]:
    """Dilution of precision from a covariance of ``[east, north, up(, clock)]`` [m^2].

    ``HDOP = sqrt(P_ee + P_nn) / sigma``, ``VDOP = sqrt(P_uu) / sigma``, ``PDOP`` the 3-D one, ``TDOP``
    from the clock term (when given) and ``GDOP`` from all of them, for measurements of equal
    ``sigma_m``.  Computed from the marginal covariance of an estimator it equals the textbook
    ``sqrt(diag((G^T G)^-1))`` for a single epoch (tested).
    """
    P = np.asarray(P_enu_clock, float) / sigma_m**2
    out = {"hdop": float(np.sqrt(P[0, 0] + P[1, 1])), "vdop": float(np.sqrt(P[2, 2])),
           "pdop": float(np.sqrt(P[0, 0] + P[1, 1] + P[2, 2]))}
    if P.shape[0] > 3:
        out["tdop"] = float(np.sqrt(P[3, 3]))
        out["gdop"] = float(np.sqrt(np.trace(P)))
    return out
