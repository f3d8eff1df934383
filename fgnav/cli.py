"""Command line: a thin layer over the Python API (``fgnav.pipeline``, ``fgnav.evaluate``, ``fgnav.sim``)."""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from . import __version__
from .errors import FgnavError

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


def _options_from_args(args):
    from .options import RunOptions, load_options

    opt = load_options(args.options) if args.options else RunOptions()
    if args.keyframe_interval is not None:
        opt.keyframes.max_interval_s = args.keyframe_interval
    if args.bias_interval is not None:
        opt.keyframes.bias_interval_s = args.bias_interval
    if args.no_gnss_velocity:
        opt.gnss.use_velocity = False
    if args.robust is not None:
        opt.gnss.robust = args.robust
    if args.robust_threshold is not None:
        opt.gnss.robust_threshold = args.robust_threshold
    opt.gnss.outages = list(opt.gnss.outages) + list(args.outage or [])
    opt.progress = not args.quiet
    return opt


def cmd_run(args) -> int:
    from .io.dataset import read_dataset
    from .pipeline import periodic_outages, run
    from .report.plots import plot_solution

    opt = _options_from_args(args)
    rec = read_dataset(args.dataset, with_truth=False)
    if args.outage_every is not None:
        if args.outage_duration is None:
            raise FgnavError("--outage-every needs --outage-duration")
        opt.gnss.outages += periodic_outages(rec.t_start_s, rec.t_end_s, args.outage_every, args.outage_duration, args.outage_first)
    sol, summary = run(rec, args.out, opt)
    out = Path(args.out)
    if not args.no_plots:
        plot_solution(sol, summary, out / "trajectory.png")
    _print_run(summary, sol, out)
    return 0


def _print_run(summary, sol, out: Path) -> None:
    d = summary["dataset"]
    tab = sol.navigation_table()
    med = tab.median(numeric_only=True)
    print(f"fgnav {__version__}: {d['name']}: {d['duration_s']:.1f} s, {d['imu_samples']} IMU samples, "
          f"{d['gnss_epochs_used']} of {d['gnss_epochs_total']} GNSS epochs used")
    al = summary["alignment"]
    if al:
        print(f"  alignment: roll {al['roll_deg']:.2f}, pitch {al['pitch_deg']:.2f}, heading {al['heading_deg']:.2f} deg ({al['method']})")
    s = summary["solver"]
    print(f"  graph: {s['keyframes']} keyframes, {s['bias_nodes']} bias nodes, {s['variables']} variables; "
          f"LM {s['lm_iterations']} iterations in {s['outer_iterations']} outer passes")
    rtf = summary["real_time_factor"]
    print(f"  processing {summary['timings_s']['total_s']:.2f} s ({rtf:.0f}x real time), peak memory {summary['peak_memory_mb']:.0f} MB")
    print(f"  median 1-sigma: horizontal {np.hypot(med['sigma_e_m'], med['sigma_n_m']):.3f} m, vertical {med['sigma_u_m']:.3f} m, "
          f"roll {med['sigma_roll_deg']:.3f}, pitch {med['sigma_pitch_deg']:.3f}, heading {med['sigma_heading_deg']:.3f} deg")
    if summary["gnss_outages"]:
        print(f"  GNSS outages: {len(summary['gnss_outages'])} (longest {max(b - a for a, b in summary['gnss_outages']):.1f} s)")
    for dmsg in summary["diagnostics"]:
        print(f"  note: {dmsg}")
    print(f"  outputs in {out}/: trajectory.csv, imu_bias.csv, gnss_residuals.csv, trajectory.tum, summary.json")


def cmd_evaluate(args) -> int:
    from .evaluate import evaluate, format_metrics
    from .io.atomic import write_csv
    from .io.dataset import read_truth
    from .io.outputs import write_json
    from .report.plots import plot_errors

    out = Path(args.out)
    traj_path = out / "trajectory.csv"
    if not traj_path.is_file():
        raise FgnavError(f"{traj_path}: not found (run 'fgnav run DATASET --out {out}' first)")
    traj = pd.read_csv(traj_path)
    truth = read_truth(args.truth)
    outages = []
    sp = out / "summary.json"
    if sp.is_file():
        outages = [tuple(o) for o in json.loads(sp.read_text()).get("gnss_outages", [])]
    try:
        m, errors = evaluate(traj, truth, outages, max_gap_s=args.max_gap)
    except ValueError as exc:
        raise FgnavError(f"{args.truth}: {exc}") from None
    m["truth"] = str(args.truth)
    write_json(out / "metrics.json", m)
    write_csv(out / "errors.csv", errors, float_format="%.10g")
    if not args.no_plots:
        plot_errors(errors, traj, outages, out / "errors.png")
    print(format_metrics(m))
    print(f"metrics written to {out / 'metrics.json'}")
    return 0


def cmd_simulate(args) -> int:
    from .sim import PRESETS, simulate

    if args.preset not in PRESETS:
        raise FgnavError(f"unknown preset {args.preset!r}; available: {', '.join(sorted(PRESETS))}")
    path = simulate(args.preset, args.out, seed=args.seed, duration_s=args.duration, imu_rate_hz=args.imu_rate)
    print(f"simulated {args.preset} (seed {args.seed}) into {path}")
    return 0


