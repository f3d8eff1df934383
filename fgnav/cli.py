"""Command line: a thin layer over the Python API (``fgnav.pipeline``, ``fgnav.evaluate``, ``fgnav.sim``)."""
from __future__ import annotations

import signal
import sys


def _exit_during_start_up(signum, frame):
    """Ctrl-C or SIGTERM while this module loads: nothing is written yet; exit without a traceback."""
    sys.stderr.write("fgnav: interrupted during start-up\n")
    raise SystemExit(130 if signum == signal.SIGINT else 143)


# Held from here to the end of this module's import (main() then installs its own); a signal the user
# ignored (nohup) stays ignored.  Python's own start-up before this line cannot be covered by fgnav.
_AT_IMPORT = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
for _s, _h in _AT_IMPORT.items():
    if _h in (signal.default_int_handler, signal.SIG_DFL):
        signal.signal(_s, _exit_during_start_up)

import argparse
import json
import logging
from pathlib import Path

from . import __version__
from .errors import ConfigError, FgnavError
from .run_print import listing, print_calibration, print_integrity, print_run

log = logging.getLogger("fgnav")

EPILOG = """\
conventions: navigation frame local ENU; body frame x forward, y left, z up; heading clockwise from
north in [0, 360); pitch nose up positive; roll right side down positive. Dataset format:
docs/dataset-format.md.

examples:
  fgnav simulate car-s1 --out sim/car-s1            # 1 h simulated drive with truth
  fgnav run sim/car-s1 --out out/car-s1              # offline smoothing
  fgnav evaluate out/car-s1 --truth sim/car-s1/truth.csv
  fgnav run data/rtk --out out/rtk --outage-every 120 --outage-duration 30
  fgnav run sim/car-s1 --out out/no-odo --without odometer,nhc   # ablation
  fgnav run sim/car-s1 --out out/online --mode online --lag 10   # causal fixed-lag replay
  fgnav compare sim/car-s1 --methods batch,ekf,rts --out out/cmp # against the Kalman baselines
  fgnav montecarlo car-s1 --runs 50 --duration 300 --methods batch,ekf --out out/mc
"""


class _StderrHandler(logging.Handler):
    """Writes to whatever ``sys.stderr`` is at the time (so redirected or captured streams work)."""

    def emit(self, record):
        try:
            sys.stderr.write(self.format(record) + "\n")
        except Exception:  # pragma: no cover - logging must never raise
            self.handleError(record)


def _setup_logging(verbose: bool) -> None:
    h = _StderrHandler()
    h.setFormatter(logging.Formatter("fgnav: %(levelname)s: %(message)s"))
    log.handlers[:] = [h]
    log.setLevel(logging.DEBUG if verbose else logging.WARNING)
    log.propagate = False


def _parse_outage(text: str) -> tuple[float, float]:
    try:
        a, b = text.split(":")
        start, dur = float(a), float(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"outage {text!r}: expected START_S:DURATION_S, e.g. 600:30") from None
    if dur <= 0:
        raise argparse.ArgumentTypeError(f"outage {text!r}: duration must be positive")
    return start, dur


def _parse_set(text: str):
    """``KEY=VALUE`` of ``fgnav simulate --set`` (the same parser as ``fgnav montecarlo --set``)."""
    from .compare_args import parse_override

    return parse_override(text)


def _set(section, key: str, value, flag: str) -> None:
    """``section.key = value`` through the options' own validation (``validate_assignment``), so a flag
    is checked exactly like the same value in an ``--options`` file; a bad value is a ConfigError naming the flag."""
    from pydantic import ValidationError

    try:
        setattr(section, key, value)
    except ValidationError as err:
        raise ConfigError(f"{flag} {value}: " + "; ".join(e["msg"] for e in err.errors())) from None


#: the option flags of ``fgnav run`` that ``compare`` and ``montecarlo`` do not take, with the value
#: they have when not given (their parsers set these defaults, so :func:`_options_from_args` reads
#: every flag as ``args.x`` for the three commands)
_RUN_ONLY_DEFAULTS = {
    "baseline": None, "heading": None, "fail_on": None, "no_sigma_inflation": False, "noise_calibration": None,  # attitude, integrity
    "range_robust": None, "range_threshold": None, "beacons": None, "gnc": False,  # ranging (docs/ranges.md)
    "mode": None, "lag": None, "max_delay": None, "replay_latency": None, "engine": None,  # online (docs/online.md)
    "propagated_every": None, "realtime": False,
    "without": None, "after": None, "estimate_lever_arm": False, "two_pass": False, "distance_window": None,  # aiding
}


