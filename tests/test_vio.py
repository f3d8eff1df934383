"""Visual-inertial odometry without GNSS: the mav-indoor preset, the gauge at the start, the camera's
standstill cue, normalised feature coordinates, the trajectory alignments of fgnav evaluate, and the
integrity check of a poorly tracked run (docs/camera-lidar.md#visual-inertial-odometry-without-gnss)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fgnav.errors import DataError, InitialisationError
from fgnav.evaluate import evaluate, interpolate_truth
from fgnav.evaluate_align import align_truth, rigid_alignment
from fgnav.io.dataset import read_dataset, read_truth
from fgnav.options import RunOptions
from fgnav.pipeline import run
from fgnav.sim.mav_indoor import MavIndoor
from fgnav.vision.camera import CameraModel
from fgnav.vision.features import read_features

#: pixel noise of the near error-free flight [px]: at f = 458 px and 2-6 m to the walls it is 0.2-0.7 mm
#: of landmark per view, so the trajectory must come out within a few millimetres
FINE_PX = 0.05


def _options(**camera):
    o = RunOptions()
    return o.model_copy(update={"camera": o.camera.model_copy(update=camera)}) if camera else o


@pytest.fixture(scope="module")
def clean_flight(tmp_path_factory):
    """12 s (4 s at rest, then flying), error-free IMU, 0.05 px pixels, no wrong matches: solved once."""
    d = tmp_path_factory.mktemp("mav")
    sc = MavIndoor(duration_s=12.0, pixel_sigma_px=FINE_PX, p_outlier=0.0).with_overrides(imu_errors=False)
    sc.simulate_dataset(d / "data", seed=1)
    # the stated IMU noise is the MEMS unit's while the samples are error-free: the noise calibration
    # rightly finds it 11-18x too large and degrades the status; here the stated noise is the point
    opt = RunOptions()
    opt.integrity.noise_calibration = False
    sol, summary = run(d / "data", out_dir=d / "out", options=opt)
    return d, sol, summary


def test_error_free_flight_recovers_the_truth_without_gnss(clean_flight):
    d, sol, summary = clean_flight
    assert summary["alignment"]["heading_method"] == "gauge"
    traj = pd.read_csv(d / "out" / "trajectory.csv")
    truth = read_truth(d / "data" / "truth.csv")
    m, _ = evaluate(traj, truth, align="start")
    # the gauge puts the first pose at the origin with heading 0; the truth started at heading 30 deg
    assert abs(m["ate"]["start"]["rotation_deg"] - MavIndoor.heading0_deg) < 0.05
    for mode in ("start", "se3", "4dof"):
        assert m["ate"][mode]["trans_rmse_m"] < 0.005, (mode, m["ate"][mode])
        assert m["ate"][mode]["rot_rmse_deg"] < 0.1
    # the scale comes from the IMU: the path length of the estimate is the truth's
    p = traj[["e_m", "n_m", "u_m"]].to_numpy()
    truth_path = MavIndoor(duration_s=12.0).flight().distance_m(0.0, 12.0)
    assert np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) == pytest.approx(truth_path, rel=0.01)
    assert summary["integrity"]["status"] == "ok"


def test_the_standstill_is_found_on_the_static_start_only(clean_flight):
    d, _, summary = clean_flight
    assert summary["factors"]["zero_velocity"] > 0
    st = pd.read_csv(d / "out" / "stationary.csv")
    assert len(st) == 1 and st["t_end_s"].iloc[0] <= MavIndoor.static_s + 1e-6


def test_imu_alone_without_gnss_is_still_refused(tmp_path):
    sc = MavIndoor(duration_s=6.0)
    sc.simulate_dataset(tmp_path, seed=0)
    rec = read_dataset(tmp_path)
    o = RunOptions().model_copy(update={"without": ["camera"]})
    with pytest.raises(InitialisationError, match="nothing to anchor"):
        run(rec, options=o)


def test_online_mode_refuses_odometry_without_gnss_plainly(tmp_path):
    from fgnav.cli import main

    MavIndoor(duration_s=6.0).simulate_dataset(tmp_path / "data", seed=0)
    assert main(["run", str(tmp_path / "data"), "--out", str(tmp_path / "out"), "--mode", "online", "-q"]) == 2


def test_normalised_coordinates_give_the_pixels_solution_on_a_wide_angle_lens(tmp_path):
    """The same flight written as distorted pixels and as undistorted normalised coordinates (an equidistant
    lens of 144 deg across: 37 % of the undistorted points fall outside the pixel grid) gives the same solution."""
    wide = dict(duration_s=9.0, lens="equidistant", distortion=(0.0, 0.0, 0.0, 0.0), fx_px=300.0)
    out = {}
    for coords in ("pixels", "normalised"):
        MavIndoor(coordinates=coords, **wide).simulate_dataset(tmp_path / coords, seed=2)
        out[coords] = run(tmp_path / coords, out_dir=tmp_path / f"out-{coords}")[0]
    f = pd.read_csv(tmp_path / "normalised" / "features.csv")
    cam = CameraModel.from_config(MavIndoor(**wide).camera_config())
    uv = f[["x_norm", "y_norm"]].to_numpy() * cam.K[0, 0] + cam.K[:2, 2]
    assert (~cam.in_image(uv)).mean() > 0.2  # the case the reader used to refuse
    dp = np.abs(out["pixels"].p_w - out["normalised"].p_w).max()
    assert dp < 1e-4, dp


def test_features_reader_takes_normalised_coordinates_and_refuses_both(tmp_path):
    MavIndoor(duration_s=2.0, coordinates="normalised").simulate_dataset(tmp_path, seed=0)
    rec = read_dataset(tmp_path)
    fs = rec.streams["camera"]
    assert fs.undistorted
    raw = pd.read_csv(tmp_path / "features.csv")
    assert np.allclose(fs.uv_px[:, 0], raw["x_norm"] * fs.camera.K[0, 0] + fs.camera.K[0, 2])
    raw.assign(u_px=1.0, v_px=1.0).to_csv(tmp_path / "features.csv", index=False)
    with pytest.raises(DataError, match="one of the two"):
        read_features(tmp_path / "features.csv", camera=fs.camera)
    raw.assign(x_norm=200.0).to_csv(tmp_path / "features.csv", index=False)
    with pytest.raises(DataError, match="89 deg"):
        read_features(tmp_path / "features.csv", camera=fs.camera)


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@pytest.mark.parametrize("mode", ["se3", "4dof"])
def test_alignments_recover_a_known_rigid_motion(mode):
    rng = np.random.default_rng(0)
    p_ref = rng.normal(size=(50, 3)) * [3, 2, 0.5]
    R_true = _rz(0.7) if mode == "4dof" else _rz(0.7) @ np.array([[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]])
    t_true = np.array([4.0, -2.0, 1.0])
    R, t = rigid_alignment(p_ref, p_ref @ R_true.T + t_true, mode)
    assert np.allclose(R, R_true, atol=1e-9) and np.allclose(t, t_true, atol=1e-9)


def test_start_alignment_moves_the_truth_onto_the_first_pose(clean_flight):
    d, _, _ = clean_flight
    traj = pd.read_csv(d / "out" / "trajectory.csv")
    truth = read_truth(d / "data" / "truth.csv")
    moved, ate = align_truth(traj, truth, "start", interpolate_truth)
    assert moved.rph_deg[0, 2] == pytest.approx(traj["heading_deg"].iloc[0] % 360.0, abs=1e-6)
    assert abs(moved.h_m[0] - traj["h_m"].iloc[0]) < 1e-6


def test_too_few_tracks_fail_the_integrity_check(tmp_path):
    # 4 s at rest (no parallax: not judged), then 8 s of flight with 12 tracks: more than camera_gap_failed_s (5 s)
    MavIndoor(duration_s=12.0, tracks_per_frame=12).simulate_dataset(tmp_path / "data", seed=0)
    _, summary = run(tmp_path / "data", out_dir=tmp_path / "out")
    integ = summary["integrity"]
    assert integ["status"] == "failed"
    assert any("fewer than 20 tracks" in r for r in integ["reasons"])


def test_se3_ate_is_evos_ape_after_its_own_alignment(clean_flight):
    """An independent computation: evo's APE (translation, RMSE) after evo's own SE(3) Umeyama alignment."""
    from evo.core import metrics
    from evo.core.trajectory import PoseTrajectory3D
    from scipy.spatial.transform import Rotation

    from fgnav.earth import LocalFrame
    from fgnav.transform import euler_to_R_nb

    d, _, _ = clean_flight
    traj = pd.read_csv(d / "out" / "trajectory.csv")
    truth = read_truth(d / "data" / "truth.csv")
    m, _ = evaluate(traj, truth)
    t = traj["t_s"].to_numpy()
    _, lat, lon, h, _, R_nb = interpolate_truth(truth, t)
    fr = LocalFrame(float(truth.lat_deg[0]), float(truth.lon_deg[0]), float(truth.h_m[0]))

    def poses(la, lo, hh, R):
        q = Rotation.from_matrix(fr.R_wn(la, lo) @ R).as_quat()[:, [3, 0, 1, 2]]
        return PoseTrajectory3D(positions_xyz=fr.geodetic_to_w(la, lo, hh), orientations_quat_wxyz=q, timestamps=t)

    ref = poses(lat, lon, h, R_nb)
    est = poses(traj["lat_deg"].to_numpy(), traj["lon_deg"].to_numpy(), traj["h_m"].to_numpy(),
                euler_to_R_nb(*(traj[c].to_numpy() for c in ("roll_deg", "pitch_deg", "heading_deg"))))
    est.align(ref, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    assert m["ate"]["se3"]["trans_rmse_m"] == pytest.approx(ape.get_statistic(metrics.StatisticsType.rmse), rel=1e-6)
