"""Variance-component estimation (VCE) per sensor group from one solved graph: the redundancy form.

For a least-squares problem whitened with the current noise, ``A x = b`` (``A`` the whitened Jacobian at
the solution, ``b`` the whitened residual), the residual is ``b = R e`` with ``R = I - H``,
``H = A (A'A)^-1 A'`` the hat matrix and ``e`` the whitened noise.  If group ``k``'s true variances are
``theta_k`` times the current ones,

    E[b' P_j b] = sum_k theta_k M[j, k],    M[j, k] = ||P_j R P_k||_F^2,    sum_j M[j, k] = r_k = n_k - tr(P_k H)

(``P_k`` selects group ``k``'s rows; ``r_k`` its redundancy: its rows minus the share of the estimate
they determine).  Solving these equations for ``theta`` is Helmert's estimator; dropping the off-diagonal
terms gives Förstner's ``theta_k = b_k'b_k / r_k``.  Both are unbiased where the naive chi-square per row
``b_k'b_k / n_k`` reads low by ``r_k / n_k`` -- on car-s1 that ratio is 0.9-0.95 for GNSS but 0.02-0.05
for the IMU factors, whose rows mostly determine the trajectory.  Iterated (solve, estimate, re-weight,
:mod:`fgnav.noise.calibrate`) the estimate converges to the REML one.

``M`` needs ``R`` applied to each group's rows.  Exactly that is the marginal covariance of every
factor's variables; instead Hutchinson's estimator with Rademacher probes ``z`` is used,
``M[j, k] = E ||P_j R P_k z||^2``, with ``R P_k z`` from one sparse LU factorisation of the normal
equations ``N = A'A`` (columns of ``A`` scaled to unit norm first; ``H`` is unchanged) and one solve of
``PROBES`` right-hand sides per group.  The normal equations square the condition number (GTSAM's
marginals use QR for that reason), but after the column scaling ``H z`` agrees with the augmented system
``[[I, A], [A', 0]] [r; x] = [z; 0]`` (``H z = z - r``, the conditioning of ``A``) to 4e-8 on car-s1 at a
fifth of its CPU time (0.3 s against 1.7 s for 10 minutes, measured).  A check of the whole:
``sum_k r_k`` over all rows is the rows minus the variables (``trace_check`` 1.000-1.001 measured).

Groups (rows of the whitened graph, :meth:`fgnav.graph.problem.Problem.labelled_factors`):

- ``gnss_pos``, ``gnss_vel``: the GNSS block's position and velocity factors (robust weights included:
  a down-weighted epoch adds less to both ``b'b`` and ``tr H``);
- ``odometer``: the odometer block's factors on pose and velocity; ``nhc``: the non-holonomic constraint;
- ``imu_gyro``, ``imu_accel``: each preintegrated IMU factor's 9 whitened rows, re-whitened so that the
  first 3 are the rotation error alone (whitened by its own covariance, which comes from the gyro's white
  noise only) -- ``imu_gyro`` -- and the other 6 the position and velocity errors given the rotation
  error -- ``imu_accel``.  The second is an approximation: the gyro's noise also reaches velocity through
  the attitude error along the interval; with 1 s keyframes on a MEMS unit that is a few percent of its
  variance (docs/integrity.md);
- ``imu_gyro_bias``, ``imu_accel_bias``: the bias process factors between bias nodes (not the turn-on
  priors).
"""
from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass

import gtsam
import numpy as np
from scipy import sparse

from ..registry import SENSORS

#: sensor name -> its noise groups (:mod:`fgnav.noise.sensors`, named by the registry's ``Sensor.noise``)
_SENSOR_NOISE = {s.name: s.noise() for s in SENSORS if s.noise is not None}
#: the IMU backbone's groups
IMU_GROUPS = ("imu_gyro", "imu_accel", "imu_gyro_bias", "imu_accel_bias")
GROUPS = tuple(g for n in _SENSOR_NOISE.values() for g in n.groups) + IMU_GROUPS

#: Rademacher probes of the trace estimate
PROBES = 48


#: family-wise level of the test that the stated noise is consistent with the residuals (all groups together)
LEVEL = 0.05


