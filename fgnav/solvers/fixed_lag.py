"""Fixed-lag smoothing: iSAM2 with marginalisation of the states the online mode no longer needs.

The caller (:mod:`fgnav.online`) decides which variables to drop; two engines carry it out behind one
interface (:class:`FixedLagSmoother`):

- ``"gtsam-ifls"`` (default): GTSAM's ``IncrementalFixedLagSmoother`` driven by virtual timestamps
  (every variable is stamped "keep" until the caller asks for it to go; the smoother's own lag is
  unused).  It orders the variables to drop first when it re-eliminates, and re-eliminates the few
  extra variables needed for them to sit in leaves (``BayesTreeMarginalizationHelper``), then removes
  them with ``ISAM2.marginalizeLeaves``, which turns their cliques into a linear marginal factor on
  what they were conditioned on without touching the rest of the tree.
- ``"isam2"``: fgnav's own marginalisation on ``gtsam.ISAM2``.  Updates are ordered in time (the
  variables iSAM2 will re-eliminate are predicted with ``ISAM2.predictUpdateInfo`` and constrained
  oldest first; a bias node after its last keyframe; untimed variables last), which keeps the Bayes
  tree a chain.  To marginalise, the variables to drop are re-eliminated first (``extraReelimKeys``,
  ordered before everything else): that guarantees they sit in leaves -- ``ISAM2.marginalizeLeaves``
  checks this only in debug builds of GTSAM and silently corrupts the tree otherwise (measured: a
  segmentation fault a few updates later) -- at the price of re-eliminating their path to the root,
  once per batch of marginalised keyframes.

Both start from a batch problem loaded in one update (:meth:`FixedLagSmoother.load`) whose variables
are then re-eliminated in time order, so that the tree is a chain with the oldest states in its
leaves; without that the first seconds after the start-up re-eliminate large parts of the tree at
every update (measured: 150-270 ms per update for 3 s after loading 700 s of car-s1).

The factorisation is QR by default: Cholesky (``ISAM2Params.CHOLESKY``) raised
IndeterminantLinearSystem on car-s1 with 10 Hz keyframes at the start-up (measured; the batch LM
copes through damping), QR works on the whitened Jacobian and does not square its condition number,
as :mod:`fgnav.solvers.marginals` does for the batch covariances.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import gtsam
import numpy as np

from .gtsam_errors import MarginalisationError, is_marginalisation_failure

log = logging.getLogger("fgnav")

#: virtual timestamps of the IFLS engine
_KEEP_TS = 1.0e12
_DROP_TS = 0.0


@dataclass
class UpdateResult:
    """What one update did."""

    new_indices: list  #: smoother factor index of each added factor, in order
    relinearized: int  #: variables relinearised by iSAM2
    reeliminated: int  #: variables re-eliminated
    marginalized: int  #: variables marginalised


def isam2_params(factorization: str = "QR", relinearize_threshold=0.01, relinearize_skip: int = 1) -> gtsam.ISAM2Params:
    """The iSAM2 settings of the online mode (relinearisation checked every update, slot reuse).

    ``relinearize_threshold`` is one number for every variable, or a dict ``{symbol char: thresholds
    of each tangent component}`` that must name every kind of variable the smoother will hold.
    """
    p = gtsam.ISAM2Params()
    p.setFactorization(factorization)
    if isinstance(relinearize_threshold, dict):
        m = gtsam.ISAM2ThresholdMap()
        for c, v in relinearize_threshold.items():
            m.insert((c, np.asarray(v, dtype=float)))
        p.setRelinearizeThreshold(m)
    else:
        p.setRelinearizeThreshold(float(relinearize_threshold))
    p.relinearizeSkip = int(relinearize_skip)
    p.enableRelinearization = True
    p.enablePartialRelinearizationCheck = True
    p.findUnusedFactorSlots = True  # removed and marginalised factors free their slots: no growth
    p.evaluateNonlinearError = False
    return p


class FixedLagSmoother:
    """An incremental smoother whose variables are added and marginalised by the caller.

    Parameters
    ----------
    engine : {"gtsam-ifls", "isam2"}
    params : gtsam.ISAM2Params
    """

    def __init__(self, engine: str = "gtsam-ifls", params: gtsam.ISAM2Params | None = None):
        if engine not in ("isam2", "gtsam-ifls"):
            raise ValueError(f"unknown fixed-lag engine {engine!r}; use 'gtsam-ifls' or 'isam2'")
        self.engine = engine
        self.params = params or isam2_params()
        self.times: dict[int, float] = {}  # elimination order of the "isam2" engine: key -> time
        if engine == "isam2":
            self._ifls = None
            self._isam = gtsam.ISAM2(self.params)
        else:
            self._ifls = gtsam.IncrementalFixedLagSmoother(1.0, self.params)
            self._isam = self._ifls.getISAM2()  # a reference to the smoother's own iSAM2

    # ---------------------------------------------------------------- updates
    def set_time(self, key: int, t: float | None, bias_node: bool = False) -> None:
        """Time of a variable for the elimination order (None: untimed, eliminated last)."""
        self.times[int(key)] = np.inf if t is None else float(t) + (1e-6 if bias_node else 0.0)

    def _time_groups(self, keys, first=()) -> gtsam.KeyGroupMap:
        """Elimination groups 0..n-1 of ``keys`` in time order (GTSAM needs them below the count);
        ``first`` (variables about to be marginalised) before all others, whatever their times."""
        first = {int(k) for k in first}
        order = sorted(keys, key=lambda k: (k not in first, self.times.get(k, np.inf), k))
        groups = gtsam.KeyGroupMap()
        for r, k in enumerate(order):
            groups.insert2(k, r)
        return groups

    def load(self, factors, values: gtsam.Values, times: dict, marginalize=()) -> UpdateResult:
        """First update from a batch problem: add everything, drop ``marginalize``, then re-eliminate
        the rest in time order (``times``: key -> sortable time; None for the root)."""
        for k, t in times.items():
            self.times[int(k)] = np.inf if t is None else float(t)
        res = self.update(factors, values, marginalize=marginalize)
        if self._ifls is not None:  # re-eliminate what is left in time order (a chain)
            keep = [int(k) for k in values.keys() if self._isam.valueExists(int(k))]
            extra = gtsam.KeyList()
            for k in keep:
                extra.push_back(k)
            self._isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), [], self._time_groups(keep), None, extra)
        return res

    def update(self, factors, values: gtsam.Values, remove=(), marginalize=()) -> UpdateResult:
        """Add factors and variables, remove factors by index, then marginalise variables.

        Parameters
        ----------
        factors : iterable of gtsam.NonlinearFactor
        values : gtsam.Values
            Initial values of the variables new to the smoother.
        remove : iterable of int
            Smoother indices of factors to remove.
        marginalize : iterable of key
            Variables to marginalise (the oldest).

        Raises
        ------
        RuntimeError
            From GTSAM (e.g. IndeterminantLinearSystem); the smoother must then be rebuilt.
        MarginalisationError
            When the variables could not be marginalised.
        """
        g = gtsam.NonlinearFactorGraph()
        for f in factors:
            g.add(f)
        remove = [int(i) for i in remove]
        marginalize = [int(k) for k in marginalize]
        if self._ifls is not None:
            ts = {int(k): _KEEP_TS for k in values.keys()}
            for k in marginalize:
                ts[k] = _DROP_TS
            try:
                self._ifls.update(g, values, ts, remove)
            except RuntimeError as exc:
                if marginalize and is_marginalisation_failure(exc):
                    raise MarginalisationError(str(exc)) from None
                raise
            for k in marginalize:  # the elimination times of marginalised variables (it grew by 200 bytes an update)
                self.times.pop(k, None)
            r = self._ifls.getISAM2Result()
            return UpdateResult(list(r.getNewFactorsIndices()), r.getVariablesRelinearized(),
                                r.getVariablesReeliminated(), len(marginalize))
        res = self._ordered_update(g, values, remove)
        out = UpdateResult(list(res.getNewFactorsIndices()), res.getVariablesRelinearized(),
                           res.getVariablesReeliminated(), len(marginalize))
        if marginalize:
            kl = gtsam.KeyList()
            for k in marginalize:
                kl.push_back(k)
            # re-eliminate the variables to drop (and their path to the root) before everything else:
            # leaves.  In time order alone a block variable kept for later use (a calibration node,
            # timed at its start) came before the keyframes to drop, which were then not leaves and
            # marginalizeLeaves refused ("variables ... that are not unused"; car-s1 with the odometer)
            self._ordered_update(gtsam.NonlinearFactorGraph(), gtsam.Values(), [], kl, first=marginalize)
            try:
                self._isam.marginalizeLeaves(kl)
            except RuntimeError as exc:
                raise MarginalisationError(str(exc)) from None
            for k in marginalize:
                self.times.pop(k, None)
        return out

    def _ordered_update(self, g, values, remove, extra=None, first=()):
        """An iSAM2 update whose re-eliminated variables are ordered in time (``first`` before them)."""
        up = gtsam.ISAM2UpdateParams()
        up.removeFactorIndices = remove
        if extra is not None:
            up.extraReelimKeys = extra
        affected, _ = self._isam.predictUpdateInfo(g, values, up)
        keys = {int(k) for k in affected} | {int(k) for k in values.keys()}
        if extra is not None:
            keys.update(int(k) for k in extra)
        for n in range(g.size()):
            keys.update(int(k) for k in g.at(n).keys())
        up.constrainedKeys = self._time_groups(keys, first)
        return self._isam.update(g, values, up)

    # ---------------------------------------------------------------- queries
    def estimate(self) -> gtsam.Values:
        """Current estimate of every variable (iSAM2's ``calculateEstimate``)."""
        return self._isam.calculateEstimate()

    def exists(self, key: int) -> bool:
        return self._isam.valueExists(int(key))

    def covariance(self, key: int) -> np.ndarray:
        """Marginal covariance of one variable in its tangent space."""
        return np.asarray(self._isam.marginalCovariance(int(key)))

    def joint_covariance(self, keys) -> np.ndarray:
        """Joint marginal covariance of ``keys``, blocks in the given order."""
        return np.asarray(self._isam.jointMarginalCovariance([int(k) for k in keys]).fullMatrix())

    def size(self) -> dict:
        """Variables, cliques and factor slots (for the memory report)."""
        return {"variables": int(self._isam.getLinearizationPoint().size()), "cliques": int(self._isam.size()),
                "factor_slots": int(self._isam.getFactorsUnsafe().size())}
