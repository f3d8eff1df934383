"""The smoother's covariances are calibrated: ANEES over 10 simulated seeds within chi-square bounds."""
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from fgnav.evaluate import anees_consistency

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))


def test_anees_bounds_are_the_chi_square_quantiles():
    rng = np.random.default_rng(0)
    x = rng.chisquare(3, size=(10, 2000))
    r = anees_consistency(x, 3)
    assert r["bounds"] == pytest.approx(list(stats.chi2.ppf([0.025, 0.975], 30) / 30))
    assert r["inside"] and 0.93 < r["epoch_fraction_inside"] < 0.97  # 95 % by construction, 2000 epochs
    assert not anees_consistency(2.0 * x, 3)["inside"]  # covariances too small by 2: detected


@pytest.mark.slow
def test_car_s1_ten_seeds_consistent():
    from consistency import consistency

    res = consistency(runs=10, duration_s=600.0, imu_rate_hz=50.0, progress=False)
    for g in ("position", "velocity", "attitude"):
        assert res[g]["inside"], (g, res[g])
    assert res["rms"]["roll_deg"] < 0.1 and res["rms"]["pitch_deg"] < 0.1
