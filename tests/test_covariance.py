"""Covariance analysis (docs/covariance.md): the graph's sigmas against closed forms, the DARE, an
independent Riccati + RTS, GTSAM's own whole-graph elimination and Bayes-tree marginals; fixed lags
against cutting the data; the model file's errors; ``fgnav predict`` on a short simulated drive."""
from __future__ import annotations

from pathlib import Path

import gtsam
import numpy as np
import pytest
import yaml
from scipy.linalg import expm, solve_discrete_are

from fgnav.covariance.analysis import analyse
from fgnav.covariance.discretise import van_loan
from fgnav.covariance.graph import GaussianChain, sliding_products
from fgnav.covariance.model import ModelSpec, load_model
from fgnav.covariance.outage import outage_study
from fgnav.covariance.riccati import kalman_rts
from fgnav.errors import ConfigError, DataError

MODELS = Path(__file__).resolve().parents[1] / "data" / "covariance-models"


def scalar_model(dyn: dict, sigma_r: float, dt: float = 1.0, T: float = 2000.0, **meas):
    return ModelSpec.model_validate({
        "step_s": dt, "duration_s": T, "states": [{"name": "x", "unit": "m", "initial_sigma": 10.0}],
        "dynamics": [dyn], "measurements": [{"name": "y", "rate_hz": 1 / dt, "of": {"x": 1}, "sigma": sigma_r, **meas}],
    }).build()


def steady_scalar(phi, q, r):
    """Closed-form steady prior, filter, smoother variances of x+ = phi x + w, y = x + v (derived in the docs)."""
    b = r * (1 - phi**2) - q
    P = (-b + np.sqrt(b * b + 4 * q * r)) / 2
    F = P * r / (P + r)
    J = phi * F / P
    return P, F, (F - J**2 * P) / (1 - J**2)


def test_random_walk_closed_form():
    q, r = 0.01, 0.25
    an = analyse(scalar_model({"type": "random_walk", "state": "x", "psd": q}, np.sqrt(r)))
    _, F, S = steady_scalar(1.0, q, r)
    k = len(an.t_s) // 2
    assert an.sigma_filter[k, 0] == pytest.approx(np.sqrt(F), rel=1e-6)
    assert an.sigma_smoother[k, 0] == pytest.approx(np.sqrt(S), rel=1e-6)
    assert an.steady["filter"][0] == pytest.approx(np.sqrt(F), rel=1e-6)
    assert an.steady["smoother"][0] == pytest.approx(np.sqrt(S), rel=1e-6)


def test_gauss_markov_closed_form():
    sigma, tau, r, dt = 1.0, 100.0, 0.25, 1.0
    an = analyse(scalar_model({"type": "gauss_markov", "state": "x", "tau_s": tau, "sigma": sigma}, np.sqrt(r)))
    phi = np.exp(-dt / tau)
    _, F, S = steady_scalar(phi, sigma**2 * (1 - phi**2), r)
    k = len(an.t_s) // 2
    assert an.sigma_filter[k, 0] == pytest.approx(np.sqrt(F), rel=1e-6)
    assert an.sigma_smoother[k, 0] == pytest.approx(np.sqrt(S), rel=1e-6)
    # the prior alone stays at the stationary sigma... after the prior's own 10 m decays towards it
    assert an.sigma_prior[-1, 0] == pytest.approx(sigma, rel=1e-3)


def test_double_integrator_dare():
    m = load_model(MODELS / "double_integrator.yaml")
    an = analyse(m)
    # independent discretisation: closed form of the double integrator with white acceleration
    dt, qa = m.step_s, 0.01
    Phi = np.array([[1, dt], [0, 1]])
    Qd = qa * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    Pp = solve_discrete_are(Phi.T, m.h.T, Qd, np.diag(m.r))
    K = Pp @ m.h.T @ np.linalg.inv(m.h @ Pp @ m.h.T + np.diag(m.r))
    Pf = Pp - K @ m.h @ Pp
    k = len(an.t_s) // 2
    np.testing.assert_allclose(an.sigma_filter[k], np.sqrt(np.diag(Pf)), rtol=1e-6)
    np.testing.assert_allclose(an.steady["filter"].to_numpy(), np.sqrt(np.diag(Pf)), rtol=1e-6)


