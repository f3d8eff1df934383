"""A recorded dataset played through the online navigator: :func:`replay`, :func:`run_online` (``fgnav
run DATASET --mode online``) and :func:`run_method` (a method of :mod:`fgnav.compare`)."""
from __future__ import annotations

import time

import numpy as np

from ..errors import ConfigError
from ..graph.gnss_block import withhold_outages
from ..graph.streaming import select_epochs
from ..integrity.online import IntegrityMonitor
from ..io.dataset import read_dataset
from ..io.stream_outputs import FolderSink, MemorySink
from ..options import RunOptions
from ..recording import Recording
from ..second_imu import online_recording
from ..summary import run_summary
from .navigator import OnlineNavigator


def _events(rec: Recording, options: RunOptions):
    """Arrival order of a recording's measurements: ``(arrival_s, kind, payload)``, IMU first on ties;
    and the GNSS stream as replayed (outages withheld)."""
    lat = options.online.replay_latency_s
    ev = []
    if rec.gnss is not None and rec.config.gnss is not None:
        g = withhold_outages(rec.gnss, options.gnss.outages)
        for m in range(len(g.t_s)):
            ev.append((float(g.t_s[m]) + lat, 1, "gnss", m))
        gnss = g
    else:
        gnss = None
    for name, s in rec.streams.items():
        for m in range(len(s.t_s)):
            ev.append((float(s.t_s[m]) + lat, 1, name, m))
    ev.sort(key=lambda e: (e[0], e[1]))
    return ev, gnss