def _options_from_args(args):
    from pydantic import ValidationError

    from .options import RunOptions, load_options

    opt = load_options(args.options) if args.options else RunOptions()
    if args.keyframe_interval is not None:
        _set(opt.keyframes, "max_interval_s", args.keyframe_interval, "--keyframe-interval")
    if args.bias_interval is not None:
        _set(opt.keyframes, "bias_interval_s", args.bias_interval, "--bias-interval")
    if args.no_gnss_velocity:
        opt.gnss.use_velocity = False
    if args.robust is not None:
        opt.gnss.robust = args.robust
    if args.robust_threshold is not None:
        _set(opt.gnss, "robust_threshold", args.robust_threshold, "--robust-threshold")
    opt.gnss.outages = list(opt.gnss.outages) + list(args.outage or [])
    if args.baseline:  # dual-antenna baseline input (docs/baseline-and-alignment.md)
        opt.attitude.baseline.use = args.baseline
    if args.heading:
        opt.attitude.alignment.heading = args.heading
    _aiding_from_args(args, opt)
    _online_from_args(args, opt)
    _ranging_from_args(args, opt)
    if args.fail_on is not None:
        opt.integrity.fail_on = args.fail_on
    if args.no_sigma_inflation:
        opt.integrity.inflate_sigmas = False
    if args.noise_calibration is not None:
        opt.integrity.noise_calibration = {"auto": "auto", "on": True, "off": False}[args.noise_calibration]
    opt.progress = not args.quiet and sys.stderr.isatty()  # no progress bars drawn into log files
    try:  # the whole model once more: validators that look at several fields at once
        return RunOptions.model_validate(opt.model_dump())
    except ValidationError as err:
        raise ConfigError("; ".join(f"option '{'.'.join(map(str, e['loc']))}': {e['msg']}" for e in err.errors())) from None


def _integrity_exit(summary: dict, opt) -> int:
    """Exit status from the solution's integrity (docs/exit-codes.md): raises when it is at least ``--fail-on``."""
    from .errors import IntegrityFailure
    from .integrity.checks import RANK

    integ = summary.get("integrity") or {}
    status = integ.get("status", "ok")
    fail_on = opt.integrity.fail_on
    if fail_on != "never" and RANK[status] >= RANK[fail_on]:
        raise IntegrityFailure(status, integ.get("reasons", []))
    return 0


def _ranging_from_args(args, opt) -> None:
    """``--range-robust``, ``--range-threshold``, ``--gnc``, ``--beacons`` (docs/ranges.md) into ``opt``."""
    rg = opt.ranging.ranges
    if args.range_robust is not None:
        rg.robust = args.range_robust
    if args.range_threshold is not None:
        _set(rg, "robust_threshold", args.range_threshold, "--range-threshold")
    if args.beacons is not None:
        rg.beacons = args.beacons
    if args.gnc:
        rg.gnc = True
        if opt.gnss.robust in ("cauchy", "tukey", "gm"):
            opt.gnss.gnc = True


def _online_from_args(args, opt) -> None:
    """``--mode online --lag S --realtime ...`` (docs/online.md) into ``opt``."""
    if args.mode:
        opt.mode = args.mode
    given = {flag: (key, v) for flag, key, v in (
        ("--lag", "lag_s", args.lag), ("--max-delay", "max_delay_s", args.max_delay),
        ("--replay-latency", "replay_latency_s", args.replay_latency), ("--engine", "engine", args.engine),
        ("--propagated-every", "propagated_every", args.propagated_every)) if v is not None}
    for flag, (key, v) in given.items():
        _set(opt.online, key, v, flag)
    if args.realtime:
        opt.online.realtime = True
    online_only = list(given) + (["--realtime"] if args.realtime else [])
    if online_only and opt.mode != "online":
        raise ConfigError(f"{', '.join(online_only)} apply to the online mode: add --mode online")


def _aiding_from_args(args, opt) -> None:
    """``--without``/``--after`` ablations, odometer and GNSS-QC flags (docs/odometer.md) into ``opt``."""
    from .registry import WITHHELD_AFTER

    without = [n.strip() for w in (args.without or []) for n in w.split(",") if n.strip()]
    after = args.after
    if after is not None:
        if not without:
            raise ConfigError("--after T needs --without NAME (the sensors to withhold after T), e.g. --without gnss --after 1200")
        bad = sorted(set(without) - set(WITHHELD_AFTER))
        if bad:
            raise ConfigError(f"--without {', '.join(bad)} --after: only {', '.join(WITHHELD_AFTER)} can be withheld after a time")
        opt.aiding.withhold_after_s = {**opt.aiding.withhold_after_s, **{n: float(after) for n in without}}
    else:
        opt.without = list(opt.without) + without
    if args.estimate_lever_arm:
        opt.aiding.gnss_lever_arm.estimate = True
    if args.two_pass:
        opt.aiding.gnss_qc.two_pass = True
    if args.distance_window is not None:
        _set(opt.aiding.odometer, "distance_window_m", args.distance_window, "--distance-window")


