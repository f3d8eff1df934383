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


# --- the walk-s7 preset ------------------------------------------------------------------------------

from fgnav.earth import LocalFrame  # noqa: E402
from fgnav.kalman.propagate import EarthModel, ImuSegments, Mechanisation  # noqa: E402
from fgnav.kalman.state import NominalState  # noqa: E402
from fgnav.recording import ImuStream  # noqa: E402
from fgnav.sim.imu import ideal_imu  # noqa: E402
from fgnav.sim.walk_s7 import WALKS, WalkS7  # noqa: E402
from fgnav.transform import euler_to_R_nb  # noqa: E402


@pytest.mark.parametrize("walk", list(WALKS))
def test_walks_are_closed_and_take_their_s7_duration(walk):
    sc = WalkS7(walk=walk)
    feet = sc.foot_trajectories()
    g = sc.gait
    for tr in feet.values():
        assert np.allclose(tr.fp[-1], tr.fp[0], atol=1e-9)  # ends where it began
        assert tr.t_sw[-1] + g.swing_s <= WALKS[walk][2] - sc.standstill_s + 1e-9  # a final standstill
        assert tr.t_sw[0] >= sc.standstill_s - 1e-9  # the starting standstill
        step = np.linalg.norm(np.diff(tr.fp, axis=0), axis=1)
        assert np.all(step < 1.1 * g.stride_m)
    left, right = feet["left"], feet["right"]
    assert np.linalg.norm(left.fp[0] - right.fp[0]) == pytest.approx(g.lateral_separation_m)
    # the feet alternate: never both in the air
    for t0 in left.t_sw:
        assert not np.any((right.t_sw < t0 + g.swing_s) & (right.t_sw + g.swing_s > t0))


def test_gait_speed_stance_and_heel_strike():
    sc = WalkS7()
    tr = sc.foot_trajectories()["right"]
    g = sc.gait
    t = np.arange(20.0, 30.0, 0.001)
    k = tr.kinematics(t)
    speed = np.linalg.norm(k.v_n, axis=1)
    assert 4.0 < speed.max() < 6.0  # a walking foot's peak speed
    c = tr.t_sw[(tr.t_sw > 20) & (tr.t_sw < 28)]
    for t_strike in c + g.swing_s:
        still = (t > t_strike + 0.3) & (t < t_strike + g.stance_s)  # after the shock: the foot is still
        assert np.abs(k.v_n[still]).max() < 1e-8
    # heel strike: the vertical acceleration peak just after the strike is the declared one
    shock = (t > c[0] + g.swing_s) & (t < c[0] + g.swing_s + 0.2)
    assert np.abs(k.dv_n[shock, 2]).max() == pytest.approx(g.heel_strike_peak_mps2, rel=0.01)
    # the closed-form derivatives are those of the positions and angles (central differences, 0.1 ms,
    # over a swing and the shock after it)
    dt = 1e-4
    fp = tr._enu(np.arange(c[0] - 0.1, c[0] + 1.0, dt))
    for value, rate in ((fp[0], fp[1]), (fp[1], fp[2]), (fp[3], fp[4]), (fp[5], fp[6])):
        num = (value[2:] - value[:-2]) / (2 * dt)
        assert np.abs(num - rate[1:-1]).max() <= 5e-3 * np.abs(rate).max()  # the jerk steps at swing ends


