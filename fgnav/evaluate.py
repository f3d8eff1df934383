"""Accuracy and consistency of a solution against a reference trajectory.

Errors are estimate minus reference: position in local ENU at the reference [m], velocity in ENU
[m/s], attitude as wrapped roll/pitch/heading differences [deg].  Consistency is the normalised
estimation error squared (NEES) of each state group with the solution's own covariance; its time
average divided by the degrees of freedom (``anees_*``) is about 1 for a consistent estimator.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .earth import R_en, geodetic_to_ecef
from .recording import Truth
from .solution import COV_GROUPS, covariance_from_table
from .transform import R_nb_to_euler, euler_to_R_nb, exp_so3, log_so3, wrap_deg


def interpolate_truth(truth: Truth, t_s: np.ndarray, max_gap_s: float = 1.0):
    """Reference at times ``t_s``: linear in position/velocity, geodesic (slerp) in attitude.

    Returns ``(mask, lat, lon, h, v_enu or None, R_nb or None)``; ``mask`` marks times bracketed by
    reference samples no more than ``max_gap_s`` apart (no interpolation across reference gaps).
    """
    tr = truth.t_s
    j = np.searchsorted(tr, t_s, side="left")
    exact = (j < len(tr)) & (tr[np.minimum(j, len(tr) - 1)] == t_s)
    j = np.clip(j, 1, len(tr) - 1)
    a, b = j - 1, j
    b = np.where(exact, np.minimum(np.searchsorted(tr, t_s, side="left"), len(tr) - 1), b)
    a = np.where(exact, b, a)
    span = tr[b] - tr[a]
    mask = (t_s >= tr[0]) & (t_s <= tr[-1]) & ((span <= max_gap_s) | exact)
    w = np.where(span > 0, (t_s - tr[a]) / np.where(span > 0, span, 1.0), 0.0)

    def lin(x):
        return x[a] + (x[b] - x[a]) * (w if x.ndim == 1 else w[:, None])

    lon_b = truth.lon_deg[a] + wrap_deg(truth.lon_deg[b] - truth.lon_deg[a])
    lon = wrap_deg(truth.lon_deg[a] + (lon_b - truth.lon_deg[a]) * w)
    lat, h = lin(truth.lat_deg), lin(truth.h_m)
    vel = lin(truth.vel_enu_mps) if truth.vel_enu_mps is not None else None
    R = None
    if truth.rph_deg is not None:
        Ra = euler_to_R_nb(*truth.rph_deg[a].T)
        Rb = euler_to_R_nb(*truth.rph_deg[b].T)
        d = log_so3(np.swapaxes(Ra, -1, -2) @ Rb)
        R = Ra @ exp_so3(d * w[:, None])
    return mask, lat, lon, h, vel, R


def _nees(err: np.ndarray, P: np.ndarray) -> np.ndarray:
    out = np.full(len(err), np.nan)
    ok = np.isfinite(P).all(axis=(1, 2)) & np.isfinite(err).all(axis=1)
    if ok.any():
        sol = np.linalg.solve(P[ok], err[ok][:, :, None])[:, :, 0]
        out[ok] = np.einsum("ki,ki->k", err[ok], sol)
    return out


def error_table(traj: pd.DataFrame, truth: Truth, max_gap_s: float = 1.0) -> pd.DataFrame:
    """Per-keyframe errors (estimate - reference) and NEES per state group.

    Column ``row`` is the row of ``traj`` each error belongs to (epochs without a reference are
    left out).

    Parameters
    ----------
    traj : DataFrame
        The content of ``trajectory.csv``.
    truth : Truth
        Reference trajectory.
    """
    t = traj["t_s"].to_numpy(float)
    mask, lat, lon, h, vel, R_ref = interpolate_truth(truth, t, max_gap_s)
    rows = np.flatnonzero(mask)
    t, traj = t[mask], traj[mask].reset_index(drop=True)
    lat, lon, h = lat[mask], lon[mask], h[mask]
    est_e = geodetic_to_ecef(traj["lat_deg"].to_numpy(), traj["lon_deg"].to_numpy(), traj["h_m"].to_numpy())
    ref_e = geodetic_to_ecef(lat, lon, h)
    d_enu = np.einsum("kji,kj->ki", R_en(lat, lon), est_e - ref_e)
    out = {"t_s": t, "row": rows, "err_e_m": d_enu[:, 0], "err_n_m": d_enu[:, 1], "err_u_m": d_enu[:, 2]}
    groups = {"position": d_enu}
    if vel is not None:
        dv = traj[["ve_mps", "vn_mps", "vu_mps"]].to_numpy() - vel[mask]
        out.update(err_ve_mps=dv[:, 0], err_vn_mps=dv[:, 1], err_vu_mps=dv[:, 2])
        groups["velocity"] = dv
    if R_ref is not None:
        ref = np.stack(R_nb_to_euler(R_ref[mask]), axis=1)
        da = wrap_deg(traj[["roll_deg", "pitch_deg", "heading_deg"]].to_numpy() - ref)
        out.update(err_roll_deg=da[:, 0], err_pitch_deg=da[:, 1], err_heading_deg=da[:, 2])
        groups["attitude"] = da
    for g, err in groups.items():
        if all(c in traj for c in COV_GROUPS[g][1]):
            out[f"nees_{g}"] = _nees(err, covariance_from_table(traj, g))
    return pd.DataFrame(out)


def gnss_outages(t_gnss: np.ndarray, min_gap_s: float | None = None, t_end_s: float | None = None) -> list[tuple[float, float]]:
    """Intervals between consecutive GNSS epochs longer than ``min_gap_s`` (default: 3 median intervals, at least 2 s).

    With ``t_end_s`` (the end of the recording), the span from the last epoch to the end is one too when
    longer than that: GNSS withheld after a time (``--without gnss --after T``) or a receiver that stopped.
    """
    if len(t_gnss) < 2:
        return []
    d = np.diff(t_gnss)
    thr = min_gap_s if min_gap_s is not None else max(3.0 * float(np.median(d)), 2.0)
    out = [(float(t_gnss[i]), float(t_gnss[i + 1])) for i in np.flatnonzero(d > thr)]
    if t_end_s is not None and t_end_s - t_gnss[-1] > thr:
        out.append((float(t_gnss[-1]), float(t_end_s)))
    return out


def gnss_withheld(options, t_end_s: float) -> list[list[float]]:
    """``[start_s, duration_s]`` of every GNSS span the options withhold: ``gnss.outages`` and
    ``aiding.withhold_after_s["gnss"]`` (to the end of the recording), as ``summary.json`` lists them."""
    spans = [[float(a), float(d)] for a, d in options.gnss.outages]
    after = options.aiding.withhold_after_s.get("gnss")
    if after is not None and after < t_end_s:
        spans.append([float(after), float(t_end_s - after)])
    return spans


def evaluated_outages(summary: dict) -> list[tuple[float, float]]:
    """The ``(start_s, end_s)`` spans whose drift ``fgnav evaluate`` reports, from a run's ``summary.json``:
    the GNSS outages of the data used, and every withheld span that none of them already covers."""
    outages = [tuple(o) for o in summary.get("gnss_outages", [])]
    for a, d in summary.get("gnss_withheld", []):
        b = a + d
        if not any(lo < b and a < hi for lo, hi in outages):
            outages.append((a, b))
    return sorted(outages)


def _rms(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if len(x) else None


def _max(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if len(x) else None


def metrics(errors: pd.DataFrame, outages: list[tuple[float, float]] | None = None) -> dict:
    """Summary statistics of an :func:`error_table`.

    Keys: ``horiz_rms_m``, ``vert_rms_m``, ``vel_rms_mps`` (3-D), ``roll_rms_deg``, ``pitch_rms_deg``,
    ``heading_rms_deg``, the matching ``*_max_*``, ``anees_position`` / ``_velocity`` / ``_attitude``
    (mean NEES per degree of freedom), ``within_3sigma`` fractions, and ``outages`` (maximum drift of
    each GNSS outage) with ``outage_horiz_drift_rms_m``.
    """
    e = errors
    horiz = np.hypot(e["err_e_m"], e["err_n_m"])
    m = {"n_epochs": int(len(e)), "horiz_rms_m": _rms(horiz), "vert_rms_m": _rms(e["err_u_m"]),
         "horiz_max_m": _max(horiz), "vert_max_m": _max(e["err_u_m"])}
    if "err_ve_mps" in e:
        v3 = np.sqrt(e["err_ve_mps"] ** 2 + e["err_vn_mps"] ** 2 + e["err_vu_mps"] ** 2)
        m.update(vel_rms_mps=_rms(v3), vel_max_mps=_max(v3))
    else:
        m.update(vel_rms_mps=None, vel_max_mps=None)
    for a in ("roll", "pitch", "heading"):
        c = f"err_{a}_deg"
        m[f"{a}_rms_deg"] = _rms(e[c]) if c in e else None
        m[f"{a}_max_deg"] = _max(e[c]) if c in e else None
    from scipy import stats  # lazy: scipy.stats takes seconds to import and fgnav run needs none of it

    for g in ("position", "velocity", "attitude"):
        c = f"nees_{g}"
        if c in e and np.isfinite(e[c]).any():
            x = e[c][np.isfinite(e[c])]
            m[f"anees_{g}"] = float(x.mean() / 3.0)
            m[f"nees_{g}_p95_bound_frac"] = float(np.mean(x <= stats.chi2.ppf(0.95, 3)))
        else:
            m[f"anees_{g}"] = None
    drift = _outage_drift(e, outages or [])
    m["outages"] = drift
    m["outage_horiz_drift_rms_m"] = _rms([r["max_horiz_m"] for r in drift]) if drift else None
    m["outage_vert_drift_rms_m"] = _rms([r["max_vert_m"] for r in drift]) if drift else None
    return m


def within_3sigma(errors: pd.DataFrame, traj: pd.DataFrame) -> dict:
    """Fraction of epochs where each error component lies within its own 3-sigma."""
    tr = traj.iloc[errors["row"].to_numpy()].reset_index(drop=True)
    pairs = {"e": ("err_e_m", "sigma_e_m"), "n": ("err_n_m", "sigma_n_m"), "u": ("err_u_m", "sigma_u_m"),
             "ve": ("err_ve_mps", "sigma_ve_mps"), "vn": ("err_vn_mps", "sigma_vn_mps"), "vu": ("err_vu_mps", "sigma_vu_mps"),
             "roll": ("err_roll_deg", "sigma_roll_deg"), "pitch": ("err_pitch_deg", "sigma_pitch_deg"),
             "heading": ("err_heading_deg", "sigma_heading_deg")}
    out = {}
    for k, (ec, sc) in pairs.items():
        if ec in errors and sc in tr:
            out[k] = float(np.mean(np.abs(errors[ec].to_numpy()) <= 3 * tr[sc].to_numpy()))
    return out


def _outage_drift(e: pd.DataFrame, outages) -> list[dict]:
    rows = []
    t = e["t_s"].to_numpy()
    horiz = np.hypot(e["err_e_m"], e["err_n_m"]).to_numpy()
    vert = np.abs(e["err_u_m"].to_numpy())
    for a, b in outages:
        m = (t > a) & (t < b)
        if not m.any():
            continue
        rows.append({"start_s": a, "end_s": b, "duration_s": b - a, "max_horiz_m": float(horiz[m].max()),
                     "max_vert_m": float(vert[m].max())})
    return rows


#: below this share of the solution's span, the figures describe the overlap, not the run (a warning says so)
SMALL_OVERLAP_FRACTION = 0.5


def compared(errors: pd.DataFrame, traj: pd.DataFrame, truth: Truth) -> dict:
    """What an evaluation compared: epochs, time span, the share of the solution it covers, and a warning
    when that share is small (10 s of overlap on a 10 min run must not read as the run's accuracy)."""
    t_sol = traj["t_s"].to_numpy(float)
    sol_span = float(t_sol[-1] - t_sol[0]) if len(t_sol) else 0.0
    t = errors["t_s"].to_numpy(float)
    span = float(t[-1] - t[0]) if len(t) else 0.0
    frac_time = span / sol_span if sol_span > 0 else 1.0
    frac_epochs = len(t) / len(t_sol) if len(t_sol) else 0.0
    c = {"epochs_compared": int(len(t)), "solution_epochs": int(len(t_sol)),
         "t_start_s": float(t[0]) if len(t) else None, "t_end_s": float(t[-1]) if len(t) else None,
         "span_s": span, "solution_span_s": sol_span, "reference_span_s": float(truth.t_s[-1] - truth.t_s[0]),
         "solution_fraction_time": frac_time, "solution_fraction_epochs": frac_epochs, "warning": None}
    share = min(frac_time, frac_epochs)
    if share < SMALL_OVERLAP_FRACTION:
        c["warning"] = (f"the reference covers only {100 * share:.0f}% of the solution ({len(t)} of {len(t_sol)} epochs, "
                        f"{span:.1f} of {sol_span:.1f} s): these figures describe that part only, not the run")
    return c


def evaluate(traj: pd.DataFrame, truth: Truth, outages: list[tuple[float, float]] | None = None,
             max_gap_s: float = 1.0, dtw: bool = False, align: str = "none") -> tuple[dict, pd.DataFrame]:
    """Errors and metrics of a trajectory table against a reference; returns ``(metrics, errors)``.

    ``align``: the reference is first moved onto the estimate (``start``, ``se3``, ``4dof``:
    :mod:`fgnav.evaluate_align`, for odometry without GNSS); ``metrics["ate"]`` holds the ATE under every
    alignment, ``metrics["align"]`` the one the errors, NEES and RPE are computed after.

    ``metrics["compared"]`` says what was compared (:func:`compared`); with ``dtw``, ``metrics["dtw"]``
    the DTW distance of the horizontal path (:func:`fgnav.evaluate_dtw.dtw_to_truth`; a walk's metric:
    its cost matrix is 8 N M bytes, 290 MB for 10 minutes), else None."""
    from .evaluate_align import align_truth, ate_all

    errors = error_table(traj, truth, max_gap_s)
    if len(errors) == 0:
        raise ValueError("the trajectory and the reference do not overlap in time")
    ate = ate_all(traj, truth, interpolate_truth, max_gap_s) if len(errors) >= 3 else {}
    if align != "none":
        truth = align_truth(traj, truth, align, interpolate_truth, max_gap_s)[0]
        errors = error_table(traj, truth, max_gap_s)
    m = metrics(errors, outages)
    m["align"], m["ate"] = align, ate
    m["within_3sigma"] = within_3sigma(errors, traj)
    from .evaluate_rpe import rpe_per_distance  # relative error per 100 m and 1 km, evo's RPE

    m["rpe"] = rpe_per_distance(traj, truth, interpolate_truth, max_gap_s, deltas_m=None)
    m["compared"] = compared(errors, traj, truth)
    from .evaluate_dtw import dtw_to_truth  # the path's shape, as walks are scored (docs/pedestrian.md#dtw-distance)

    m["dtw"] = dtw_to_truth(traj, truth) if dtw else None
    return m, errors


def format_metrics(m: dict) -> str:
    """Human-readable table of :func:`metrics`."""
    def f(x, unit, fmt="{:.3f}"):
        return "-" if x is None else fmt.format(x) + f" {unit}"
    lines = []
    c = m.get("compared")
    if c:
        lines.append(f"compared {c['epochs_compared']} of {c['solution_epochs']} epochs, t = {c['t_start_s']:.1f} to "
                     f"{c['t_end_s']:.1f} s ({c['span_s']:.1f} s, {100 * c['solution_fraction_time']:.0f}% of the solution)")
        if c["warning"]:
            lines.append(f"WARNING: {c['warning']}")
    lines += [
        f"{'':18s}{'RMS':>14s}{'max':>14s}",
        f"{'horizontal':18s}{f(m['horiz_rms_m'], 'm'):>14s}{f(m['horiz_max_m'], 'm'):>14s}",
        f"{'vertical':18s}{f(m['vert_rms_m'], 'm'):>14s}{f(m['vert_max_m'], 'm'):>14s}",
        f"{'velocity (3-D)':18s}{f(m['vel_rms_mps'], 'm/s'):>14s}{f(m['vel_max_mps'], 'm/s'):>14s}",
    ]
    for a in ("roll", "pitch", "heading"):
        lines.append(f"{a:18s}{f(m[a + '_rms_deg'], 'deg', '{:.4f}'):>14s}{f(m[a + '_max_deg'], 'deg', '{:.4f}'):>14s}")
    an = ", ".join(f"{g} {m['anees_' + g]:.2f}" for g in ("position", "velocity", "attitude") if m.get("anees_" + g) is not None)
    lines.append(f"ANEES per degree of freedom (about 1 when consistent): {an or '-'}")
    w3 = m.get("within_3sigma") or {}
    if w3:
        lines.append("within own 3-sigma: " + ", ".join(f"{k} {100 * v:.1f}%" for k, v in w3.items()))
    if m.get("ate"):
        from .evaluate_align import format_ate

        if m.get("align", "none") != "none":
            lines.insert(0, f"errors after {m['align']} alignment of the reference onto the estimate")
        lines.append(format_ate(m["ate"]))
    if "rpe" in m:
        from .evaluate_rpe import format_rpe

        lines.append(format_rpe(m["rpe"]))
    from .evaluate_dtw import format_dtw

    lines += format_dtw(m)
    if m.get("outages"):
        lines.append(f"GNSS outages: {len(m['outages'])}, RMS of maximum horizontal drift {m['outage_horiz_drift_rms_m']:.3f} m")
        for o in m["outages"]:
            lines.append(f"  {o['start_s']:10.1f} s  {o['duration_s']:6.1f} s  max horizontal {o['max_horiz_m']:.3f} m, vertical {o['max_vert_m']:.3f} m")
    return "\n".join(lines)


def anees_consistency(nees_runs: np.ndarray, dof: int, alpha: float = 0.05) -> dict:
    """Monte Carlo consistency test of NEES values from ``M`` independent runs at ``K`` common epochs.

    Parameters
    ----------
    nees_runs : (M, K) float
        NEES of one state group, one row per run (same epochs in every run).
    dof : int
        Degrees of freedom of the group (3 for position, velocity or attitude).
    alpha : float
        Two-sided significance (0.05 for 95 % bounds).

    Returns
    -------
    dict with
        ``anees`` -- mean NEES over runs and epochs, per degree of freedom (1 when consistent);
        ``bounds`` -- ``chi2.ppf([alpha/2, 1-alpha/2], M*dof) / (M*dof)``;
        ``inside`` -- whether ``anees`` lies within them;
        ``epoch_fraction_inside`` -- fraction of epochs whose run-averaged NEES per dof lies within them
        (the classic per-epoch test, about ``1 - alpha`` for a consistent estimator).

    Notes
    -----
    At one epoch, ``sum_i NEES_i`` of M independent runs is chi-square with ``M*dof`` degrees of
    freedom, hence the bounds.  The time average of a run has a variance no larger than one epoch's
    (errors of a smoother are positively correlated in time), so applying the same bounds to the
    run-and-time average is conservative: an estimator outside them is inconsistent.
    """
    from scipy import stats

    x = np.asarray(nees_runs, dtype=float)
    m = x.shape[0]
    lo, hi = stats.chi2.ppf([alpha / 2, 1 - alpha / 2], m * dof) / (m * dof)
    per_epoch = np.nanmean(x, axis=0) / dof
    anees = float(np.nanmean(x) / dof)
    return {"runs": int(m), "epochs": int(x.shape[1]), "anees": anees, "bounds": [float(lo), float(hi)],
            "inside": bool(lo <= anees <= hi),
            "epoch_fraction_inside": float(np.mean((per_epoch >= lo) & (per_epoch <= hi)))}
