"""Monte Carlo over simulated seeds on Dask: every method on every seed, metrics aggregated.

    from fgnav.montecarlo import montecarlo, MonteCarloOptions
    summary = montecarlo("car-s1", runs=50, methods="batch,ekf,rts", out_dir="out/mc",
                         options=MonteCarloOptions(workers=2, duration_s=300))

Each task simulates one seed into a temporary folder, runs the methods in its worker process
(:func:`fgnav.compare.solve_in_process`; ``ekf`` and ``rts`` share a forward pass) and returns
metrics and per-epoch NEES only.  A failing seed or method returns its error text; the others go on.
By default fgnav starts a local cluster of single-threaded worker processes and stops it at the
end; with ``scheduler="tcp://HOST:PORT"`` it uses an existing cluster (workers need fgnav
importable).

Written to ``out_dir``: ``montecarlo.json`` (aggregates, failures, timing), ``runs.csv`` (one row per
seed and method: status, error, metrics), ``anees_<method>.csv`` (per-epoch ANEES per state group) and
``anees.png``.

Statistics
----------
- RMS over runs: ``sqrt(mean_r(rms_r^2))`` of each per-run RMS (the pooled RMS: every run has the same
  epochs), with mean, standard deviation and maximum across runs; maxima are summarised by their
  median and maximum over runs.
- ANEES per state group (n = 3 dof), :func:`fgnav.evaluate.anees_consistency`: at one epoch the NEES
  summed over M independent runs is chi-square(M n) for a consistent estimator, so the run-averaged
  NEES per dof lies in ``chi2.ppf([0.025, 0.975], M n) / (M n)`` with 95 % probability
  (``bounds``); ``epoch_fraction_inside`` is the fraction of epochs inside (about 0.95 when
  consistent -- but epochs are strongly correlated in time, a smoother's errors over the GNSS-bias
  correlation time, so this fraction is *not* binomial and a value like 0.85 on one Monte Carlo is
  not by itself a rejection).  The time-and-run average ``anees`` is compared with the same bounds:
  a time average of identically distributed, positively correlated terms has no more spread than
  one term, so this test is conservative (valid, rarely rejects).  ``anees_ci95`` adds the 95 %
  confidence interval of the mean of the per-run time averages from their spread across runs
  (Student t with M - 1 dof; runs are independent, so this is valid whatever the time correlation).
"""
from __future__ import annotations

import math
import os
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from .errors import FgnavError
from .evaluate import anees_consistency, evaluate, gnss_outages
from .io.atomic import atomic_path, write_csv
from .kalman import KalmanOptions
from .options import RunOptions

GROUPS = ("position", "velocity", "attitude")
#: per-run metrics aggregated as RMS over runs
RMS_KEYS = ("horiz_rms_m", "vert_rms_m", "vel_rms_mps", "roll_rms_deg", "pitch_rms_deg", "heading_rms_deg",
            "outage_horiz_drift_rms_m")
#: per-run maxima
MAX_KEYS = ("horiz_max_m", "vert_max_m", "vel_max_mps", "heading_max_deg")


@dataclass
class MonteCarloOptions:
    """Settings of :func:`montecarlo`.

    Attributes
    ----------
    workers : int
        Worker processes of the local cluster (ignored with ``scheduler``).
    scheduler : str or None
        Address of an existing Dask scheduler, e.g. ``tcp://127.0.0.1:8786``.
    first_seed : int
    duration_s, imu_rate_hz : float or None
        Scenario length and IMU rate (preset defaults otherwise).
    overrides : dict
        Scenario overrides for every seed (see :func:`fgnav.sim.simulate`).
    seed_overrides : dict
        ``{seed: {override: value}}`` for single seeds (e.g. to reproduce a case).
    run, kalman : RunOptions, KalmanOptions
        Shared by every method and seed.
    progress : bool
    """

    workers: int = 2
    scheduler: str | None = None
    first_seed: int = 0
    duration_s: float | None = None
    imu_rate_hz: float | None = None
    overrides: dict = field(default_factory=dict)
    seed_overrides: dict = field(default_factory=dict)
    run: RunOptions = field(default_factory=lambda: RunOptions(progress=False))
    kalman: KalmanOptions = field(default_factory=KalmanOptions)
    progress: bool = True


