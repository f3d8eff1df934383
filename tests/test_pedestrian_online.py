"""The walk online (fgnav/pedestrian/online.py, docs/pedestrian.md#online): the offline walk's factors fed
in time order to the fixed-lag smoother; what is written is causal."""
from __future__ import annotations

import numpy as np
import pytest
from walk_helpers import declared_truly, truth_at

from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions
from fgnav.pedestrian.online import run_walk_online
from fgnav.pedestrian.walk import WalkSettings, foot_imus, walk_options
from fgnav.recording import ImuStream


@pytest.fixture(scope="module")
def walk30(tmp_path_factory):
    """A 30 s two-foot walk-s7 walk with MPU-9250 errors, and the same without errors."""
    from fgnav.sim import simulate

    base = tmp_path_factory.mktemp("walk_online")
    noisy = simulate("walk-s7", base / "noisy", seed=2, duration_s=30.0)
    ideal = simulate("walk-s7", base / "ideal", seed=2, duration_s=30.0, imu_errors=False)
    return read_dataset(noisy), read_dataset(ideal)


def _online(rec, lag_s):
    oo = RunOptions(mode="online").online.model_copy(update={"lag_s": lag_s})
    names = [f.name for f in rec.config.pedestrian.feet]
    return run_walk_online(rec, walk_options(rec), WalkSettings(closure=False), names, oo)


@pytest.mark.parametrize("lag_s", [0.0, 2.0])
def test_error_free_imu_online_gives_the_truth(walk30, lag_s):
    """An ideal IMU: the causal estimate's only errors are the preintegration's (millimetres); a factor
    entering with the wrong keyframe, or a prediction from the wrong state, would show as decimetres."""
    rec = declared_truly(walk30[1])
    res = _online(rec, lag_s)
    for name, sol in res.solutions.items():
        err = np.linalg.norm(sol.p_w - truth_at(rec, name, sol.t_s), axis=1)
        assert err.max() < 0.02, name
        assert np.all(np.isfinite(sol.P_pose)) and np.all(np.linalg.eigvalsh(sol.P_pose[:, 3:, 3:]) > 0)


def test_written_estimates_are_causal(walk30):
    """What is written for a keyframe does not depend on the data after the moment it was written: the
    recording cut 2 lag + 1 s after a keyframe gives it the same estimate (lag 0: cut right after it)."""
    rec = walk30[0]
    full = _online(rec, 0.0).solutions
    t_cut = 18.0
    ped = rec.config.pedestrian
    imus = {n: ImuStream(s.t_s[s.t_s <= t_cut], s.dt_s[s.t_s <= t_cut], s.gyro_radps[s.t_s <= t_cut],
                         s.accel_mps2[s.t_s <= t_cut]) for n, s in foot_imus(rec).items()}
    names = [f.name for f in ped.feet]
    oo = RunOptions(mode="online").online.model_copy(update={"lag_s": 0.0})
    # the cut recording: every foot's IMU up to t_cut
    cut = run_walk_online(rec, walk_options(rec), WalkSettings(closure=False), names, oo, imus=imus).solutions
    for name in names:
        a, b = full[name], cut[name]
        early = b.t_s < t_cut - 1.0  # the stance detector's window and the last stance's keyframes differ at the cut
        i = np.searchsorted(a.t_s, b.t_s[early])
        assert np.allclose(a.t_s[i], b.t_s[early])
        assert np.abs(a.p_w[i] - b.p_w[early]).max() < 1e-6


def test_online_walk_from_the_command_line(walk30, tmp_path):
    from fgnav.cli import main

    rec = walk30[0]
    out = tmp_path / "online"
    assert main(["run", rec.source, "--out", str(out), "--no-plots", "--mode", "online", "--lag", "2", "-q"]) == 0
    import json

    import pandas as pd
    summ = json.loads((out / "summary.json").read_text())
    assert summ["mode"] == "online" and summ["solver"]["lag_s"] == 2.0
    for f in rec.config.pedestrian.feet:
        tab = pd.read_csv(out / f"trajectory_{f.name}.csv")
        assert np.isfinite(tab.sigma_e_m).all() and len(tab) > 50


def test_stance_speed_check_is_the_same_offline_and_online():
    """One check serves both: the RMS stance velocity of the written estimates over the stated sigma,
    a reason when it is above 3 (here 4 sigma on one foot, 1 sigma on the other)."""
    from types import SimpleNamespace

    from fgnav.pedestrian.build import stance_speed_check

    stance = np.array([0, 0, -1, -1, 1, 1])
    opt = SimpleNamespace(sigma_zupt_mps=0.01)
    feet = {n: SimpleNamespace(kf=SimpleNamespace(stance=stance), opt=opt) for n in ("left", "right")}
    v = np.zeros((6, 3))
    v[stance < 0] = 5.0  # swing: not judged
    fast, slow = v.copy(), v.copy()
    fast[stance >= 0] = 0.04  # every component: the RMS is over all of them
    slow[stance >= 0] = 0.01
    scale, reasons = stance_speed_check(feet, {"left": SimpleNamespace(v_w=fast), "right": SimpleNamespace(v_w=slow)})
    assert scale == pytest.approx({"left": 4.0, "right": 1.0})
    assert len(reasons) == 1 and reasons[0].startswith("foot left:")


def test_online_walk_judges_its_own_estimates(walk30):
    res = _online(walk30[0], 0.0)
    assert set(res.integrity["zupt_noise_scale"]) == {f.name for f in walk30[0].config.pedestrian.feet}
    assert res.stats["factors"]["closure"] == 0 and res.stats["factors"]["imu"] > 0
