"""A second IMU on the vehicle (docs/multi-imu.md): its simulated data against GTSAM and the truth, the
reader's errors on a bad second-IMU file, the rigid-body constraint's consistency, an error-free
two-IMU run against the truth, the refusals (online mode, the Kalman baselines)."""
import shutil

import gtsam
import numpy as np
import pandas as pd
import pytest
import yaml

from fgnav.earth import LocalFrame
from fgnav.errors import ConfigError, DataError
from fgnav.io.dataset import read_dataset, read_truth
from fgnav.options import RunOptions
from fgnav.pipeline import run
from fgnav.sim import PRESETS, simulate
from fgnav.sim.second_imu import ideal_second_imu, second_body_truth
from fgnav.sim.trajectory import Trajectory
from fgnav.transform import euler_to_R_nb, log_so3

LEVER = (-1.2, 0.4, 0.3)
ROT = (2.0, -3.0, 90.0)


def _R_ab(rot_deg=ROT):
    from scipy.spatial.transform import Rotation
    return Rotation.from_euler("ZYX", [rot_deg[2], rot_deg[1], rot_deg[0]], degrees=True).as_matrix()


# --- the simulated second IMU -----------------------------------------------------------------------------

def _truth_state(frame, truth, k):
    """``(R_wb, p_w, v_w)`` of a :class:`fgnav.recording.Truth` at row ``k``."""
    R_wn = frame.R_wn(truth.lat_deg[k], truth.lon_deg[k])
    R_wb = R_wn @ euler_to_R_nb(truth.rph_deg[k, 0], truth.rph_deg[k, 1], truth.rph_deg[k, 2])
    return R_wb, frame.geodetic_to_w(truth.lat_deg[k], truth.lon_deg[k], truth.h_m[k]), R_wn @ truth.vel_enu_mps[k]


@pytest.mark.slow
def test_second_imu_samples_carry_its_truth_through_gtsam():
    """The second IMU's error-free samples, preintegrated by GTSAM over 1 s from its true state, reach its
    true state 1 s later (:func:`second_body_truth`, from the trajectory's kinematics, not from the
    samples): the lever-arm terms (angular acceleration, centripetal) and the mounting rotation are
    right.  Bound: GTSAM's first-order integration error as in ``tests/test_sim.py`` (``_gtsam_check``);
    dropping the angular-acceleration term alone costs ``|alpha| |r|`` over a junction turn, 49 times
    the bound.  (The gravity difference between the two points, 5e-6 m/s^2 for 1.3 m, is below what
    1 s shows.)"""
    sc = PRESETS["car-s1"]
    route = sc.route()
    traj = Trajectory(route.profile, sc.origin_lat_deg, sc.origin_lon_deg, sc.origin_h_m, sc.vehicle, t_end_s=3600.0)
    frame = LocalFrame(sc.origin_lat_deg, sc.origin_lon_deg, sc.origin_h_m)
    sharp = [r for r in route.profile.segment_table() if abs(r["dcourse_deg"]) >= 60][:3]
    t0 = np.concatenate([np.arange(np.floor(r["t0_s"]), np.ceil(r["t1_s"]), 2.0) for r in sharp] + [np.array([700.0, 1500.0])])
    rate, W = 200.0, frame.omega_ie_w
    dt = 1.0 / rate
    R_ab = _R_ab()
    worst_p = worst_v = worst_r = 0.0
    for ti in t0:
        ts = ti + np.arange(1, int(rate) + 1) * dt
        gyro, accel = ideal_second_imu(traj, frame, ts, dt, LEVER, R_ab)
        tr = second_body_truth(traj, frame, np.array([ti, ti + 1.0]), LEVER, R_ab)
        (Ri, pi, vi), (Rj, pj, vj) = _truth_state(frame, tr, 0), _truth_state(frame, tr, 1)
        params = gtsam.PreintegrationParams(frame.gravity_w(0.5 * (pi + pj)) + np.cross(W, np.cross(W, pi)))
        for setter in (params.setAccelerometerCovariance, params.setGyroscopeCovariance, params.setIntegrationCovariance):
            setter(1e-12 * np.eye(3))
        params.setOmegaCoriolis(W)
        pim = gtsam.PreintegratedImuMeasurements(params, gtsam.imuBias.ConstantBias())
        for w, f in zip(gyro, accel, strict=True):
            pim.integrateMeasurement(f + 0.5 * np.cross(w, f) * dt, w, dt)  # fgnav's rotation term (fgnav.sensors.imu)
        pred = pim.predict(gtsam.NavState(gtsam.Rot3(Ri), pi, vi), gtsam.imuBias.ConstantBias())
        c = 0.5 * np.linalg.norm(np.cross(gyro, accel), axis=1) * dt**2
        bound_v, bound_p = 1e-3 + c.sum(), 1e-3 + (c * (1.0 - np.arange(1, len(c) + 1) * dt)).sum()
        worst_p = max(worst_p, np.linalg.norm(pred.position() - pj) / bound_p)
        worst_v = max(worst_v, np.linalg.norm(pred.velocity() - vj) / bound_v)
        worst_r = max(worst_r, np.linalg.norm(log_so3(pred.attitude().matrix().T @ Rj)) / 1e-6)
    assert worst_p < 1 and worst_v < 1 and worst_r < 1, (worst_p, worst_v, worst_r)


