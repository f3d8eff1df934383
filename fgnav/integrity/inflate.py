"""Reported sigmas scaled by the measured noise factor, so that a reported sigma is never a lie.

When a sensor's residuals scatter ``s`` times more than its stated noise, the smoother's covariance,
computed from the stated noise, is too small.  If every measurement's noise were understated by the
same ``s``, the estimate would be unchanged and its covariance exactly ``s^2`` times larger (the
a-posteriori variance factor of least squares).  With several sensors the exact factor needs a re-solve;
the largest scale among the sensors is an upper bound that keeps the sigmas honest (conservative where
that sensor does not dominate a state).  It is applied only above 1.1 (a clean run is untouched: the
clean demo drive's largest scale is 0.93) and never below 1: pessimistic stated noise is reported as
such, not used to shrink sigmas.
"""
from __future__ import annotations

import numpy as np

#: scales at or below this leave the sigmas as computed
DEAD_BAND = 1.1


def inflation_factor(noise_scale: dict[str, float]) -> float:
    """The factor for the reported sigmas: the largest noise scale, when above :data:`DEAD_BAND`."""
    f = max(noise_scale.values(), default=1.0)
    return float(f) if f > DEAD_BAND else 1.0


def inflate(sol, factor: float) -> None:
    """Scale the solution's covariances by ``factor**2`` and the calibration sigmas by ``factor``, in place."""
    if factor == 1.0:
        return
    f2 = factor * factor
    sol.P_pose = None if sol.P_pose is None else sol.P_pose * f2
    sol.P_vel = None if sol.P_vel is None else sol.P_vel * f2
    sol.P_bias = None if sol.P_bias is None else sol.P_bias * f2
    cal = sol.tables.get("calibration")
    if cal is not None and len(cal):
        cal = cal.copy()
        cal["sigma"] = cal["sigma"] * factor
        with np.errstate(invalid="ignore", divide="ignore"):
            cal["estimability"] = np.clip(1.0 - cal["sigma"] / cal["prior_sigma"], 0.0, 1.0)
        sol.tables["calibration"] = cal
