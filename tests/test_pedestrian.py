"""Stance detection (SHOE) and the DTW metric (docs/pedestrian.md)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fgnav.evaluate_dtw import dtw
from fgnav.pedestrian.stance import detect_stance, stance_intervals

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "gait-tracking-walks"
G = 9.80665


def _gait(rate_hz=200.0, steps=12, stance_s=0.6, swing_s=0.4, seed=0):
    """A foot at rest in stance (gravity, sensor noise, a heel-strike shock) and swinging between."""
    rng = np.random.default_rng(seed)
    n_st, n_sw = int(stance_s * rate_hz), int(swing_s * rate_hz)
    acc, gyr, truth = [], [], []
    for _ in range(steps):
        a = np.tile([0.0, 0.0, G], (n_st, 1)) + rng.normal(0, 0.03, (n_st, 3))
        a[:3] += [0.0, 0.0, 25.0]  # heel strike: a 3-sample shock at the start of the stance
        acc.append(a)
        gyr.append(rng.normal(0, np.radians(0.5), (n_st, 3)))
        truth.append(np.ones(n_st, bool))
        s = np.sin(np.linspace(0, np.pi, n_sw))[:, None]
        acc.append(np.array([0.0, 0.0, G]) + s * [15.0, 0.0, 8.0] * np.sign(np.cos(np.linspace(0, 2 * np.pi, n_sw)))[:, None])
        gyr.append(s * np.radians([0.0, 400.0, 0.0]))
        truth.append(np.zeros(n_sw, bool))
    t = np.arange(sum(len(x) for x in truth)) / rate_hz
    return t, np.concatenate(gyr), np.concatenate(acc), np.concatenate(truth)


def test_stance_found_step_by_step_despite_heel_strikes():
    t, w, a, truth = _gait()
    s = detect_stance(t, w, a)
    iv = stance_intervals(t, s)
    assert len(iv) == 12  # one per step: the heel-strike shocks do not split a stance
    agree = np.mean(s == truth)
    assert agree > 0.9  # boundaries within the window and the ramps of the swing


@pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data/gait-tracking-walks not present (a user's clone)")
@pytest.mark.parametrize("name, standing_s", [("short_walk", 10.0), ("long_walk", 10.0)])
def test_real_walks_give_a_stance_per_step(name, standing_s):
    d = pd.read_csv(SHARED / f"{name}.csv")
    t = d.iloc[:, 0].to_numpy()
    w = np.radians(d.iloc[:, 1:4].to_numpy())
    a = d.iloc[:, 4:7].to_numpy() * G
    iv = stance_intervals(t, detect_stance(t, w, a))
    dur = np.array([b - e for e, b in iv])
    walking = dur[dur < 2.0]
    # human walking: stance 0.2-0.8 s, a stride of 0.8-1.4 s
    assert 0.2 < np.median(walking) < 0.8
    walk_time = t[-1] - t[0] - dur[dur >= 2.0].sum()
    assert walk_time / 1.4 < len(walking) + 2 and len(walking) < walk_time / 0.8 + 2
    assert dur.max() > standing_s  # the standing start is one stance


def _dtw_reference(a, b):
    """Textbook DTW by dynamic programming on squared distances: sqrt of the optimal path's sum."""
    n, m = len(a), len(b)
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            D[i, j] = np.sum((a[i - 1] - b[j - 1]) ** 2) + min(D[i - 1, j], D[i, j - 1], D[i - 1, j - 1])
    return np.sqrt(D[n, m])


def test_dtw_matches_the_textbook_recursion():
    rng = np.random.default_rng(2)
    t = np.arange(40) / 10.0  # at the metric's 10 Hz, so that resampling keeps the samples
    a = np.cumsum(rng.normal(size=(40, 2)), axis=0)
    b = a + rng.normal(0, 0.5, size=(40, 2))
    r = dtw(t, a, t, b)
    ref = _dtw_reference(a[: r["samples"][0]], b[: r["samples"][1]])
    assert r["dtw_m"] == pytest.approx(ref, rel=1e-9)
    assert r["dtw_mean_m"] <= r["dtw_m"]


def test_dtw_is_zero_for_the_same_path_and_absorbs_a_lag():
    t = np.linspace(0, 60, 601)
    p = np.stack([np.cos(t / 10), np.sin(t / 10)], axis=1) * 20
    assert dtw(t, p, t, p)["dtw_m"] == pytest.approx(0.0, abs=1e-12)
    same_path_later = dtw(t, p, t + 3.0, p)  # the same path walked 3 s later
    point_by_point = np.mean(np.linalg.norm(p[30:] - p[:-30], axis=1))  # what a time-matched error would be
    assert same_path_later["dtw_mean_m"] < 0.2 * point_by_point
