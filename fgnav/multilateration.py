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
- :func:`search_fixes`: every distinct local minimum of the robust (Huber) cost, found from the
  intersections of range circles (2-D) or spheres (3-D) of well-spread measurements and refined by
  IRLS: the initialisation of unknown beacons, which must see a mirror image as a second minimum
  instead of walking into whichever is nearer to a closed-form start.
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
               gnc: bool = True, iterations: int = 50, side: str = "any", x0=None) -> Fix:
    """IRLS with a robust kernel (optionally GNC-annealed), started from least squares (from the closed
    form, or from ``x0``)."""
    z = np.asarray(z_m, float)
    s = np.asarray(sigma_m, float) * np.ones_like(z)
    ls = least_squares_fix(points, z, s, dims, clock, x0=x0, side=side)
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


# ---------------------------------------------------------------------------------------- global search

def _spread(points: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` well-spread points (farthest-point sampling from the first)."""
    pick = [0]
    d = np.linalg.norm(points - points[0], axis=1)
    for _ in range(min(n, len(points)) - 1):
        k = int(np.argmax(d))
        if d[k] <= 0:
            break
        pick.append(k)
        d = np.minimum(d, np.linalg.norm(points - points[k], axis=1))
    return np.array(pick)


def _circle_pairs(c: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Both intersections of every pair of circles (centres ``c`` (n,2), radii ``r``); circles that miss
    each other (noise) give their points of closest approach."""
    i, k = np.triu_indices(len(c), 1)
    d = c[k] - c[i]
    L = np.linalg.norm(d, axis=1)
    ok = L > 1e-9
    i, k, d, L = i[ok], k[ok], d[ok], L[ok]
    e = d / L[:, None]
    a = (r[i] ** 2 - r[k] ** 2 + L**2) / (2 * L)
    h = np.sqrt(np.maximum(r[i] ** 2 - a**2, 0.0))
    base = c[i] + a[:, None] * e
    perp = np.column_stack([-e[:, 1], e[:, 0]])
    return np.vstack([base + h[:, None] * perp, base - h[:, None] * perp])


def _sphere_triplets(c: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Both intersections of every triplet of spheres (centres ``c`` (n,3), radii ``r``) (trilateration);
    spheres that miss each other give the point in the centres' plane."""
    out = []
    n = len(c)
    for a in range(n):
        for b in range(a + 1, n):
            for q in range(b + 1, n):
                p1, p2, p3 = c[a], c[b], c[q]
                dd = np.linalg.norm(p2 - p1)
                if dd < 1e-9:
                    continue
                ex = (p2 - p1) / dd
                i = float(ex @ (p3 - p1))
                ey = p3 - p1 - i * ex
                j = float(np.linalg.norm(ey))
                if j < 1e-9:
                    continue
                ey /= j
                ez = np.cross(ex, ey)
                x = (r[a] ** 2 - r[b] ** 2 + dd**2) / (2 * dd)
                y = (r[a] ** 2 - r[q] ** 2 + i * i + j * j) / (2 * j) - i * x / j
                z = np.sqrt(max(r[a] ** 2 - x * x - y * y, 0.0))
                out += [p1 + x * ex + y * ey + z * ez, p1 + x * ex + y * ey - z * ez]
    return np.array(out).reshape(-1, 3)


def _huber_cost(points, z, s, x: np.ndarray, k: float) -> np.ndarray:
    """Huber cost (chi-square units: ``d^2`` inside ``k``, ``2 k d - k^2`` beyond) of points ``x`` (C, dims)."""
    rho = np.linalg.norm(x[:, None, :] - points[None, :, :], axis=2)
    d = np.abs(rho - z[None, :]) / s[None, :]
    return np.sum(np.where(d <= k, d * d, 2 * k * d - k * k), axis=1)


def search_fixes(points, z_m, sigma_m, dims: int = 3, threshold: float = 3.0, seeds: int | None = None,
                 refine: int = 8) -> list[Fix]:
    """Every distinct local minimum of the Huber cost of a point seen at ranges ``z_m`` from ``points``.

    Candidates are the intersections of the range circles (2-D: every pair of ``seeds`` well-spread
    measurements, 12 by default) or spheres (3-D: every triplet of 8); the ``refine`` cheapest
    candidates at least 20 range sigmas apart are refined by Huber IRLS, and minima that end within
    10 range sigmas of a better one are merged.  Returns the minima best first; ``chi2`` is the Huber
    cost, ``dof`` the ranges less the unknowns, ``P`` the covariance at the minimum.

    Why: started from a closed form (or any single point), a local solver walks into the nearer
    minimum, and ranges from a nearly straight track have two of about equal cost, mirror images about
    the track.  The caller compares the best two (:func:`ambiguity`).
    """
    b = _prep(points, dims)
    z = np.asarray(z_m, float)
    s = np.asarray(sigma_m, float) * np.ones_like(z)
    if len(z) < dims + 1:
        return []
    n = seeds if seeds is not None else (12 if dims == 2 else 8)
    pick = _spread(b, n)
    cand = _circle_pairs(b[pick], z[pick]) if dims == 2 else _sphere_triplets(b[pick], z[pick])
    if not len(cand):
        return []
    cost = np.concatenate([_huber_cost(b, z, s, cand[m:m + 256], threshold) for m in range(0, len(cand), 256)])
    sig = float(np.median(s))
    kern = RobustKernel("huber", threshold, False)
    starts: list[np.ndarray] = []
    for m in np.argsort(cost):
        if all(np.linalg.norm(cand[m] - q) > 20.0 * sig for q in starts):
            starts.append(cand[m])
        if len(starts) >= refine:
            break
    minima: list[Fix] = []
    for x0 in starts:
        x, w, P = x0, np.ones_like(z), None
        for _ in range(20):
            w = kern.weights(np.abs(_chi2(b, z, s, dims, x, 0.0)))
            x_new, _, P_new, _, ok = _gauss_newton(b, z, s, dims, False, x, 0.0, weights=w)
            if not ok or P_new is None:
                break
            moved = float(np.max(np.abs(x_new - x)))
            x, P = x_new, P_new
            if moved < 1e-6 * (1.0 + float(np.max(np.abs(x)))):
                break
        if P is None:
            continue
        c = float(_huber_cost(b, z, s, x[None, :], threshold)[0])
        minima.append(Fix(x, 0.0, P, c, len(z) - dims, w > 0.5, w, True, "", {"start": x0}))
    minima.sort(key=lambda f: f.chi2)
    out: list[Fix] = []
    for f in minima:
        if all(np.linalg.norm(f.x - g.x) > 10.0 * sig for g in out):
            out.append(f)
    return out


def ambiguity(minima: list[Fix]) -> float:
    """How much worse the second minimum of :func:`search_fixes` fits than the best, in chi-square
    units after scaling by the best fit's cost per degree of freedom when that exceeds 1 (an
    unmodelled range scale or offset inflates both costs alike); infinite with a single minimum.

    ``2 ln 1000 = 13.8`` means the alternative is a thousand times less likely.
    """
    if len(minima) < 2:
        return float("inf")
    best = minima[0]
    misfit = max(1.0, best.chi2 / max(best.dof, 1))
    return (minima[1].chi2 - best.chi2) / misfit


def track_bend(points, dims: int = 2) -> float:
    """How far a track departs from a straight line: the RMS distance of ``points`` from their principal
    axis over their extent along it (0 for a straight track; 2-D, or the horizontal part in 3-D).

    Ranges from a straight track cannot tell a point from its mirror image about the track; a track
    bent by less than the vehicle's own heading drift (wheel odometry: about a percent over tens of
    metres) cannot either, whatever the range residuals say, because the track it is seen from is
    uncertain by that much (measured on the mirror set of docs/ranges.md).
    """
    p = _prep(points, 2)
    if len(p) < 3:
        return 0.0
    q = p - p.mean(axis=0)
    _, sv, vt = np.linalg.svd(q, full_matrices=False)
    along = q @ vt[0]
    extent = float(np.ptp(along))
    return float(sv[-1] / np.sqrt(len(p)) / extent) if extent > 0 else 0.0