def family_z(groups: int, level: float = LEVEL) -> float:
    """The two-sided normal quantile that holds the family-wise level over ``groups`` tests (Bonferroni):
    with a 95 % interval per group, a recording whose stated noise is right would be re-solved in a
    quarter of the runs (6 groups)."""
    from statistics import NormalDist

    return float(NormalDist().inv_cdf(1.0 - level / (2.0 * max(groups, 1))))


def chi2_ratio_interval(dof: float, z: float = 1.959964) -> tuple[float, float]:
    """``(lo, hi)``: the central interval of ``chi2_dof / dof`` holding the normal ``z``'s two-sided
    probability (the chi-square quantile ``2 P^-1(dof / 2, p)``, scipy.special's inverse regularised
    gamma function; ``fgnav run`` does not import scipy.stats: tests/test_install.py)."""
    from statistics import NormalDist

    from scipy.special import gammaincinv

    if not dof > 0:
        return 0.0, float("inf")
    p = NormalDist().cdf(-z)
    return float(2.0 * gammaincinv(dof / 2.0, p) / dof), float(2.0 * gammaincinv(dof / 2.0, 1.0 - p) / dof)


def effective_fraction(rho_excess: float) -> float:
    """Share of the residual degrees of freedom left when the residuals are an AR(1) process of lag-one
    correlation ``rho_excess``: the variance of a sample variance grows by ``(1 + rho^2) / (1 - rho^2)``
    (Bartlett), so a variance factor from ``r`` correlated residuals is as good as one from
    ``r (1 - rho^2) / (1 + rho^2)`` white ones."""
    r2 = float(rho_excess) ** 2
    return (1.0 - r2) / (1.0 + r2)


@dataclass
class GroupEstimate:
    """One group's variance-component estimate from one solve."""

    group: str
    rows: int  #: whitened rows of the group
    quadratic: float  #: b_k' b_k, whitened with the noise of this solve
    redundancy: float  #: r_k = n_k - tr(H_kk)
    redundancy_se: float  #: standard error of r_k (Hutchinson)
    variance_factor: float  #: b_k' b_k / r_k (nan when r_k is too small to say)
    #: lag-one correlation of the residuals (a row against the same row of the group's next factor)
    correlation: float = float("nan")
    #: the same for the residuals the white-noise model predicts (the probes' ``R z``), and its spread
    correlation_white: float = float("nan")
    correlation_white_sd: float = float("nan")
    #: r_k times :func:`effective_fraction` of the correlation beyond the white model's, when that is
    #: significant (outside 2 of its spreads); r_k otherwise
    effective_redundancy: float = float("nan")
    #: no correlation beyond the white model's (within 2 of its spreads)
    white: bool = True

    def as_dict(self) -> dict:
        return {k: (float(f"{v:.6g}") if isinstance(v, float) else v) for k, v in asdict(self).items()}

    def consistent(self, z: float = 1.959964) -> bool:
        """The variance factor inside the chi-square interval (normal quantile ``z``) of its effective
        redundancy around 1 (the noise it was whitened with is not rejected); True when not estimated."""
        if not np.isfinite(self.variance_factor):
            return True
        lo, hi = chi2_ratio_interval(self.effective_redundancy, z)
        return lo <= self.variance_factor <= hi


def _group_of(source: str, factor) -> str | None:
    """The group of a factor's rows (the IMU factors are split by rows later), from its source and keys."""
    chars = {chr(gtsam.Symbol(k).chr()) for k in factor.keys()}
    if source == "imu":
        return "imu"
    if source == "imu_bias":
        n_b = sum(1 for k in factor.keys() if chr(gtsam.Symbol(k).chr()) == "b")
        return "imu_bias" if n_b == 2 else None  # a process factor between two nodes; not a turn-on prior
    noise = _SENSOR_NOISE.get(source)
    return noise.group_of(chars) if noise is not None else None