def _check_withhold_after(opt, rec) -> None:
    """``--without gnss --after T`` with T outside the recording withholds nothing: say so (exit 2)."""
    for name, t in opt.aiding.withhold_after_s.items():
        if not rec.t_start_s <= t < rec.t_end_s:
            raise ConfigError(f"--without {name} --after {t:g}: the recording spans {rec.t_start_s:g} to {rec.t_end_s:g} s, "
                              f"so nothing would be withheld; give a T inside it")


def cmd_run(args) -> int:
    from .io.dataset import read_dataset
    from .io.transaction import output_transaction
    from .pipeline import periodic_outages, run

    opt = _options_from_args(args)
    if args.outage_every is not None and args.outage_duration is None:
        raise ConfigError("--outage-every needs --outage-duration")
    with output_transaction(args.out, inputs=[args.dataset, args.options]) as stage:
        rec = read_dataset(args.dataset, with_truth=False)
        _check_withhold_after(opt, rec)
        if args.outage_every is not None:
            opt.gnss.outages += periodic_outages(rec.t_start_s, rec.t_end_s, args.outage_every, args.outage_duration,
                                                 args.outage_first)
        if opt.mode == "online" and rec.config.pedestrian is None:  # a walk's online mode: docs/pedestrian.md#online
            summary = _run_online(args, rec, opt, stage)
        else:
            sol, summary = run(rec, stage, opt)
            if not args.no_plots:
                from .report.plots import gnss_fixes_w, plot_solution  # matplotlib only when plotting

                plot_solution(sol, summary, stage / "trajectory.png", gnss_fixes=gnss_fixes_w(rec), tables=sol.tables)
            print_run(summary, sol, Path(args.out), stage)
            print_calibration(sol)
            if args.report:  # quality-control report (docs/report.md), inside the transaction
                from .report_cli import report_after_run
                report_after_run(args, rec, opt, summary, stage)
    # after the swap: a failed integrity exits non-zero with its outputs in place (docs/exit-codes.md)
    return _integrity_exit(summary, opt)


def _run_online(args, rec, opt, stage: Path) -> dict:
    """``fgnav run --mode online``: replay the dataset as a stream (see fgnav.online, docs/online.md);
    writes into the staging folder ``stage`` of the caller's output transaction; returns the summary."""
    import numpy as np
    import pandas as pd

    from .errors import InitialisationError
    from .graph.gauge import refuse_online
    from .integrity.batch import check_conventions
    from .online import run_online, table_view

    check_conventions(rec, opt)  # a slip of the whole file stops the replay before it starts (docs/integrity.md)
    refuse_online(rec, opt)  # VIO without GNSS: offline only (fgnav/graph/gauge.py)
    _, summary = run_online(rec, stage, opt, keep_solution=False)
    out = Path(args.out)
    if not (stage / "trajectory.csv").is_file():  # the stream ended before the smoother could start
        notes = "; ".join(summary["diagnostics"][-2:])
        attempts, waiting = summary["online"]["startup"]["attempts"], summary["online"]["startup"]["waiting_for"]
        raise InitialisationError(f"{args.dataset}: the online mode produced no estimate: {attempts} start-up attempts failed"
                                  f" ({notes or 'the start-up needs aiding, e.g. GNSS positions, to anchor the trajectory'})"
                                  + (f"; when the recording ended it was waiting for {waiting}" if waiting else ""))
    traj = pd.read_csv(stage / "trajectory.csv")
    if not args.no_plots:
        from .report.plots import gnss_fixes_w, plot_solution  # matplotlib only when plotting

        plot_solution(table_view(traj), summary, stage / "trajectory.png", gnss_fixes=gnss_fixes_w(rec))
    d, on = summary["dataset"], summary["online"]
    lat = on["latency_ms"]
    print(f"fgnav {__version__}: {d['name']}: {d['duration_s']:.1f} s online, lag {on['lag_s']:g} s, "
          f"{d['gnss_epochs_used']} of {d['gnss_epochs_total']} GNSS epochs used")
    if summary["alignment"] and on["startup"]["startups"]:
        al = summary["alignment"]
        print(f"  start-up at t = {on['startup']['startups'][0]['t_s']:.1f} s: roll {al['roll_deg']:.2f}, "
              f"pitch {al['pitch_deg']:.2f}, heading {al['heading_deg']:.2f} deg")
    if lat.get("p50") is not None:
        work = on.get("work_ms", {})
        print(f"  {on['updates']} keyframe updates: latency to the estimate p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms, "
              f"max {lat['max']:.1f} ms; whole update p50 {work.get('p50', float('nan')):.2f} ms, "
              f"p99 {work.get('p99', float('nan')):.2f} ms")
    print(f"  processing {summary['timings_s']['processing_s']:.1f} s ({summary['real_time_factor']:.1f}x real time), "
          f"peak memory {summary['peak_memory_mb']:.0f} MB")
    print_integrity(summary)
    med = traj.median(numeric_only=True)
    print(f"  median 1-sigma: horizontal {np.hypot(med['sigma_e_m'], med['sigma_n_m']):.3f} m, "
          f"vertical {med['sigma_u_m']:.3f} m, heading {med['sigma_heading_deg']:.3f} deg")
    for msg in summary["diagnostics"]:
        print(f"  note: {msg}")
    if any(on["late_dropped"].values()):
        print(f"  late measurements not used: {on['late_dropped']}")
    print(f"  outputs in {out}/ (trajectory.csv is causal, lag {on['lag_s']:g} s): {listing(stage)}")
    if args.report:  # quality-control report (docs/report.md)
        from .report_cli import report_after_run
        report_after_run(args, rec, opt, summary, stage)
    return summary


