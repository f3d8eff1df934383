"""Kalman baselines on fgnav's own models: an error-state EKF at IMU rate and its RTS smoother.

    from fgnav.graph.problem import Problem
    from fgnav.kalman import KalmanOptions, run_ekf, run_rts
    problem = Problem(recording, run_options)
    sol_ekf = run_ekf(problem)                 # filtered, at the graph's keyframes
    sol_rts = run_rts(problem)                 # smoothed

or, sharing one forward pass::

    fw = ErrorStateEkf(problem, KalmanOptions()).run(for_smoother=True)
    sol_ekf, sol_rts = fw.solution(), rts_smooth(fw).solution()

Modules, one concept each: :mod:`~fgnav.kalman.state` (error-state layout, injection/reset, the map
to GTSAM's tangent spaces), :mod:`~fgnav.kalman.propagate` (strapdown mechanisation and error
transition in the Earth-fixed working frame), :mod:`~fgnav.kalman.updates` (measurement updates from
:mod:`fgnav.sensors` models, S2 gating), :mod:`~fgnav.kalman.initial` (the graph's alignment and
priors), :mod:`~fgnav.kalman.history` (keyframe storage), :mod:`~fgnav.kalman.ekf`,
:mod:`~fgnav.kalman.rts`, :mod:`~fgnav.kalman.output` (to :class:`fgnav.solution.Solution`),
:mod:`~fgnav.kalman.options`, :mod:`~fgnav.kalman.so3` (batched rotations).
"""
from .ekf import ErrorStateEkf, FilterRun, run_ekf
from .options import S2_GATE_NIS, KalmanOptions
from .rts import SmootherRun, rts_smooth, run_rts
from .state import (
    NominalState,
    StateLayout,
    error_to_pose_tangent,
    pose_covariance,
    pose_jacobian_to_error,
)

__all__ = [
    "S2_GATE_NIS",
    "ErrorStateEkf",
    "FilterRun",
    "KalmanOptions",
    "NominalState",
    "SmootherRun",
    "StateLayout",
    "error_to_pose_tangent",
    "pose_covariance",
    "pose_jacobian_to_error",
    "rts_smooth",
    "run_ekf",
    "run_rts",
]
