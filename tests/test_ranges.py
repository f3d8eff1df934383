"""Range beacons (issue 8): models and their Jacobians, multi-key factors, robust kernels and GNC,
readers, snapshot estimators, the residuals table, DOP."""
from __future__ import annotations

import gtsam
import numpy as np
import pandas as pd
import pytest
import yaml

from fgnav.errors import ConfigError, DataError
from fgnav.graph.linear import jacobian_factor, robust_weight
from fgnav.graph.robust import RobustKernel
from fgnav.multilateration import bayes_fix, least_squares_fix, linear_fix, raim_fix, robust_fix
from fgnav.residuals import collect_residuals
from fgnav.sensors.ranges import RangeModel, TdoaModel
from fgnav.sensors.wheels import increment_pose_covariance, integrate

RNG = np.random.default_rng(7)


def _poses(n):
    out = []
    for _ in range(n):
        R = gtsam.Rot3.Expmap(RNG.normal(0, 0.7, 3))
        out.append(gtsam.Pose3(R, RNG.normal(0, 20, 3)))
    return out


def _num_jac(f, x0_pose, eps=1e-6):
    """Numerical Jacobian of scalar f(pose) w.r.t. the Pose3 tangent (GTSAM's retract)."""
    J = np.zeros(6)
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps
        J[k] = (f(x0_pose.retract(d)) - f(x0_pose.retract(-d))) / (2 * eps)
    return J


@pytest.mark.parametrize("dims", [2, 3])
def test_range_jacobians_match_numerical(dims):
    lever = np.array([0.4, -0.2, 0.7])
    m = RangeModel(lever, dims)
    for P in _poses(5):
        b = RNG.normal(0, 30, 3)
        s = 1e-3 * RNG.standard_normal()
        R, p = P.rotation().matrix()[None], P.translation()[None]
        J = m.jacobians(R, p, b[None], s)

        def f(q, b=b, s=s):
            return m.residual(q.rotation().matrix()[None], q.translation()[None], b[None], 0.0, 0.1, s, 2.0)[0]

        Jx = _num_jac(f, P)
        assert np.allclose(np.hstack([J["rot"][0], J["pos"][0]]), Jx, atol=1e-6)
        for k in range(3):  # beacon
            d = np.zeros(3)
            d[k] = 1e-6
            num = (m.residual(R, p, (b + d)[None], 0, 0.1, s)[0] - m.residual(R, p, (b - d)[None], 0, 0.1, s)[0]) / 2e-6
            assert np.isclose(J["beacon"][0, k], num, atol=1e-6)
        ds = 1e-7  # scale factor
        num = (m.residual(R, p, b[None], 0, 0.1, s + ds)[0] - m.residual(R, p, b[None], 0, 0.1, s - ds)[0]) / (2 * ds)
        assert np.isclose(J["scale"][0], num, rtol=1e-6)


def test_tdoa_jacobians_match_numerical():
    m = TdoaModel(RangeModel(np.array([0.1, 0.3, -0.5]), 3))
    for P in _poses(4):
        b1, b2 = RNG.normal(0, 40, 3), RNG.normal(0, 40, 3)
        R, p = P.rotation().matrix()[None], P.translation()[None]
        J = m.jacobians(R, p, b1[None], b2[None], 2e-4)
        Jx = _num_jac(lambda q, b1=b1, b2=b2: m.residual(q.rotation().matrix()[None], q.translation()[None], b1[None], b2[None], 0.0,
                                           0.2, 0.1, 2e-4)[0], P)
        assert np.allclose(np.hstack([J["rot"][0], J["pos"][0]]), Jx, atol=1e-6)
        d = np.array([1e-6, 0, 0])
        num = (m.residual(R, p, b1[None], (b2 + d)[None], 0, 0, 0, 2e-4)[0]
               - m.residual(R, p, b1[None], (b2 - d)[None], 0, 0, 0, 2e-4)[0]) / 2e-6
        assert np.isclose(J["beacon2"][0, 0], num, atol=1e-6)


