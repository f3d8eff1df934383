"""Noise that calibrates itself (fgnav/noise/, docs/integrity.md#noise-calibration).

Expected values come from closed forms (the hat matrix of a small dense problem, an orthogonal
re-whitening, the Allan deviation of white noise) and from the simulation's own stated noise (the truth);
the bounds on the estimated factors from the chi-square spread of the residuals behind each estimate.
"""
from __future__ import annotations

import numpy as np
import pytest
import yaml
from helpers import COMMA_DIR, needs_comma
from scipy import sparse

from fgnav.noise.allan import overlapping_adev, white_density
from fgnav.noise.groups import scaled
from fgnav.noise.vce import _imu_rewhitening, chi2_ratio_interval, effective_fraction, redundancies, redundancy_matrix

DURATION_S = 600.0  # shorter drives run the route's manoeuvres faster than a car (the simulator warns)


# ---------------------------------------------------------------- pieces against closed forms
def test_redundancy_matrix_matches_the_dense_projector():
    rng = np.random.default_rng(3)
    m, n, P = 400, 60, 200
    A = sparse.random(m, n, density=0.08, random_state=4, format="csr") + sparse.vstack(
        [sparse.identity(n), sparse.csr_matrix((m - n, n))])  # full column rank
    A = sparse.csr_matrix(A @ sparse.diags(10.0 ** rng.uniform(-3, 3, n)))  # badly scaled columns
    labels = np.where(np.arange(m) < 150, "a", np.where(np.arange(m) < 300, "b", "")).astype(object)
    Ad = A.toarray()
    R = np.eye(m) - Ad @ np.linalg.solve(Ad.T @ Ad, Ad.T)  # I - H, dense
    masks = [labels == "a", labels == "b", labels == ""]
    exact = np.array([[np.sum(R[np.ix_(mj, mk)] ** 2) for mk in masks] for mj in masks])
    M = redundancy_matrix(A, labels, ["a", "b"], probes=P)
    # Hutchinson's estimate of a squared Frobenius norm ||B||^2 has variance <= 2 ||B'B||_F^2 / P <= 2 ||B||^4 / P
    assert np.all(np.abs(M - exact) <= 4 * np.sqrt(2.0 / P) * exact + 1e-9), (M, exact)
    # column sums are the redundancies tr(P_k R); all of them the residual degrees of freedom m - n
    assert np.allclose(exact.sum(axis=0), [np.trace(R[np.ix_(mk, mk)]) for mk in masks])
    assert M.sum() == pytest.approx(m - n, rel=0.05)


def test_cheap_redundancies_are_the_matrix_column_sums():
    rng = np.random.default_rng(8)
    m, n = 300, 40
    A = sparse.csr_matrix(rng.normal(size=(m, n)) * (rng.random((m, n)) < 0.2) + np.vstack([np.eye(n), np.zeros((m - n, n))]))
    labels = np.where(np.arange(m) < 120, "a", np.where(np.arange(m) < 250, "b", "")).astype(object)
    Ad = A.toarray()
    R = np.eye(m) - Ad @ np.linalg.solve(Ad.T @ Ad, Ad.T)
    exact = [np.trace(R[np.ix_(mk, mk)]) for mk in (labels == "a", labels == "b", labels == "")]
    P = 400
    r, Rz = redundancies(A, labels, ["a", "b"], probes=P)
    # Hutchinson's trace estimate with Rademacher probes: variance 2 (||B||_F^2 - sum B_ii^2) / P <= 2 n_k / P
    for k, mk in enumerate((labels == "a", labels == "b", labels == "")):
        assert abs(r[k] - exact[k]) < 4 * np.sqrt(2.0 * mk.sum() / P), (k, r[k], exact[k])
    assert np.allclose(Rz, R @ (Rz + Ad @ np.linalg.lstsq(Ad, Rz, rcond=None)[0]), atol=1e-8)  # R z is in range(R)


