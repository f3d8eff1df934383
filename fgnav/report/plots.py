"""Plots a person would rather look at than read: the trajectory with its sigmas, errors with 3-sigma."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..io.atomic import atomic_path  # noqa: E402


def _save(fig, path):
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _shade(ax, outages):
    for a, b in outages or []:
        ax.axvspan(a, b, color="tab:red", alpha=0.12, lw=0)


def plot_solution(sol, summary, path) -> None:
    """Plan view (east/north) and 1-sigma of position, velocity and attitude over time; GNSS outages shaded."""
    tab = sol.navigation_table()
    outages = summary.get("gnss_outages", [])
    t = tab["t_s"].to_numpy()
    fig = plt.figure(figsize=(12, 7.5))
    gs = fig.add_gridspec(3, 2, width_ratios=[1.1, 1])
    ax = fig.add_subplot(gs[:, 0])
    ax.plot(tab["e_m"], tab["n_m"], "-", lw=1.2, color="tab:blue", label="smoothed")
    for a, b in outages:
        m = (t > a) & (t < b)
        ax.plot(tab["e_m"][m], tab["n_m"][m], "-", lw=2.2, color="tab:red")
    ax.plot([], [], "-", color="tab:red", lw=2.2, label="GNSS outage")
    ax.plot(tab["e_m"].iloc[0], tab["n_m"].iloc[0], "o", color="k", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title(f"{summary['dataset']['name']}: trajectory (working frame)")
    ax.legend(loc="best", fontsize=8)
    panels = [
        ("position 1-sigma [m]", ["sigma_e_m", "sigma_n_m", "sigma_u_m"], ["east", "north", "up"]),
        ("velocity 1-sigma [m/s]", ["sigma_ve_mps", "sigma_vn_mps", "sigma_vu_mps"], ["east", "north", "up"]),
        ("attitude 1-sigma [deg]", ["sigma_roll_deg", "sigma_pitch_deg", "sigma_heading_deg"], ["roll", "pitch", "heading"]),
    ]
    for r, (title, cols, labels) in enumerate(panels):
        a = fig.add_subplot(gs[r, 1])
        for c, lab in zip(cols, labels):
            a.semilogy(t, tab[c], lw=1, label=lab)
        _shade(a, outages)
        a.set_ylabel(title, fontsize=9)
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7, loc="upper right")
    a.set_xlabel("t [s]")
    fig.tight_layout()
    _save(fig, path)


def plot_errors(errors, traj, outages, path) -> None:
    """Error of every component against the reference with the solution's own +-3-sigma envelope."""
    tr = traj.iloc[errors["row"].to_numpy()].reset_index(drop=True)
    t = errors["t_s"].to_numpy()
    rows = [
        ("position [m]", [("err_e_m", "sigma_e_m", "east"), ("err_n_m", "sigma_n_m", "north"), ("err_u_m", "sigma_u_m", "up")]),
        ("velocity [m/s]", [("err_ve_mps", "sigma_ve_mps", "east"), ("err_vn_mps", "sigma_vn_mps", "north"), ("err_vu_mps", "sigma_vu_mps", "up")]),
        ("attitude [deg]", [("err_roll_deg", "sigma_roll_deg", "roll"), ("err_pitch_deg", "sigma_pitch_deg", "pitch"),
                            ("err_heading_deg", "sigma_heading_deg", "heading")]),
    ]
    rows = [(n, comps) for n, comps in rows if comps[0][0] in errors]
    fig, axes = plt.subplots(len(rows), 3, figsize=(13, 2.6 * len(rows)), sharex=True, squeeze=False)
    for r, (name, comps) in enumerate(rows):
        for c, (ec, sc, lab) in enumerate(comps):
            ax = axes[r, c]
            s3 = 3 * tr[sc].to_numpy()
            ax.fill_between(t, -s3, s3, color="tab:gray", alpha=0.3, lw=0, label="±3σ")
            ax.plot(t, errors[ec], lw=0.8, color="tab:blue", label="error")
            _shade(ax, outages)
            ax.set_title(f"{lab} {name}", fontsize=9)
            ax.grid(True, alpha=0.3)
            if r == 0 and c == 0:
                ax.legend(fontsize=7, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    _save(fig, path)
