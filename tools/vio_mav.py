"""Must-show (docs/camera-lidar.md#visual-inertial-odometry-without-gnss): mav-indoor, IMU + camera, no GNSS.

For each seed: ``fgnav simulate mav-indoor``, then ``fgnav run`` as it is (and with the standstill factors
off, ``zupt.enabled: false``), each under ``/usr/bin/time -v`` so that the CPU time (user + sys) and the peak
RSS are the whole command's; then ``fgnav evaluate`` (ATE after start / SE(3) / 4-DoF alignment, RPE over
1 m and 10 m, NEES with the start alignment, the gauge in which the marginals are expressed).  Prints a
markdown table.

    PYTHONPATH=. .venv/bin/python tools/vio_mav.py --seeds 0 3 7 --work /tmp/vio/table
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

CLI = [sys.executable, "-m", "fgnav.cli"]


def timed(cmd: list[str]) -> tuple[float, float]:
    """``(CPU user + sys [s], peak RSS [MB])`` of a command run under ``/usr/bin/time -v``."""
    p = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{p.stderr[-2000:]}")
    f = {k: float(v) for k, v in re.findall(r"^\s*(User time \(seconds\)|System time \(seconds\)|Maximum resident set size \(kbytes\)): ([\d.]+)",
                                             p.stderr, re.M)}
    return f["User time (seconds)"] + f["System time (seconds)"], f["Maximum resident set size (kbytes)"] / 1024.0


def one(data: Path, out: Path, options: Path | None) -> dict:
    cpu, rss = timed(CLI + ["run", str(data), "--out", str(out), "-q"] + (["--options", str(options)] if options else []))
    subprocess.run(CLI + ["evaluate", str(out), "--truth", str(data / "truth.csv"), "--no-plots", "--align", "start"],
                   check=True, capture_output=True)
    m = json.loads((out / "metrics.json").read_text())
    s = json.loads((out / "summary.json").read_text())
    rpe = m["rpe"] or {}
    return {"cpu_s": cpu, "rss_mb": rss,
            "ate_start_m": m["ate"]["start"]["trans_rmse_m"], "ate_se3_m": m["ate"]["se3"]["trans_rmse_m"],
            "ate_4dof_m": m["ate"]["4dof"]["trans_rmse_m"], "ate_se3_deg": m["ate"]["se3"]["rot_rmse_deg"],
            "rpe_1m_m": (rpe.get("1m") or {}).get("trans_rmse_m"), "rpe_10m_m": (rpe.get("10m") or {}).get("trans_rmse_m"),
            "rpe_10m_deg": (rpe.get("10m") or {}).get("rot_rmse_deg"),
            "anees_pos": m["anees_position"], "anees_att": m["anees_attitude"], "integrity": s["integrity"]["status"],
            "zupt": s["factors"].get("zero_velocity", 0), "timings": s["timings_s"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 3, 7])
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--work", default="/tmp/vio-mav")
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    no_zupt = work / "no-zupt.yaml"
    no_zupt.write_text("zupt:\n  enabled: false\n")
    rows = []
    for seed in args.seeds:
        data = work / f"mav-{seed}"
        subprocess.run(CLI + ["simulate", "mav-indoor", "--seed", str(seed), "--duration", str(args.duration), "--out", str(data)],
                       check=True, capture_output=True)
        for label, opt in (("default", None), ("standstill off", no_zupt)):
            r = one(data, work / f"out-{seed}-{'z' if opt is None else 'nz'}", opt)
            rows.append((seed, label, r))
            print(json.dumps({"seed": seed, "case": label, **r}), flush=True)
    print(f"\n| seed | case | ATE start m | ATE SE(3) m | ATE 4-DoF m | ATE SE(3) deg | RPE 1 m, m | RPE 10 m, m | RPE 10 m, deg "
          f"| ANEES pos / att | CPU s ({args.duration:g} s of data) | peak RSS MB | integrity | ZUPT factors |")
    print("|" + "---|" * 14)
    for seed, label, r in rows:
        def f(x, n=4):
            return "-" if x is None else f"{x:.{n}f}"
        print(f"| {seed} | {label} | {f(r['ate_start_m'])} | {f(r['ate_se3_m'])} | {f(r['ate_4dof_m'])} | {f(r['ate_se3_deg'], 3)} | "
              f"{f(r['rpe_1m_m'])} | {f(r['rpe_10m_m'])} | {f(r['rpe_10m_deg'], 3)} | {f(r['anees_pos'], 2)} / {f(r['anees_att'], 2)} | "
              f"{r['cpu_s']:.1f} | {r['rss_mb']:.0f} | {r['integrity']} | {r['zupt']} |")


if __name__ == "__main__":
    main()
