"""Initial state and covariance of the filter: the graph's alignment and the graph's priors.

The first state is the one the graph's initialiser starts from (:func:`fgnav.alignment.align`
through :class:`fgnav.graph.initial.WindowedInitializer`: levelling, GNSS course carried back with
the gyro, lever arm removed); the covariance is the graph's priors on ``X(0)``, ``V(0)``, ``B(0)``,
``M(0)`` and ``G(0)`` (:meth:`fgnav.graph.problem.Problem.priors` and the bias factors), and the
priors of the aiding sensors' calibration states (:class:`fgnav.kalman.aiding.CalibrationStates`,
from the blocks' own prior means and sigmas).
"""
from __future__ import annotations

import numpy as np

from ..alignment import Alignment
from ..graph.initial import WindowedInitializer
from .problem_view import gnss_view
from .state import NominalState, StateLayout


def initial_state(problem, layout: StateLayout, gyro_bias: str = "alignment",
                  calibration=None) -> tuple[NominalState, np.ndarray, Alignment]:
    """``(x0, P0, alignment)`` at the first keyframe.

    Parameters
    ----------
    problem : fgnav.graph.problem.Problem
    layout : StateLayout
    gyro_bias : {"alignment", "zero"}
        Initial gyro-bias estimate: the alignment's stationary guess (the graph's initial value) or 0.
    calibration : fgnav.kalman.aiding.CalibrationStates, optional
        Prior means and sigmas of the calibration states (needed when ``layout.n_cal > 0``).

    Notes
    -----
    The graph's bias prior is ``B(0) - M ~ N(0, sigma_gm^2)`` and ``M ~ N(0, sigma_0^2)`` for a
    Gauss-Markov component (``B(0) ~ N(0, sigma_0^2)`` for a random walk), so ``var(b) = sigma_0^2 +
    sigma_gm^2``, ``cov(b, m) = var(m) = sigma_0^2``.  The GNSS bias prior is ``N(0, sigma^2)`` per
    ENU axis; its process is stationary, so the prior holds at any start time.
    """
    init = WindowedInitializer(problem)
    # the graph's own first state: one initialisation for filter and smoother
    R_wb, p_w, v_w, bias0 = init.first_state()
    al = init.alignment
    b = np.zeros(6)
    if gyro_bias == "alignment":
        b[3:] = np.asarray(bias0.gyroscope(), float)
    m = b.copy() if layout.use_turn_on else np.zeros(6)
    c0 = calibration.mean0.copy() if layout.n_cal else np.zeros(0)
    x0 = NominalState(np.asarray(R_wb, float), np.asarray(p_w, float), np.asarray(v_w, float), b, m, np.zeros(3), c0)

    io = problem.opt.init
    L = layout
    P0 = np.zeros((L.n, L.n))
    P0[L.TH, L.TH] = np.eye(3) * np.radians(io.prior_attitude_deg) ** 2
    # the Pose3 prior is isotropic in translation, so the same in body and working-frame axes
    P0[L.P, L.P] = np.eye(3) * io.prior_position_m**2
    P0[L.V, L.V] = np.eye(3) * io.prior_velocity_mps**2
    bp = problem.bias_proc
    gm = bp.is_gauss_markov
    var_b = np.where(gm, bp.sigma0**2 + bp.sigma**2, bp.sigma0**2)
    P0[L.B, L.B] = np.diag(var_b)
    if L.M is not None:
        P0[L.M, L.M] = np.diag(bp.sigma0**2)
        P0[L.B, L.M] = P0[L.M, L.B] = np.diag(np.where(gm, bp.sigma0**2, 0.0))
    if L.G is not None:
        P0[L.G, L.G] = np.diag(gnss_view(problem).bias_sigma ** 2)
    if L.C is not None:
        P0[L.C, L.C] = np.diag(calibration.sigma0**2)
    return x0, P0, al
