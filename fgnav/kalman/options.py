"""Settings of the Kalman baselines (the data, noise, priors and keyframes come from ``RunOptions``)."""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

#: S2's gate on a scalar normalised innovation squared: mean + 3 sigma of a chi-square with 1 dof
S2_GATE_NIS = 1.0 + 3.0 * float(np.sqrt(2.0))


class KalmanOptions(BaseModel):
    """How the error-state EKF and its RTS smoother run.

    Attributes
    ----------
    gating : {"auto", "none", "s2"}
        GNSS outlier treatment.  ``"s2"``: each scalar component's normalised innovation squared
        ``nu_i^2 / S_ii`` is compared with ``gate_nis``; above it, ``R_ii`` is inflated so that it
        equals ``gate_nis`` (the measurement is kept, down-weighted).  ``"auto"`` follows the graph's
        ``RunOptions.gnss.robust``: ``"none"`` there gives none here, a kernel gives ``"s2"``.
    gate_nis : float
        Gate on the scalar NIS (default ``1 + 3 sqrt(2)``, mean + 3 sigma of chi-square(1)).
    cov_step_s : float
        Longest covariance step [s].  The nominal state is integrated at the IMU rate; the error
        covariance in steps of at most this length, each transition in closed form from the samples
        inside it (:class:`fgnav.kalman.propagate.ErrorDynamics`).
    heading_hold : bool
        Also turn the graph's heading hold on detected stops into a zero-angular-rate update on the
        gyro bias (approximate: the filter keeps no clone of the previous attitude, so the gyro noise
        in the measured relative rotation is treated as independent).  It keeps the EKF's heading
        from wandering on long stops, but makes the RTS overconfident there; off by default.  The
        zero-velocity constraint of the same block is always applied.
    readmission : bool
        With ``"s2"`` gating: re-admit GNSS after an outage when two returning fixes agree with each
        other and not with the filter, by scaling the filter's covariance instead of the fixes'
        (:mod:`fgnav.kalman.readmission`).  Off: S2's gate alone.
    initial_gyro_bias : {"alignment", "zero"}
        Initial gyro-bias estimate: the alignment's stationary guess (what the graph starts from)
        or zero.  The prior covariance is the graph's either way.
    """

    model_config = ConfigDict(extra="forbid")

    gating: Literal["auto", "none", "s2"] = "auto"
    gate_nis: float = Field(default=S2_GATE_NIS, gt=0)
    cov_step_s: float = Field(default=0.1, gt=0)
    heading_hold: bool = False
    readmission: bool = True
    initial_gyro_bias: Literal["alignment", "zero"] = "alignment"

    def gating_for(self, robust: str) -> str:
        """Resolved gating (``"none"`` or ``"s2"``) given the graph's robust kernel."""
        if self.gating != "auto":
            return self.gating
        return "none" if robust == "none" else "s2"
