"""Camera pixel -> point on a horizontal plane of known height, with its covariance.

Two ways, as in S3:

- :class:`PlaneBackProjector`: the calibrated camera's viewing ray (distortion removed with OpenCV)
  intersected with the plane ``z_b = plane_z_b_m`` of the body frame;
- :class:`GroundHomography`: a homography from four (or more) known ground points and their pixels
  (``cv2.findHomography``), no camera model needed.

Both return body-frame ground coordinates ``(x_b, y_b)`` [m] and the covariance that a pixel noise of
``sigma_px`` in each axis induces (central differences of the mapping, so lens distortion is included).
"""
from __future__ import annotations

import numpy as np

from ..extras import require_extra
from ..vision.camera import CameraModel

cv2 = require_extra("cv2")  # OpenCV: fgnav[camera]


class _GroundMap:
    def to_ground(self, uv: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def with_covariance(self, uv: np.ndarray, sigma_px: float, step_px: float = 0.5):
        """Ground points ``(N, 2)`` and covariances ``(N, 2, 2)`` of pixels ``uv`` with noise ``sigma_px``."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        p = self.to_ground(uv)
        J = np.empty((len(uv), 2, 2))
        for a in range(2):
            d = np.zeros(2)
            d[a] = step_px
            J[:, :, a] = (self.to_ground(uv + d) - self.to_ground(uv - d)) / (2 * step_px)
        return p, sigma_px**2 * J @ np.swapaxes(J, 1, 2)


class PlaneBackProjector(_GroundMap):
    """Viewing rays of a calibrated camera intersected with the plane ``z_b = plane_z_b_m``.

    Parameters
    ----------
    camera : CameraModel
    plane_z_b_m : float
        Height of the plane holding the target's tracked point, in the body frame [m].
    """

    def __init__(self, camera: CameraModel, plane_z_b_m: float):
        self.camera = camera
        self.plane_z_b_m = float(plane_z_b_m)

    def to_ground(self, uv):
        d_b = self.camera.rays_c(uv) @ self.camera.R_bc.T
        t = self.camera.t_bc
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (self.plane_z_b_m - t[2]) / d_b[:, 2]
        lam = np.where(lam > 0, lam, np.nan)  # rays that never meet the plane in front of the camera
        return t[:2] + lam[:, None] * d_b[:, :2]


class GroundHomography(_GroundMap):
    """Pixel -> ground homography from point correspondences (``cv2.findHomography``, least squares).

    Parameters
    ----------
    pixels : (M, 2) float
        Pixels of at least four known ground points (distorted as seen; the homography is exact only
        for an undistorted image, so give a ``camera`` to remove distortion first).
    ground_b : (M, 2) float
        The same points on the plane, body frame [m].
    camera : CameraModel, optional
        Used only to undistort pixels.
    """

    def __init__(self, pixels, ground_b, camera: CameraModel | None = None):
        self.camera = camera
        px = self._ideal(np.asarray(pixels, float))
        H, _ = cv2.findHomography(px.astype(np.float64), np.asarray(ground_b, np.float64), 0)
        if H is None:
            raise ValueError("homography: the ground points are degenerate (collinear or repeated)")
        self.H = H

    def _ideal(self, uv):
        return self.camera.undistort(uv) if self.camera is not None else uv

    def to_ground(self, uv):
        u = self._ideal(np.asarray(uv, float).reshape(-1, 2))
        h = np.column_stack([u, np.ones(len(u))]) @ self.H.T
        return h[:, :2] / h[:, 2:3]