def cmd_evaluate(args) -> int:
    """Errors against a reference, written into the run folder (its lock held; each file atomically)."""
    import pandas as pd

    from .errors import DataError
    from .evaluate import evaluate, evaluated_outages, format_metrics
    from .evaluate_dtw import feet_dtw
    from .io.atomic import write_csv
    from .io.dataset import read_truth
    from .io.outputs import write_json
    from .io.transaction import output_lock
    from .report.plots import plot_errors

    out = Path(args.out)
    traj_path = out / "trajectory.csv"
    if not traj_path.is_file():
        raise FgnavError(f"{traj_path}: not found (run 'fgnav run DATASET --out {out}' first)")
    with output_lock(out):
        traj = pd.read_csv(traj_path)
        truth = read_truth(args.truth)
        summary = {}
        sp = out / "summary.json"
        if sp.is_file():
            summary = json.loads(sp.read_text())
        outages = evaluated_outages(summary)
        try:
            m, errors = evaluate(traj, truth, outages, max_gap_s=args.max_gap, dtw=args.dtw or "pedestrian" in summary,
                                 align=args.align or ("start" if summary.get("alignment", {}).get("heading_method") == "gauge" else "none"))
        except ValueError as exc:
            raise DataError(args.truth, str(exc)) from None
        m["truth"] = str(args.truth)
        m["dtw_feet"] = feet_dtw(out)  # a two-foot walk's folder: left against right (None otherwise)
        write_json(out / "metrics.json", m)
        write_csv(out / "errors.csv", errors, float_format="%.10g")
        if not args.no_plots:
            plot_errors(errors, traj, outages, out / "errors.png")
    print(format_metrics(m))
    print(f"metrics written to {out / 'metrics.json'}")
    return 0


def cmd_simulate(args) -> int:
    from .io.transaction import output_transaction
    from .sim import PRESETS, simulate

    if args.preset not in PRESETS:
        raise ConfigError(f"unknown preset {args.preset!r}; available: {', '.join(sorted(PRESETS))}")
    with output_transaction(args.out, command="simulate") as stage:
        simulate(args.preset, stage, seed=args.seed, duration_s=args.duration, imu_rate_hz=args.imu_rate,
                 progress=sys.stderr.isatty(), **dict(args.set or []))  # bars only on a terminal
    print(f"simulated {args.preset} (seed {args.seed}) into {Path(args.out)}")
    return 0


def _demo_dataset() -> Path:
    """The demo drive shipped inside the package (fgnav/data/car-s1-demo; data/car-s1-demo links to it)."""
    p = Path(__file__).resolve().parent / "data" / "car-s1-demo"
    if not (p / "dataset.yaml").is_file():
        raise FgnavError(f"the demo dataset is missing from the installation ({p}): reinstall fgnav")
    return p


def cmd_demo(args) -> int:
    ds = _demo_dataset()
    print(f"demo: smoothing the bundled simulated drive {ds}")
    cmd_run(build_parser().parse_args(["run", str(ds), "--out", args.out] + (["-q"] if args.quiet else [])))
    print()
    print(f"demo: accuracy against the simulation's truth ({ds / 'truth.csv'})")
    return cmd_evaluate(argparse.Namespace(out=args.out, truth=str(ds / "truth.csv"), max_gap=1.0, no_plots=False,
                                           dtw=False, align=None))


