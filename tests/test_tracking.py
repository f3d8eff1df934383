"""S3 target tracking: models (Jacobians against numerical derivatives), pixel -> ground plane, readers,
and the smoother against the EKF on the target-s3 preset."""
from __future__ import annotations

import numpy as np
import pytest

from fgnav.errors import DataError
from fgnav.sim import runner
from fgnav.sim.target_s3 import TargetCase, TargetS3
from fgnav.tracking.data import read_lidar_detections
from fgnav.tracking.ground import GroundHomography, PlaneBackProjector
from fgnav.tracking.models import CTRVModel, CVModel, LidarMeasurementModel
from fgnav.tracking.smoother import TargetSmoother
from fgnav.tracking.track import read_tracking, track_errors, track_target
from fgnav.vision.camera import CameraConfig, CameraModel, camera_axes_tilted


def _num_jac(f, x, h=1e-6):
    x = np.asarray(x, float)
    return np.column_stack([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(len(x))])


@pytest.mark.parametrize("w", [0.4, 0.0, 1e-8])
def test_ctrv_jacobian_matches_numerical(w):
    m = CTRVModel()
    x = np.array([1.0, 2.0, 0.7, 0.3, w])
    # step 1e-5: the closed form v / w (sin(psi + w dt) - sin psi) loses digits for tiny w, so a smaller
    # numerical step would measure round-off rather than the derivative
    assert np.allclose(m.F(x, 0.05), _num_jac(lambda y: m.predict(y, 0.05), x, h=1e-5), atol=1e-8)
    assert np.allclose(m.dvelocity(x), _num_jac(m.velocity, x), atol=1e-8)
    Q = m.Q(x, 0.05)
    assert np.allclose(Q, Q.T) and np.all(np.linalg.eigvalsh(Q) > 0)


def test_cv_process_noise_is_the_exact_white_acceleration_discretisation():
    m = CVModel(q_accel=0.3)
    Q1, Q2 = m.Q(None, 0.02), m.Q(None, 0.03)
    F2 = m.F(None, 0.03)
    # two steps compose into one: Q(dt1 + dt2) = F(dt2) Q(dt1) F(dt2)^T + Q(dt2)
    assert np.allclose(m.Q(None, 0.05), F2 @ Q1 @ F2.T + Q2)


def test_lidar_measurement_jacobians_match_numerical():
    lm = LidarMeasurementModel()
    lpos, vl, psi = np.array([0.4, 0.1]), np.array([0.2, -0.1]), 0.3
    p, v = np.array([3.0, 1.0]), np.array([0.5, 0.2])
    Jp, Jv = lm.jacobians(p, v, lpos, psi, vl)
    assert np.allclose(Jp, _num_jac(lambda y: lm.predict(y, v, lpos, psi, vl), p), atol=1e-7)
    assert np.allclose(Jv, _num_jac(lambda y: lm.predict(p, y, lpos, psi, vl), v), atol=1e-7)


def test_ctrv_prediction_matches_the_simulated_arc():
    case = TargetCase(2, "arc", 0.0, 10.0, (2.0, -0.5), (0.25, 0.0), 0.3)
    t = np.array([0.0, 0.7])
    p, v = case.state(t)
    m = CTRVModel()
    x0 = np.array([p[0, 0], p[0, 1], np.hypot(*v[0]), np.arctan2(v[0, 1], v[0, 0]), 0.3])
    x1 = m.predict(x0, 0.7)
    assert np.allclose(x1[:2], p[1], atol=1e-12) and np.isclose(x1[3], np.arctan2(v[1, 1], v[1, 0]))


def _camera(distorted=True):
    R = camera_axes_tilted(25.0)
    return CameraModel.from_config(CameraConfig.model_validate({
        "image_size_px": [640, 480], "intrinsics": {"fx_px": 500, "fy_px": 500, "cx_px": 320, "cy_px": 240},
        "distortion": {"model": "radtan", "coefficients": [-0.05, 0.01, 0.0, 0.0] if distorted else [0, 0, 0, 0]},
        "extrinsics": {"axes": R.tolist(), "t_bc_m": [0.3, 0.0, 1.0]}}))


def test_ground_back_projection_inverts_the_projection_and_its_covariance_matches_monte_carlo():
    cam = _camera()
    bp = PlaneBackProjector(cam, 0.05)
    g = np.array([[2.5, -0.8], [3.5, 0.6], [1.8, 0.2]])
    uv = cam.project(cam.body_to_camera(np.column_stack([g, np.full(3, 0.05)])))
    p, C = bp.with_covariance(uv, 1.0)
    assert np.allclose(p, g, atol=1e-6)
    rng = np.random.default_rng(0)
    samples = np.array([bp.to_ground(uv + rng.normal(0, 1.0, uv.shape)) for _ in range(4000)])
    C_mc = np.array([np.cov(samples[:, i].T) for i in range(3)])
    # linear propagation of a 1 px pixel noise: within 10 % of the sample covariance of 4000 draws (whose
    # own relative standard error is about sqrt(2/4000) = 2 %), the rest being the mapping's curvature
    assert np.allclose(C, C_mc, rtol=0.1, atol=1e-8)
    # the S3 way: a homography from four known ground points gives the same mapping
    H = GroundHomography(cam.project(cam.body_to_camera(np.array([[1.5, -1, 0.05], [1.5, 1, 0.05], [4, -1.5, 0.05], [4, 1.5, 0.05]]))),
                         [[1.5, -1], [1.5, 1], [4, -1.5], [4, 1.5]], camera=cam)
    assert np.allclose(H.to_ground(uv), g, atol=1e-6)


