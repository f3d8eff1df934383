"""Dual-antenna baseline: models and their Jacobians, the GTSAM factor's tangent basis, the reader, observability."""

import gtsam
import numpy as np
import pandas as pd
import pytest
from gtsam.symbol_shorthand import X
from helpers import numjac

from fgnav.config import BaselineConfig
from fgnav.errors import DataError
from fgnav.io.baseline import read_baseline
from fgnav.sensors.baseline import (
    BaselineDirectionModel,
    BaselineMeasurements,
    CarrierPhaseModel,
    azimuth_elevation,
    direction_enu,
    tangent_basis_enu,
    unit3_basis,
    wrap_cycles,
)
from fgnav.transform import euler_to_R_nb, exp_so3

rng = np.random.default_rng(11)


def _rand_rot(n):
    return euler_to_R_nb(rng.uniform(-30, 30, n), rng.uniform(-30, 30, n), rng.uniform(0, 360, n))


def _measurements(n, R_wb, b, C, s_az=0.01, s_el=0.02, noise=0.01):
    """Directions measured near the true ``R_wb b`` (ENU at the epoch: ``C^T`` of it)."""
    u_n = np.einsum("nji,nj->ni", C, np.einsum("nij,j->ni", R_wb, b / np.linalg.norm(b)))
    az, el = azimuth_elevation(u_n)
    az, el = az + rng.normal(0, noise, n), el + rng.normal(0, noise, n)
    return BaselineMeasurements.from_sigmas(az, el, np.full(n, s_az), np.full(n, s_el), C), az, el


