"""Run options: how fgnav builds and solves the graph (distinct from what the dataset *is*).

Defaults are what a post-processing user wants without thinking; every option can be set from the
command line or from a YAML file given with ``fgnav run --options FILE``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import ConfigError


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class KeyframeOptions(_Strict):
    """Where the graph has states."""

    #: keyframes at every GNSS epoch, plus regular ones so no interval exceeds this [s]
    max_interval_s: float = Field(default=1.0, gt=0)
    #: a regular keyframe closer than this to a GNSS epoch is dropped [s]
    min_interval_s: float = Field(default=0.05, gt=0)
    #: spacing of IMU bias nodes (bias piecewise constant between them) [s]
    bias_interval_s: float = Field(default=10.0, gt=0)


class GnssOptions(_Strict):
    """How GNSS enters the graph."""

    use_velocity: bool = True
    #: robust kernel on the GNSS position residual (norm of the whitened 3-vector)
    robust: Literal["none", "huber", "cauchy"] = "huber"
    #: kernel threshold in sigmas
    robust_threshold: float = Field(default=5.0, gt=0)
    #: simulated outages: (start_s, duration_s) pairs on the dataset time base; epochs inside are withheld
    outages: list[tuple[float, float]] = Field(default_factory=list)


class ZuptOptions(_Strict):
    """Zero-velocity and heading-hold constraints while stationary (see :mod:`fgnav.graph.zupt_block`)."""

    enabled: bool = True
    #: velocity while standing [m/s] (suspension sway)
    sigma_velocity_mps: float = Field(default=0.02, gt=0)
    #: attitude change between keyframes while standing [deg]
    sigma_rotation_deg: float = Field(default=0.02, gt=0)
    #: displacement between keyframes while standing [m]
    sigma_translation_m: float = Field(default=0.02, gt=0)
    #: detector: window length [s], speed above which a window moves [m/s], shortest stop [s]
    window_s: float = Field(default=0.5, gt=0)
    max_speed_mps: float = Field(default=0.2, gt=0)
    min_duration_s: float = Field(default=2.0, gt=0)
    #: keyframes closer than this to the start or end of a stop get no constraint [s]
    edge_margin_s: float = Field(default=0.5, ge=0)


class SolverOptions(_Strict):
    """Batch solver settings."""

    max_iterations: int = Field(default=100, ge=1)
    relative_error_tol: float = Field(default=1e-6, gt=0)
    #: outer relinearisation of the linearised factors (lever arms, robust weights, gravity)
    max_outer_iterations: int = Field(default=6, ge=1)
    #: stop the outer loop when relinearising moves no GNSS prediction by more than this many sigmas
    outer_tol_sigma: float = Field(default=0.01, gt=0)
    marginals: bool = True


class InitOptions(_Strict):
    """Initialisation (alignment) settings."""

    #: GNSS horizontal speed above which the course gives the heading [m/s]
    min_course_speed_mps: float = Field(default=3.0, gt=0)
    #: prior sigmas on the first state (loose: they only regularise)
    prior_attitude_deg: float = Field(default=10.0, gt=0)
    prior_position_m: float = Field(default=100.0, gt=0)
    prior_velocity_mps: float = Field(default=10.0, gt=0)


class RunOptions(_Strict):
    """All options of ``fgnav run``."""

    mode: Literal["offline"] = "offline"
    #: aiding sensors to leave out (ablations), e.g. ["odometer"]
    without: list[str] = Field(default_factory=list)
    keyframes: KeyframeOptions = Field(default_factory=KeyframeOptions)
    gnss: GnssOptions = Field(default_factory=GnssOptions)
    zupt: ZuptOptions = Field(default_factory=ZuptOptions)
    solver: SolverOptions = Field(default_factory=SolverOptions)
    init: InitOptions = Field(default_factory=InitOptions)
    progress: bool = True


def load_options(path) -> RunOptions:
    """Read run options from a YAML file (unknown keys are errors)."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read options: {exc}") from None
    try:
        return RunOptions.model_validate(raw)
    except ValidationError as err:
        msgs = [f"{path}: field '{'.'.join(map(str, e['loc']))}': {e['msg']}" for e in err.errors()]
        raise ConfigError("\n".join(msgs)) from None