def cmd_compare(args) -> int:
    from .compare import CompareOptions, compare, format_comparison
    from .kalman import KalmanOptions

    opt = _options_from_args(args)
    opt.progress = False
    co = CompareOptions(run=opt, kalman=KalmanOptions(gating=args.gating), isolate=not args.in_process,
                        plots=not args.no_plots, progress=not args.quiet)
    from .io.transaction import output_transaction

    with output_transaction(args.out, inputs=[args.dataset, args.options], command="compare") as stage:
        summary = compare(args.dataset, args.methods, stage, co)
        if args.report:  # quality-control report (docs/report.md), inside the transaction
            from .report_cli import report_after_compare
            report_after_compare(args, stage)
    print(format_comparison(summary))
    print(f"comparison written to {Path(args.out) / 'comparison.json'} (plots: position.png, velocity.png, attitude.png)")
    return 0


def cmd_montecarlo(args) -> int:
    from .kalman import KalmanOptions
    from .montecarlo import MonteCarloOptions, format_summary, montecarlo

    opt = _options_from_args(args)
    opt.progress = False
    mo = MonteCarloOptions(workers=args.workers, scheduler=args.scheduler, first_seed=args.first_seed,
                           duration_s=args.duration, imu_rate_hz=args.imu_rate, overrides=dict(args.set or []),
                           run=opt, kalman=KalmanOptions(gating=args.gating), progress=not args.quiet)
    from .io.transaction import output_transaction

    with output_transaction(args.out, inputs=[args.options], command="montecarlo") as stage:
        summary = montecarlo(args.scenario, args.runs, args.methods, stage, mo)
    print(format_summary(summary))
    print(f"Monte Carlo written to {Path(args.out)}/: montecarlo.json, runs.csv, anees_<method>.csv, anees.png")
    return 0


def _add_aiding_flags(r) -> None:
    """Ablations, odometer and GNSS-QC flags of ``fgnav run`` (docs/odometer.md)."""
    r.add_argument("--without", action="append", metavar="NAME",
                   help="leave a sensor out (repeatable or comma-separated): gnss, odometer, nhc, zupt, ...")
    r.add_argument("--after", type=float, metavar="T",
                   help="with --without: withhold those sensors' data only after T [s] (gnss, odometer, nhc), "
                        "e.g. --without gnss --after 1200")
    r.add_argument("--estimate-lever-arm", action="store_true", help="estimate the GNSS antenna lever arm as a state")
    r.add_argument("--two-pass", action="store_true",
                   help="S1's two-pass GNSS screening: reject 5 s windows whose residual scatter exceeds 3 sigma")
    r.add_argument("--distance-window", type=float, metavar="M",
                   help="distance-travelled factor over windows of M metres (distance/pulse odometers; default off)")