def run_seed(scenario: str, seed: int, methods: list[str], duration_s, imu_rate_hz, overrides: dict,
             run_json: str, kalman_json: str) -> dict:
    """One Monte Carlo task (runs in a worker): simulate, run every method, return metrics only.

    Returns
    -------
    dict
        ``seed``, ``status`` ("ok" or "failed"), ``error`` (text), ``duration_s``, ``t_s`` (epochs of
        the NEES), and ``methods``: per method ``status``, ``error``, ``seconds``, ``metrics`` and
        ``nees`` (group -> per-epoch NEES list).
    """
    from .compare import like_for_like, solve_in_process, used_gnss_epochs
    from .io.dataset import read_dataset
    from .sim import simulate

    out = {"seed": int(seed), "status": "ok", "error": "", "methods": {}, "worker_pid": os.getpid()}
    try:
        opt = RunOptions.model_validate_json(run_json)
        kopt = KalmanOptions.model_validate_json(kalman_json)
        with tempfile.TemporaryDirectory(prefix=f"fgnav-mc-{seed}-") as tmp:
            ds = simulate(scenario, Path(tmp) / "ds", seed=int(seed), duration_s=duration_s, imu_rate_hz=imu_rate_hz,
                          **overrides)
            rec = read_dataset(ds)
        out["duration_s"] = rec.t_end_s - rec.t_start_s
        opt, out["sensors_left_out"] = like_for_like(rec, methods, opt)
        outages = gnss_outages(used_gnss_epochs(rec, opt))
        sols = solve_in_process(rec, methods, opt, kopt)
        for name in methods:
            sol, dt = sols[name]
            if isinstance(sol, Exception):
                out["methods"][name] = {"status": "failed", "error": f"{type(sol).__name__}: {sol}", "seconds": dt}
                continue
            tab = sol.navigation_table()
            m, err = evaluate(tab, rec.truth, outages)
            m.pop("outages", None)
            m.pop("within_3sigma", None)
            out["t_s"] = err["t_s"].to_numpy().tolist()
            out["methods"][name] = {"status": "ok", "error": "", "seconds": dt, "metrics": m,
                                    "nees": {g: err[f"nees_{g}"].to_numpy().tolist() for g in GROUPS if f"nees_{g}" in err}}
    except Exception as exc:
        out.update(status="failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=5))
    return out


class _Cluster:
    """A Dask client on an existing scheduler, or on a local cluster started (and stopped) here."""

    def __init__(self, workers: int, scheduler: str | None):
        from dask.distributed import Client, LocalCluster

        self.cluster = None
        if scheduler:
            self.client = Client(scheduler, timeout="20s")
        else:
            self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                        dashboard_address=":0", silence_logs=40)
            self.client = Client(self.cluster)

    @property
    def n_workers(self) -> int:
        return len(self.client.scheduler_info().get("workers", {}))

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def montecarlo(scenario: str, runs: int, methods, out_dir, options: MonteCarloOptions | None = None) -> dict:
    """Simulate ``runs`` seeds of ``scenario`` and run ``methods`` on each, on Dask.

    Returns the content of ``montecarlo.json`` (see the module docstring for the statistics).
    """
    from dask.distributed import as_completed
    from tqdm.auto import tqdm

    from .compare import parse_methods
    from .sim import PRESETS

    o = options or MonteCarloOptions()
    names = parse_methods(methods)
    if scenario not in PRESETS:
        raise FgnavError(f"unknown scenario {scenario!r}; available: {', '.join(sorted(PRESETS))}")
    if runs < 1:
        raise FgnavError("--runs must be at least 1")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(o.first_seed, o.first_seed + runs))
    run_json, kalman_json = o.run.model_dump_json(), o.kalman.model_dump_json()
    t0 = time.perf_counter()
    cl = _Cluster(o.workers, o.scheduler)
    try:
        t_ready = time.perf_counter()
        futures = [cl.client.submit(run_seed, scenario, s, names, o.duration_s, o.imu_rate_hz,
                                    {**o.overrides, **o.seed_overrides.get(s, {})}, run_json, kalman_json,
                                    pure=False, key=f"fgnav-seed-{s}-{time.time_ns()}")
                   for s in seeds]
        results = []
        bar = tqdm(total=len(futures), desc=f"{scenario} x {runs}", unit="run", disable=None if o.progress else True)  # None: off unless stderr is a terminal
        for fut in as_completed(futures):
            try:
                res = fut.result()
            except Exception as exc:
                res = {"seed": -1, "status": "failed", "error": f"{type(exc).__name__}: {exc}", "methods": {}}
            results.append(res)
            bar.update(1)
            if res["status"] != "ok":
                bar.write(f"seed {res['seed']}: failed: {res['error'].splitlines()[0] if res['error'] else ''}")
        bar.close()
        n_workers = cl.n_workers
    finally:
        cl.close()
    wall = time.perf_counter() - t0
    results.sort(key=lambda r: r["seed"])
    summary = aggregate(results, names)
    summary.update(scenario=scenario, runs=runs, seeds=seeds, methods_requested=names,
                   duration_s=o.duration_s, imu_rate_hz=o.imu_rate_hz, overrides=o.overrides,
                   cluster={"scheduler": o.scheduler or "local", "workers": n_workers},
                   wall_clock_s=wall, tasks_wall_clock_s=wall - (t_ready - t0))
    summary["cluster_start_s"] = t_ready - t0
    _write(out, results, summary, names)
    return summary


