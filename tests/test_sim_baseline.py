"""Simulator presets of issue 4 (dual-antenna-s4, static-align-s10) and the smoother on them."""
import numpy as np
import pandas as pd
import pytest

from fgnav.io.dataset import read_dataset
from fgnav.sensors.baseline import direction_enu, wrap_cycles
from fgnav.sim import resolve, simulate
from fgnav.sim import run as simulate_in_memory


def test_track_is_fourteen_runs_of_120_m():
    sim = simulate_in_memory(resolve("dual-antenna-s4", baseline={"phases": False}), seed=0)
    runs = sim.route.marks["runs"]
    assert len(runs) == 14
    for a, b in runs:
        assert sim.trajectory.distance_m(a, b, step_s=0.01) == pytest.approx(120.0, abs=0.01)  # quadrature of the ramps
    # the runs go out and back along the same line (heading alternates by 180 deg)
    h = [sim.trajectory.truth(np.array([0.5 * (a + b)])).rph_deg[0, 2] for a, b in runs[:2]]
    assert abs(((h[1] - h[0]) % 360.0) - 180.0) < 1e-6


@pytest.fixture(scope="module")
def town(tmp_path_factory):
    """The town drive up to 30 s after the tunnel, baseline at 1 Hz (a short test)."""
    return simulate("dual-antenna-s4", tmp_path_factory.mktemp("town") / "ds", seed=4, duration_s=280.0, site="town",
                    baseline={"rate_hz": 1.0})


def test_phases_and_angles_are_what_the_model_says(town):
    ph = pd.read_csv(town / "baseline_phase.csv")
    tp = pd.read_csv(town / "truth_baseline_phase.csv")
    rec = read_dataset(town)
    # phase - noise - multipath - integer = e . (R_nb b) / lambda exactly, from the true attitude
    tr = rec.truth
    i = np.searchsorted(tr.t_s, ph.t_s.to_numpy())
    from fgnav.transform import euler_to_R_nb

    R = euler_to_R_nb(*tr.rph_deg[i].T)
    b = np.array(rec.config.baseline.baseline_b_m)
    los = direction_enu(np.radians(ph.az_deg), np.radians(ph.el_deg))
    geom = np.einsum("ni,nij,j->n", los, R, b) / rec.config.baseline.phase.wavelength_m
    rest = ph.phase_cycles - tp.noise_cycles - tp.multipath_cycles - tp.ambiguity
    assert np.abs(rest - geom).max() < 1e-9
    assert np.abs(wrap_cycles(ph.phase_cycles - geom)).max() < 0.5
    # the receiver's reported sigmas: white noise plus the multipath envelope, while the multipath
    # sinusoid has RMS envelope / sqrt(2): normalised errors have RMS in [1/sqrt(2), 1] (+-5 % sampling)
    t = pd.read_csv(town / "truth_baseline.csv")
    a = pd.read_csv(town / "baseline.csv")
    ok = (t.jump == 0) & (t.outlier == 0)
    z = np.concatenate([t.err_az_receiver_deg[ok] / a.sigma_az_deg[ok], t.err_el_receiver_deg[ok] / a.sigma_el_deg[ok]])
    assert 0.67 < np.sqrt(np.mean(z**2)) < 1.05
    # nothing in the tunnel, from either the GNSS or the baseline
    assert not ((a.t_s >= 197.0) & (a.t_s < 247.0)).any()
    assert not ((rec.gnss.t_s >= 197.0) & (rec.gnss.t_s < 247.0)).any()


def test_town_jumps_outliers_flagged_and_no_step_at_reacquisition(town):
    from fgnav.evaluate import interpolate_truth
    from fgnav.options import RunOptions
    from fgnav.pipeline import run
    from fgnav.transform import R_nb_to_euler, wrap_deg

    rec = read_dataset(town)
    sol, summary = run(rec, None, RunOptions(progress=False))
    truth = pd.read_csv(town / "truth_baseline.csv")
    res = sol.tables["baseline_residuals"]
    ev = sol.tables["baseline_events"]
    # the scheduled 1.5 deg jump (110-122 s) is found and down-weighted
    jumps = ev[ev.kind == "jump"]
    assert ((jumps.t_start_s < 122.0) & (jumps.t_end_s > 110.0)).any(), ev
    # most outliers (6-15 sigma) are caught by the 4-sigma kernel; few good epochs are (chi-square with 2
    # degrees of freedom beyond 4: exp(-8) = 3e-4 per epoch, the smoother's own residuals a little larger)
    out_true = truth.outlier.to_numpy().astype(bool)
    flagged = res.flag.to_numpy() != "ok"
    assert flagged[out_true].mean() > 0.8
    assert (flagged & (truth.jump.to_numpy() == 0) & ~out_true).mean() < 0.01
    # during the jump the smoother does not follow it: its azimuth error stays well inside the jump
    from fgnav.sensors.baseline import azimuth_elevation

    tj = truth.t_s[(truth.t_s > 111.0) & (truth.t_s < 121.0)].to_numpy()
    i = np.searchsorted(sol.t_s, tj)
    az, _ = azimuth_elevation(sol.R_nb()[i] @ np.array([1.0, 0.0, 0.0]))
    az_true = np.interp(tj, truth.t_s, np.unwrap(np.radians(truth.azimuth_deg)))
    err = wrap_deg(np.degrees(az - az_true))
    assert np.abs(err).max() < 0.5 * 1.5  # following the jump would bring it to 1.5 deg
    ge = pd.read_csv(town / "truth_gnss_errors.csv")
    # GNSS outliers (up to 10 m) are down-weighted, or rejected before the solve (docs/integrity.md)
    t_out = ge.t_s.to_numpy()[ge.outlier.to_numpy() == 1]
    gr = sol.tables["gnss_residuals"]
    screened = {round(r["t_s"], 6) for r in summary["input"]["screened_gnss_epochs"]}
    w = dict(zip(np.round(gr.t_s.to_numpy(), 6), gr.pos_weight.to_numpy(), strict=True))
    assert all(round(t, 6) in screened or w[round(t, 6)] < 1 for t in t_out)
    # the tunnel exit: consecutive outputs step no more than the truth does, plus a few of their own sigmas
    tab = sol.navigation_table()
    t = tab.t_s.to_numpy()
    m = (t > 237.0) & (t < 257.0)
    _, _, _, _, _, R = interpolate_truth(rec.truth, t[m])
    tr = np.stack(R_nb_to_euler(R), axis=1)
    for k, name in ((2, "heading"), (0, "roll")):
        d = wrap_deg(np.diff(tab[f"{name}_deg"].to_numpy()[m]) - np.diff(tr[:, k]))
        s = tab[f"sigma_{name}_deg"].to_numpy()[m]
        assert np.abs(d).max() < 3 * s.max(), (name, np.abs(d).max(), s.max())