#: fgnav evaluate's description (the DTW's definition: fgnav/evaluate_dtw.py)
EVALUATE_HELP = """\
Errors of a run's trajectory.csv against a reference (truth.csv format): RMS and max, ANEES per state
group, outage drift, relative error per distance, and the DTW distance of the horizontal path:

  dtw_m       sqrt(sum |a_i - b_j|^2) over the optimal warping path between the two tracks, both
              resampled to 10 Hz over their own time spans [m] (the classical DTW; dtaidistance)
  dtw_mean_m  the mean |a_i - b_j| along the same path [m]: per sample, comparable across walks

in metrics.json as "dtw" (estimate against the reference over the trajectory's span; for a walk's
run, or any run with --dtw) and, for a two-foot walk's folder (two trajectory_<foot>.csv), "dtw_feet"
(left against right; never 0: the feet walk apart).  Tracks over 700 s (7000 samples) are not
compared (a full cost matrix, 8 N M bytes).  See docs/pedestrian.md#dtw-distance."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fgnav",
        description=("Factor-graph smoothing for integrated navigation (IMU, GNSS, odometer, dual-antenna baseline, "
                     "ranges, camera, lidar): the best trajectory, biases, calibration and their covariances."),
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"fgnav {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log details of every stage")
    p.set_defaults(out=None)  # the commands without --out (the output paths of an OSError, _output_paths)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="smooth a dataset (offline, whole recording)", epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("dataset", help="dataset folder (dataset.yaml + CSV files)")
    r.add_argument("--out", required=True, help="output folder, written as one transaction (docs/exit-codes.md)")
    r.add_argument("--options", help="YAML file with run options (see fgnav.options.RunOptions)")
    r.add_argument("--keyframe-interval", type=float, metavar="S", help="largest interval between keyframes [s] (default 1)")
    r.add_argument("--bias-interval", type=float, metavar="S", help="spacing of IMU bias nodes [s] (default 10)")
    r.add_argument("--no-gnss-velocity", action="store_true", help="ignore GNSS velocity columns")
    r.add_argument("--robust", choices=["none", "huber", "cauchy", "tukey", "gm"], help="robust kernel on GNSS residuals (default huber)")
    r.add_argument("--range-robust", choices=["none", "huber", "cauchy", "tukey", "gm"],
                   help="robust kernel on range residuals (default huber; gm = Geman-McClure)")
    r.add_argument("--range-threshold", type=float, metavar="SIGMAS", help="range kernel threshold in sigmas (default 3)")
    r.add_argument("--gnc", action="store_true",
                   help="graduated non-convexity of the redescending kernels (ranges; GNSS too when its kernel redescends)")
    r.add_argument("--beacons", choices=["as_given", "unknown"],
                   help="unknown: estimate every beacon position (range-only SLAM) whatever beacons.yaml says")
    r.add_argument("--robust-threshold", type=float, metavar="SIGMAS", help="kernel threshold in sigmas (default 5)")
    r.add_argument("--outage", type=_parse_outage, action="append", metavar="START:DURATION",
                   help="withhold GNSS from START for DURATION seconds (repeatable)")
    r.add_argument("--outage-every", type=float, metavar="S", help="withhold GNSS periodically, every S seconds ...")
    r.add_argument("--outage-duration", type=float, metavar="S", help="... for S seconds each")
    r.add_argument("--outage-first", type=float, metavar="T", help="start time of the first periodic outage")
    r.add_argument("--no-plots", action="store_true", help="do not write trajectory.png")
    r.add_argument("--baseline", choices=["angles", "phases"],
                   help="dual-antenna input: the receiver's baseline angles (default) or its carrier phases")
    r.add_argument("--heading", choices=["auto", "baseline", "gyrocompass", "course"],
                   help="initial heading source (default auto: the most accurate available)")
    _add_aiding_flags(r)
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    r.add_argument("--fail-on", choices=["failed", "degraded", "never"],
                   help="exit non-zero (4) when the solution's integrity status is at least this bad (default failed; "
                        "docs/integrity.md, docs/exit-codes.md)")
    r.add_argument("--no-sigma-inflation", action="store_true",
                   help="report the sigmas as computed from the stated noise, even when the residuals say it is too small")
    r.add_argument("--noise-calibration", nargs="?", const="on", choices=["auto", "on", "off"],
                   help="calibrate every sensor group's noise from the residuals and solve with it: auto (default) only "
                        "when the residuals reject the stated noise, on always, off never (docs/integrity.md#noise-calibration)")
    o = r.add_argument_group("online mode (docs/online.md)")
    o.add_argument("--mode", choices=["offline", "online"], help="offline: whole recording (default); online: replay "
                   "as a stream through the fixed-lag smoother, writing the estimates available at the time")
    o.add_argument("--lag", type=float, metavar="S", help="online: smoother lag; each keyframe is written as estimated "
                   "S seconds after it (default 10)")
    o.add_argument("--realtime", action="store_true", help="online: replay at the recording's pace")
    o.add_argument("--max-delay", type=float, metavar="S", help="online: how late an aiding measurement may arrive (default 0.5)")
    o.add_argument("--replay-latency", type=float, metavar="S", help="online replay: deliver aiding measurements S seconds "
                   "after their time stamp (default 0)")
    o.add_argument("--engine", choices=["gtsam-ifls", "isam2"], help="online: fixed-lag engine (default gtsam-ifls)")
    o.add_argument("--propagated-every", type=int, metavar="N", help="online: write the IMU-rate state every N IMU "
                   "samples to propagated.csv")
    r.set_defaults(func=cmd_run)

    e = sub.add_parser("evaluate", help="errors, consistency (NEES) and outage drift against a reference",
                       description=EVALUATE_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("out", help="output folder of 'fgnav run'")
    e.add_argument("--truth", required=True, help="reference trajectory CSV (truth.csv format)")
    e.add_argument("--max-gap", type=float, default=1.0, metavar="S", help="never interpolate the reference across gaps longer than this")
    e.add_argument("--no-plots", action="store_true", help="do not write errors.png")
    e.add_argument("--dtw", action="store_true", help="the DTW distance for a run that is not a walk too")
    e.add_argument("--align", choices=["none", "start", "se3", "4dof"], help="move the reference onto the estimate first "
                   "(odometry without GNSS: docs/camera-lidar.md); default start for such a run, else none")
    e.set_defaults(func=cmd_evaluate)

    s = sub.add_parser("simulate", help="write a simulated dataset with truth")
    s.add_argument("preset", help="scenario preset, e.g. car-s1")
    s.add_argument("--out", required=True, help="dataset folder to write")
    s.add_argument("--seed", type=int, default=0, help="random seed (same seed, same data)")
    s.add_argument("--duration", type=float, metavar="S", help="scenario duration [s] (preset default otherwise)")
    s.add_argument("--imu-rate", type=float, metavar="HZ", help="IMU rate [Hz] (preset default otherwise)")
    s.add_argument("--set", type=_parse_set, action="append", metavar="KEY=VALUE",
                   help="preset field override, e.g. --set site=town --set baseline_length_m=0.15 (repeatable)")
    s.set_defaults(func=cmd_simulate)

    d = sub.add_parser("demo", help="smooth and evaluate the bundled simulated drive")
    d.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    d.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    d.set_defaults(func=cmd_demo)

    k = sub.add_parser("compare", help="run several methods (batch, online, ekf, rts) on one dataset and compare them",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="example:\n  fgnav compare sim/car-s1 --methods batch,ekf,rts --out out/cmp")
    k.add_argument("dataset", help="dataset folder with truth.csv")
    k.add_argument("--out", required=True, help="output folder: comparison.json, comparison.txt, <group>.png, <method>/")
    from .compare_args import add_shared_arguments, parse_override  # light: no fgnav.compare for --help

    add_shared_arguments(k, _parse_outage)
    k.add_argument("--in-process", action="store_true", help="run the methods in this process (no per-method peak memory)")
    k.add_argument("--no-plots", action="store_true", help="do not write the plots")
    k.set_defaults(func=cmd_compare, **_RUN_ONLY_DEFAULTS)

    mc = sub.add_parser("montecarlo", help="simulate N seeds of a scenario and run every method on each, on Dask",
                        formatter_class=argparse.RawDescriptionHelpFormatter,
                        epilog="examples:\n  fgnav montecarlo car-s1 --runs 50 --duration 300 --workers 2 --out out/mc\n"
                               "  fgnav montecarlo car-s1 --runs 50 --duration 300 --scheduler tcp://127.0.0.1:8786 --out out/mc")
    mc.add_argument("scenario", help="simulator preset, e.g. car-s1")
    mc.add_argument("--runs", type=int, required=True, help="number of seeds")
    mc.add_argument("--out", required=True, help="output folder: montecarlo.json, runs.csv, anees_<method>.csv, anees.png")
    add_shared_arguments(mc, _parse_outage)
    mc.add_argument("--workers", type=int, default=2, help="worker processes of the local Dask cluster (default 2)")
    mc.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="use an existing Dask scheduler instead of a local cluster")
    mc.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    mc.add_argument("--duration", type=float, metavar="S", help="scenario duration [s] (preset default otherwise)")
    mc.add_argument("--imu-rate", type=float, metavar="HZ", help="IMU rate [Hz] (preset default otherwise)")
    mc.add_argument("--set", type=parse_override, action="append", metavar="KEY=VALUE",
                    help="scenario override for every seed, e.g. --set gnss_rate_hz=10 (repeatable)")
    mc.set_defaults(func=cmd_montecarlo, **_RUN_ONLY_DEFAULTS)
    from .perception_cli import add_parsers as _add_perception_parsers  # camera, lidar, tracking (docs/camera-lidar.md)
    _add_perception_parsers(sub)
    from .convert_cli import add_parsers as _add_convert_parsers  # convert FORMAT ..., inspect (docs/formats.md)
    _add_convert_parsers(sub)
    from .report_cli import add_parsers as _add_report_parsers  # fgnav report, run/compare --report
    _add_report_parsers(sub)
    from .export_cli import add_parsers as _add_export_parsers  # KML, GPX, GeoJSON, TUM, KITTI (docs/outputs.md)
    _add_export_parsers(sub)
    from .options_cli import add_parsers as _add_options_parsers  # fgnav options --dump (docs/api.md)
    _add_options_parsers(sub)
    from .covariance_cli import add_parsers as _add_covariance_parsers  # covariance analysis (docs/covariance.md)
    _add_covariance_parsers(sub)
    return p


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Python next runs (like SIGINT's KeyboardInterrupt), so that the same clean-up runs."""