def replay(rec: Recording, options: RunOptions, sink=None, progress: bool = False, imu_chunk: int = 10):
    """Play a recording through an :class:`OnlineNavigator` in arrival order; returns the navigator (closed).

    IMU samples are pushed in chunks of at most ``imu_chunk`` samples and never past the arrival of
    the next aiding measurement, which arrives ``online.replay_latency_s`` after its time stamp.
    With ``online.realtime`` the replay waits for the wall clock to reach each sample's time.
    """
    from tqdm.auto import tqdm

    nav = OnlineNavigator(rec.config, rec.frame, options, sink=sink, streams=list(rec.streams))
    events, gnss = _events(rec, options)
    imu = rec.imu
    n = len(imu.t_s)
    k = 0
    realtime = options.online.realtime
    wall0, t0 = time.perf_counter(), float(imu.t_s[0])
    bar = tqdm(total=float(imu.t_s[-1] - imu.t_s[0]), disable=not progress, unit="s", desc="online", leave=False,
               bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s [{elapsed}<{remaining}]")
    shown = t0

    def pace(t):
        if realtime:
            lag = (t - t0) - (time.perf_counter() - wall0)
            if lag > 0:
                time.sleep(lag)

    def push_imu_until(t_arrival):
        nonlocal k, shown
        while k < n and imu.t_s[k] <= t_arrival:
            e = int(min(n, k + imu_chunk, np.searchsorted(imu.t_s, t_arrival, side="right")))
            pace(float(imu.t_s[e - 1]))
            nav.push_imu(imu.t_s[k:e], imu.gyro_radps[k:e], imu.accel_mps2[k:e], imu.dt_s[k:e])
            k = e
            if imu.t_s[k - 1] - shown >= 10.0:
                bar.update(float(imu.t_s[k - 1] - shown))
                shown = float(imu.t_s[k - 1])

    for t_arr, _, name, m in events:
        push_imu_until(t_arr)
        pace(t_arr)
        if name == "gnss":
            nav.push_gnss(gnss.select(np.array([m])))
        else:
            nav.push(name, select_epochs(rec.streams[name], np.array([m])))
    push_imu_until(np.inf)
    bar.close()
    nav.close()
    return nav


class _Table:
    """What :func:`fgnav.report.plots.plot_solution` reads of a solution, from a written trajectory.csv."""

    def __init__(self, tab):
        self._tab = tab

    def navigation_table(self):
        return self._tab


def table_view(tab):
    """A written ``trajectory.csv`` (DataFrame) seen as a solution by the plots."""
    return _Table(tab)


class Tee:
    """Two sinks fed the same records (a folder and a memory sink)."""

    def __init__(self, *sinks):
        self.sinks = sinks

    def keyframe(self, rec, which: str) -> None:
        for s in self.sinks:
            s.keyframe(rec, which)

    def bias(self, rec) -> None:
        for s in self.sinks:
            s.bias(rec)

    def table_rows(self, stem: str, rows) -> None:
        for s in self.sinks:
            s.table_rows(stem, rows)

    def update(self, row: dict) -> None:
        for s in self.sinks:
            s.update(row)

    def propagated_state(self, row: dict) -> None:
        for s in self.sinks:
            s.propagated_state(row)

    def idle(self) -> None:
        for s in self.sinks:
            s.idle()


def run_online(dataset, out_dir=None, options: RunOptions | None = None, progress: bool | None = None,
               keep_solution: bool = True):
    """Replay a dataset through the online mode; write its outputs when ``out_dir`` is given.

    Returns ``(solution, summary)`` like :func:`fgnav.pipeline.run`; the solution is the causal one
    (``trajectory.csv``), or None when ``keep_solution`` is false (then nothing grows in memory with
    the length of the recording).
    """
    options = options or RunOptions(mode="online")
    progress = options.progress if progress is None else progress
    t_start = time.perf_counter()
    rec = dataset if isinstance(dataset, Recording) else read_dataset(dataset, with_truth=False)
    if rec.config.pedestrian is not None:
        raise ConfigError("--mode online: a walk (a pedestrian section in dataset.yaml) is smoothed offline only "
                          "(docs/pedestrian.md)")
    rec = online_recording(rec, options)  # a second IMU: refused, or dropped with --without second_imu
    t_read = time.perf_counter()
    mem = MemorySink(rec.frame) if (keep_solution or out_dir is None) else None
    folder = FolderSink(out_dir, rec.frame, propagated=options.online.propagated_every > 0) if out_dir is not None else None
    sink = Tee(folder, mem) if folder is not None and mem is not None else (folder or mem)
    monitor = sink = IntegrityMonitor(sink, options.integrity)  # a status with every update (docs/integrity.md)
    ok = False
    try:
        nav = replay(rec, options, sink, progress=progress)
        ok = True
    finally:
        if not ok and folder is not None:
            folder.close(None, ok=False)
    t_done = time.perf_counter()
    _, used = _events(rec, options)
    if used is not None and "gnss" in options.aiding.withhold_after_s:  # --without gnss --after T: not used after T
        used = used.select(used.t_s <= options.aiding.withhold_after_s["gnss"])
    online = nav.summary()
    solver = {"keyframes": online["updates"] + sum(s["keyframes"] for s in online["startup"]["startups"]),
              "engine": online["engine"], "factorization": online["factorization"]}
    summary = run_summary(
        rec, options, mode="online", gnss_used_t_s=None if used is None else used.t_s,
        gnss_epochs_used=0 if used is None else len(used.t_s) - sum(nav.stats.late_dropped.values()),
        alignment=nav.alignment, sections={"solver": solver, "online": online},
        timings_s={"read_s": t_read - t_start, "processing_s": t_done - t_read, "total_s": t_done - t_start,
                   "startup_s": online["startup"]["wall_s"]},
        processing_s=t_done - t_read,
        diagnostics=online["notes"] + [r["message"] + "; " + r["action"] for r in online["recoveries"]],
        integrity=monitor.report())
    if folder is not None:
        folder.close(summary, ok=True)
    sol = mem.solution("lag") if mem is not None else None
    if sol is not None:
        sol.method = "online"
        sol.alignment = nav.alignment
        sol.stats.update(online=online)
        sol.diagnostics += summary["diagnostics"]
    return sol, summary


def run_method(rec: Recording, opt: RunOptions, kopt=None):
    """The online mode as a method of :mod:`fgnav.compare`: ``fn(recording, run_options, kalman_options) -> Solution``.

    Replays ``rec`` with ``opt`` (its ``online`` section: lag, engine, ...) and returns the causal
    solution: each keyframe as it was estimated ``opt.online.lag_s`` after it.
    """
    o = opt.model_copy(deep=True)
    o.mode = "online"
    o.progress = False
    sol, _ = run_online(rec, None, o, progress=False)
    return sol
