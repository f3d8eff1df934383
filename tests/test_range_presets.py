"""S6 (multilateration with outliers) and S5 (AUV ranging to two transponders) presets (issue 8)."""
from __future__ import annotations

import pandas as pd
import pytest
import yaml

from fgnav.evaluate_ranging import comparison_table, consistency_over_seeds, snapshot_table
from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions
from fgnav.pipeline import run
from fgnav.sim import simulate


@pytest.mark.slow
def test_s6_fgnav_beats_least_squares(tmp_path):
    d = simulate("multilateration-s6", tmp_path / "s6", seed=5, duration_s=120.0)
    rec = read_dataset(d)
    assert rec.imu is None and len(rec.streams["ranges"]) == 6 * 121
    tr = pd.read_csv(d / "truth_ranges.csv")
    assert (tr.groupby("t_s")["outlier"].sum() == 1).all()  # one outlier at every epoch
    opt = RunOptions.model_validate(yaml.safe_load((d / "options.yaml").read_text()))
    opt.progress = False
    sol, _ = run(rec, None, opt)
    snap = snapshot_table(rec, kernel="tukey", threshold=4.685, exactly_one=True)
    tab = comparison_table(rec, snap, {"fgnav": sol.navigation_table()}).set_index("method")
    ls, fg = tab.loc["least_squares", "horiz_rms_m"], tab.loc["fgnav", "horiz_rms_m"]
    # least squares carries the 300 m outlier (about 300/6 m through the clock and geometry): the
    # robust smoother must be better than it by a wide margin, and better than the per-epoch reference
    assert fg < 0.5 * ls
    assert fg < tab.loc["bayes", "horiz_rms_m"]


@pytest.mark.slow
def test_s5_consistency_over_seeds():
    """NEES of the submerged AUV's position over 4 seeds within the 99 % chi-square bounds.

    The bounds are for 4 runs x 3 dof; the time average is conservative (see anees_consistency's notes).
    99 % (not 95 %) keeps the false-alarm rate of this test at 1 %."""
    opt = RunOptions()
    opt.solver.max_outer_iterations = 12
    r = consistency_over_seeds("auv-transponders-s5", range(4), opt, t_from_s=150.0, duration_s=400.0)
    from scipy import stats

    lo, hi = stats.chi2.ppf([0.005, 0.995], 12) / 12
    assert lo <= r["position"]["anees"] <= hi, r["position"]
    # ranges to two transponders hold the horizontal position to decimetres (0.3 m ranges every 2 s)
    assert max(r["horiz_rms_m"]) < 1.0


def test_tdoa_and_two_way_variants(tmp_path):
    """The same aircraft from range differences (TDOA, no clock) and from two-way ranges, no outliers.

    Six stations, 30 m noise, 2-D: a per-epoch fix has HDOP about 1 (TDOA: the differences double the
    reference's noise), so the smoother with the motion model must stay below one sigma (30 m)."""
    from fgnav.evaluate_ranging import horizontal_errors

    for meas in ("tdoa", "range"):
        d = simulate("multilateration-s6", tmp_path / meas, seed=2, duration_s=60.0, measurement=meas, outliers="none")
        rec = read_dataset(d)
        opt = RunOptions.model_validate(yaml.safe_load((d / "options.yaml").read_text()))
        opt.progress = False
        sol, _ = run(rec, None, opt)
        h = horizontal_errors(sol.navigation_table(), rec.truth, rec.frame)
        assert h["rms_m"] < 30.0, (meas, h["rms_m"])