def test_chi2_interval_matches_scipy():
    from scipy.stats import chi2

    for dof in (5.0, 12.0, 60.0, 500.0):
        for z, p in ((1.959964, 0.025), (2.734, 0.0031287)):
            lo, hi = chi2_ratio_interval(dof, z)
            assert lo == pytest.approx(chi2.ppf(p, dof) / dof, rel=1e-3)
            assert hi == pytest.approx(chi2.ppf(1 - p, dof) / dof, rel=1e-3)


def test_effective_fraction_is_the_variance_of_an_ar1_sample_variance():
    rng = np.random.default_rng(9)
    n, reps = 800, 1500
    for rho in (0.0, 0.5, 0.8):
        e = rng.normal(size=(reps, n))
        x = np.empty_like(e)
        x[:, 0] = e[:, 0]
        for i in range(1, n):
            x[:, i] = rho * x[:, i - 1] + np.sqrt(1 - rho**2) * e[:, i]  # unit variance AR(1)
        v = np.mean(x**2, axis=1)
        # var(v) = 2 / n_eff; its sampling spread over reps is about sqrt(2 / reps) relative
        n_eff = 2.0 / np.var(v)
        assert n_eff / n == pytest.approx(effective_fraction(rho), rel=4 * np.sqrt(2.0 / reps) + 2.0 / n)


def test_imu_rewhitening_whitens_the_rotation_error_by_its_own_covariance():
    rng = np.random.default_rng(5)
    G = rng.normal(size=(9, 9))
    Sigma = G @ G.T + 0.1 * np.eye(9)
    R = np.linalg.cholesky(np.linalg.inv(Sigma)).T  # upper triangular, R'R = Sigma^-1 (GTSAM's form)
    Q = _imu_rewhitening(R)
    assert np.allclose(Q @ Q.T, np.eye(9), atol=1e-9)
    W = Q @ R
    assert np.allclose(W[:3, 3:], 0.0, atol=1e-9)  # rows 0-2 see the rotation error only
    assert np.allclose(W[:3, :3].T @ W[:3, :3], np.linalg.inv(Sigma[:3, :3]), rtol=1e-8)


def test_overlapping_allan_deviation_matches_allantools():
    allantools = pytest.importorskip("allantools")
    rate = 50.0
    x = np.cumsum(np.random.default_rng(2).normal(size=3000)) * 1e-3 + np.random.default_rng(3).normal(size=3000)
    m = np.array([1, 2, 5, 13, 40])
    t, ad, _, _ = allantools.oadev(x, rate=rate, data_type="freq", taus=m / rate)
    assert np.allclose(t, m / rate)
    assert np.allclose(overlapping_adev(x, m), ad, rtol=1e-10)


def test_allan_white_density_of_white_noise():
    rate, N, T = 100.0, 0.003, 120.0  # density [unit/sqrt(Hz)], stretch [s]
    x = np.random.default_rng(7).normal(scale=N * np.sqrt(rate), size=int(T * rate))
    est = white_density(x, rate, 1.0)
    # the longest averaging time (1 s) has the widest spread: about 1/sqrt(2 (T/tau - 1)) relative
    assert est == pytest.approx(N, rel=3 / np.sqrt(2 * (T - 1)))


# ---------------------------------------------------------------- the calibration on a simulated drive
@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    from fgnav.io.dataset import read_dataset
    from fgnav.sim import simulate

    d = tmp_path_factory.mktemp("noisecal") / "car-s1"
    d.mkdir()
    simulate("car-s1", d, seed=21, duration_s=DURATION_S)
    return read_dataset(d)


