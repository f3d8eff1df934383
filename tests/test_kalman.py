"""Kalman baselines: shared measurement models, mechanisation, transition, consistency, graph agreement.

Statistical bounds are derived in the tests that use them.
"""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import B, G, V, X

from fgnav.alignment import nav_state
from fgnav.config import GnssBias
from fgnav.earth import LocalFrame
from fgnav.evaluate import anees_consistency, error_table
from fgnav.graph.problem import Problem
from fgnav.io.dataset import read_dataset
from fgnav.kalman import (
    ErrorStateEkf,
    NominalState,
    StateLayout,
    rts_smooth,
    so3,
)
from fgnav.kalman.problem_view import GnssView, gnss_view
from fgnav.kalman.propagate import (
    EarthModel,
    ImuSegments,
    Mechanisation,
    propagate_biases,
)
from fgnav.kalman.state import (
    error_to_pose_tangent,
    pose_covariance,
    pose_jacobian_to_error,
    reset_jacobian,
)
from fgnav.kalman.updates import GnssMeasurements, kalman_update, s2_inflation
from fgnav.options import RunOptions
from fgnav.sensors.gnss import GnssPositionModel, GnssVelocityModel
from fgnav.sim import simulate
from fgnav.solvers.batch import smooth
from fgnav.transform import euler_to_R_nb

rng = np.random.default_rng(11)


def _opts(rec, **kw) -> RunOptions:
    """Run options leaving out the sensors (or modes) the filter has no update for."""
    from fgnav.kalman.problem_view import unsupported_sensors

    opt = RunOptions(progress=False, **kw)
    opt.without = list(opt.without) + unsupported_sensors(rec, opt)
    return opt


def _rand_state(L: StateLayout) -> NominalState:
    R = euler_to_R_nb(*rng.uniform(-10, 10, 2), rng.uniform(0, 360))
    return NominalState(R, rng.normal(0, 100, 3), rng.normal(0, 10, 3), rng.normal(0, 1e-3, 6),
                        rng.normal(0, 1e-3, 6), rng.normal(0, 1, 3))


def _numjac(f, n, eps):
    cols = []
    for j in range(n):
        d = np.zeros(n)
        d[j] = eps[j] if np.ndim(eps) else eps
        cols.append((f(d) - f(-d)) / (2 * d[j]))
    return np.stack(cols, axis=-1)


# --- the error-state convention and the shared GNSS models --------------------------------------------

def test_pose_tangent_map_is_gtsam_retract():
    """``T`` maps the filter's [dtheta_b, dp_w] to GTSAM's Pose3 tangent: Pose3.retract(T dx) == x (+) dx."""
    L = StateLayout(True, True)
    x = _rand_state(L)
    dx = np.zeros(L.n)
    dx[L.TH] = rng.normal(0, 1e-4, 3)
    dx[L.P] = rng.normal(0, 1e-3, 3)
    xi = error_to_pose_tangent(x.R_wb) @ np.r_[dx[L.TH], dx[L.P]]
    pose = gtsam.Pose3(gtsam.Rot3(x.R_wb), x.p_w).retract(xi)
    y = x.inject(dx, L)
    assert np.allclose(pose.rotation().matrix(), y.R_wb, atol=1e-9)
    assert np.allclose(pose.translation(), y.p_w, atol=1e-7)
    # covariance map: T P T^T, translation block rotated into body axes
    P = np.diag(rng.uniform(1, 2, 6))
    Pp = pose_covariance(P, x.R_wb)
    assert np.allclose(Pp[3:, 3:], x.R_wb.T @ P[3:, 3:] @ x.R_wb)


def _gnss_fixture(use_bias=True):
    lever = np.array([0.5, -0.3, 1.2])
    n = 4
    C = np.stack([euler_to_R_nb(*rng.uniform(-1, 1, 2), rng.uniform(0, 360)) for _ in range(n)])
    vel = rng.normal(0, 10, (n, 3))
    vel[2, 2] = np.nan  # horizontal velocity only at one epoch
    gd = SimpleNamespace(t_s=np.arange(n, dtype=float) + 0.5, kf=np.arange(n), z_w=rng.normal(0, 100, (n, 3)), C_wn=C,
                         sigma_p=np.full((n, 3), 0.5), vel_n=vel, sigma_v=np.full((n, 3), 0.05))
    bias = GnssBias(sigma_e_m=1, sigma_n_m=1, sigma_u_m=2, corr_time_s=300) if use_bias else None
    view = GnssView(gd, GnssPositionModel(lever), GnssVelocityModel(lever), True, bias)
    imu = SimpleNamespace(t_s=np.arange(0.0, 5.0, 0.01), gyro_radps=rng.normal(0, 0.3, (500, 3)))
    L = StateLayout(True, use_bias)
    frame = LocalFrame(55.7, 37.5, 150.0)
    return view, GnssMeasurements(view, frame, imu, L), L


