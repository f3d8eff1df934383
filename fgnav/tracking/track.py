"""Tracking a dataset's targets: read the ``target_tracking`` section, build each target's measurements,
run the smoother and the EKF, evaluate against the truth, write the tracks."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import TargetTrackingConfig, load_dataset_config
from ..errors import ConfigError
from ..vision.camera import CameraConfig, CameraModel
from .data import Detections, Rig, read_camera_detections, read_lidar_detections, read_target_truth, rot2
from .ekf import TrackEstimate, run_ekf
from .ground import PlaneBackProjector
from .measurements import TargetMeasurements, prepare
from .models import MODELS
from .smoother import TargetSmoother


@dataclass
class TrackingInput:
    """Everything a tracking run needs: config, camera, detections, rig, truth (or None)."""

    cfg: TargetTrackingConfig
    camera: CameraModel
    camera_det: Detections
    lidar_det: Detections | None
    rig: Rig
    truth: Detections | None

    def target_ids(self) -> list[int]:
        ids = set(np.unique(self.camera_det.target_id).tolist())
        if self.lidar_det is not None:
            ids |= set(np.unique(self.lidar_det.target_id).tolist())
        return sorted(int(i) for i in ids)

    def measurements(self, tid: int) -> TargetMeasurements:
        c = self.cfg
        n = c.noise
        ground = PlaneBackProjector(self.camera, c.plane_z_b_m)
        lid = self.lidar_det.of(tid) if self.lidar_det is not None else None
        return prepare(self.camera_det.of(tid), lid, self.rig, ground, n.pixel_sigma_px,
                       np.array(c.lidar.position_b_m), np.radians(c.lidar.yaw_deg),
                       (n.range_sigma_m, np.radians(n.bearing_sigma_deg), n.range_rate_sigma_mps))


def read_tracking(folder, rig: Rig | None = None) -> TrackingInput:
    """Read a dataset's ``target_tracking`` section and files.

    ``rig`` gives the rig's motion (e.g. ``Rig.from_trajectory`` of fgnav's solution) when the
    section has no fixed ``rig`` pose.
    """
    folder = Path(folder)
    cfg_all = load_dataset_config(folder / "dataset.yaml")
    cfg = cfg_all.target_tracking
    if cfg is None:
        raise ConfigError(f"{folder / 'dataset.yaml'}: no target_tracking section")
    try:
        cam = CameraModel.from_config(CameraConfig.model_validate(cfg.camera))
    except Exception as exc:  # pydantic ValidationError: name the section
        raise ConfigError(f"{folder / 'dataset.yaml'}: field 'target_tracking.camera': {exc}") from None
    if cfg.rig is not None:
        rig = Rig.fixed(cfg.rig.e_m, cfg.rig.n_m, cfg.rig.heading_deg)
    elif rig is None:
        raise ConfigError(f"{folder / 'dataset.yaml'}: target_tracking has no fixed rig pose; give the rig's "
                          "navigation solution (fgnav run's trajectory.csv)")
    cd = read_camera_detections(folder / cfg.file)
    ld = read_lidar_detections(folder / cfg.lidar_file) if cfg.lidar_file else None
    tr = read_target_truth(folder / cfg.truth_file) if cfg.truth_file and (folder / cfg.truth_file).is_file() else None
    return TrackingInput(cfg, cam, cd, ld, rig, tr)


def track_errors(est: TrackEstimate, truth: Detections, rig: Rig) -> dict:
    """Position errors against the truth at the estimate's epochs, in the rig's body axes (x forward,
    y left) as S3 reports them, with NEES of the 2-D position."""
    tt = truth.t_s
    inside = (est.t_s >= tt[0]) & (est.t_s <= tt[-1])
    t = est.t_s[inside]
    p_true = np.column_stack([np.interp(t, tt, truth.values["e_m"]), np.interp(t, tt, truth.values["n_m"])])
    e_w = est.position()[inside] - p_true
    _, yaw, _, _ = rig.at(t)
    Rt = np.swapaxes(rot2(yaw), 1, 2)
    e_b = np.einsum("nij,nj->ni", Rt, e_w)
    out = {"n": int(len(t)), "rms_x_m": float(np.sqrt(np.mean(e_b[:, 0] ** 2))), "rms_y_m": float(np.sqrt(np.mean(e_b[:, 1] ** 2))),
           "rms_pos_m": float(np.sqrt(np.mean(np.sum(e_b**2, axis=1))))}
    if est.P is not None:
        Pp = est.P[inside][:, :2, :2]
        nees = np.einsum("ni,ni->n", e_w, np.linalg.solve(Pp, e_w[:, :, None])[:, :, 0])
        out["anees_pos"] = float(nees.mean() / 2.0)
        out["within_3sigma"] = float(np.mean(np.abs(e_w) <= 3 * np.sqrt(np.einsum("nii->ni", Pp))))
    return out, t, e_b


def track_table(est: TrackEstimate, tid: int) -> pd.DataFrame:
    """Output table of one track: position, velocity (ENU), heading, 1-sigma and correlation of position."""
    p, v = est.position(), est.velocity()
    data = {"t_s": est.t_s, "target_id": tid, "e_m": p[:, 0], "n_m": p[:, 1], "ve_mps": v[:, 0], "vn_mps": v[:, 1],
            "speed_mps": np.hypot(v[:, 0], v[:, 1]), "heading_deg": np.mod(90.0 - np.degrees(np.arctan2(v[:, 1], v[:, 0])), 360.0)}
    if est.P is not None:
        se, sn = np.sqrt(est.P[:, 0, 0]), np.sqrt(est.P[:, 1, 1])
        data.update(sigma_e_m=se, sigma_n_m=sn, rho_en=est.P[:, 0, 1] / (se * sn))
        if est.model.name == "cv":
            data.update(sigma_ve_mps=np.sqrt(est.P[:, 2, 2]), sigma_vn_mps=np.sqrt(est.P[:, 3, 3]))
        else:
            data.update(sigma_speed_mps=np.sqrt(est.P[:, 2, 2]), sigma_course_deg=np.degrees(np.sqrt(est.P[:, 3, 3])),
                        turn_rate_degps=np.degrees(est.x[:, 4]), sigma_turn_rate_degps=np.degrees(np.sqrt(est.P[:, 4, 4])))
    return pd.DataFrame(data)


def track_target(inp: TrackingInput, tid: int, model_name: str, **model_kw):
    """Smoother and EKF of one target with one motion model: ``(smoothed, filtered)``."""
    model = MODELS[model_name](**model_kw)
    m = inp.measurements(tid)
    ekf = run_ekf(model, m)
    sm = TargetSmoother(model, m).solve(initial=ekf)
    return sm, ekf