def test_linearised_range_factor_matches_range_model():
    """The factor the block builds has the model's whitened residual and Jacobian (LinearContainerFactor)."""
    from gtsam.symbol_shorthand import X

    from fgnav.graph.linear import linear_container

    m = RangeModel(np.array([0.2, 0.0, 0.5]), 3)
    P = _poses(1)[0]
    b = np.array([10.0, -5.0, 3.0])
    R, p = P.rotation().matrix()[None], P.translation()[None]
    z, sigma = 12.0, 0.3
    r = m.residual(R, p, b[None], z)[0] / sigma
    J = m.jacobians(R, p, b[None])
    A = np.hstack([J["rot"], J["pos"]]) / sigma
    v = gtsam.Values()
    v.insert(X(0), P)
    f = linear_container([X(0)], [A], np.array([r]), v)
    assert np.isclose(f.error(v), 0.5 * r * r)
    d = np.array([1e-4, -2e-4, 1e-4, 1e-3, 2e-3, -1e-3])
    v2 = gtsam.Values()
    v2.insert(X(0), P.retract(d))
    exact = m.residual(P.retract(d).rotation().matrix()[None], P.retract(d).translation()[None], b[None], z)[0] / sigma
    # first order: the container's prediction differs from the exact residual by O(|d|^2)
    assert abs(np.sqrt(2 * f.error(v2)) - abs(exact)) < 1e-4


@pytest.mark.parametrize("nkeys", [4, 5, 6])
def test_jacobian_factor_with_many_keys_is_the_sum(nkeys):
    keys = [gtsam.symbol("x", i) for i in range(nkeys)]
    dims = [6, 3, 6, 3, 2, 1][:nkeys]
    A = [RNG.normal(size=(2, d)) for d in dims]
    b = RNG.normal(size=2)
    f = jacobian_factor(keys, A, b)
    vv = gtsam.VectorValues()
    xs = [RNG.normal(size=d) for d in dims]
    for k, x in zip(keys, xs, strict=False):
        vv.insert(k, x)
    assert np.isclose(f.error(vv), 0.5 * np.sum((sum(a @ x for a, x in zip(A, xs, strict=False)) - b) ** 2), rtol=1e-10)
    assert sorted(f.keys()) == sorted(keys)


def test_robust_kernels():
    d = np.linspace(0, 20, 401)
    for kind in ("huber", "cauchy", "tukey", "gm"):
        w = robust_weight(d, kind, 3.0)
        assert w[0] == pytest.approx(1.0)
        assert np.all(np.diff(w) <= 1e-15), kind  # weights never grow with the residual
        assert np.all((w >= 0) & (w <= 1))
    assert np.all(robust_weight(d[d >= 3.0], "tukey", 3.0) == 0.0)
    with pytest.raises(ValueError, match="unknown robust kernel"):
        robust_weight(d, "bogus", 1.0)


def test_gnc_anneals_to_the_final_kernel():
    k = RobustKernel("gm", 3.0, gnc=True)
    d = np.array([0.5, 1.0, 40.0])
    first = k.weights(d)
    assert first[-1] > 0.4  # mu0 = 2 d_max^2 / k^2: the largest residual still counts at the start
    steps = 1
    while k.annealing:
        w = k.weights(d)
        steps += 1
        assert steps <= k.max_steps() + 1
    assert k.current_threshold == pytest.approx(3.0)
    assert np.allclose(w, robust_weight(d, "gm", 3.0))
    with pytest.raises(ConfigError, match="redescending"):
        RobustKernel("huber", 3.0, gnc=True)


def test_linear_fix_exact_and_degenerate():
    B = np.array([[0, 0, 10.0], [100, 0, 30], [0, 100, 0], [100, 100, 60], [50, -40, 5]])
    x = np.array([30.0, 60.0, 400.0])
    z = np.linalg.norm(B - x, axis=1) + 123.0
    f = linear_fix(B, z, 1.0, 3, clock=True)
    assert f.ok and np.allclose(f.x, x, atol=1e-6) and np.isclose(f.clock_m, 123.0, atol=1e-6)
    g = least_squares_fix(B[:, :2], np.hypot(*(B[:, :2] - x[:2]).T), 1.0, 2)
    assert g.ok and np.allclose(g.x, x[:2], atol=1e-6)
    line = np.column_stack([np.linspace(0, 50, 6), np.zeros(6)])  # collinear: mirror ambiguity
    h = linear_fix(line, np.hypot(*(line - [20.0, 30.0]).T), 1.0, 2)
    assert not h.ok and "collinear" in h.reason