def _demo_dataset() -> Path:
    for base in (Path.cwd(), Path(__file__).resolve().parents[1]):
        p = base / "data" / "car-s1-demo"
        if (p / "dataset.yaml").is_file():
            return p
    raise FgnavError("bundled demo dataset data/car-s1-demo not found (run from the fgnav source tree)")


def cmd_demo(args) -> int:
    ds = _demo_dataset()
    print(f"demo: smoothing the bundled simulated drive {ds}")
    ns = argparse.Namespace(dataset=str(ds), out=args.out, options=None, keyframe_interval=None, bias_interval=None,
                            no_gnss_velocity=False, robust=None, robust_threshold=None, outage=None, quiet=args.quiet,
                            outage_every=None, outage_duration=None, outage_first=None, no_plots=False)
    cmd_run(ns)
    print()
    print(f"demo: accuracy against the simulation's truth ({ds / 'truth.csv'})")
    return cmd_evaluate(argparse.Namespace(out=args.out, truth=str(ds / "truth.csv"), max_gap=1.0, no_plots=False))


def cmd_convert(args) -> int:
    from .io import converters

    fn = {"rtklib-drive": converters.convert_rtklib_drive, "comma2k19": converters.convert_comma2k19}[args.format]
    report = fn(args.source, args.out)
    print(f"converted {args.source} into {args.out}: " + ", ".join(f"{k} {v}" for k, v in report.counts.items()))
    for name, value in report.time_offsets_s.items():
        print(f"  time offset, {name}: {value:.4f} s")
    for w in report.warnings:
        print(f"  warning: {w}")
    print(f"  findings and assumptions: {Path(args.out) / 'README.md'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fgnav",
        description="Factor-graph smoothing of IMU + GNSS recordings: the best trajectory, biases and their covariances.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"fgnav {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log details of every stage")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="smooth a dataset (offline, whole recording)", epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("dataset", help="dataset folder (dataset.yaml + CSV files)")
    r.add_argument("--out", required=True, help="output folder (created; files are replaced atomically)")
    r.add_argument("--options", help="YAML file with run options (see fgnav.options.RunOptions)")
    r.add_argument("--keyframe-interval", type=float, metavar="S", help="largest interval between keyframes [s] (default 1)")
    r.add_argument("--bias-interval", type=float, metavar="S", help="spacing of IMU bias nodes [s] (default 10)")
    r.add_argument("--no-gnss-velocity", action="store_true", help="ignore GNSS velocity columns")
    r.add_argument("--robust", choices=["none", "huber", "cauchy"], help="robust kernel on GNSS residuals (default huber)")
    r.add_argument("--robust-threshold", type=float, metavar="SIGMAS", help="kernel threshold in sigmas (default 5)")
    r.add_argument("--outage", type=_parse_outage, action="append", metavar="START:DURATION",
                   help="withhold GNSS from START for DURATION seconds (repeatable)")
    r.add_argument("--outage-every", type=float, metavar="S", help="withhold GNSS periodically, every S seconds ...")
    r.add_argument("--outage-duration", type=float, metavar="S", help="... for S seconds each")
    r.add_argument("--outage-first", type=float, metavar="T", help="start time of the first periodic outage")
    r.add_argument("--no-plots", action="store_true", help="do not write trajectory.png")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    r.set_defaults(func=cmd_run)

    e = sub.add_parser("evaluate", help="errors, consistency (NEES) and outage drift against a reference")
    e.add_argument("out", help="output folder of 'fgnav run'")
    e.add_argument("--truth", required=True, help="reference trajectory CSV (truth.csv format)")
    e.add_argument("--max-gap", type=float, default=1.0, metavar="S", help="never interpolate the reference across gaps longer than this")
    e.add_argument("--no-plots", action="store_true", help="do not write errors.png")
    e.set_defaults(func=cmd_evaluate)

    s = sub.add_parser("simulate", help="write a simulated dataset with truth")
    s.add_argument("preset", help="scenario preset, e.g. car-s1")
    s.add_argument("--out", required=True, help="dataset folder to write")
    s.add_argument("--seed", type=int, default=0, help="random seed (same seed, same data)")
    s.add_argument("--duration", type=float, metavar="S", help="scenario duration [s] (preset default otherwise)")
    s.add_argument("--imu-rate", type=float, metavar="HZ", help="IMU rate [Hz] (preset default otherwise)")
    s.set_defaults(func=cmd_simulate)

    d = sub.add_parser("demo", help="smooth and evaluate the bundled simulated drive")
    d.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    d.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    d.set_defaults(func=cmd_demo)

    c = sub.add_parser("convert", help="convert a public recording into a fgnav dataset")
    c.add_argument("format", choices=["rtklib-drive", "comma2k19"], help="source format")
    c.add_argument("source", help="source folder")
    c.add_argument("--out", required=True, help="dataset folder to write")
    c.set_defaults(func=cmd_convert)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    _setup_logging(args.verbose)
    try:
        return args.func(args)
    except FgnavError as exc:
        print(f"fgnav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fgnav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