def _dead_reckon(rate_hz, t0=8.0, dur_s=6.0):
    """Error-free IMU of the left foot over a few strides, integrated by the project's mechanisation from
    the truth's start; returns the worst position [m], velocity [m/s] and attitude [deg] error."""
    sc = WalkS7()
    tr = sc.foot_trajectories()["left"]
    t = t0 + np.arange(int(dur_s * rate_hz) + 1) / rate_hz
    gyro, acc = ideal_imu(tr, t, 1.0 / rate_hz)
    imu = ImuStream(t, np.full(len(t), 1.0 / rate_hz), gyro, acc)
    frame = LocalFrame(sc.origin_lat_deg, sc.origin_lon_deg, sc.origin_h_m)
    tk = np.arange(t0, t0 + dur_s + 1e-9, 0.05)
    mech = Mechanisation(ImuSegments(imu, tk), EarthModel(frame))
    T = tr.truth(tk)
    R_wn = frame.R_wn(T.lat_deg, T.lon_deg)
    p = frame.geodetic_to_w(T.lat_deg, T.lon_deg, T.h_m)
    R = R_wn @ euler_to_R_nb(T.rph_deg[:, 0], T.rph_deg[:, 1], T.rph_deg[:, 2])
    v = np.einsum("kij,kj->ki", R_wn, T.vel_enu_mps)
    x = NominalState(R[0], p[0], v[0], np.zeros(6), np.zeros(6), np.zeros(3))
    worst = np.zeros(3)
    for i in range(len(tk) - 1):
        x = mech.interval(x, i).end
        dR = R[i + 1].T @ x.R_wb
        att = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
        worst = np.maximum(worst, [np.linalg.norm(x.p_w - p[i + 1]), np.linalg.norm(x.v_w - v[i + 1]), att])
    return worst


def test_imu_increments_are_those_of_the_trajectory():
    """Dead reckoning of the ideal IMU reproduces the truth to the integration error: small at 200 Hz and
    shrinking with the square of the step (5 times the rate: about 25 times smaller), so not a model error."""
    e200, e1000 = _dead_reckon(200.0), _dead_reckon(1000.0)
    assert e200[0] < 0.03 and e200[1] < 0.01 and e200[2] < 0.01  # 6 s, 6 strides: mm-level
    assert e1000[0] < e200[0] / 10 and e1000[1] < e200[1] / 10


def test_walk_dataset_reads_and_its_imu_noise_is_the_mpu9250s(tmp_path):
    from fgnav.io.dataset import read_dataset
    from fgnav.sim import simulate

    folder = simulate("walk-s7", tmp_path / "w", seed=3)
    rec = read_dataset(folder)
    ped = rec.config.pedestrian
    assert [f.name for f in ped.feet] == ["left", "right"] and ped.closed_loop
    still = rec.imu.t_s < 9.0  # the starting standstill: only noise around a constant bias
    g = rec.imu.gyro_radps[still]
    density = np.degrees(np.std(g - g.mean(axis=0), axis=0)) / np.sqrt(rec.config.imu.rate_hz)
    assert np.allclose(density, 0.01, rtol=0.1)  # the datasheet's 0.01 deg/s/sqrt(Hz)
    a = rec.imu.accel_mps2[still]
    density_ug = np.std(a - a.mean(axis=0), axis=0) / np.sqrt(rec.config.imu.rate_hz) / G * 1e6
    assert np.allclose(density_ug, 300.0, rtol=0.1)
    iv = stance_intervals(rec.imu.t_s, detect_stance(rec.imu.t_s, rec.imu.gyro_radps, rec.imu.accel_mps2))
    tr = WalkS7().foot_trajectories()["left"]
    assert len(iv) == len(tr.t_sw) + 1  # one stance per step, the standstills included


# --- the ZUPT smoother, one foot and two ----------------------------------------------------------------

from dataclasses import replace  # noqa: E402

from walk_helpers import declared_truly, truth_at  # noqa: E402

from fgnav.errors import ConfigError, DataError  # noqa: E402
from fgnav.io.dataset import read_dataset  # noqa: E402
from fgnav.pedestrian.backbone import level_attitude  # noqa: E402
from fgnav.pedestrian.walk import WalkSettings, solve_walk  # noqa: E402


def test_levelling_follows_the_attitude_conventions():
    R = euler_to_R_nb(np.array([3.0]), np.array([-7.0]), np.array([123.0]))[0]
    f_b = R.T @ np.array([0.0, 0.0, G])  # what a still IMU measures
    R_est = level_attitude(np.tile(f_b, (10, 1)), 123.0)
    assert np.allclose(R_est, R, atol=1e-12)