def test_raim_and_bayes_find_the_outlier():
    B = np.array([[3500.0, 600], [1400, 3900], [-2100, 2100], [-3700, -660], [-1500, -4200], [2000, -2400]])
    x = np.array([300.0, -200.0])
    rng = np.random.default_rng(3)
    z = np.hypot(*(B - x).T) + 1000.0 + rng.normal(0, 30, 6)
    z[2] += 300.0
    ls = least_squares_fix(B, z, 30.0, 2, clock=True)
    raim = raim_fix(B, z, 30.0, 2, clock=True)
    bay = bayes_fix(B, z, 30.0, 2, clock=True, exactly_one=True)
    rob = robust_fix(B, z, 30.0, 2, clock=True, kernel="gm", threshold=3.0)
    assert not raim.used[2] and raim.used.sum() == 5
    assert bay.extra["outlier_probability"][2] > 0.9
    assert rob.weights[2] < 0.1
    for f in (raim, bay, rob):
        # without the outlier the error is a few sigmas of a 5-range TOA fix (HDOP ~1, sigma 30 m)
        assert np.hypot(*(f.x - x)) < 120.0 < np.hypot(*(ls.x - x)) + 120.0
        assert np.hypot(*(f.x - x)) < np.hypot(*(ls.x - x))


def test_wheel_integration_exact_and_covariance():
    t = np.arange(1, 11) * 0.1
    dt = np.full(10, 0.1)
    b = 0.5
    vl, vr = np.full(10, 0.9), np.full(10, 1.1)  # v = 1 m/s, omega = 0.4 rad/s: an arc
    inc = integrate(t, dt, vl, vr, np.full(10, 0.01), np.full(10, 0.01), b, 0.0, 1.0)
    R = 1.0 / 0.4
    assert inc.psi_rad == pytest.approx(0.4)
    # midpoint rule on an arc: chord error O(v d^3 omega^2) per step
    assert np.allclose(inc.xy_m, [R * np.sin(0.4), R * (1 - np.cos(0.4))], atol=1e-4)
    # covariance against finite differences of the integration w.r.t. each wheel speed sample
    J = np.zeros((3, 20))
    for k in range(20):
        d = np.zeros(20)
        d[k] = 1e-6
        a = integrate(t, dt, vl + d[:10], vr + d[10:], np.ones(10), np.ones(10), b, 0.0, 1.0)
        c = integrate(t, dt, vl - d[:10], vr - d[10:], np.ones(10), np.ones(10), b, 0.0, 1.0)
        J[:, k] = (np.r_[a.xy_m, a.psi_rad] - np.r_[c.xy_m, c.psi_rad]) / 2e-6
    P = J @ np.eye(20) * 1e-4 @ J.T
    assert np.allclose(inc.P, P, rtol=2e-2, atol=1e-10)
    C = increment_pose_covariance(inc, 0.01, 0.02, 0.03)
    assert np.allclose(C, C.T) and np.all(np.linalg.eigvalsh(C) > 0)


