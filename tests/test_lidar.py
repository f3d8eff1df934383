"""Lidar: CARMEN reader, relations metric, 2-D/3-D registration (Jacobians, information, degeneracy),
deskewing, scan index reader, the planar pose graph on the Radish ACES recording."""
from __future__ import annotations

import numpy as np
import pytest
from helpers import SHARED

from fgnav.errors import DataError
from fgnav.lidar.carmen import read_carmen
from fgnav.lidar.odometry import LidarOdometry2D, LidarOdometryOptions, between2, deskew
from fgnav.lidar.planar_graph import PlanarPoseGraph
from fgnav.lidar.registration import (
    RegistrationOptions,
    _compose2,
    _pose2_exp,
    jacobian_2d,
    jacobian_3d,
    register_2d,
    register_3d,
    residuals_2d,
    residuals_3d,
)
from fgnav.lidar.relations import Relations, read_relations, relative_errors
from fgnav.lidar.scans import load_points, read_scans
from fgnav.transform import exp_so3

ACES = SHARED / "radish-aces-2dlidar"
needs_aces = pytest.mark.skipif(not (ACES / "aces.clf.bz2").exists(),
                                reason=f"real recording radish-aces-2dlidar not found at {ACES} (set FGNAV_SHARED_DATA)")


# ------------------------------------------------------------------ synthetic 2-D scenes
def _ray_scan(walls, pose, n=360, sigma=0.0, rng=None, max_range=30.0):
    """Ranges of a 2-D scanner at ``pose`` (x, y, theta) against segments ``walls`` -> points (laser frame)."""
    ang = np.linspace(-np.pi, np.pi, n, endpoint=False)
    c, s = np.cos(pose[2] + ang), np.sin(pose[2] + ang)
    best = np.full(n, np.inf)
    for (x1, y1), (x2, y2) in walls:
        ex, ey = x2 - x1, y2 - y1
        den = c * ey - s * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((x1 - pose[0]) * ey - (y1 - pose[1]) * ex) / den
            u = ((x1 - pose[0]) * s - (y1 - pose[1]) * c) / den
        hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        best = np.where(hit & (t < best), t, best)
    ok = best < max_range
    r = best[ok] + (rng.normal(0, sigma, ok.sum()) if sigma else 0.0)
    return np.column_stack([r * np.cos(ang[ok]), r * np.sin(ang[ok])])


ROOM = [((0, 0), (10, 0)), ((10, 0), (10, 6)), ((10, 6), (4, 6)), ((4, 6), (4, 4)), ((4, 4), (0, 4)), ((0, 4), (0, 0)),
        ((7, 2), (8, 2)), ((8, 2), (8, 3)), ((8, 3), (7, 3)), ((7, 3), (7, 2))]
CORRIDOR = [((-50, -1.5), (50, -1.5)), ((-50, 1.5), (50, 1.5))]


def test_registration_jacobians_match_numerical_derivatives():
    rng = np.random.default_rng(1)
    q, p = rng.normal(size=(20, 2)), rng.normal(size=(20, 2))
    n = rng.normal(size=(20, 2))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    T = np.array([0.3, -0.2, 0.7])
    J = jacobian_2d(T, q, n)
    h = 1e-6
    Jn = np.column_stack([(residuals_2d(_compose2(T, _pose2_exp(h * e)), q, p, n)
                           - residuals_2d(_compose2(T, _pose2_exp(-h * e)), q, p, n)) / (2 * h) for e in np.eye(3)])
    assert np.allclose(J, Jn, atol=1e-7)
    q3, p3, n3 = rng.normal(size=(20, 3)), rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    n3 /= np.linalg.norm(n3, axis=1, keepdims=True)
    T3 = np.eye(4)
    T3[:3, :3], T3[:3, 3] = exp_so3([0.1, -0.3, 0.5]), [1.0, 2.0, -0.5]

    def moved(xi):
        D = np.eye(4)
        D[:3, :3], D[:3, 3] = exp_so3(xi[:3]), xi[3:]  # first order in the translation is enough here
        return T3 @ D

    J3 = jacobian_3d(T3, q3, n3)
    J3n = np.column_stack([(residuals_3d(moved(h * e), q3, p3, n3) - residuals_3d(moved(-h * e), q3, p3, n3)) / (2 * h)
                           for e in np.eye(6)])
    assert np.allclose(J3, J3n, atol=1e-6)