def _anees(sol, truth) -> dict:
    """Per state group, :func:`fgnav.evaluate.anees_consistency` of one run: the time average of the NEES
    per dof against the 95 % chi-square bounds of one epoch (3 dof; conservative for a run whose errors
    are correlated in time)."""
    from fgnav.evaluate import anees_consistency, evaluate

    _, err = evaluate(sol.navigation_table(), truth)
    out = {}
    for grp in ("position", "velocity", "attitude"):
        x = err[f"nees_{grp}"].to_numpy(float)
        out[grp] = anees_consistency(x[np.isfinite(x)][None, :], 3)
    return out


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="integrity.noise_calibration: true (Allan start) on this drive: the accelerometer "
                   "factor overshoots to 13, then one Helmert step (its residuals not white, effective redundancy 146) "
                   "takes it to its stated noise, 5x too small, where it is no longer estimable (redundancy 5); "
                   "docs/integrity.md#noise-calibration. The default (auto) case passes below.")
def test_understated_gnss_and_imu_noise_is_recovered_and_the_covariance_consistent(drive, tmp_path):
    from fgnav.io.outputs import write_solution
    from fgnav.options import RunOptions
    from fgnav.pipeline import run

    wrong = {"gnss_pos": 0.2, "gnss_vel": 0.2, "imu_gyro": 0.2, "imu_accel": 0.2}  # stated 5x too small
    opt = RunOptions()
    opt.integrity.noise_calibration = True
    rec, _ = scaled(drive, opt, wrong)
    sol, summary = run(rec, options=opt, progress=False)
    nc = summary["integrity"]["noise_calibration"]
    assert nc["converged"] and nc["solves"] <= opt.integrity.noise_calibration_max_solves
    assert nc["trace_check"] == pytest.approx(1.0, abs=0.01)
    for g, s in wrong.items():
        c = nc["groups"][g]
        assert c["estimated"]
        # the variance factor q/r of a group with (effective) redundancy r spreads like chi2_r / r: sigma
        # factor sd 1/sqrt(2 r); 4 of those, and the 5 % convergence tolerance
        bound = 4.0 / np.sqrt(2.0 * c["effective_redundancy"]) + opt.integrity.noise_calibration_tol
        assert abs(c["factor"] * s - 1.0) < bound, (g, c["factor"] * s, bound)
    checks = {c["name"]: c for c in summary["integrity"]["checks"]}
    assert checks["gnss_pos.noise_factor"]["status"] == "degraded"  # 5x off: far from 1, said so
    assert "too small" in checks["gnss_pos.noise_factor"]["message"]
    an = _anees(sol, drive.truth)
    assert all(a["inside"] for a in an.values()), an
    # the same input without the calibration is over-confident: the check above can fail
    opt_off = RunOptions()
    opt_off.integrity.noise_calibration = False
    opt_off.integrity.inflate_sigmas = False
    sol_off, _ = run(rec, options=opt_off, progress=False)
    assert not all(a["inside"] for a in _anees(sol_off, drive.truth).values())
    # the factors are in calibration.yaml
    write_solution(sol, tmp_path / "out", summary)
    cal = yaml.safe_load((tmp_path / "out" / "calibration.yaml").read_text())
    assert cal["noise_calibration"]["gnss_pos"]["factor"] == pytest.approx(nc["groups"]["gnss_pos"]["factor"])
    assert "odometer.scale_factor" in cal


@pytest.mark.slow
def test_switched_off_the_stated_noise_is_used_as_before(drive):
    from fgnav.graph.problem import Problem
    from fgnav.options import RunOptions
    from fgnav.pipeline import run
    from fgnav.solvers.batch import smooth

    opt = RunOptions()
    opt.integrity.noise_calibration = False
    opt.integrity.screen_gnss = False
    sol, summary = run(drive, options=opt, progress=False)
    assert summary["integrity"]["noise_calibration"] == {}
    assert not any(c["name"].endswith(".noise_factor") for c in summary["integrity"]["checks"])
    plain = smooth(Problem(drive, opt))  # one solve with the stated noise
    assert np.array_equal(sol.p_w, plain.p_w)
    # understated GNSS noise: the old one-shot GNSS rescale, and nothing else
    rec, _ = scaled(drive, opt, {"gnss_pos": 0.1, "gnss_vel": 0.1})
    _, summary = run(rec, options=opt, progress=False)
    names = [c["name"] for c in summary["integrity"]["checks"]]
    assert "gnss.noise_rescaled" in names and "gnss_pos.noise_factor" not in names