def _write_ranges(folder, rows, beacons, extra_cfg=None, header="t_s,beacon_id,range_m,sigma_m"):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "ranges.csv").write_text(header + "\n" + "\n".join(rows) + "\n")
    (folder / "beacons.yaml").write_text(yaml.safe_dump(beacons, sort_keys=False))
    cfg = {"name": "r", "origin": {"lat_deg": 45.0, "lon_deg": 7.0, "h_m": 0.0},
           "ranges": {"file": "ranges.csv", **(extra_cfg or {})}}
    (folder / "dataset.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    return folder


B_OK = {"beacons": [{"id": 1, "e_m": 0.0, "n_m": 0.0, "u_m": 1.0}, {"id": 2, "lat_deg": 45.001, "lon_deg": 7.0, "h_m": 2.0,
                                                                      "sigma_m": 0.5}, {"id": 3, "unknown": True}]}


def test_reader_accepts_epochs_with_several_rows(tmp_path):
    from fgnav.io.dataset import read_dataset

    d = _write_ranges(tmp_path / "a", ["1.0,1,10.0,0.1", "1.0,2,11.0,0.1", "2.0,3,12.0,0.1"], B_OK)
    rec = read_dataset(d)
    st = rec.streams["ranges"]
    assert len(st) == 3 and [b.status for b in st.beacons] == ["known", "uncertain", "unknown"]
    assert rec.imu is None and rec.t_start_s == 1.0 and rec.t_end_s == 2.0
    # the geodetic beacon is 111 m north of the origin
    assert st.beacons[1].position_w(rec.frame)[1] == pytest.approx(111.1, abs=0.5)


@pytest.mark.parametrize("rows,beacons,cfg,header,match", [
    (["1.0,7,10.0,0.1"], B_OK, None, None, r"line 2, field 'beacon_id': beacon id 7 is not in beacons.yaml"),
    (["1.0,1,-3.0,0.1"], B_OK, None, None, r"line 2, field 'range_m': range must be positive"),
    (["1.0,1,3.0,0.0"], B_OK, None, None, r"line 2, field 'sigma_m': sigma must be positive"),
    (["2.0,1,3.0,0.1", "1.0,1,3.0,0.1"], B_OK, None, None, r"line 3, field 't_s': time goes backwards"),
    (["1.0,1,3.0,0.1"], B_OK, {"measurement": "tdoa"}, None, r"tdoa needs the column ref_beacon_id"),
    (["1.0,1,3.0,0.1,1"], B_OK, {"measurement": "tdoa"}, "t_s,beacon_id,range_m,sigma_m,ref_beacon_id",
     r"line 2, field 'ref_beacon_id': a range difference needs two different beacons"),
    (["1.0,1,3.0"], B_OK, None, "t_s,beacon_id,range_m", r"no sigma_m column"),
])
def test_range_reader_errors(tmp_path, rows, beacons, cfg, header, match):
    from fgnav.io.dataset import read_dataset

    kw = {} if header is None else {"header": header}
    d = _write_ranges(tmp_path / "a", rows, beacons, cfg, **kw)
    with pytest.raises(DataError, match=match):
        read_dataset(d)


@pytest.mark.parametrize("beacons,match", [
    ({"beacons": [{"id": 1, "unknown": True, "e_m": 1.0}]}, r"field 'beacons.0': Value error, an unknown beacon takes no position"),
    ({"beacons": [{"id": 1, "e_m": 1.0, "n_m": 2.0}]}, r"field 'beacons.0.u_m': required for 3-D ranges"),
    ({"beacons": [{"id": 1, "e_m": 1.0, "n_m": 2.0, "u_m": 0, "lat_deg": 1.0}]}, r"either in ENU .* or geodetic"),
    ({"beacons": [{"id": 1, "unknown": True}, {"id": 1, "unknown": True}]}, r"beacon id\(s\) \[1\] appear more than once"),
    ({"beacons": [{"id": 1, "e_m": 1.0, "n_m": 2.0, "u_m": 0, "sigma_m": 1, "sigma_e_m": 1}]}, r"either sigma_m"),
    ({"beacon": []}, r"field 'beacon': unknown key"),
])
def test_beacons_file_errors(tmp_path, beacons, match):
    from fgnav.io.dataset import read_dataset

    d = _write_ranges(tmp_path / "a", ["1.0,1,10.0,0.1"], beacons)
    with pytest.raises(ConfigError, match=match):
        read_dataset(d)


def test_dataset_without_imu_needs_ranges_or_wheels(tmp_path):
    from fgnav.io.dataset import read_dataset

    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump({"name": "x", "origin": {"lat_deg": 1, "lon_deg": 2, "h_m": 0}}))
    with pytest.raises(ConfigError, match=r"field 'imu': required key is missing"):
        read_dataset(tmp_path)


