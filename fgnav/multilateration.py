"""Snapshot (single-epoch) position fixes from ranges, and the S6 comparison estimators.

One unknown point ``x`` (2-D or 3-D) and, for time of arrival, one unknown emission time (clock term
``c`` in metres) are solved from ranges ``z_k`` to known points ``b_k``::

    z_k = |H (x - b_k)| (+ c) + n_k,   n_k ~ N(0, sigma_k^2)

The same solver serves the other way round: a beacon ``x`` seen from known vehicle positions ``b_k``
(initialisation of unknown beacons, :mod:`fgnav.graph.range_block`).

Estimators (all return a :class:`Fix`)
--------------------------------------
- :func:`linear_fix`: closed form, no starting point.  Squaring the model gives equations linear in
  ``x``, ``c`` and the nuisance ``s = |x|^2 - c^2`` (Bancroft's idea), solved by least squares; its
  rank tells whether the geometry determines the point at all (collinear positions in 2-D, coplanar
  in 3-D leave a mirror ambiguity).
- :func:`least_squares_fix`: Gauss-Newton from the closed form (plain least squares).
- :func:`raim_fix`: least squares with subset rejection (RAIM-like): while the chi-square test of the
  residuals fails, the measurement whose exclusion leaves the smallest chi-square is removed.
- :func:`robust_fix`: iteratively reweighted least squares with a robust kernel of
  :mod:`fgnav.graph.robust`, optionally with graduated non-convexity (what fgnav's graph does per
  measurement, here for one epoch).
- :func:`bayes_fix`: the Bayesian sum over outlier hypotheses (no outlier / measurement ``j`` is an
  outlier, uniform over ``outlier_span_m``), each solved by least squares, weighted by its posterior
  probability from the Laplace approximation of its marginal likelihood.  With the true outlier model
  it is the minimum-mean-square-error reference of S6.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .graph.robust import RobustKernel


@dataclass
class Fix:
    """Result of a snapshot estimator.

    Attributes
    ----------
    x : (d,) float
        Estimated point [m] (NaN when it failed).
    clock_m : float
        Estimated clock term [m] (0 without clock).
    P : (d+c, d+c) float
        Covariance of ``[x, clock]`` from the final normal equations [m^2].
    chi2 : float
        Sum of squared whitened residuals of the used measurements (weighted for IRLS).
    dof : int
        Used measurements minus unknowns.
    used : (n,) bool
        Measurements kept (RAIM) or with weight above one half (robust).
    weights : (n,) float
        Final IRLS weights (1 for least squares; 0 for excluded ones).
    ok : bool
        Converged and determined.
    reason : str
        Why not ok.
    """

    x: np.ndarray
    clock_m: float = 0.0
    P: np.ndarray | None = None
    chi2: float = float("nan")
    dof: int = 0
    used: np.ndarray | None = None
    weights: np.ndarray | None = None
    ok: bool = True
    reason: str = ""
    extra: dict = field(default_factory=dict)


def _prep(points, dims):
    b = np.asarray(points, float)
    if b.shape[1] > dims:
        b = b[:, :dims]
    return b


def linear_fix(points, z_m, sigma_m, dims: int = 3, clock: bool = False, weights=None) -> Fix:
    """Closed-form fix from squared ranges (no starting point needed).

    Rows ``2 b_k . x - 2 z_k c - s = |b_k|^2 - z_k^2`` with unknowns ``x``, ``c`` (TOA only) and
    ``s = |x|^2 - c^2``; each row is weighted by ``1 / (2 z_k sigma_k)``, the sigma of ``z_k^2``.
    A rank-deficient system (too few or degenerate measurements) gives ``ok = False``.
    """
    b = _prep(points, dims)
    z = np.asarray(z_m, float)
    s = np.asarray(sigma_m, float) * np.ones_like(z)
    w = np.ones_like(z) if weights is None else np.asarray(weights, float)
    n = len(z)
    nu = dims + (1 if clock else 0) + 1
    if n < nu:
        return Fix(np.full(dims, np.nan), ok=False, reason=f"{n} ranges for {nu} unknowns of the closed form")
    cols = [2.0 * b]
    if clock:
        cols.append(-2.0 * z[:, None])
    cols.append(-np.ones((n, 1)))
    A = np.hstack(cols)
    y = np.sum(b * b, axis=1) - z * z
    sw = np.sqrt(w) / (2.0 * np.maximum(np.abs(z), s) * s)  # sigma of z^2; z near 0 (a TDOA reference row) floored
    As, ys = A * sw[:, None], y * sw
    # column scaling keeps the conditioning test meaningful for far-away points
    scale = np.maximum(np.linalg.norm(As, axis=0), 1e-300)
    u, sv, vt = np.linalg.svd(As / scale, full_matrices=False)
    if sv[-1] < 1e-9 * sv[0]:
        return Fix(np.full(dims, np.nan), ok=False, reason="geometry does not determine the point (collinear or coplanar)",
                   extra={"singular_values": sv})
    sol = (vt.T @ ((u.T @ ys) / sv)) / scale
    x = sol[:dims]
    c = float(sol[dims]) if clock else 0.0
    cov = (vt.T / sv**2) @ vt / np.outer(scale, scale)
    return Fix(x, c, cov[: nu - 1, : nu - 1], ok=True, extra={"singular_values": sv})


def _gauss_newton(points, z, sigma, dims, clock, x0, c0, weights=None, iterations=50, tol=1e-9, prior=None):
    """Levenberg-Marquardt on the (weighted) range residuals; returns ``(x, c, P, iterations, ok)``.

    A step is taken only when it lowers the cost (the damping grows otherwise), so a poor start
    cannot make it diverge; ``P`` is the inverse of the undamped normal matrix at the end.
    ``prior = (m0, sigma0)`` adds the rows ``(x - m0) / sigma0`` (a Gaussian prior on the point).
    """
    b = _prep(points, dims)
    x = np.array(x0, float)[:dims].copy()
    c = float(c0)
    w = np.ones_like(z) if weights is None else weights
    sw = np.sqrt(w)

    def lin(x, c):
        d = x[None, :] - b
        rho = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        r = (rho + c - z) / sigma * sw
        J = d / rho[:, None]
        if clock:
            J = np.hstack([J, np.ones((len(z), 1))])
        J = J / sigma[:, None] * sw[:, None]
        if prior is not None:
            m0, s0 = prior
            Jp = np.zeros((dims, J.shape[1]))
            Jp[:, :dims] = np.eye(dims) / s0
            r = np.concatenate([r, (x - m0) / s0])
            J = np.vstack([J, Jp])
        return r, J

    r, J = lin(x, c)
    cost = float(r @ r)
    lam = 1e-6
    converged = False
    it = 0
    for it in range(1, iterations + 1):
        H = J.T @ J
        g = J.T @ r
        try:
            dx = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
        except np.linalg.LinAlgError:
            return x, c, None, it, False
        xn = x + dx[:dims]
        cn = c + (float(dx[dims]) if clock else 0.0)
        rn, Jn = lin(xn, cn)
        cn_cost = float(rn @ rn)
        if cn_cost <= cost:
            small = np.max(np.abs(dx)) < tol * (1.0 + np.max(np.abs(xn)))
            x, c, r, J, cost = xn, cn, rn, Jn, cn_cost
            lam = max(lam / 10.0, 1e-12)
            if small:
                converged = True
                break
        else:
            lam *= 10.0
            if lam > 1e12:
                converged = True  # no step lowers the cost: a minimum
                break
    try:
        P = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return x, c, None, it, False
    return x, c, P, it, converged and bool(np.all(np.isfinite(x)))


def _starts(points, lin: Fix, dims: int, side: str = "any") -> list:
    """Starting points for the iterative solvers from the closed form ``lin``.

    In 3-D, near-coplanar known points (ground stations) leave two nearly equal minima, mirror images
    about their mean height.  ``side="any"`` starts from both (the lower cost wins); ``"above"`` /
    ``"below"`` start only on that side (an aircraft above ground stations: "above").
    """
    if dims != 3:
        return [lin.x]
    h = float(np.mean(np.asarray(points, float)[:, 2]))
    m = lin.x.copy()
    m[2] = 2 * h - m[2]
    if side == "any":
        return [lin.x, m]
    up = lin.x[2] >= h
    if side == "above":
        return [lin.x if up else m]
    return [m if up else lin.x]


def _chi2(points, z, sigma, dims, x, c):
    b = _prep(points, dims)
    rho = np.linalg.norm(x[None, :] - b, axis=1)
    return (rho + c - z) / sigma


def least_squares_fix(points, z_m, sigma_m, dims: int = 3, clock: bool = False, x0=None, side: str = "any") -> Fix:
    """Plain least squares (Levenberg-Marquardt from the closed form, or from ``x0``); ``side`` see :func:`_starts`."""
    z = np.asarray(z_m, float)
    s = np.asarray(sigma_m, float) * np.ones_like(z)
    nu = dims + (1 if clock else 0)
    if len(z) < nu:
        return Fix(np.full(dims, np.nan), ok=False, reason=f"{len(z)} ranges for {nu} unknowns")
    if x0 is None:
        lin = linear_fix(points, z, s, dims, clock)
        if not lin.ok:
            return lin
        starts = _starts(points, lin, dims, side)
    else:
        starts = [np.asarray(x0, float)[:dims]]
    best = None
    for x_s in starts:
        c0 = 0.0
        if clock:
            c0 = float(np.median(z - np.linalg.norm(x_s[None, :] - _prep(points, dims), axis=1)))
        x, c, P, its, ok = _gauss_newton(points, z, s, dims, clock, x_s, c0)
        r = _chi2(points, z, s, dims, x, c)
        cand = (float(r @ r) if (ok and P is not None) else np.inf, x, c, P, its, ok)
        if best is None or cand[0] < best[0]:
            best = cand
    _, x, c, P, its, ok = best
    r = _chi2(points, z, s, dims, x, c)
    return Fix(x, c, P, float(r @ r), len(z) - nu, np.ones(len(z), bool), np.ones(len(z)), ok and P is not None,
               "" if ok else "Gauss-Newton did not converge", {"iterations": its})


def raim_fix(points, z_m, sigma_m, dims: int = 3, clock: bool = False, alpha: float = 1e-3, max_exclusions: int = 1,
             side: str = "any") -> Fix:
    """Least squares with subset rejection (RAIM-like fault detection and exclusion).

    The global test rejects when the chi-square of the residuals exceeds its ``1 - alpha`` quantile;
    then every subset without one more measurement is solved and the one with the smallest chi-square
    kept, up to ``max_exclusions`` times (while redundancy remains).
    """
    z = np.asarray(z_m, float)
    s = np.asarray(sigma_m, float) * np.ones_like(z)
    b = np.asarray(points, float)
    nu = dims + (1 if clock else 0)
    keep = np.ones(len(z), bool)
    best = least_squares_fix(b, z, s, dims, clock, side=side)
    from scipy import stats  # lazy: fgnav run reaches this module and needs no scipy.stats

    for _ in range(max_exclusions):
        if not best.ok or best.dof <= 0 or best.chi2 <= stats.chi2.ppf(1 - alpha, best.dof):
            break
        if keep.sum() - 1 < nu + 1:  # no redundancy left to test the exclusion
            break
        cands = []
        for j in np.flatnonzero(keep):
            k = keep.copy()
            k[j] = False
            f = least_squares_fix(b[k], z[k], s[k], dims, clock, side=side)
            if f.ok:
                cands.append((f.chi2, j, f))
        if not cands:
            break
        _, j, f = min(cands, key=lambda c: c[0])
        keep[j] = False
        used = keep.copy()
        best = Fix(f.x, f.clock_m, f.P, f.chi2, f.dof, used, used.astype(float), True, "", {"excluded": np.flatnonzero(~keep)})
    if best.used is None or len(best.used) != len(z):
        best.used = keep.copy()
        best.weights = keep.astype(float)
    return best


def robust_fix(points, z_m, sigma_m, dims: int = 3, clock: bool = False, kernel: str = "tukey", threshold: float = 4.685,
               gnc: bool = True, iterations: int = 50, side: str = "any") -> Fix:
    """IRLS with a robust kernel (optionally GNC-annealed), started from least squares."""
    z = np.asarray(z_m, float)
    s = np.asarray(sigma_m, float) * np.ones_like(z)
    ls = least_squares_fix(points, z, s, dims, clock, side=side)
    if not ls.ok:
        return ls
    k = RobustKernel(kernel, threshold, gnc)
    x, c = ls.x, ls.clock_m
    w = np.ones_like(z)
    P = ls.P
    for _ in range(iterations):
        r = np.abs(_chi2(points, z, s, dims, x, c))
        w_new = k.weights(r)
        x_new, c_new, P_new, _, ok = _gauss_newton(points, z, s, dims, clock, x, c, weights=w_new)
        if not ok or P_new is None:
            break
        moved = float(np.max(np.abs(x_new - x)))
        x, c, P = x_new, c_new, P_new
        done = np.max(np.abs(w_new - w)) < 1e-4 and moved < 1e-6 * (1 + np.max(np.abs(x))) and not k.annealing
        w = w_new
        if done:
            break
    r = _chi2(points, z, s, dims, x, c)
    nu = dims + (1 if clock else 0)
    return Fix(x, c, P, float(np.sum(w * r * r)), int(np.sum(w > 0.5)) - nu, w > 0.5, w, True, "", {"kernel": k.state()})


def bayes_fix(points, z_m, sigma_m, dims: int = 3, clock: bool = False, p_outlier: float = 0.05,
              outlier_span_m: float = 3000.0, exactly_one: bool = False, side: str = "any",
              prior_sigma_m: float = 1000.0) -> Fix:
    """Bayesian sum over the hypotheses "no outlier" and "measurement j is the outlier".

    Each hypothesis ``H_j`` is solved without its outlier, with a Gaussian prior ``N(m0, S0)`` on the
    point (``m0`` the RAIM fix, ``S0 = prior_sigma_m^2 I``; the clock term has a flat prior, the same for
    every hypothesis): MAP point ``x_j``, posterior covariance ``P_j``, range chi-square ``chi2_j``.
    Its posterior probability is its prior probability times the Laplace approximation of its marginal
    likelihood::

        log p(z | H_j) = -(chi2_j + |x_j - m0|^2 / prior_sigma_m^2) / 2 + log det(P_j) / 2 - d log(prior_sigma_m)
                         + [log(sqrt(2 pi) sigma_j) - log(outlier_span_m)   if H_j excludes j]

    (constants common to all hypotheses dropped; the excluded measurement's Gaussian density is
    replaced by the uniform outlier density over ``outlier_span_m``).  The proper prior matters: with
    a flat one, a hypothesis whose subset leaves the point undetermined would be rewarded for it.
    ``exactly_one`` drops the no-outlier hypothesis (S6: one outlier at every epoch).  Returns the
    posterior mean and covariance (spread of the hypotheses included) and, in ``extra``, each
    measurement's outlier probability.
    """
    z = np.asarray(z_m, float)
    s = np.asarray(sigma_m, float) * np.ones_like(z)
    b = np.asarray(points, float)
    n = len(z)
    m0 = raim_fix(b, z, s, dims, clock, side=side)
    if not m0.ok:
        return m0
    hyps = ([] if exactly_one else [-1]) + list(range(n))
    logp, fixes = [], []
    prior = (m0.x, prior_sigma_m)
    for j in hyps:
        k = np.ones(n, bool)
        if j >= 0:
            k[j] = False
        c0 = float(np.median(z[k] - np.linalg.norm(m0.x[None, :] - _prep(b[k], dims), axis=1))) if clock else 0.0
        x, c, P, _, ok = _gauss_newton(b[k], z[k], s[k], dims, clock, m0.x, c0, prior=prior)
        if not ok or P is None:
            continue
        r = _chi2(b[k], z[k], s[k], dims, x, c)
        chi2 = float(r @ r)
        dx = (x - m0.x) / prior_sigma_m
        # Laplace: log N(z | H_j) with the point integrated against its Gaussian prior (MAP x, posterior P)
        lp = -0.5 * (chi2 + dx @ dx) + 0.5 * np.linalg.slogdet(P[:dims, :dims])[1] - dims * np.log(prior_sigma_m)
        if j < 0:
            lp += n * np.log(1 - p_outlier)
        else:
            lp += np.log(p_outlier) + (n - 1) * np.log(1 - p_outlier)
            lp += np.log(np.sqrt(2 * np.pi) * s[j]) - np.log(outlier_span_m)
        logp.append(lp)
        fixes.append((j, Fix(x, c, P, chi2, int(k.sum()) - dims - (1 if clock else 0), k, k.astype(float))))
    if not fixes:
        return Fix(np.full(dims, np.nan), ok=False, reason="no hypothesis could be solved")
    logp = np.array(logp)
    pw = np.exp(logp - logp.max())
    pw /= pw.sum()
    X = np.array([np.concatenate([f.x, [f.clock_m]]) if clock else f.x for _, f in fixes])
    mean = pw @ X
    P = sum(p * (f.P + np.outer(x - mean, x - mean)) for p, (_, f), x in zip(pw, fixes, X, strict=False))
    out_prob = np.zeros(n)
    for p, (j, _) in zip(pw, fixes, strict=False):
        if j >= 0:
            out_prob[j] += p
    return Fix(mean[:dims], float(mean[dims]) if clock else 0.0, P, float("nan"), n - dims - (1 if clock else 0) - 1,
               out_prob < 0.5, 1.0 - out_prob, True, "", {"outlier_probability": out_prob, "hypothesis_probability": pw})


def fix_sigma(f: Fix, dims: int) -> float:
    """Largest 1-sigma of the point [m] (inf when undetermined)."""
    if f.P is None or not f.ok:
        return float("inf")
    ev = np.linalg.eigvalsh(f.P[:dims, :dims])
    return float(np.sqrt(max(ev.max(), 0.0)))
