"""Vehicles without IMU (issue 8): kinematic backbone, wheel odometry, ranges to known / uncertain /
unknown beacons, offsets, robust kernels with GNC, outputs (residuals.csv)."""
from __future__ import annotations

import gtsam
import numpy as np
import pandas as pd
import pytest
from ranging_helpers import horizontal_rms, range_options, robot_dataset

from fgnav.io.dataset import read_dataset
from fgnav.pipeline import run


@pytest.fixture(scope="module")
def known(tmp_path_factory):
    d = robot_dataset(tmp_path_factory.mktemp("known") / "ds", duration_s=40.0)
    rec = read_dataset(d)
    out = tmp_path_factory.mktemp("known_out")
    sol, summary = run(rec, out, range_options())
    return rec, sol, summary, out


def test_known_beacons_with_wheels(known):
    rec, sol, summary, out = known
    # 4 beacons around a 12 m x 10 m area (HDOP ~1) with 0.05 m ranges at 10 Hz and good odometry:
    # the error must stay well inside the ranges' own sigma
    assert horizontal_rms(sol, rec) < 0.05
    assert summary["dataset"]["imu_samples"] == 0 and summary["factors"]["wheel_odometry"] > 0
    assert "grid search" in summary["alignment"]["method"]
    # heading: truth heading is the robot's; 3-sigma consistency of the smoothed heading
    from fgnav.evaluate import evaluate

    m, e = evaluate(sol.navigation_table(), rec.truth)
    assert m["within_3sigma"]["heading"] > 0.95 and m["within_3sigma"]["e"] > 0.95


def test_outputs_include_residuals_table(known):
    rec, sol, summary, out = known
    r = pd.read_csv(out / "residuals.csv")
    assert list(r.columns) == ["t_s", "sensor", "residual_sigma", "dof", "weight"]
    assert set(r["sensor"]) == {"ranges", "wheels"}
    assert (r["t_s"].diff().dropna() >= 0).all()
    rr = r[r["sensor"] == "ranges"]
    # whitened range residuals of a correct model: RMS about 1 (chi-square, 400 ranges: +-15 %)
    assert 0.7 < float(np.sqrt(np.mean(rr["residual_sigma"] ** 2))) < 1.3
    for f in ("range_residuals.csv", "range_beacons.csv", "trajectory.csv", "summary.json"):
        assert (out / f).is_file()


@pytest.mark.slow
def test_range_only_slam_is_initialised_without_guessing(tmp_path):
    """Unknown beacons, no absolute information: the first pose defines the map; after a rigid
    alignment the trajectory and the beacons match the truth (same 0.05 m ranges as above), for every seed."""
    from ranging_helpers import BEACONS

    from fgnav.evaluate_ranging import beacon_errors, horizontal_errors

    for seed in (0, 1, 2):
        rec = read_dataset(robot_dataset(tmp_path / f"s{seed}", duration_s=30.0, seed=seed, beacons="unknown"))
        sol, summary = run(rec, None, range_options())
        h = horizontal_errors(sol.navigation_table(), rec.truth, rec.frame, align=True)
        assert h["rms_m"] < 0.05, seed
        be = beacon_errors(sol.tables["range_beacons"], {b[0]: b[1:] for b in BEACONS}, h["_align"])
        assert len(be) == 4 and max(be.values()) < 0.1, (seed, be)
        assert any("initialised by a global search over the range circles" in d for d in summary["diagnostics"])


def test_range_offset_is_estimated_with_its_estimability(tmp_path):
    rec = read_dataset(robot_dataset(tmp_path / "o", duration_s=30.0, offset_m=0.3, offset_per="sensor"))
    sol, _ = run(rec, None, range_options())
    cal = sol.tables["range_calibration"].iloc[0]
    assert cal["state"] == "offset (sensor)"
    # within 4 sigma of the true 0.3 m, and the data determine it far better than its 0.5 m prior
    assert abs(cal["value"] - 0.3) < 4 * cal["sigma"]
    assert cal["estimability"] > 0.9
    assert "ranges.offset_sensor" in set(sol.tables["calibration"]["name"])


@pytest.mark.slow
def test_gnc_rejects_outliers(tmp_path):
    """15 % of the ranges carry +2 m (40 sigma): least squares is pulled, Tukey with GNC is not."""
    rec = read_dataset(robot_dataset(tmp_path / "g", duration_s=30.0, outlier_fraction=0.15))
    ls, _ = run(rec, None, range_options(robust="none"))
    gnc, s = run(rec, None, range_options(robust="tukey", robust_threshold=4.685, gnc=True))
    e_ls, e_gnc = horizontal_rms(ls, rec), horizontal_rms(gnc, rec)
    assert e_gnc < 0.05 < e_ls
    w = gnc.tables["range_residuals"]
    big = np.abs(w["residual_sigma"]) > 10
    assert big.sum() > 0 and (w["weight"][big] < 0.05).all()
    assert s["options"]["solver"]["max_outer_iterations"] >= 13  # raised for the GNC schedule


def test_gauge_and_planar_motion_model():
    """The motion model is exact: zero-input ImuFactors predict p + v dt, v with the WNA covariance."""
    from fgnav.graph.kinematic import _SUBSTEPS
    from fgnav.options import KinematicOptions

    k = KinematicOptions()
    prm = gtsam.PreintegrationParams(np.zeros(3))
    q = k.accel_h_mps2_per_sqrt_hz
    prm.setAccelerometerCovariance(np.eye(3) * q * q)
    prm.setGyroscopeCovariance(np.eye(3) * 1e-6)
    prm.setIntegrationCovariance(np.eye(3) * 1e-16)
    pim = gtsam.PreintegratedImuMeasurements(prm, gtsam.imuBias.ConstantBias())
    dt = 0.8
    for _ in range(_SUBSTEPS):
        pim.integrateMeasurement(np.zeros(3), np.zeros(3), dt / _SUBSTEPS)
    C = pim.preintMeasCov()
    # continuous white-noise acceleration: q^2 dt^3/3, q^2 dt^2/2, q^2 dt; discretisation error 1/(4 N^2)
    assert C[3, 3] == pytest.approx(q * q * dt**3 / 3, rel=1e-3)
    assert C[3, 6] == pytest.approx(q * q * dt**2 / 2, rel=1e-9)
    assert C[6, 6] == pytest.approx(q * q * dt, rel=1e-9)
    ns = pim.predict(gtsam.NavState(gtsam.Rot3.Yaw(0.7), np.array([1.0, 2, 3]), np.array([4.0, -1, 0.5])),
                     gtsam.imuBias.ConstantBias())
    assert np.allclose(ns.position(), [1 + 4 * dt, 2 - dt, 3 + 0.5 * dt]) and np.allclose(ns.velocity(), [4, -1, 0.5])
