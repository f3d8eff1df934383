"""Automatic alignment: gyrocompassing on a disturbed base, baseline heading at standstill, unobservable heading."""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from helpers import NOISE

from fgnav.alignment import (
    align,
    gravity_integral_n0,
    gyrocompass_plain,
    gyrocompass_sigma_deg,
    inertial_frame_fit,
)
from fgnav.earth import OMEGA_IE_RADPS, LocalFrame, normal_gravity
from fgnav.evaluate import interpolate_truth
from fgnav.graph.initial import chain_attitude
from fgnav.graph.problem import Problem
from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions
from fgnav.transform import R_nb_to_euler, euler_to_R_nb, log_so3, wrap_deg


def _align(rec, **opts):
    p = Problem(rec, RunOptions(progress=False, **opts))
    return p, align(p, lambda R, bg, i: chain_attitude(p, R, bg, i))


@pytest.fixture(scope="module")
def s10_ideal(tmp_path_factory):
    """300 s of static-align-s10 with error-free sensors: only the disturbances remain."""
    from fgnav.sim import simulate

    return read_dataset(simulate("static-align-s10", tmp_path_factory.mktemp("s10") / "ds", seed=1, duration_s=300.0,
                                 imu_errors=False, gnss={"errors": False}))


def test_inertial_frame_fit_is_exact_without_disturbances():
    # synthetic: a body at rest, attitude R0, exact integrated specific force -> the fit returns R0
    lat = 48.0
    g = float(normal_gravity(lat, 0.0))
    t = np.arange(0.0, 600.0, 1.0)
    R0 = euler_to_R_nb(2.0, -1.0, 77.0)
    V_b0 = gravity_integral_n0(t, lat, g) @ R0  # rows: R0^T V_n0
    R, cos_lat = inertial_frame_fit(t, V_b0 + [0.01, -0.02, 0.005], lat, g)  # plus an unknown start velocity
    assert np.degrees(np.abs(log_so3(R.T @ R0))).max() < 1e-7  # round-off of a 1e4 m/s integral
    assert np.degrees(np.arccos(cos_lat)) == pytest.approx(lat, abs=1e-3)  # the dropped (W t)^2/6 term: 3e-4 deg


@pytest.mark.slow
def test_gyrocompassing_on_a_disturbed_base_does_not_follow_the_disturbances(s10_ideal):
    rec = s10_ideal
    p, al = _align(rec)
    assert al.heading_method == "gyrocompass" and al.heading_observable
    g = al.details["gyrocompass"]
    _, lat, _, _, vel, R_true = interpolate_truth(rec.truth, p.t_kf)
    h_true = R_nb_to_euler(R_true[0])[2]
    err = wrap_deg(al.rph_deg[2] - h_true)
    # the only error left is the disturbance's velocity (the IMU's sway and crew motion), which the fit sees
    # as a perturbation E of the integrated specific force; the east signal is S(t) = g cos(lat) (1 - cos W t) / W.
    # A least-squares rotation moves by at most |E| / |S| (centred norms over the fit's times), doubled for margin.
    i_end = int(np.searchsorted(p.t_kf, al.static_until_s, side="right"))
    t = p.t_kf[:i_end] - p.t_kf[0]
    S = 9.8 * np.cos(np.radians(lat[0])) * (1 - np.cos(OMEGA_IE_RADPS * t)) / OMEGA_IE_RADPS
    E = vel[:i_end, :2] - vel[:i_end, :2].mean(axis=0)
    bound = 2 * np.degrees(np.linalg.norm(E) / np.linalg.norm(S - S.mean()))
    assert abs(err) < bound
    assert abs(g["latitude_error_deg"]) < 2 * bound / np.sin(np.radians(lat[0]))
    # plain averaging follows them: its error is the net rotation of the swaying body over the window divided
    # by T, seen as an Earth rate.  Removing that (known from the truth) explains 90 % of its error.
    m = (rec.imu.t_s > p.t_kf[0]) & (rec.imu.t_s <= p.t_kf[i_end - 1])
    f, w = rec.imu.accel_mps2[m].mean(axis=0), rec.imu.gyro_radps[m].mean(axis=0)
    net = log_so3(R_true[0].T @ R_true[i_end - 1]) / (p.t_kf[i_end - 1] - p.t_kf[0])
    R_plain, _ = gyrocompass_plain(f, w)
    R_fixed, _ = gyrocompass_plain(f, w - net)
    e_plain = wrap_deg(R_nb_to_euler(R_plain)[2] - h_true)
    e_fixed = wrap_deg(R_nb_to_euler(R_fixed)[2] - h_true)
    assert abs(e_plain) > 10 * bound
    assert abs(e_fixed) < 0.1 * abs(e_plain)
    assert g["plain_average"]["heading_deg"] == pytest.approx(R_nb_to_euler(R_plain)[2], abs=1e-6)


def test_predicted_gyrocompass_sigma_formula():
    from fgnav.config import ImuNoise
    from fgnav.sim.static_align import NAV_GRADE

    n = ImuNoise(**{k: v for k, v in NAV_GRADE.items() if k != "rate_hz"})
    s = gyrocompass_sigma_deg(n, 1200.0, 55.7)
    # sqrt(0.003^2 + 0.001^2 + (0.002 deg/sqrt(h) / sqrt(1/3 h))^2) deg/h over W cos(lat) = 8.47 deg/h
    e = np.sqrt(0.003**2 + 0.001**2 + 0.002**2 * 3.0) / (15.041067 * np.cos(np.radians(55.7)))
    assert s == pytest.approx(np.degrees(e), rel=0.02)  # plus the small tilt term (25 micro-g * tan(lat))
    mems = ImuNoise(**NOISE)
    assert gyrocompass_sigma_deg(mems, 1200.0, 55.7) > 30.0  # a MEMS gyro cannot see the Earth rate


