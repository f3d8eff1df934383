"""The DTW distance in ``fgnav evaluate`` (docs/pedestrian.md#dtw-distance): estimate against truth and,
for a two-foot folder, left against right, checked on cases computable by hand."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from fgnav.cli import main
from fgnav.earth import LocalFrame
from fgnav.evaluate_dtw import MAX_SAMPLES, dtw, dtw_to_truth
from fgnav.recording import Truth

FRAME = LocalFrame(47.0, 8.0, 400.0)
D_M = 0.37  #: the lateral offset of the parallel line [m]


def _line(t_s, offset_n_m=0.0):
    """A walk east at 1.3 m/s, offset north; geodetic."""
    p = np.column_stack([1.3 * t_s, np.full(len(t_s), offset_n_m), np.zeros(len(t_s))])
    return FRAME.w_to_geodetic(p)


def _table(t_s, offset_n_m=0.0, lag_s=0.0) -> pd.DataFrame:
    """trajectory.csv's position columns of :func:`_line`, the same path walked ``lag_s`` later."""
    lat, lon, h = _line(t_s, offset_n_m)
    p = FRAME.geodetic_to_w(lat, lon, h)
    return pd.DataFrame({"t_s": t_s + lag_s, "lat_deg": lat, "lon_deg": lon, "h_m": h,
                         "e_m": p[:, 0], "n_m": p[:, 1], "u_m": p[:, 2]})


def test_parallel_lines_d_apart_have_mean_d():
    t = np.arange(0, 60, 0.1)
    traj = _table(t)
    truth = Truth(t, *_line(t, offset_n_m=D_M), None, None)
    r = dtw_to_truth(traj, truth)
    # every matched pair is D apart and no path can do better: mean D, sqrt(sum D^2) = D sqrt(path length)
    assert r["dtw_mean_m"] == pytest.approx(D_M, abs=1e-6)
    assert r["dtw_m"] == pytest.approx(D_M * np.sqrt(r["path_length"]), rel=1e-6)


def test_a_time_shifted_copy_is_zero_and_a_shifted_parallel_line_is_d():
    t = np.arange(0, 60, 0.1)
    p = np.column_stack([1.3 * t, np.zeros_like(t)])
    assert dtw(t, p, t + 2.5, p)["dtw_mean_m"] == pytest.approx(0.0, abs=1e-9)  # the same path walked 2.5 s later
    q = p + [0.0, D_M]
    assert dtw(t, p, t + 2.5, q)["dtw_mean_m"] == pytest.approx(D_M, abs=1e-9)


def test_too_long_tracks_are_not_compared_and_say_why():
    t = np.arange(0, (MAX_SAMPLES + 10) / 10.0, 0.1)
    p = np.column_stack([t, t])
    r = dtw(t, p, t, p)
    assert r["dtw_m"] is None and "cost matrix" in r["skipped"]


def test_fgnav_evaluate_writes_both_dtws_for_a_two_foot_folder(tmp_path):
    t = np.arange(0, 40, 0.1)
    out = tmp_path / "run"
    out.mkdir()
    left = _table(t)
    right = _table(t, offset_n_m=D_M, lag_s=0.5)  # the other foot: D to the side, half a second behind
    left.to_csv(out / "trajectory.csv", index=False)
    left.to_csv(out / "trajectory_left.csv", index=False)
    right.to_csv(out / "trajectory_right.csv", index=False)
    lat, lon, h = _line(t)
    pd.DataFrame({"t_s": t, "lat_deg": lat, "lon_deg": lon, "h_m": h}).to_csv(tmp_path / "truth.csv", index=False)
    assert main(["evaluate", str(out), "--truth", str(tmp_path / "truth.csv"), "--no-plots", "--dtw"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["dtw"]["dtw_m"] == pytest.approx(0.0, abs=1e-6)  # the estimate is the truth
    assert m["dtw_feet"]["feet"] == ["left", "right"]
    assert m["dtw_feet"]["dtw_mean_m"] == pytest.approx(D_M, abs=1e-6)


def test_a_walk_gets_the_dtw_by_itself_and_another_run_only_with_dtw(tmp_path):
    t = np.arange(0, 20, 0.1)
    out = tmp_path / "run"
    out.mkdir()
    _table(t).to_csv(out / "trajectory.csv", index=False)
    lat, lon, h = _line(t, offset_n_m=D_M)
    pd.DataFrame({"t_s": t, "lat_deg": lat, "lon_deg": lon, "h_m": h}).to_csv(tmp_path / "truth.csv", index=False)
    args = ["evaluate", str(out), "--truth", str(tmp_path / "truth.csv"), "--no-plots"]
    assert main(args) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["dtw"] is None and m["dtw_feet"] is None  # not a walk: no cost matrix spent
    (out / "summary.json").write_text(json.dumps({"pedestrian": {"feet": ["left"]}}))  # a one-foot walk's run
    assert main(args) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["dtw_feet"] is None
    assert m["dtw"]["dtw_mean_m"] == pytest.approx(D_M, abs=1e-6)