def test_2d_registration_recovers_motion_and_its_covariance_is_consistent():
    """Monte Carlo over range noise: errors against the true motion, normalised by the registration's own
    information, average about 3 per scan (chi-square, 3 dof)."""
    rng = np.random.default_rng(2)
    pose_a, pose_b = np.array([2.0, 1.5, 0.1]), np.array([2.6, 1.8, 0.25])
    true = between2(pose_a, pose_b)
    nees = []
    for _ in range(40):
        a = _ray_scan(ROOM, pose_a, sigma=0.01, rng=rng)
        b = _ray_scan(ROOM, pose_b, sigma=0.01, rng=rng)
        r = register_2d(b, a, T0=true + [0.05, -0.05, 0.02], opt=RegistrationOptions(sigma_floor_m=0.001))
        assert r.converged and not r.is_degenerate
        e = between2(true, r.T)
        nees.append(e @ r.information @ e)
    from scipy import stats

    lo, hi = stats.chi2.ppf([0.001, 0.999], 3 * len(nees)) / len(nees)
    # a consistent information matrix puts the summed NEES of 40 independent scans inside the chi-square(120)
    # 99.8 % interval; the point-to-line Hessian ignores the normals' own noise, so allow it to be optimistic
    # by at most a factor 2 in variance, never pessimistic beyond the interval
    assert lo <= np.mean(nees) <= 2 * hi, np.mean(nees)


def test_corridor_is_degenerate_along_its_axis():
    rng = np.random.default_rng(3)
    a = _ray_scan(CORRIDOR, (0.0, 0.0, 0.0), sigma=0.01, rng=rng)
    b = _ray_scan(CORRIDOR, (0.8, 0.1, 0.02), sigma=0.01, rng=rng)
    guess = np.array([0.5, 0.0, 0.0])  # odometry: 0.3 m short along the corridor
    r = register_2d(b, a, T0=guess)
    assert r.is_degenerate and len(r.degenerate) == 1
    assert abs(r.degenerate[0][0]) > 0.99  # the unconstrained direction is the corridor axis (x)
    cov = np.linalg.inv(r.information)
    assert np.sqrt(cov[0, 0]) > 10.0  # practically no information along the axis ...
    H = r.information  # conditional sigmas across the corridor and in heading stay at the millimetre level
    assert 1 / np.sqrt(H[1, 1]) < 0.01 and 1 / np.sqrt(H[2, 2]) < 0.01
    # the solver does not slide along the axis (towards the truth 0.3 m away or anywhere): it keeps the
    # odometry's value up to the coupling through the estimated free direction's small tilt (the 0.1 m
    # correction across times a tilt of about 1e-2)
    assert abs(r.T[0] - guess[0]) < 0.005
    assert abs(r.T[1] - 0.1) < 0.01 and abs(r.T[2] - 0.02) < 0.002  # 1 cm / 0.1 deg: many points at 1 cm noise


