"""What ``fgnav run`` prints: the run's summary, its integrity status, the calibration and the files."""
from __future__ import annotations

from pathlib import Path

from . import __version__


def print_integrity(summary: dict) -> None:
    integ = summary.get("integrity")
    if not integ:
        return
    inf = integ.get("sigma_inflation", {})
    extra = f"; reported sigmas x{inf['factor']:.2f} (measured noise)" if inf.get("applied") else ""
    print(f"  integrity: {integ['status'].upper()}{extra}")
    for r in integ["reasons"]:
        print(f"    - {r}")
    nc = integ.get("noise_calibration")
    if nc:
        moved = [f"{g} x{c['factor']:.3g} ({c['calibrated']:.4g} {c['unit']})" for g, c in nc["groups"].items()
                 if c["factor"] != 1.0]
        n = nc["solves"]
        print(f"  noise calibration: {n} solve{'s' if n != 1 else ''}; "
              + (", ".join(moved) if moved else "the stated noise is consistent with the residuals")
              + " (calibration.yaml; docs/integrity.md#noise-calibration)")


def print_calibration(sol) -> None:
    """Calibration states sorted by estimability, and the GNSS QC count (docs/odometer.md)."""
    from .calibration import format_calibration

    if "calibration" in sol.tables and len(sol.tables["calibration"]):
        print("  " + format_calibration(sol.tables["calibration"]).replace("\n", "\n  "))
    qc = sol.tables.get("gnss_qc")
    if qc is not None and len(qc):
        print(f"  GNSS QC: {int(qc['rejected'].sum())} epochs rejected by the two-pass screening, "
              f"{int((qc['rejected'] == 0).sum())} down-weighted by the robust kernel (gnss_qc.csv)")


def print_run(summary, sol, out: Path, written: Path | None = None) -> None:
    """The printed summary of a batch run; ``written`` is where the files are now (the staging folder)."""
    import numpy as np

    d = summary["dataset"]
    tab = sol.navigation_table()
    med = tab.median(numeric_only=True)
    print(f"fgnav {__version__}: {d['name']}: {d['duration_s']:.1f} s, {d['imu_samples']} IMU samples, "
          f"{d['gnss_epochs_used']} of {d['gnss_epochs_total']} GNSS epochs used")
    al = summary["alignment"]
    if al:
        print(f"  alignment: roll {al['roll_deg']:.2f}, pitch {al['pitch_deg']:.2f}, heading {al['heading_deg']:.2f} deg ({al['method']})")
    s = summary["solver"]
    how = (f"LM {s['lm_iterations']} iterations in {s['outer_iterations']} outer passes" if "lm_iterations" in s else
           f"online, lag {s['lag_s']:g} s: {s['updates']} fixed-lag updates, p99 {s['work_ms'].get('p99', float('nan')):.1f} ms")
    print(f"  graph: {s['keyframes']} keyframes, {s['bias_nodes']} bias nodes, {s['variables']} variables; {how}")
    init = s.get("initialisation")
    if init:  # which initial guess and why (docs/initialisation.md)
        print(f"  initial guess: {init['method'].replace('_', ' ')} ({init['reason']})")
    rtf = summary["real_time_factor"]
    print(f"  processing {summary['timings_s']['total_s']:.2f} s ({rtf:.0f}x real time), peak memory {summary['peak_memory_mb']:.0f} MB")
    print_integrity(summary)
    print(f"  median 1-sigma: horizontal {np.hypot(med['sigma_e_m'], med['sigma_n_m']):.3f} m, vertical {med['sigma_u_m']:.3f} m, "
          f"roll {med['sigma_roll_deg']:.3f}, pitch {med['sigma_pitch_deg']:.3f}, heading {med['sigma_heading_deg']:.3f} deg")
    if summary["gnss_outages"]:
        print(f"  GNSS outages: {len(summary['gnss_outages'])} (longest {max(b - a for a, b in summary['gnss_outages']):.1f} s)")
    for dmsg in summary["diagnostics"]:
        print(f"  note: {dmsg}")
    print(f"  outputs in {out}/: {listing(written or out)}")


def listing(out: Path) -> str:
    """The files a run wrote, trajectory and summary first (what a user opens first)."""
    first = ("trajectory.csv", "trajectory_filtered.csv", "calibration.yaml", "summary.json")
    names = sorted(p.name for p in Path(out).iterdir() if p.is_file() and not p.name.startswith("."))
    return ", ".join([n for n in first if n in names] + [n for n in names if n not in first])
