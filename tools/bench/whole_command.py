#!/usr/bin/env python3
"""The whole command as the user waits for it: ``fgnav run`` (batch, online) and ``fgnav compare`` (EKF)
on car-s1 at 200 Hz IMU and 1 Hz GNSS, each a fresh process pinned to one core.

Run by hand (minutes per hour of recording)::

    .venv/bin/python tools/bench/whole_command.py [--durations 600,3600] [--long] [--runs 3] [--workdir DIR]

Every case runs under ``taskset -c CORE /usr/bin/time -v``; the figure is the CPU time of the whole
process (user + sys: imports, reading, solving, writing, the plot), because on a shared machine the
wall clock counts other jobs' time too.  Printed per case: the real-time factor by CPU
(recording duration / (user + sys)), peak RSS, wall time, the load average around the runs (the
median over ``--runs``), the outage drift (``fgnav evaluate``, batch only) and the online latency p99.

The phase table comes from one more batch run in a child process that wraps fgnav's functions with
``time.process_time`` (read, build with preintegration, initialisation, global solve, marginals,
write, plot, imports; "other" is the rest: screening, integrity, summary), and the process's RSS
after each of them with the peak so far (``/proc/self/status``), which shows what grows with the recording.  ``summary.json``'s own
``timings_s`` are wall times (``perf_counter``) and so are not used for the table.  The plot
phase includes importing ``fgnav.report.plots`` (matplotlib), which the command does only when it
plots.

``--fgnav PATH`` puts PATH first on ``PYTHONPATH`` of the children (a worktree or an exported
commit, to compare before and after).  The datasets are simulated once into ``--workdir``
(``car-s1-<duration>``) and reused.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

CASES = {  # name -> fgnav arguments after the dataset (the output folder is added)
    "batch imu+gnss": ["run", "--without", "odometer,nhc"],
    "batch all sensors": ["run"],
    "online lag 0": ["run", "--mode", "online", "--lag", "0", "--without", "odometer,nhc"],
    "online lag 10": ["run", "--mode", "online", "--lag", "10", "--without", "odometer,nhc"],
    "ekf (compare)": ["compare", "--methods", "ekf"],
}
OUTAGES = ["--outage-every", "180", "--outage-duration", "60"]  # 60 s without GNSS every 3 min
SELF = os.path.abspath(__file__)
PHASES = ("imports", "read", "build", "initialisation", "global solve", "marginals", "write", "plot", "other")


def _time_v(text: str) -> dict:
    def num(label):
        m = re.search(rf"{re.escape(label)}: ([0-9.:]+)", text)
        return m.group(1) if m else None
    wall = num("Elapsed (wall clock) time (h:mm:ss or m:ss)")
    parts = [float(p) for p in wall.split(":")] if wall else [float("nan")]
    wall_s = sum(p * 60 ** i for i, p in enumerate(reversed(parts)))
    return {"user_s": float(num("User time (seconds)")), "sys_s": float(num("System time (seconds)")),
            "rss_mb": float(num("Maximum resident set size (kbytes)")) / 1024.0, "wall_s": wall_s}


def _env(fgnav_path: str | None) -> dict:
    env = dict(os.environ)
    if fgnav_path:
        env["PYTHONPATH"] = fgnav_path + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["MPLBACKEND"] = "Agg"
    return env


def timed(cmd: list[str], core: int, env: dict) -> dict:
    """One pinned child under /usr/bin/time -v; its CPU, RSS and wall, with the load average around it."""
    load0 = os.getloadavg()[0]
    p = subprocess.run(["taskset", "-c", str(core), "/usr/bin/time", "-v", *cmd], env=env, capture_output=True, text=True)
    if p.returncode not in (0, 4):  # 4: integrity verdict, the run itself completed
        sys.stderr.write(p.stdout[-2000:] + p.stderr[-4000:])
        raise SystemExit(f"failed ({p.returncode}): {' '.join(cmd)}")
    r = _time_v(p.stderr)
    r["load"] = 0.5 * (load0 + os.getloadavg()[0])
    r["stdout"] = p.stdout
    return r


def simulate(workdir: Path, duration_s: int, env: dict) -> Path:
    ds = workdir / f"car-s1-{duration_s}"
    if not (ds / "dataset.yaml").is_file():
        subprocess.run([sys.executable, "-m", "fgnav.cli", "simulate", "car-s1", "--duration", str(duration_s),
                        "--imu-rate", "200", "--out", str(ds)], env=env, check=True, stdout=subprocess.DEVNULL)
    return ds


def run_case(name: str, ds: Path, out: Path, core: int, env: dict) -> dict:
    args = CASES[name]
    cmd = [sys.executable, "-m", "fgnav.cli", args[0], str(ds), "--out", str(out), *args[1:]]
    if args[0] == "run":
        cmd += [*OUTAGES, "--quiet"]
    else:
        cmd += ["--quiet"]
    shutil.rmtree(out, ignore_errors=True)
    r = timed(cmd, core, env)
    summ = out / "summary.json"
    if args[0] == "run" and summ.is_file():
        s = json.loads(summ.read_text())
        r["latency_p99_ms"] = (s.get("online") or {}).get("latency_ms", {}).get("p99")
        if "online" not in args:
            ev = subprocess.run([sys.executable, "-m", "fgnav.cli", "evaluate", str(out), "--truth", str(ds / "truth.csv"),
                                 "--no-plots"], env=env, capture_output=True, text=True)
            if ev.returncode == 0:
                r["outage_drift_rms_m"] = json.loads((out / "metrics.json").read_text()).get("outage_horiz_drift_rms_m")
    return r


def _rss_mb() -> tuple[float, float]:
    """This process's resident set now and its peak so far [MB] (Linux /proc; NaN elsewhere)."""
    try:
        fields = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines() if ":" in line)
        return float(fields["VmRSS"].split()[0]) / 1024, float(fields["VmHWM"].split()[0]) / 1024
    except (OSError, KeyError, ValueError):
        return float("nan"), float("nan")