def test_wheels_reader_errors(tmp_path):
    from fgnav.io.dataset import read_dataset

    (tmp_path / "odometer.csv").write_text("t_s,v_left_mps,v_right_mps\n0.1,0.5,0.5\n0.2,500.0,0.5\n")
    cfg = {"name": "w", "origin": {"lat_deg": 1, "lon_deg": 2, "h_m": 0},
           "wheels": {"file": "odometer.csv", "track_width_m": 0.4, "sigma_wheel_mps": 0.01}}
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(DataError, match=r"line 3, field 'v_left_mps': wheel speed 500 m/s is implausible"):
        read_dataset(tmp_path)
    (tmp_path / "odometer.csv").write_text("t_s,speed_mps\n0.1,0.5\n")
    with pytest.raises(DataError, match=r"line 1: missing required column\(s\) \['v_left_mps', 'v_right_mps'\]"):
        read_dataset(tmp_path)


def test_collect_residuals_long_and_wide():
    long = pd.DataFrame({"t_s": [1.0, 2.0], "sensor": "ranges", "residual_sigma": [0.5, -7.0], "weight": [1.0, 0.1],
                         "used": [True, True]})
    wide = pd.DataFrame({"t_s": [1.5], "pos_e_sigma": [3.0], "pos_n_sigma": [4.0], "pos_u_sigma": [0.0], "pos_weight": [0.9],
                         "vel_e_sigma": [np.nan], "vel_n_sigma": [np.nan], "vel_u_sigma": [np.nan], "vel_weight": [1.0]})
    r = collect_residuals({"range_residuals": long, "gnss_residuals": wide, "gnss_bias": wide})
    assert list(r.columns) == ["t_s", "sensor", "residual_sigma", "dof", "weight"]
    assert list(r["sensor"]) == ["ranges", "gnss_pos", "ranges"]  # the all-NaN velocity row is left out
    assert r["residual_sigma"].iloc[1] == pytest.approx(5.0) and r["dof"].iloc[1] == 3
    assert collect_residuals({"trajectory": long}) is None


def test_dop_from_graph_marginals_matches_geometry():
    """S11: pseudoranges (+ pseudolites) with a receiver clock; the graph's marginals give the textbook DOP.

    The graph adds only a loose first-state prior (100 m vs a metre-level fix) and a motion model that
    constrains nothing (1e4 m/s^2/sqrt(Hz)): their information is below 1e-3 of the ranges', hence 0.5 %."""
    from fgnav.dop import dop_case

    for pl in (False, True):
        r = dop_case(with_pseudolites=pl)
        for k in ("hdop", "vdop", "pdop", "tdop", "gdop"):
            assert r["graph"][k] == pytest.approx(r["geometry"][k], rel=5e-3), k
    without, with_pl = dop_case(False), dop_case(True)
    assert with_pl["geometry"]["vdop"] < 0.7 * without["geometry"]["vdop"]  # low pseudolites fix the vertical


def test_depth_model_and_reader(tmp_path):
    from fgnav.earth import LocalFrame
    from fgnav.io.dataset import read_dataset
    from fgnav.sensors.depth import DepthModel

    fr = LocalFrame(43.2, 5.3, 0.0)
    m = DepthModel(np.array([-0.5, 0.1, 0.2]), 0.0)
    for P in _poses(4):
        J = np.hstack(m.jacobians(P.rotation().matrix()[None], P.translation()[None], fr))[0]
        # h comes from an iterative ECEF->geodetic conversion (sub-nanometre): a millimetre step keeps
        # the finite difference clear of its round-off; the curvature error is then ~1e-9
        num = _num_jac(lambda q: m.residual(q.rotation().matrix()[None], q.translation()[None], 0.0, fr)[0], P, eps=1e-3)
        assert np.allclose(J, num, atol=1e-6)
    (tmp_path / "depth.csv").write_text("t_s,depth_m\n0,1.0\n1,25000.0\n")
    cfg = {"name": "d", "origin": {"lat_deg": 1, "lon_deg": 2, "h_m": 0}, "depth": {"file": "depth.csv", "sigma_m": 0.1},
           "wheels": {"file": "odometer.csv", "track_width_m": 0.4, "sigma_wheel_mps": 0.01}}
    (tmp_path / "odometer.csv").write_text("t_s,v_left_mps,v_right_mps\n0,0,0\n1,0,0\n")
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(DataError, match=r"line 3, field 'depth_m': depth 25000 m is deeper than any ocean"):
        read_dataset(tmp_path)
