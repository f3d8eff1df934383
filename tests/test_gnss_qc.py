"""GNSS quality control (S1's two-pass screening) and the GNSS antenna lever arm as a state."""
import shutil

import numpy as np
import pandas as pd
import pytest
import yaml
from gtsam.symbol_shorthand import L
from helpers import numjac
from odometer_helpers import short_car_s1

from fgnav.graph.gnss_qc import window_scatter
from fgnav.graph.problem import Problem
from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions
from fgnav.pipeline import run
from fgnav.sensors.gnss import GnssPositionModel, GnssVelocityModel
from fgnav.transform import euler_to_R_nb

rng = np.random.default_rng(5)


def test_lever_arm_jacobians():
    n = 4
    R, C = (euler_to_R_nb(rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), rng.uniform(0, 360, n)) for _ in range(2))
    p, z = rng.normal(0, 100, (n, 3)), rng.normal(0, 100, (n, 3))
    v, w, w_ie = rng.normal(0, 10, (n, 3)), rng.normal(0, 0.5, (n, 3)), np.array([0.0, 4e-5, 6e-5])
    l0 = np.array([0.5, -0.3, 1.2])
    Jp = GnssPositionModel(l0).jacobian_lever(R, C)
    Jn = numjac(lambda x: GnssPositionModel(l0 + x).residual(R, p, z, C), np.zeros(3))
    assert np.allclose(Jn, Jp, atol=1e-7)
    Jv = GnssVelocityModel(l0).jacobian_lever(R, C, w, w_ie)
    Jn = numjac(lambda x: GnssVelocityModel(l0 + x).residual(R, v, z, C, w, w_ie), np.zeros(3))
    assert np.allclose(Jn, Jv, atol=1e-7)


def test_window_scatter_of_consistent_residuals_is_one():
    t = np.arange(0, 5000.0)
    r = rng.normal(0, 1, (len(t), 3)) + np.array([3.0, -2.0, 1.0])  # a slow bias does not count
    s = window_scatter(t, r, 5.0)[::5]
    # per axis s^2 ~ chi2(4)/4; the largest of three has median 1.477 (1e6 draws of the max of three
    # chi2(4)/4); the sample median of 1000 windows has sigma 0.027 (1 / (2 f(median) sqrt(n))): 4 sigma
    assert abs(np.median(s**2) - 1.477) < 4 * 0.027
    # the 3-sigma threshold: one axis above it has probability 3e-7, never in 1000 windows (3e-4)
    assert s.max() < 3.0


@pytest.fixture(scope="module")
def bad_receiver(tmp_path_factory):
    """car-s1 whose GNSS wanders by 3 m (per axis, white) for 30 s while still reporting 0.5 m."""
    src = short_car_s1()
    ds = tmp_path_factory.mktemp("bad") / "ds"
    shutil.copytree(src, ds)
    g = pd.read_csv(ds / "gnss.csv")
    bad = (g.t_s >= 100.0) & (g.t_s < 130.0)
    k = np.cos(np.radians(g.lat_deg))
    noise = np.random.default_rng(1).normal(0, 3.0, (int(bad.sum()), 2))
    g.loc[bad, "lat_deg"] += np.degrees(noise[:, 0] / 6.37e6)
    g.loc[bad, "lon_deg"] += np.degrees(noise[:, 1] / (6.37e6 * k[bad]))
    g.to_csv(ds / "gnss.csv", index=False, float_format="%.12g")
    return ds, (100.0, 130.0)


@pytest.mark.slow
def test_two_pass_screening_rejects_the_bad_stretch(bad_receiver):
    ds, (a, b) = bad_receiver
    rec = read_dataset(ds)
    # the two-pass screening alone: the screening before the solve would take the worst epochs first
    sol_qc, _ = run(rec, None, RunOptions(progress=False, aiding={"gnss_qc": {"two_pass": True}},
                                          integrity={"screen_gnss": False}))
    qc = sol_qc.tables["gnss_qc"]
    rej = qc[qc.rejected == 1]
    inside = (rej.t_s >= a - 5) & (rej.t_s < b + 5)  # whole 5 s windows go
    n_bad = 30
    # 3 m of white wander per axis at a reported 0.5 m: a window's per-axis scatter is ~6 sigma, below 3
    # with probability P(chi2(4) < 1) = 0.09 per axis, so both horizontal axes rarely (1 %); allow one window
    assert inside.sum() >= n_bad - 5
    # outside the stretch the receiver meets its sigmas: a false alarm has probability 1e-6 per window;
    # a genuine outlier (the simulator puts one at 286 s) takes its window with it, as in S1
    assert (~inside).sum() <= 5
    assert set(rej.reason) == {"two-pass: window scatter above threshold"} and (rej.pos_weight == 0).all()
    # without screening the same epochs are only down-weighted by the robust kernel, and listed as such
    sol_h, _ = run(rec, None, RunOptions(progress=False))
    qh = sol_h.tables["gnss_qc"]
    assert (qh.rejected == 0).all() and set(qh.reason) <= {"robust kernel"}
    assert ((qh.t_s >= a) & (qh.t_s < b)).sum() >= 10


@pytest.mark.slow
def test_lever_arm_state_off_changes_nothing_and_on_recovers_it(tmp_path):
    src = short_car_s1()
    ds = tmp_path / "ds"
    shutil.copytree(src, ds)
    cfg = yaml.safe_load((ds / "dataset.yaml").read_text())
    true_lever = np.array(cfg["gnss"]["lever_arm_b_m"])
    rec0 = read_dataset(ds)
    p_off = Problem(rec0, RunOptions(progress=False))
    assert not p_off.gnss.estimate_lever
    cfg["gnss"]["lever_arm_b_m"] = [0.3, 0.15, 1.1]  # 20-25 cm wrong
    (ds / "dataset.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    rec = read_dataset(ds)
    sol, _ = run(rec, None, RunOptions(progress=False, aiding={"gnss_lever_arm": {"estimate": True}}))
    cal = sol.tables["calibration"].set_index("name")
    for k, c in enumerate("xyz"):
        r = cal.loc[f"gnss.lever_arm_{c}"]
        assert abs(r.estimate - true_lever[k]) < 3 * r.sigma, (c, r.estimate, r.sigma)
    # horizontal components are seen in turns; their sigma is well below the 0.3 m prior
    assert cal.loc["gnss.lever_arm_x", "estimability"] > 0.5 and cal.loc["gnss.lever_arm_y", "estimability"] > 0.5
    # off: no lever-arm variable in the graph
    p = Problem(rec, RunOptions(progress=False))
    from fgnav.graph.initial import WindowedInitializer
    from fgnav.solvers.batch import levenberg_marquardt
    v = WindowedInitializer(p).run(lambda g, vv: levenberg_marquardt(p, g, vv, p.opt.solver)[0])
    assert not v.exists(L(0))
    assert L(0) not in set(p.graph(v).keyVector())