def test_van_loan_against_series():
    F = np.array([[0, 1, 0], [0, 0, 1], [-0.001, -0.03, -0.2]])
    Qc = np.diag([0, 0, 0.5])
    Phi, Qd = van_loan(F, Qc, 0.7)
    np.testing.assert_allclose(Phi, expm(F * 0.7), rtol=1e-12, atol=1e-14)
    s = np.linspace(0, 0.7, 4001)  # Qd = int_0^dt e^{F s} Qc e^{F^T s} ds, trapezoid
    Eh, E, vals = expm(F * (s[1] - s[0])), np.eye(3), []
    for _ in s:
        vals.append(E @ Qc @ E.T)
        E = E @ Eh
    np.testing.assert_allclose(Qd, np.trapezoid(np.array(vals), s, axis=0), rtol=1e-6, atol=1e-12)


def _three_ways(m) -> None:
    """The scan and the GTSAM graph each against Riccati + RTS, and against each other, at every epoch."""
    scan = analyse(m, reference="riccati")
    graph = analyse(m, method="graph", reference="riccati")
    both = analyse(m)  # the scan checked against the graph, the default
    assert (scan.method, graph.method, both.check_rel["reference"]) == ("scan", "graph", "graph")
    for an in (scan, graph, both):
        assert an.check_rel["filter"] < 1e-6 and an.check_rel["smoother"] < 1e-6
    assert scan.check_rel["filter"] < 1e-9 and scan.check_rel["smoother"] < 1e-9  # same covariance form as Riccati


def test_coloured_case_graph_equals_riccati_every_epoch():
    """The third-order shaping filter with a Markov measurement error, 10 Hz; 10 min (the 2 h run is in tools/)."""
    spec = yaml.safe_load((MODELS / "coloured.yaml").read_text())
    spec["duration_s"] = 600
    m = ModelSpec.model_validate(spec).build()
    _three_ways(m)
    assert set(analyse(m, check=False).names) >= {"s1", "e", "sum", "signal"}


def test_random_constants_exact_and_gaps():
    """Zero process noise (random constants) and gaps: scan and graph against Riccati + RTS, 10 states."""
    spec = yaml.safe_load((MODELS / "ten_state.yaml").read_text())
    spec["duration_s"] = 300
    spec["measurements"][0]["gaps_s"] = [[100, 160]]
    m = ModelSpec.model_validate(spec).build()
    _three_ways(m)
    assert analyse(m, check=False).steady is None  # several rates and a gap


def test_scan_blocks_and_ragged_tail_equal_riccati():
    """Every block size, including ones that leave a partial block at the end, gives the Riccati filter."""
    from fgnav.covariance.scan import filter_covariances

    spec = yaml.safe_load((MODELS / "ten_state.yaml").read_text())
    spec["duration_s"] = 20
    m = ModelSpec.model_validate(spec).build()
    Phi, Qd = van_loan(m.F, m.Qc, m.step_s)
    on = m.schedule()
    Pf, _, _ = kalman_rts(Phi, Qd, m.P0, m.h, m.r, on)
    for block in (1, 2, 7, 33, 200, 400):
        np.testing.assert_allclose(filter_covariances(Phi, Qd, m.P0, m.h, m.r, on, block=block), Pf, rtol=1e-9, atol=1e-15)


def test_scan_falls_back_to_the_graph_for_an_exactly_known_state():
    """A constant known exactly at the start makes every prediction singular: the graph's constrained rows take it."""
    m = ModelSpec.model_validate({
        "step_s": 1, "duration_s": 50,
        "states": [{"name": "x", "unit": "m", "initial_sigma": 1.0}, {"name": "c", "unit": "m", "initial_sigma": 0.0}],
        "dynamics": [{"type": "random_walk", "state": "x", "psd": 0.01}, {"type": "random_constant", "state": "c"}],
        "measurements": [{"name": "y", "rate_hz": 1, "of": {"x": 1, "c": 1}, "sigma": 0.5}],
    }).build()
    an = analyse(m, check=False)
    assert an.method == "graph"
    assert np.all(an.sigma_smoother[:, 1] == 0) and np.all(an.sigma_smoother[:, 0] > 0)


def test_chain_conditionals_match_whole_graph_and_bayes_tree():
    m = load_model(MODELS / "double_integrator.yaml")
    m.n_epochs, m.t_s = 60, m.t_s[:60]
    ch = GaussianChain(m)
    res = ch.solve()
    g = ch.graph()
    order = gtsam.Ordering()
    for k in range(m.n_epochs):
        order.push_back(k)
    bn = g.eliminateSequential(order, gtsam.EliminateQR)
    for k in (0, 17, 58):
        c = bn.at(k)
        R, S = c.R(), c.S()
        np.testing.assert_allclose(-np.linalg.solve(R, S), res.gains[k], rtol=1e-9, atol=1e-12)
    tree = g.eliminateMultifrontal(gtsam.Ordering.OrderingType.COLAMD, gtsam.EliminateQR)
    for k in (0, 30, 59):
        P = np.linalg.inv(tree.marginalFactor(k, gtsam.EliminateQR).information())
        np.testing.assert_allclose(res.P_smoother[k], P, rtol=1e-8)