# --- a small dataset with a second IMU --------------------------------------------------------------------

@pytest.fixture(scope="module")
def two_imu_set(tmp_path_factory):
    base = tmp_path_factory.mktemp("twoimu")
    return simulate("car-s1", base / "ds", seed=3, duration_s=120.0, second_imu="rear",
                    second_imu_lever_arm_b_m=list(LEVER), second_imu_rotation_b_deg=list(ROT))


def _copy(src, dst, edit_yaml=None):
    shutil.copytree(src, dst)
    if edit_yaml is not None:
        cfg = yaml.safe_load((dst / "dataset.yaml").read_text())
        edit_yaml(cfg)
        (dst / "dataset.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    return dst


def test_second_imu_is_read_in_its_own_axes(two_imu_set):
    rec = read_dataset(two_imu_set)
    sec = rec.streams["second_imu"]
    assert rec.config.second_imu.name == "rear" and len(sec.t_s) == len(rec.imu.t_s)
    np.testing.assert_allclose(rec.config.second_imu.R_ab, _R_ab(), atol=1e-12)
    # at rest (the first stop) both read gravity, the second in its own axes: R_ab^T of the primary's; the
    # mounting's roll 2 and pitch -3 deg tilt it by 0.34 and 0.51 m/s^2, the tolerance is 5 sigma of the
    # difference of two turn-on accelerometer biases (0.02 m/s^2 per axis each, dataset.yaml)
    still = rec.imu.t_s < 20.0
    f_a, f_b = rec.imu.accel_mps2[still].mean(axis=0), sec.accel_mps2[still].mean(axis=0)
    np.testing.assert_allclose(f_b, _R_ab().T @ f_a, atol=5 * np.sqrt(2) * 0.02)
    assert np.linalg.norm(f_b - f_a) > 0.3  # the tilt is there to see


def _rewrite_imu(folder, edit):
    path = folder / "imu_rear.csv"
    lines = path.read_text().split("\n")
    edit(lines)
    path.write_text("\n".join(lines))
    return path


def test_second_imu_file_missing_column_names_file_and_field(two_imu_set, tmp_path):
    ds = _copy(two_imu_set, tmp_path / "ds")
    _rewrite_imu(ds, lambda lines: lines.__setitem__(0, lines[0].replace("wz_radps", "wz_degps")))
    with pytest.raises(DataError) as exc:
        read_dataset(ds)
    assert exc.value.path.endswith("imu_rear.csv") and "wz_radps" in str(exc.value)


def test_second_imu_time_backwards_names_file_line_and_field(two_imu_set, tmp_path):
    ds = _copy(two_imu_set, tmp_path / "ds")

    def swap(lines):  # data lines 501 and 502 (file lines 502, 503) exchanged
        lines[501], lines[502] = lines[502], lines[501]
    _rewrite_imu(ds, swap)
    with pytest.raises(DataError) as exc:
        read_dataset(ds)
    assert exc.value.path.endswith("imu_rear.csv") and exc.value.line == 503 and exc.value.field == "t_s"
    assert "backwards" in str(exc.value)


def test_second_imu_gyro_in_degrees_is_refused_naming_the_file(two_imu_set, tmp_path):
    ds = _copy(two_imu_set, tmp_path / "ds")
    tab = pd.read_csv(ds / "imu_rear.csv")
    for c in ("wx_radps", "wy_radps", "wz_radps"):
        tab[c] = np.degrees(tab[c])
    tab.to_csv(ds / "imu_rear.csv", index=False)
    with pytest.raises(DataError) as exc:
        read_dataset(ds)
    assert exc.value.path.endswith("imu_rear.csv") and "deg/s" in str(exc.value)


def test_second_imu_config_errors(two_imu_set, tmp_path):
    ds = _copy(two_imu_set, tmp_path / "a", lambda c: c["second_imu"].update(lever_arm_m=[0, 0, 0]))
    with pytest.raises(ConfigError, match="second_imu.lever_arm_m"):
        read_dataset(ds)
    ds = _copy(two_imu_set, tmp_path / "b", lambda c: c["second_imu"].update(axes="FLD"))
    with pytest.raises(ConfigError, match="second_imu.axes"):
        read_dataset(ds)
    ds = _copy(two_imu_set, tmp_path / "c", lambda c: c["second_imu"].update(file="imu_none.csv"))
    with pytest.raises(DataError) as exc:
        read_dataset(ds)
    assert exc.value.path.endswith("imu_none.csv")


def test_second_imu_shorter_than_the_primary_is_refused(two_imu_set, tmp_path):
    from fgnav.graph.problem import Problem

    ds = _copy(two_imu_set, tmp_path / "ds")
    _rewrite_imu(ds, lambda lines: lines.__delitem__(slice(1, 1001)))  # its first 10 s (100 Hz) missing
    with pytest.raises(DataError) as exc:
        Problem(read_dataset(ds), RunOptions())
    assert exc.value.path.endswith("imu_rear.csv") and exc.value.field == "t_s" and "span" in str(exc.value)


def test_second_imu_refused_online_and_by_the_kalman_baselines(two_imu_set):
    from fgnav.kalman.problem_view import unsupported_sensors
    from fgnav.second_imu import online_recording

    rec = read_dataset(two_imu_set)
    with pytest.raises(ConfigError, match="offline only"):
        run(rec, options=RunOptions(mode="online"))
    assert "second_imu" not in online_recording(rec, RunOptions(mode="online", without=["second_imu"])).streams
    assert unsupported_sensors(rec, RunOptions()) == ["second_imu"]
    assert unsupported_sensors(rec, RunOptions(without=["second_imu"])) == []


# --- the rigid body in the solved graph ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """car-s1 over 600 s (the route at its nominal pace: shorter runs compress the junction turns beyond
    what a 50-100 Hz preintegration follows, fgnav.sim.runner) with both IMUs' errors, at the demo's 50 Hz."""
    from fgnav.graph.problem import Problem
    from fgnav.solvers.batch import smooth

    ds = simulate("car-s1", tmp_path_factory.mktemp("solved") / "ds", seed=11, duration_s=600.0, imu_rate_hz=50.0,
                  second_imu="rear", second_imu_lever_arm_b_m=list(LEVER), second_imu_rotation_b_deg=list(ROT))
    problem = Problem(read_dataset(ds), RunOptions())
    sol = smooth(problem)
    return problem, sol


@pytest.mark.slow
def test_rigid_constraint_holds_within_its_sigma(solved):
    """The second body's estimated pose is the primary's composed with the declared mounting, ``X(i) T_ab``,
    within the rigid factor's sigma at every keyframe (a wrong direction of ``T_ab`` in the factor, or
    a second IMU preintegrated in the wrong axes, moves it by the lever arm or the 90 deg yaw)."""
    from gtsam.symbol_shorthand import X

    from fgnav.graph.second_imu_block import Y

    problem, _ = solved
    values, blk = problem.solved_values, problem.block("second_imu")
    cfg = blk.cfg
    sig = np.array([np.radians(cfg.mounting_sigma_deg)] * 3 + [cfg.mounting_sigma_m] * 3)
    T_ab = gtsam.Pose3(gtsam.Rot3(_R_ab()), np.array(LEVER))
    z = np.array([gtsam.Pose3.Logmap(values.atPose3(X(i)).compose(T_ab).between(values.atPose3(Y(i)))) / sig
                  for i in range(problem.K)])
    assert np.abs(z).max() < 3.0, np.abs(z).max(axis=0)


@pytest.mark.slow
def test_velocities_agree_through_the_lever_arm(solved):
    """Without a velocity factor, the second body's velocity is the primary's carried through the lever arm,
    ``v_b = v_a + R_wa ((omega_ib - omega_ie) x r)``, within the second body's velocity sigma: the poses
    tied at every keyframe tie the velocities through each body's preintegrated increments
    (docs/multi-imu.md).  ``omega_ib`` at the keyframe: the mean of the primary's two samples either side
    of it (one sample alone is the rate half a sample earlier), less its bias."""
    from gtsam.symbol_shorthand import V, X

    from fgnav.graph.second_imu_block import U

    problem, sol = solved
    values, imu = problem.solved_values, problem.imu
    r = np.array(LEVER)
    k = np.clip(np.searchsorted(imu.t_s, problem.t_kf, side="left"), 0, len(imu.t_s) - 2)
    gyro = 0.5 * (imu.gyro_radps[k] + imu.gyro_radps[k + 1])
    tab = sol.tables["trajectory_rear"]
    sig = tab[["sigma_ve_mps", "sigma_vn_mps", "sigma_vu_mps"]].to_numpy()
    d = []
    for i in range(problem.K):
        R_wa = values.atPose3(X(i)).rotation().matrix()
        w_eb = gyro[i] - values.atConstantBias(problem.bias_key_of_kf(i)).gyroscope() - R_wa.T @ problem.frame.omega_ie_w
        d.append(values.atVector(U(i)) - values.atVector(V(i)) - R_wa @ np.cross(w_eb, r))
    z = np.array(d) / sig  # working-frame axes are ENU at the origin: within 10 km, 2e-3 rad of the local ones
    assert np.mean(np.abs(z) > 3.0) < 0.01 and np.sqrt(np.mean(z**2)) < 1.0, (np.abs(z).max(), np.sqrt(np.mean(z**2)))


@pytest.mark.slow
def test_error_free_two_imus_reproduce_the_truth(tmp_path):
    """Error-free IMUs and GNSS (no odometer, no non-holonomic constraint: their own error models stay on):
    both bodies' estimates against their truths (the second's from the trajectory's kinematics,
    :func:`second_body_truth`) with a NEES far below the 1 of errors at the declared noise -- a lever arm
    or a mounting applied the wrong way round, or the second IMU integrated in the wrong axes, gives
    errors of the lever arm's size (1.3 m) or of the mounting (90 deg)."""
    from fgnav.evaluate import evaluate

    ds = simulate("car-s1", tmp_path / "ds", seed=5, duration_s=600.0, imu_errors=False, gnss={"errors": False},
                  second_imu="rear", second_imu_lever_arm_b_m=list(LEVER), second_imu_rotation_b_deg=list(ROT))
    run(ds, out_dir=tmp_path / "out", options=RunOptions(without=["odometer", "nhc"], progress=False))
    for traj, truth in (("trajectory.csv", "truth.csv"), ("trajectory_rear.csv", "truth_rear.csv")):
        m, _ = evaluate(pd.read_csv(tmp_path / "out" / traj), read_truth(ds / truth))
        for group in ("position", "velocity", "attitude"):
            assert m[f"anees_{group}"] < 0.01, (traj, group, m[f"anees_{group}"])


