"""What the walk tests share: the truth of a simulated foot and a walk declared with its true start."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from fgnav.io.dataset import read_truth


def truth_at(rec, name, t_s):
    """Foot ``name``'s true position (working frame) at ``t_s``, from its ``truth_<name>.csv``."""
    tr = read_truth(Path(rec.source) / f"truth_{name}.csv")
    p = rec.frame.geodetic_to_w(tr.lat_deg, tr.lon_deg, tr.h_m)
    return np.stack([np.interp(t_s, tr.t_s, p[:, i]) for i in range(3)], axis=1)


def declared_truly(rec):
    """The recording with every foot's declared start (drawn within its sigmas by the simulator) the true one."""
    ped = rec.config.pedestrian
    feet = []
    for f in ped.feet:
        tr = read_truth(Path(rec.source) / f.truth_file)
        p0 = rec.frame.geodetic_to_w(tr.lat_deg[0], tr.lon_deg[0], tr.h_m[0])
        feet.append(f.model_copy(update={"start_enu_m": tuple(p0), "start_heading_deg": float(tr.rph_deg[0, 2])}))
    return replace(rec, config=rec.config.model_copy(update={"pedestrian": ped.model_copy(update={"feet": feet})}))
