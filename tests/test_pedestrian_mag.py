"""Magnetometer heading and the declared flat floor of the walk smoother (docs/pedestrian.md)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import gtsam
import numpy as np
import pandas as pd
import pytest

from fgnav.errors import DataError
from fgnav.io.dataset import read_dataset, read_truth
from fgnav.pedestrian.config import MagnetometerConfig
from fgnav.pedestrian.magnetometer import read_mag, stance_means
from fgnav.pedestrian.walk import WalkSettings, solve_walk
from fgnav.transform import euler_to_R_nb


@pytest.fixture(scope="module")
def walks(tmp_path_factory):
    """A 40 s there-and-back with MPU-9250 errors and one without errors (IMU and magnetometer)."""
    from fgnav.sim import simulate

    base = tmp_path_factory.mktemp("walkmag")
    noisy = simulate("walk-s7", base / "noisy", seed=4, duration_s=40.0)
    ideal = simulate("walk-s7", base / "ideal", seed=4, duration_s=40.0, imu_errors=False)
    return read_dataset(noisy), read_dataset(ideal)


def _with(rec, **ped_update):
    ped = rec.config.pedestrian.model_copy(update=ped_update)
    return replace(rec, config=rec.config.model_copy(update={"pedestrian": ped}))


def test_field_has_its_declination_and_inclination():
    m = MagnetometerConfig(declination_deg=11.0, inclination_deg=72.0, intensity_uT=52.0).field_w_uT()
    assert np.linalg.norm(m) == pytest.approx(52.0)
    assert np.degrees(np.arctan2(m[0], m[1])) == pytest.approx(11.0)  # east of north
    assert np.degrees(np.arctan2(-m[2], np.hypot(m[0], m[1]))) == pytest.approx(72.0)  # dipping down


def test_error_free_readings_fit_gtsams_factor_at_the_true_pose(walks):
    """The simulator's body-frame reading and GTSAM's MagPoseFactorPose3 agree on the frames: at the true
    attitude (from the truth's Euler angles, an independent path) the factor's error is round-off."""
    _, rec = walks
    foot = rec.config.pedestrian.feet[0]
    t, m = read_mag(Path(rec.source) / foot.mag_file)
    tr = read_truth(Path(rec.source) / foot.truth_file)
    field = rec.config.pedestrian.magnetometer.field_w_uT()
    F = np.linalg.norm(field)
    unit = gtsam.noiseModel.Unit.Create(3)
    for k in np.linspace(0, len(t) - 1, 25).astype(int):
        i = np.searchsorted(tr.t_s, t[k])
        R_wb = rec.frame.R_wn(tr.lat_deg[i], tr.lon_deg[i]) @ euler_to_R_nb(*tr.rph_deg[i:i + 1].T)[0]
        f = gtsam.MagPoseFactorPose3(1, m[k], F, field / F, np.zeros(3), unit)
        v = gtsam.Values()
        v.insert(1, gtsam.Pose3(gtsam.Rot3(R_wb), np.zeros(3)))
        assert f.unwhitenedError(v) == pytest.approx(np.zeros(3), abs=1e-6)


def test_stance_means_are_the_means_of_the_samples():
    t = np.arange(100) / 10.0
    m = np.column_stack([t, 2 * t, np.ones(100)])
    mean, n = stance_means(t, m, [(1.0, 2.0), (5.05, 5.07), (9.0, 9.9)])
    assert list(n) == [11, 0, 10]
    assert mean[0] == pytest.approx([1.5, 3.0, 1.0]) and mean[2] == pytest.approx([9.45, 18.9, 1.0])


def _heading_error_deg(rec, sol):
    tr = read_truth(Path(rec.source) / "truth_left.csv")
    psi = np.interp(sol.t_s, tr.t_s, np.unwrap(np.radians(tr.rph_deg[:, 2])))
    est = np.radians(sol.navigation_table().heading_deg.to_numpy())
    return np.degrees(np.angle(np.exp(1j * (est - psi))))


def test_magnetometer_corrects_a_wrong_start_heading(walks):
    """A start heading declared 6 deg off (and said to be known to 10 deg): without the magnetometer the
    track keeps the wrong heading (nothing else observes it); with it every stance reads the field, whose
    horizontal part (16 uT) turns a 1 uT sigma into 3.6 deg per stance, ~0.8 deg over the 21 stances."""
    rec, _ = walks
    ped = rec.config.pedestrian
    feet = [f.model_copy(update={"start_heading_deg": f.start_heading_deg + 6.0}) for f in ped.feet]
    bad = _with(rec, feet=feet, start_heading_sigma_deg=10.0)
    err = {}
    for mag in (False, True):
        res = solve_walk(bad, settings=WalkSettings(feet=("left",), closure=False, magnetometer=mag, marginals=False))
        err[mag] = np.median(_heading_error_deg(bad, res.solutions["left"]))
        n_stances = len(res.keyframes["left"].stances)
        assert res.stats["factors"]["magnetometer"] == (n_stances if mag else 0)  # one per stance
    assert abs(err[False]) > 4.0  # the declared error stays (less the 1 deg draw of the simulator)
    assert abs(err[True]) < 1.5


def test_disturbed_stances_are_rejected_by_the_kernel(walks, tmp_path):
    """Five stances read a field bent by 40 uT (a steel beam under the floor): the Cauchy kernel keeps the
    heading within a fraction of a degree of the undisturbed answer; 40 uT across a 16 uT horizontal
    field taken at face value would turn those stances by tens of degrees."""
    rec, _ = walks
    src = Path(rec.source)
    res0 = solve_walk(rec, settings=WalkSettings(feet=("left",), closure=False, marginals=False))
    kf = res0.keyframes["left"]
    mag = pd.read_csv(src / "mag_left.csv")
    for a, b in kf.stances[3:8]:
        inside = (mag.t_s >= a) & (mag.t_s <= b)
        mag.loc[inside, "my_b_uT"] += 40.0
    folder = tmp_path / "disturbed"
    folder.mkdir()
    for f in src.iterdir():
        if f.name != "mag_left.csv":
            (folder / f.name).symlink_to(f)
    mag.to_csv(folder / "mag_left.csv", index=False)
    rec2 = read_dataset(folder)
    res1 = solve_walk(rec2, settings=WalkSettings(feet=("left",), closure=False, marginals=False))
    d = _heading_error_deg(rec, res1.solutions["left"]) - _heading_error_deg(rec, res0.solutions["left"])
    assert np.abs(d).max() < 0.5


def test_flat_floor_holds_the_stance_heights(walks):
    rec, _ = walks
    tr = read_truth(Path(rec.source) / "truth_left.csv")
    sigma = 0.005
    u = {}
    for floor in (False, True):
        r = _with(rec, flat_floor=floor, flat_floor_sigma_m=sigma)
        res = solve_walk(r, settings=WalkSettings(feet=("left",), closure=False, marginals=False))
        sol, kf = res.solutions["left"], res.keyframes["left"]
        p = rec.frame.geodetic_to_w(tr.lat_deg, tr.lon_deg, tr.h_m)
        e_u = sol.p_w[:, 2] - np.interp(sol.t_s, tr.t_s, p[:, 2])
        u[floor] = e_u[kf.stance >= 0]
        assert (res.stats["factors"]["flat_floor"] == len(kf.stances)) == floor
    assert np.sqrt(np.mean(u[True] ** 2)) < np.sqrt(np.mean(u[False] ** 2))
    # the simulated floor is flat and the IMU stands at the declared height: within 3 sigma of the floor
    # prior and the start's own sigma together
    bound = 3 * np.hypot(sigma, rec.config.pedestrian.start_sigma_m)
    assert np.abs(u[True]).max() < bound


def test_magnetometer_in_gauss_is_refused(tmp_path):
    p = tmp_path / "mag_left.csv"
    pd.DataFrame({"t_s": np.arange(10) * 0.01, "mx_b_uT": 0.16, "my_b_uT": 0.05, "mz_b_uT": -0.5}).to_csv(p, index=False)
    with pytest.raises(DataError, match="uT"):
        read_mag(p)


def test_hard_iron_is_subtracted_as_declared(tmp_path):
    """A 30 uT hard-iron offset (twice the horizontal field) and a start heading declared 6 deg off (known
    to 10 deg): with the offset declared the stances correct the heading (as without an offset); declared
    as zero, every stance reads a field turned by tens of degrees, the kernel rejects them, and the wrong
    start heading stays."""
    from fgnav.sim import simulate

    rec = read_dataset(simulate("walk-s7", tmp_path / "w", seed=5, duration_s=40.0, mag_hard_iron_uT=30.0))
    ped = rec.config.pedestrian
    assert np.linalg.norm(ped.feet[0].mag_hard_iron_uT) == pytest.approx(30.0)
    off = [f.model_copy(update={"start_heading_deg": f.start_heading_deg + 6.0}) for f in ped.feet]
    declared = _with(rec, feet=off, start_heading_sigma_deg=10.0)
    ignored = _with(rec, feet=[f.model_copy(update={"mag_hard_iron_uT": (0.0, 0.0, 0.0)}) for f in off],
                    start_heading_sigma_deg=10.0)
    err = {}
    for name, r in (("declared", declared), ("ignored", ignored)):
        res = solve_walk(r, settings=WalkSettings(feet=("left",), closure=False, marginals=False))
        err[name] = abs(np.median(_heading_error_deg(r, res.solutions["left"])))
    assert err["declared"] < 1.5
    assert err["ignored"] > 4.0


def test_a_mag_file_needs_the_field():
    from fgnav.pedestrian.config import FootConfig, PedestrianConfig

    with pytest.raises(ValueError, match="local field"):
        PedestrianConfig(feet=[FootConfig(name="left", imu_file="imu_left.csv", mag_file="mag_left.csv")])


def test_fgnav_run_without_magnetometer(walks, tmp_path):
    import json

    from fgnav.cli import main

    rec, _ = walks
    for without, expected in (("right", True), ("right,magnetometer", False)):
        out = tmp_path / without.replace(",", "_")
        assert main(["run", rec.source, "--out", str(out), "--no-plots", "--without", without]) == 0
        factors = json.loads((out / "summary.json").read_text())["factors"]
        assert (factors["magnetometer"] > 0) == expected


def test_a_stance_sigma_is_the_field_error_and_the_noise_of_its_mean():
    m = MagnetometerConfig(declination_deg=0.0, inclination_deg=60.0, intensity_uT=50.0, sigma_uT=0.3, noise_uT=0.5)
    np.testing.assert_allclose(m.stance_sigma_uT([25, 100]), np.sqrt(0.3 ** 2 + 0.5 ** 2 / np.array([25, 100])))
    with pytest.raises(ValueError, match="both 0"):
        MagnetometerConfig(declination_deg=0.0, inclination_deg=60.0, intensity_uT=50.0, sigma_uT=0.0)


def test_the_sigmas_count_the_readings_that_fit_and_drop_the_others():
    """inlier_factors keeps a stance whose reading fits the pose and drops one bent by 10 sigma."""
    from fgnav.pedestrian.magnetometer import inlier_factors, mag_factors

    field = MagnetometerConfig(declination_deg=0.0, inclination_deg=60.0, intensity_uT=50.0).field_w_uT()
    R_wb = gtsam.Rot3.Yaw(0.3)
    fit = R_wb.matrix().T @ field
    means = np.array([fit, fit + np.array([1.0, 0.0, 0.0])])  # the second 10 sigma off along x
    stance = np.array([0, 0, 0, -1, 1, 1, 1])  # two stances of three keyframes, their middles 1 and 5
    g = mag_factors(lambda i: i, stance, means, np.array([50, 50]), field, np.zeros(3), 0.1, None)
    v = gtsam.Values()
    for i in range(len(stance)):
        v.insert(i, gtsam.Pose3(R_wb, np.zeros(3)))
    kept = inlier_factors(g, v)
    assert g.size() == 2 and kept.size() == 1 and list(kept.at(0).keys()) == [1]


def test_the_preset_declares_the_feets_distance_at_mid_swing():
    """Beside each other at full lift: hypot(lateral separation, lift), other on the turns only."""
    from fgnav.sim.walk_s7 import WalkS7

    w = WalkS7(walk="l-corridor-x2")
    d, sd = w.mid_swing_distance_m()
    assert d == pytest.approx(np.hypot(w.gait.lateral_separation_m, w.gait.lift_m), abs=0.005) and 0 < sd < 0.05
    assert w._feet_declared()["mid_swing_distance_m"] == d
    assert WalkS7(walk="l-corridor-x2", declare_feet=False)._feet_declared() == {}
