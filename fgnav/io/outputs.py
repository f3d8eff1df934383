"""Writers of a run's output folder; every file is written atomically.

``trajectory.csv``   navigation solution at keyframes with 1-sigma and correlations (see docs)
``imu_bias.csv``     IMU bias nodes with 1-sigma
``<sensor tables>.csv`` e.g. ``gnss_residuals.csv`` (normalised residuals and robust weights per epoch)
``residuals.csv``    every block's normalised residuals and robust weights in one table (:mod:`fgnav.residuals`)
``trajectory.tum``   TUM file (t x y z qx qy qz qw) in the working frame, for evo
``summary.json``     settings, alignment, iterations, timings, factor counts, diagnostics
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..residuals import collect_residuals
from ..solution import Solution
from . import atomic


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_json(path, data: dict) -> None:
    """Write ``data`` as indented JSON, atomically."""
    atomic.write_text(path, json.dumps(data, indent=2, default=_json_default) + "\n")


def write_tum(path, sol: Solution) -> None:
    """TUM trajectory of the IMU in the working frame (ENU at the origin), via evo's writer.

    evo is imported here, not at module top: its file_interface brings rosbags, lz4, ruamel and
    sqlite3 (about 0.6 s of CPU) into every command that imports the pipeline."""
    from evo.core.trajectory import PoseTrajectory3D
    from evo.tools import file_interface

    q_xyzw = Rotation.from_matrix(sol.R_wb).as_quat()
    traj = PoseTrajectory3D(positions_xyz=sol.p_w, orientations_quat_wxyz=q_xyzw[:, [3, 0, 1, 2]], timestamps=sol.t_s)
    with atomic.atomic_path(path) as tmp:
        file_interface.write_tum_trajectory_file(str(tmp), traj)


def write_solution(sol: Solution, out_dir, summary: dict) -> Path:
    """Write every output file of a run into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_csv(out / "trajectory.csv", sol.navigation_table(), float_format="%.10g")
    atomic.write_csv(out / "imu_bias.csv", sol.bias_table(), float_format="%.8g")
    for stem, table in sol.tables.items():
        atomic.write_csv(out / f"{stem}.csv", table, float_format="%.10g")
    residuals = collect_residuals(sol.tables)  # every block's normalised residuals and weights (docs/ranges.md)
    if residuals is not None:
        atomic.write_csv(out / "residuals.csv", residuals, float_format="%.8g")
    if "calibration" in sol.tables:  # calibration states with their estimability (docs/odometer.md)
        from ..calibration import write_calibration_yaml
        noise = ((summary.get("integrity") or {}).get("noise_calibration") or {}).get("groups")
        write_calibration_yaml(out / "calibration.yaml", sol.tables["calibration"], noise)
    write_tum(out / "trajectory.tum", sol)
    write_json(out / "summary.json", summary)
    return out