def _imu_rewhitening(R: np.ndarray) -> np.ndarray:
    """Orthogonal ``Q`` (9x9) with ``Q R`` lower triangular: rows 0-2 of ``Q R e`` whiten the rotation
    error (tangent order rotation, position, velocity) by its own covariance.

    ``R`` is the factor's square-root information (``R'R = Sigma^-1``); ``L = J chol(J R'R J)' J`` (``J``
    reverses the order) is lower triangular with ``L'L = Sigma^-1``, so ``Q = L R^-1`` is orthogonal.
    """
    info = R.T @ R
    J = np.eye(9)[::-1]
    C = np.linalg.cholesky(J @ info @ J)
    L = J @ C.T @ J
    return L @ np.linalg.inv(R)


def whitened_system(problem, values) -> tuple[sparse.csr_matrix, np.ndarray, np.ndarray, dict[str, int]]:
    """``(A, b, group, lag)``: the whitened Jacobian and residual of the solved graph, each row's group
    name ("" for rows in none: priors, the GNSS receiver-bias process, the calibration processes), and
    per group its rows per factor (a row and the same row of the group's next factor are that far apart)."""
    labelled = list(problem.labelled_factors(values))
    g = gtsam.NonlinearFactorGraph()
    for _, f in labelled:
        g.add(f)
    gfg = g.linearize(values)
    S = gfg.sparseJacobian_()
    i, j, s = S[0].astype(np.int64) - 1, S[1].astype(np.int64) - 1, S[2]
    n = int(values.dim())
    m = int(sum(f.dim() for _, f in labelled))
    is_b = j == n
    A = sparse.csr_matrix((s[~is_b], (i[~is_b], j[~is_b])), shape=(m, n))
    b = np.zeros(m)
    np.add.at(b, i[is_b], s[is_b])
    group = np.full(m, "", dtype=object)
    # re-whiten the IMU factors' rows (a block-diagonal orthogonal transform: A'A and b'b unchanged)
    t_rows, t_cols, t_vals = [], [], []
    row = 0
    covered = np.zeros(m, bool)
    lag: dict[str, int] = {}
    for source, f in labelled:
        d = int(f.dim())
        name = _group_of(source, f)
        if name == "imu":
            Q = _imu_rewhitening(np.asarray(f.noiseModel().R(), float))
            rr, cc = np.meshgrid(np.arange(row, row + 9), np.arange(row, row + 9), indexing="ij")
            t_rows.append(rr.ravel())
            t_cols.append(cc.ravel())
            t_vals.append(Q.ravel())
            covered[row:row + 9] = True
            group[row:row + 3] = "imu_gyro"
            group[row + 3:row + 9] = "imu_accel"
            lag.update(imu_gyro=3, imu_accel=6)
        elif name == "imu_bias":
            group[row:row + 3] = "imu_accel_bias"  # ConstantBias vector: accelerometer, then gyro
            group[row + 3:row + 6] = "imu_gyro_bias"
            lag.update(imu_accel_bias=3, imu_gyro_bias=3)
        elif name is not None:
            group[row:row + d] = name
            lag.setdefault(name, d)
        row += d
    if t_rows:
        ident = np.flatnonzero(~covered)
        T = sparse.csr_matrix((np.concatenate(t_vals + [np.ones(len(ident))]),
                               (np.concatenate(t_rows + [ident]), np.concatenate(t_cols + [ident]))), shape=(m, m))
        A = (T @ A).tocsr()
        b = T @ b
    return A, b, group, lag


def _indicator(masks) -> sparse.csr_matrix:
    """``(groups x rows)`` 0/1 matrix of the row masks: ``ind @ X`` sums each group's rows of ``X``."""
    rows = np.concatenate([np.full(int(mk.sum()), k) for k, mk in enumerate(masks)])
    cols = np.concatenate([np.flatnonzero(mk) for mk in masks])
    return sparse.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(masks), len(masks[0])))


