"""Unknown beacons initialised robustly (range-only SLAM): the global search over the range circles
finds both mirror images about a straight track, waits for the track to decide, and the range scale
default finds a 6 % scale error."""
from __future__ import annotations

import numpy as np
import pytest
from ranging_helpers import MIRROR_BEACONS, mirror_dataset

from fgnav.evaluate_ranging import beacon_errors, horizontal_errors
from fgnav.io.dataset import read_dataset
from fgnav.multilateration import ambiguity, search_fixes, track_bend
from fgnav.options import RunOptions
from fgnav.pipeline import run

RNG = np.random.default_rng(5)
TRUTH_B = {b[0]: np.array(b[1:]) for b in MIRROR_BEACONS}


def _track(n=60, bend=0.0):
    """Antenna positions along x (0-30 m), bent by ``bend`` m at the ends (a parabola)."""
    x = np.linspace(0.0, 30.0, n)
    return np.column_stack([x, bend * ((x - 15.0) / 15.0) ** 2])


def test_search_finds_both_mirror_images_of_a_straight_track():
    a = _track()
    b = np.array([12.0, 5.0])
    z = np.linalg.norm(a - b, axis=1) + RNG.normal(0, 0.05, len(a))
    m = search_fixes(a, z, 0.05, 2)
    # the two best minima are the beacon and its mirror image about the track, fitting about equally well
    best2 = [f.x for f in m[:2]]
    assert min(np.linalg.norm(x - b) for x in best2) < 0.2
    assert min(np.linalg.norm(x - b * [1.0, -1.0]) for x in best2) < 0.2
    assert ambiguity(m) < 13.8 and track_bend(a) < 1e-12


def test_search_in_3d_finds_the_mirror_about_a_level_track():
    """A ground vehicle (track bent, but level) and a ceiling beacon: mirror image below the floor."""
    a = np.column_stack([_track(bend=6.0), np.zeros(60)])
    b = np.array([12.0, 5.0, 2.5])
    z = np.linalg.norm(a - b, axis=1) + RNG.normal(0, 0.05, len(a))
    m = search_fixes(a, z, 0.05, 3)
    best2 = [f.x for f in m[:2]]
    assert min(np.linalg.norm(x - b) for x in best2) < 0.2
    assert min(np.linalg.norm(x - b * [1.0, 1.0, -1.0]) for x in best2) < 0.2
    assert ambiguity(m) < 13.8


def test_a_bent_track_decides():
    a = _track(bend=3.0)
    b = np.array([12.0, 5.0])
    z = np.linalg.norm(a - b, axis=1) + RNG.normal(0, 0.05, len(a))
    m = search_fixes(a, z, 0.05, 2)
    assert np.linalg.norm(m[0].x - b) < 0.1 and ambiguity(m) > 100 and track_bend(a) > 0.02


def _slam(folder, init):
    rec = read_dataset(folder)
    o = RunOptions()
    o.progress = False
    o.ranging.ranges.beacon_init = init
    sol, summary = run(rec, None, o)
    h = horizontal_errors(sol.navigation_table(), rec.truth, rec.frame, align=True)
    return beacon_errors(sol.tables["range_beacons"], TRUTH_B, h["_align"]), sol, summary


@pytest.mark.slow
def test_range_only_slam_does_not_converge_to_a_mirror(tmp_path):
    # seed 2 of the mirror set: from the wheel track alone beacon 1 (beside the nearly straight first
    # 29 m) prefers its mirror image; the former closed-form initialiser took it and the smoother
    # ended there, 7.6 m off (docs/ranges.md)
    d = mirror_dataset(tmp_path / "m2", seed=2)
    be, sol, summary = _slam(d, "search")
    # every beacon within 2 range sigmas (0.05 m) after the rigid alignment, not on the other side
    assert len(be) == 4 and max(be.values()) < 0.1, be
    cal = sol.tables["range_calibration"].set_index("kind")
    # the ranges read 6 % long: the default scale prior (10 %) finds it within 3 sigma
    assert abs(cal.loc["scale", "value"] * 1e-6 - 0.06) < 3 * cal.loc["scale", "sigma"] * 1e-6
    assert any("global search" in n for n in summary["diagnostics"])
    old, _, _ = _slam(d, "closed_form")
    # the former initialiser: beacon 1 on the mirror side, about twice its 4 m distance from the track off
    assert old[1] > 5.0 and max(be.values()) < 0.1
