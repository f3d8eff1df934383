"""Ranges at their own time stamps (fgnav.graph.range_timing): the keyframe policy, the interval
factors against the exact non-linear residual, accuracy against a keyframe per range, and what the
Kalman baselines refuse."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import V, X
from ranging_helpers import horizontal_rms, range_options, robot_dataset, robot_truth

from fgnav.errors import ConfigError
from fgnav.graph.kinematic import KinematicProblem
from fgnav.io.dataset import read_dataset
from fgnav.pipeline import run

DURATION_S = 30.0


@pytest.fixture(scope="module")
def stamped(tmp_path_factory):
    """Four beacons at 10 Hz each, one every 25 ms (each at its own stamp)."""
    return read_dataset(robot_dataset(tmp_path_factory.mktemp("stamped") / "ds", duration_s=DURATION_S, rate_hz=40.0))


def _truth_values(prob) -> gtsam.Values:
    """Poses and velocities of the truth at the keyframes (the robot's loop, 2-D)."""
    t, x, y, psi, *_ = robot_truth(DURATION_S, 400.0)
    vals = gtsam.Values()
    vx, vy = np.gradient(x, t), np.gradient(y, t)
    for i, tk in enumerate(prob.t_kf):
        xi, yi, pi = (np.interp(tk, t, q) for q in (x, y, psi))
        vals.insert(X(i), gtsam.Pose3(gtsam.Rot3.Yaw(pi), np.array([xi, yi, 0.0])))
        vals.insert(V(i), np.array([np.interp(tk, t, vx), np.interp(tk, t, vy), 0.0]))
    return vals


def test_auto_timing_puts_keyframes_on_the_grid(stamped):
    prob = KinematicProblem(stamped, range_options())
    rb = prob.block("ranges")
    assert rb.timeline.interpolated
    # 30 s on a 0.1 s grid: 301 keyframes instead of one per range (1201)
    assert prob.K == int(round(DURATION_S / 0.1)) + 1 and len(rb.stream) == int(round(DURATION_S * 40)) + 1
    assert np.allclose(np.diff(prob.t_kf), 0.1)
    # every range lies inside its interval; stamps on the grid tie to one keyframe
    mid = rb.timeline.kf2 != rb.timeline.kf
    t = rb.stream.t_s
    assert np.all(prob.t_kf[rb.timeline.kf[mid]] < t[mid]) and np.all(t[mid] < prob.t_kf[rb.timeline.kf2[mid]])
    assert np.allclose(prob.t_kf[rb.timeline.kf[~mid]], t[~mid])
    # a grid finer than the range epochs (0.02 s against 0.025 s): a keyframe per range, as before
    assert not KinematicProblem(stamped, range_options(keyframe_interval_s=0.02)).block("ranges").timeline.interpolated


def test_interval_factors_match_the_exact_residual(stamped):
    prob = KinematicProblem(stamped, range_options())
    rb = prob.block("ranges")
    vals = _truth_values(prob)
    vals.insert(gtsam.symbol("n", 0), gtsam.imuBias.ConstantBias())
    if rb.n_cal:  # the range scale (the dataset default) at 1 %: its Jacobian block is checked too
        vals.insert(rb.key_cal, np.full(rb.n_cal, 0.01))
    i0, i1 = 100, 110
    rows = rb.rows(i0, i1)
    assert (rb.timeline.kf2[rows] != rb.timeline.kf[rows]).sum() >= 30
    factors = rb.linearized_factors(vals, i0, i1)
    rng = np.random.default_rng(3)
    moved = gtsam.Values(vals)
    scale = 1e-3
    for i in range(i0, i1 + 1):
        moved.update(X(i), vals.atPose3(X(i)).retract(rng.normal(0, scale, 6)))
        moved.update(V(i), vals.atVector(V(i)) + rng.normal(0, scale, 3))
    if rb.n_cal:
        moved.update(rb.key_cal, vals.atVector(rb.key_cal) + rng.normal(0, scale * 1e-2, rb.n_cal))
    lin = sum(f.error(moved) for f in factors)
    r = rb.evaluate(moved, rows)["r"] / rb.stream.sigma_m[rows]
    exact = 0.5 * float(np.sum(r**2))
    # first order: the containers predict the moved residuals up to O(|d|^2); a wrong or missing
    # Jacobian block would leave an O(|d|) difference (d / sigma ~ 1e-3 / 0.05 per component)
    assert lin == pytest.approx(exact, rel=1e-3)
    base = sum(f.error(vals) for f in factors)
    assert abs(exact - base) > 100 * abs(lin - exact)


def test_accuracy_as_with_a_keyframe_per_range(stamped):
    sol_i, sum_i = run(stamped, None, range_options())
    sol_k, sum_k = run(stamped, None, range_options(timing="keyframe"))
    assert sum_i["solver"]["keyframes"] < sum_k["solver"]["keyframes"] / 3
    rms_i, rms_k = horizontal_rms(sol_i, stamped), horizontal_rms(sol_k, stamped)
    # the interpolation error of a 0.6 m/s robot over 0.1 s is micrometres: the two solutions agree to
    # within a tenth of the range sigma (0.05 m) and both stay inside it
    assert rms_i < 0.05 and abs(rms_i - rms_k) < 0.005


def test_kalman_view_refuses_interpolated_ranges(stamped):
    rb = KinematicProblem(stamped, range_options(timing="interpolate")).block("ranges")
    with pytest.raises(ConfigError, match="timing: keyframe"):
        rb.kalman_view()
