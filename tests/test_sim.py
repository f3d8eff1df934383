"""Tests of the trajectory + sensor simulator (fgnav.sim).

Statistical bounds are 5 standard deviations of the estimator, derived below for each statistic
(a false alarm has probability below 1e-6 per check; the seeds are fixed anyway).
"""
from __future__ import annotations

import filecmp

import gtsam
import numpy as np
import pytest
import yaml

from fgnav.config import DEG
from fgnav.earth import LocalFrame, earth_rate_n, gravity_n
from fgnav.errors import ConfigError
from fgnav.io.dataset import read_dataset
from fgnav.sensors.odometer import R_vb
from fgnav.sim import (
    PRESETS,
    GnssSpec,
    ImuSpec,
    InitialMotion,
    MotionProfile,
    Segment,
    Trajectory,
    VehicleModel,
    resolve,
    run,
    simulate,
    write,
)
from fgnav.sim.gnss import simulate_gnss
from fgnav.sim.imu import body_rates, ideal_imu
from fgnav.sim.imu_errors import measure, realise_errors, white_sigma_per_sample
from fgnav.sim.rng import gauss_markov, stream
from fgnav.transform import R_nb_to_euler, euler_to_R_nb, log_so3

FILES = ("dataset.yaml", "imu.csv", "gnss.csv", "truth.csv", "README.md", "truth_imu_bias.csv", "truth_gnss_errors.csv")
K = 5.0  # bound in standard deviations of the estimator


# --- fixtures -----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def car():
    """The default car-s1 hour (100 Hz IMU), in memory."""
    return run(resolve("car-s1"), seed=7)


@pytest.fixture(scope="module")
def car_dir(car, tmp_path_factory):
    return write(car, tmp_path_factory.mktemp("car-s1"))


@pytest.fixture(scope="module")
def car_rec(car_dir):
    return read_dataset(car_dir)


# --- files, structure ------------------------------------------------------------------------------------