@pytest.mark.parametrize("use_bias", [True, False])
def test_ekf_H_is_the_derivative_of_the_shared_gnss_models(use_bias):
    """H (built from the sensors' Jacobians through the convention map) == numerical d residual / d dx."""
    _, meas, L = _gnss_fixture(use_bias)
    for m in range(4):
        x = _rand_state(L)
        lin = meas.linearise(x, m)

        def r(dx, x=x, m=m):
            y = x.inject(dx, L)
            out = [meas.position_residual(y, m)]
            rv = meas.velocity_residual(y, m)
            out.append(rv[np.isfinite(rv)])
            return np.concatenate(out)

        eps = np.full(L.n, 1e-6)
        J = _numjac(r, L.n, eps)
        # the velocity model treats the bias-corrected gyro as known (as the graph's factor does)
        J[:, L.BG] = 0.0
        assert np.allclose(lin.H, J, atol=1e-6), np.abs(lin.H - J).max()
        assert np.allclose(lin.r, r(np.zeros(L.n)))
        assert len(lin.r) == (5 if m == 2 else 6)


def test_ekf_H_equals_the_graph_gnss_factor_jacobian(tmp_path):
    """On the same state, the EKF's H is the graph's GNSS factor Jacobian times the convention map."""
    from helpers import straight_drive

    rec = read_dataset(straight_drive(tmp_path / "d", duration_s=8.0))
    bias = GnssBias(sigma_e_m=1.0, sigma_n_m=1.0, sigma_u_m=2.0, corr_time_s=300.0)
    cfg = rec.config.model_copy(update={"gnss": rec.config.gnss.model_copy(update={"position_bias": bias})})
    rec = type(rec)(cfg, rec.frame, rec.imu, rec.gnss, None)
    problem = Problem(rec, RunOptions())
    view = gnss_view(problem)
    L = StateLayout(problem.use_M, True)
    meas = GnssMeasurements(view, problem.frame, problem.imu, L)
    values = gtsam.Values()
    states = {}
    for i in range(problem.K):
        x = _rand_state(L)
        states[i] = x
        values.insert(X(i), gtsam.Pose3(gtsam.Rot3(x.R_wb), x.p_w))
        values.insert(V(i), x.v_w)
    for j in range(problem.J):
        values.insert(B(j), gtsam.imuBias.ConstantBias(np.zeros(3), np.zeros(3)))
    for m in range(len(view.gd.t_s)):
        values.insert(G(m), states[int(view.gd.kf[m])].g_n)
    block = problem.block("gnss")
    m = 3
    i = int(view.gd.kf[m])
    x = states[i].copy_with(b=np.zeros(6))
    r = block.residuals(values, np.array([m]))
    lin = meas.linearise(x, m)
    sp, sv = view.gd.sigma_p[m], view.gd.sigma_v[m]
    T = error_to_pose_tangent(x.R_wb)
    Hp_graph = np.hstack([r.J_pos_rot_per_rad[0], r.J_pos_p_per_m[0]]) * sp[:, None] @ T
    assert np.allclose(lin.H[:3, L.TH], Hp_graph[:, :3], atol=1e-10)
    assert np.allclose(lin.H[:3, L.P], Hp_graph[:, 3:], atol=1e-10)
    assert np.allclose(lin.H[:3, L.G], r.J_pos_bias_per_m[0] * sp[:, None])
    assert np.allclose(lin.r[:3], r.pos_sigma[0] * sp)
    assert np.allclose(lin.H[3:, L.TH], r.J_vel_rot_per_rad[0] * sv[:, None], atol=1e-10)
    assert np.allclose(lin.H[3:, L.V], r.J_vel_v_per_mps[0] * sv[:, None])
    assert np.allclose(lin.r[3:], r.vel_sigma[0] * sv)
    # and the one conversion function is that product
    J_pose = np.hstack([r.J_pos_rot_per_rad[0], r.J_pos_p_per_m[0]])
    assert np.allclose(pose_jacobian_to_error(J_pose, x.R_wb), J_pose @ T)