def test_outputs_name_both_bodies(two_imu_set, tmp_path):
    _, summary = run(two_imu_set, out_dir=tmp_path / "out", options=RunOptions(progress=False))
    assert summary["bodies"]["rear"]["trajectory"] == "trajectory_rear.csv"
    assert summary["bodies"]["primary"]["imu_file"] == "imu.csv"
    a = pd.read_csv(tmp_path / "out" / "trajectory.csv")
    b = pd.read_csv(tmp_path / "out" / "trajectory_rear.csv")
    assert list(a.columns) == list(b.columns) and len(a) == len(b) and np.isfinite(b["sigma_heading_deg"]).all()
    bias = pd.read_csv(tmp_path / "out" / "imu_bias_rear.csv")
    assert list(bias.columns) == list(pd.read_csv(tmp_path / "out" / "imu_bias.csv").columns)
    assert summary["factors"]["rigid_body"] == len(a)


def test_initialisation_is_the_primary_alone(two_imu_set):
    """The initial guess of the primary's states is the one-IMU one, to the last bit: the second IMU enters
    the whole problem only (docs/multi-imu.md, Initialisation)."""
    from gtsam.symbol_shorthand import B, V, X

    from fgnav.graph.problem import Problem
    from fgnav.solvers.batch import levenberg_marquardt

    rec = read_dataset(two_imu_set)
    out = []
    for without in (["second_imu"], []):
        p = Problem(rec, RunOptions(without=without))
        v = p.initializer().run(lambda g, vals, p=p: levenberg_marquardt(p, g, vals, p.opt.solver)[0])
        out.append((p, v))
    (p1, v1), (p2, v2) = out
    assert p1.K == p2.K and p2.block("second_imu") is not None
    for i in range(p1.K):
        assert v1.atPose3(X(i)).equals(v2.atPose3(X(i)), 0.0) and np.array_equal(v1.atVector(V(i)), v2.atVector(V(i)))
    for j in range(p1.J):
        assert np.array_equal(v1.atConstantBias(B(j)).vector(), v2.atConstantBias(B(j)).vector())