def _static_mems(folder: Path, duration_s=40.0, rate_hz=100.0, lever=(0.0, 0.0, 1.2), seed=0, rph=(0.0, 0.0, 57.0),
                 noise=1.0) -> Path:
    """A MEMS IMU standing still (exact data plus ``noise`` times the MEMS noise), GNSS antenna straight above it."""
    folder.mkdir(parents=True, exist_ok=True)
    fr = LocalFrame(55.7, 37.5, 150.0)
    rng = np.random.default_rng(seed)
    t = np.arange(1, int(round(duration_s * rate_hz)) + 1) / rate_hz
    R_wb = fr.R_wn(55.7, 37.5) @ euler_to_R_nb(*rph)
    f_b = np.tile(-fr.gravity_w(np.zeros(3)) @ R_wb, (len(t), 1)) + noise * rng.normal(0, 0.004 * np.sqrt(rate_hz), (len(t), 3))
    w_b = np.tile(R_wb.T @ fr.omega_ie_w, (len(t), 1)) + noise * rng.normal(0, np.radians(0.0085) * np.sqrt(rate_hz), (len(t), 3))
    pd.DataFrame(dict(t_s=t, wx_radps=w_b[:, 0], wy_radps=w_b[:, 1], wz_radps=w_b[:, 2],
                      ax_mps2=f_b[:, 0], ay_mps2=f_b[:, 1], az_mps2=f_b[:, 2])).to_csv(folder / "imu.csv", index=False)
    tg = np.arange(1.0, duration_s + 1e-9, 1.0)
    pa = np.tile(R_wb @ np.asarray(lever), (len(tg), 1)) + noise * rng.normal(0, 0.5, (len(tg), 3))
    lat, lon, h = fr.w_to_geodetic(pa)
    pd.DataFrame(dict(t_s=tg, lat_deg=lat, lon_deg=lon, h_m=h, sigma_e_m=0.5, sigma_n_m=0.5, sigma_u_m=0.5,
                      ve_mps=noise * rng.normal(0, 0.05, len(tg)), vn_mps=noise * rng.normal(0, 0.05, len(tg)), sigma_v_mps=0.05)
                 ).to_csv(folder / "gnss.csv", index=False)
    cfg = dict(name="static", origin=dict(lat_deg=55.7, lon_deg=37.5, h_m=150.0),
               imu=dict(file="imu.csv", rate_hz=rate_hz, axes="FLU", noise=NOISE),
               gnss=dict(file="gnss.csv", lever_arm_b_m=list(lever)))
    (folder / "dataset.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    return folder


@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_static_mems_without_baseline_heading_unobservable_marginal_at_prior(tmp_path, noise):
    from fgnav.pipeline import run

    rec = read_dataset(_static_mems(tmp_path / "ds", noise=noise))
    sol, summary = run(rec, None, RunOptions(progress=False))
    al = summary["alignment"]
    assert al["heading_method"] == "none" and not al["heading_observable"]
    assert "heading unobservable until motion" in al["method"]
    msg = [d for d in summary["diagnostics"] if "heading unobservable until motion" in d]
    assert msg, summary["diagnostics"]
    prior = RunOptions().init.prior_attitude_deg
    sig = al["details"]["smoothed_sigma_rph_deg_t0"]
    assert sig[0] < 1.0 and sig[1] < 1.0  # roll and pitch are levelled
    if noise == 0.0:
        # nothing informs the heading: gravity and a vertical lever arm do not change with it, and a MEMS
        # gyro's 100 deg/h bias prior hides the 8.5 deg/h horizontal Earth rate (information ratio
        # (8.5/100)^2 x (prior in rad)^2 ~ 2e-4, i.e. 1e-4 on the sigma); the bound allows ten times that
        assert sig[2] == pytest.approx(prior, rel=1e-3)
    else:
        # with noisy data the estimate has small velocity changes between keyframes, and the IMU factors
        # linearised there "see" the heading through them (a rotation d_psi about the vertical moves a
        # predicted velocity change dv by |dv_horizontal| d_psi, whitened by the accelerometer noise
        # sqrt(q dt)).  That information is at most sum |dv_h|^2 / (q dt): the marginal lies between the
        # prior and the sigma this bound gives
        q = rec.config.imu.noise.accel_white_mps2_sqrt_hz ** 2
        dv = np.diff(sol.v_w[:, :2], axis=0)
        info = np.sum(np.sum(dv**2, axis=1) / (q * np.diff(sol.t_s)))
        floor = np.degrees(1.0 / np.sqrt(1.0 / np.radians(prior) ** 2 + info))
        assert floor < sig[2] <= prior * (1 + 1e-3)


def test_static_mems_with_baseline_gets_heading_at_standstill(tmp_path):
    from fgnav.sim import simulate

    rec = read_dataset(simulate("dual-antenna-s4", tmp_path / "ds", seed=2, duration_s=55.0))  # the cart at standstill
    p, al = _align(rec)
    assert al.heading_method == "baseline" and al.heading_observable and "at standstill" in al.method
    _, _, _, _, _, R = interpolate_truth(rec.truth, p.t_kf[:1])
    err = wrap_deg(al.rph_deg[2] - R_nb_to_euler(R[0])[2])
    assert abs(err) < 4 * al.sigma_rph_deg[2]  # its own predicted sigma (robust mean of the epochs), 4 sigma
