"""The covariance-analysis figures of docs/covariance.md, printed as tables.

    .venv/bin/python tools/covariance_tables.py textbook     # three closed-form / DARE checks
    .venv/bin/python tools/covariance_tables.py coloured     # scan and graph vs Riccati + RTS, 10 Hz over 2 h
    .venv/bin/python tools/covariance_tables.py gaps         # 2, 4, 6, 10 min gaps: peak sigmas
    .venv/bin/python tools/covariance_tables.py speed        # 2 h at 10 Hz of a 10-state model
    .venv/bin/python tools/covariance_tables.py predict-mc --seeds 20 --duration 600   # car-s1
    .venv/bin/python tools/covariance_tables.py predict-mc --seeds 20 --first-seed 100 --duration 600 \
        --set aiding.nhc.sigma_lateral_mps=0.02 --true-noise aiding.nhc.sigma_lateral_mps=truth-rms
    .venv/bin/python tools/covariance_tables.py trade --duration 300                   # car-s1

The Monte Carlo part simulates each seed of car-s1 (50 Hz IMU), smooths it with ``fgnav run``'s
pipeline, and compares the RMS errors over all seeds and keyframes with the RMS of the sigmas that
``fgnav predict`` gives for the same seed (no optimisation, truth linearisation): the estimator's own
(as configured) and its actual error under the truth model (``--true-noise``, by default the NHC's
lateral and vertical rows from the truth; docs/covariance.md, "Actual error").
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.linalg import solve_discrete_are

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fgnav.covariance.analysis import analyse
from fgnav.covariance.model import ModelSpec, load_model
from fgnav.covariance.outage import outage_study
from fgnav.covariance.plots import peak_text, plot_analysis

MODELS = ROOT / "data" / "covariance-models"


def _scalar(kind: str, q_or_sigma: float, r: float, dt: float = 1.0, tau: float = 100.0, T: float = 3000.0):
    dyn = ({"type": "random_walk", "state": "x", "psd": q_or_sigma} if kind == "rw"
           else {"type": "gauss_markov", "state": "x", "tau_s": tau, "sigma": q_or_sigma})
    return ModelSpec.model_validate({
        "step_s": dt, "duration_s": T, "states": [{"name": "x", "unit": "m", "initial_sigma": 10.0}],
        "dynamics": [dyn], "measurements": [{"name": "y", "rate_hz": 1 / dt, "of": {"x": 1}, "sigma": float(np.sqrt(r))}],
    }).build()


def closed_form(phi: float, q: float, r: float) -> tuple[float, float, float]:
    """Steady (prior, filter, smoother) variances of ``x+ = phi x + w`` (var q) seen as ``y = x + v`` (var r).

    Prior ``P`` solves ``P = phi^2 P r / (P + r) + q``, i.e. ``P^2 + (r (1 - phi^2) - q) P - q r = 0``;
    filter ``F = P r / (P + r)``; smoother fixed point of RTS with ``J = phi F / P``:
    ``S = (F - J^2 P) / (1 - J^2)``.
    """
    b = r * (1 - phi**2) - q
    P = (-b + np.sqrt(b * b + 4 * q * r)) / 2
    F = P * r / (P + r)
    J = phi * F / P
    return P, F, (F - J**2 * P) / (1 - J**2)


def textbook() -> None:
    print("textbook checks: relative difference of the sigma at the middle of the run, the scan's and the GTSAM graph's")
    print(f"{'case':44s} {'closed form filter':>19s} {'scan':>12s} {'rel':>9s} {'graph rel':>9s} {'smoother':>12s} "
          f"{'scan':>12s} {'rel':>9s} {'graph rel':>9s}")
    q, r = 0.01, 0.25
    for label, kind, par, phi, qd in (("random walk, q 0.01 m^2/s, r 0.25 m^2, 1 Hz", "rw", q, 1.0, q),
                                      ("1st-order Markov, sigma 1 m, tau 100 s", "gm", 1.0, np.exp(-0.01), 1 - np.exp(-0.02))):
        m = _scalar(kind, par, r)
        an, gr = analyse(m, check=False), analyse(m, check=False, method="graph")
        _, F, S = closed_form(phi, qd, r)
        k = len(an.t_s) // 2
        f, s = an.sigma_filter[k, 0], an.sigma_smoother[k, 0]
        fg, sg = gr.sigma_filter[k, 0], gr.sigma_smoother[k, 0]
        print(f"{label:44s} {np.sqrt(F):19.10f} {f:12.10f} {abs(f / np.sqrt(F) - 1):9.1e} {abs(fg / np.sqrt(F) - 1):9.1e} "
              f"{np.sqrt(S):12.10f} {s:12.10f} {abs(s / np.sqrt(S) - 1):9.1e} {abs(sg / np.sqrt(S) - 1):9.1e}")
    m = load_model(MODELS / "double_integrator.yaml")
    an, gr = analyse(m, check=False), analyse(m, check=False, method="graph")
    from fgnav.covariance.discretise import van_loan

    Phi, Qd = van_loan(m.F, m.Qc, m.step_s)
    Pp = solve_discrete_are(Phi.T, m.h.T, Qd, np.diag(m.r))
    K = Pp @ m.h.T @ np.linalg.inv(m.h @ Pp @ m.h.T + np.diag(m.r))
    Pf = Pp - K @ m.h @ Pp
    k = len(an.t_s) // 2
    for i, name in enumerate(m.names):
        ref = np.sqrt(Pf[i, i])
        f, fg = an.sigma_filter[k, i], gr.sigma_filter[k, i]
        print(f"{'double integrator, DARE, ' + name:44s} {ref:19.10f} {f:12.10f} {abs(f / ref - 1):9.1e} {abs(fg / ref - 1):9.1e}")


def coloured() -> None:
    m = load_model(MODELS / "coloured.yaml")
    t = time.perf_counter()
    an = analyse(m, lags_s=(10.0, 60.0), reference="riccati")
    wall = time.perf_counter() - t
    print(f"coloured-noise case: {m.n} states, {m.n_epochs} epochs ({m.spec.duration_s / 3600:g} h at "
          f"{1 / m.step_s:g} Hz); wall {wall:.1f} s; CPU {an.timings_s}")
    gr = analyse(m, method="graph", reference="riccati")
    print("largest relative sigma difference over every epoch and combination, against Riccati + RTS: "
          f"scan filter {an.check_rel['filter']:.2e}, smoother {an.check_rel['smoother']:.2e}; "
          f"GTSAM graph filter {gr.check_rel['filter']:.2e}, smoother {gr.check_rel['smoother']:.2e}")
    print(an.summary().to_string(index=False, float_format=lambda x: f"{x:.5g}"))
    if an.steady is not None:
        print(an.steady_note)
        print(an.steady.to_string(index=False, float_format=lambda x: f"{x:.6g}"))


def gaps(out: Path) -> None:
    m = load_model(MODELS / "coloured.yaml")
    df, runs = outage_study(m, [120.0, 240.0, 360.0, 600.0], show=["s1", "sum", "signal", "e"])
    print("coloured-noise case, gap of the only measurement centred at 1 h: peak sigma inside the gap")
    print(peak_text(df))
    p = plot_analysis(runs[600.0], out / "coloured_gaps.png", names=["sum", "signal", "e"], runs=runs)
    print(f"figure: {p}")


def speed() -> None:
    """CPU time (user + sys of this process, ``resource.getrusage``) of the 2 h, 10 Hz, 10-state analysis."""
    import resource

    def cpu() -> float:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    m = load_model(MODELS / "ten_state.yaml")
    for method in ("scan", "graph"):
        c = cpu()
        an = analyse(m, check=False, method=method)
        print(f"10-state model, {m.n_epochs} epochs, {method}: filter, smoother, prior and steady values in "
              f"{cpu() - c:.2f} s CPU ({an.timings_s})")
    c = cpu()
    an = analyse(m, lags_s=(60.0,), check=True)
    print(f"scan with a 60 s lag and the check against the GTSAM graph: {cpu() - c:.2f} s CPU ({an.timings_s}); "
          f"check filter {an.check_rel['filter']:.1e}, smoother {an.check_rel['smoother']:.1e}")


def _sim(seed: int, duration: float, root: Path) -> Path:
    from fgnav.sim.runner import simulate

    d = root / f"car-s1-{int(duration)}s-seed{seed}"
    if not (d / "dataset.yaml").exists():
        simulate("car-s1", d, seed=seed, duration_s=duration, imu_rate_hz=50.0)
    return d


#: per-seed control variates of the position groups: the realised GNSS receiver bias (truth_gnss_errors.csv)
CONTROLS = {"horizontal_m": (("bias_e_m", "sigma_e_m"), ("bias_n_m", "sigma_n_m")), "vertical_m": (("bias_u_m", "sigma_u_m"),)}


def _controls(d: Path) -> dict[str, tuple[float, float]]:
    """Per position group: (mean square of the seed's realised receiver bias, its expectation sigma^2).

    The bias is a stationary Gauss-Markov process (fgnav.sim.gnss), so the mean over the delivered
    epochs has the expectation sigma^2 exactly, whatever the schedule of outages.
    """
    import pandas as pd
    import yaml

    tab = pd.read_csv(d / "truth_gnss_errors.csv")
    pb = yaml.safe_load((d / "dataset.yaml").read_text())["gnss"]["position_bias"]
    return {g: (float(sum(np.mean(tab[c].to_numpy() ** 2) for c, _ in cols)), float(sum(pb[s] ** 2 for _, s in cols)))
            for g, cols in CONTROLS.items()}


def _cv_mean(x: np.ndarray, c: np.ndarray, ec: float) -> float:
    """Control-variate estimate of E[x]: mean(x) - beta (mean(c) - E[c]), beta the regression slope of x on c."""
    var = np.var(c)
    beta = np.cov(x, c, bias=True)[0, 1] / var if var > 0 else 0.0
    return float(np.mean(x) - beta * (np.mean(c) - ec))


def predict_mc(seeds: int, duration: float, root: Path, without=(), overrides=(), true_noise=(), first_seed: int = 0) -> None:
    """``without`` / ``overrides`` (``(key, value)``, as ``fgnav predict --set``) change the smoother
    and the prediction alike, on the same simulated datasets (a cache per variant); ``true_noise``
    (``(key, value)``, as ``fgnav predict --true-noise``) is the truth model of the actual-error
    prediction, compared with the errors next to the estimator's own (as configured) sigma.

    The position groups are dominated by the receiver's slow bias (tau 600 s): a 600 s run holds about
    one independent draw of it, so the plain ratio over 20 seeds moves by about +-16 % with the draws
    alone.  The second ratio removes that sampling noise with the realised bias as a control variate
    (its expectation is known exactly); both are printed.
    """
    from fgnav.covariance.predict import apply_overrides, group_sigmas, predict
    from fgnav.covariance.truth_model import TrueNoise
    from fgnav.errors import FgnavError
    from fgnav.evaluate import error_table
    from fgnav.io.dataset import read_dataset
    from fgnav.options import RunOptions
    from fgnav.pipeline import run

    groups = ("horizontal_m", "vertical_m", "velocity_mps", "roll_deg", "pitch_deg", "heading_deg")
    err2 = {g: [] for g in groups}
    sig2 = {g: [] for g in groups}
    act2 = {g: [] for g in groups}
    ctrl = {g: [] for g in CONTROLS}
    refused, cpu_s = [], []
    variant = "".join(f"-{w}" for w in without) + "".join(f"-{k}={v}" for k, v in overrides)
    truth = "".join(f"-{k}={v}" for k, v in true_noise)
    for seed in range(first_seed, first_seed + seeds):
        d = _sim(seed, duration, root)
        run_cache = d / f"predict_mc_run{variant}.npz"  # per-seed squared errors (re-runs are instant)
        pred_cache = d / f"predict_mc_pred{variant}{'-truth' + truth if truth else ''}.npz"
        rec, opts = apply_overrides(read_dataset(d), RunOptions(progress=False), list(overrides))
        opts.without = sorted(set(opts.without) | set(without))
        if not run_cache.exists():
            try:
                sol, _ = run(rec, options=opts)
            except FgnavError as err:  # the pipeline refused the dataset: counted and reported, not averaged
                print(f"  seed {seed}: fgnav run refused it ({type(err).__name__}: {err})", flush=True)
                refused.append(seed)
                continue
            e = error_table(sol.navigation_table(), rec.truth)
            err = {"horizontal_m": e.err_e_m**2 + e.err_n_m**2, "vertical_m": e.err_u_m**2,
                   "velocity_mps": e.err_ve_mps**2 + e.err_vn_mps**2 + e.err_vu_mps**2,
                   "roll_deg": e.err_roll_deg**2, "pitch_deg": e.err_pitch_deg**2, "heading_deg": e.err_heading_deg**2}
            np.savez(run_cache, rows=e["row"].to_numpy(), **{f"e_{g}": np.asarray(err[g]) for g in groups})
        z = np.load(run_cache)
        if not pred_cache.exists():
            tn = [TrueNoise.parse(k, v) for k, v in true_noise]
            out = predict(rec, opts, tn or None)
            gs = group_sigmas(out[0])
            ga = group_sigmas(out[3].nav) if tn else gs
            np.savez(pred_cache, cpu_s=out[3].cpu_s if tn else 0.0,
                     **{f"s_{g}": gs[g][z["rows"]] ** 2 for g in groups}, **{f"a_{g}": ga[g][z["rows"]] ** 2 for g in groups})
        p = np.load(pred_cache)
        cpu_s.append(float(p["cpu_s"]))
        for g in groups:
            err2[g].append(z[f"e_{g}"])
            sig2[g].append(p[f"s_{g}"])
            act2[g].append(p[f"a_{g}"])
        for g, v in _controls(d).items():
            ctrl[g].append(v)
        print(f"  seed {seed}: heading RMS {np.sqrt(np.mean(err2['heading_deg'][-1])):.4f} deg, predicted "
              f"{np.sqrt(np.mean(sig2['heading_deg'][-1])):.4f} as configured, {np.sqrt(np.mean(act2['heading_deg'][-1])):.4f} "
              f"actual", flush=True)
    n = len(err2[groups[0]])
    rng = np.random.default_rng(0)
    boot = rng.integers(0, n, size=(2000, n))  # resample whole seeds: errors within a run are correlated
    print(f"car-s1 {duration:g} s, seeds {first_seed}-{first_seed + seeds - 1}: {n} used ({len(refused)} refused by fgnav "
          f"run: {refused}); truth model {dict(true_noise) or 'none'} (actual-error CPU {np.median(cpu_s):.1f} s per "
          f"seed, median).  RMS error over seeds and keyframes vs RMS predicted sigma, as configured and actual "
          f"(95 % interval of the ratio from resampling the seeds); position groups also with the realised receiver "
          f"bias as control variate (against the actual prediction)")
    print(f"{'group':14s} {'RMS error':>11s} {'configured':>11s} {'ratio':>7s} {'95 % interval':>16s} {'actual':>11s} "
          f"{'ratio':>7s} {'95 % interval':>16s} {'ratio (cv)':>11s} {'95 % interval':>16s} {'bias RMS / sigma':>17s}")
    for g in groups:
        me = np.array([x.mean() for x in err2[g]])  # each seed has the same keyframes
        line = f"{g:14s} {np.sqrt(me.mean()):11.4g}"
        for pred in (sig2[g], act2[g]):
            ms = np.array([x.mean() for x in pred])
            s = np.sqrt(ms.mean())
            r = np.sqrt(me[boot].mean(axis=1) / ms[boot].mean(axis=1))
            lo, hi = np.percentile(r, [2.5, 97.5])
            line += f" {s:11.4g} {np.sqrt(me.mean()) / s:7.3f}      [{lo:.3f}, {hi:.3f}]"
        if g in ctrl:
            c = np.array([v[0] for v in ctrl[g]])
            ec = ctrl[g][0][1]
            rcv = np.sqrt(_cv_mean(me, c, ec) / ms.mean())
            rb = np.sqrt([max(_cv_mean(me[i], c[i], ec), 0.0) / ms[i].mean() for i in boot])
            lo, hi = np.percentile(rb, [2.5, 97.5])
            line += f" {rcv:11.3f}      [{lo:.3f}, {hi:.3f}] {np.sqrt(c.mean() / ec):17.3f}"
        print(line)


def trade(duration: float, root: Path) -> None:
    from fgnav.covariance.predict import trade_study
    from fgnav.io.dataset import read_dataset

    rec = read_dataset(_sim(0, duration, root))
    cases = {"all sensors": ([], []), "no odometer": (["odometer"], []),
             "GNSS 5x noisier": ([], [("gnss.sigma_scale", 5.0)]), "no NHC": (["nhc"], [])}
    df = trade_study(rec, cases)
    print(f"car-s1 {duration:g} s, seed 0: RMS predicted sigma (fgnav predict, truth linearisation)")
    print(df.to_string(index=False, float_format=lambda x: f"{x:.4g}"))


def _override(text: str) -> tuple[str, object]:
    from fgnav.compare import parse_override  # KEY=VALUE, as fgnav predict --set

    return parse_override(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["textbook", "coloured", "gaps", "speed", "predict-mc", "trade", "all"])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--work", default="/tmp/fgnav-covariance", help="simulated datasets and figures go here")
    ap.add_argument("--without", default="", help="predict-mc: sensors left out of the smoother and the prediction (comma-separated)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="predict-mc: a run option for the smoother and the prediction (as fgnav predict --set)")
    ap.add_argument("--true-noise", action="append", default=None, metavar="KEY=VALUE",
                    help="predict-mc: the truth model of the actual-error prediction (as fgnav predict --true-noise; "
                         "default: the NHC's lateral and vertical rows from the truth, 'none' for no truth model)")
    ap.add_argument("--first-seed", type=int, default=0, help="predict-mc: the first seed (seeds first .. first + seeds - 1)")
    a = ap.parse_args()
    root = Path(a.work)
    root.mkdir(parents=True, exist_ok=True)
    without = [w for w in a.without.split(",") if w]
    if a.true_noise is None:  # the NHC's rows from the truth, unless the NHC is left out
        true_noise = [] if "nhc" in without else [("aiding.nhc.sigma_lateral_mps", "truth"), ("aiding.nhc.sigma_vertical_mps", "truth")]
    else:
        true_noise = [] if a.true_noise == ["none"] else [_override(x) for x in a.true_noise]
    todo = ["textbook", "coloured", "gaps", "speed", "trade", "predict-mc"] if a.what == "all" else [a.what]
    for w in todo:
        {"textbook": textbook, "coloured": coloured, "speed": speed,
         "gaps": lambda: gaps(root), "predict-mc": lambda: predict_mc(a.seeds, a.duration, root, without, [_override(x) for x in a.set],
                                         true_noise, a.first_seed),
         "trade": lambda: trade(a.duration, root)}[w]()
        print()


if __name__ == "__main__":
    main()
