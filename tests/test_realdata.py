"""fgnav on real recordings (../shared/data): the rtklib drive with GNSS withheld, the comma2k19 segment.

These read the workplace's shared recordings and skip, saying so, on a user's clone without them.
"""
import json

import numpy as np
import pandas as pd
import pytest
from helpers import COMMA_DIR, RTK_DIR, needs_comma, needs_rtk

from fgnav.cli import main
from fgnav.io.converters import convert_comma2k19, convert_rtklib_drive
from fgnav.io.dataset import read_dataset
from fgnav.pipeline import periodic_outages


@pytest.fixture(scope="module")
def rtk_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("rtkrun")
    ds = base / "ds"
    convert_rtklib_drive(RTK_DIR, ds)
    out = base / "out"
    assert main(["run", str(ds), "--out", str(out), "-q", "--outage-every", "120", "--outage-duration", "30"]) == 0
    assert main(["evaluate", str(out), "--truth", str(ds / "truth.csv")]) == 0
    return ds, out


@needs_rtk
@pytest.mark.slow
def test_rtklib_gnss_withheld_30s_every_2min(rtk_run):
    ds, out = rtk_run
    s = json.loads((out / "summary.json").read_text())
    rec = read_dataset(ds)
    expected = periodic_outages(rec.t_start_s, rec.t_end_s, 120.0, 30.0)
    assert [tuple(o) for o in s["gnss_withheld"]] == expected and len(expected) == 4
    m = json.loads((out / "metrics.json").read_text())
    assert len(m["outages"]) == len(expected)  # drift reported against the held-out RTK-fixed epochs
    assert all(o["duration_s"] >= 30.0 for o in m["outages"])
    # where GNSS is used, the smoothed position sits on the RTK fixes to within their noise
    err = pd.read_csv(out / "errors.csv")
    inside = np.zeros(len(err), bool)
    for a, b in s["gnss_outages"]:
        inside |= (err.t_s > a) & (err.t_s < b)
    used = ~inside
    sigma_fix = float(np.median(pd.read_csv(ds / "gnss.csv")[["sigma_e_m", "sigma_n_m"]].to_numpy()))
    horiz = np.hypot(err.err_e_m[used], err.err_n_m[used])
    assert np.median(horiz) < 3 * sigma_fix * np.sqrt(2)


@needs_comma
@pytest.mark.slow
def test_comma2k19_against_its_reference_pose(tmp_path):
    ds = tmp_path / "ds"
    convert_comma2k19(COMMA_DIR, ds)
    out = tmp_path / "out"
    assert main(["run", str(ds), "--out", str(out), "-q"]) == 0
    assert main(["evaluate", str(out), "--truth", str(ds / "truth.csv")]) == 0
    m = json.loads((out / "metrics.json").read_text())
    for k in ("horiz_rms_m", "vel_rms_mps", "roll_rms_deg", "pitch_rms_deg", "heading_rms_deg"):
        assert m[k] is not None
    # gross inconsistency check: the run-averaged NEES per dof stays below the single-epoch 99.9 % quantile
    for g in ("position", "velocity", "attitude"):
        assert m[f"anees_{g}"] < 16.27 / 3, (g, m[f"anees_{g}"])
