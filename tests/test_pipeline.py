"""End to end: the bundled demo drive through the command line, its outputs and its accuracy."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fgnav.cli import main
from fgnav.solution import NAV_COLUMNS

DEMO = Path(__file__).resolve().parents[1] / "data" / "car-s1-demo"


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    assert main(["run", str(DEMO), "--out", str(out), "-q"]) == 0
    assert main(["evaluate", str(out), "--truth", str(DEMO / "truth.csv")]) == 0
    return out


@pytest.mark.slow
def test_outputs_exist_and_are_complete(demo_out):
    for f in ("trajectory.csv", "imu_bias.csv", "gnss_residuals.csv", "trajectory.tum", "summary.json",
              "trajectory.png", "metrics.json", "errors.csv", "errors.png"):
        assert (demo_out / f).is_file(), f
    assert not list(demo_out.glob(".*.tmp")), "temporary files left behind"
    tab = pd.read_csv(demo_out / "trajectory.csv")
    assert list(tab.columns) == list(NAV_COLUMNS)
    assert np.isfinite(tab.to_numpy()).all()
    assert ((tab.heading_deg >= 0) & (tab.heading_deg < 360)).all()
    tum = np.loadtxt(demo_out / "trajectory.tum")
    assert tum.shape == (len(tab), 8) and np.allclose(np.linalg.norm(tum[:, 4:], axis=1), 1.0)
    assert np.allclose(tum[:, 1:4], tab[["e_m", "n_m", "u_m"]].to_numpy(), atol=1e-6)
    bias = pd.read_csv(demo_out / "imu_bias.csv")
    assert {"bgz_deg_per_h", "sigma_bgz_deg_per_h", "baz_mps2", "sigma_baz_mps2"} <= set(bias.columns)


@pytest.mark.slow
def test_summary_records_settings_timings_and_factor_counts(demo_out):
    s = json.loads((demo_out / "summary.json").read_text())
    assert s["solver"]["lm_iterations"] >= 1 and s["solver"]["keyframes"] == len(pd.read_csv(demo_out / "trajectory.csv"))
    assert set(s["factors"]) >= {"imu_preintegrated", "gnss_position", "gnss_velocity", "imu_bias_process"}
    assert s["factors"]["gnss_position"] == s["dataset"]["gnss_epochs_used"]
    assert s["timings_s"]["total_s"] > 0 and s["real_time_factor"] > 1
    assert s["options"]["keyframes"]["max_interval_s"] == 1.0
    assert "levelling" in s["alignment"]["method"]


@pytest.mark.slow
def test_metrics_have_the_documented_keys_and_meet_s1_roll_pitch(demo_out):
    m = json.loads((demo_out / "metrics.json").read_text())
    for k in ("horiz_rms_m", "vert_rms_m", "vel_rms_mps", "roll_rms_deg", "pitch_rms_deg", "heading_rms_deg",
              "horiz_max_m", "vert_max_m", "vel_max_mps", "roll_max_deg", "pitch_max_deg", "heading_max_deg",
              "anees_position", "anees_velocity", "anees_attitude", "outages", "outage_horiz_drift_rms_m"):
        assert k in m and m[k] is not None, k
    # the S1 requirement: roll and pitch to 0.1 deg
    assert m["roll_rms_deg"] < 0.1 and m["pitch_rms_deg"] < 0.1
    assert len(m["outages"]) >= 1 and all(o["max_horiz_m"] > 0 for o in m["outages"])


@pytest.mark.slow
def test_outputs_replaced_atomically_on_rerun(demo_out, tmp_path):
    # a second run into the same folder replaces the files; a failing run leaves them intact
    before = (demo_out / "trajectory.csv").read_bytes()
    bad = tmp_path / "bad"
    bad.mkdir()
    assert main(["run", str(bad), "--out", str(demo_out), "-q"]) == 2  # no dataset.yaml: a configuration error
    assert (demo_out / "trajectory.csv").read_bytes() == before
