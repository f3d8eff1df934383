"""Figures of a covariance analysis: sigma over time (filter, lags, smoother, prior) with the gaps marked,
and the estimability below.  matplotlib (Agg) is imported here only."""
from __future__ import annotations

from pathlib import Path


def plot_analysis(an, path, names: list[str] | None = None, runs: dict | None = None) -> Path:
    """One panel pair per combination; with ``runs`` (outage study: T -> Analysis) their curves instead."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = names or an.names[:6]
    fig, axes = plt.subplots(2, len(names), figsize=(4.2 * len(names), 6.0), sharex=True, squeeze=False,
                             gridspec_kw={"height_ratios": [3, 1]})
    t_min = an.t_s / 60.0
    for c, name in enumerate(names):
        k = an.names.index(name)
        ax, axm = axes[0, c], axes[1, c]
        if runs:
            for T, r in runs.items():
                line, = ax.semilogy(t_min, r.sigma_filter[:, k], lw=0.9, label=f"filter, gap {T / 60:g} min")
                ax.semilogy(t_min, r.sigma_smoother[:, k], lw=0.9, ls="--", color=line.get_color(),
                            label="smoother (dashed)" if T == min(runs) else None)
                for _, a, b in r.gaps[-1:]:
                    ax.axvspan(a / 60, b / 60, color=line.get_color(), alpha=0.08)
        else:
            ax.semilogy(t_min, an.sigma_prior[:, k], color="0.6", lw=0.8, ls=":", label="prior only")
            ax.semilogy(t_min, an.sigma_filter[:, k], lw=1.0, label="filter (lag 0)")
            for lag, s in an.sigma_lag.items():
                ax.semilogy(t_min, s[:, k], lw=0.9, label=f"lag {lag:g} s")
            ax.semilogy(t_min, an.sigma_smoother[:, k], lw=1.0, label="smoother")
            for _, a, b in an.gaps:
                ax.axvspan(a / 60, b / 60, color="tab:red", alpha=0.12)
        axm.plot(t_min, (runs[max(runs)] if runs else an).mu_smoother[:, k], lw=0.9, label="smoother")
        axm.plot(t_min, (runs[max(runs)] if runs else an).mu_filter[:, k], lw=0.9, label="filter")
        axm.set_ylim(-0.02, 1.02)
        axm.set_ylabel("estimability mu")
        axm.set_xlabel("time [min]")
        unit = an.model.combo_units[name]
        ax.set_title(name)
        ax.set_ylabel(f"1-sigma [{unit}]" if unit else "1-sigma")
        ax.grid(True, which="both", alpha=0.3)
        if runs:
            a0 = min(g[1] for r in runs.values() for g in r.gaps[-1:]) / 60
            b0 = max(g[2] for r in runs.values() for g in r.gaps[-1:]) / 60
            ax.set_xlim(a0 - 0.5 * (b0 - a0), b0 + 0.5 * (b0 - a0))
        if c == 0:
            ax.legend(fontsize=7, loc="upper right")
            axm.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def peak_text(df, names=None) -> str:
    """The outage table as aligned text."""
    names = names or list(dict.fromkeys(df["name"]))
    lines = [f"{'gap':>8} {'name':>12} {'filter before':>14} {'filter peak':>12} {'smoother peak':>14}  unit"]
    for _, r in df[df["name"].isin(names)].iterrows():
        lines.append(f"{r.gap_s / 60:6.1f} min {r['name']:>12} {r.filter_before:14.5g} {r.filter_peak:12.5g} "
                     f"{r.smoother_peak:14.5g}  {r.unit}")
    return "\n".join(lines)
