"""Reader of CARMEN robot logs (2-D laser scans with wheel odometry), as in the Radish / Freiburg
SLAM-evaluation data sets.

Lines used (other message types are skipped, ``#`` starts a comment)::

    ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp
    FLASER n r_1 ... r_n x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp

``x y theta`` of FLASER is the laser pose and ``odom_*`` the robot pose from wheel odometry, both in
the odometry frame (metres, radians, counter-clockwise).  Beams span 180 degrees from the robot's right
(-90 deg) to its left, in equal steps (CARMEN's default for a front SICK laser: 1 deg for 180 beams);
``fov_deg`` and ``start_angle_deg`` override that.  Times are the IPC time stamps [s] -- the ones the
benchmark relations use.
"""
from __future__ import annotations

import bz2
import gzip
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError


@dataclass(frozen=True)
class LaserLog:
    """2-D laser scans with the odometry pose at each scan.

    Attributes
    ----------
    t_s : (N,) float
        Scan time (IPC time stamp) [s].
    ranges_m : (N, B) float
        Ranges of the ``B`` beams [m].
    angles_rad : (B,) float
        Beam angles in the laser frame (x forward, y left), counter-clockwise [rad].
    odom_xyt : (N, 3) float
        Robot pose from wheel odometry ``(x_m, y_m, theta_rad)`` in the odometry frame.
    laser_xyt : (N, 3) float
        Laser pose as logged, same frame.
    max_range_m : float
        Readings at or beyond this are "no return".
    """

    t_s: np.ndarray
    ranges_m: np.ndarray
    angles_rad: np.ndarray
    odom_xyt: np.ndarray
    laser_xyt: np.ndarray
    max_range_m: float

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def laser_in_robot_xyt(self) -> np.ndarray:
        """Laser pose in the robot frame (from the first scan: CARMEN logs a fixed offset)."""
        o, las = self.odom_xyt[0], self.laser_xyt[0]
        c, s = np.cos(o[2]), np.sin(o[2])
        d = las[:2] - o[:2]
        return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], np.arctan2(np.sin(las[2] - o[2]), np.cos(las[2] - o[2]))])

    def points(self, k: int, min_range_m: float = 0.05) -> np.ndarray:
        """Valid returns of scan ``k`` as ``(M, 2)`` points in the laser frame [m]."""
        r = self.ranges_m[k]
        ok = (r > min_range_m) & (r < self.max_range_m)
        return np.column_stack([r[ok] * np.cos(self.angles_rad[ok]), r[ok] * np.sin(self.angles_rad[ok])])


def _open(path: Path):
    if path.suffix == ".bz2":
        return bz2.open(path, "rt")
    if path.suffix == ".gz":
        return gzip.open(path, "rt")
    return open(path)


def read_carmen(path, max_range_m: float = 50.0, fov_deg: float = 180.0, start_angle_deg: float = -90.0) -> LaserLog:
    """Read the FLASER messages of a CARMEN log (plain, ``.gz`` or ``.bz2``).

    Parameters
    ----------
    path : path-like
    max_range_m : float
        Readings at or beyond this are treated as "no return" (SICK LMS: 81.9 m saturates; the
        Freiburg evaluations use about 50 m).
    fov_deg, start_angle_deg : float
        Angular span of the beams and the angle of the first one (laser frame, counter-clockwise).

    Raises
    ------
    DataError
        A missing file, a malformed FLASER line (naming the line and the field), a varying beam count,
        time going backwards, or no FLASER line at all.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "CARMEN log not found")
    t, ranges, odom, laser = [], [], [], []
    n_beams = None
    try:
        with _open(path) as f:
            for lineno, line in enumerate(f, start=1):
                if not line.startswith("FLASER"):
                    continue
                tok = line.split()
                try:
                    n = int(tok[1])
                except (IndexError, ValueError):
                    raise DataError(path, f"FLASER: beam count {tok[1:2]} is not an integer", line=lineno, field="num_readings") from None
                if n_beams is None:
                    n_beams = n
                elif n != n_beams:
                    raise DataError(path, f"FLASER with {n} beams after scans of {n_beams}: one laser per log expected", line=lineno, field="num_readings")
                if len(tok) < 2 + n + 7:
                    raise DataError(path, f"FLASER line has {len(tok)} fields, expected {2 + n + 9} "
                                    "(n, n ranges, x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp)", line=lineno)
                try:
                    vals = np.array(tok[2:2 + n + 6], dtype=float)
                    ts = float(tok[2 + n + 6])
                except ValueError as exc:
                    raise DataError(path, f"FLASER: {exc}", line=lineno) from None
                if not np.all(np.isfinite(vals)) or not np.isfinite(ts):
                    raise DataError(path, "FLASER: NaN or infinite value", line=lineno)
                if t and ts <= t[-1]:
                    raise DataError(path, f"time stamp {ts} not after the previous scan's {t[-1]} (times must increase)",
                                    line=lineno, field="ipc_timestamp")
                ranges.append(vals[:n])
                laser.append(vals[n:n + 3])
                odom.append(vals[n + 3:n + 6])
                t.append(ts)
    except (OSError, EOFError) as exc:
        raise DataError(path, f"cannot read: {exc}") from None
    if not t:
        raise DataError(path, "no FLASER (front laser) message in the log")
    r = np.array(ranges)
    if np.any(r < 0):
        raise DataError(path, "negative range in a FLASER message", field="range_readings")
    step = np.radians(fov_deg) / n_beams
    angles = np.radians(start_angle_deg) + step * np.arange(n_beams)
    return LaserLog(np.array(t), r, angles, np.array(odom), np.array(laser), float(max_range_m))