def test_reset_jacobian_first_order():
    """After injecting the estimate ``d``, the error ``delta`` about the old nominal becomes ``G (delta - d)``."""
    L = StateLayout(False, False)
    x = _rand_state(L)
    d = rng.normal(0, 1e-2, 3)
    delta = d + rng.normal(0, 1e-3, 3)
    y = x.copy_with(R_wb=x.R_wb @ so3.exp(d))
    true = x.copy_with(R_wb=x.R_wb @ so3.exp(delta))
    e_after = true.minus(y, L)[L.TH]
    G = reset_jacobian(d, L)[L.TH, L.TH]
    assert np.linalg.norm(e_after - G @ (delta - d)) < 1e-4 * np.linalg.norm(delta - d)
    assert np.linalg.norm(e_after - (delta - d)) > 10 * np.linalg.norm(e_after - G @ (delta - d))


def test_s2_gating_inflates_to_the_threshold():
    c = 1 + 3 * np.sqrt(2)
    nu = np.array([0.1, 2.0, -4.0])  # NIS 0.01, 4, 16 with S = 1
    S = np.ones(3)
    var = np.full(3, 0.5)
    v2 = s2_inflation(nu, S, var, c)
    assert v2[0] == var[0] and v2[1] == var[1]
    assert np.isclose(nu[2] ** 2 / (S[2] - var[2] + v2[2]), c)


def test_kalman_update_matches_information_form():
    n, m = 6, 3
    A = rng.normal(size=(n, n))
    P = A @ A.T + np.eye(n)
    meas = SimpleNamespace(H=rng.normal(size=(m, n)), r=rng.normal(size=m), var=rng.uniform(0.5, 1, m),
                           kind=np.zeros(m, int), comp=np.arange(m))
    dx, P1, _ = kalman_update(P, meas)
    Pi = np.linalg.inv(np.linalg.inv(P) + meas.H.T @ np.diag(1 / meas.var) @ meas.H)
    assert np.allclose(P1, Pi)
    assert np.allclose(dx, Pi @ meas.H.T @ np.diag(1 / meas.var) @ (-meas.r))


# --- mechanisation and error transition on simulated data ------------------------------------------------

@pytest.fixture(scope="module")
def car_short(tmp_path_factory):
    """300 s of car-s1 at 100 Hz (a 50 s stop, then town driving with turns)."""
    ds = simulate("car-s1", tmp_path_factory.mktemp("car") / "ds", seed=3, duration_s=300.0, imu_rate_hz=100.0)
    rec = read_dataset(ds)
    return rec, Problem(rec, _opts(rec))


def _interval_in_turn(problem, t_min=60.0, max_rate=0.5):
    """A keyframe interval after ``t_min`` with the largest yaw rate up to ``max_rate`` [rad/s].

    (A short car-s1 run compresses its manoeuvres up to several rad/s; at such rates GTSAM's
    first-order Coriolis correction of the attitude is no longer exact, the filter's rotation is.)"""
    imu = problem.imu
    best, bi = -1.0, None
    for i in range(problem.K - 1):
        if problem.t_kf[i] < t_min:
            continue
        m = (imu.t_s > problem.t_kf[i]) & (imu.t_s <= problem.t_kf[i + 1])
        w = np.abs(imu.gyro_radps[m, 2]).mean() if m.any() else 0.0
        if best < w < max_rate and np.abs(imu.gyro_radps[m]).max() < 2 * max_rate:
            best, bi = w, i
    return bi