def test_3d_registration_on_a_box_room_and_degenerate_tunnel():
    """open3d point-to-plane ICP on points sampled from planes; a tunnel (four walls along x) leaves x free."""
    rng = np.random.default_rng(4)

    def planes(extent_x):
        pts = []
        for axis, val in ((1, -2.0), (1, 2.0), (2, -1.0), (2, 2.0)):
            P = np.column_stack([rng.uniform(-extent_x, extent_x, 3000), rng.uniform(-2, 2, 3000), rng.uniform(-1, 2, 3000)])
            P[:, axis] = val
            pts.append(P)
        if extent_x < 10:  # end walls make the room fully constrained
            for val in (-extent_x, extent_x):
                P = np.column_stack([np.full(3000, val), rng.uniform(-2, 2, 3000), rng.uniform(-1, 2, 3000)])
                pts.append(P)
        return np.vstack(pts)

    Tm = np.eye(4)
    Tm[:3, :3], Tm[:3, 3] = exp_so3([0.0, 0.0, 0.05]), [0.3, -0.1, 0.05]
    opt = RegistrationOptions(max_correspondence_m=0.5, sigma_floor_m=0.001)
    for extent, degenerate in ((5.0, False), (40.0, True)):
        tgt = planes(extent)
        src = (tgt - Tm[:3, 3]) @ Tm[:3, :3]  # the target seen from pose Tm
        src = src + rng.normal(0, 0.005, src.shape)
        r = register_3d(src, tgt, np.eye(4), opt)
        assert r.ok
        assert r.is_degenerate == degenerate
        if not degenerate:
            assert np.allclose(r.T[:3, 3], Tm[:3, 3], atol=0.01)  # 1 cm: 18000 points with 5 mm noise
        else:
            d = r.degenerate[0]
            assert abs(d[3]) > 0.99  # translation along x (the tunnel axis) is the free direction
            assert np.allclose(r.T[1:3, 3], Tm[1:3, 3], atol=0.01)


def test_deskew_undoes_the_sweep_distortion():
    rng = np.random.default_rng(5)
    p_end = rng.uniform(-10, 10, (500, 3))  # points in the lidar frame at the scan time
    tau = rng.uniform(-0.1, 0.0, 500)
    w, v = np.array([0.0, 0.0, 0.8]), np.array([5.0, 0.2, 0.0])
    # the lidar frame at tau is (Exp(w tau), v tau) relative to the scan-time frame: measured p = R^T (p_end - v tau)
    R = exp_so3(np.outer(tau, w))
    meas = np.einsum("nji,nj->ni", R, p_end - tau[:, None] * v)
    assert np.abs(meas - p_end).max() > 0.3  # distorted by decimetres
    assert np.abs(deskew(meas, tau, w, v) - p_end).max() < 1e-9


def test_carmen_reader_and_its_errors(tmp_path):
    lines = ["# comment", "PARAM robot_use_laser on nohost 0",
             "ODOM 0 0 0 0 0 0 1.0 nohost 0.0",
             "FLASER 4 1.0 2.0 3.0 4.0 0.1 0.2 0.3 0.1 0.2 0.3 1.5 nohost 0.5",
             "FLASER 4 1.5 2.5 3.5 4.5 0.2 0.2 0.3 0.2 0.2 0.3 1.7 nohost 0.7"]
    f = tmp_path / "log.clf"
    f.write_text("\n".join(lines) + "\n")
    log = read_carmen(f, fov_deg=180, start_angle_deg=-90)
    assert len(log) == 2 and np.allclose(log.t_s, [1.5, 1.7])
    assert np.allclose(log.odom_xyt[1], [0.2, 0.2, 0.3]) and np.allclose(np.degrees(log.angles_rad), [-90, -45, 0, 45])
    assert np.allclose(log.laser_in_robot_xyt, 0.0)
    f.write_text("\n".join(lines[:3] + [lines[3].replace("3.0", "x")]) + "\n")
    with pytest.raises(DataError, match="line 4"):
        read_carmen(f)
    f.write_text("\n".join(lines[:3] + [lines[4], lines[3]]) + "\n")
    with pytest.raises(DataError, match=r"line 5.*ipc_timestamp"):
        read_carmen(f)


