"""EKF re-admission of GNSS after an outage (fgnav/kalman/readmission.py, docs/kalman.md).

The built case: 300 s of car-s1 with centimetre GNSS (2 cm horizontal, no slow bias, no outliers) and a
60 s outage, the filter told IMU noise three times smaller than the data's, so that its drift over the
outage is larger than its predicted covariance and S2's gate holds it.  The figure of the issue: the
GNSS-on horizontal RMS with and without the first seconds after each GNSS gap.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from fgnav.evaluate import error_table
from fgnav.graph.problem import Problem
from fgnav.io.dataset import read_dataset
from fgnav.kalman import S2_GATE_NIS, KalmanOptions, rts_smooth
from fgnav.kalman.ekf import ErrorStateEkf
from fgnav.kalman.readmission import GnssReadmission
from fgnav.options import RunOptions
from fgnav.sim import simulate

OUTAGE = (180.0, 60.0)  # start, duration [s]
POST_S = 5.0  # seconds after a gap left out of the "clean" RMS (tools/bench/ekf_readmission.py)
RTK = {"sigma_horizontal_m": 0.02, "sigma_vertical_m": 0.04, "bias_sigma_e_m": 0.0, "bias_sigma_n_m": 0.0,
       "bias_sigma_u_m": 0.0, "outlier_probability": 0.0}


def _told(ds: Path, out: Path, noise_factor: float, outlier_m: float = 0.0) -> Path:
    """A copy of ``ds`` whose dataset.yaml states the IMU noise divided by ``noise_factor`` and whose first
    GNSS fix after the outage is moved ``outlier_m`` east."""
    out.mkdir()
    cfg = yaml.safe_load((ds / "dataset.yaml").read_text())
    for k in ("gyro_arw_deg_per_sqrt_h", "accel_vrw_mps_per_sqrt_h", "gyro_bias_instability_deg_per_h",
              "accel_bias_instability_mps2"):
        cfg["imu"]["noise"][k] /= noise_factor
    cfg["gnss"].pop("position_bias", None)
    (out / "dataset.yaml").write_text(yaml.safe_dump(cfg))
    for f in ds.iterdir():
        if f.name not in ("dataset.yaml", "gnss.csv"):
            (out / f.name).symlink_to(f)
    g = pd.read_csv(ds / "gnss.csv")
    if outlier_m:
        k = int(np.flatnonzero(g["t_s"].to_numpy() >= sum(OUTAGE))[0])
        dlon = np.degrees(outlier_m / (6378137.0 * np.cos(np.radians(g.loc[k, "lat_deg"]))))
        g.loc[k, "lon_deg"] += dlon
    g.to_csv(out / "gnss.csv", index=False, float_format="%.12g")
    return out


@pytest.fixture(scope="module")
def rtk_car(tmp_path_factory):
    return simulate("car-s1", tmp_path_factory.mktemp("rtk") / "ds", seed=3, duration_s=300.0, imu_rate_hz=100.0,
                    gnss=RTK)


def _filter(ds: Path, readmission: bool):
    rec = read_dataset(ds)
    opt = RunOptions(progress=False, without=["odometer", "nhc"])
    opt.gnss.outages = [OUTAGE]
    problem = Problem(rec, opt)
    fw = ErrorStateEkf(problem, KalmanOptions(gating="s2", readmission=readmission)).run()
    return rec, problem, fw


def _rms_on_and_clean(rec, problem, sol):
    """GNSS-on horizontal RMS, and the same without the ``POST_S`` seconds after every GNSS gap."""
    t_g = problem.gnss.gd.t_s
    back = t_g[GnssReadmission(t_g, S2_GATE_NIS).returning]
    err = error_table(sol.navigation_table(), rec.truth)
    t = err["t_s"].to_numpy()
    h = np.hypot(err["err_e_m"].to_numpy(), err["err_n_m"].to_numpy())
    on = np.isin(np.round(t, 6), np.round(t_g, 6))
    post = np.zeros(len(t), bool)
    for tb in back:
        post |= (t >= tb) & (t < tb + POST_S)
    return float(np.sqrt(np.mean(h[on] ** 2))), float(np.sqrt(np.mean(h[on & ~post] ** 2))), back


def test_drift_beyond_the_gate_is_readmitted_not_held(rtk_car, tmp_path):
    ds = _told(rtk_car, tmp_path / "told", 3.0)
    rec, problem, held = _filter(ds, readmission=False)
    # the built case is the one of the issue: S2 alone gates the returning fixes and holds the drift
    m = int(np.flatnonzero(problem.gnss.gd.t_s >= sum(OUTAGE))[0])
    assert np.nanmax(held.nu[m, :3] ** 2) > S2_GATE_NIS
    on, clean, back = _rms_on_and_clean(rec, problem, held.solution())
    assert sum(OUTAGE) in np.round(back, 6)
    assert on > 1.1 * clean, (on, clean)
    _, _, fixed = _filter(ds, readmission=True)
    on, clean, _ = _rms_on_and_clean(rec, problem, fixed.solution())
    assert on <= 1.1 * clean, (on, clean, fixed.readmitted_t_s)
    assert fixed.readmitted_t_s  # it was the re-admission, not a different filter, that did it
    rts_smooth(fixed).solution()  # the scaled prediction is a valid history for the smoother


def _h_at(rec, fw, t_s):
    err = error_table(fw.solution().navigation_table(), rec.truth)
    k = np.flatnonzero(np.isclose(err["t_s"].to_numpy(), t_s))[0]
    return float(np.hypot(err["err_e_m"].to_numpy()[k], err["err_n_m"].to_numpy()[k]))


def test_an_outlier_at_the_return_is_not_readmitted_and_not_held(rtk_car, tmp_path):
    """A consistent filter (the data's own noise) and a 20 m outlier as the first fix after the outage.
    After 60 s the filter's predicted sigma is larger than the outlier, so S2 takes it (no single fix can
    be tested there); the next fix disagrees with both the filter and the outlier, so it is not re-admitted;
    the one after agrees with it: re-admitted, the outlier is not held."""
    ds = _told(rtk_car, tmp_path / "outlier", 1.0, outlier_m=20.0)
    rec, problem, fw = _filter(ds, readmission=True)
    t_g = problem.gnss.gd.t_s
    m = int(np.flatnonzero(t_g >= sum(OUTAGE))[0])
    assert _h_at(rec, fw, t_g[m + 1]) > 0.5 * 20.0  # the outlier was taken
    assert float(t_g[m + 1]) not in fw.readmitted_t_s  # fixes m and m + 1 disagree
    assert float(t_g[m + 2]) in fw.readmitted_t_s
    assert _h_at(rec, fw, t_g[m + 3]) < 0.05 * 20.0  # less than 5 % of the outlier left
    _, _, held = _filter(ds, readmission=False)
    assert _h_at(rec, held, t_g[m + 3]) > 0.5 * 20.0  # S2 alone holds it


def test_returning_epochs_are_those_after_a_missing_epoch():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.4, 5.4, 7.0, 8.0])
    ra = GnssReadmission(t, S2_GATE_NIS)
    assert ra.returning.tolist() == [False, False, False, False, False, False, True, False]
