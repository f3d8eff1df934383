"""Real range-beacon data: libRSF indoor UWB (../shared/data/librsf-indoor-uwb) and GTSAM's Plaza1/Plaza2.

    .venv/bin/python tools/ranging/realdata.py [--only librsf|plaza1|plaza2]

Each recording is converted (``fgnav convert librsf-uwb | plaza``) into a temporary folder and smoothed
with and without robust kernels, with the beacons known (as the source gives them) and estimated
(range-only SLAM: ``--beacons unknown``; errors after a rigid 2-D alignment of the trajectory, which the
SLAM solution defines only up to a rotation and translation).  Horizontal RMS against the reference.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from fgnav.evaluate_ranging import beacon_errors, horizontal_errors
from fgnav.io.converters.ranging import convert_librsf_uwb, convert_plaza
from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions
from fgnav.pipeline import run

CASES = [("known", "none", {}), ("known", "huber", {}), ("known", "tukey", {"robust_threshold": 4.685}),
         ("known", "tukey+gnc", {"robust_threshold": 4.685, "gnc": True}),
         ("unknown", "none", {}), ("unknown", "huber", {})]


def figures(name: str, folder: Path) -> None:
    rec = read_dataset(folder)
    truth_b = {b.id: b.enu_m[:2] for b in rec.streams["ranges"].beacons}
    print(f"\n{name}: {len(rec.streams['ranges'])} ranges, {rec.t_end_s - rec.t_start_s:.0f} s")
    print(f"{'beacons':8s} {'kernel':10s} {'RMS [m]':>8s} {'max [m]':>8s}  offset [m] (sigma, estimability)   beacon errors [m]   time")
    for beacons, kernel, extra in CASES:
        opt = RunOptions()
        opt.progress = False
        opt.solver.max_outer_iterations = 20
        opt.ranging.ranges.beacons = "as_given" if beacons == "known" else "unknown"
        opt.ranging.ranges.robust = kernel.split("+")[0]
        for k, v in extra.items():
            setattr(opt.ranging.ranges, k, v)
        t = time.perf_counter()
        sol, _ = run(rec, None, opt)
        slam = beacons == "unknown"
        h = horizontal_errors(sol.navigation_table(), rec.truth, rec.frame, align=slam)
        be = beacon_errors(sol.tables["range_beacons"], truth_b, h.get("_align")) if slam else {}
        cal = sol.tables.get("range_calibration")
        off = "" if cal is None else "; ".join(f"{r.value:+.3f} ({r.sigma:.3f}, {r.estimability:.2f})" for r in cal.itertuples())
        print(f"{beacons:8s} {kernel:10s} {h['rms_m']:8.3f} {h['max_m']:8.3f}  {off:32s}  "
              f"{' '.join(f'{i}:{e:.2f}' for i, e in be.items()):18s} {time.perf_counter() - t:5.0f} s", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", choices=["librsf", "plaza1", "plaza2"])
    ap.add_argument("--shared", default=str(Path(__file__).resolve().parents[2] / ".." / "shared" / "data"))
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.only in (None, "librsf"):
            convert_librsf_uwb(Path(args.shared) / "librsf-indoor-uwb", tmp / "librsf")
            figures("librsf-indoor-uwb", tmp / "librsf")
        for w in ("1", "2"):
            if args.only in (None, f"plaza{w}"):
                convert_plaza(w, tmp / f"plaza{w}")
                figures(f"Plaza{w} (gtsam package)", tmp / f"plaza{w}")


if __name__ == "__main__":
    main()