def redundancy_matrix(A: sparse.csr_matrix, labels: np.ndarray, names, probes: int = PROBES, seed: int = 0,
                      with_residuals: bool = False):
    """``M[j, k] = ||P_j R P_k||_F^2`` for the row groups ``names`` plus a last one of every other row
    (``R = I - H``; ``P_k`` selects group ``k``'s rows), by Hutchinson's estimator ``E ||P_j R P_k z||^2``.

    ``E[b' P_j b] = sum_k theta_k M[j, k]`` when group ``k``'s true variances are ``theta_k`` times the
    ones whitened with (Helmert's equations), and ``sum_j M[j, k] = tr(P_k R) = r_k``, the redundancy.
    One LU factorisation and one solve of ``probes`` right-hand sides per group.  ``with_residuals``:
    also ``R z`` (m x probes), the residuals the white-noise model predicts for the probes (the sum of
    the groups' ``R P_k z``, free), returned as ``(M, R z)``.
    """
    from scipy.sparse.linalg import splu  # here: scipy.sparse.linalg is 11 MB that a run without VCE never needs

    m, n = A.shape
    col = np.sqrt(np.asarray(A.multiply(A).sum(axis=0)).ravel())
    A = A @ sparse.diags(1.0 / np.where(col > 0, col, 1.0))  # column scaling: H is unchanged
    lu = splu((A.T @ A).tocsc(), permc_spec="MMD_AT_PLUS_A")
    rng = np.random.default_rng(seed)
    Z = rng.choice(np.array([-1.0, 1.0]), size=(m, probes))
    masks = [labels == g for g in names]
    masks.append(~np.any(masks, axis=0) if masks else np.ones(m, bool))
    G = len(masks)
    M = np.zeros((G, G))
    Rz = np.zeros((m, probes))
    ind = _indicator(masks)
    for k, mk in enumerate(masks):
        Zk = np.where(mk[:, None], Z, 0.0)
        W = Zk - A @ lu.solve(np.asarray(A.T @ Zk))  # R P_k z
        Rz += W
        M[:, k] = np.mean(ind @ (W * W), axis=1)  # every group's ||P_j R P_k z||^2 at once
    M = 0.5 * (M + M.T)
    return (M, Rz) if with_residuals else M


def redundancies(A: sparse.csr_matrix, labels: np.ndarray, names, probes: int = PROBES, seed: int = 0):
    """``(r, R z)``: the redundancies ``r_k = tr(P_k R)`` of the groups ``names`` plus a last one of every
    other row (Hutchinson: ``E[z' P_k R z]``), and the white-noise residuals ``R z`` of the probes.

    One solve of ``probes`` right-hand sides instead of one per group (:func:`redundancy_matrix`): enough
    to test the stated noise, since with every group's variance factor 1 Helmert's equations give
    ``E[q_k] = sum_j M[k, j] = r_k`` -- the cross terms only matter away from that.
    """
    from scipy.sparse.linalg import splu  # here, as in redundancy_matrix

    m, n = A.shape
    col = np.sqrt(np.asarray(A.multiply(A).sum(axis=0)).ravel())
    A = A @ sparse.diags(1.0 / np.where(col > 0, col, 1.0))
    lu = splu((A.T @ A).tocsc(), permc_spec="MMD_AT_PLUS_A")
    Z = np.random.default_rng(seed).choice(np.array([-1.0, 1.0]), size=(m, probes))
    Rz = Z - A @ lu.solve(np.asarray(A.T @ Z))
    masks = [labels == g for g in names]
    masks.append(~np.any(masks, axis=0) if masks else np.ones(m, bool))
    r = np.mean(_indicator(masks) @ (Z * Rz), axis=1)
    return r, Rz


def _lag_correlation(x: np.ndarray, lag: int) -> np.ndarray:
    """Lag-``lag`` correlation of the columns of ``x`` (rows in time order), about zero."""
    x = x.reshape(len(x), -1)
    if len(x) <= lag:
        return np.full(x.shape[1], np.nan)
    den = np.sum(x * x, axis=0)
    return np.sum(x[:-lag] * x[lag:], axis=0) / np.where(den > 0, den, np.nan)