def _ci95(x: np.ndarray) -> list[float] | None:
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return None
    h = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x))
    return [float(x.mean() - h), float(x.mean() + h)]


def aggregate(results: list[dict], methods: list[str]) -> dict:
    """Aggregates over the successful runs of each method (see the module docstring)."""
    summary = {"failures": [], "methods": {}}
    for r in results:
        if r["status"] != "ok":
            summary["failures"].append({"seed": r["seed"], "method": None, "error": r["error"]})
        for name, mr in r.get("methods", {}).items():
            if mr["status"] != "ok":
                summary["failures"].append({"seed": r["seed"], "method": name, "error": mr["error"]})
    for name in methods:
        ok = [r for r in results if r["status"] == "ok" and r["methods"].get(name, {}).get("status") == "ok"]
        ms = {"runs_ok": len(ok)}
        if ok:
            met = [r["methods"][name]["metrics"] for r in ok]
            for k in RMS_KEYS:
                x = np.array([m.get(k) if m.get(k) is not None else np.nan for m in met], float)
                x = x[np.isfinite(x)]
                if len(x):
                    ms[k] = {"rms_over_runs": float(np.sqrt(np.mean(x**2))), "mean": float(x.mean()),
                             "std": float(x.std(ddof=1)) if len(x) > 1 else 0.0, "max": float(x.max())}
            for k in MAX_KEYS:
                x = np.array([m.get(k) if m.get(k) is not None else np.nan for m in met], float)
                x = x[np.isfinite(x)]
                if len(x):
                    ms[k] = {"median": float(np.median(x)), "max": float(x.max())}
            sec = np.array([r["methods"][name]["seconds"] for r in ok])
            dur = np.array([r["duration_s"] for r in ok])
            ms["time_ratio_mean"] = float(np.mean(sec / dur))
            for g in GROUPS:
                rows = [np.asarray(r["methods"][name]["nees"].get(g, []), float) for r in ok]
                if not rows or any(len(x) == 0 for x in rows):
                    continue
                K = min(len(x) for x in rows)
                X = np.vstack([x[:K] for x in rows])
                c = anees_consistency(X, 3)
                c["anees_ci95"] = _ci95(np.nanmean(X, axis=1) / 3.0)
                c["per_epoch"] = (np.nanmean(X, axis=0) / 3.0).tolist()
                ms[f"anees_{g}"] = c
        summary["methods"][name] = ms
    ts = next((r["t_s"] for r in results if r["status"] == "ok" and "t_s" in r), [])
    summary["t_s"] = ts
    summary["sensors_left_out"] = sorted({x for r in results for x in r.get("sensors_left_out", [])})
    return summary


def _write(out: Path, results: list[dict], summary: dict, methods: list[str]) -> None:
    from .io.outputs import write_json

    rows = []
    for r in results:
        if r["status"] != "ok":
            rows.append({"seed": r["seed"], "method": "", "status": "failed", "error": r["error"]})
            continue
        for name in methods:
            mr = r["methods"].get(name, {"status": "failed", "error": "not run"})
            row = {"seed": r["seed"], "method": name, "status": mr["status"], "error": mr.get("error", ""),
                   "seconds": mr.get("seconds"), "time_ratio": (mr.get("seconds") or np.nan) / r["duration_s"]}
            for k, v in (mr.get("metrics") or {}).items():
                if isinstance(v, (int, float)) or v is None:
                    row[k] = v
            rows.append(row)
    write_csv(out / "runs.csv", pd.DataFrame(rows), float_format="%.6g")
    t = np.asarray(summary.get("t_s", []), float)
    for name in methods:
        ms = summary["methods"][name]
        data = {"t_s": t}
        for g in GROUPS:
            c = ms.get(f"anees_{g}")
            if c is not None and len(c["per_epoch"]) == len(t):
                data[f"anees_{g}"] = c["per_epoch"]
        if len(data) > 1:
            write_csv(out / f"anees_{name}.csv", pd.DataFrame(data), float_format="%.6g")
    slim = {k: v for k, v in summary.items() if k != "t_s"}
    slim["methods"] = {n: {k: ({kk: vv for kk, vv in v.items() if kk != "per_epoch"} if isinstance(v, dict) else v)
                           for k, v in ms.items()} for n, ms in summary["methods"].items()}
    write_json(out / "montecarlo.json", slim)
    _plot_anees(summary, methods, out / "anees.png")


