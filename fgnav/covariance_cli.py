"""Command-line subcommands of the covariance analysis (docs/covariance.md), registered by
:func:`add_parsers` into ``fgnav``'s parser:

- ``fgnav covariance MODEL.yaml [--out OUT] [--lag S] [--gap NAME:START:END] [--outage 120,240]``:
  the 1-sigma over time of every state and named combination of a linear-Gaussian model for the
  filter, fixed lags and the smoother, by an associative Kalman scan (``--method scan``) checked
  against one GTSAM factor graph, or from the graph (``--method graph``) checked against the
  Riccati filter + RTS; steady values; estimability; plots; outage tables; with ``--data``, the
  graph's estimates;
- ``fgnav predict DATASET [--without S] [--set K=V] [--true-noise K=V] [--trade]``: the sigmas the full
  navigation problem reaches with the dataset's sensors, from its linearisation at the truth (no
  optimisation); with a truth model of the noise, also the actual error of that estimator.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

from .errors import ConfigError, DataError


def _gap(text: str) -> tuple[str, float, float]:
    try:
        name, a, b = text.rsplit(":", 2)
        return name, float(a), float(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"gap {text!r}: expected NAME:START_S:END_S (NAME '*' for all), e.g. y:3000:3120") from None


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated seconds, e.g. 120,240,600") from None


def _override(text: str):
    from .compare import (
        parse_override,  # KEY=VALUE, the same parser as fgnav montecarlo --set
    )

    return parse_override(text)


def _read_data(path, model) -> np.ndarray:
    """(N, p) measurements at the model's epochs from a CSV with ``t_s`` and one column per measurement."""
    import numpy as np
    import pandas as pd

    try:
        df = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise DataError(path, f"cannot read: {exc}") from None
    if "t_s" not in df:
        raise DataError(path, "missing column", field="t_s")
    names = [m.name for m in model.meas]
    unknown = [c for c in df.columns if c != "t_s" and c not in names]
    if unknown:
        raise DataError(path, f"not a measurement of the model (measurements: {', '.join(names)})", field=unknown[0])
    k = np.rint(df["t_s"].to_numpy(float) / model.step_s).astype(int)
    off = np.abs(k * model.step_s - df["t_s"].to_numpy(float)) > 1e-6 * max(model.step_s, 1.0)
    bad = np.flatnonzero(off | (k < 0) | (k >= model.n_epochs))
    if len(bad):
        raise DataError(path, f"t_s = {df['t_s'].iloc[bad[0]]} is not an epoch of the model (every {model.step_s:g} s "
                        f"from 0 to {model.t_s[-1]:g} s)", line=int(bad[0]) + 2, field="t_s")
    data = np.full((model.n_epochs, len(names)), np.nan)
    for j, n in enumerate(names):
        if n in df:
            data[k, j] = df[n].to_numpy(float)
    return data


