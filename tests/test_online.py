"""Online mode: stream buffers, causal keyframes, block windows, the fixed-lag smoother, and failures.

Most replays use the bundled demo drive (data/car-s1-demo: 25 s standing, then driving; 50 Hz IMU, 1 Hz
GNSS with a modelled receiver bias) cut to a few minutes, with the default 1 s keyframes so that the
file runs in well under a minute.
"""
import json
from dataclasses import replace
from pathlib import Path

import gtsam
import numpy as np
import pandas as pd
import pytest
from gtsam.symbol_shorthand import G, V, X

from fgnav.cli import main
from fgnav.evaluate import evaluate
from fgnav.graph.problem import Problem
from fgnav.graph.streaming import (
    AidingBuffer,
    BlockKeys,
    BlockWindow,
    CausalKeyframes,
    ImuBuffer,
    bias_node,
    concat_epochs,
    select_epochs,
)
from fgnav.io.dataset import read_dataset
from fgnav.io.stream_outputs import MemorySink
from fgnav.online import OnlineNavigator, replay, run_method
from fgnav.options import RunOptions
from fgnav.pipeline import run
from fgnav.solution import NAV_COLUMNS

DEMO = Path(__file__).resolve().parents[1] / "data" / "car-s1-demo"


@pytest.fixture(scope="module")
def demo():
    return read_dataset(DEMO)


def cut(rec, t1, t0=None):
    """The recording up to ``t1`` (and from ``t0``)."""
    t0 = rec.t_start_s if t0 is None else t0
    return replace(rec, imu=rec.imu.slice_time(t0, t1), gnss=rec.gnss.select((rec.gnss.t_s >= t0) & (rec.gnss.t_s <= t1)))


def online_options(**kw):
    o = RunOptions(mode="online", progress=False)
    for k, v in kw.items():
        setattr(o.online, k, v)
    return o


def errors(sol, truth):
    m, e = evaluate(sol.navigation_table(), truth)
    return m, e


@pytest.fixture(scope="module")
def short(demo):
    """Demo cut to 200 s, replayed with a 10 s lag (1 s keyframes)."""
    rec = cut(demo, 200.0)
    sink = MemorySink(rec.frame)
    nav = replay(rec, online_options(lag_s=10.0), sink)
    return rec, nav, sink


# ------------------------------------------------------------------ building blocks

def test_causal_keyframes_keep_every_required_epoch_and_bound_the_intervals():
    pol = CausalKeyframes(max_interval_s=0.1, min_interval_s=0.05)
    rng = np.random.default_rng(3)
    req = np.sort(rng.uniform(0, 20, 40))  # irregular aiding epochs
    t, T = [0.0], 0.0
    placed = []
    while T < 20.0:  # the stream is released in small steps
        T += 0.013
        while True:
            nxt = pol.next(t[-1], req[(req > t[-1]) & (req <= T)], T)
            if nxt is None:
                break
            t.append(nxt)
            placed.append((nxt, T))
    t = np.array(t)
    assert np.all(np.diff(t) > 0)
    assert np.isin(req[req <= t[-1]], t).all()  # every required epoch is a keyframe, exactly
    assert np.diff(t).max() <= 0.1 + 0.05 + 1e-12  # max_interval + min_interval (the causal bound)
    assert all(tk <= T for tk, T in placed)  # never ahead of the released stream
    fill = ~np.isin(t, req)
    fill[0] = False  # the first keyframe is where the stream started, not a fill
    gaps_after_fill = np.array([req[req > x].min() - x if (req > x).any() else np.inf for x in t[fill]])
    assert (gaps_after_fill > 0.05 - 1e-12).all()  # no fill keyframe just before a required epoch


def test_imu_buffer_slices_and_stays_bounded():
    buf = ImuBuffer(capacity=64)
    dt = 0.01
    w = np.zeros((10, 3))
    caps = []
    for k in range(2000):
        t = (np.arange(10) + 10 * k + 1) * dt
        buf.append(t, np.full(10, dt), w + k, w)
        buf.trim_before(t[-1] - 1.0)
        caps.append(buf.capacity)
    assert len(buf) <= 102 and max(caps) <= 256  # 1 s of 100 Hz data, never more memory than that needs
    s = buf.samples_between(199.505, 199.705)
    assert s.t_s[0] == pytest.approx(199.51) and s.t_s[-1] == pytest.approx(199.71)  # covers (t0, t1]
    c = buf.covering(199.5, 199.6, grid=100)
    assert c.t_s[0] <= 199.5 and c.t_s[-1] >= 199.6
    assert (buf.first_index_ending_after(c.t_s[0] - 1e-9)) % 100 == 0  # window starts on the sample grid


