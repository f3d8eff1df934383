"""Attitude conventions and rotation helpers.

fgnav's conventions, stated once (see also ``docs/conventions.md``):

- navigation frame: local-level ENU (x east, y north, z up) at the current position;
- body frame: x forward, y left, z up (FLU);
- ``R_nb`` rotates body-frame vectors into the navigation frame (``v_n = R_nb @ v_b``);
- ``heading_deg``: clockwise from north, in [0, 360);
- ``pitch_deg``: nose up positive, in [-90, 90];
- ``roll_deg``: right side down positive, in (-180, 180].

With ``psi = 90 deg - heading`` (the yaw counter-clockwise from east),
``R_nb = Rz(psi) @ Ry(-pitch) @ Rx(roll)``.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

_AXIS_LETTERS = {
    "F": (1.0, 0.0, 0.0),
    "B": (-1.0, 0.0, 0.0),
    "L": (0.0, 1.0, 0.0),
    "R": (0.0, -1.0, 0.0),
    "U": (0.0, 0.0, 1.0),
    "D": (0.0, 0.0, -1.0),
}


def axes_to_R_bs(axes) -> np.ndarray:
    """Rotation from a sensor frame to fgnav's body frame (FLU).

    Parameters
    ----------
    axes : str or array_like (3, 3)
        Either three letters naming, in order, where the sensor's x, y and z axes point in the
        vehicle (``F``orward, ``B``ack, ``L``eft, ``R``ight, ``U``p, ``D``own), e.g. ``"FRD"`` or
        ``"RFU"``; or the 3x3 rotation matrix ``R_bs`` itself (rows = body axes).

    Raises
    ------
    ValueError
        If the letters are unknown, repeat an axis or describe a left-handed frame, or if the
        matrix is not a rotation.
    """
    if isinstance(axes, str):
        letters = axes.strip().upper()
        if len(letters) != 3 or any(c not in _AXIS_LETTERS for c in letters):
            raise ValueError(f"axes {axes!r}: expected three letters from F, B, L, R, U, D such as 'FLU' or 'FRD'")
        R = np.array([_AXIS_LETTERS[c] for c in letters]).T
    else:
        R = np.asarray(axes, dtype=float)
        if R.shape != (3, 3):
            raise ValueError(f"axes matrix must be 3x3, got shape {R.shape}")
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
        raise ValueError(f"axes {axes!r} do not form an orthonormal frame")
    if np.linalg.det(R) < 0:
        raise ValueError(f"axes {axes!r} describe a left-handed frame; a sensor frame must be right-handed")
    return R


def euler_to_R_nb(roll_deg, pitch_deg, heading_deg) -> np.ndarray:
    """Roll, pitch, heading [deg] (fgnav conventions) to ``R_nb``, shape ``(..., 3, 3)``."""
    roll, pitch, heading = np.broadcast_arrays(
        np.asarray(roll_deg, float), np.asarray(pitch_deg, float), np.asarray(heading_deg, float)
    )
    zyx = np.stack([90.0 - heading, -pitch, roll], axis=-1).reshape(-1, 3)
    R = Rotation.from_euler("ZYX", zyx, degrees=True).as_matrix()
    return R.reshape(roll.shape + (3, 3))


def R_nb_to_euler(R_nb) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``R_nb`` (..., 3, 3) to ``(roll_deg, pitch_deg, heading_deg)`` in fgnav conventions."""
    R = np.asarray(R_nb, dtype=float)
    roll = np.degrees(np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    pitch = np.degrees(np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0)))
    psi = np.degrees(np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    heading = np.mod(90.0 - psi, 360.0)
    return roll, pitch, heading


def wrap_deg(angle_deg) -> np.ndarray:
    """Wrap angles [deg] into [-180, 180)."""
    return np.mod(np.asarray(angle_deg, float) + 180.0, 360.0) - 180.0


def skew(v) -> np.ndarray:
    """Cross-product matrix ``[v]x`` so that ``skew(a) @ b == cross(a, b)``; works on ``(..., 3)``."""
    # filled in place: nested np.stack costs ~30 us a call, and the online mode calls this at every
    # keyframe through the vehicle models (measured hot path)
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


def exp_so3(phi) -> np.ndarray:
    """Rotation matrix of the rotation vector ``phi`` [rad], shape ``(..., 3, 3)``."""
    phi = np.asarray(phi, dtype=float)
    return Rotation.from_rotvec(phi.reshape(-1, 3)).as_matrix().reshape(phi.shape[:-1] + (3, 3))


def log_so3(R) -> np.ndarray:
    """Rotation vector [rad] of the rotation matrix ``R``, shape ``(..., 3)``."""
    R = np.asarray(R, dtype=float)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


def euler_jacobian_body(R_nb, eps: float = 1e-6) -> np.ndarray:
    """Jacobian of (roll, pitch, heading) [rad] with respect to a body-frame rotation perturbation.

    For ``R = R_nb @ Exp(delta)`` returns ``J`` (..., 3, 3) with ``d(euler) = J @ delta``; used to
    turn an attitude covariance in the body tangent space (GTSAM's ``Pose3`` convention) into
    sigmas of roll, pitch and heading.  Central differences: the Euler map is smooth away from
    pitch = +-90 deg, where heading and roll are undefined anyway.
    """
    R = np.asarray(R_nb, dtype=float)
    cols = []
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        Rp = R @ exp_so3(d)
        Rm = R @ exp_so3(-d)
        ep = np.stack(R_nb_to_euler(Rp), axis=-1)
        em = np.stack(R_nb_to_euler(Rm), axis=-1)
        diff = wrap_deg(ep - em)
        cols.append(np.radians(diff) / (2 * eps))
    return np.stack(cols, axis=-1)