def test_unit3_basis_is_gtsams():
    u = rng.normal(size=(500, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:3] = np.eye(3)  # ties of the smallest component
    B = unit3_basis(u)
    assert np.allclose(B, np.array([gtsam.Unit3(x).basis() for x in u]), atol=1e-14)


def test_tangent_basis_is_the_angle_derivative():
    az, el = rng.uniform(0, 2 * np.pi, 20), rng.uniform(-1.2, 1.2, 20)
    E = tangent_basis_enu(az, el)
    d_az = (direction_enu(az + 1e-7, el) - direction_enu(az - 1e-7, el)) / 2e-7
    d_el = (direction_enu(az, el + 1e-7) - direction_enu(az, el - 1e-7)) / 2e-7
    # du = cos(el) d_az e_az + d_el e_el: the azimuth's effect shrinks with cos(elevation)
    assert np.allclose(d_az, np.cos(el)[:, None] * E[:, :, 0], atol=1e-7)
    assert np.allclose(d_el, E[:, :, 1], atol=1e-7)


def test_direction_jacobian_numerical():
    n = 6
    b = np.array([0.5, 0.1, -0.05])
    model = BaselineDirectionModel(b)
    R, C = _rand_rot(n), _rand_rot(n)
    meas, *_ = _measurements(n, R, b, C)
    J = model.jacobian(R, meas)
    Jn = numjac(lambda x: model.residual(R @ exp_so3(x), meas), np.zeros(3))
    assert np.allclose(J, Jn, atol=1e-5 * np.abs(J).max())
    # the null space is the rotation about the baseline itself
    assert np.abs(J @ (b / np.linalg.norm(b))).max() < 1e-9 * np.abs(J).max()


def test_residual_is_angle_error_over_sigma_with_cos_elevation():
    # a direction at 60 deg elevation: an azimuth error d_az shows as d_az / sigma_az (the tangent
    # displacement cos(el) d_az is whitened by cos(el) sigma_az), an elevation error as d_el / sigma_el
    az, el = np.radians([40.0]), np.radians([60.0])
    C = np.eye(3)[None]
    meas = BaselineMeasurements.from_sigmas(az, el, np.radians([0.5]), np.radians([0.2]), C)
    model = BaselineDirectionModel(np.array([1.0, 0.0, 0.0]))
    for d_az, d_el in ((1e-4, 0.0), (0.0, 1e-4)):
        u = direction_enu(az + d_az, el + d_el)[0]
        # a body attitude that points body x along u
        x = u
        y = np.cross([0, 0, 1.0], x)
        y /= np.linalg.norm(y)
        R = np.column_stack([x, y, np.cross(x, y)])[None]
        r = model.residual(R, meas)[0]
        assert np.allclose(r, [d_az / np.radians(0.5), d_el / np.radians(0.2)], rtol=1e-3, atol=1e-6)


def test_gtsam_attitude_factor_matches_model_and_noise():
    n = 8
    b = np.array([0.15, 0.0, 0.0])
    model = BaselineDirectionModel(b)
    R, C = _rand_rot(n), _rand_rot(n)
    meas, *_ = _measurements(n, R, b, C, s_az=0.02, s_el=0.005)
    cov = meas.covariance_unit3()
    e_model = model.error_unit3(R, meas)
    r_model = model.residual(R, meas)
    J_model = model.jacobian(R, meas)
    for m in range(n):
        f = gtsam.AttitudeFactorPose3(X(0), gtsam.Unit3(meas.u_w[m]), gtsam.noiseModel.Gaussian.Covariance(cov[m]),
                                      gtsam.Unit3(b / np.linalg.norm(b)))
        pose = gtsam.Pose3(gtsam.Rot3(R[m]), np.zeros(3))
        assert np.allclose(f.evaluateError(pose), e_model[m], atol=1e-12)
        # same chi-square: the azimuth/elevation noise is expressed correctly in GTSAM's Unit3 basis
        v = gtsam.Values()
        v.insert(X(0), pose)
        assert f.error(v) == pytest.approx(0.5 * r_model[m] @ r_model[m], rel=1e-9)
        # same information (whitening bases differ by a 2x2 rotation): GTSAM's linearisation
        A = f.linearize(v).jacobian()[0][:, :3]
        assert np.allclose(A.T @ A, J_model[m].T @ J_model[m], atol=1e-6 * np.abs(J_model[m].T @ J_model[m]).max())


def test_phase_model_wrap_and_jacobian():
    n = 7
    b = np.array([0.5, -0.02, 0.01])
    model = CarrierPhaseModel(b)
    R = _rand_rot(n)
    los = direction_enu(rng.uniform(0, 2 * np.pi, n), rng.uniform(0.2, 1.4, n))
    z = model.predicted_cycles(R, los) + rng.normal(0, 0.05, n) + rng.integers(-5, 6, n)
    r = model.residual(R, los, z)
    assert np.all((r >= -0.5) & (r < 0.5))
    assert np.allclose(r, wrap_cycles(model.predicted_cycles(R, los) - z))
    J = model.jacobian(R, los)
    Jn = numjac(lambda x: model.residual(R @ exp_so3(x), los, z), np.zeros(3))
    assert np.allclose(J, Jn, atol=1e-6 * np.abs(J).max())


# --------------------------------------------------------------------------------------------- reader

def _cfg(**kw):
    return BaselineConfig(baseline_b_m=(0.5, 0.0, 0.0), **kw)


def test_reader_angles_and_default_sigma(tmp_path):
    p = tmp_path / "baseline.csv"
    pd.DataFrame({"t_s": [0.0, 0.2, 0.4], "azimuth_deg": [10.0, 11.0, 370.0 - 360.0], "elevation_deg": [0.0, 30.0, -5.0]}).to_csv(p, index=False)
    s, notes = read_baseline(p, _cfg())
    assert s.layout == "angles" and s.sigma_from_rule
    # the S4 rule: 0.1 deg / 0.5 m = 0.2 deg on each angle
    assert np.allclose(np.degrees(s.sigma_az_rad), 0.2) and np.allclose(np.degrees(s.sigma_el_rad), 0.2)
    assert np.allclose(np.sqrt(s.P_t[:, 0, 0]), np.radians(0.2) * np.cos(np.radians([0.0, 30.0, -5.0])))


def test_reader_vector_layout_covariance(tmp_path):
    p = tmp_path / "baseline.csv"
    d = np.array([[0.3, 0.4, 0.0], [0.0, 0.5, 0.1]])
    pd.DataFrame({"t_s": [1.0, 2.0], "de_m": d[:, 0], "dn_m": d[:, 1], "du_m": d[:, 2],
                  "sigma_de_m": 0.004, "sigma_dn_m": 0.004, "sigma_du_m": 0.004}).to_csv(p, index=False)
    s, _ = read_baseline(p, _cfg())
    assert s.layout == "vector"
    az, el = azimuth_elevation(d)
    assert np.allclose(s.az_rad, az) and np.allclose(s.el_rad, el)
    # isotropic 4 mm on a vector of length L: 4 mm / L rad in every tangent direction
    L = np.linalg.norm(d, axis=1)
    assert np.allclose(s.P_t, (0.004 / L)[:, None, None] ** 2 * np.eye(2))


def test_reader_rejects_bad_input_naming_line_and_field(tmp_path):
    p = tmp_path / "baseline.csv"
    pd.DataFrame({"t_s": [0.0, 0.2], "azimuth_deg": [10.0, 11.0], "elevation_deg": [0.0, 95.0]}).to_csv(p, index=False)
    with pytest.raises(DataError, match=r"baseline.csv, line 3, field 'elevation_deg': value 95.0 outside"):
        read_baseline(p, _cfg())
    pd.DataFrame({"t_s": [0.0, 0.2], "azimuth_deg": [10.0, 11.0], "elevation_deg": [0.0, 5.0],
                  "sigma_az_deg": [0.1, 0.0], "sigma_el_deg": [0.1, 0.1]}).to_csv(p, index=False)
    with pytest.raises(DataError, match=r"line 3, field 'sigma_az_deg': sigma must be positive"):
        read_baseline(p, _cfg())
    pd.DataFrame({"t_s": [0.0], "azimuth_deg": [10.0], "sigma_az_deg": [0.1]}).to_csv(p, index=False)
    with pytest.raises(DataError, match=r"missing required column"):
        read_baseline(p, _cfg())


def test_phase_reader_errors(tmp_path):
    (tmp_path / "baseline.csv").write_text("t_s,azimuth_deg,elevation_deg\n0.0,10,0\n")
    p = tmp_path / "baseline_phase.csv"
    p.write_text("t_s,sat,az_deg,el_deg,phase_cycles\n0.0,3,10,40,0.25\n0.0,3,11,41,0.3\n")
    cfg = _cfg(phase={"file": "baseline_phase.csv"})
    with pytest.raises(DataError, match=r"baseline_phase.csv, line 3, field 'sat': satellite 3 appears twice"):
        read_baseline(tmp_path / "baseline.csv", cfg)
    p.write_text("t_s,sat,az_deg,el_deg,phase_cycles\n1.0,3,10,40,0.25\n0.5,4,11,41,x\n")
    with pytest.raises(DataError, match=r"line 3, field 't_s': time goes backwards|line 3, field 'phase_cycles'"):
        read_baseline(tmp_path / "baseline.csv", cfg)
    p.write_text("t_s,sat,az_deg,el_deg,phase_cycles\n0.0,3,10,40,0.25\n0.0,4,11,41,0.3\n0.2,3,10,40,0.26\n")
    s, _ = read_baseline(tmp_path / "baseline.csv", cfg)
    assert len(s.phases) == 3 and list(s.phases.t_epoch_s) == [0.0, 0.2] and list(s.phases.epoch) == [0, 0, 1]


# ------------------------------------------------------------------------- roll about the baseline

def _prior_and_baseline_graph(b, K=5, prior_deg=10.0):
    """Keyframes with a loose pose prior each and one baseline factor each -- and nothing else."""
    model = BaselineDirectionModel(b)
    R = _rand_rot(K)
    C = np.repeat(np.eye(3)[None], K, axis=0)
    meas, *_ = _measurements(K, R, b, C, s_az=np.radians(0.2), s_el=np.radians(0.4), noise=0.0)
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    prior = gtsam.noiseModel.Diagonal.Sigmas(np.array([np.radians(prior_deg)] * 3 + [1.0] * 3))
    cov = meas.covariance_unit3()
    for i in range(K):
        pose = gtsam.Pose3(gtsam.Rot3(R[i]), np.zeros(3))
        v.insert(X(i), pose)
        g.add(gtsam.PriorFactorPose3(X(i), pose, prior))
        g.add(gtsam.AttitudeFactorPose3(X(i), gtsam.Unit3(meas.u_w[i]), gtsam.noiseModel.Gaussian.Covariance(cov[i]),
                                        gtsam.Unit3(model.unit_b)))
    return g, v, model


def test_roll_about_the_baseline_stays_at_its_prior_from_the_baseline_alone():
    # "nothing else": no IMU (no gravity through the accelerometers, no gyro linking epochs of
    # different baseline directions), no GNSS lever arm -- only the baseline and a prior
    from fgnav.solvers.marginals import QrMarginals

    b = np.array([0.5, 0.0, 0.0])
    g, v, model = _prior_and_baseline_graph(b)
    mg = QrMarginals(g, v)
    for i in range(5):
        P = mg.covariance(X(i))[:3, :3]
        about = model.unit_b @ P @ model.unit_b
        # exactly the prior: the baseline factor's Jacobian annihilates the baseline axis
        assert np.sqrt(about) == pytest.approx(np.radians(10.0), rel=1e-9)
        # the two other axes are determined by the baseline (0.2/0.4 deg here, far below the 10 deg prior)
        w, _ = np.linalg.eigh(P)
        assert np.sqrt(w[:2]).max() < np.radians(0.5)


@pytest.fixture(scope="module")
def cart_start(tmp_path_factory):
    """The first 140 s of the S4 track (60 s standstill, then the first straight run), error-free sensors,
    GNSS antenna at the IMU."""
    from fgnav.sim import simulate

    return simulate("dual-antenna-s4", tmp_path_factory.mktemp("s4") / "ds", seed=3, duration_s=140.0,
                    lever_arm_b_m=(0.0, 0.0, 0.0), imu_errors=False, gnss={"errors": False}, baseline={"errors": False})


def _with_accelerometers(rec, informative: bool):
    """The recording with its accelerometer model left as it is, or made uninformative (huge noise and bias prior)."""
    if informative:
        return rec
    noise = rec.config.imu.noise.model_copy(update={"accel_vrw_mps_per_sqrt_h": 0.24e4, "accel_bias_initial_sigma_mps2": 1e3})
    cfg = rec.config.model_copy(update={"imu": rec.config.imu.model_copy(update={"noise": noise})})
    return type(rec)(cfg, rec.frame, rec.imu, rec.gnss, rec.truth, streams=rec.streams, source=rec.source)


@pytest.mark.slow
def test_roll_about_the_baseline_with_uninformative_accelerometers(cart_start):
    # with the IMU in the graph, "nothing else" means: accelerometers that tell nothing of gravity (noise
    # and bias prior 1e4 and 5e4 times the MEMS figures), no lever arm (the GNSS antenna at the IMU: a
    # rolled lever arm would move it), no turn (the baseline keeps its direction in w, so the gyro cannot
    # trade roll for another axis), gyros that cannot see the Earth rate (100 deg/h bias prior), and
    # error-free data: at a noisy estimate the linearised IMU factors see roll through the estimated
    # rotations and velocity changes between keyframes (a linearisation artefact, see the docs)
    from fgnav.io.dataset import read_dataset
    from fgnav.options import RunOptions
    from fgnav.pipeline import run

    rec = read_dataset(cart_start)
    prior = RunOptions().init.prior_attitude_deg
    sig = {}
    for informative in (True, False):
        sol, summary = run(_with_accelerometers(rec, informative), None, RunOptions(progress=False))
        b = np.array(rec.config.baseline.baseline_b_m) / np.linalg.norm(rec.config.baseline.baseline_b_m)
        sig[informative] = np.degrees(np.sqrt(np.einsum("i,kij,j->k", b, sol.P_pose[:, :3, :3], b)))
        assert any("rotation about the baseline itself is unobservable" in d for d in summary["diagnostics"])
    # gravity determines the roll to better than the accelerometer bias prior allows (0.02 m/s^2 / g = 0.12 deg)
    assert sig[True].max() < 0.12
    # without it the marginal stays at the prior (at the first keyframe, where the prior sits; later ones add
    # the gyro's drift); what is left is the Earth rate seen by gyros with a 100 deg/h bias prior:
    # information ratio (15 deg/h / 100 deg/h)^2 x (prior in rad)^2 < 1e-3
    assert abs(sig[False][0] / prior - 1.0) < 1e-3
    assert np.all(sig[False] / prior > 1.0 - 1e-3)