def test_lidar_detections_reader_names_line_and_field(tmp_path):
    f = tmp_path / "lid.csv"
    f.write_text("t_s,target_id,range_m,bearing_rad\n0.0,1,2.0,0.1\n0.1,1,2.0,35.0\n")
    with pytest.raises(DataError, match=r"line 3, field 'bearing_rad'.*radians"):
        read_lidar_detections(f)
    f.write_text("t_s,target_id,range_m,bearing_rad\n0.0,1,2.0,0.1\n0.0,1,2.1,0.1\n")
    with pytest.raises(DataError, match=r"line 3.*duplicated"):
        read_lidar_detections(f)


@pytest.fixture(scope="module")
def s3(tmp_path_factory):
    folder = tmp_path_factory.mktemp("s3")
    runner.write(runner.run(TargetS3(), seed=1), folder)
    return read_tracking(folder)


@pytest.mark.slow
def test_smoother_beats_the_ekf_and_is_consistent(s3):
    for tid, model in ((1, "cv"), (2, "ctrv")):
        sm, ekf = track_target(s3, tid, model)
        es, _, _ = track_errors(sm, s3.truth.of(tid), s3.rig)
        ee, _, _ = track_errors(ekf, s3.truth.of(tid), s3.rig)
        # the smoother uses every measurement for every epoch, the filter only the past ones
        assert es["rms_pos_m"] < ee["rms_pos_m"], (tid, es, ee)
        # within its own 3 sigma at 99.7 % of epochs if consistent; errors are correlated over the track, so
        # require 95 %
        assert es["within_3sigma"] > 0.95, es
        assert sm.P is not None and np.all(np.linalg.eigvalsh(sm.P[:, :2, :2]) > 0)


def test_smoother_jacobians_of_linearised_factors(s3):
    m = s3.measurements(2)
    sm = TargetSmoother(CTRVModel(), m)
    rng = np.random.default_rng(2)
    X = np.column_stack([np.interp(m.t_s, s3.truth.of(2).t_s, s3.truth.of(2).values["e_m"]),
                         np.interp(m.t_s, s3.truth.of(2).t_s, s3.truth.of(2).values["n_m"]),
                         np.full(m.K, 0.25), rng.uniform(-3, 3, m.K), np.full(m.K, 0.3)])
    r, J, rows = sm.lidar_residuals(X)
    i = 5
    k = int(m.lid_k[i])

    def ri(x):
        Y = X.copy()
        Y[k] = x
        return sm.lidar_residuals(Y)[0][i]

    assert np.allclose(J[i], _num_jac(ri, X[k]), atol=1e-6)


def test_ctrv_process_noise_equals_van_loan():
    from scipy.linalg import expm

    m = CTRVModel(q_accel=0.2, q_yaw=0.1, jitter=0.0)
    x = np.array([0.0, 0.0, 0.8, 0.4, 0.3])
    dt = 0.3
    e, n, v, psi, w = x
    A = np.zeros((5, 5))
    A[0, 2], A[1, 2], A[0, 3], A[1, 3], A[3, 4] = np.cos(psi), np.sin(psi), -v * np.sin(psi), v * np.cos(psi), 1.0
    Qc = np.diag([0, 0, 0.2, 0, 0.1])
    M = np.zeros((10, 10))
    M[:5, :5], M[:5, 5:], M[5:, 5:] = -A * dt, Qc * dt, A.T * dt
    E = expm(M)
    assert np.allclose(m.Q(x, dt), E[5:, 5:].T @ E[:5, 5:], atol=1e-14)


def test_moving_rig_lidar_velocity_gives_the_true_range_rate():
    """A rig driving a curve (fgnav trajectory table) and a target standing still: the range rate the model
    predicts with the lidar velocity of ``prepare`` equals the time derivative of the true range."""
    import pandas as pd

    from fgnav.tracking.data import Detections, Rig, rot2
    from fgnav.tracking.measurements import prepare

    t = np.linspace(0.0, 10.0, 1001)
    yaw = 0.1 * t  # CCW from east
    v = 2.0
    e = v / 0.1 * np.sin(yaw)
    n = v / 0.1 * (1 - np.cos(yaw))
    traj = pd.DataFrame({"t_s": t, "e_m": e, "n_m": n, "ve_mps": v * np.cos(yaw), "vn_mps": v * np.sin(yaw),
                         "heading_deg": np.mod(90.0 - np.degrees(yaw), 360.0)})
    rig = Rig.from_trajectory(traj)
    lb = np.array([1.2, 0.4])
    target = np.array([15.0, 8.0])
    tl = np.arange(1.0, 9.0, 0.5)
    pr, ya, _, _ = rig.at(tl)
    l_w = pr + np.einsum("nij,j->ni", rot2(ya), lb)
    r = np.linalg.norm(target - l_w, axis=1)
    det = Detections(tl, np.ones(len(tl), int), {"range_m": r, "bearing_rad": np.zeros(len(tl)), "range_rate_mps": np.zeros(len(tl))})
    m = prepare(None, det, rig, None, 1.0, lb, 0.0, (0.02, 0.004, 0.1))
    lm = LidarMeasurementModel()
    rr = np.array([lm.predict(target, np.zeros(2), m.lid_l_w[i], m.lid_psi[i], m.lid_vl_w[i])[2] for i in range(len(tl))])
    h = 1e-3
    pr2, ya2, _, _ = rig.at(tl + h)
    pr1, ya1, _, _ = rig.at(tl - h)
    r2 = np.linalg.norm(target - pr2 - np.einsum("nij,j->ni", rot2(ya2), lb), axis=1)
    r1 = np.linalg.norm(target - pr1 - np.einsum("nij,j->ni", rot2(ya1), lb), axis=1)
    # linear interpolation of the 10 ms trajectory table limits the agreement to about a millimetre per second
    assert np.allclose(rr, (r2 - r1) / (2 * h), atol=2e-3)
