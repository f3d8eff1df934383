"""Stationary detection and the zero-velocity / heading-hold constraints."""
from pathlib import Path

import numpy as np
import pytest

from fgnav.graph.problem import Problem
from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions

DEMO = Path(__file__).resolve().parents[1] / "data" / "car-s1-demo"


@pytest.fixture(scope="module")
def demo():
    rec = read_dataset(DEMO)
    return rec, Problem(rec, RunOptions())


def _true_stops(truth, max_speed=0.01):
    speed = np.linalg.norm(truth.vel_enu_mps, axis=1)
    still = speed < max_speed
    edges = np.flatnonzero(np.diff(still.astype(int)))
    bounds = np.concatenate([[0], edges + 1, [len(still)]])
    return [(truth.t_s[a], truth.t_s[b - 1]) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if still[a]]


def test_detected_intervals_are_true_stops_and_cover_them(demo):
    rec, problem = demo
    z = problem.block("zupt")
    speed = np.linalg.norm(rec.truth.vel_enu_mps, axis=1)
    for a, b in z.intervals:
        m = (rec.truth.t_s >= a) & (rec.truth.t_s <= b)
        assert speed[m].max() < z.detector.max_speed_mps, (a, b)  # never while moving (outages included)
    # where a zero velocity is imposed, the true speed is within the constraint's own sigma
    v_kf = np.array([np.interp(problem.t_kf[z.kf_still], rec.truth.t_s, rec.truth.vel_enu_mps[:, c]) for c in range(3)]).T
    assert np.linalg.norm(v_kf, axis=1).max() < problem.opt.zupt.sigma_velocity_mps
    for a, b in _true_stops(rec.truth):
        if b - a < 5.0:
            continue
        covered = sum(max(0.0, min(b, d) - max(a, c)) for c, d in z.intervals)
        assert covered >= (b - a) - 2.0, (a, b, z.intervals)  # lose at most the two edge windows


def test_cruising_through_an_outage_is_not_stationary(demo):
    rec, problem = demo
    z = problem.block("zupt")
    for a, b in [(o[0], o[1]) for o in np.array(_gnss_gaps(problem.gnss.gd.t_s))]:
        assert not any(c < b and d > a for c, d in z.intervals), (a, b)


def _gnss_gaps(t):
    d = np.diff(t)
    return [(t[i], t[i + 1]) for i in np.flatnonzero(d > 2.0)]


def test_factors_only_inside_stops(demo):
    rec, problem = demo
    z = problem.block("zupt")
    assert len(z.kf_still) > 0 and len(z.pairs) > 0
    t = problem.t_kf[z.kf_still]
    assert all(any(a <= x <= b for a, b in z.intervals) for x in t)
    counts = problem.factor_counts()
    assert counts["zero_velocity"] == len(z.kf_still) and counts["heading_hold"] == len(z.pairs)
    off = Problem(rec, RunOptions(zupt={"enabled": False}))
    assert off.block("zupt") is None