def _plot_anees(summary: dict, methods: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(summary.get("t_s", []), float)
    if not len(t):
        return
    fig, axes = plt.subplots(3, 1, figsize=(12, 8), sharex=True)
    for ax, g in zip(axes, GROUPS, strict=False):
        lo = hi = None
        for name in methods:
            c = summary["methods"][name].get(f"anees_{g}")
            if c is None or len(c["per_epoch"]) != len(t):
                continue
            ax.semilogy(t, c["per_epoch"], lw=0.8, label=f"{name} (mean {c['anees']:.2f}, "
                        f"{100 * c['epoch_fraction_inside']:.0f}% of epochs inside)")
            lo, hi = c["bounds"]
        if lo is not None:
            ax.axhline(lo, color="k", ls="--", lw=0.8)
            ax.axhline(hi, color="k", ls="--", lw=0.8, label="chi-square 95 % bounds")
        ax.axhline(1.0, color="gray", lw=0.5)
        ax.set_ylabel(f"ANEES {g}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_title(f"{summary.get('scenario', '')}: ANEES per epoch over {summary.get('runs', '')} runs")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def format_summary(summary: dict) -> str:
    """Printed table of a Monte Carlo summary."""
    names = list(summary["methods"])
    w = 16
    lines = [f"{summary['scenario']}: {summary['runs']} runs on {summary['cluster']['workers']} workers "
             f"({summary['cluster']['scheduler']}), wall clock {summary['wall_clock_s']:.1f} s "
             f"(tasks {summary['tasks_wall_clock_s']:.1f} s)"
             + (f"; left out of every method: {', '.join(summary['sensors_left_out'])}" if summary.get("sensors_left_out") else ""),
             f"{'':28s}" + "".join(f"{n:>{w}s}" for n in names)]
    lines.append(f"{'runs ok':28s}" + "".join(f"{summary['methods'][n]['runs_ok']:>{w}d}" for n in names))
    for k in RMS_KEYS:
        vals = [summary["methods"][n].get(k) for n in names]
        if all(v is None for v in vals):
            continue
        lines.append(f"{k + ' (RMS over runs)':28s}" + "".join(f"{'-' if v is None else format(v['rms_over_runs'], '.4f'):>{w}s}" for v in vals))
    for g in GROUPS:
        vals = [summary["methods"][n].get(f"anees_{g}") for n in names]
        if all(v is None for v in vals):
            continue
        cells = ["-" if v is None else f"{v['anees']:.2f}{'' if v['inside'] else '!'} ({100 * v['epoch_fraction_inside']:.0f}%)"
                 for v in vals]
        lines.append(f"{'ANEES ' + g + ' (% ep. in)':28s}" + "".join(f"{c:>{w}s}" for c in cells))
    b = next((summary["methods"][n][f"anees_{g}"]["bounds"] for n in names for g in GROUPS
              if summary["methods"][n].get(f"anees_{g}")), None)
    if b:
        lines.append(f"ANEES chi-square 95 % bounds (M*3 dof): [{b[0]:.3f}, {b[1]:.3f}]; '!' = outside")
    fails = summary["failures"]
    for f in fails[:10]:
        first = f["error"].splitlines()[0] if f["error"] else ""
        lines.append(f"failed: seed {f['seed']}" + (f" {f['method']}" if f["method"] else "") + f": {first}")
    if len(fails) > 10:
        lines.append(f"... {len(fails) - 10} more failures (runs.csv has every error)")
    return "\n".join(lines)


__all__ = ["MonteCarloOptions", "aggregate", "format_summary", "montecarlo", "run_seed"]