def test_epochs_are_selected_and_joined_field_by_field_and_a_lever_arm_stays_whole(demo):
    """A 3-epoch depth chunk has as many epochs as its lever arm has rows: the lever arm is not one row
    per epoch (NOT_PER_EPOCH) and stays whole; a GNSS stream is selected as its own ``select`` does."""
    from fgnav.io.depth import DepthStream

    lever = np.array([0.1, 0.2, 0.3])
    d = DepthStream(np.array([0.0, 1.0, 2.0]), np.array([5.0, 6.0, 7.0]), np.full(3, 0.1), lever, 0.0)
    s = select_epochs(d, np.array([True, False, True]))
    np.testing.assert_array_equal(s.t_s, [0.0, 2.0])
    np.testing.assert_array_equal(s.depth_m, [5.0, 7.0])
    np.testing.assert_array_equal(s.lever_b, lever)
    j = concat_epochs([d, replace(d, t_s=d.t_s + 3.0)])
    np.testing.assert_array_equal(j.t_s, [0, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(j.lever_b, lever)
    g = demo.gnss
    m = np.arange(len(g.t_s)) % 3 == 0
    a, b = select_epochs(g, m), g.select(m)
    for f in ("t_s", "lat_deg", "lon_deg", "h_m", "sigma_enu_m", "vel_enu_mps", "sigma_vel_enu_mps"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_aiding_buffer_windows_drop_and_trim(demo):
    g = demo.gnss
    buf = AidingBuffer("gnss")
    for m in range(50):
        buf.append(g.select(np.array([m])))
    w = buf.window(10.0, 19.5)
    assert np.array_equal(w.t_s, g.t_s[(g.t_s >= 10.0) & (g.t_s <= 19.5)])
    assert np.allclose(w.sigma_enu_m, g.sigma_enu_m[(g.t_s >= 10.0) & (g.t_s <= 19.5)])
    buf.drop(float(g.t_s[12]))
    assert float(g.t_s[12]) not in buf.times()
    buf.trim_before(30.0)
    assert buf.times().min() >= 30.0 and buf.last_before(35.0) == pytest.approx(34.0)


def test_block_window_translates_keys_and_its_linear_factors_match_numerical_derivatives(demo):
    """A GNSS factor built in a window and rekeyed to the smoother's keys is the same function of the
    state: its Jacobian equals the numerical derivative of the GNSS residual at the global keys."""
    rec = cut(demo, 80.0, 40.0)
    t_kf = np.unique(np.concatenate([rec.gnss.t_s[(rec.gnss.t_s >= 50) & (rec.gnss.t_s <= 60)], [50.5, 55.5]]))
    opt = RunOptions()
    node_of = np.array([bias_node(t, 40.0, opt.keyframes.bias_interval_s) for t in t_kf[:-1]])
    win_rec = replace(rec, gnss=rec.gnss.select((rec.gnss.t_s >= t_kf[0]) & (rec.gnss.t_s <= t_kf[-1])))
    prob = Problem.window(win_rec, opt, t_kf, node_of)
    keys = BlockKeys()
    win = BlockWindow(prob, 1000 + np.arange(len(t_kf)), keys)
    rng = np.random.default_rng(1)
    est = gtsam.Values()
    for i, _t in enumerate(t_kf):
        est.insert(X(1000 + i), gtsam.Pose3(gtsam.Rot3.Ypr(*rng.uniform(-1, 1, 3)), rng.normal(0, 100, 3)))
        est.insert(V(1000 + i), rng.normal(0, 10, 3))
    for j in np.unique(node_of):
        est.insert(gtsam.symbol("b", int(j)), gtsam.imuBias.ConstantBias(rng.normal(0, 0.01, 3), rng.normal(0, 1e-3, 3)))
    win.prepare(est, gtsam.Values(), rec.gnss.t_s)
    gnss = prob.gnss
    for lk in win.block_init.keys():  # give the receiver biases non-zero values
        win.local.update(lk, rng.normal(0, 1, 3))
    m = 3
    i = int(gnss.gd.kf[m])
    f_local = next(f for f in gnss.linearized_factors(win.local, i, i)
                   if len(f.keys()) == 2 and gtsam.Symbol(f.keys()[1]).chr() == ord("g"))
    f_glob = win.to_global(f_local, win.local)
    kx, kg = X(1000 + i), G(keys.index("g", float(gnss.gd.t_s[m])))
    assert list(f_glob.keys()) == [kx, kg]
    glob = gtsam.Values()
    glob.insert(kx, win.local.atPose3(X(i)))
    glob.insert(kg, win.local.atVector(G(m)))
    A, b = gtsam.JacobianFactor(f_glob.linearize(glob)).jacobian()

    def resid(d):
        vv = gtsam.Values(win.local)
        vv.update(X(i), win.local.atPose3(X(i)).retract(d[:6]))
        vv.update(G(m), win.local.atVector(G(m)) + d[6:])
        return gnss.residuals(vv, np.array([m])).pos_sigma[0]

    eps = 1e-6
    J = np.column_stack([(resid(e) - resid(-e)) / (2 * eps) for e in np.eye(9) * eps])
    assert np.allclose(A, J, atol=1e-6)
    assert np.allclose(-b, resid(np.zeros(9)), atol=1e-9)
    # the same variable gets the same global key in another window (matched by time)
    assert keys.index("g", float(gnss.gd.t_s[m])) == kg - G(0)


# ------------------------------------------------------------------ the online run

@pytest.mark.slow
def test_online_run_is_causal_complete_and_consistent(short, demo):
    rec, nav, sink = short
    sol = sink.solution("lag")
    s = nav.summary()
    assert s["updates"] > 100 and not s["recoveries"]
    assert np.all(np.diff(sol.t_s) > 0)
    avail = sol.stats["available_s"]
    t_end = rec.t_end_s
    # written lag_s after the keyframe, or at the start-up (all of its keyframes), or at the end
    start = s["startup"]["startups"][0]["t_s"]
    ok = (avail - sol.t_s >= 10.0 - 1e-9) | (avail == start) | (avail >= sol.t_s[-1])
    assert ok.all()
    assert (avail[(sol.t_s > start) & (sol.t_s < t_end - 12)] - sol.t_s[(sol.t_s > start) & (sol.t_s < t_end - 12)]
            <= 10.0 + 2 * nav.oo.output_batch_s + 1.01).all()  # lag L up to L + two output batches + a keyframe
    m, _ = errors(sol, demo.truth)
    # consistency of one run: errors within their own 3 sigma nearly always (99.7 % per Gaussian component;
    # one run's errors are correlated in time, so a few percent below that is still consistent)
    assert min(m["within_3sigma"][k] for k in ("e", "n", "u", "ve", "vn", "vu", "roll", "pitch")) >= 0.97
    # accuracy of the order of the GNSS noise and its slow bias (0.5 m white, 1 m Gauss-Markov)
    assert m["horiz_rms_m"] < 2.0 and m["vel_rms_mps"] < 0.1


@pytest.mark.slow
def test_long_lag_approaches_the_batch_smoother(demo):
    """With a lag longer than the recording, the online estimate written at the end uses all the data:
    it must agree with the batch smoother to a fraction of its own sigma (the two differ only in
    keyframe placement, iSAM2's single Gauss-Newton steps and the start-up window)."""
    rec = cut(demo, 150.0)
    o = online_options(lag_s=1000.0, hold_s=1000.0)
    sink = MemorySink(rec.frame)
    replay(rec, o, sink)
    on = sink.solution("lag").navigation_table()
    bo = RunOptions(progress=False)
    batch, _ = run(rec, None, bo)
    bt = batch.navigation_table()
    common = np.intersect1d(on.t_s, bt.t_s)
    a = on.set_index("t_s").loc[common]
    b = bt.set_index("t_s").loc[common]
    d = np.hypot(a.e_m - b.e_m, a.n_m - b.n_m) / np.hypot(b.sigma_e_m, b.sigma_n_m)
    # 0.3 sigma: a difference that would change a consistent estimator's NEES by under 10 %
    assert np.sqrt(np.mean(d**2)) < 0.3
    dv = np.abs(a.ve_mps - b.ve_mps) / b.sigma_ve_mps
    assert np.sqrt(np.mean(dv**2)) < 0.3


def test_filtered_output_is_the_estimate_at_insertion(short):
    _, nav, sink = short
    filt = sink.solution("filtered")
    avail = np.array([r.available_s for r in sink.filtered])
    start = nav.summary()["startup"]["startups"][0]["t_s"]
    after = filt.t_s > start
    assert np.allclose(avail[after], filt.t_s[after])  # available when the keyframe itself was added
    assert np.isfinite(filt.P_pose[after]).all()


def test_propagated_state_follows_the_imu_and_its_covariance_grows(demo):
    rec = cut(demo, 120.0)
    nav = OnlineNavigator(rec.config, rec.frame, online_options(lag_s=5.0))
    imu, g = rec.imu, rec.gnss
    states = []
    for m in range(len(g.t_s)):
        k = imu.t_s <= g.t_s[m]
        sel = k & (imu.t_s > (nav.streams.imu.t_last if np.isfinite(nav.streams.imu.t_last) else -1))
        nav.push_imu(imu.t_s[sel], imu.gyro_radps[sel], imu.accel_mps2[sel], imu.dt_s[sel])
        nav.push_gnss(g.select(np.array([m])))
        # half a second more IMU beyond the fix: the propagated state runs ahead of the keyframe
        extra = (imu.t_s > g.t_s[m]) & (imu.t_s <= g.t_s[m] + 0.5)
        nav.push_imu(imu.t_s[extra], imu.gyro_radps[extra], imu.accel_mps2[extra], imu.dt_s[extra])
        p, kf = nav.propagated(), nav.keyframe_estimate()
        if p is not None and kf is not None:
            states.append((p, kf))
    assert len(states) > 50
    tr = rec.truth
    nees = []
    for p, kf in states:
        assert p.t_s == pytest.approx(nav.streams.imu.t_last if p is states[-1][0] else p.t_s)
        assert p.t_s >= kf.t_s
        if p.t_s > kf.t_s + 0.1:
            # propagating adds uncertainty: position variance only grows over the tail
            assert np.trace(p.P[3:6, 3:6]) >= np.trace(kf.P[3:6, 3:6]) - 1e-9
        lat, lon, h = (np.interp(p.t_s, tr.t_s, x) for x in (tr.lat_deg, tr.lon_deg, tr.h_m))
        p_true = rec.frame.geodetic_to_w(lat, lon, h)
        e_b = p.R_wb.T @ (p.p_w - p_true)  # position error in the Pose3 tangent (body axes)
        nees.append(e_b @ np.linalg.solve(p.P[3:6, 3:6], e_b))
    # chi-square(3) has mean 3: an average NEES/dof above 3 would mean covariances too small by 3x
    assert np.mean(nees) / 3.0 < 3.0


@pytest.mark.slow
def test_memory_does_not_grow_with_the_length_of_the_stream(demo):
    rec = cut(demo, 500.0)
    sizes = []

    class Probe(MemorySink):
        def update(self, row):
            super().update(row)
            if len(self.updates) % 50 == 0:
                n = nav_holder[0].s
                imu = nav_holder[0].streams.imu
                sizes.append((row["t_s"], len(n.key_time), len(imu), imu.capacity, n.smoother.size()["factor_slots"],
                              len(n.smoother.times), n.block_keys.size(), len(n.lin_records), len(n.node_t),
                              len(n.last_use)))

    nav_holder = []
    sink = Probe(rec.frame)
    orig = OnlineNavigator.__init__

    def init(self, *a, **k):
        orig(self, *a, **k)
        nav_holder.append(self)

    OnlineNavigator.__init__ = init
    try:
        replay(rec, online_options(lag_s=10.0), sink)
    finally:
        OnlineNavigator.__init__ = orig
    s = np.array(sizes[2:], float)
    early, late = s[: len(s) // 3], s[-len(s) // 3:]
    # variables, buffered IMU samples, buffer capacity, factor slots and the bookkeeping of variables
    # (elimination times, block keys, linearised factors, bias nodes, uses) are bounded by the window
    # (lag + hold + batches), not by the time since the start
    for c in range(1, s.shape[1]):
        assert late[:, c].max() <= 1.5 * early[:, c].max() + 10, c


def test_odometer_calibration_nodes_are_the_same_in_every_window(demo):
    """The odometer's calibration nodes of a window that begins inside a node are those of the whole
    stream: same key time, same process spacing, and the node boundary where the whole problem has it."""
    from gtsam.symbol_shorthand import O

    from fgnav.graph.vehicle import CalibrationNodes

    t_kf = np.arange(0.0, 200.0, 0.5) + 3.0
    whole = CalibrationNodes(t_kf, 60.0, O)
    for a in (10, 130, 250):  # windows starting 2, 62 and 122 s into the stream (inside nodes)
        win_t = t_kf[a:a + 40]
        win = CalibrationNodes(win_t, 60.0, O, t_origin=t_kf[0])
        assert np.array_equal(whole.t_grid[whole.node_of_kf[a:a + 40]], win.t_grid[win.node_of_kf])
        # the grid times are those of the stream, whatever the window's first keyframe
        assert np.allclose(win.t_grid, t_kf[0] + 60.0 * np.floor((win.t_grid - t_kf[0]) / 60.0 + 1e-9))
    rec = cut(demo, 200.0, 0.0)
    veh = Problem(rec, RunOptions()).block("vehicle")
    # a node's time is its start on the grid of the whole problem (the same in every window)
    assert np.allclose([veh.key_time("o", j) for j in range(veh.nodes.J)],
                       veh.ctx.t_kf[0] + 60.0 * np.arange(veh.nodes.J))


@pytest.mark.slow
def test_car_with_odometer_runs_online_without_recoveries(tmp_path):
    """car-s1 with its odometer and non-holonomic constraint (the default preset) online, with 1 s
    keyframes (so that every keyframe has an odometer speed; 10 Hz keyframes leave a 10 Hz odometer too
    few samples per keyframe and only the constraint): the calibration node stays one variable across windows and marginalisations, the run
    needs no recovery, and the causal estimate is consistent with its own covariance and close to the
    batch smoother's accuracy."""
    from fgnav.sim import simulate

    ds = tmp_path / "car"
    simulate("car-s1", ds, duration_s=150.0)
    rec = read_dataset(ds)
    o = online_options(lag_s=10.0)
    o.keyframes.max_interval_s = 1.0
    sink = MemorySink(rec.frame)
    nav = replay(rec, o, sink)
    s = nav.summary()
    assert s["updates"] > 40
    assert not s["recoveries"] and not s["restarts"]
    start = s["startup"]["startups"][0]["t_s"]
    assert start < rec.t_end_s - 40.0  # the online part spans a calibration node boundary or nearly
    # one calibration variable per node of the stream (before the fix: a new one every window)
    n_nodes = int(np.floor((rec.t_end_s - nav.s.t_origin) / o.aiding.odometer.calibration_interval_s)) + 1
    assert 1 <= nav.s.block_keys.created("o") <= n_nodes
    assert any(chr(gtsam.Symbol(k).chr()) == "o" for k in nav.s.key_time)
    sol = sink.solution("lag")
    m, _ = errors(sol, rec.truth)
    # positions within their own 3 sigma (velocity and attitude are not checked: on this short drive
    # the batch smoother with the odometer is itself overconfident in pitch and velocity)
    assert min(m["within_3sigma"][k] for k in ("e", "n", "u")) >= 0.97
    bo = RunOptions(progress=False)
    bo.integrity.noise_calibration = False  # the online mode solves with the stated noise: like with like
    batch, _ = run(rec, None, bo)
    mb, _ = errors(batch, rec.truth)
    # causal (10 s lag) within a factor of two of the smoother that sees everything, on the same data
    assert m["horiz_rms_m"] < 2.0 * mb["horiz_rms_m"] + 0.1
    assert m["vel_rms_mps"] < 2.0 * mb["vel_rms_mps"] + 0.01


# ------------------------------------------------------------------ arrival order and delays

@pytest.mark.slow
def test_late_fix_within_max_delay_is_used_and_changes_nothing(demo):
    rec = cut(demo, 120.0)
    a, b = MemorySink(rec.frame), MemorySink(rec.frame)
    replay(rec, online_options(lag_s=5.0, replay_latency_s=0.0), a)
    nav = replay(rec, online_options(lag_s=5.0, replay_latency_s=0.3, max_delay_s=0.5), b)
    assert not nav.stats.late_dropped
    sa, sb = a.solution("lag"), b.solution("lag")
    assert np.array_equal(sa.t_s, sb.t_s)
    assert np.allclose(sa.p_w, sb.p_w, atol=1e-9) and np.allclose(sa.v_w, sb.v_w, atol=1e-9)


def test_fix_later_than_max_delay_is_reported_not_used(demo, caplog):
    rec = cut(demo, 120.0)
    sink = MemorySink(rec.frame)
    with caplog.at_level("WARNING", logger="fgnav"):
        nav = replay(rec, online_options(lag_s=5.0, replay_latency_s=0.8, max_delay_s=0.5), sink)
    n_after_start = int((rec.gnss.t_s > nav.summary()["startup"]["startups"][0]["t_s"]).sum())
    assert 0.5 * n_after_start <= nav.stats.late_dropped["gnss"] <= n_after_start
    assert "more than online.max_delay_s = 0.5 s late" in caplog.text
    assert len(sink.lag) > 50


# ------------------------------------------------------------------ bad stretches

@pytest.mark.slow
def test_minutes_without_aiding_then_recovery(demo):
    """Every aiding sensor lost for 3 minutes (longer than the 120 s hold: the receiver-bias chain
    restarts): dead reckoning on, no failure, and the errors stay within their own sigmas."""
    rec = cut(demo, 420.0)
    keep = (rec.gnss.t_s < 100.0) | (rec.gnss.t_s > 280.0)
    rec = replace(rec, gnss=rec.gnss.select(keep))
    sink = MemorySink(rec.frame)
    nav = replay(rec, online_options(lag_s=5.0), sink)
    s = nav.summary()
    assert not s["recoveries"] and s["restarts"] == 0
    sol = sink.solution("filtered")
    _, e = errors(sol, demo.truth)
    t = e.t_s.to_numpy()
    tab = sol.navigation_table().set_index("t_s").loc[t]
    h_sig = np.hypot(tab.sigma_e_m, tab.sigma_n_m).to_numpy()
    herr = np.hypot(e.err_e_m, e.err_n_m).to_numpy()
    gap = (t > 100) & (t < 280)
    assert h_sig[gap].max() > 3 * np.median(h_sig[~gap])  # the uncertainty grows in the outage
    assert (herr[gap] <= 3.5 * h_sig[gap]).mean() > 0.97  # and covers the drift (3.5 sigma of a 2-D error: 99.8 %)
    after = t > 300
    assert np.median(herr[after]) < 2.0  # back to GNSS accuracy after it returns


def _with_imu_gap(rec, t_gap, dur):
    imu = rec.imu
    keep = (imu.t_s <= t_gap) | (imu.t_s > t_gap + dur)
    t = imu.t_s[keep]
    dt = np.diff(np.concatenate([[t[0] - imu.dt_s[0]], t]))
    return replace(rec, imu=type(imu)(t, dt, imu.gyro_radps[keep], imu.accel_mps2[keep]))


@pytest.mark.slow
def test_short_imu_gap_is_bridged_and_long_one_restarts(demo, caplog):
    rec = _with_imu_gap(cut(demo, 240.0), 120.0, 2.0)
    sink = MemorySink(rec.frame)
    with caplog.at_level("WARNING", logger="fgnav"):
        nav = replay(rec, online_options(lag_s=5.0), sink)
    rs = nav.summary()["recoveries"]
    # the interval between the samples either side of the gap: the 2 s removed plus one sample period
    assert len(rs) == 1 and rs[0]["action"].startswith("bridged") and "IMU data missing for 2.020 s" in rs[0]["message"]
    assert "after t = 120.000 s" in caplog.text
    sol = sink.solution("lag")
    assert sol.t_s.max() > 230  # the run went on
    m, _ = errors(sol, demo.truth)
    assert m["horiz_rms_m"] < 3.0
    # a gap longer than online.max_bridge_s: a new start-up after it
    rec2 = _with_imu_gap(cut(demo, 300.0), 120.0, 30.0)
    sink2 = MemorySink(rec2.frame)
    nav2 = replay(rec2, online_options(lag_s=5.0), sink2)
    s2 = nav2.summary()
    assert s2["restarts"] == 1 and len(s2["startup"]["startups"]) == 2
    assert s2["startup"]["startups"][1]["t_s"] > 150.0
    t = sink2.solution("lag").t_s
    assert t.max() > 290 and not ((t > 120.5) & (t < 150.0)).any()


@pytest.mark.slow
def test_sensor_that_stops_and_restarts_keeps_its_chain_and_clock_reset_restarts(demo):
    rec = cut(demo, 240.0)
    keep = (rec.gnss.t_s < 100.0) | (rec.gnss.t_s > 140.0)  # 40 s silence: within the hold
    sink = MemorySink(rec.frame)
    nav = replay(replace(rec, gnss=rec.gnss.select(keep)), online_options(lag_s=5.0), sink)
    assert not nav.summary()["recoveries"] and nav.stats.dropped_factors == 0  # the bias chain links across
    m, _ = errors(sink.solution("lag"), demo.truth)
    assert m["horiz_rms_m"] < 3.0
    # the IMU clock jumps back (a reset): everything since is another time base
    nav = OnlineNavigator(rec.config, rec.frame, online_options(lag_s=5.0))
    imu = rec.imu
    k = imu.t_s <= 120.0
    nav.push_imu(imu.t_s[k], imu.gyro_radps[k], imu.accel_mps2[k], imu.dt_s[k])
    nav.push_imu(imu.t_s[~k][:10] - 100.0, imu.gyro_radps[~k][:10], imu.accel_mps2[~k][:10], imu.dt_s[~k][:10])
    s = nav.summary()
    assert s["restarts"] == 1 and "jumped back" in s["recoveries"][0]["message"] and nav.phase == "init"


@pytest.mark.slow
def test_indeterminate_system_is_diagnosed_and_recovered(demo, monkeypatch, caplog):
    """A block that brings a variable nothing determines: the update fails (QR raises
    IndeterminantLinearSystem), the message names the variable and its time, the smoother is
    re-anchored on the last good marginals and the run goes on."""
    from fgnav import registry
    from fgnav.graph.blocks import SensorBlock

    class Floating(SensorBlock):
        name = "floating"

        def __init__(self, rec, options):
            self.rec = rec

        def attach(self, problem):
            super().attach(problem)
            self.idx = np.flatnonzero((problem.t_kf >= 100.0) & (problem.t_kf <= 100.0))  # problem: the BlockContext

        def key_kinds(self):
            return {"y": "unanchored test variable"}

        def key_getters(self):
            return {"y": "atVector"}

        def key_time(self, char, index):
            return float(self.ctx.t_kf[self.idx[0]]) + index * 1e-3

        def insert_initial(self, values, i0, i1):
            if len(self.idx) and i0 <= self.idx[0] <= i1:
                for n in range(2):
                    if not values.exists(gtsam.symbol("y", n)):
                        values.insert(gtsam.symbol("y", n), np.zeros(3))

        def static_factors(self, i0, i1, first_window):
            if not len(self.idx) or not (i0 <= self.idx[0] <= i1):
                return []
            return [gtsam.BetweenFactorVector(gtsam.symbol("y", 0), gtsam.symbol("y", 1), np.zeros(3),
                                              gtsam.noiseModel.Isotropic.Sigma(3, 1.0))]

    monkeypatch.setattr(registry, "SENSORS", registry.SENSORS + (registry.Sensor("floating", lambda rec: True, Floating),))
    rec = cut(demo, 160.0)
    sink = MemorySink(rec.frame)
    with caplog.at_level("WARNING", logger="fgnav"):
        nav = replay(rec, online_options(lag_s=5.0), sink)
    rs = nav.summary()["recoveries"]
    assert 1 <= len(rs) <= 2 and "indeterminate" in rs[0]["message"] and "y0" in rs[0]["message"]
    assert "t = 100.000 s" in rs[0]["message"] and "re-anchored" in rs[0]["action"]
    sol = sink.solution("lag")
    assert sol.t_s.max() > 150  # the run went on
    m, _ = errors(sol, demo.truth)
    assert m["horiz_rms_m"] < 3.0


# ------------------------------------------------------------------ command line and harness

@pytest.mark.slow
def test_cli_online_writes_the_offline_outputs_plus_latency(tmp_path, demo):
    ds = tmp_path / "ds"
    from fgnav.io.dataset import imu_frame, write_dataset
    rec = cut(demo, 90.0)
    # every file dataset.yaml names (the demo has an odometer), cut to the same 90 s
    odo = pd.read_csv(DEMO / demo.config.odometer.file)
    write_dataset(ds, rec.config, imu_frame(rec.imu.t_s, rec.imu.gyro_radps, rec.imu.accel_mps2), gnss=rec.gnss,
                  truth=demo.truth, extra_tables={demo.config.odometer.file: odo[odo.t_s <= rec.t_end_s]})
    out = tmp_path / "out"
    assert main(["run", str(ds), "--out", str(out), "--mode", "online", "--lag", "5", "-q"]) == 0
    for f in ("trajectory.csv", "trajectory_filtered.csv", "imu_bias.csv", "gnss_residuals.csv", "trajectory.tum",
              "summary.json", "latency.csv", "trajectory.png"):
        assert (out / f).is_file(), f
    assert not list(out.glob(".*.tmp"))
    tab = pd.read_csv(out / "trajectory.csv")
    assert list(tab.columns) == list(NAV_COLUMNS) + ["available_s"]
    assert np.isfinite(tab[list(NAV_COLUMNS)].to_numpy()).all()
    s = json.loads((out / "summary.json").read_text())
    assert s["mode"] == "online" and s["online"]["lag_s"] == 5.0 and s["online"]["latency_ms"]["p99"] > 0
    lat = pd.read_csv(out / "latency.csv")
    assert len(lat) == s["online"]["updates"] and (lat.compute_ms > 0).all()
    assert main(["evaluate", str(out), "--truth", str(ds / "truth.csv"), "--no-plots"]) == 0
    assert main(["run", str(ds), "--out", str(out), "--lag", "5", "-q"]) == 2  # --lag needs --mode online


def test_compare_harness_method(demo):
    sol = run_method(cut(demo, 80.0), RunOptions(), None)
    assert sol.method == "online" and len(sol) > 20 and sol.P_pose is not None


@pytest.mark.parametrize("engine", ["gtsam-ifls", "isam2"])
def test_marginalisation_is_exact_on_a_linear_chain(engine):
    """On a linear-Gaussian chain marginalisation is exact: after dropping the oldest states the
    remaining estimates and covariances equal those of the full batch solution (to round-off)."""
    from fgnav.solvers.fixed_lag import FixedLagSmoother

    rng = np.random.default_rng(5)
    n_prior = gtsam.noiseModel.Isotropic.Sigma(3, 10.0)
    n_step = gtsam.noiseModel.Isotropic.Sigma(3, 0.3)
    n_meas = gtsam.noiseModel.Isotropic.Sigma(3, 1.0)
    Y = lambda i: gtsam.symbol("y", i)  # noqa: E731
    full = gtsam.NonlinearFactorGraph()
    init = gtsam.Values()
    sm = FixedLagSmoother(engine)
    alive = []
    for i in range(120):
        fs = [gtsam.PriorFactorVector(Y(i), rng.normal(0, 1, 3) + i, n_meas)]
        fs.append(gtsam.PriorFactorVector(Y(0), np.zeros(3), n_prior) if i == 0 else
                  gtsam.BetweenFactorVector(Y(i - 1), Y(i), np.ones(3) + rng.normal(0, 0.3, 3), n_step))
        v = gtsam.Values()
        v.insert(Y(i), np.full(3, float(i)))
        for f in fs:
            full.add(f)
        init.insert(Y(i), np.full(3, float(i)))
        sm.set_time(Y(i), float(i))
        alive.append(i)
        drop = [Y(k) for k in alive[:-15]] if i % 10 == 9 else []  # keep the last 15, drop in batches
        sm.update(fs, v, marginalize=drop)
        alive = alive[-15:] if drop else alive
    batch = gtsam.GaussNewtonOptimizer(full, init).optimize()
    mg = gtsam.Marginals(full, batch)
    est = sm.estimate()
    assert est.size() == len(alive)
    for i in alive:
        assert np.allclose(est.atVector(Y(i)), batch.atVector(Y(i)), atol=1e-8)
        assert np.allclose(sm.covariance(Y(i)), mg.marginalCovariance(Y(i)), atol=1e-10)


# ------------------------------------------------------------------ re-weighting
def _nhc_like_rows(yaw, speed, sigma=0.1):
    """Lateral and vertical body velocity [sigma] of a vehicle moving east at ``speed`` with heading
    ``yaw``, and their Jacobian on a body-frame rotation (numerical): rows that scale with speed / sigma."""
    v_w = np.array([speed, 0.0, 0.0])

    def r(d):
        R = gtsam.Rot3.Yaw(yaw).compose(gtsam.Rot3.Expmap(d))
        return np.asarray(R.unrotate(v_w))[1:] / sigma

    h = 1e-7
    J = np.column_stack([(r(h * e) - r(-h * e)) / (2 * h) for e in np.eye(3)])
    return J, r(np.zeros(3))


def test_replacement_criterion_does_not_scale_with_the_jacobian():
    """A linearised factor is replaced when its rebuilt version differs from the one in the smoother at
    its own whitened scale: the same attitude change gives the same decision at 1 m/s and at 30 m/s
    (an absolute threshold on rows of speed / sigma per radian replaced every factor at speed), and a
    changed robust weight is a change."""
    from fgnav.online import linearization_moved

    tol = RunOptions().online.relinearize_tol_sigma
    yaw0 = 0.3
    for speed in (1.0, 30.0):
        A0, r0 = _nhc_like_rows(yaw0, speed)
        for dyaw, moved in ((0.1 * tol, False), (3.0 * tol, True)):
            A1, r1 = _nhc_like_rows(yaw0 + dyaw, speed)
            # the factor in the smoother carried to the new attitude: same Jacobian, residual moved along it
            # (b = -residual); rebuilt: the Jacobian and residual at the new attitude
            d = np.array([0.0, 0.0, dyaw])
            assert linearization_moved(A0, -(r0 + A0 @ d), A1, -r1, tol) is moved
        assert not linearization_moved(A0, -r0, A0.copy(), -r0.copy(), tol)  # rebuilt where it was
        w = (1.0 + 3.0 * tol) ** 2  # a robust weight that changed by this factor scales the rows by sqrt(w)
        assert linearization_moved(A0, -r0, np.sqrt(w) * A0, -np.sqrt(w) * r0, tol)
    # rows weaker than one sigma per unit step keep the absolute threshold
    A0 = np.full((1, 3), 1e-3)
    assert not linearization_moved(A0, np.zeros(1), 0.5 * A0, np.zeros(1), tol)
    assert linearization_moved(A0, np.zeros(1), A0, np.full(1, 2.0 * tol), tol)


def test_reweighting_at_a_converged_estimate_replaces_no_factor(demo):
    """Repeated at the estimate it leads to, with the weights it computed, a re-weighting pass replaces
    no factor (car with odometer and non-holonomic constraint, whose rows on the attitude scale with
    speed: before, any attitude change of 5e-5 rad at 20 m/s replaced all of them)."""
    rec = cut(demo, 100.0)
    nav = replay(rec, online_options(lag_s=10.0), MemorySink(rec.frame))
    assert not nav.summary()["recoveries"]
    win, t = nav.s.last_window, nav.s.kfs[-1].t
    assert any(b.name == "nhc" for b in win.blocks)
    for _ in range(5):  # converges: each pass replaces only what moved by more than the tolerance
        if nav.reweighter.now(nav.s, win, t) == 0:
            break
    else:
        raise AssertionError("re-weighting kept replacing factors at a fixed stream")
    n_before = nav.stats.irls_replacements
    assert nav.reweighter.now(nav.s, win, t) == 0
    assert nav.stats.irls_replacements == n_before


@pytest.mark.slow
def test_due_factors_over_the_blocks_due_ranges_are_those_of_the_whole_window(demo, monkeypatch):
    """At every keyframe each block is asked for its factors over its ``due_range`` only; they must
    be exactly those the whole window gives (same blocks, kinds, keys, new variables and uses), through
    a GNSS outage, odometer calibration nodes and 10 Hz keyframes (NHC at every keyframe)."""
    rec = cut(demo, 200.0)
    rec = replace(rec, gnss=rec.gnss.select((rec.gnss.t_s < 100.0) | (rec.gnss.t_s > 130.0)))
    original = BlockWindow.due
    seen = {"windows": 0, "factors": 0, "kinds": set()}

    def checked(self, t_due, alive, alive_chars, ranges=None):
        out = original(self, t_due, alive, alive_chars, ranges)
        if ranges is not None:
            whole = original(self, t_due, alive, alive_chars, None)

            def sig(d):
                return sorted((name, kind, tuple(f.keys())) for name, f, kind, _ in d.factors)

            assert sig(out) == sig(whole), f"window ending at {self.p.t_kf[-1]:.3f} s"
            assert set(out.values.keys()) == set(whole.values.keys()) and out.used == whole.used
            seen["windows"] += 1
            seen["factors"] += len(out.factors)
            seen["kinds"].update(name for name, _, _, _ in out.factors)
        return out

    monkeypatch.setattr(BlockWindow, "due", checked)
    o = online_options(lag_s=5.0)
    o.keyframes.max_interval_s = 0.1
    nav = replay(rec, o, MemorySink(rec.frame))
    assert not nav.summary()["recoveries"]
    assert seen["windows"] > 500 and seen["factors"] > seen["windows"]
    assert {"gnss", "odometer", "nhc"} <= seen["kinds"]


@pytest.mark.slow
def test_odometer_distance_windows_are_reported_as_not_used_online(demo, caplog):
    """Distance windows tie states a kilometre apart, further than the smoother keeps them: the online
    mode says so (log, summary notes) and uses the odometer's speed at keyframes instead of dropping
    the windows' factors silently."""
    rec = cut(demo, 150.0)
    o = online_options(lag_s=5.0)
    o.aiding.odometer.distance_window_m = 500.0
    with caplog.at_level("WARNING", logger="fgnav"):
        nav = replay(rec, o, MemorySink(rec.frame))
    s = nav.summary()
    assert any("distance_window_m = 500 m is not used online" in n for n in s["notes"])
    assert "distance_window_m = 500 m is not used online" in caplog.text
    assert not s["recoveries"] and nav.stats.dropped_factors == 0
    assert nav.windows.delay_of.get("odometer", 0.0) > 0  # the odometer block ran, with its speed factors


@pytest.mark.slow
def test_startup_that_cannot_be_loaded_is_retried(demo, monkeypatch):
    """The batch start-up solved but the fixed-lag smoother refused it (GTSAM raised): logged as a
    recovery, the start-up is tried again later, and the run goes on."""
    from fgnav.solvers import fixed_lag

    original = fixed_lag.FixedLagSmoother.load
    calls = []

    def load(self, *a, **k):
        calls.append(1)
        if len(calls) == 1:
            raise ValueError("Asking to remove variables from the variable index that are not unused")
        return original(self, *a, **k)

    monkeypatch.setattr(fixed_lag.FixedLagSmoother, "load", load)
    rec = cut(demo, 300.0)
    sink = MemorySink(rec.frame)
    nav = replay(rec, online_options(lag_s=5.0, init_retry_s=20.0), sink)
    s = nav.summary()
    first = s["recoveries"][0]
    assert "could not be loaded" in first["message"] and "tried again after 20 s" in first["action"]
    assert len(calls) == 2 and len(s["startup"]["startups"]) == 1
    assert s["startup"]["startups"][0]["t_s"] >= first["t_s"] + 20.0
    assert len(sink.lag) > 50
