"""Comparison harness and Monte Carlo on Dask."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from fgnav.cli import main
from fgnav.compare import (
    METHODS,
    CompareOptions,
    compare,
    method_function,
    parse_methods,
)
from fgnav.errors import FgnavError
from fgnav.montecarlo import MonteCarloOptions, montecarlo
from fgnav.options import RunOptions
from fgnav.sim import simulate

METRICS = ("horiz_rms_m", "vert_rms_m", "vel_rms_mps", "heading_rms_deg", "horiz_max_m", "anees_position",
           "anees_velocity", "anees_attitude", "outage_horiz_drift_rms_m", "time_ratio", "real_time_factor")


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A 200 s car-s1 at 50 Hz with one withheld GNSS outage applied by the harness."""
    return simulate("car-s1", tmp_path_factory.mktemp("cmp") / "ds", seed=2, duration_s=200.0, imu_rate_hz=50.0)


@pytest.mark.slow
def test_compare_writes_every_method_metrics(small, tmp_path):
    """Each method in a fresh process: comparison.json holds metrics, time ratio and peak memory of each."""
    opt = CompareOptions(run=RunOptions(progress=False, gnss={"outages": [(120.0, 20.0)]}))
    out = tmp_path / "cmp"
    summary = compare(small, "batch,ekf,rts", out, opt)
    data = json.loads((out / "comparison.json").read_text())
    assert set(data["methods"]) == {"batch", "ekf", "rts"}
    assert any(a <= 120.0 and b >= 140.0 for a, b in data["gnss_outages"])  # gaps between the epochs kept
    for name, m in data["methods"].items():
        assert "error" not in m, m
        for k in METRICS:
            assert m[k] is not None, (name, k)
        assert m["peak_rss_mb"] > 50 and m["peak_rss_increase_mb"] >= 0
        assert 0 < m["time_ratio"] < 1 and abs(m["time_ratio"] * m["real_time_factor"] - 1) < 1e-9
        assert m["horiz_rms_m"] < 5.0
        assert (out / name / "trajectory.csv").is_file() and (out / name / "errors.csv").is_file()
    for g in ("position", "velocity", "attitude"):
        assert (out / f"{g}.png").stat().st_size > 10_000
    assert "horizontal RMS [m]" in (out / "comparison.txt").read_text()
    # same keyframes for every method: the tables line up
    t = [pd.read_csv(out / n / "trajectory.csv")["t_s"].to_numpy() for n in ("batch", "ekf", "rts")]
    assert np.array_equal(t[0], t[1]) and np.array_equal(t[0], t[2])
    # the smoother beats the filter through the outage
    assert summary["methods"]["rts"]["outage_horiz_drift_rms_m"] <= summary["methods"]["ekf"]["outage_horiz_drift_rms_m"]


def test_methods_registry(small, tmp_path):
    assert parse_methods("batch, ekf,ekf,rts") == ["batch", "ekf", "rts"]
    assert method_function("online") is METHODS["online"]
    with pytest.raises(FgnavError, match="unknown method"):
        parse_methods("kalman")
    assert main(["compare", str(small), "--methods", "batch,kalman", "--out", str(tmp_path / "x")]) == 2
    # a registered function is accepted like the built-in ones
    METHODS["mine"] = METHODS["ekf"]
    try:
        assert parse_methods("mine") == ["mine"]
    finally:
        del METHODS["mine"]


@pytest.mark.slow
def test_compare_runs_the_online_mode_on_the_same_keyframes(small, tmp_path):
    """``online`` in the harness: the causal fixed-lag solution, on the batch smoother's keyframes, close to it."""
    opt = CompareOptions(run=RunOptions(progress=False, online={"lag_s": 10.0}))
    out = tmp_path / "cmp-online"
    summary = compare(small, "batch,online", out, opt)
    m = summary["methods"]
    assert "error" not in m["online"], m["online"]
    for k in METRICS:
        assert m["online"][k] is not None, k
    a = pd.read_csv(out / "batch" / "trajectory.csv")
    b = pd.read_csv(out / "online" / "trajectory.csv")
    common = np.intersect1d(a["t_s"].to_numpy(), b["t_s"].to_numpy())
    assert len(common) > 0.9 * len(a)  # online keyframes start once the heading is known
    ea = a.set_index("t_s").loc[common, ["e_m", "n_m"]].to_numpy()
    eb = b.set_index("t_s").loc[common, ["e_m", "n_m"]].to_numpy()
    sig = np.hypot(a.set_index("t_s").loc[common, "sigma_e_m"], a.set_index("t_s").loc[common, "sigma_n_m"]).to_numpy()
    # the causal estimate (10 s of future data) and the full smoother differ by less than the smoother's sigma
    assert np.median(np.linalg.norm(ea - eb, axis=1) / sig) < 1.0


@pytest.mark.slow
def test_compare_cli_in_process(small, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["compare", str(small), "--methods", "ekf,rts", "--out", str(out), "--in-process", "--no-plots",
                 "--outage", "120:20"]) == 0
    text = capsys.readouterr().out
    assert "ekf" in text and "rts" in text and "tracemalloc peak" in text
    data = json.loads((out / "comparison.json").read_text())
    assert data["memory_measure"].startswith("tracemalloc")


@pytest.mark.slow
def test_montecarlo_local_cluster_reports_a_failed_run(tmp_path):
    """Four tiny runs on a local cluster of 2 workers; seed 2 has an invalid override and is reported."""
    opt = MonteCarloOptions(workers=2, duration_s=150.0, imu_rate_hz=50.0, progress=False,
                            seed_overrides={2: {"no_such_field": 1.0}})
    s = montecarlo("car-s1", 4, "ekf,rts", tmp_path / "mc", opt)
    assert s["cluster"]["workers"] == 2
    assert [f["seed"] for f in s["failures"]] == [2] and "no_such_field" in s["failures"][0]["error"]
    for name in ("ekf", "rts"):
        m = s["methods"][name]
        assert m["runs_ok"] == 3
        assert m["horiz_rms_m"]["rms_over_runs"] > 0
        a = m["anees_position"]
        assert a["runs"] == 3 and a["bounds"][0] < 1 < a["bounds"][1] and len(a["anees_ci95"]) == 2
    runs = pd.read_csv(tmp_path / "mc" / "runs.csv")
    assert set(runs["seed"]) == {0, 1, 2, 3}
    assert (runs.loc[runs.seed == 2, "status"] == "failed").all()
    assert (runs.loc[runs.seed != 2, "status"] == "ok").all()
    assert (tmp_path / "mc" / "anees.png").is_file() and (tmp_path / "mc" / "anees_rts.csv").is_file()
    saved = json.loads((tmp_path / "mc" / "montecarlo.json").read_text())
    assert saved["failures"][0]["seed"] == 2