def test_mechanisation_matches_the_graph_preintegration(car_short):
    """Over a keyframe interval in a turn, the filter's strapdown equals GTSAM's prediction (the graph's IMU model).

    The attitude is compared with the exact solution ``Exp(-omega_ie T) R0 prod Exp(omega_k dt_k)``
    (piecewise-constant rates), and with GTSAM to the size of its first-order Coriolis correction,
    ``|omega_ie| T |theta|`` for a body rotation ``theta`` over the interval.
    """
    _, problem = car_short
    fw = ErrorStateEkf(problem).run(for_smoother=False)
    i = _interval_in_turn(problem)
    x = fw.history.x_filt[i]
    seg = ImuSegments(problem.imu, problem.t_kf)
    earth = EarthModel(problem.frame)
    end = Mechanisation(seg, earth).interval(x, i).end
    sl = seg.interval(i)
    R = x.R_wb
    for w, h in zip(seg.gyro[sl] - x.b[3:], seg.dt[sl], strict=False):
        R = so3.exp(-earth.omega_ie_w * h) @ R @ so3.exp(w * h)
    assert np.linalg.norm(so3.log(R.T @ end.R_wb)) < 1e-12
    bias = gtsam.imuBias.ConstantBias(x.b[:3], x.b[3:])
    # gravity of the interval at the filter's positions (the graph refreshes it to its estimate likewise)
    g = problem.imu_model.gtsam_gravity(x.p_w[None], 0.5 * (x.p_w + end.p_w)[None])
    # preintegrated at this bias (GTSAM's own bias correction is first order)
    (pim,), _ = problem.imu_model.preintegrate(problem.imu, problem.t_kf[i:i + 2], g, [bias])
    ns = pim.predict(nav_state(x.R_wb, x.p_w, x.v_w), bias)
    T = problem.t_kf[i + 1] - problem.t_kf[i]
    theta = np.linalg.norm(so3.log(x.R_wb.T @ end.R_wb))
    assert theta > 0.2  # a turn
    assert np.linalg.norm(so3.log(ns.attitude().matrix().T @ end.R_wb)) < np.linalg.norm(earth.omega_ie_w) * T * theta
    assert np.linalg.norm(ns.velocity() - end.v_w) < 3e-4 * T
    assert np.linalg.norm(ns.position() - end.p_w) < 2e-4 * T


def test_error_transition_is_the_derivative_of_the_mechanisation(car_short):
    """Each column of Phi equals the finite difference of the nominal propagation (in a turn)."""
    _, problem = car_short
    ek = ErrorStateEkf(problem)
    fw = ek.run(for_smoother=False)
    i = _interval_in_turn(problem)
    L = ek.layout
    x0 = fw.history.x_filt[i].copy_with(m=fw.history.x_filt[i].b + 1e-3)  # GM decay towards m exercised
    T = float(problem.t_kf[i + 1] - problem.t_kf[i])

    def prop(dx):
        y = propagate_biases(ek.mech.interval(x0.inject(dx, L), i).end, problem.bias_proc, T, ek.gnss_tau)
        return y

    ref = prop(np.zeros(L.n))
    _, Phi = ek.dyn.propagate(np.zeros((L.n, L.n)), ek.mech.interval(x0, i), x0.R_wb)
    scale = np.ones(L.n)
    scale[L.P] = 1e-2
    scale[L.V] = 1e-3
    scale[L.TH] = 1e-5
    scale[L.B] = 1e-5
    if L.M is not None:
        scale[L.M] = 1e-5
    J = _numjac(lambda d: prop(d).minus(ref, L), L.n, scale)
    # compare column by column relative to the column's size (the state units differ).  The nominal
    # holds the bias constant within an interval while Phi lets its error relax towards the turn-on
    # part inside the interval (an h / tau ~ 1e-3 effect): for the turn-on columns only the bias rows,
    # and a tolerance of T / tau on the others.
    tol = T / np.min(problem.bias_proc.tau_s) + 2e-4
    rows = np.arange(L.n)
    for j in range(L.n):
        r = rows if L.M is None or j < L.M.start else np.r_[L.B.start:L.n]
        err = np.linalg.norm(Phi[r, j] - J[r, j])
        assert err <= tol * np.linalg.norm(J[r, j]) + 1e-7, (j, Phi[:, j], J[:, j])


# --- statistics on simulated runs --------------------------------------------------------------------------