def estimate(problem, values, min_redundancy: float = 10.0, probes: int = PROBES,
             helmert: bool = True) -> tuple[dict[str, GroupEstimate], float]:
    """Every group's :class:`GroupEstimate` at the solution ``values`` of ``problem`` (groups with no rows
    are left out), and the trace check ``tr(H) / number of variables`` (1 expected).

    The variance factors solve Helmert's equations ``M theta = q`` over the groups whose effective
    redundancy is at least ``min_redundancy`` (the others, and the rows in no group, held at 1): unlike
    the per-group ratio ``q_k / r_k`` they account for groups that compete for the same states (the IMU
    and the odometer both tie the velocity: on car-s1 with GNSS 5x understated the ratio form took 9
    solves and left the odometer at 3.2x its true noise).  Should a factor come out non-positive (a
    redundancy of a few rows), the ratio form is used for all.

    Effective redundancy: the equations assume white errors.  Errors correlated in time are partly
    followed by the states, so they leave residuals far smaller than the errors and a variance factor
    that reads low with a redundancy that looks ample.  Each group's residuals are tested against the
    white model's own prediction (the lag-one correlation of ``R z`` over the probes: a least-squares
    residual is correlated even when the errors are not); a correlation beyond it by more than
    :func:`family_z` of its spreads (the white-noise test at the family-wise level) marks the group not
    white and shrinks its redundancy by :func:`effective_fraction`.  Measured on the comma2k19 segment
    (fixes 1 s apart, docs/integrity.md#noise-calibration): GNSS positions +0.73 against the white
    model's -0.15 +- 0.08 (the receiver's position error wanders; the converter finds a 0.15 s position
    latency), redundancy 145 -> effective 40 with a variance factor of 0.019: the calibration
    (:func:`fgnav.noise.calibrate._updated`) then shrinks no sigma below its stated value, where it had
    shrunk this one into the 0.05 bound; GNSS velocities -0.07 against -0.02 +- 0.08 (white).
    """
    A, b, group, lag = whitened_system(problem, values)
    names = [g for g in GROUPS if (group == g).any()]
    if helmert:
        M, Rz = redundancy_matrix(A, group, names, probes, with_residuals=True)
        r = M.sum(axis=0)
    else:
        r, Rz = redundancies(A, group, names, probes)
    q = np.array([float(b[group == g] @ b[group == g]) for g in names])
    rho = np.array([float(_lag_correlation(b[group == g], lag[g])[0]) for g in names])
    rho_w = np.array([_lag_correlation(Rz[group == g], lag[g]) for g in names])
    with warnings.catch_warnings():  # a group too small for a lag correlation: NaN, taken as white below
        warnings.simplefilter("ignore", RuntimeWarning)
        rho_w_mean, rho_w_sd = np.nanmean(rho_w, axis=1), np.nanstd(rho_w, axis=1)
    white = ~(rho - rho_w_mean > family_z(len(names)) * rho_w_sd)
    excess = np.where(white, 0.0, (rho - rho_w_mean) / (1.0 - rho_w_mean))
    excess = np.nan_to_num(np.clip(excess, 0.0, 0.99))
    r_eff = r[:len(names)] * np.array([effective_fraction(x) for x in excess])
    est_ok = r_eff >= min_redundancy
    theta = np.full(len(names), np.nan)
    if est_ok.any() and not helmert:
        theta[est_ok] = q[est_ok] / r[:len(names)][est_ok]
    elif est_ok.any():
        fixed = np.concatenate([~est_ok, [True]])
        idx = np.flatnonzero(est_ok)
        rhs = q[idx] - M[np.ix_(idx, np.flatnonzero(fixed))].sum(axis=1)
        sol = np.linalg.solve(M[np.ix_(idx, idx)], rhs)
        theta[idx] = sol if np.all(sol > 0) else q[idx] / r[idx]
    out = {}
    for k, name in enumerate(names):
        n_k = int((group == name).sum())
        se = float(np.sqrt(2.0 * max(n_k - r[k], 0.0) / probes))  # Hutchinson bound for tr(P_k H)
        out[name] = GroupEstimate(name, n_k, float(q[k]), float(r[k]), se, float(theta[k]), float(rho[k]),
                                  float(rho_w_mean[k]), float(rho_w_sd[k]), float(r_eff[k]), bool(white[k]))
    return out, float((A.shape[0] - r.sum()) / A.shape[1])