def test_relative_errors_metric(tmp_path):
    t = np.arange(10.0)
    xyt = np.column_stack([t, np.zeros(10), np.zeros(10)])
    rel = Relations(np.array([0.0, 2.0]), np.array([1.0, 5.0]), np.array([[1.0, 0.0, 0.0], [3.0, 0.0, 0.0]]))
    r = relative_errors(t, xyt, rel)
    assert r["n"] == 2 and r["trans_abs_mean_m"] < 1e-12 and r["rot_abs_mean_deg"] < 1e-12
    bent = xyt.copy()
    bent[5:, 2] = np.radians(2.0)  # a 2 deg heading error from t = 5 on
    r = relative_errors(t, bent, rel)
    assert np.isclose(r["rot_deg"][1], 2.0) and np.isclose(r["rot_deg"][0], 0.0)
    p = tmp_path / "x.relations"
    p.write_text("0 1 1 0 0 0 0 0\n2 5 3 0 0 0 0\n")
    with pytest.raises(DataError, match="line 2"):
        read_relations(p)


def test_scan_index_reader(tmp_path):
    from fgnav.config import LidarStreamConfig

    (tmp_path / "scans").mkdir()
    np.save(tmp_path / "scans" / "0.npy", np.ones((10, 3), np.float32))
    np.save(tmp_path / "scans" / "1.npy", np.ones((10, 4), np.float32))
    (tmp_path / "scans.csv").write_text("t_s,file\n0.0,scans/0.npy\n0.1,scans/1.npy\n")
    sc, _ = read_scans(tmp_path / "scans.csv", LidarStreamConfig())
    assert len(sc) == 2 and sc.points(0)[1] is None and sc.points(1)[1] is not None
    (tmp_path / "scans.csv").write_text("t_s,file\n0.0,scans/0.npy\n0.1,scans/missing.npy\n")
    with pytest.raises(DataError, match=r"line 3.*field 'file'"):
        read_scans(tmp_path / "scans.csv", LidarStreamConfig())
    np.save(tmp_path / "bad.npy", np.ones((10, 2)))
    with pytest.raises(DataError, match="shape"):
        load_points(tmp_path / "bad.npy")


def test_planar_graph_fuses_odometry_and_lidar_in_a_room():
    """A robot drives in the room; odometry has a heading drift, lidar fixes it."""
    rng = np.random.default_rng(6)
    true = np.array([[2.0 + 0.1 * k, 1.5 + 0.05 * np.sin(k / 5), 0.02 * k] for k in range(40)])
    scans = [_ray_scan(ROOM, p, sigma=0.01, rng=rng) for p in true]
    odo = between2(true[:-1], true[1:]) + [0.0, 0.0, 0.003]  # 0.17 deg of heading drift per step
    lo = LidarOdometry2D(LidarOdometryOptions(mode="map", max_range_m=30.0))
    f = lo.run(scans, odo)
    assert len(f) == 39
    t = np.arange(40.0)
    rel = Relations(t[:-5], t[5:], between2(true[:-5], true[5:]))
    g = PlanarPoseGraph(t, odo, lidar=f)
    xyt, P = g.solve()
    r_fused = relative_errors(t, xyt, rel)
    odo_only = g.initial_values()
    xo = np.array([[odo_only.atPose2(k).x(), odo_only.atPose2(k).y(), odo_only.atPose2(k).theta()] for k in odo_only.keys()])
    r_odo = relative_errors(t, xo, rel)
    assert r_odo["rot_abs_mean_deg"] > 0.8  # 5 steps x 0.17 deg
    assert r_fused["rot_abs_mean_deg"] < 0.2 * r_odo["rot_abs_mean_deg"]
    assert P.shape == (40, 3, 3) and np.all(np.linalg.eigvalsh(P[1:]) > 0)