@pytest.mark.slow
def test_ekf_and_rts_are_consistent_over_seeds(tmp_path):
    """ANEES of the filter and the smoother over 8 seeds of 240 s within chi-square 95 % bounds.

    Bounds: at one epoch the NEES summed over M independent runs is chi-square(3 M) for a consistent
    estimator, so the run-averaged NEES per dof lies in ``chi2.ppf([.025, .975], 3 M) / (3 M)`` with
    95 % probability.  The time average over a run has a variance no larger than one epoch's (the
    errors are positively correlated in time), so the same bounds on the run-and-time average are
    conservative (:func:`fgnav.evaluate.anees_consistency`).  M = 8: [0.52, 1.64].

    GNSS (and stationary constraints) only: with car-s1's odometer the graph's batch solution is as
    overconfident in velocity as the filter on such runs (velocity ANEES 2.2-2.6 on 240 s, seeds 100 and
    102, odometer without NHC), a property of the shared odometer speed model and its keyframe sigmas,
    not of the filter; see docs/kalman.md.
    """
    nees = {k: {g: [] for g in ("position", "velocity", "attitude")} for k in ("ekf", "rts")}
    for s in range(8):
        ds = simulate("car-s1", tmp_path / f"s{s}", seed=100 + s, duration_s=240.0, imu_rate_hz=100.0)
        rec = read_dataset(ds)
        fw = ErrorStateEkf(Problem(rec, _opts(rec, without=["odometer", "nhc"]))).run()
        for k, sol in (("ekf", fw.solution()), ("rts", rts_smooth(fw).solution())):
            err = error_table(sol.navigation_table(), rec.truth)
            for g in nees[k]:
                nees[k][g].append(err[f"nees_{g}"].to_numpy())
    for k, groups in nees.items():
        for g, x in groups.items():
            r = anees_consistency(np.vstack(x), 3)
            assert r["inside"], (k, g, r)


@pytest.mark.slow
def test_graph_and_rts_agree_on_a_near_linear_case(tmp_path):
    """10 Hz GNSS, no outages, no outliers: batch and RTS positions differ by well under their sigmas.

    Both are optimal smoothers of the same nearly linear problem: what separates them is the filter's
    linearisation about its own (predicted) states and its discretisation, so they must agree to a small
    fraction of their sigma -- a tenth here (an unconverged batch, stopped by LM's damping along the
    receiver-bias direction, was 0.19 sigma off before the final Gauss-Newton steps).

    Both are consistent: velocity and attitude ANEES within the single-run conservative bounds
    ``chi2.ppf([.025, .975], 3) / 3``; the position ANEES is only bounded above (a 240 s run sees
    little of the GNSS bias, tau = 600 s, whose prior variance dominates the position covariance,
    so a low ANEES is expected and not evidence of inconsistency).
    """
    ds = simulate("car-s1", tmp_path / "ds", seed=5, duration_s=240.0, imu_rate_hz=100.0, gnss_rate_hz=10.0,
                  gnss_events=(), gnss_outlier_probability=0.0)
    rec = read_dataset(ds)
    opt = _opts(rec)
    sb = smooth(Problem(rec, opt))
    sr = rts_smooth(ErrorStateEkf(Problem(rec, opt)).run()).solution()
    assert np.allclose(sb.t_s, sr.t_s)
    a, b = sb.navigation_table(), sr.navigation_table()
    def var(t):
        return (t[["sigma_e_m", "sigma_n_m", "sigma_u_m"]] ** 2).sum(axis=1).to_numpy()

    ratio = np.linalg.norm(sb.p_w - sr.p_w, axis=1) / np.sqrt(np.minimum(var(a), var(b)))
    assert ratio.max() < 0.1, (np.median(ratio), ratio.max())
    from scipy import stats

    lo, hi = stats.chi2.ppf([0.025, 0.975], 3) / 3
    for tab in (a, b):
        err = error_table(tab, rec.truth)
        for g in ("velocity", "attitude"):
            assert lo < err[f"nees_{g}"].mean() / 3 < hi, g
        assert err["nees_position"].mean() / 3 < hi


# --- aiding sensors: odometer, non-holonomic constraint, baseline, ranges, depth ------------------------

def _error_steps(L: StateLayout) -> np.ndarray:
    """Finite-difference steps per error state (their units differ; position steps of 0.1 m keep the
    rounding of the geodetic height (depth) below 1e-8 of the derivative)."""
    eps = np.full(L.n, 1e-6)
    eps[L.P] = 0.1
    eps[L.V] = 1e-4
    if L.G is not None:
        eps[L.G] = 1e-3
    return eps


