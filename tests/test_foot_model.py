"""The gyro bias from the quiet part of the starting standstill (``fgnav.pedestrian.foot_model``,
``pedestrian.stance.standstill_gyro_bias``; docs/pedestrian.md, Real walks)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fgnav.config import ImuNoise
from fgnav.earth import LocalFrame
from fgnav.pedestrian.backbone import FootBackbone, WalkOptions, foot_keyframes
from fgnav.pedestrian.foot_model import quiet_mask, standstill_gyro_bias
from fgnav.recording import ImuStream
from fgnav.sensors.imu import ImuModel
from fgnav.sim.walk_s7 import MPU9250

RATE_HZ = 400.0
BIAS_RADPS = np.radians([-0.12, -0.19, -0.09])  #: of the x-io short walk's order
NOISE_RADPS = np.radians(0.2)  #: a standing foot's gyro scatter per sample


def _standstill(seconds=15.0, shift=(10.0, 10.5), seed=0):
    """A standing foot: bias + white scatter, and a weight shift (the foot turns 5 deg at 10 deg/s about x)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1.0 / RATE_HZ)
    gyro = BIAS_RADPS + NOISE_RADPS * rng.standard_normal((len(t), 3))
    m = (t >= shift[0]) & (t < shift[1])
    gyro[m, 0] += np.radians(10.0)
    return t, gyro, m


def test_quiet_runs_are_fusions_rule():
    """Every axis below 3 deg/s for at least 3 s: the shift is out, and so is a quiet run shorter than 3 s."""
    t, gyro, shift = _standstill(seconds=13.0)  # quiet 0-10 s, the shift, quiet 10.5-13 s (2.5 s)
    q = quiet_mask(t, gyro)
    assert not q[shift].any()
    assert q[t < 10.0].mean() > 0.99
    assert not q[t >= 10.5].any()


def test_the_standstill_bias_leaves_the_weight_shift_out():
    """The quiet mean is the bias within 4 standard errors of a mean of white scatter; the plain mean of the
    whole standstill is off by the shift's rotation over the standstill (5 deg / 15 s on x)."""
    t, gyro, _ = _standstill()
    mean, sigma, seconds = standstill_gyro_bias(t, gyro, instability_radps=np.zeros(3))
    n = seconds * RATE_HZ
    assert seconds == pytest.approx(14.5, abs=0.01)
    assert np.all(np.abs(mean - BIAS_RADPS) < 4.0 * NOISE_RADPS / np.sqrt(n))
    plain = gyro.mean(axis=0)
    assert plain[0] - BIAS_RADPS[0] == pytest.approx(np.radians(5.0) / 15.0, rel=0.05)
    # its sigma: the scatter's standard error over one independent sample per 0.1 s, at least the instability
    assert sigma == pytest.approx(NOISE_RADPS / np.sqrt(seconds / 0.1), rel=0.1)
    _, sigma_i, _ = standstill_gyro_bias(t, gyro, instability_radps=np.full(3, 1e-3))
    assert np.all(sigma_i >= 1e-3)


def test_no_quiet_run_no_prior():
    t, gyro, _ = _standstill(seconds=2.5, shift=(3.0, 3.0))
    assert standstill_gyro_bias(t, gyro, np.zeros(3)) is None


