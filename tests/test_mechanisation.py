"""The estimator's IMU mechanisation is exact: no frame approximation worth 0.005 deg, anywhere.

Error-free IMU data from the simulator (an independent local-level implementation) are fed through
fgnav's own preintegration (:class:`fgnav.sensors.imu.ImuModel`: per-interval normal gravity in the
Earth-fixed working frame, the centrifugal compensation for GTSAM and the in-sample rotation term)
and compared with the truth.
"""
import gtsam
import numpy as np
import pytest

from fgnav.config import ImuNoise
from fgnav.earth import LocalFrame
from fgnav.recording import ImuStream
from fgnav.sensors.imu import ImuModel
from fgnav.sim.imu import ideal_imu
from fgnav.sim.motion import InitialMotion, MotionProfile, Segment
from fgnav.sim.presets import PRESETS
from fgnav.sim.trajectory import Trajectory, VehicleModel
from fgnav.solution import Solution
from fgnav.transform import R_nb_to_euler, log_so3, wrap_deg

NOISE = ImuNoise(gyro_arw_deg_per_sqrt_h=0.001, accel_vrw_mps_per_sqrt_h=0.001, gyro_bias_initial_sigma_deg_per_h=0.01,
                 accel_bias_initial_sigma_mps2=1e-4, gyro_bias_rw_deg_per_h_per_sqrt_h=1e-4, accel_bias_rw_mps2_per_sqrt_h=1e-6)
RATE = 200.0


def _truth_w(traj, frame, t):
    k = traj.kinematics(np.asarray(t, float))
    R_wn = frame.R_wn(k.lat_deg, k.lon_deg)
    return R_wn @ k.R_nb, frame.geodetic_to_w(k.lat_deg, k.lon_deg, k.h_m), np.einsum("nij,nj->ni", R_wn, k.v_n), k


def _predict_intervals(traj, frame, t_starts, length_s=1.0):
    """Residuals (pos m, vel m/s, att rad) of fgnav's 1 s predictions from the true state."""
    model = ImuModel(NOISE, frame)
    out = []
    for t0 in t_starts:
        n = int(round(length_s * RATE))
        t = t0 + np.arange(1, n + 1) / RATE
        gyro, acc = ideal_imu(traj, t, 1.0 / RATE)
        imu = ImuStream(t, np.full(n, 1.0 / RATE), gyro, acc)
        R, p, v, _ = _truth_w(traj, frame, [t0, t0 + length_s])
        g = model.gtsam_gravity(p[:1], 0.5 * (p[:1] + p[1:]))
        pims, _ = model.preintegrate(imu, np.array([t0, t0 + length_s]), g, [gtsam.imuBias.ConstantBias()])
        pred = pims[0].predict(gtsam.NavState(gtsam.Rot3(R[0]), p[0], v[0]), gtsam.imuBias.ConstantBias())
        out.append((np.linalg.norm(pred.position() - p[1]), np.linalg.norm(pred.velocity() - v[1]),
                    np.linalg.norm(log_so3(pred.attitude().matrix().T @ R[1]))))
    return np.array(out)


def test_car_intervals_exact_including_sharp_turns():
    sc = PRESETS["car-s1"]
    route = sc.route()
    traj = Trajectory(route.profile, sc.origin_lat_deg, sc.origin_lon_deg, sc.origin_h_m, sc.vehicle, t_end_s=3600.0)
    frame = LocalFrame(sc.origin_lat_deg, sc.origin_lon_deg, sc.origin_h_m)
    sharp = [r for r in route.profile.segment_table() if abs(r["dcourse_deg"]) >= 60]
    t_sharp = np.concatenate([np.arange(np.floor(r["t0_s"]), np.ceil(r["t1_s"])) for r in sharp])
    r = _predict_intervals(traj, frame, np.union1d(np.arange(600.0, 3000.0, 60.0), t_sharp))
    # 1 mm, 1 mm/s, 1 urad over 1 s: far below any sensor error, in the U-turn and junctions too
    assert r[:, 0].max() < 1e-3 and r[:, 1].max() < 1e-3 and r[:, 2].max() < 1e-6, r.max(axis=0)


@pytest.fixture(scope="module")
def flight():
    """250 m/s for 300 km away from the origin (where gravity is 2.7 deg off the origin's vertical), then a turn."""
    prof = MotionProfile([Segment(1200.0), Segment(60.0, dcourse_deg=-30.0), Segment(20.0)],
                         InitialMotion(speed_mps=250.0, course_deg=60.0))
    traj = Trajectory(prof, 55.7, 37.53, 10000.0, VehicleModel(roll_deg_per_mps2=-np.degrees(1.0) / 9.81))
    return traj, LocalFrame(55.7, 37.53, 150.0)