def _check_aiding_jacobians(ek, fw, name, kfs, known_gyro=False, min_rows=1, steps=None):
    """H of update ``name`` == numerical derivative of its residual at perturbed filter states, at keyframes ``kfs``."""
    upd = next(u for u in ek.aiding if u.name == name)
    L = ek.layout
    eps = _error_steps(L) if steps is None else steps
    checked = 0
    for i in kfs:
        x = fw.history.x_filt[int(i)]
        # off the filter's estimate, so that nothing is checked at a special point
        x = x.inject(rng.normal(0, 1.0, L.n) * np.minimum(_error_steps(L) * 1e2, 1.0), L)
        lin = upd.linearise(int(i), x)
        if lin is None:
            continue
        J = _numjac(lambda d, x=x, i=i: upd.residual(int(i), x.inject(d, L)), L.n, eps)
        if known_gyro:  # the bias-corrected gyro is treated as known, as in the graph's factor
            J[:, L.BG] = 0.0
        assert np.allclose(lin.r, upd.residual(int(i), x))
        scale = np.maximum(np.abs(J).max(axis=0), 1.0)
        assert np.all(np.abs(lin.H - J) <= 1e-6 * scale), (name, i, np.abs(lin.H - J).max(axis=0))
        checked += len(lin.r) >= min_rows
    assert checked >= 3, (name, checked)
    return upd


@pytest.fixture(scope="module")
def car_runs(car_short):
    """EKF + RTS on the 300 s car-s1 with its odometer and NHC, and with both left out."""
    rec, problem = car_short
    assert {"odometer", "nhc"} <= {b.name for b in problem.blocks}
    out = {}
    for key, p in (("with", problem), ("without", Problem(rec, _opts(rec, without=["odometer", "nhc"])))):
        ek = ErrorStateEkf(p)
        fw = ek.run()
        out[key] = (ek, fw, fw.solution(), rts_smooth(fw).solution())
    return out