@pytest.fixture(scope="module")
def walk40(tmp_path_factory):
    """A 40 s there-and-back (10 s standstills, 19 strides) with MPU-9250 errors, and the same without errors."""
    from fgnav.sim import simulate

    base = tmp_path_factory.mktemp("walk")
    noisy = simulate("walk-s7", base / "noisy", seed=1, duration_s=40.0)
    ideal = simulate("walk-s7", base / "ideal", seed=1, duration_s=40.0, imu_errors=False)
    return read_dataset(noisy), read_dataset(ideal)


def test_error_free_imu_gives_the_truth(walk40):
    """With an ideal IMU the smoother's only errors are the preintegration's (millimetres, see
    ``WalkOptions.max_swing_interval_s``); a wrong factor (sign, frame, key) would show as metres."""
    _, rec = walk40
    rec = declared_truly(rec)
    res = solve_walk(rec, settings=WalkSettings(feet=("left",), closure=False))
    sol = res.solutions["left"]
    err = np.linalg.norm(sol.p_w - truth_at(rec, "left", sol.t_s), axis=1)
    assert err.max() < 0.02
    assert res.integrity["status"] == "ok"


def test_one_foot_errors_within_their_sigmas_and_the_gauge_held(walk40):
    rec, _ = walk40
    ped = rec.config.pedestrian
    res = solve_walk(rec, settings=WalkSettings(feet=("left",), closure=False))
    sol = res.solutions["left"]
    tab = sol.navigation_table()
    e = sol.p_w - truth_at(rec, "left", sol.t_s)
    s = tab[["sigma_e_m", "sigma_n_m", "sigma_u_m"]].to_numpy()
    assert np.mean(np.abs(e) < 3 * s) > 0.97  # 3 sigma holds 99.7 % of a Gaussian error
    foot = ped.feet[0]
    assert np.linalg.norm(sol.p_w[0] - np.array(foot.start_enu_m)) < 3 * ped.start_sigma_m
    assert tab.heading_deg.iloc[0] == pytest.approx(foot.start_heading_deg, abs=3 * ped.start_heading_sigma_deg)
    assert res.stats["factors"]["zero_velocity"] > 3 * len(res.keyframes["left"].stances) - 5  # start, middle, end


def test_closure_brings_the_end_back_to_the_start(walk40):
    rec, _ = walk40
    sigma = rec.config.pedestrian.closure_sigma_m
    gap = {}
    for closure in (False, True):
        sol = solve_walk(rec, settings=WalkSettings(feet=("left",), closure=closure)).solutions["left"]
        gap[closure] = np.linalg.norm(sol.p_w[-1] - sol.p_w[0])
    assert gap[True] < 3 * sigma
    assert gap[True] < gap[False]  # the truth's gap is 0: closure can only help here


def test_walk_must_start_standing_still(walk40):
    rec, _ = walk40
    imu = rec.imu.slice_time(12.0, 40.0)  # starts in the middle of the walk
    with pytest.raises(DataError, match="start standing still"):
        solve_walk(rec, settings=WalkSettings(feet=("left",)), imus={"left": imu})


def _heading_off(rec, foot, deg):
    """The same recording with one foot's declared start heading wrong by ``deg``."""
    ped = rec.config.pedestrian
    feet = [f.model_copy(update={"start_heading_deg": f.start_heading_deg + deg}) if f.name == foot else f for f in ped.feet]
    cfg = rec.config.model_copy(update={"pedestrian": ped.model_copy(update={"feet": feet, "start_heading_sigma_deg": 0.1})})
    return replace(rec, config=cfg)


