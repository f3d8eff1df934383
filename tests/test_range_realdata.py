"""Real range-beacon recordings (issue 8): libRSF indoor UWB (../shared/data) and GTSAM's Plaza data."""
from __future__ import annotations

import pytest
from helpers import SHARED
from ranging_helpers import range_options

from fgnav.evaluate_ranging import horizontal_errors
from fgnav.io.converters.ranging import convert_librsf_uwb, convert_plaza
from fgnav.io.dataset import read_dataset
from fgnav.pipeline import run

LIBRSF = SHARED / "librsf-indoor-uwb"
needs_librsf = pytest.mark.skipif(
    not (LIBRSF / "Indoor_UWB_Input.txt").exists(),
    reason=f"real recording librsf-indoor-uwb not found at {LIBRSF}: these tests read ../shared/data, which a user's "
           "clone does not have (set FGNAV_SHARED_DATA to its location)")


def _opt(**kw):
    o = range_options(**kw)
    o.solver.max_outer_iterations = 20
    return o


@needs_librsf
def test_librsf_uwb(tmp_path):
    rep = convert_librsf_uwb(LIBRSF, tmp_path / "lr")
    assert rep.counts == {"ranges": 233, "odometry": 233, "truth": 233, "beacons": 4}
    rec = read_dataset(tmp_path / "lr")
    assert rec.config.wheels.track_width_m == pytest.approx(0.157)
    for kw, align in ((dict(robust="huber"), False), (dict(robust="huber", beacons="unknown"), True)):
        sol, _ = run(rec, None, _opt(**kw))
        h = horizontal_errors(sol.navigation_table(), rec.truth, rec.frame, align=align)
        # four anchors around a 2.4 m room (HDOP about 1) and wheel odometry: the smoother must do better
        # than a single UWB range's own sigma (0.1 m), anchors known or estimated
        assert h["rms_m"] < 0.1, (kw, h["rms_m"])
    cal = run(rec, None, _opt())[0].tables["range_calibration"].iloc[0]
    # the UWB antenna delay: determined far better than its 0.5 m prior
    assert cal["estimability"] > 0.9 and 0 < cal["value"] < 0.3


def test_plaza_from_the_gtsam_package(tmp_path):
    rep = convert_plaza("2", tmp_path / "pz", max_duration_s=120.0)
    assert rep.counts["beacons"] == 4 and rep.counts["ranges"] > 400
    assert any("common offset" in f for f in rep.findings)
    rec = read_dataset(tmp_path / "pz")
    sol, summary = run(rec, None, _opt())
    h = horizontal_errors(sol.navigation_table(), rec.truth, rec.frame)
    # the converter measures the ranges' robust sigma against the reference (about 1.8 m for Plaza2):
    # the smoother with odometry must do better than one range
    assert h["rms_m"] < 1.8, h["rms_m"]
    # the ranges read 7 % long against the reference (the converter's straight-line fit of range against
    # reference distance): the default range scale (10 % prior) finds it, and the offset that took the
    # +2.8 m median difference before (scale prior 1000 ppm) returns to the fit's
    cal = sol.tables["range_calibration"].set_index("kind")
    s_ref, o_ref = rep.figures["range_scale_vs_reference"], rep.figures["range_offset_vs_reference_m"]
    assert abs(cal.loc["scale", "value"] * 1e-6 - s_ref) < 3 * cal.loc["scale", "sigma"] * 1e-6
    assert abs(cal.loc["offset", "value"] - o_ref) < 3 * cal.loc["offset", "sigma"]