def phase_child(ds: str, out: str) -> None:
    """In this process: the batch command with each phase's CPU time recorded (printed as JSON)."""
    import time
    c0 = time.process_time()
    import fgnav.cli as cli
    c1 = time.process_time()
    import fgnav.report.plots as plots  # what plotting imports (matplotlib), counted with the plot
    c2 = time.process_time()
    import fgnav.graph.problem as problem
    import fgnav.io.dataset as dataset
    import fgnav.pipeline as pipeline
    import fgnav.solvers.batch as batch

    acc = dict.fromkeys(PHASES, 0.0)
    acc["imports"], acc["plot"] = c1 - c0, c2 - c1
    memory = [("imports", *_rss_mb())]  # (phase, RSS after it, peak so far) [MB], in call order

    def wrap(owner, attr, phase):
        f = getattr(owner, attr)

        def w(*a, **k):
            t = time.process_time()
            try:
                return f(*a, **k)
            finally:
                acc[phase] += time.process_time() - t
                memory.append((phase, *_rss_mb()))
        setattr(owner, attr, w)

    wrap(dataset, "read_dataset", "read")
    wrap(problem.Problem, "__init__", "build")
    wrap(batch, "outer_loop", "global solve")
    wrap(batch, "gauss_newton_polish", "global solve")
    wrap(batch, "extract_solution", "marginals")
    wrap(pipeline, "write_solution", "write")
    wrap(plots, "plot_solution", "plot")
    smooth_cpu = [0.0]
    f_smooth = batch.smooth

    def smooth(*a, **k):
        t = time.process_time()
        try:
            return f_smooth(*a, **k)
        finally:
            smooth_cpu[0] += time.process_time() - t
    batch.smooth = smooth
    pipeline.smooth = smooth
    rc = cli.main(["run", ds, "--out", out, *CASES["batch imu+gnss"][1:], *OUTAGES, "--quiet"])
    total = time.process_time() - c0
    acc["initialisation"] = smooth_cpu[0] - acc["global solve"] - acc["marginals"]
    acc["other"] = total - sum(v for k, v in acc.items() if k != "other")
    print(json.dumps({"rc": rc, "total_cpu_s": total, "phases_cpu_s": acc, "memory_mb": memory}))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--phase-child", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--durations", default="600,3600", help="comma-separated recording durations [s]")
    ap.add_argument("--long", action="store_true", help="add the 4 h recording (14400 s)")
    ap.add_argument("--runs", type=int, default=3, help="runs per case; medians are printed")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated case names")
    ap.add_argument("--core", type=int, default=0, help="the core to pin every run to")
    ap.add_argument("--workdir", help="datasets and outputs (default: a temporary folder, removed)")
    ap.add_argument("--fgnav", help="put this source tree first on the children's PYTHONPATH")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()
    if args.phase_child:
        phase_child(*args.phase_child)
        return 0
    env = _env(args.fgnav)
    durations = [int(d) for d in args.durations.split(",") if d] + ([14400] if args.long else [])
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    tmp = None if args.workdir else tempfile.mkdtemp(prefix="fgnav-bench-")
    work = Path(args.workdir or tmp).resolve()
    work.mkdir(parents=True, exist_ok=True)
    os.chdir(work)  # ``python -m`` puts the working directory first on sys.path: a source tree there would win over --fgnav
    results = {}
    try:
        for D in durations:
            ds = simulate(work, D, env)
            help_runs = [timed([sys.executable, "-m", "fgnav.cli", "--help"], args.core, env) for _ in range(args.runs)]
            print(f"\ncar-s1 {D} s, 200 Hz IMU, 1 Hz GNSS, outages {OUTAGES[1]}/{OUTAGES[3]} s; medians of {args.runs}, "
                  f"core {args.core}; fgnav --help {statistics.median(h['wall_s'] for h in help_runs):.2f} s wall, "
                  f"{statistics.median(h['user_s'] + h['sys_s'] for h in help_runs):.2f} s CPU")
            print(f"{'case':20s} {'RTF/CPU':>8s} {'CPU s':>7s} {'wall s':>7s} {'RSS MB':>7s} {'load':>5s} {'drift m':>8s} {'p99 ms':>7s}")
            for name in cases:
                rs = [run_case(name, ds, work / f"out-{D}-{name.replace(' ', '_')}", args.core, env) for _ in range(args.runs)]
                med = {k: statistics.median(r[k] for r in rs) for k in ("user_s", "sys_s", "rss_mb", "wall_s", "load")}
                cpu = statistics.median(r["user_s"] + r["sys_s"] for r in rs)
                drift = rs[-1].get("outage_drift_rms_m")
                p99 = rs[-1].get("latency_p99_ms")
                results[f"{D}/{name}"] = {"duration_s": D, "cpu_s": cpu, "rtf_cpu": D / cpu, **med,
                                          "outage_drift_rms_m": drift, "latency_p99_ms": p99}
                print(f"{name:20s} {D / cpu:8.0f} {cpu:7.1f} {med['wall_s']:7.1f} {med['rss_mb']:7.0f} {med['load']:5.1f} "
                      f"{'' if drift is None else f'{drift:.3f}':>8s} {'' if p99 is None else f'{p99:.1f}':>7s}")
            out = work / f"out-{D}-phases"
            shutil.rmtree(out, ignore_errors=True)
            p = subprocess.run(["taskset", "-c", str(args.core), sys.executable, SELF, "--phase-child", str(ds), str(out)],
                               env=env, capture_output=True, text=True)
            if p.returncode != 0:
                sys.stderr.write(p.stderr[-3000:])
                continue
            ph = json.loads(p.stdout.strip().splitlines()[-1])
            results[f"{D}/phases"] = ph
            total = ph["total_cpu_s"]
            print(f"phases of 'batch imu+gnss' (CPU s, one run, {total:.1f} s in all): " + ", ".join(
                f"{k} {v:.2f} ({100 * v / total:.0f} %)" for k, v in ph["phases_cpu_s"].items()))
            print("memory after each phase (RSS now / peak so far, MB): " + ", ".join(
                f"{k} {now:.0f}/{peak:.0f}" for k, now, peak in ph["memory_mb"]))
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