def cmd_covariance(args) -> int:
    import pandas as pd

    from .covariance.analysis import analyse
    from .covariance.model import load_model
    from .io.atomic import write_csv

    model = load_model(args.model)
    gaps: dict = {}
    for name, a, b in args.gap or []:
        if name != "*" and name not in {m.name for m in model.meas}:
            raise ConfigError(f"--gap {name}: not a measurement of the model ({', '.join(m.name for m in model.meas)})")
        gaps.setdefault(name, []).append((a, b))
    show = args.show.split(",") if args.show else None
    data = _read_data(args.data, model) if args.data else None
    an = analyse(model, lags_s=args.lag or (), gaps=gaps or None, check=not args.no_check, show=show, data=data,
                 method=args.method, reference=args.check_against)
    print(f"fgnav covariance: {model.name}: {model.n} states, {len(model.meas)} measurements, {model.n_epochs} epochs "
          f"of {model.step_s:g} s; {'GTSAM graph' if an.method == 'graph' else 'scan'} "
          f"{an.timings_s['analysis_cpu_s']:.2f} s CPU")
    if an.check_rel:
        ref = "the GTSAM graph" if an.check_rel["reference"] == "graph" else "Riccati + RTS"
        print(f"  check against {ref}: largest relative sigma difference filter {an.check_rel['filter']:.1e}, "
              f"smoother {an.check_rel['smoother']:.1e}")
    fmt = {"float_format": lambda x: f"{x:.5g}"}
    print("  " + an.summary().to_string(index=False, **fmt).replace("\n", "\n  "))
    if an.steady is not None:
        print(f"  {an.steady_note}:")
        print("  " + an.steady.to_string(index=False, **fmt).replace("\n", "\n  "))
    else:
        print(f"  steady state: {an.steady_note}")
    out = Path(args.out) if args.out else None
    if out is not None:
        write_csv(out / "covariance.csv", an.table())
        if an.steady is not None:
            write_csv(out / "steady.csv", an.steady)
        if data is not None:
            est = {"t_s": an.t_s}
            for i, s in enumerate(model.names):
                est[f"{s}.filter"] = an.result.x_filter[:, i]
                est[f"{s}.smoother"] = an.result.x_smoother[:, i]
            write_csv(out / "estimates.csv", pd.DataFrame(est))
        if not args.no_plot:
            from .covariance.plots import plot_analysis

            plot_analysis(an, out / "covariance.png", names=an.names[:6])
    if args.outage:
        from .covariance.outage import outage_study
        from .covariance.plots import peak_text, plot_analysis

        df, runs = outage_study(model, args.outage, measurement=args.outage_measurement, show=show, lags_s=args.lag or ())
        print(f"  outage study ({args.outage_measurement if args.outage_measurement != '*' else 'every measurement'} "
              f"absent, gap centred at {model.t_s[-1] / 2:g} s): peak sigma inside the gap")
        print("  " + peak_text(df).replace("\n", "\n  "))
        if out is not None:
            write_csv(out / "outage.csv", df)
            if not args.no_plot:
                plot_analysis(an, out / "outage.png", names=an.names[:6], runs=runs)
    if out is not None:
        print(f"  outputs in {out}/: " + ", ".join(sorted(p.name for p in out.iterdir())))
    return 0


def _dataset_or_preset(args):
    """The dataset folder, or a simulator preset (``car-s1``) simulated now into a temporary folder."""
    import tempfile

    from .io.dataset import read_dataset
    from .sim import PRESETS

    if Path(args.dataset).is_dir() or args.dataset not in PRESETS:
        return read_dataset(args.dataset)
    from .sim.runner import simulate

    tmp = tempfile.mkdtemp(prefix="fgnav-predict-")
    print(f"fgnav predict: simulating {args.dataset} (seed {args.seed}"
          f"{'' if args.duration is None else f', {args.duration:g} s'}) into {tmp}")
    return read_dataset(simulate(args.dataset, Path(tmp) / args.dataset, seed=args.seed, duration_s=args.duration))


def cmd_predict(args) -> int:
    from .covariance.predict import apply_overrides, group_rms, predict, trade_study
    from .covariance.truth_model import TrueNoise
    from .io.atomic import write_csv
    from .options import RunOptions, load_options

    rec = _dataset_or_preset(args)
    opt = load_options(args.options) if args.options else RunOptions()
    opt.progress = False
    without = [s for w in args.without or [] for s in w.split(",") if s]
    rec2, opt2 = apply_overrides(rec, opt, args.set or [])
    opt2.without = sorted(set(opt2.without) | set(without))
    true_noise = [TrueNoise.parse(k, v) for k, v in args.true_noise or []]
    out = predict(rec2, opt2, true_noise or None)
    nav, problem = out[0], out[2]
    print(f"fgnav predict: {rec.config.name}: {problem.K} keyframes, sensors "
          f"{', '.join(b.name for b in problem.blocks)}; linearised at the truth, not optimised")
    rms = group_rms(nav)
    print("  predicted 1-sigma, RMS over the run: " + ", ".join(f"{k} {v:.4g}" for k, v in rms.items()))
    if true_noise:
        act = out[3]
        derived = ", ".join(f"{k} {v:.4g}" for k, v in act.true_rms.items())
        print(f"  truth model: {', '.join(f'{e.key}={e.value}' for e in true_noise)}"
              + (f" (RMS of the true error on those rows: {derived})" if derived else ""))
        arms = group_rms(act.nav)
        print(f"  actual error (root mean square expected under the truth model, {act.cpu_s:.1f} s CPU), RMS over the run: "
              + ", ".join(f"{k} {v:.4g} ({v / rms[k]:.3f} x configured)" for k, v in arms.items()))
        sig = [c for c in nav.columns if c.startswith("sigma_")]
        nav = nav.join(act.nav[sig].add_prefix("actual_"))
    if args.out:
        write_csv(Path(args.out) / "predicted_sigmas.csv", nav)
    if args.trade:
        cases = {"as given": ([], [])}
        for b in problem.blocks:
            cases[f"without {b.name}"] = ([b.name], [])
        if rec.gnss is not None:
            cases["GNSS 5x noisier"] = ([], [("gnss.sigma_scale", 5.0)])
        df = trade_study(rec2, cases, opt2)
        print("  trade study: RMS predicted sigma per group")
        print("  " + df.to_string(index=False, float_format=lambda x: f"{x:.4g}").replace("\n", "\n  "))
        if args.out:
            write_csv(Path(args.out) / "trade.csv", df)
    return 0


