"""Covariance analysis of the navigation problem itself: the sigmas a sensor set can reach on a route.

The full nonlinear :class:`~fgnav.graph.problem.Problem` of a dataset (the same blocks, factors and
noise settings as ``fgnav run``) is linearised at the truth, and its marginals are taken
(:class:`~fgnav.solvers.marginals.QrMarginals`, through :func:`fgnav.solvers.batch.extract_solution`),
without optimising.  The Jacobians of a Gaussian least-squares problem, and so its covariance, do
not depend on the measured values, only on where they are evaluated: at the truth they give the
"potential accuracy" of the sensor set, what a consistent smoother reaches on average.

What is taken from the truth: position, velocity and attitude (``truth.csv``) at every keyframe, and
the IMU biases from ``truth_imu_bias.csv`` when the dataset has it (a simulated one does).  The
sensors' calibration states (odometer scale factor and mounting, GNSS receiver bias, lever arms)
stay at the nominal values their blocks start from: their factors are linear or nearly so in them.
Robust weights are all 1 (no residual is looked at); epochs that quality control rejects before any
solve are left out as ``fgnav run`` would.  The preintegrated IMU is the recording's own (its noise
moves the Jacobians by far less than the sigmas, and the noise settings are the dataset's).

With a truth model of the noise (``true_noise``, :mod:`fgnav.covariance.truth_model`), the same
linearisation also gives the *actual* error of that estimator when its noise settings are not the
true noise (:mod:`fgnav.covariance.actual`): the estimator's own sigmas are what a consistent smoother
reports, the actual ones what it really achieves (docs/covariance.md, "Actual error").

Trade studies change the problem before it is built: ``without`` leaves a sensor out, overrides set
a run option (``aiding.nhc.sigma_lateral_mps=0.5``) or scale the GNSS sigmas (``gnss.sigma_scale=5``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import gtsam
import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import B, M, V, X

from ..errors import ConfigError, DataError
from ..options import RunOptions
from ..recording import Recording

#: group -> how its sigma is formed from trajectory.csv columns
GROUPS = {
    "horizontal_m": ("sigma_e_m", "sigma_n_m"),
    "vertical_m": ("sigma_u_m",),
    "velocity_mps": ("sigma_ve_mps", "sigma_vn_mps", "sigma_vu_mps"),
    "roll_deg": ("sigma_roll_deg",),
    "pitch_deg": ("sigma_pitch_deg",),
    "heading_deg": ("sigma_heading_deg",),
}


def apply_overrides(rec: Recording, options: RunOptions, overrides: list[tuple[str, object]]):
    """``(recording, options)`` with ``KEY=VALUE`` overrides applied (see the module docstring)."""
    raw = options.model_dump()
    for key, value in overrides:
        if key == "gnss.sigma_scale":
            if rec.gnss is None:
                raise ConfigError("--set gnss.sigma_scale: the dataset has no GNSS")
            f = float(value)
            if not f > 0:
                raise ConfigError(f"--set gnss.sigma_scale={value}: must be positive")
            g = rec.gnss
            g = dataclasses.replace(g, sigma_enu_m=g.sigma_enu_m * f,
                                    sigma_vel_enu_mps=None if g.sigma_vel_enu_mps is None else g.sigma_vel_enu_mps * f)
            rec = dataclasses.replace(rec, gnss=g)
            continue
        node = raw
        parts = key.split(".")
        for p in parts[:-1]:
            if not isinstance(node, dict) or p not in node:
                raise ConfigError(f"--set {key}: no such run option (see fgnav.options.RunOptions)")
            node = node[p]
        if not isinstance(node, dict) or parts[-1] not in node:
            raise ConfigError(f"--set {key}: no such run option (see fgnav.options.RunOptions)")
        node[parts[-1]] = value
    from pydantic import ValidationError

    try:
        options = RunOptions.model_validate(raw)
    except ValidationError as err:
        e = err.errors()[0]
        raise ConfigError(f"--set {'.'.join(map(str, e['loc']))}: {e['msg']}") from None
    return rec, options


def truth_values(problem, rec: Recording) -> gtsam.Values:
    """Keyframe states at the truth (and IMU biases at their simulated values when recorded)."""
    from ..evaluate import interpolate_truth

    if rec.truth is None:
        raise DataError(rec.source, "fgnav predict needs the truth (truth.csv): the sigmas are taken at the true trajectory")
    tr = rec.truth
    if tr.vel_enu_mps is None or tr.rph_deg is None:
        raise DataError(rec.source, "truth.csv needs velocity and attitude columns for fgnav predict", field="truth")
    mask, lat, lon, h, v_enu, R_nb = interpolate_truth(tr, problem.t_kf)
    if not mask.all():
        k = int(np.flatnonzero(~mask)[0])
        raise DataError(rec.source, f"the truth does not cover keyframe time t = {problem.t_kf[k]:.3f} s", field="truth")
    p_w = rec.frame.geodetic_to_w(lat, lon, h)
    R_wn = rec.frame.R_wn(lat, lon)
    values = gtsam.Values()
    for i in range(problem.K):
        values.insert(X(i), gtsam.Pose3(gtsam.Rot3(R_wn[i] @ R_nb[i]), p_w[i]))
        values.insert(V(i), R_wn[i] @ v_enu[i])
    bias = _truth_bias(rec, problem.t_node)
    for j in range(problem.J):
        values.insert(B(j), gtsam.imuBias.ConstantBias(bias[j, :3], bias[j, 3:]))
    if problem.use_M:
        values.insert(M(0), gtsam.imuBias.ConstantBias(bias[0, :3], bias[0, 3:]))
    problem.insert_block_initial(values, 0, problem.K - 1)
    problem.set_prior_means(values.atPose3(X(0)), values.atVector(V(0)))
    return values


def _truth_bias(rec: Recording, t_s: np.ndarray) -> np.ndarray:
    """(J, 6) [accel m/s^2, gyro rad/s] body-frame biases at ``t_s`` from truth_imu_bias.csv, else zero."""
    from pathlib import Path

    path = Path(rec.source) / "truth_imu_bias.csv" if rec.source else None
    if path is None or not path.exists():
        return np.zeros((len(t_s), 6))
    df = pd.read_csv(path)
    cols = ["bax_mps2", "bay_mps2", "baz_mps2", "bgx_radps", "bgy_radps", "bgz_radps"]
    if any(c not in df for c in cols):
        raise DataError(path, f"expected columns {', '.join(cols)}")
    return np.stack([np.interp(t_s, df["t_s"].to_numpy(), df[c].to_numpy()) for c in cols], axis=1)


def predict(rec: Recording, options: RunOptions | None = None, true_noise=None):
    """The navigation table (``trajectory.csv`` columns, sigmas of the truth-linearised problem), the
    Solution and the Problem; with ``true_noise`` (a list of
    :class:`~fgnav.covariance.truth_model.TrueNoise`) also an :class:`ActualError` as a fourth item."""
    from ..graph.problem import Problem
    from ..solvers.batch import extract_solution

    options = options or RunOptions()
    if rec.imu is None:
        raise DataError(rec.source, "fgnav predict covers the inertial problem; this dataset has no IMU stream")
    problem = Problem(rec, options)
    values = truth_values(problem, rec)
    graph = problem.graph(values)
    sol = extract_solution(problem, graph, values, marginals=True)
    if true_noise is None:
        return sol.navigation_table(), sol, problem
    return sol.navigation_table(), sol, problem, actual_error(problem, graph, values, sol, rec, options, true_noise)


@dataclass
class ActualError:
    """The actual-error prediction: ``nav`` has the columns of ``trajectory.csv`` with the root mean
    squared error expected of the estimator under the truth model as its sigmas (the ``rho_*`` are the
    correlations of that mean squared error); ``true_rms`` the RMS of the true error on the rows that
    were derived from the truth, per key; ``cpu_s`` the cost of the correction."""

    nav: pd.DataFrame
    true_rms: dict[str, float]
    cpu_s: float


def actual_error(problem, graph, values, sol, rec: Recording, options: RunOptions, true_noise) -> ActualError:
    """Mean squared error per keyframe under the truth model (:mod:`fgnav.covariance.actual`)."""
    import resource

    from .actual import Rows, System, correction_blocks
    from .truth_model import row_models

    def cpu() -> float:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    c0 = cpu()
    system = System(graph.linearize(values), values)
    models = row_models(list(true_noise), problem, values, rec, options)
    blocks = np.array([np.concatenate([system.columns(X(i)), system.columns(V(i))]) for i in range(problem.K)])
    C = np.zeros((problem.K, 9, 9))
    b = np.zeros((problem.K, 9))
    true_rms = {}
    for m in models:
        block = problem.block(m.block)
        factors = [f.linearize(values) for f in block.linearized_factors(values, 0, problem.K - 1)]
        Cm, bm = correction_blocks(system, Rows(system.factor_rows(factors, m.rows), m.s, m.u), blocks)
        C += Cm
        b += bm
        true_rms.update(m.true_rms)
    mse = np.zeros((problem.K, 9, 9))
    mse[:, :6, :6] = sol.P_pose
    mse[:, 6:, 6:] = sol.P_vel
    mse += -C + b[:, :, None] * b[:, None, :]
    act = dataclasses.replace(sol, P_pose=mse[:, :6, :6].copy(), P_vel=mse[:, 6:, 6:].copy())
    return ActualError(act.navigation_table(), true_rms, cpu() - c0)


def group_sigmas(nav: pd.DataFrame) -> dict[str, np.ndarray]:
    """Per-keyframe sigma of each group of :data:`GROUPS` (root-sum-square of its components)."""
    return {g: np.sqrt(sum(nav[c].to_numpy() ** 2 for c in cols)) for g, cols in GROUPS.items()}


def group_rms(nav: pd.DataFrame, t_from_s: float | None = None) -> dict[str, float]:
    """RMS over time of each group's predicted sigma (what the RMS error should come out as)."""
    sel = np.ones(len(nav), bool) if t_from_s is None else nav["t_s"].to_numpy() >= t_from_s
    return {g: float(np.sqrt(np.mean(s[sel] ** 2))) for g, s in group_sigmas(nav).items()}


def trade_study(rec: Recording, cases: dict[str, tuple[list[str], list[tuple[str, object]]]],
                options: RunOptions | None = None) -> pd.DataFrame:
    """One row per case (name -> (without, overrides)): the RMS predicted sigma per group."""
    options = options or RunOptions()
    rows = []
    for name, (without, overrides) in cases.items():
        r2, o2 = apply_overrides(rec, options, overrides)
        o2.without = sorted(set(o2.without) | set(without))
        nav, _, _ = predict(r2, o2)
        rows.append({"case": name, **group_rms(nav)})
    return pd.DataFrame(rows)