@pytest.mark.slow
def test_dataset_files_read_back(car, car_dir, car_rec):
    for f in FILES:
        assert (car_dir / f).is_file(), f
    cfg = car_rec.config
    assert cfg.imu.rate_hz == 100 and cfg.imu.axes == "FLU" and cfg.gnss.rate_hz == 1
    n = cfg.imu.noise
    assert (n.gyro_arw_deg_per_sqrt_h, n.accel_vrw_mps_per_sqrt_h) == (0.51, 0.24)
    assert (n.gyro_bias_instability_deg_per_h, n.gyro_bias_corr_time_s) == (7.2, 600.0)
    assert (n.accel_bias_instability_mps2, n.accel_bias_corr_time_s) == (0.0006, 600.0)
    assert (n.gyro_bias_initial_sigma_deg_per_h, n.accel_bias_initial_sigma_mps2) == (100.0, 0.02)
    pb = cfg.gnss.position_bias
    assert (pb.sigma_e_m, pb.sigma_n_m, pb.sigma_u_m, pb.corr_time_s) == (1.0, 1.0, 1.5, 600.0)
    assert cfg.gnss.lever_arm_b_m == (0.5, 0.0, 1.3)
    assert (car_rec.frame.lat0_deg, car_rec.frame.lon0_deg, car_rec.frame.h0_m) == (55.70, 37.53, 150.0)
    assert len(car_rec.imu) == 360001 and car_rec.imu.t_s[0] == 0.0 and car_rec.imu.t_s[-1] == 3600.0
    # what the files hold is what was simulated (10 significant digits in imu.csv)
    np.testing.assert_allclose(car_rec.imu.gyro_radps, car.gyro_s, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(car_rec.imu.accel_mps2, car.accel_s, rtol=1e-9, atol=1e-12)
    bias = np.genfromtxt(car_dir / "truth_imu_bias.csv", delimiter=",", names=True)
    assert bias.dtype.names == ("t_s", "bgx_radps", "bgy_radps", "bgz_radps", "bax_mps2", "bay_mps2", "baz_mps2")
    np.testing.assert_array_equal(bias["t_s"], np.arange(3601.0))
    errs = np.genfromtxt(car_dir / "truth_gnss_errors.csv", delimiter=",", names=True)
    assert errs.dtype.names[:8] == ("t_s", "bias_e_m", "bias_n_m", "bias_u_m", "outlier", "err_e_m", "err_n_m", "err_u_m")
    np.testing.assert_array_equal(errs["t_s"], car_rec.gnss.t_s)
    readme = (car_dir / "README.md").read_text()
    for s in ("0.51", "0.24", "7.2", "600", "0.0006", "turn-on", "lever arm", "Assumptions", "outage", "U-turn"):
        assert s in readme, s


@pytest.mark.slow
def test_truth_structure_of_car_s1(car_rec, car):
    tr = car_rec.truth
    t, v = tr.t_s, np.linalg.norm(tr.vel_enu_mps, axis=1)
    marks = car.route.marks
    assert marks["first_stop"] == (0.0, 600.0) and marks["final_stop"] == (3000.0, 3600.0)
    assert len(marks["u_turns"]) == 1 and len(marks["mid_stops"]) == 1
    u0, u1 = marks["u_turns"][0]
    m0, m1 = marks["mid_stops"][0]
    assert 1700 < u0 < 1800 and u1 - u0 == pytest.approx(20.0) and u1 <= m0 and m1 - m0 == pytest.approx(60.0)
    for a, b in (marks["first_stop"], marks["final_stop"], (m0, m1)):
        assert np.all(v[(t >= a) & (t <= b)] < 1e-9)
    moving = (t > 600) & (t < 3000) & ~((t >= m0) & (t <= m1))
    assert np.mean(v[moving] > 1.0) > 0.98
    # 30 s straight after the first stop
    s0, s1 = marks["straight"]
    assert (s0, s1) == (600.0, 630.0)
    w = (t >= s0) & (t <= s1)
    assert np.ptp(tr.rph_deg[w, 2]) < 1e-9 and np.all(v[w & (t > s0)] > 0)
    # distance ~36 km
    dist_km = np.trapezoid(v, t) / 1e3
    assert 35.0 < dist_km < 38.0
    # the U-turn turns the car round; the way back ends near the start
    h = np.interp([u0, u1], t, np.unwrap(np.radians(tr.rph_deg[:, 2])))
    assert abs(abs(np.degrees(h[1] - h[0])) - 180.0) < 1e-6
    fr = car_rec.frame
    p_end = fr.geodetic_to_w(tr.lat_deg[-1], tr.lon_deg[-1], tr.h_m[-1])
    assert np.linalg.norm(p_end[:2]) < 150.0
    assert np.all(np.abs(tr.h_m - 150.0) < 40.0)
    # the road's grade is the vehicle's pitch: the body (IMU) is mounted at an angle to the vehicle axis
    veh = car.scenario.vehicle
    R_nv = euler_to_R_nb(*tr.rph_deg.T) @ R_vb(np.radians(veh.mount_pitch_deg),
                                                          np.radians(veh.mount_heading_deg)).T
    assert np.all(np.abs(R_nb_to_euler(R_nv)[1]) <= np.degrees(np.arctan(0.02)) + 1e-9)  # hills of +-2 %
    assert 0.2 < np.max(np.abs(tr.rph_deg[:, 0])) < 2.0  # body roll in turns, crossfall


@pytest.mark.slow
def test_gnss_epochs_and_schedule(car_rec, car):
    g, tr = car_rec.gnss, car_rec.truth
    assert np.all(g.t_s == np.round(g.t_s))  # exact multiples of the 1 s period
    assert np.all(np.isin(g.t_s, tr.t_s))  # truth holds every GNSS epoch exactly
    events = car.route.events
    assert sorted(round(e.duration_s) for e in events if e.is_outage) == [4, 30, 60, 60]
    missing = 0
    for e in events:
        inside = (g.t_s >= e.t0_s) & (g.t_s < e.t1_s)
        k = tr.t_s.searchsorted(e.t0_s)
        assert np.linalg.norm(tr.vel_enu_mps[k]) > 5.0, f"{e.label} should be while moving"
        if e.is_outage:
            assert not inside.any()
            missing += round(e.duration_s)
        else:
            assert inside.sum() == 4 and np.all(g.quality[inside] == 2) and np.all(g.nsat[inside] == 7)
            np.testing.assert_allclose(g.sigma_enu_m[inside], [[1.5, 1.5, 3.0]] * 4)
            np.testing.assert_allclose(g.sigma_vel_enu_mps[inside], 0.15)
    assert len(g) == 3601 - missing
    normal = g.quality == 1
    assert np.all(g.nsat[normal] == 12) and np.all(g.sigma_enu_m[normal] == [0.5, 0.5, 1.0])
    # the outage on a curve and the one on a straight
    kin = car.trajectory.kinematics(np.array([e.t0_s + 0.5 * e.duration_s for e in events]))
    rates = body_rates(kin)["omega_ib_b"][:, 2]
    assert np.abs(rates).min() < 2e-4 and np.abs(rates).max() > 1e-3


def test_duration_scaling_keeps_the_structure():
    short = PRESETS["car-s1"].with_overrides(duration_s=600).route()
    assert short.profile.t_end_s == pytest.approx(600.0)
    m = short.marks
    (u0, u1), (s0, s1) = m["u_turns"][0], m["mid_stops"][0]
    assert 0 < m["first_stop"][1] <= m["straight"][0] < m["straight"][1] < u0 < u1 <= s0 < s1 < m["final_stop"][0]
    assert m["final_stop"][1] == pytest.approx(600.0)
    long = PRESETS["car-s1"].with_overrides(duration_s=4 * 3600).route()
    assert long.profile.t_end_s == pytest.approx(14400.0)
    assert long.scale["laps"] == 5 and len(long.marks["u_turns"]) == 9 and len(long.marks["mid_stops"]) == 9
    assert 0.9 < long.scale["cruise_and_stop_factor"] < 1.1


def test_overrides_are_checked():
    sc = resolve("car-s1", imu_rate_hz=200, gnss_rate_hz=5, axes="FRD", lever_arm_b_m=(0, 0, 1),
                 gnss={"sigma_horizontal_m": 2.0})
    assert (sc.imu.rate_hz, sc.gnss.rate_hz, sc.imu.axes, sc.gnss.lever_arm_b_m) == (200, 5, "FRD", (0, 0, 1))
    assert sc.gnss.sigma_horizontal_m == 2.0
    with pytest.raises(ConfigError, match="unknown override"):
        resolve("car-s1", imu_rat_hz=200)
    with pytest.raises(ConfigError, match="ambiguous"):
        resolve("car-s1", rate_hz=10)
    with pytest.raises(ConfigError, match="unknown preset"):
        resolve("car-s2")
    with pytest.raises(ConfigError, match="rate_hz must be positive"):
        resolve("car-s1", imu_rate_hz=-1)
    with pytest.raises(ConfigError, match="duration_s"):
        resolve("car-s1", duration_s=10).route()


# --- reproducibility ---------------------------------------------------------------------------------------

@pytest.mark.slow
def test_same_seed_same_bytes_other_seed_other_noise(tmp_path):
    a = simulate("car-s1", tmp_path / "a", seed=3, duration_s=300)
    b = simulate("car-s1", tmp_path / "b", seed=3, duration_s=300)
    c = simulate("car-s1", tmp_path / "c", seed=4, duration_s=300)
    for f in FILES:
        assert filecmp.cmp(a / f, b / f, shallow=False), f
    for f in ("imu.csv", "gnss.csv", "truth_imu_bias.csv", "truth_gnss_errors.csv"):
        assert not filecmp.cmp(a / f, c / f, shallow=False), f
    assert filecmp.cmp(a / "truth.csv", c / "truth.csv", shallow=False)  # the truth does not depend on the seed


@pytest.mark.slow
def test_error_sources_use_separate_streams():
    base = run(resolve("car-s1", duration_s=300), seed=5)
    other_gnss = run(resolve("car-s1", duration_s=300, gnss_rate_hz=2, gnss_outlier_probability=0.5), seed=5)
    other_outliers = run(resolve("car-s1", duration_s=300, gnss_outlier_probability=0.5), seed=5)
    other_imu = run(resolve("car-s1", duration_s=300, imu_gyro_arw_deg_per_sqrt_h=1.0), seed=5)
    np.testing.assert_array_equal(base.gyro_s, other_gnss.gyro_s)
    np.testing.assert_array_equal(base.accel_s, other_gnss.accel_s)
    np.testing.assert_array_equal(base.accel_s, other_imu.accel_s)  # gyro noise changed, accelerometer not
    np.testing.assert_array_equal(base.gnss.lat_deg, other_imu.gnss.lat_deg)
    for c in ("bias_e_m", "bias_n_m", "bias_u_m"):  # more outliers, same bias and white noise
        np.testing.assert_array_equal(base.gnss_errors[c], other_outliers.gnss_errors[c])
    clean = (base.gnss_errors["outlier"] == 0) & (other_outliers.gnss_errors["outlier"] == 0)
    np.testing.assert_array_equal(base.gnss_errors["err_e_m"][clean], other_outliers.gnss_errors["err_e_m"][clean])
    assert other_outliers.gnss_errors["outlier"].sum() > 100


# --- noise statistics --------------------------------------------------------------------------------------

def _gm_var_of_mean_square(phi: float, n: int) -> float:
    """var(mean of b_k^2) / sigma^4 for n consecutive samples of a unit AR(1) with coefficient phi.

    For Gaussian b, cov(b_j^2, b_k^2) = 2 phi^(2|j-k|), so the variance is
    (2 / n^2) * (n + 2 sum_{m=1}^{n-1} (n - m) phi^(2m)).
    """
    m = np.arange(1, n)
    return 2.0 / n**2 * (n + 2.0 * np.sum((n - m) * phi ** (2 * m)))


def _bartlett_sd(phi: float, lag: int, n_total: int) -> float:
    """Standard deviation of the lag-``lag`` autocorrelation estimate of an AR(1) (Bartlett's formula)."""
    p2 = phi ** (2 * lag)
    return np.sqrt(((1 + phi**2) * (1 - p2) / (1 - phi**2) - 2 * lag * p2) / n_total)


@pytest.mark.slow
def test_imu_white_noise_matches_arw_and_vrw(car):
    """First differences of (measured - ideal) remove the turn-on bias; for white noise w and GM bias b,
    d_k = w_k - w_{k-1} + (b_k - b_{k-1}) has var 2 s^2 + 2 (1 - phi) sigma_b^2.  d is MA(1) with
    lag-1 covariance -s^2, so var(mean d^2) = (8 + 2*2) s^4 / N and the estimate s^2 = mean(d^2) / 2
    has relative standard deviation sqrt(3 / N); s itself half of it."""
    spec = car.scenario.imu
    sg, sa = white_sigma_per_sample(spec)
    assert sg == pytest.approx(0.0085 * DEG * np.sqrt(100.0), rel=1e-3)  # 0.51 deg/sqrt(h) at 100 Hz
    assert sa == pytest.approx(0.004 * np.sqrt(100.0), rel=1e-12)
    phi = np.exp(-1.0 / (spec.rate_hz * 600.0))
    for meas, ideal, s_w, s_b in ((car.gyro_s, car.gyro_ideal_b, sg, 7.2 * DEG / 3600),
                                  (car.accel_s, car.accel_ideal_b, sa, 0.0006)):
        d = np.diff(meas - ideal, axis=0)
        n = d.size
        s_hat = np.sqrt(np.mean(d**2) / 2.0)
        expected = np.sqrt(s_w**2 + (1 - phi) * s_b**2)
        assert abs(s_hat / expected - 1) < K * 0.5 * np.sqrt(3.0 / n)
        # no correlation at lag 2 and beyond: corr(d_k, d_k+2) = 0, sd 1/sqrt(N)
        r2 = np.mean(d[2:] * d[:-2]) / np.mean(d**2)
        assert abs(r2) < K / np.sqrt(n)


@pytest.mark.slow
def test_written_bias_is_the_applied_bias(car):
    e = car.imu_errors
    np.testing.assert_allclose(car.gyro_s - car.gyro_ideal_b - e.gyro_white_s, e.gyro_bias_s, rtol=0, atol=1e-15)
    np.testing.assert_allclose(car.accel_s - car.accel_ideal_b - e.accel_white_s, e.accel_bias_s, rtol=0, atol=1e-13)
    idx = np.arange(0, len(car.imu_t_s), 100)
    np.testing.assert_array_equal(car.imu_bias["t_s"], car.imu_t_s[idx])
    np.testing.assert_array_equal(car.imu_bias[["bgx_radps", "bgy_radps", "bgz_radps"]].to_numpy(), e.gyro_bias_s[idx])
    np.testing.assert_array_equal(car.imu_bias[["bax_mps2", "bay_mps2", "baz_mps2"]].to_numpy(), e.accel_bias_s[idx])


def test_turn_on_bias_statistics():
    """The bias at t = 0 is turn-on + a stationary GM sample: variance s0^2 + s_gm^2.  From N
    independent zero-mean normal draws, mean(x^2)/var has relative sd sqrt(2/N)."""
    spec = ImuSpec()
    seeds = range(1500)
    b = np.array([[(e := realise_errors(spec, [0.0, 0.01], s)).gyro_bias_s[0], e.accel_bias_s[0]] for s in seeds])
    n = b.shape[0] * 3
    for i, (s0, sgm) in enumerate(((100 * DEG / 3600, 7.2 * DEG / 3600), (0.02, 0.0006))):
        var = s0**2 + sgm**2
        assert abs(np.mean(b[:, i] ** 2) / var - 1) < K * np.sqrt(2.0 / n)
        assert abs(np.mean(b[:, i])) < K * np.sqrt(var / n)


def test_optional_scale_factor_misalignment_quantisation():
    """Off by default; when on, y = Q((I + S + M) x + b + n) with the increment quantised and the
    remainder carried, so the accumulated angle / velocity never drifts by more than half an LSB."""
    assert ImuSpec().gyro_scale_factor_ppm == 0 and ImuSpec().accel_quantization_mps == 0
    spec = ImuSpec(rate_hz=100.0, gyro_scale_factor_ppm=500.0, gyro_misalignment_mrad=1.0,
                   gyro_quantization_rad=1e-6, accel_quantization_mps=1e-3)
    t = np.arange(20001) / 100.0
    x = np.column_stack([0.1 * np.sin(t), 0.05 * np.cos(0.3 * t), 0.2 + 0.0 * t])
    e = realise_errors(spec, t, seed=1)
    gyro, accel = measure(spec, x, x + [0, 0, 9.8], e)
    M = e.gyro_M
    assert np.all(np.abs(np.diag(M) - 1) < 5 * 500e-6) and np.all(np.abs(M - np.diag(np.diag(M))) < 5e-3)
    assert np.any(np.abs(np.diag(M) - 1) > 1e-5) and np.count_nonzero(M - np.diag(np.diag(M))) == 6
    exact = x @ M.T + e.gyro_bias_s + e.gyro_white_s
    drift = np.cumsum((gyro - exact) / 100.0, axis=0)
    assert np.max(np.abs(drift)) <= 0.5e-6 + 1e-15
    assert np.allclose(np.round(np.cumsum(gyro / 100.0, axis=0) / 1e-6), np.cumsum(gyro / 100.0, axis=0) / 1e-6)


@pytest.mark.parametrize("dt_over_tau", [1.0 / 600.0, 0.5])
def test_gauss_markov_variance_and_correlation(dt_over_tau):
    """Exact discretisation: variance sigma^2 and correlation phi^L = exp(-L dt / tau) at any step
    (an Euler step would give 1 - dt/tau = 0.5 instead of exp(-0.5) = 0.607 at dt = tau/2)."""
    sigma, tau = 7.2 * DEG / 3600, 600.0
    dt = dt_over_tau * tau
    n, R = (36000, 40) if dt_over_tau < 0.1 else (4000, 100)
    b = gauss_markov(stream(11, f"test.gm.{dt_over_tau}"), np.arange(n) * dt, sigma, tau, (R,))
    phi = np.exp(-dt / tau)
    var_sd = np.sqrt(_gm_var_of_mean_square(phi, n) / R)
    assert abs(np.mean(b**2) / sigma**2 - 1) < K * var_sd
    for lag in {1, int(round(1.0 / dt_over_tau))}:
        r = np.sum(b[lag:] * b[:-lag]) / np.sum(b**2)
        assert abs(r - phi**lag) < K * _bartlett_sd(phi, lag, n * R)


@pytest.mark.slow
def test_gnss_white_noise_outliers(car):
    """White noise = err - bias on normal epochs without outlier; each axis: sd of s/sigma ~ 1/sqrt(2N)."""
    g, e = car.gnss, car.gnss_errors
    ok = (g.quality == 1) & (e["outlier"].to_numpy() == 0)
    white = e[["err_e_m", "err_n_m", "err_u_m"]].to_numpy()[ok] - e[["bias_e_m", "bias_n_m", "bias_u_m"]].to_numpy()[ok]
    verr = e[["err_ve_mps", "err_vn_mps", "err_vu_mps"]].to_numpy()[ok]
    n = ok.sum()
    for x, s in ((white, [0.5, 0.5, 1.0]), (verr, [0.05, 0.05, 0.05])):
        ratio = np.sqrt(np.mean(x**2, axis=0)) / s
        assert np.all(np.abs(ratio - 1) < K / np.sqrt(2 * n))
    # outliers: Binomial(N, 0.002); each a horizontal jump of 5-20 m on top of bias + white noise
    N, p = len(g), 0.002
    k = int(e["outlier"].sum())
    assert abs(k - N * p) < K * np.sqrt(N * p * (1 - p))
    o = e["outlier"].to_numpy() == 1
    jump = np.hypot(e["err_e_m"][o] - e["bias_e_m"][o], e["err_n_m"][o] - e["bias_n_m"][o])
    assert np.all((jump > 5.0 - K * 0.5 * np.sqrt(2)) & (jump < 20.0 + K * 0.5 * np.sqrt(2)))


def test_gnss_bias_statistics():
    """10 h of a parked receiver with tau = 10 s (3600 tau): the per-axis bias normalised by its sigma,
    pooled over E, N, U, must have unit variance (sd from the AR(1) formula) and corr exp(-1) at lag tau."""
    spec = GnssSpec(bias_corr_time_s=10.0, outlier_probability=0.0)
    T = 36000.0
    traj = Trajectory(MotionProfile([Segment(T)]), 10.0, 20.0, 0.0, grid_rate_hz=1.0)
    _, e = simulate_gnss(spec, traj, T, (), seed=2)
    b = e[["bias_e_m", "bias_n_m", "bias_u_m"]].to_numpy() / spec.bias_sigma_enu_m
    n = b.shape[0]
    phi = np.exp(-1.0 / 10.0)
    assert abs(np.mean(b**2) - 1) < K * np.sqrt(_gm_var_of_mean_square(phi, n) / 3)
    r = np.sum(b[10:] * b[:-10]) / np.sum(b**2)
    assert abs(r - np.exp(-1.0)) < K * _bartlett_sd(phi, 10, 3 * n)
    white = e[["err_e_m", "err_n_m", "err_u_m"]].to_numpy() - e[["bias_e_m", "bias_n_m", "bias_u_m"]].to_numpy()
    assert np.all(np.abs(np.sqrt(np.mean(white**2, axis=0)) / [0.5, 0.5, 1.0] - 1) < K / np.sqrt(2 * n))


def test_gnss_lever_arm():
    """Exact GNSS antenna: position = p + R_nb l_b; velocity = v + R_nb (omega_eb x l_b) (checked by
    differentiating the antenna position numerically during a turn)."""
    prof = MotionProfile([Segment(5), Segment(10, dcourse_deg=-90, dgamma_deg=2), Segment(5)],
                         InitialMotion(speed_mps=10.0, course_deg=30.0))
    traj = Trajectory(prof, 55.7, 37.53, 150.0, VehicleModel(roll_deg_per_mps2=2.0))
    spec = GnssSpec(rate_hz=50.0, errors=False, lever_arm_b_m=(1.5, -0.7, 1.3))
    g, _ = simulate_gnss(spec, traj, 20.0, (), seed=0)
    fr = LocalFrame(55.7, 37.53, 150.0)
    kin = traj.kinematics(g.t_s)
    p_w = fr.geodetic_to_w(g.lat_deg, g.lon_deg, g.h_m)
    R_wb = fr.R_wn(kin.lat_deg, kin.lon_deg) @ kin.R_nb
    body_w = fr.geodetic_to_w(kin.lat_deg, kin.lon_deg, kin.h_m)
    np.testing.assert_allclose(p_w - body_w, R_wb @ np.array(spec.lever_arm_b_m), atol=1e-7)
    v_w = np.einsum("nij,nj->ni", fr.R_wn(g.lat_deg, g.lon_deg), g.vel_enu_mps)
    num = (p_w[2:] - p_w[:-2]) / (2 / 50.0)
    np.testing.assert_allclose(v_w[1:-1], num, atol=2e-4)  # central difference, h = 0.02 s


# --- the ideal IMU is exact -------------------------------------------------------------------------------

def test_euler_rates_and_velocity_are_consistent():
    """omega_nb^b from the analytic Euler rates vs Log(R(t-h)^T R(t+h)) / 2h; v_n vs the numerical
    derivative of the integrated position (working frame); dv_n/dt vs differences of v_n."""
    sc = PRESETS["car-s1"]
    traj = Trajectory(sc.route().profile, 55.7, 37.53, 150.0, sc.vehicle, t_end_s=3600.0)
    t = np.random.default_rng(0).uniform(600.0, 3000.0, 400)
    h = 1e-4
    k, kp, km = traj.kinematics(t), traj.kinematics(t + h), traj.kinematics(t - h)
    w_num = log_so3(np.einsum("nji,njk->nik", km.R_nb, kp.R_nb)) / (2 * h)
    np.testing.assert_allclose(w_num, k.omega_nb_b, atol=1e-8)
    np.testing.assert_allclose((kp.v_n - km.v_n) / (2 * h), k.dv_n, atol=1e-7)
    fr = LocalFrame(55.7, 37.53, 150.0)
    H = 0.01

    def p_w(tt):
        q = traj.kinematics(tt)
        return fr.geodetic_to_w(q.lat_deg, q.lon_deg, q.h_m)

    dp = (-p_w(t + 2 * H) + 8 * p_w(t + H) - 8 * p_w(t - H) + p_w(t - 2 * H)) / (12 * H)  # O(H^4)
    v_w = np.einsum("nij,nj->ni", fr.R_wn(k.lat_deg, k.lon_deg), k.v_n)
    np.testing.assert_allclose(dp, v_w, atol=1e-6)


def test_left_turn_signs():
    """In a left turn the heading decreases, the gyro reads a positive z (up) rate, the specific force
    points left (+y) and the body rolls right side down (positive roll); the velocity stays along x."""
    traj = Trajectory(MotionProfile([Segment(5), Segment(10, dcourse_deg=-90), Segment(5)],
                                    InitialMotion(speed_mps=10.0)), 55.7, 37.53, 150.0)
    k = traj.kinematics(np.array([10.0]))
    r = body_rates(k)
    assert k.drph_radps[0, 2] < 0 and r["omega_ib_b"][0, 2] > 0.1 and r["f_b"][0, 1] > 1.0
    a_left = -10.0 * k.drph_radps[0, 2]  # v * (course rate), towards the centre of the turn
    assert np.degrees(k.rph_rad[0, 0]) == pytest.approx(0.4 * a_left, rel=1e-12)
    v_b = k.R_nb[0].T @ k.v_n[0]
    np.testing.assert_allclose(v_b, [10.0, 0.0, 0.0], atol=1e-12)  # non-holonomic constraint


def test_vehicle_standing_still_for_an_hour():
    traj = Trajectory(MotionProfile([Segment(3600.0)], InitialMotion(course_deg=123.0)), 55.7, 37.53, 150.0)
    t = np.arange(0, 3601, 1.0)
    gyro, accel = ideal_imu(traj, t, 1.0)
    kin = traj.kinematics(t)
    R = kin.R_nb
    np.testing.assert_allclose(gyro, np.einsum("nji,nj->ni", R, earth_rate_n(kin.lat_deg)), atol=1e-17)
    np.testing.assert_allclose(accel, np.einsum("nji,nj->ni", R, -gravity_n(kin.lat_deg, kin.h_m)), atol=1e-13)
    assert np.ptp(kin.lat_rad) == 0 and np.ptp(kin.h_m) == 0


def _gtsam_check(traj, frame, t_starts, rate, substeps=1):
    """Predict 1 s intervals with GTSAM from error-free IMU samples; residuals against the truth and
    GTSAM's own first-order integration error bound.

    GTSAM integrates each sample with the body attitude at the *start* of the sample, which misses
    the velocity increment (omega x f) dt^2 / 2 per sample (the 'rotation compensation' of strapdown
    algorithms; mean rates cannot restore it).  Its bound over the interval is
    B_v = sum_k |omega_k x f_k| dt^2 / 2, and B_p = sum_k |omega_k x f_k| dt^2 / 2 * (t_j - t_k).
    Splitting each sample into ``substeps`` equal steps divides this error by ``substeps``.

    GTSAM 4.3's predict applies the centrifugal term -Omega x (Omega x p_i) itself (see
    test_gtsam_predict_applies_the_centrifugal_term); normal gravity already holds it, so we add
    Omega x (Omega x p_i) to n_gravity to count it once.
    """
    dt = 1.0 / rate
    n = int(round(rate))
    k0 = np.round(np.asarray(t_starts) * rate).astype(np.int64)
    t_samples = ((k0[:, None] + np.arange(1, n + 1)[None, :]) / rate).ravel()
    gyro, accel = ideal_imu(traj, t_samples, dt)
    gyro, accel = gyro.reshape(len(k0), n, 3), accel.reshape(len(k0), n, 3)
    W = frame.omega_ie_w

    def state(t):
        k = traj.kinematics(np.array(t))
        R_wn = frame.R_wn(k.lat_deg, k.lon_deg)
        return R_wn @ k.R_nb, frame.geodetic_to_w(k.lat_deg, k.lon_deg, k.h_m), np.einsum("nij,nj->ni", R_wn, k.v_n)

    ti = k0 / rate
    Ri, pi, vi = state(ti)
    Rj, pj, vj = state((k0 + n) / rate)
    out = []
    for m in range(len(k0)):
        g_w = frame.gravity_w(0.5 * (pi[m] + pj[m])) + np.cross(W, np.cross(W, pi[m]))
        params = gtsam.PreintegrationParams(g_w)
        params.setAccelerometerCovariance(1e-12 * np.eye(3))
        params.setGyroscopeCovariance(1e-12 * np.eye(3))
        params.setIntegrationCovariance(1e-12 * np.eye(3))
        params.setOmegaCoriolis(W)
        pim = gtsam.PreintegratedImuMeasurements(params, gtsam.imuBias.ConstantBias())
        for w, f in zip(gyro[m], accel[m], strict=False):
            for _ in range(substeps):
                pim.integrateMeasurement(f, w, dt / substeps)
        pred = pim.predict(gtsam.NavState(gtsam.Rot3(Ri[m]), pi[m], vi[m]), gtsam.imuBias.ConstantBias())
        c = 0.5 * np.linalg.norm(np.cross(gyro[m], accel[m]), axis=1) * dt**2 / substeps
        t_left = (n - np.arange(1, n + 1)) * dt
        out.append((np.linalg.norm(pred.position() - pj[m]), np.linalg.norm(pred.velocity() - vj[m]),
                    np.linalg.norm(log_so3(pred.attitude().matrix().T @ Rj[m])), c.sum(), (c * t_left).sum()))
    return np.array(out)


TOL_P, TOL_V, TOL_R = 1e-3, 1e-3, 1e-6


@pytest.mark.slow
def test_ideal_imu_through_gtsam_car():
    sc = PRESETS["car-s1"]
    route = sc.route()
    traj = Trajectory(route.profile, sc.origin_lat_deg, sc.origin_lon_deg, sc.origin_h_m, sc.vehicle, t_end_s=3600.0)
    frame = LocalFrame(sc.origin_lat_deg, sc.origin_lon_deg, sc.origin_h_m)
    sharp = [r for r in route.profile.segment_table() if abs(r["dcourse_deg"]) >= 60]
    assert len(sharp) >= 5  # junction turns, ramps, the U-turn
    t_sharp = np.concatenate([np.arange(np.floor(r["t0_s"]), np.ceil(r["t1_s"])) for r in sharp])
    t_all = np.union1d(np.arange(0.0, 3599.0, 9.0), t_sharp)
    r = _gtsam_check(traj, frame, t_all, 200.0)
    assert np.all(r[:, 0] < TOL_P + r[:, 4]), r[:, [0, 4]].max(axis=0)
    assert np.all(r[:, 1] < TOL_V + r[:, 3]), r[:, [1, 3]].max(axis=0)
    assert np.all(r[:, 2] < TOL_R)
    calm = r[:, 3] < 1e-5  # straight, stops, gentle curves: GTSAM's integration error is negligible
    assert calm.sum() > 250 and np.all(r[calm, 0] < 0.1 * TOL_P) and np.all(r[calm, 1] < 0.1 * TOL_V)
    # on the sharpest intervals, 16 sub-steps per sample make the strict tolerances hold everywhere
    worst = t_all[np.argsort(r[:, 3])[-6:]]
    r16 = _gtsam_check(traj, frame, worst, 200.0, substeps=16)
    assert np.all(r16[:, 0] < TOL_P) and np.all(r16[:, 1] < TOL_V) and np.all(r16[:, 2] < TOL_R)


def test_ideal_imu_through_gtsam_fast_flight_far_from_origin():
    """250 m/s for 300 km (gravity there is 2.7 deg away from the origin's vertical), then a climb
    and a coordinated turn; checked through GTSAM from 297 km to 320 km."""
    prof = MotionProfile([Segment(1200.0), Segment(20.0, dgamma_deg=3.0), Segment(20.0, dgamma_deg=-3.0),
                          Segment(60.0, dcourse_deg=-30.0), Segment(20.0)],
                         InitialMotion(speed_mps=250.0, course_deg=60.0))
    traj = Trajectory(prof, 55.7, 37.53, 10000.0, VehicleModel(roll_deg_per_mps2=-np.degrees(1.0) / 9.81))
    frame = LocalFrame(55.7, 37.53, 150.0)
    k = traj.kinematics(np.array([1190.0]))
    assert np.linalg.norm(frame.geodetic_to_w(k.lat_deg, k.lon_deg, k.h_m)) > 295e3
    r = _gtsam_check(traj, frame, np.arange(1190.0, 1319.0, 2.0), 200.0)
    assert np.all(r[:, 0] < TOL_P + r[:, 4]) and np.all(r[:, 1] < TOL_V + r[:, 3]) and np.all(r[:, 2] < TOL_R)
    straight = r[:, 3] < 1e-5  # straight and level: GTSAM's integration error is negligible
    assert straight.sum() >= 5 and np.all(r[straight, 0] < 0.1 * TOL_P) and np.all(r[straight, 1] < 0.1 * TOL_V)


def test_gtsam_predict_applies_the_centrifugal_term():
    """Documents a GTSAM 4.3 behaviour the estimator must know: predict() adds -Omega x (Omega x p_i)
    (the 'second-order Coriolis' term, not switchable from Python), so a gravity vector that already
    holds the centrifugal acceleration (normal gravity) counts its position-dependent part twice:
    Omega^2 |p| ~ 1.6e-3 m/s^2 at 300 km, 1e-4 m/s^2 at 18 km."""
    W = LocalFrame(55.7, 37.53, 150.0).omega_ie_w
    params = gtsam.PreintegrationParams(np.array([0.0, 0.0, -9.8]))
    params.setOmegaCoriolis(W)
    pim = gtsam.PreintegratedImuMeasurements(params, gtsam.imuBias.ConstantBias())
    for _ in range(100):
        pim.integrateMeasurement(np.array([0.0, 0.0, 9.8]), np.zeros(3), 0.01)
    zero = gtsam.imuBias.ConstantBias()
    p = np.array([3e5, 1e5, 0.0])
    a = pim.predict(gtsam.NavState(gtsam.Rot3(), np.zeros(3), np.zeros(3)), zero)
    b = pim.predict(gtsam.NavState(gtsam.Rot3(), p, np.zeros(3)), zero)
    np.testing.assert_allclose(b.velocity() - a.velocity(), -np.cross(W, np.cross(W, p)), rtol=1e-3)


# --- sensor axes ----------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_imu_axes_frd(tmp_path):
    flu = simulate("car-s1", tmp_path / "flu", duration_s=300, imu_errors=False)
    frd = simulate("car-s1", tmp_path / "frd", duration_s=300, imu_errors=False, imu_axes="FRD")
    assert yaml.safe_load((frd / "dataset.yaml").read_text())["imu"]["axes"] == "FRD"
    a, b = read_dataset(flu), read_dataset(frd)
    np.testing.assert_allclose(a.imu.gyro_radps, b.imu.gyro_radps, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(a.imu.accel_mps2, b.imu.accel_mps2, rtol=1e-9, atol=1e-12)
    raw = np.genfromtxt(frd / "imu.csv", delimiter=",", names=True)
    np.testing.assert_allclose(raw["az_mps2"][:10], -a.imu.accel_mps2[:10, 2], rtol=1e-9)
    assert "ideal (error-free)" in (frd / "README.md").read_text()