def test_the_option_sets_the_first_bias_nodes_prior():
    """A foot standing still 15 s with a weight shift inside, then still to the end: with the option, the
    first bias node's gyro prior is the quiet mean (the Earth rate taken out) and as tight as its sigma; without,
    the initial value is the plain mean and the prior zero with the turn-on sigma."""
    frame = LocalFrame(51.45, -2.59, 50.0)
    t, gyro, _ = _standstill()
    accel = np.tile([0.0, 0.0, 9.81], (len(t), 1))
    imu = ImuStream(t, np.full(len(t), 1.0 / RATE_HZ), gyro, accel)
    model = ImuModel(ImuNoise(**{k: v for k, v in MPU9250.items() if k != "rate_hz"}), frame)
    opt = WalkOptions(min_standstill_s=1.0)
    for on in (False, True):
        o = replace(opt, standstill_gyro_bias=on)
        kf = foot_keyframes(imu, o, "foot", "x.csv")
        fb = FootBackbone("foot", imu, model, frame, (0.0, 0.0, 0.0), 0.0, kf, o)
        states, bg = fb.initial_guess()
        earth_b = states[0].attitude().matrix().T @ frame.omega_ie_w  # what a still gyro reads besides its bias
        if on:
            quiet, sigma, _ = standstill_gyro_bias(t, gyro, np.zeros(3))
            assert fb.gyro_prior is not None
            assert np.allclose(fb.gyro_prior[0], bg)
            assert np.allclose(bg, quiet - earth_b, atol=1e-12)
            assert np.all(fb.gyro_prior[1] >= sigma) and np.all(fb.gyro_prior[1] < np.radians(0.05))
        else:
            assert fb.gyro_prior is None
            assert bg[0] + earth_b[0] - BIAS_RADPS[0] == pytest.approx(np.radians(5.0) / 15.0, rel=0.05)


def test_declared_in_the_pedestrian_section():
    """``pedestrian.stance.standstill_gyro_bias`` sets the option and nothing else; undeclared, it stays off."""
    from types import SimpleNamespace

    from fgnav.pedestrian.config import PedestrianConfig
    from fgnav.pedestrian.walk import walk_options

    def opt(stance):
        ped = PedestrianConfig.model_validate({"feet": [{"name": "foot", "imu_file": "foot.csv"}], "stance": stance})
        return walk_options(SimpleNamespace(config=SimpleNamespace(pedestrian=ped)))

    assert opt({"standstill_gyro_bias": True}) == replace(WalkOptions(), standstill_gyro_bias=True)
    assert opt({"trim_s": 0.1}).standstill_gyro_bias is False


def test_on_the_x_io_short_walk_the_standstill_bias_halves_the_end_error(tmp_path):
    """The walk the option was chosen on (docs/pedestrian.md, Real walks): the rolling-foot model ends
    0.23 m (horizontal) from its start; with the gyro bias from the standing foot instead of the walk-learnt
    one, less than half of that (0.055 m when this was written)."""
    import yaml
    from helpers import SHARED

    from fgnav.io.dataset import read_dataset
    from fgnav.pedestrian.walk import WalkSettings, solve_walk

    csv = SHARED / "gait-tracking-walks" / "short_walk.csv"
    if not csv.is_file():
        pytest.skip(f"{csv} not present (../shared/data is not part of a user's clone)")
    end_h = {}
    for name, stance in (("rolling", {"trim_s": 0.1, "hold_deg_per_sqrt_s": 0.5}),
                         ("standstill", {"trim_s": 0.1, "hold_deg_per_sqrt_s": 0.5, "standstill_gyro_bias": True})):
        ds = tmp_path / name
        ds.mkdir()
        cols = ("t_s", "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
        header = csv.read_text().split("\n", 1)[0].split(",")
        (ds / "dataset.yaml").write_text(yaml.safe_dump({
            "name": "xio", "origin": {"lat_deg": 51.45, "lon_deg": -2.59, "h_m": 50.0},
            "imu": {"file": str(csv), "rate_hz": 400, "noise": {k: v for k, v in MPU9250.items() if k != "rate_hz"},
                    "columns": dict(zip(cols, header, strict=True)), "gyro_unit": "deg/s", "accel_unit": "g"},
            "pedestrian": {"feet": [{"name": "foot", "imu_file": str(csv)}], "closed_loop": True, "stance": stance}}))
        sol = solve_walk(read_dataset(ds), settings=WalkSettings(closure=False, marginals=False)).solutions["foot"]
        end_h[name] = float(np.hypot(*(sol.p_w[-1, :2] - sol.p_w[0, :2])))
    assert end_h["standstill"] < 0.5 * end_h["rolling"]