def test_odometer_and_nhc_H_are_the_derivatives_of_the_shared_models(car_runs):
    ek, fw, _, _ = car_runs["with"]
    moving = np.flatnonzero(np.linalg.norm(fw.history.x_filt.v_w, axis=1) > 3.0)
    kfs = moving[:: max(1, len(moving) // 6)]
    odo = _check_aiding_jacobians(ek, fw, "odometer", kfs, known_gyro=True)
    nhc = _check_aiding_jacobians(ek, fw, "nhc", kfs, known_gyro=True)
    # the calibration states are in the rows: speed on k (= -measured speed; the mounting angles enter it
    # to second order only), NHC on the mounting angles shared with the odometer (the graph's O(j) node)
    i = int(kfs[0])
    x = fw.history.x_filt[i]
    sl = ek.cal.slices["odometer"]
    h = odo.linearise(i, x).H[0, sl]
    assert np.isclose(h[0], -odo.meas.speed_mps[odo.meas_at_kf[i]]) and np.abs(h[0]) > 3.0
    assert nhc.sl == slice(sl.start + 1, sl.stop)
    assert np.abs(nhc.linearise(i, x).H[:, nhc.sl]).max() > 1.0


def test_odometer_and_nhc_improve_heading_and_recover_the_scale_factor(car_runs, car_short):
    """With odometer + NHC the EKF's heading error halves (the first stop's heading is found once the car
    moves, from the direction of its velocity in the body frame), the smoother's is no worse (on 300 s it
    is GNSS-limited either way), and the scale factor and mounting angles come out within 3 sigma of the
    simulator's truth at every calibration node, with the last node far better known than its prior."""
    import pandas as pd

    from fgnav.sim import PRESETS

    rec, _ = car_short
    head = {}
    for key, (_, _, se, sr) in car_runs.items():
        for sol in (se, sr):
            err = error_table(sol.navigation_table(), rec.truth)
            head[key, sol.method] = float(np.sqrt(np.mean(err["err_heading_deg"] ** 2)))
    assert head["with", "ekf"] < 0.8 * head["without", "ekf"], head
    assert head["with", "rts"] < 1.1 * head["without", "rts"], head
    truth_k = pd.read_csv(Path(rec.source) / "truth_odometer.csv")
    veh = PRESETS["car-s1"].vehicle
    _, _, se, sr = car_runs["with"]
    for sol in (se, sr):
        tab = sol.tables["odometer_calibration"]
        k_true = np.interp(tab["t_s"], truth_k["t_s"], truth_k["scale_factor"])
        assert np.all(np.abs(tab["scale_factor"] - k_true) < 3 * tab["sigma_scale_factor"]), (sol.method, tab)
        assert np.all(np.abs(tab["mounting_pitch_deg"] - veh.mount_pitch_deg) < 3 * tab["sigma_mounting_pitch_deg"])
        assert np.all(np.abs(tab["mounting_heading_deg"] - veh.mount_heading_deg) < 3 * tab["sigma_mounting_heading_deg"])
        assert tab["sigma_scale_factor"].iloc[-1] < 0.05 * rec.config.odometer.scale_factor.initial_sigma
        cal = sol.tables["calibration"].set_index("name")
        assert cal.loc["odometer.scale_factor", "estimability"] > 0.9
        assert cal.loc["imu.gyro_bias_z", "sigma"] < cal.loc["imu.gyro_bias_z", "prior_sigma"]


def test_refused_modes_name_themselves(car_short, s5_short):
    """Unsupported sensors and modes raise a ConfigError naming them; the comparison leaves them out."""
    from fgnav.errors import ConfigError
    from fgnav.kalman.problem_view import check_supported, unsupported_sensors

    rec, _ = car_short
    opt = RunOptions(progress=False, aiding={"odometer": {"distance_window_m": 500.0}})
    with pytest.raises(ConfigError, match="distance windows"):
        ErrorStateEkf(Problem(rec, opt))
    assert "odometer" in unsupported_sensors(rec, opt) and "nhc" not in unsupported_sensors(rec, opt)
    with pytest.raises(ConfigError, match="wheels.*without"):
        check_supported(SimpleNamespace(blocks=[SimpleNamespace(name="gnss"), SimpleNamespace(name="wheels")]))
    rec5 = read_dataset(s5_short)
    opt5 = RunOptions(progress=False, ranging={"ranges": {"beacons": "unknown"}})
    with pytest.raises(ConfigError, match="unknown position"):
        ErrorStateEkf(Problem(rec5, opt5))
    assert "ranges" in unsupported_sensors(rec5, opt5)


@pytest.fixture(scope="module")
def s4_short(tmp_path_factory):
    """150 s of the S4 cart track (60 s stop, then a straight run at 1.5 m/s), baseline along body x, with
    white phase noise, outliers, no multipath and no heading jumps (whose correlated errors neither the
    graph nor the filter models: both are overconfident on them)."""
    return simulate("dual-antenna-s4", tmp_path_factory.mktemp("s4") / "ds", seed=1, duration_s=150.0,
                    imu_rate_hz=100.0, baseline={"multipath_cycles": 0.0, "jump_rate_per_h": 0.0})


@pytest.mark.slow
@pytest.mark.parametrize("use", ["angles", "phases"])
def test_baseline_H_and_heading_within_its_sigma(s4_short, use):
    """Baseline rows: H == numerical derivative; the EKF heading error is within its 3 sigma (at 90 % of
    the keyframes and never beyond 4.5 sigma: the errors are correlated in time over the stop, so a
    single run is a few independent samples) and far below the GNSS-only filter's on a slow cart."""
    rec = read_dataset(s4_short)
    opt = _opts(rec, attitude={"baseline": {"use": use}})
    p = Problem(rec, opt)
    ek = ErrorStateEkf(p)
    fw = ek.run(for_smoother=False)
    kfs = np.linspace(5, p.K - 5, 8).astype(int)
    _check_aiding_jacobians(ek, fw, "baseline", kfs, min_rows=2)
    tab = fw.solution().navigation_table()
    err = error_table(tab, rec.truth)
    z = np.abs(err["err_heading_deg"].to_numpy() / tab["sigma_heading_deg"].to_numpy())
    assert np.mean(z < 3.0) > 0.9 and z.max() < 4.5, (np.mean(z < 3), z.max())
    base = ErrorStateEkf(Problem(rec, _opts(rec, without=["baseline"]))).run(for_smoother=False).solution()
    err0 = error_table(base.navigation_table(), rec.truth)
    def rms(e):
        return float(np.sqrt(np.mean(e["err_heading_deg"] ** 2)))

    assert rms(err) < 0.3 * rms(err0), (rms(err), rms(err0))


@pytest.fixture(scope="module")
def s5_short(tmp_path_factory):
    """400 s of the S5 AUV: 150 s at the surface with GNSS, then submerged with ranges to two
    transponders (sound-speed scale factor per sensor) and depth."""
    return simulate("auv-transponders-s5", tmp_path_factory.mktemp("s5") / "ds", seed=1, duration_s=400.0,
                    imu_rate_hz=50.0)


def test_ranges_and_depth_H_are_the_derivatives_of_the_shared_models(s5_short):
    """Also with an uncertain beacon (its position a state) and per-beacon offsets (the block's layout)."""
    rec = read_dataset(s5_short)
    p = Problem(rec, _opts(rec))
    ek = ErrorStateEkf(p)
    fw = ek.run(for_smoother=False)
    kfs = np.unique(p.block("ranges").timeline.kf)
    kfs = kfs[p.t_kf[kfs] > 200.0][::20]
    _check_aiding_jacobians(ek, fw, "ranges", kfs, min_rows=2)
    # the geodetic height is computed to ~1e-9 m: steps of 1 m and 1 mrad keep its rounding below 1e-6
    steps = _error_steps(ek.layout)
    steps[ek.layout.P] = 1.0
    steps[ek.layout.TH] = 1e-3
    _check_aiding_jacobians(ek, fw, "depth", kfs, steps=steps)
    blk = p.block("ranges")
    blk.status = np.array(["uncertain"] + ["known"] * (len(blk.status) - 1))
    blk.has_var = blk.status != "known"
    blk.prior_sigma[0] = [2.0, 2.0, 1.0]
    blk.off_col = np.arange(len(blk.status)) + blk.n_cal
    blk.n_cal += len(blk.status)
    blk.cal_sigma = np.concatenate([blk.cal_sigma, np.ones(len(blk.status))])
    ek2 = ErrorStateEkf(p)
    assert ek2.layout.n == ek.layout.n + 3 + len(blk.status)
    # the filter's states of the first run, with the new states at their prior means
    hist = fw.history
    c = np.hstack([hist.x_filt.c, np.zeros((len(hist.x_filt), len(blk.status))), np.tile(blk.b_w[0], (len(hist.x_filt), 1))])
    hist.x_filt.c = c
    upd = _check_aiding_jacobians(ek2, fw, "ranges", kfs, min_rows=2)
    H = upd.linearise(int(kfs[0]), hist.x_filt[int(kfs[0])]).H
    assert np.abs(H[:, ek2.cal.slices["beacon 0"]]).max() > 0.5 and np.abs(H[:, ek2.cal.slices["range_cal"]]).max() > 0.5


def test_ranges_filter_is_consistent_and_finds_the_sound_speed(s5_short):
    """Submerged, the filter and smoother stay within their covariance (single-run conservative bound on
    the position ANEES, chi2.ppf(.975, 3) / 3), position well below the GNSS-free drift, and the scale
    factor within 3 sigma of the simulator's truth, well inside its prior."""
    import pandas as pd
    from scipy import stats

    rec = read_dataset(s5_short)
    p = Problem(rec, _opts(rec))
    fw = ErrorStateEkf(p).run()
    hi = stats.chi2.ppf(0.975, 3) / 3
    truth = pd.read_csv(Path(s5_short) / "truth_range_calibration.csv")
    s_true = float(truth["scale_ppm"].iloc[0]) if "scale_ppm" in truth else float(truth.iloc[0]["value"])
    for sol in (fw.solution(), rts_smooth(fw).solution()):
        err = error_table(sol.navigation_table(), rec.truth)
        sub = err[err["t_s"] > 200.0]
        assert sub["nees_position"].mean() / 3 < hi and sub["nees_velocity"].mean() / 3 < hi, sol.method
        assert np.sqrt(np.mean(sub["err_e_m"] ** 2 + sub["err_n_m"] ** 2)) < 1.5
        cal = sol.tables["calibration"].set_index("name").loc["ranges.scale_sensor"]
        assert abs(cal["estimate"] - s_true) < 3 * cal["sigma"] and cal["sigma"] < 0.1 * cal["prior_sigma"], (cal, s_true)
