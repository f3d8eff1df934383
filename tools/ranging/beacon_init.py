"""Range-only SLAM (beacons unknown): the global-search initialiser against the closed-form one, and the
range scale default against the former tight prior (docs/ranges.md#unknown-beacons-initialised-robustly).

    .venv/bin/python tools/ranging/beacon_init.py [--only mirror|librsf|plaza1] [--seeds 0 1 2] [--shared DIR]

Cases (each recording with its beacons declared unknown; errors after a rigid 2-D alignment of the
trajectory, which the SLAM solution defines up to a rotation and translation):

- ``mirror``: the simulated mirror set of ``tests/ranging_helpers.py`` (a robot driving 29 m nearly
  straight past four beacons 4-6 m beside its track, then turning; ranges 6 % long, 0.05 m noise);
- ``librsf``: libRSF indoor UWB (../shared/data/librsf-indoor-uwb);
- ``plaza1``: GTSAM's Plaza1 (the copy inside the gtsam package; it is not in ../shared/data).

Rows: "closed form, scale prior 1000 ppm" is the former behaviour (initialiser and the dataset default
of the range scale), "closed form" the former initialiser with the new 10 % scale default, "search" the
new initialiser.  CPU is this process's user + system time of the run.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from fgnav.evaluate_ranging import beacon_errors, horizontal_errors
from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions
from fgnav.pipeline import run

ROOT = Path(__file__).resolve().parents[2]


def _tight_scale(src: Path, dst: Path) -> Path:
    """A copy of dataset ``src`` with the former range scale default (per sensor none, 1000 ppm)."""
    shutil.copytree(src, dst)
    cfg = yaml.safe_load((dst / "dataset.yaml").read_text())
    cfg["ranges"]["scale"] = {"per": "none", "sigma_ppm": 1000.0}
    (dst / "dataset.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    return dst


def case(name: str, folder: Path, truth_b: dict, init: str) -> None:
    rec = read_dataset(folder)
    opt = RunOptions()
    opt.progress = False
    opt.ranging.ranges.beacons = "unknown"
    opt.ranging.ranges.beacon_init = init
    t = time.process_time()
    sol, _ = run(rec, None, opt)
    cpu = time.process_time() - t
    h = horizontal_errors(sol.navigation_table(), rec.truth, rec.frame, align=True)
    be = beacon_errors(sol.tables["range_beacons"], truth_b, h["_align"])
    cal = sol.tables.get("range_calibration")
    calib = "" if cal is None else "; ".join(
        f"{r.kind} {r.value:+.4g} {r.unit} ({r.sigma:.2g})" for r in cal.itertuples())
    errs = " ".join(f"{i}:{e:.2f}" for i, e in be.items())
    print(f"| {name} | {init} | {h['rms_m']:.3f} | {errs} | {max(be.values()):.2f} | {calib} | {cpu:.1f} |", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", choices=["mirror", "librsf", "plaza1"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--shared", default=str(ROOT / ".." / "shared" / "data"))
    args = ap.parse_args(argv)
    print("| recording | initialiser | trajectory RMS [m] | beacon errors [m] | worst [m] | range calibration (sigma) | CPU [s] |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.only in (None, "mirror"):
            sys.path.insert(0, str(ROOT / "tests"))
            from ranging_helpers import MIRROR_BEACONS, mirror_dataset

            truth_b = {b[0]: np.array(b[1:]) for b in MIRROR_BEACONS}
            for seed in args.seeds:
                d = mirror_dataset(tmp / f"mirror{seed}", seed=seed)
                case(f"mirror set, seed {seed}, scale prior 1000 ppm", _tight_scale(d, tmp / f"mirror{seed}t"), truth_b,
                     "closed_form")
                for init in ("closed_form", "search"):
                    case(f"mirror set, seed {seed}", d, truth_b, init)
        recs = []
        if args.only in (None, "librsf"):
            from fgnav.io.converters.ranging import convert_librsf_uwb

            convert_librsf_uwb(Path(args.shared) / "librsf-indoor-uwb", tmp / "librsf")
            recs.append(("libRSF UWB", tmp / "librsf"))
        if args.only in (None, "plaza1"):
            from fgnav.io.converters.ranging import convert_plaza

            convert_plaza("1", tmp / "plaza1")
            recs.append(("Plaza1", tmp / "plaza1"))
        for name, d in recs:
            truth_b = {b.id: b.enu_m[:2] for b in read_dataset(d).streams["ranges"].beacons}
            case(f"{name}, scale prior 1000 ppm", _tight_scale(d, tmp / f"{d.name}t"), truth_b, "closed_form")
            for init in ("closed_form", "search"):
                case(name, d, truth_b, init)


if __name__ == "__main__":
    main()