def add_parsers(sub) -> None:
    """Add the subcommands to ``fgnav``'s subparsers."""
    c = sub.add_parser("covariance", help="covariance analysis of a linear-Gaussian model (YAML): filter, lag, smoother sigmas")
    c.add_argument("model", help="model file (docs/covariance.md)")
    c.add_argument("--out", help="folder for covariance.csv, steady.csv, outage.csv, estimates.csv and figures")
    c.add_argument("--lag", type=float, action="append", metavar="S", help="a fixed lag to report [s] (repeatable)")
    c.add_argument("--show", metavar="NAMES", help="comma-separated states/outputs to report (default: all)")
    c.add_argument("--gap", type=_gap, action="append", metavar="NAME:START:END",
                   help="a measurement absent over [START, END] s ('*' for all; repeatable)")
    c.add_argument("--outage", type=_floats, metavar="T1,T2,...", help="outage study: gaps of these lengths [s] in the middle")
    c.add_argument("--outage-measurement", default="*", metavar="NAME", help="the measurement the outage removes (default all)")
    c.add_argument("--data", metavar="CSV", help="measurements (t_s + one column per measurement): estimate the states too")
    c.add_argument("--method", choices=["scan", "graph"], default="scan",
                   help="scan: associative Kalman scan in numpy (default); graph: the GTSAM Gaussian factor graph "
                        "(always used with --data)")
    c.add_argument("--check-against", choices=["graph", "riccati"],
                   help="the cross-check: the GTSAM graph (default with --method scan) or Riccati + RTS (default with graph)")
    c.add_argument("--no-check", action="store_true", help="skip the cross-check")
    c.add_argument("--no-plot", action="store_true", help="no figures")
    c.set_defaults(func=cmd_covariance)

    p = sub.add_parser("predict", help="potential accuracy of a dataset's sensor set: marginals at the truth, no optimisation")
    p.add_argument("dataset", help="dataset folder with truth.csv (e.g. from fgnav simulate), or a simulator preset name")
    p.add_argument("--duration", type=float, metavar="S", help="with a preset: length of the simulated run [s]")
    p.add_argument("--seed", type=int, default=0, help="with a preset: simulation seed (default 0)")
    p.add_argument("--out", help="folder for predicted_sigmas.csv (trajectory.csv columns) and trade.csv")
    p.add_argument("--options", help="run options YAML (as for fgnav run)")
    p.add_argument("--without", action="append", metavar="NAME", help="leave a sensor out (comma-separated, repeatable)")
    p.add_argument("--set", action="append", type=_override, metavar="KEY=VALUE",
                   help="a run option (aiding.nhc.sigma_lateral_mps=0.5) or gnss.sigma_scale=F (repeatable)")
    p.add_argument("--true-noise", action="append", type=_override, metavar="KEY=VALUE",
                   help="truth model for the actual-error sigmas: the true sigma of a run option's rows "
                        "(aiding.nhc.sigma_lateral_mps=0.0145; 0 = exact), or =truth-rms / =truth to take it from the "
                        "truth (docs/covariance.md#actual-error-truth-model-against-filter-model; repeatable)")
    p.add_argument("--trade", action="store_true", help="also a trade table: each sensor removed, GNSS 5x noisier")
    p.set_defaults(func=cmd_predict)