def test_fixed_lag_equals_cut_data():
    m = load_model(MODELS / "double_integrator.yaml")
    m.n_epochs, m.t_s = 120, m.t_s[:120]
    from fgnav.covariance.scan import scan_solve

    ch = GaussianChain(m)
    for res in (ch.solve(), scan_solve(ch.Phi, ch.Qd, m.P0, m.h, m.r, ch.on)):  # the graph's gains, the scan's
        for L in (1, 4, 9):
            PL = res.P_lag(L)
            for k in (0, 13, 50, 110, 119):
                cut = ch.on.copy()
                cut[k + L + 1:] = False
                _, Ps, _ = kalman_rts(ch.Phi, ch.Qd, m.P0, m.h, m.r, cut)
                np.testing.assert_allclose(PL[k], Ps[k], rtol=1e-9)


def test_sliding_products():
    rng = np.random.default_rng(1)
    J = rng.normal(size=(23, 3, 3)) * 0.5
    for L in (1, 2, 5, 7):
        G = sliding_products(J, L)
        for k in range(len(J) - L + 1):
            ref = np.linalg.multi_dot([np.eye(3), *J[k:k + L]])
            np.testing.assert_allclose(G[k], ref, rtol=1e-12, atol=1e-14)


def test_outage_peaks_grow_with_gap_and_smoother_below_filter():
    spec = yaml.safe_load((MODELS / "coloured.yaml").read_text())
    spec["duration_s"] = 1200
    m = ModelSpec.model_validate(spec).build()
    df, _ = outage_study(m, [60.0, 240.0], show=["sum"])
    f = df["filter_peak"].to_numpy()
    s = df["smoother_peak"].to_numpy()
    assert f[1] > f[0] and s[1] > s[0] and np.all(s < f)
    assert np.all(f > df["filter_before"].to_numpy())


def test_estimates_with_data_recover_a_constant():
    """With data, the same chain estimates the states: a random constant seen in noise -> the sample mean."""
    m = scalar_model({"type": "random_constant", "state": "x"}, 0.5, T=99.0)
    rng = np.random.default_rng(3)
    y = 2.0 + 0.5 * rng.normal(size=(m.n_epochs, 1))
    res = GaussianChain(m, data=y).solve()
    w0, wr = 1 / 10.0**2, 1 / 0.25  # prior mean 0 with sigma 10
    expected = wr * y.sum() / (w0 + wr * len(y))
    assert res.x_smoother[0, 0] == pytest.approx(expected, rel=1e-9)
    assert res.x_filter[-1, 0] == pytest.approx(expected, rel=1e-9)
    assert res.x_filter[9, 0] == pytest.approx(wr * y[:10].sum() / (w0 + wr * 10), rel=1e-9)


def test_measurement_psd_and_rate():
    m = scalar_model({"type": "random_constant", "state": "x"}, 0.5, dt=0.1, T=10.0)
    spec = m.spec.model_copy(deep=True)
    spec.measurements[0].sigma = None
    spec.measurements[0].psd = 0.04  # variance of a 1-s average 0.04 -> per 0.1 s sample 0.4
    assert spec.build().r[0] == pytest.approx(0.4)