#: the signal received, if any: an extension module whose import a signal interrupts reports it as an
#: ``ImportError: initialization failed`` (seen with SIGTERM 0.8-1.3 s into a run), not as the signal
_RECEIVED: list[int] = []


def _on_sigterm(signum, frame):
    _RECEIVED.append(signum)
    raise Terminated()


def _on_sigint(signum, frame):
    _RECEIVED.append(signum)
    raise KeyboardInterrupt()


def _output_paths(args) -> list[Path]:
    """The folders this command writes (an OSError inside one is an output error, exit 5)."""
    if args is None or args.out is None:  # not parsed yet; a command without --out (the top parser's default)
        return []
    return [Path(args.out).absolute()]


def _report_os_error(exc: OSError, args) -> int:
    """One line for an OSError that escaped the commands: the path, what it means, exit 5 (output) or 3."""
    from .errors import EXIT_DATA, EXIT_OUTPUT
    from .io.transaction import advice

    name = exc.filename
    path = Path(name).absolute() if name else None
    is_out = path is not None and any(path == o or o in path.parents or path.parent == o.parent
                                      and path.name.startswith(f".{o.name}.") for o in _output_paths(args))
    where = f"{name}: " if name else ""
    what = "output" if is_out else "input"
    print(f"fgnav: error: {where}{advice(exc)} ({exc.strerror or exc}) [{what}]", file=sys.stderr)
    return EXIT_OUTPUT if is_out else EXIT_DATA


