"""Must-show (docs/pedestrian.md): the S7 table recomputed on ``walk-s7`` for the six walks.

For each walk (simulated with ``seed``), three smoothers, as S7's three columns:

- ``zupt``: each foot alone, ZUPT + stance holds, no closure (S7: "ZUPT KF+smoother");
- ``closure``: each foot alone with the start/end position equality (S7: "+ closure (one foot)");
- ``two_feet``: both feet in one graph, closure and the inter-foot bound (S7: "two feet").

Each row gives the DTW distance between the left and right foot's estimated trajectories
(``dtw_m``: sqrt of the summed squared distances along the warping path, horizontal, 10 Hz;
``dtw_mean_m``: the mean distance along it; :mod:`fgnav.evaluate_dtw`), the same for the true feet
(the floor: the feet walk 0.2 m apart), and the horizontal position error against the truth (RMS over
both feet's keyframes, and the worst end point).  S7's published figures (its normalisation unstated)
stand beside them.  The magnetometer that ``walk-s7`` writes is left out in every column (S7's system did
not use it; with it see docs/pedestrian.md, Magnetometer heading).  CPU time per smoother is ``time.process_time`` of the solve (no marginals).

    .venv/bin/python tools/s7_table.py --out /tmp/s7 [--walks straight-93,room-x2] [--seed 0] [--undeclared]

Each walk's ``dataset.yaml`` declares what the simulated feet do (the preset's ``WALKER_STANCE`` and
stance model and the feet's distance at mid-swing; docs/pedestrian.md#declared-by-the-walker);
``--undeclared`` simulates the walks without it (fgnav's defaults), into ``DIR/<walk>-undeclared``.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from fgnav.evaluate_dtw import dtw
from fgnav.io.dataset import read_dataset, read_truth
from fgnav.pedestrian.walk import WalkSettings, foot_imus, solve_walk
from fgnav.sim import simulate
from fgnav.sim.walk_s7 import WALKS

#: issue 18 (S7's table): walk -> (ZUPT KF+smoother, + closure one foot, two feet)
PUBLISHED = {
    "straight-93": (4.460, 0.292, 0.252),
    "straight-217": (20.430, 1.317, 0.723),
    "room-x2": (14.981, 3.206, 0.939),
    "l-corridor-251": (16.565, 1.437, 1.042),
    "l-corridor-333": (6.690, 1.951, 1.491),
    "l-corridor-x2": (45.630, 17.917, 1.546),
}
COLUMNS = {
    "zupt": WalkSettings(closure=False, foot_bound=False, marginals=False, magnetometer=False),
    "closure": WalkSettings(closure=True, foot_bound=False, marginals=False, magnetometer=False),
    "two_feet": WalkSettings(closure=True, foot_bound=True, marginals=False, magnetometer=False),
}


def _truth_w(rec, name):
    tr = read_truth(Path(rec.source) / f"truth_{name}.csv")
    return tr.t_s, rec.frame.geodetic_to_w(tr.lat_deg, tr.lon_deg, tr.h_m)


def one_walk(folder: Path) -> dict:
    rec = read_dataset(folder)
    imus = foot_imus(rec)
    truth = {f.name: _truth_w(rec, f.name) for f in rec.config.pedestrian.feet}
    (tl, pl), (tr_, pr) = truth["left"], truth["right"]
    row = {"duration_s": float(rec.t_end_s - rec.t_start_s), "truth_dtw": dtw(tl, pl[:, :2], tr_, pr[:, :2])}
    for col, settings in COLUMNS.items():
        t0 = time.process_time()
        res = solve_walk(rec, settings=settings, imus=imus)
        cpu = time.process_time() - t0
        sols = res.solutions
        L, R = sols["left"], sols["right"]
        d = dtw(L.t_s, L.p_w[:, :2], R.t_s, R.p_w[:, :2])
        err, ends = [], []
        for name, sol in sols.items():
            t, p = truth[name]
            pt = np.stack([np.interp(sol.t_s, t, p[:, i]) for i in range(2)], axis=1)
            e = np.linalg.norm(sol.p_w[:, :2] - pt, axis=1)
            err.append(e)
            ends.append(float(e[-1]))
        e = np.concatenate(err)
        row[col] = {"dtw_m": d["dtw_m"], "dtw_mean_m": d["dtw_mean_m"], "h_rms_m": float(np.sqrt(np.mean(e ** 2))),
                    "h_max_m": float(e.max()), "end_max_m": max(ends), "cpu_s": cpu,
                    "lm_iterations": res.stats["lm_iterations"], "keyframes": res.stats["keyframes"],
                    "foot_bound_factors": res.stats["factors"]["foot_bound"], "integrity": res.integrity["status"]}
    return row


def table(rows: dict) -> str:
    head = ("| walk | s | S7 ZUPT | fgnav ZUPT dtw / mean / h RMS | S7 +closure | fgnav +closure | S7 two feet | "
            "fgnav two feet | truth L-R dtw / mean |")
    lines = [head, "|" + "---|" * 9]
    for walk, r in rows.items():
        pub = PUBLISHED[walk]
        cells = [f"{r[c]['dtw_m']:.3f} / {r[c]['dtw_mean_m']:.3f} / {r[c]['h_rms_m']:.3f}" for c in COLUMNS]
        lines.append(f"| {walk} | {r['duration_s']:.1f} | {pub[0]:.3f} | {cells[0]} | {pub[1]:.3f} | {cells[1]} | "
                     f"{pub[2]:.3f} | {cells[2]} | {r['truth_dtw']['dtw_m']:.3f} / {r['truth_dtw']['dtw_mean_m']:.3f} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="folder for the simulated walks and s7_table.json / .md")
    ap.add_argument("--walks", default=",".join(WALKS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--undeclared", action="store_true", help="simulate without the preset's declarations of its feet")
    a = ap.parse_args()
    out = Path(a.out)
    rows = {}
    for walk in a.walks.split(","):
        folder = out / (walk + ("-undeclared" if a.undeclared else ""))
        if not (folder / "dataset.yaml").is_file():
            simulate("walk-s7", folder, seed=a.seed, walk=walk, declare_feet=not a.undeclared)
        rows[walk] = one_walk(folder)
        print(walk, json.dumps({k: v for k, v in rows[walk].items()}, default=float), flush=True)
    md = table(rows)
    print(md)
    tag = "_undeclared" if a.undeclared else ""
    (out / f"s7_table{tag}.json").write_text(json.dumps(rows, indent=1, default=float))
    (out / f"s7_table{tag}.md").write_text(md + "\n")


if __name__ == "__main__":
    main()
