"""What a walker declares in dataset.yaml's pedestrian section beyond the walk itself: the stance model
(``pedestrian.stance``) and the feet's distance at mid-swing (``mid_swing_distance_m``);
docs/pedestrian.md#consistency."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from fgnav.config import load_dataset_config
from fgnav.errors import ConfigError
from fgnav.io.dataset import read_dataset
from fgnav.pedestrian.backbone import WalkOptions
from fgnav.pedestrian.config import PedestrianConfig
from fgnav.pedestrian.walk import WalkSettings, solve_walk, walk_options


@pytest.fixture(scope="module")
def walk40(tmp_path_factory):
    """A 40 s there-and-back of two feet with MPU-9250 errors (19 strides), the feet not declared."""
    from fgnav.sim import simulate

    return read_dataset(simulate("walk-s7", tmp_path_factory.mktemp("walk") / "w", seed=1, duration_s=40.0,
                                 declare_feet=False))


def _declare(rec, **extra):
    ped = PedestrianConfig.model_validate({**rec.config.pedestrian.model_dump(), **extra})
    return replace(rec, config=rec.config.model_copy(update={"pedestrian": ped}))


def test_the_declared_stance_model_sets_the_smoother(walk40):
    assert walk_options(walk40) == WalkOptions()  # nothing declared: the defaults
    rec = _declare(walk40, stance={"speed_sigma_mps": 0.003, "hold_deg_per_sqrt_s": 0.5, "hold_m_per_sqrt_s": 0.0005,
                                   "trim_s": 0.05})
    opt = walk_options(rec)
    assert (opt.sigma_zupt_mps, opt.sigma_hold_deg_per_sqrt_s, opt.sigma_hold_m_per_sqrt_s, opt.shoe.trim_s) == \
        (0.003, 0.5, 0.0005, 0.05)
    assert replace(opt, sigma_zupt_mps=0.01, sigma_hold_deg_per_sqrt_s=0.05, sigma_hold_m_per_sqrt_s=0.002,
                   shoe=replace(opt.shoe, trim_s=0.0)) == WalkOptions()  # and nothing else


def test_feet_side_by_side_tie_the_two_start_headings(walk40):
    """Each foot's start heading has its own 1 deg prior and nothing else observes heading (the closure
    leaves rotation free, and the simulated magnetometer is left out), so each posterior sigma is 1 deg, bound or not (an inactive bound carries
    nothing into the marginals).  Tied by the mid-swing distance, the headings move together: with a
    heading-difference sigma s_d each posterior is sqrt(s^2 (s^2 + s_d^2) / (2 s^2 + s_d^2)), never below
    s / sqrt(2) (the common heading is seen by the two priors only)."""
    s = walk40.config.pedestrian.start_heading_sigma_deg
    bound_only = solve_walk(walk40, settings=WalkSettings(closure=False, magnetometer=False))
    tied = solve_walk(_declare(walk40, mid_swing_distance_m=0.3), settings=WalkSettings(closure=False, magnetometer=False))
    assert bound_only.stats["factors"]["mid_swing_distance"] == 0
    assert tied.stats["factors"]["mid_swing_distance"] == tied.stats["factors"]["foot_bound"] > 30
    for name in ("left", "right"):
        sig_free = bound_only.solutions[name].navigation_table()["sigma_heading_deg"].iloc[0]
        sig_tied = tied.solutions[name].navigation_table()["sigma_heading_deg"].iloc[0]
        assert sig_free == pytest.approx(s, rel=0.01)
        assert s / np.sqrt(2.0) - 1e-3 <= sig_tied < 0.8 * s  # 0.729 deg here: s_d = 0.37 deg over 13 m legs


def test_without_foot_bound_there_is_no_mid_swing_factor_either(walk40):
    res = solve_walk(_declare(walk40, mid_swing_distance_m=0.3), settings=WalkSettings(closure=False, foot_bound=False))
    assert res.stats["factors"]["mid_swing_distance"] == 0


def test_a_misspelt_stance_key_is_refused_naming_it(tmp_path, walk40):
    src = yaml.safe_load((Path(walk40.source) / "dataset.yaml").read_text())
    src["pedestrian"]["stance"] = {"speed_sigma_mps": 0.003, "zupt_sigma": 0.01}
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump(src))
    with pytest.raises(ConfigError, match=r"pedestrian\.stance\.zupt_sigma"):
        load_dataset_config(tmp_path / "dataset.yaml")


def test_a_closure_the_smoother_cannot_meet_degrades_the_integrity(tmp_path):
    """The x-io short walk with the default (still-foot) stance model ends 0.7 m from its start although
    declared closed (docs/pedestrian.md, Real walks): the status says so; walk-s7's closures are met."""
    from helpers import SHARED

    csv = SHARED / "gait-tracking-walks" / "short_walk.csv"
    if not csv.is_file():
        pytest.skip(f"{csv} not present (../shared/data is not part of a user's clone)")
    import pandas as pd

    from fgnav.sim.walk_s7 import MPU9250

    cols = list(pd.read_csv(csv, nrows=1).columns)
    keys = ("t_s", "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump({
        "name": "xio", "origin": {"lat_deg": 51.45, "lon_deg": -2.59, "h_m": 50.0},
        "imu": {"file": str(csv), "rate_hz": 400, "noise": {k: v for k, v in MPU9250.items() if k != "rate_hz"},
                "columns": dict(zip(keys, cols, strict=True)), "gyro_unit": "deg/s", "accel_unit": "g"},
        "pedestrian": {"feet": [{"name": "foot", "imu_file": str(csv)}], "closed_loop": True}}))
    res = solve_walk(read_dataset(tmp_path), settings=WalkSettings(marginals=False))
    assert res.integrity["status"] == "degraded"
    assert any("declared closed but its end stays" in r for r in res.integrity["reasons"])


def test_a_met_closure_leaves_the_integrity_ok(walk40):
    res = solve_walk(walk40, settings=WalkSettings(marginals=False))
    assert not any("declared closed" in r for r in res.integrity["reasons"])
