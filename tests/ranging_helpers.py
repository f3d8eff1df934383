"""Small hand-made range-beacon datasets (a differential-drive robot) for the issue-8 tests."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from fgnav.earth import LocalFrame
from fgnav.options import RunOptions

ORIGIN = (50.0, 10.0, 200.0)
BEACONS = ((1, 0.0, 0.0), (2, 12.0, 0.0), (3, 12.0, 10.0), (4, 0.0, 10.0))


def range_options(**ranges) -> RunOptions:
    """Run options without progress bars, with ``ranging.ranges`` fields set from ``ranges``."""
    o = RunOptions()
    o.progress = False
    for k, v in ranges.items():
        setattr(o.ranging.ranges, k, v)
    return o


def robot_truth(duration_s: float = 60.0, rate_hz: float = 10.0):
    """A robot driving a rounded loop: times, positions (2-D), headings and wheel speeds (track 0.5 m)."""
    t = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    v = np.where(t < 2.0, 0.0, 0.6)  # stands for 2 s, then 0.6 m/s
    w = np.where(t < 2.0, 0.0, 0.25 * np.sin(2 * np.pi * t / 30.0))  # yaw rate [rad/s]
    psi = np.concatenate([[0.3], 0.3 + np.cumsum(w[1:] * np.diff(t))])
    dt = np.diff(t)
    psi_mid = 0.5 * (psi[1:] + psi[:-1])
    x = np.concatenate([[3.0], 3.0 + np.cumsum(v[1:] * dt * np.cos(psi_mid))])
    y = np.concatenate([[3.0], 3.0 + np.cumsum(v[1:] * dt * np.sin(psi_mid))])
    b = 0.5
    return t, x, y, psi, v - 0.5 * w * b, v + 0.5 * w * b, b


def robot_dataset(folder, duration_s: float = 60.0, seed: int = 0, sigma_range_m: float = 0.05, sigma_wheel_mps: float = 0.01,
                  outlier_fraction: float = 0.0, outlier_m: float = 2.0, offset_m: float = 0.0, beacons: str = "known",
                  offset_per: str = "none", wheel_noise: bool = True, rate_hz: float = 10.0) -> Path:
    """Write a 2-D range + wheel-odometry dataset with truth; ranges cycle through four beacons at
    ``rate_hz`` (one beacon per stamp: 10 Hz, or 40 Hz for 10 Hz per beacon each at its own stamp).

    ``beacons``: ``known``, ``uncertain`` (positions perturbed by 0.2 m, prior sigma 0.2 m) or ``unknown``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    t, x, y, psi, vl, vr, b = robot_truth(duration_s, rate_hz)
    B = np.array([bb[1:] for bb in BEACONS])
    j = np.arange(len(t)) % len(BEACONS)
    rho = np.hypot(x - B[j, 0], y - B[j, 1])
    z = rho + offset_m + rng.normal(0, sigma_range_m, len(t))
    out = rng.random(len(t)) < outlier_fraction
    z[out] += outlier_m
    pd.DataFrame({"t_s": t, "beacon_id": [BEACONS[k][0] for k in j], "range_m": z, "sigma_m": sigma_range_m}).to_csv(
        folder / "ranges.csv", index=False)
    nl = rng.normal(0, sigma_wheel_mps, len(t)) if wheel_noise else 0.0
    nr = rng.normal(0, sigma_wheel_mps, len(t)) if wheel_noise else 0.0
    pd.DataFrame({"t_s": t, "v_left_mps": vl + nl, "v_right_mps": vr + nr}).to_csv(folder / "odometer.csv", index=False)
    fr = LocalFrame(*ORIGIN)
    lat, lon, h = fr.w_to_geodetic(np.column_stack([x, y, np.zeros_like(x)]))
    heading = np.mod(90.0 - np.degrees(psi), 360.0)
    pd.DataFrame({"t_s": t, "lat_deg": lat, "lon_deg": lon, "h_m": h, "roll_deg": 0.0, "pitch_deg": 0.0,
                  "heading_deg": heading}).to_csv(folder / "truth.csv", index=False)
    items = []
    for bid, e, n in BEACONS:
        if beacons == "unknown":
            items.append({"id": bid, "unknown": True})
        elif beacons == "uncertain":
            items.append({"id": bid, "e_m": e + 0.2 * rng.standard_normal(), "n_m": n + 0.2 * rng.standard_normal(),
                          "sigma_m": 0.2})
        else:
            items.append({"id": bid, "e_m": e, "n_m": n})
    (folder / "beacons.yaml").write_text(yaml.safe_dump({"lever_arm_b_m": [0.0, 0.0, 0.0], "beacons": items}, sort_keys=False))
    cfg = {"name": "robot", "origin": dict(zip(("lat_deg", "lon_deg", "h_m"), ORIGIN, strict=False)),
           "ranges": {"file": "ranges.csv", "beacons_file": "beacons.yaml", "dimensions": 2,
                      "offset": {"per": offset_per, "sigma_m": 0.5}},
           "wheels": {"file": "odometer.csv", "track_width_m": b, "sigma_wheel_mps": sigma_wheel_mps},
           "truth": {"file": "truth.csv"}}
    (folder / "dataset.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    return folder


def horizontal_rms(sol, rec, align: bool = False) -> float:
    from fgnav.evaluate_ranging import horizontal_errors

    return horizontal_errors(sol.navigation_table(), rec.truth, rec.frame, align=align)["rms_m"]


#: beacons beside the first, nearly straight stretch of :func:`mirror_dataset` (each ~4-6 m off the line)
MIRROR_BEACONS = ((1, 6.0, 4.0), (2, 14.0, -5.0), (3, 22.0, 6.0), (4, 30.0, -4.0))


def mirror_truth(duration_s: float = 90.0, rate_hz: float = 10.0, straight_s: float = 50.0, yaw_rate_straight: float = 0.0005,
                 yaw_rate_turn: float = 0.12):
    """A robot driving a nearly straight line east (a mirror ambiguity for every beacon beside it), then
    turning left: times, positions (2-D), headings and wheel speeds (track 0.5 m)."""
    t = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    v = np.where(t < 2.0, 0.0, 0.6)
    w = np.where(t < 2.0, 0.0, np.where(t < straight_s, yaw_rate_straight, yaw_rate_turn))
    psi = np.concatenate([[0.0], np.cumsum(w[1:] * np.diff(t))])
    dt = np.diff(t)
    psi_mid = 0.5 * (psi[1:] + psi[:-1])
    x = np.concatenate([[0.0], np.cumsum(v[1:] * dt * np.cos(psi_mid))])
    y = np.concatenate([[0.0], np.cumsum(v[1:] * dt * np.sin(psi_mid))])
    b = 0.5
    return t, x, y, psi, v - 0.5 * w * b, v + 0.5 * w * b, b


def mirror_dataset(folder, duration_s: float = 90.0, seed: int = 0, scale: float = 0.06, sigma_range_m: float = 0.05,
                   sigma_wheel_mps: float = 0.01, scale_cfg: dict | None = None, **path) -> Path:
    """Range-only SLAM with a mirror ambiguity: :func:`mirror_truth`, beacons unknown, ranges read
    ``(1 + scale)`` times long, cycling through the four beacons at 10 Hz; ``scale_cfg`` the dataset's
    ``ranges.scale`` section (None: a per-sensor scale with the default prior)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    t, x, y, psi, vl, vr, b = mirror_truth(duration_s, **path)
    B = np.array([bb[1:] for bb in MIRROR_BEACONS])
    j = np.arange(len(t)) % len(MIRROR_BEACONS)
    z = (1.0 + scale) * np.hypot(x - B[j, 0], y - B[j, 1]) + rng.normal(0, sigma_range_m, len(t))
    pd.DataFrame({"t_s": t, "beacon_id": [MIRROR_BEACONS[k][0] for k in j], "range_m": z, "sigma_m": sigma_range_m}).to_csv(
        folder / "ranges.csv", index=False)
    pd.DataFrame({"t_s": t, "v_left_mps": vl + rng.normal(0, sigma_wheel_mps, len(t)),
                  "v_right_mps": vr + rng.normal(0, sigma_wheel_mps, len(t))}).to_csv(folder / "odometer.csv", index=False)
    fr = LocalFrame(*ORIGIN)
    lat, lon, h = fr.w_to_geodetic(np.column_stack([x, y, np.zeros_like(x)]))
    pd.DataFrame({"t_s": t, "lat_deg": lat, "lon_deg": lon, "h_m": h, "roll_deg": 0.0, "pitch_deg": 0.0,
                  "heading_deg": np.mod(90.0 - np.degrees(psi), 360.0)}).to_csv(folder / "truth.csv", index=False)
    (folder / "beacons.yaml").write_text(yaml.safe_dump(
        {"lever_arm_b_m": [0.0, 0.0, 0.0], "beacons": [{"id": bid, "unknown": True} for bid, _, _ in MIRROR_BEACONS]},
        sort_keys=False))
    ranges = {"file": "ranges.csv", "beacons_file": "beacons.yaml", "dimensions": 2}
    ranges["scale"] = {"per": "sensor"} if scale_cfg is None else scale_cfg
    cfg = {"name": "mirror", "origin": dict(zip(("lat_deg", "lon_deg", "h_m"), ORIGIN, strict=False)), "ranges": ranges,
           "wheels": {"file": "odometer.csv", "track_width_m": b, "sigma_wheel_mps": sigma_wheel_mps},
           "truth": {"file": "truth.csv"}}
    (folder / "dataset.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    return folder
