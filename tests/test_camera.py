"""Camera: calibration file, projection and undistortion, features reader, front end (KLT, RANSAC), and
the smart-projection camera block (outliers, degeneracy, visual-inertial odometry over a GNSS outage)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from fgnav.errors import ConfigError, DataError
from fgnav.graph.camera_block import triangulate
from fgnav.vision.camera import CameraConfig, CameraModel, load_camera_config
from fgnav.vision.features import read_features
from fgnav.vision.frontend import FeatureTracker, ransac_inliers

YAML = """image_size_px: [640, 480]
intrinsics: {fx_px: 450, fy_px: 455, cx_px: 321, cy_px: 238}
distortion: {model: radtan, coefficients: [-0.08, 0.02, 0.0005, -0.0003]}
extrinsics: {axes: RDF, t_bc_m: [1.5, 0.0, 1.3]}
time_offset_s: 0.02
"""


def test_camera_yaml_and_its_errors(tmp_path):
    p = tmp_path / "camera.yaml"
    p.write_text(YAML)
    cam = CameraModel.from_config(load_camera_config(p))
    assert np.allclose(cam.R_bc @ [0, 0, 1], [1, 0, 0])  # optical axis forward
    p.write_text(YAML.replace("fx_px", "fx"))
    with pytest.raises(ConfigError, match="intrinsics.fx"):
        load_camera_config(p)
    p.write_text(YAML.replace("[-0.08, 0.02, 0.0005, -0.0003]", "[-0.08, 0.02]"))
    with pytest.raises(ConfigError, match="needs 4 or 5 coefficients"):
        load_camera_config(p)


@pytest.mark.parametrize("model,coef", [("radtan", [-0.08, 0.02, 0.0005, -0.0003]), ("fisheye", [0.02, -0.01, 0.003, -0.001])])
def test_projection_and_undistortion_round_trip(model, coef):
    cfg = CameraConfig.model_validate({"image_size_px": [640, 480], "intrinsics": {"fx_px": 400, "fy_px": 400, "cx_px": 320, "cy_px": 240},
                                       "distortion": {"model": model, "coefficients": coef}})
    cam = CameraModel.from_config(cfg)
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(-0.6, 0.6, 50), rng.uniform(-0.45, 0.45, 50), np.ones(50)]) * rng.uniform(2, 30, (50, 1))
    uv = cam.project(p)
    ideal = p[:, :2] / p[:, 2:] * 400 + [320, 240]
    assert np.abs(uv - ideal).max() > 1.0  # the distortion is real ...
    assert np.abs(cam.undistort(uv) - ideal).max() < 1e-4  # ... and removed to 0.1 mpx
    assert np.allclose(cam.rays_c(uv), p / p[:, 2:], atol=1e-6)


def test_features_reader_checks(tmp_path):
    (tmp_path / "camera.yaml").write_text(YAML)
    from fgnav.config import CameraStreamConfig

    sec = CameraStreamConfig()
    f = tmp_path / "features.csv"
    f.write_text("t_s,track_id,u_px,v_px\n0.0,1,10,20\n0.0,2,30,40\n0.5,1,12,21\n")
    fs, _ = read_features(f, sec)
    assert np.allclose(fs.t_s, [0.02, 0.02, 0.52]) and fs.uv_px.shape == (3, 2)  # time offset applied
    f.write_text("t_s,track_id,u_px,v_px\n0.0,1,10,20\n0.5,1,700,21\n")
    with pytest.raises(DataError, match=r"line 3, field 'u_px'.*outside the 640x480"):
        read_features(f, sec)
    f.write_text("t_s,track_id,u_px,v_px\n0.0,1,10,20\n0.0,1,12,21\n")
    with pytest.raises(DataError, match=r"line 3.*twice"):
        read_features(f, sec)


def test_triangulation_of_noise_free_rays():
    X = np.array([3.0, 20.0, 2.0])
    c = np.column_stack([np.linspace(0, 5, 4), np.zeros(4), np.full(4, 1.3)])
    R = np.tile(np.eye(3), (4, 1, 1))
    xn = (X - c) / (X - c)[:, 2:3]
    Xw, par = triangulate(R, c, xn)
    assert np.allclose(Xw, X) and par > 5


def test_klt_tracks_a_moving_texture_and_ransac_rejects_wrong_matches():
    rng = np.random.default_rng(2)
    base = cv2.GaussianBlur((rng.random((700, 900)) * 255).astype(np.uint8), (0, 0), 3)
    base = cv2.normalize(base, None, 0, 255, cv2.NORM_MINMAX)
    tr = FeatureTracker()
    for k in range(6):
        img = cv2.warpAffine(base, np.float32([[1, 0, -100 - 2.0 * k], [0, 1, -100 - 1.0 * k]]), (640, 480))
        f = tr.process(img, 0.1 * k)
    all_f = tr.features()
    first = all_f[all_f.t_s == 0.0].set_index("track_id")
    last = f.set_index("track_id")
    common = first.index.intersection(last.index)
    assert len(common) > 100
    d = last.loc[common, ["u_px", "v_px"]].to_numpy() - first.loc[common, ["u_px", "v_px"]].to_numpy()
    # 5 frames of (-2, -1) px: the typical corner to a few hundredths of a pixel; weakly textured ones
    # (a smooth random texture has some) drift more, but none beyond the forward-backward gate (1 px a
    # frame round trip) twice over
    e = np.abs(d - [-10.0, -5.0]).max(axis=1)
    assert np.median(e) < 0.05 and np.mean(e < 0.1) > 0.9 and e.max() < 2.0
    # RANSAC: points of a 3-D scene seen from two poses, 10 % of the matches replaced by random pixels
    P = np.column_stack([rng.uniform(-10, 10, 200), rng.uniform(-5, 5, 200), rng.uniform(5, 40, 200)])
    K = np.array([[450, 0, 320], [0, 450, 240], [0, 0, 1.0]])
    uv0 = (P / P[:, 2:]) @ K.T
    R = cv2.Rodrigues(np.array([0.0, 0.05, 0.0]))[0]
    P1 = P @ R.T + [0.5, 0.0, 1.0]
    uv1 = (P1 / P1[:, 2:]) @ K.T
    uv0, uv1 = uv0[:, :2] + rng.normal(0, 0.3, (200, 2)), uv1[:, :2] + rng.normal(0, 0.3, (200, 2))
    bad = rng.random(200) < 0.1
    uv1[bad] = rng.uniform([0, 0], [640, 480], (int(bad.sum()), 2))
    keep = ransac_inliers(uv0, uv1, threshold_px=1.0)
    # a wrong match survives only if it happens to fall within 1 px of its epipolar line (a few per cent of
    # the image); good matches with 0.3 px noise are kept unless 3 sigma off
    assert keep[bad].mean() < 0.15 and keep[~bad].mean() > 0.95


@pytest.fixture(scope="module")
def vio(tmp_path_factory):
    from fgnav.io.dataset import read_dataset
    from fgnav.sim import runner
    from fgnav.sim.camera import CameraSim
    from fgnav.sim.car_s1 import CarS1

    folder = tmp_path_factory.mktemp("vio")
    runner.write(runner.run(CarS1(duration_s=240.0, sensors=(CameraSim(),)), seed=3), folder)
    return folder, read_dataset(folder)


@pytest.mark.slow
def test_outliers_and_degenerate_tracks_are_found_at_the_truth(vio):
    import gtsam
    import pandas as pd
    from gtsam.symbol_shorthand import X

    from fgnav.evaluate import interpolate_truth
    from fgnav.graph.problem import Problem
    from fgnav.options import RunOptions

    folder, rec = vio
    pb = Problem(rec, RunOptions(progress=False))
    cb = pb.block("camera")
    _, lat, lon, h, _, R = interpolate_truth(rec.truth, pb.t_kf)
    p_w, R_wb = rec.frame.geodetic_to_w(lat, lon, h), rec.frame.R_wn(lat, lon) @ R
    v = gtsam.Values()
    for i in range(pb.K):
        v.insert(X(i), gtsam.Pose3(gtsam.Rot3(R_wb[i]), p_w[i]))
    cb.update_weights(v)
    tf = pd.read_csv(folder / "truth_features.csv")
    flag = dict(zip(zip(np.round(tf.t_s, 6), tf.track_id, strict=False), tf.outlier, strict=False))
    truth_out = np.array([flag[(round(a, 6), b)] for a, b in zip(cb.t_obs, cb.track, strict=False)]).astype(bool)
    used_obs = np.zeros(len(cb.t_obs), bool)
    for n in np.flatnonzero(cb.status == 1):
        used_obs[cb.tracks[n]] = True
    # a wrong match is a uniform random pixel: it lands within 5 sigma (5 px) of the true one with
    # probability pi 25 / (640 480) = 0.03 %, so in the tracks that are used all of them must be found
    assert truth_out[used_obs].sum() > 20
    assert not np.any(truth_out & used_obs & cb.inlier)
    # and good observations are rarely thrown away: a 1 px Gaussian exceeds 5 sigma in 2-D with
    # probability exp(-12.5) ~ 4e-6; pruning one outlier can drag a few good ones of a short track
    assert (~cb.inlier & ~truth_out & used_obs).sum() <= 0.01 * used_obs.sum()
    # the car stands still for the first seconds: tracks seen only then have no parallax
    first_kf = cb.kf_obs[[t[0] for t in cb.tracks]]
    last_t = np.array([cb.t_obs[t[-1]] for t in cb.tracks])
    still = last_t < rec.truth.t_s[np.flatnonzero(np.linalg.norm(rec.truth.vel_enu_mps, axis=1) > 0.05)[0]]
    assert still.sum() > 0 and np.all(cb.status[still] != 1)
    assert first_kf.min() == 0


@pytest.mark.slow
def test_camera_reduces_drift_in_a_gnss_outage(vio):
    from fgnav.evaluate import error_table
    from fgnav.options import RunOptions
    from fgnav.pipeline import run

    folder, rec = vio
    out = (150.0, 90.0)  # from 150 s to the end: dead reckoning with or without the camera
    drift = {}
    for label, without in (("camera", []), ("imu", ["camera"])):
        opt = RunOptions(without=without, progress=False)
        opt.gnss.outages = [out]
        sol, summary = run(rec, options=opt)
        err = error_table(sol.navigation_table(), rec.truth)
        t = err["t_s"].to_numpy()
        e = err[["err_e_m", "err_n_m"]].to_numpy()
        before = np.flatnonzero(t <= out[0])[-1]
        drift[label] = np.linalg.norm(e[t > out[0]] - e[before], axis=1).max()
        if label == "camera":
            assert summary["factors"]["camera_tracks"] > 500
            nees = err["nees_position"].to_numpy()[t > out[0]]
    assert drift["camera"] < drift["imu"], drift
    # consistency over the outage: mean NEES per dof of a consistent estimator is 1; one run's epochs are
    # strongly correlated (a smoother's error changes slowly), so only a factor-3 check either way
    assert 1 / 3 < np.mean(nees) / 3 < 3