def test_model_file_errors(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("step_s: 1\nduration_s: 10\nstates:\n  - {name: x, unit: m}\ndynamics:\n  - {type: random_walk, state: x}\n")
    with pytest.raises(DataError) as e:
        load_model(p)
    assert e.value.field == "dynamics.0.psd" and e.value.line == 6
    p.write_text("step_s: 1\nduration_s: 10\nstates:\n  - {name: x, unit: m, initial_sigma: 1}\n"
                 "dynamics:\n  - {type: random_walk, state: y, psd: 1}\n")
    with pytest.raises(ConfigError, match="unknown state 'y'"):
        load_model(p)
    p.write_text("step_s: 1\nduration_s: 10\nstates:\n  - {name: x, unit: m}\ndynamics:\n  - {type: random_walk, state: x, psd: 1}\n")
    with pytest.raises(ConfigError, match="no stationary sigma"):
        load_model(p)
    p.write_text("step_s: 0.3\nduration_s: 10\nstates:\n  - {name: x, unit: m, initial_sigma: 1}\n"
                 "dynamics:\n  - {type: random_constant, state: x}\nmeasurements:\n  - {name: y, rate_hz: 1, of: {x: 1}, sigma: 1}\n")
    with pytest.raises(ConfigError, match="whole number of steps"):
        load_model(p)


def test_cli_covariance(tmp_path, capsys):
    from fgnav.cli import main

    assert main(["covariance", str(MODELS / "double_integrator.yaml"), "--out", str(tmp_path), "--lag", "5",
                 "--outage", "60,120", "--no-plot"]) == 0
    out = capsys.readouterr().out
    assert "check against the GTSAM graph" in out and "outage study" in out
    assert (tmp_path / "covariance.csv").exists() and (tmp_path / "outage.csv").exists()
    assert main(["covariance", str(tmp_path / "missing.yaml")]) != 0  # a DataError, no traceback
    assert "missing.yaml: cannot read the model" in capsys.readouterr().err


@pytest.fixture(scope="module")
def short_drive(tmp_path_factory):
    from fgnav.sim.runner import simulate

    return simulate("car-s1", tmp_path_factory.mktemp("car") / "car", seed=0, duration_s=240.0, imu_rate_hz=50.0)


def test_predict_consistent_with_the_smoother_own_sigma(short_drive):
    """The truth-linearised marginals equal the converged smoother's own sigmas: the same factors linearised
    at nearly the same point (600 s, seed 0: equal to 1e-4 in every group)."""
    from fgnav.covariance.predict import group_rms, predict
    from fgnav.io.dataset import read_dataset
    from fgnav.options import RunOptions
    from fgnav.pipeline import run

    rec = read_dataset(short_drive)
    nav, _, _ = predict(rec, RunOptions(progress=False))
    opt = RunOptions(progress=False)
    opt.integrity.noise_calibration = False  # the prediction is of the stated noise: the smoother with it too
    sol, _ = run(rec, options=opt)
    pred = group_rms(nav)
    own = group_rms(sol.navigation_table())
    for g in ("horizontal_m", "vertical_m", "velocity_mps", "roll_deg", "pitch_deg", "heading_deg"):
        assert pred[g] == pytest.approx(own[g], rel=0.01), g


def test_predict_trade_directions(short_drive):
    from fgnav.covariance.predict import trade_study
    from fgnav.io.dataset import read_dataset

    rec = read_dataset(short_drive)
    df = trade_study(rec, {"all": ([], []), "gnss5": ([], [("gnss.sigma_scale", 5.0)]), "no-odo": (["odometer"], [])})
    all_, g5, no = df.set_index("case").loc[["all", "gnss5", "no-odo"]].to_dict("records")
    assert g5["horizontal_m"] > all_["horizontal_m"] and no["velocity_mps"] >= all_["velocity_mps"]
    with pytest.raises(ConfigError):
        trade_study(rec, {"bad": ([], [("nonsense.key", 1)])})


def test_cli_predict(short_drive, tmp_path, capsys):
    from fgnav.cli import main

    assert main(["predict", str(short_drive), "--without", "odometer", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "linearised at the truth" in out and "odometer" not in out.split("sensors")[1].split(";")[0]
    assert (tmp_path / "predicted_sigmas.csv").exists()
    assert main(["predict", str(short_drive), "--set", "no.such=1"]) != 0
    assert "no such run option" in capsys.readouterr().err


def test_affine_recursion_equals_loop():
    from fgnav.covariance.graph import affine_recursion

    rng = np.random.default_rng(2)
    for M in (0, 1, 7, 50, 333):
        G = rng.normal(size=(M, 4, 4)) * 0.4
        D = rng.normal(size=(M, 4, 4))
        D = D @ np.transpose(D, (0, 2, 1))
        ref = [np.eye(4)]
        for k in range(M):
            ref.append(G[k] @ ref[-1] @ G[k].T + D[k])
        np.testing.assert_allclose(affine_recursion(G, D, np.eye(4)), np.array(ref), rtol=1e-10, atol=1e-12)


# ---------------------------------------------------------------- actual error: truth model vs filter model
def _unit_factor(key_dims: list[tuple[int, np.ndarray]], rhs: np.ndarray) -> gtsam.JacobianFactor:
    """A whitened factor on ``(key, A)`` pairs with unit noise."""
    if len(key_dims) == 1:
        (k, A), = key_dims
        return gtsam.JacobianFactor(k, A, rhs, gtsam.noiseModel.Unit.Create(len(rhs)))
    (k1, A1), (k2, A2) = key_dims
    return gtsam.JacobianFactor(k1, A1, k2, A2, rhs, gtsam.noiseModel.Unit.Create(len(rhs)))


def test_actual_error_random_constant_closed_form():
    """x constant, y_i = x + v_i (N times), assumed sigma a, true sigma t: the estimator's own variance is
    a^2/N, its actual one t^2/N; a known error u_i on the rows biases it by mean(u)."""
    from fgnav.covariance.actual import Rows, System, correction_blocks

    N, a, t = 40, 0.3, 0.07
    lin = gtsam.GaussianFactorGraph()
    for _ in range(N):
        lin.push_back(_unit_factor([(0, np.array([[1.0 / a]]))], np.zeros(1)))
    values = gtsam.Values()
    values.insert(0, np.zeros(1))
    system = System(lin, values)
    facs = [lin.at(i) for i in range(N)]
    u = np.linspace(-0.05, 0.12, N)
    C, b = correction_blocks(system, Rows(system.factor_rows(facs, [0]), np.full(N, (t / a) ** 2), u / a),
                             np.array([[0]]), chunk=7)
    P = a**2 / N
    assert P - C[0, 0, 0] == pytest.approx(t**2 / N, rel=1e-10)
    assert b[0, 0] == pytest.approx(np.mean(u), rel=1e-10)


def test_actual_error_equals_dense_sandwich():
    """A random sparse problem of 12 variables (some 3-D, some 1-D), 20 rows with a true noise that differs
    (some exact, some larger than assumed) and a known signal on them: the chunked sparse correction
    against the dense ``P J^T S J P + b b^T`` with ``P = (J^T J)^-1``."""
    from fgnav.covariance.actual import Rows, System, correction_blocks

    rng = np.random.default_rng(5)
    dims = [3 if k % 3 else 1 for k in range(12)]
    values = gtsam.Values()
    for k, d in enumerate(dims):
        values.insert(k, np.zeros(d))
    off = np.concatenate([[0], np.cumsum(dims)])
    n = off[-1]
    lin, dense = gtsam.GaussianFactorGraph(), []
    for k in range(12):  # a prior on each, and a chain between neighbours
        A = rng.normal(size=(dims[k], dims[k])) + 3 * np.eye(dims[k])
        lin.push_back(_unit_factor([(k, A)], np.zeros(dims[k])))
        row = np.zeros((dims[k], n))
        row[:, off[k]:off[k + 1]] = A
        dense.append(row)
    d_facs, d_rows = [], []
    for k in range(11):
        m = 2
        A1, A2 = rng.normal(size=(m, dims[k])), rng.normal(size=(m, dims[k + 1]))
        f = _unit_factor([(k, A1), (k + 1, A2)], np.zeros(m))
        lin.push_back(f)
        row = np.zeros((m, n))
        row[:, off[k]:off[k + 1]], row[:, off[k + 1]:off[k + 2]] = A1, A2
        dense.append(row)
        if k < 10:
            d_facs.append(f)
            d_rows.append(row[[1]])  # the second row of the first ten chain factors
    J = np.vstack(dense)
    Jd = np.vstack(d_rows)
    s = rng.choice([0.0, 0.25, 2.0], size=len(Jd))
    u = rng.normal(size=len(Jd))
    system = System(lin, values)
    blocks = np.array([np.arange(off[k], off[k] + 3) for k in (1, 2, 4, 5)])
    C, b = correction_blocks(system, Rows(system.factor_rows(d_facs, [1]), s, u), blocks, chunk=3)
    P = np.linalg.inv(J.T @ J)
    P_act = P - P @ Jd.T @ np.diag(1 - s) @ Jd @ P
    bias = P @ Jd.T @ u
    for i, idx in enumerate(blocks):
        np.testing.assert_allclose(P[np.ix_(idx, idx)] - C[i], P_act[np.ix_(idx, idx)], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(b[i], bias[idx], rtol=1e-9, atol=1e-12)
    # the sandwich written out, S as a full diagonal over all rows of J
    S = np.ones(len(J))
    S[[sum(len(x) for x in dense[:12 + k]) + 1 for k in range(10)]] = s
    np.testing.assert_allclose(P_act, P @ J.T @ np.diag(S) @ J @ P, rtol=1e-9, atol=1e-12)


def test_nhc_true_velocity_from_truth_csv(short_drive):
    """The truth model's NHC error: the block's residual at the true state and mounting equals the IMU
    velocity turned into vehicle axes straight from truth.csv and truth_odometer.csv (NHC point at the IMU)."""
    import pandas as pd

    from fgnav.covariance.predict import truth_values
    from fgnav.covariance.truth_model import nhc_true_velocity
    from fgnav.graph.problem import Problem
    from fgnav.io.dataset import read_dataset
    from fgnav.options import RunOptions
    from fgnav.sensors.odometer import R_vb
    from fgnav.transform import euler_to_R_nb

    rec = read_dataset(short_drive)
    problem = Problem(rec, RunOptions(progress=False))
    values = truth_values(problem, rec)
    block = problem.block("nhc")
    assert np.allclose(block.point_b, 0.0)
    u = nhc_true_velocity(problem, values, rec)
    tr = pd.read_csv(Path(short_drive) / "truth.csv").set_index("t_s")
    to = pd.read_csv(Path(short_drive) / "truth_odometer.csv").set_index("t_s")
    t = np.round(problem.t_kf[block.kf], 6)
    tr, to = tr.loc[t], to.loc[t]
    R_nb = euler_to_R_nb(tr.roll_deg.to_numpy(), tr.pitch_deg.to_numpy(), tr.heading_deg.to_numpy())
    v_b = np.einsum("kji,kj->ki", R_nb, tr[["ve_mps", "vn_mps", "vu_mps"]].to_numpy())
    v_v = np.einsum("kij,kj->ki", R_vb(np.radians(to.mount_pitch_deg.to_numpy()), np.radians(to.mount_heading_deg.to_numpy())), v_b)
    np.testing.assert_allclose(u, v_v[:, 1:], atol=1e-9)
    assert np.sqrt(np.mean(u[:, 0] ** 2)) > 5 * np.sqrt(np.mean(u[:, 1] ** 2))  # slip: lateral, hardly vertical


def test_predict_actual_error(short_drive):
    """True noise equal to the assumed one leaves the sigmas as they are; a lateral NHC noise smaller than
    assumed makes the actual heading error smaller than the estimator's own sigma, never larger."""
    from fgnav.covariance.predict import group_rms, predict
    from fgnav.covariance.truth_model import TrueNoise
    from fgnav.io.dataset import read_dataset
    from fgnav.options import RunOptions

    rec = read_dataset(short_drive)
    opts = RunOptions(progress=False)
    nav, _, _, same = predict(rec, opts, [TrueNoise.parse("aiding.nhc.sigma_lateral_mps", 0.1),
                                          TrueNoise.parse("aiding.nhc.sigma_vertical_mps", 0.1)])
    for c in ("sigma_e_m", "sigma_u_m", "sigma_vn_mps", "sigma_pitch_deg", "sigma_heading_deg"):
        np.testing.assert_allclose(same.nav[c], nav[c], rtol=1e-6)
    _, _, _, act = predict(rec, opts, [TrueNoise.parse("aiding.nhc.sigma_lateral_mps", 0.02)])
    a, c = group_rms(act.nav), group_rms(nav)
    assert a["heading_deg"] < 0.98 * c["heading_deg"]
    assert all(act.nav[k].le(nav[k] * (1 + 1e-9)).all() for k in ("sigma_heading_deg", "sigma_ve_mps", "sigma_roll_deg"))
    with pytest.raises(ConfigError, match="not a key of the truth model"):
        TrueNoise.parse("gnss.sigma_scale", 1.0)
    with pytest.raises(ConfigError, match=">= 0"):
        TrueNoise.parse("aiding.nhc.sigma_lateral_mps", -1)


def test_cli_predict_true_noise(short_drive, tmp_path, capsys):
    import pandas as pd

    from fgnav.cli import main

    assert main(["predict", str(short_drive), "--true-noise", "aiding.nhc.sigma_lateral_mps=truth",
                 "--true-noise", "aiding.nhc.sigma_vertical_mps=0", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "actual error" in out and "RMS of the true error on those rows: aiding.nhc.sigma_lateral_mps" in out
    tab = pd.read_csv(tmp_path / "predicted_sigmas.csv")
    assert {"sigma_heading_deg", "actual_sigma_heading_deg"} <= set(tab.columns)
    assert main(["predict", str(short_drive), "--without", "nhc", "--true-noise", "aiding.nhc.sigma_lateral_mps=0"]) == 2
    assert "nhc block is not in the problem" in capsys.readouterr().err