def test_foot_bound_is_one_sided(walk40):
    """Inside the bound the factor costs nothing (the same answer to round-off); a foot whose declared
    heading is 15 deg off drifts away from the other, and the bound pulls it back within ~0.9 m.  The bound
    alone: without the preset's declared mid-swing distance (a second factor on the same pairs) and without
    the magnetometer (which would correct the heading itself)."""
    rec, _ = walk40
    ped = rec.config.pedestrian.model_copy(update={"mid_swing_distance_m": None})
    rec = replace(rec, config=rec.config.model_copy(update={"pedestrian": ped}))
    on = solve_walk(rec, settings=WalkSettings(closure=False, foot_bound=True, magnetometer=False))
    off = solve_walk(rec, settings=WalkSettings(closure=False, foot_bound=False, magnetometer=False))
    assert on.stats["factors"]["foot_bound"] > 30
    for name in ("left", "right"):
        assert np.abs(on.solutions[name].p_w - off.solutions[name].p_w).max() < 1e-4
    bad = _heading_off(rec, "right", 15.0)
    D = rec.config.pedestrian.max_foot_separation_m
    sep = {}
    for bound in (False, True):
        res = solve_walk(bad, settings=WalkSettings(closure=False, foot_bound=bound, magnetometer=False))
        L, R = res.solutions["left"], res.solutions["right"]
        sep[bound] = np.max(np.linalg.norm(L.p_w[:, None, :2] - R.p_w[None, :, :2], axis=2).min(axis=1))
    assert sep[False] > 1.5 * D  # 15 deg over a 13 m leg: the feet metres apart
    assert sep[True] < D + 0.3  # held at the bound (the nearest-keyframe distance also spans a half step)


def test_fgnav_run_on_a_walk_writes_every_foot(walk40, tmp_path):
    from fgnav.cli import main

    rec, _ = walk40
    out = tmp_path / "out"
    assert main(["run", rec.source, "--out", str(out), "--no-plots"]) == 0
    for name in ("left", "right"):
        tab = pd.read_csv(out / f"trajectory_{name}.csv")
        assert len(tab) > 100 and np.isfinite(tab.sigma_e_m).all()
        assert len(pd.read_csv(out / f"stances_{name}.csv")) > 15
    assert pd.read_csv(out / "trajectory.csv").equals(pd.read_csv(out / "trajectory_left.csv"))
    import json
    summ = json.loads((out / "summary.json").read_text())
    assert summ["pedestrian"] == {"feet": ["left", "right"], "closure": True, "foot_bound": True}
    one = tmp_path / "one"
    assert main(["run", rec.source, "--out", str(one), "--no-plots", "--without", "right,closure"]) == 0
    assert not (one / "trajectory_right.csv").exists()
    # --mode online: the causal solution (tests/test_pedestrian_online.py); no closure online
    assert main(["run", rec.source, "--out", str(tmp_path / "online"), "--no-plots", "--mode", "online"]) == 0
    assert json.loads((tmp_path / "online" / "summary.json").read_text())["pedestrian"]["closure"] is False


@pytest.mark.slow
def test_s7_table_columns(walk40):
    """tools/s7_table.py on a short walk: the columns are what they say (closure closes, the bound is applied)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("s7_table", Path(__file__).resolve().parents[1] / "tools" / "s7_table.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rec, _ = walk40
    row = mod.one_walk(Path(rec.source))
    sigma = rec.config.pedestrian.closure_sigma_m
    assert row["closure"]["end_max_m"] < 3 * sigma and row["two_feet"]["end_max_m"] < 3 * sigma
    assert row["zupt"]["foot_bound_factors"] == 0 and row["two_feet"]["foot_bound_factors"] > 30
    # the true feet walk on parallel lines 0.2 m apart: the mean distance along the warping path is about that
    assert 0.15 < row["truth_dtw"]["dtw_mean_m"] < 0.25
    assert "| straight-93 |" in mod.table({"straight-93": row})


def test_one_foot_preset_and_its_validation():
    assert list(WalkS7(feet="right").foot_trajectories()) == ["right"]
    assert WalkS7(feet="left,right").foot_names == ("left", "right")
    with pytest.raises(ConfigError, match="feet must be"):
        WalkS7(feet="middle").foot_trajectories()
    with pytest.raises(ConfigError, match="unknown walk"):
        WalkS7(walk="marathon").plan()