@needs_aces
@pytest.mark.slow
def test_aces_lidar_odometry_beats_wheel_odometry_on_the_benchmark_relations():
    log = read_carmen(ACES / "aces.clf.bz2")
    rel = read_relations(ACES / "aces.relations")
    n = 600
    t = log.t_s[:n]
    inside = (rel.t2_s <= t[-1]) & (rel.t1_s >= t[0])
    rel = Relations(rel.t1_s[inside], rel.t2_s[inside], rel.xyt[inside])
    assert len(rel) > 30
    odo = between2(log.odom_xyt[:n - 1], log.odom_xyt[1:n])
    f = LidarOdometry2D(LidarOdometryOptions(), log.laser_in_robot_xyt).run([log.points(k) for k in range(n)], odo)
    assert len(f) > 0.9 * (n - 1)  # almost every scan registers
    xyt, _ = PlanarPoseGraph(t, odo, lidar=f).solve(marginals=False)
    e_f = relative_errors(t, xyt, rel)
    e_o = relative_errors(t, log.odom_xyt[:n], rel)
    # the laser's heading information is what wheel odometry lacks: the fused rotational error is smaller
    assert e_f["rot_abs_mean_deg"] < e_o["rot_abs_mean_deg"]
    assert e_f["trans_abs_mean_m"] < 1.5 * e_o["trans_abs_mean_m"]  # and translation no worse than half again


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    from fgnav.io.dataset import read_dataset
    from fgnav.sim import runner
    from fgnav.sim.car_s1 import CarS1
    from fgnav.sim.lidar import LidarSim

    folder = tmp_path_factory.mktemp("street")
    # a sparse lidar mounted turned and offset, so that a wrong extrinsic would show
    sim = LidarSim(rate_hz=2.0, azimuth_step_deg=1.0, position_b_m=(0.8, 0.3, 1.8), axes="LBU")
    runner.write(runner.run(CarS1(duration_s=120.0, sensors=(sim,)), seed=0), folder)
    return read_dataset(folder)


def test_lidar_block_factors_match_the_true_body_motion(street):
    import gtsam
    from gtsam.symbol_shorthand import V, X

    from fgnav.evaluate import interpolate_truth
    from fgnav.graph.problem import Problem
    from fgnav.options import RunOptions

    rec = street
    pb = Problem(rec, RunOptions(progress=False))
    lb = pb.block("lidar")
    _, lat, lon, h, vel, R = interpolate_truth(rec.truth, pb.t_kf)
    p_w, R_wb = rec.frame.geodetic_to_w(lat, lon, h), rec.frame.R_wn(lat, lon) @ R
    v_w = np.einsum("kij,kj->ki", rec.frame.R_wn(lat, lon), vel)
    values = gtsam.Values()
    for i in range(pb.K):
        values.insert(X(i), gtsam.Pose3(gtsam.Rot3(R_wb[i]), p_w[i]))
        values.insert(V(i), v_w[i])
    i0, i1 = np.searchsorted(pb.t_kf, [50.0, 70.0])  # 20 s of driving (registering all would take a minute)
    fs = lb.linearized_factors(values, int(i0), int(i1))
    n_pairs = int(np.sum((lb.kf[1:] <= i1) & (lb.kf[:-1] >= i0)))
    assert n_pairs > 30 and len(fs) > 0.9 * n_pairs
    assert np.median(np.linalg.norm(v_w[i0:i1], axis=1)) > 5.0  # driving (a U-turn stop in the middle)
    e = np.array([f.unwhitenedError(values) for f in fs])  # measured vs true body motion, body frame
    rot_deg, trans_m = np.degrees(np.linalg.norm(e[:, :3], axis=1)), np.linalg.norm(e[:, 3:], axis=1)
    # a mishandled extrinsic (90 deg yaw, 0.85 m lever arm) would give errors of the order of the motion
    # itself (metres at 2 Hz) or the lever arm times the turn; registration of a 16-beam scan is at the
    # centimetre level: bounds ten times below the first
    assert np.median(trans_m) < 0.05 and np.median(rot_deg) < 0.1, (np.median(trans_m), np.median(rot_deg))
    counts = lb.factor_counts()
    assert counts["lidar_relative_poses"] == len(fs)