def test_flight_far_from_origin_intervals_exact(flight):
    traj, frame = flight
    r = _predict_intervals(traj, frame, np.arange(1190.0, 1279.0, 4.0))
    assert r[:, 0].max() < 1e-3 and r[:, 1].max() < 1e-3 and r[:, 2].max() < 1e-6, r.max(axis=0)


@pytest.mark.slow
def test_attitude_chained_over_300_km_stays_within_0p005_deg(flight):
    """Open-loop attitude through 20 min and 300 km of flight: no frame error accumulates."""
    traj, frame = flight
    model = ImuModel(NOISE, frame)
    t_kf = np.arange(0.0, 1281.0, 1.0)
    t = np.arange(1, int(1280 * RATE) + 1) / RATE
    gyro, acc = ideal_imu(traj, t, 1.0 / RATE)
    imu = ImuStream(t, np.full(len(t), 1.0 / RATE), gyro, acc)
    R, p, v, k = _truth_w(traj, frame, t_kf)
    g = model.gtsam_gravity(p[:-1], 0.5 * (p[:-1] + p[1:]))
    pims, _ = model.preintegrate(imu, t_kf, g, [gtsam.imuBias.ConstantBias()] * (len(t_kf) - 1))
    Rc = R[0]
    worst = 0.0
    for i, pim in enumerate(pims):
        Rc = pim.predict(gtsam.NavState(gtsam.Rot3(Rc), p[i], v[i]), gtsam.imuBias.ConstantBias()).attitude().matrix()
        worst = max(worst, np.degrees(np.linalg.norm(log_so3(Rc.T @ R[i + 1]))))
    assert np.linalg.norm(p[-1]) > 300e3
    assert worst < 0.005, worst


def test_navigation_grade_static_hour_sees_earth_rate_exactly():
    """A navigation-grade IMU standing still for an hour: the attitude chain must not drift."""
    traj = Trajectory(MotionProfile([Segment(3600.0)], InitialMotion(speed_mps=0.0, course_deg=30.0)), 60.0, 30.0, 100.0,
                      VehicleModel())
    frame = LocalFrame(60.0, 30.0, 100.0)
    model = ImuModel(NOISE, frame)
    t_kf = np.arange(0.0, 3601.0, 10.0)
    t = np.arange(1, int(3600 * 20) + 1) / 20.0  # constant rates: 20 Hz is exact
    gyro, acc = ideal_imu(traj, t, 1 / 20.0)
    imu = ImuStream(t, np.full(len(t), 1 / 20.0), gyro, acc)
    R, p, v, _ = _truth_w(traj, frame, t_kf)
    g = model.gtsam_gravity(p[:-1], 0.5 * (p[:-1] + p[1:]))
    pims, _ = model.preintegrate(imu, t_kf, g, [gtsam.imuBias.ConstantBias()] * (len(t_kf) - 1))
    Rc, pc, vc = R[0], p[0], v[0]
    for pim in pims:  # full open-loop INS: position and velocity too
        s = pim.predict(gtsam.NavState(gtsam.Rot3(Rc), pc, vc), gtsam.imuBias.ConstantBias())
        Rc, pc, vc = s.attitude().matrix(), s.position(), s.velocity()
    assert np.degrees(np.linalg.norm(log_so3(Rc.T @ R[-1]))) < 0.005
    assert np.linalg.norm(vc) < 1e-3 and np.linalg.norm(pc - p[0]) < 0.5


def test_reported_attitude_is_against_local_level_at_the_current_position(flight):
    traj, frame = flight
    t = np.array([0.0, 600.0, 1200.0])
    R, p, v, k = _truth_w(traj, frame, t)
    sol = Solution(frame, t, R, p, v, None, None, t[:1], np.zeros((1, 6)), None)
    tab = sol.navigation_table()
    roll, pitch, heading = R_nb_to_euler(k.R_nb)
    assert np.allclose(wrap_deg(tab["heading_deg"] - heading), 0, atol=1e-7)
    assert np.allclose(tab["roll_deg"], roll, atol=1e-7) and np.allclose(tab["pitch_deg"], pitch, atol=1e-7)
    assert np.allclose(tab[["ve_mps", "vn_mps", "vu_mps"]].to_numpy(), k.v_n, atol=1e-9)
    assert np.allclose(tab["lat_deg"], k.lat_deg, atol=1e-10) and np.allclose(tab["h_m"], k.h_m, atol=1e-5)
    # and the working-frame attitude itself differs by degrees out there (what a flat frame would report)
    R_w_euler = np.array(R_nb_to_euler(R[-1]))
    assert abs(wrap_deg(R_w_euler[2] - heading[-1])) > 1.0 or abs(R_w_euler[0] - roll[-1]) > 1.0