@pytest.mark.slow
def test_auto_recovers_noise_stated_ten_times_too_small(drive):
    """The default (auto): the first solve's test rejects the stated noise and the calibration recovers
    the truth within the spread its effective redundancy allows.  The odometer is left out: the
    simulator's wheel slips are not in its stated sigma, so it has no single true factor."""
    from fgnav.options import RunOptions
    from fgnav.pipeline import run

    opt = RunOptions()
    assert opt.integrity.noise_calibration == "auto"
    opt.without = ["odometer"]
    wrong = {"gnss_pos": 0.1, "gnss_vel": 0.1, "imu_gyro": 0.1, "imu_accel": 0.1}
    rec, _ = scaled(drive, opt, wrong)
    sol, summary = run(rec, options=opt, progress=False)
    nc = summary["integrity"]["noise_calibration"]
    assert nc["converged"] and nc["solves"] >= 2
    for g, s in wrong.items():
        c = nc["groups"][g]
        assert c["estimated"]
        bound = 4.0 / np.sqrt(2.0 * c["effective_redundancy"]) + opt.integrity.noise_calibration_tol
        assert abs(c["factor"] * s - 1.0) < bound, (g, c["factor"] * s, bound)
    an = _anees(sol, drive.truth)
    assert all(a["inside"] for a in an.values()), an


@pytest.mark.slow
def test_auto_solves_once_when_the_stated_noise_is_right(drive):
    from fgnav.graph.problem import Problem
    from fgnav.options import RunOptions
    from fgnav.pipeline import run
    from fgnav.solvers.batch import smooth

    opt = RunOptions()
    opt.without = ["odometer"]  # its stated sigma leaves out the simulated wheel slips
    opt.integrity.screen_gnss = False
    sol, summary = run(drive, options=opt, progress=False)
    nc = summary["integrity"]["noise_calibration"]
    assert nc["solves"] == 1 and nc["converged"] and len(nc["history"]) == 1
    assert all(c["factor"] == 1.0 for c in nc["groups"].values())
    plain = smooth(Problem(drive, opt))  # one solve with the stated noise: the same answer
    assert np.array_equal(sol.p_w, plain.p_w)
    checks = {c["name"]: c for c in summary["integrity"]["checks"]}
    assert checks["gnss_pos.noise_factor"]["status"] == "ok"


@needs_comma
@pytest.mark.slow
def test_time_correlated_gnss_errors_are_not_read_as_small_noise(tmp_path):
    """comma2k19, every 10th fix used (1 s apart): the receiver's position errors wander, so the states
    follow them and the white-noise variance factors read 0.02-0.2; shrunk on that, the answer at the
    withheld fixes was worse (0.698 m against 0.411 m).  The residuals' correlation beyond the white
    model's marks the GNSS positions, and no sigma is shrunk below the stated one: the same answer as
    with the calibration off."""
    import sys
    from pathlib import Path

    from fgnav.io.converters import convert_comma2k19
    from fgnav.io.dataset import read_dataset
    from fgnav.options import RunOptions
    from fgnav.pipeline import run

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools" / "bench"))
    from noise_calibration import thinned

    ds = tmp_path / "ds"
    convert_comma2k19(COMMA_DIR, ds)
    rec, _, _ = thinned(read_dataset(ds, with_truth=False), 10)
    out = {}
    for mode in ("auto", False):
        opt = RunOptions()
        opt.integrity.noise_calibration = mode
        opt.integrity.screen_gnss = False  # it rejects fixes thinned to 1 s apart (docs/integrity.md)
        out[mode] = run(rec, options=opt, progress=False)
    nc = out["auto"][1]["integrity"]["noise_calibration"]
    assert not nc["groups"]["gnss_pos"]["white"]
    assert all(c["factor"] >= 1.0 for c in nc["groups"].values())
    assert nc["solves"] == 1
    assert np.array_equal(out["auto"][0].p_w, out[False][0].p_w)