def test_disturbed_base_ideal_imu_is_exact(tmp_path):
    from fgnav.graph.initial import chain_attitude
    from fgnav.graph.problem import Problem
    from fgnav.options import RunOptions
    from fgnav.transform import euler_to_R_nb, log_so3

    rec = read_dataset(simulate("static-align-s10", tmp_path / "ds", seed=5, duration_s=120.0, imu_errors=False,
                                gnss={"errors": False}))
    p = Problem(rec, RunOptions(progress=False))
    tr = rec.truth
    R0 = p.frame.R_wn(tr.lat_deg[0], tr.lon_deg[0]) @ euler_to_R_nb(*tr.rph_deg[0])
    R = chain_attitude(p, R0, np.zeros(3), p.K - 1)
    j = np.searchsorted(tr.t_s, p.t_kf)
    R_true = p.frame.R_wn(tr.lat_deg[j], tr.lon_deg[j]) @ euler_to_R_nb(*tr.rph_deg[j].T)
    # the sway, crew steps and engine vibration integrate to the true attitude (mechanisation exact to
    # 3e-8 rad per second, README): 120 s of it stay below 1e-4 deg
    assert np.degrees(np.linalg.norm(log_so3(np.swapaxes(R, 1, 2) @ R_true), axis=1)).max() < 1e-4
    # and the disturbances are there: roll sways by about its RMS (0.06 deg, plus crew steps)
    assert 0.03 < np.std(tr.rph_deg[:, 0]) < 0.3


def test_phase_factor_linearisation_matches_the_model(town):
    # the per-epoch JacobianFactor of the phases, against the non-linear wrapped residual at a perturbed attitude
    import gtsam
    from gtsam.symbol_shorthand import X

    from fgnav.graph.problem import Problem
    from fgnav.options import RunOptions
    from fgnav.transform import euler_to_R_nb, exp_so3

    rec = read_dataset(town)
    p = Problem(rec, RunOptions(progress=False, attitude={"baseline": {"use": "phases"}}))
    blk = p.block("baseline")
    tr = rec.truth
    v = gtsam.Values()
    for i in range(p.K):
        j = min(np.searchsorted(tr.t_s, p.t_kf[i]), len(tr.t_s) - 1)
        R = p.frame.R_wn(tr.lat_deg[j], tr.lon_deg[j]) @ euler_to_R_nb(*tr.rph_deg[j])
        v.insert(X(i), gtsam.Pose3(gtsam.Rot3(R), np.zeros(3)))
    ep = blk.epochs(0, p.K - 1)[:20]
    factors = blk.linearized_factors(v, 0, p.K - 1)[:20]
    rng = np.random.default_rng(0)
    for e, f in zip(ep, factors, strict=True):
        i = int(blk.kf[e])
        d = rng.normal(0, 1e-4, 3)  # 0.006 deg: the linearisation error is (1e-4 * 0.5 m / 0.19 m)^2 ~ 1e-7 cycles
        x = v.atPose3(X(i))
        v2 = gtsam.Values()
        v2.insert(X(i), gtsam.Pose3(gtsam.Rot3(x.rotation().matrix() @ exp_so3(d)), x.translation()))
        rows = blk._rows_of[e]
        r = blk.phase_model.residual(np.repeat(v2.atPose3(X(i)).rotation().matrix()[None], len(rows), 0),
                                     blk.ph_los_w[rows], blk.ph_z[rows]) / blk.ph_sigma[rows]
        assert f.error(v2) == pytest.approx(0.5 * r @ r, rel=1e-4, abs=1e-9)


def test_cli_simulate_set_and_run_with_phases(tmp_path):
    import json

    from fgnav.cli import main

    ds, out = tmp_path / "ds", tmp_path / "out"
    assert main(["simulate", "dual-antenna-s4", "--set", "site=town", "--set", "baseline_length_m=0.15", "--duration", "40",
                 "--out", str(ds)]) == 0
    assert main(["run", str(ds), "--out", str(out), "--baseline", "phases", "--heading", "baseline", "-q", "--no-plots"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["factors"]["baseline_phase_epochs"] > 0 and s["alignment"]["heading_method"] == "baseline"
    assert (out / "baseline_phase_residuals.csv").is_file() and (out / "baseline_events.csv").is_file()
