"""Small hand-made datasets for tests that must not depend on the simulator."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from fgnav.earth import LocalFrame
from fgnav.transform import euler_to_R_nb

NOISE = dict(gyro_arw_deg_per_sqrt_h=0.51, accel_vrw_mps_per_sqrt_h=0.24, gyro_bias_initial_sigma_deg_per_h=100,
             accel_bias_initial_sigma_mps2=0.05, gyro_bias_instability_deg_per_h=7.2, gyro_bias_corr_time_s=600,
             accel_bias_instability_mps2=0.0006, accel_bias_corr_time_s=600)


def straight_drive(folder, duration_s=60.0, rate_hz=100.0, seed=0, v_w=(10.0, 5.0, 0.0), noise=True) -> Path:
    """Constant-velocity straight drive in the Earth-fixed working frame with exact IMU data.

    With constant ``v_w`` and attitude in an Earth-fixed frame the specific force is
    ``R_bw (2 Omega x v - g(p))`` and the gyro reads the Earth rate: exact up to the (sub-micro)
    variation of gravity within one sample.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    fr = LocalFrame(55.7, 37.5, 150.0)
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    t = np.arange(1, int(round(duration_s * rate_hz)) + 1) * dt
    v_w = np.asarray(v_w, float)
    heading = np.degrees(np.arctan2(v_w[0], v_w[1]))
    R_wb = fr.R_wn(55.7, 37.5) @ euler_to_R_nb(1.0, 2.0, heading)
    f_b = (2 * np.cross(fr.omega_ie_w, v_w) - fr.gravity_w((t - dt / 2)[:, None] * v_w)) @ R_wb
    w_b = np.tile(R_wb.T @ fr.omega_ie_w, (len(t), 1))
    if noise:
        f_b = f_b + rng.normal(0, 0.004 * np.sqrt(rate_hz), f_b.shape) + [0.01, -0.02, 0.015]
        w_b = w_b + rng.normal(0, np.radians(0.0085) * np.sqrt(rate_hz), w_b.shape) + np.radians([20, -30, 40]) / 3600
    pd.DataFrame(dict(t_s=t, wx_radps=w_b[:, 0], wy_radps=w_b[:, 1], wz_radps=w_b[:, 2],
                      ax_mps2=f_b[:, 0], ay_mps2=f_b[:, 1], az_mps2=f_b[:, 2])).to_csv(folder / "imu.csv", index=False)
    tg = np.arange(1.0, duration_s + 1e-9, 1.0)
    lever = np.array([0.5, 0.0, 1.2])
    pa = tg[:, None] * v_w + R_wb @ lever
    lat, lon, h = fr.w_to_geodetic(pa + (rng.normal(0, 0.5, pa.shape) if noise else 0))
    vn = fr.R_wn(lat, lon).swapaxes(1, 2) @ v_w
    sv = rng.normal(0, 0.05, (len(tg), 3)) if noise else np.zeros((len(tg), 3))
    pd.DataFrame(dict(t_s=tg, lat_deg=lat, lon_deg=lon, h_m=h, sigma_e_m=0.5, sigma_n_m=0.5, sigma_u_m=0.5,
                      ve_mps=vn[:, 0] + sv[:, 0], vn_mps=vn[:, 1] + sv[:, 1], vu_mps=vn[:, 2] + sv[:, 2],
                      sigma_v_mps=0.05)).to_csv(folder / "gnss.csv", index=False)
    cfg = dict(name="straight", origin=dict(lat_deg=55.7, lon_deg=37.5, h_m=150.0),
               imu=dict(file="imu.csv", rate_hz=rate_hz, axes="FLU", noise=NOISE),
               gnss=dict(file="gnss.csv", lever_arm_b_m=[0.5, 0.0, 1.2]))
    (folder / "dataset.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    return folder


def shared_data() -> Path:
    """The workplace's real recordings: ``../shared/data`` beside the repository, or $FGNAV_SHARED_DATA."""
    import os

    env = os.environ.get("FGNAV_SHARED_DATA")
    return Path(env) if env else (Path(__file__).resolve().parents[1] / ".." / "shared" / "data").resolve()


SHARED = shared_data()
RTK_DIR = SHARED / "rtklibexplorer-drive-0708"
COMMA_DIR = SHARED / "comma2k19-segment"


def _needs(path: Path, what: str):
    import pytest

    return pytest.mark.skipif(
        not path.exists(),
        reason=f"real recording {what} not found at {path}: these tests read ../shared/data, which a user's clone "
               "does not have (set FGNAV_SHARED_DATA to its location)",
    )


needs_rtk = _needs(RTK_DIR / "gnss_1934_sf.pos", "rtklibexplorer-drive-0708")
needs_comma = _needs(COMMA_DIR / "global_pose", "comma2k19-segment")


def numjac(f, x0, eps=1e-6):
    """Central-difference Jacobian of ``f`` (any output shape) at ``x0``: shape ``f(x0).shape + (len(x0),)``."""
    x0 = np.asarray(x0, float)
    y0 = np.asarray(f(x0))
    J = np.zeros(y0.shape + (len(x0),))
    for i in range(len(x0)):
        d = np.zeros(len(x0))
        d[i] = eps
        J[..., i] = (np.asarray(f(x0 + d)) - np.asarray(f(x0 - d))) / (2 * eps)
    return J