def main(argv=None) -> int:
    """The ``fgnav`` command: every everyday fault is one line on stderr and an exit code (docs/exit-codes.md);
    ``-v`` adds the traceback.  SIGTERM is handled like SIGINT: clean-up runs, the previous outputs stay."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return _main(argv)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    previous_int = signal.getsignal(signal.SIGINT)
    if previous_int in (_exit_during_start_up, signal.default_int_handler):
        signal.signal(signal.SIGINT, _on_sigint)
    try:
        return _main(argv)
    finally:
        signal.signal(signal.SIGTERM, _AT_IMPORT[signal.SIGTERM] if previous is _exit_during_start_up else previous)
        if signal.getsignal(signal.SIGINT) is _on_sigint:
            signal.signal(signal.SIGINT, signal.default_int_handler)


def _main(argv) -> int:
    import traceback

    from .errors import EXIT_DATA, EXIT_INTERNAL, EXIT_NUMERICAL, EXIT_SIGINT, EXIT_SIGTERM

    argv = sys.argv[1:] if argv is None else list(argv)
    verbose = "-v" in argv or "--verbose" in argv
    args = None

    def fail(code: int, message: str) -> int:
        print(f"fgnav: error: {message}", file=sys.stderr)
        if verbose:
            traceback.print_exc()
        return code

    try:
        args = build_parser().parse_args(argv)
        _setup_logging(args.verbose)
        return args.func(args)
    except Terminated:
        print("fgnav: terminated (SIGTERM); the previous outputs are kept", file=sys.stderr)
        return EXIT_SIGTERM
    except KeyboardInterrupt:
        print("fgnav: interrupted; the previous outputs are kept", file=sys.stderr)
        return EXIT_SIGINT
    except FgnavError as exc:
        return fail(exc.exit_code, str(exc))
    except UnicodeDecodeError as exc:
        return fail(EXIT_DATA, f"an input file is not UTF-8 text (byte {exc.start}: {exc.reason}); "
                               "fgnav reads CSV and YAML text files")
    except OSError as exc:
        code = _report_os_error(exc, args)
        if verbose:
            traceback.print_exc()
        return code
    except MemoryError:
        return fail(EXIT_INTERNAL, "out of memory: try a shorter recording or a larger --keyframe-interval")
    except Exception as exc:  # the last line of defence: one line, never a traceback without -v
        if _RECEIVED:  # the signal surfaced as another exception (an interrupted extension import)
            sig = _RECEIVED[-1]
            print(f"fgnav: {'terminated (SIGTERM)' if sig == signal.SIGTERM else 'interrupted'}; the previous outputs "
                  "are kept", file=sys.stderr)
            return EXIT_SIGTERM if sig == signal.SIGTERM else EXIT_SIGINT
        import numpy as np

        if isinstance(exc, np.linalg.LinAlgError):
            return fail(EXIT_NUMERICAL, f"numerical failure: {exc} (a singular system; check the sensors' sigmas and units)")
        return fail(EXIT_INTERNAL, f"internal error: {type(exc).__name__}: {exc} (run with -v for the traceback)")


for _s, _h in _AT_IMPORT.items():  # imported (tests, the console script): the previous handlers until main()
    if signal.getsignal(_s) is _exit_during_start_up:
        signal.signal(_s, _h)

if __name__ == "__main__":
    sys.exit(main())
