"""The range block's initialisation without random guessing: snapshot fixes from beacons of known
position, and unknown beacons initialised once the trajectory so far determines them (a part of
:class:`fgnav.graph.range_block.RangeBlock`)."""
from __future__ import annotations

import logging

import numpy as np

from ..multilateration import ambiguity, fix_sigma, least_squares_fix, linear_fix, raim_fix, robust_fix, search_fixes, track_bend

log = logging.getLogger("fgnav")


class BeaconInitialisation:
    """Snapshot fixes and the initialisation of unknown beacons (its attributes are the block's)."""

    def _snapshot_fixes(self) -> dict:
        """Antenna positions from single epochs (with ranges at their own stamps: the ranges nearest one
        keyframe) with enough ranges to positioned beacons (RAIM-checked)."""
        st, out = self.stream, {}
        positioned = self.status != "unknown"
        clock = self.kind in ("toa", "tdoa")
        need = self.dims + (1 if clock else 0) + 1
        order = np.argsort(self.timeline.fix_of, kind="stable")
        bounds = np.searchsorted(self.timeline.fix_of[order], np.arange(len(self.timeline.fix_kf) + 1))
        for m in range(len(self.timeline.fix_kf)):
            rows = order[bounds[m]:bounds[m + 1]]
            rows = rows[positioned[st.beacon[rows]]]
            if self.kind == "tdoa":
                rows = rows[positioned[st.ref[rows]]]
                refs = np.unique(st.ref[rows])
                if len(refs) != 1:
                    continue
                pts = np.vstack([self.b_w[st.beacon[rows]], self.b_w[refs]])
                z = np.concatenate([st.range_m[rows], [0.0]])
                s = np.concatenate([st.sigma_m[rows], [np.median(st.sigma_m[rows]) if len(rows) else 1.0]])
            else:
                pts, z, s = self.b_w[st.beacon[rows]], st.range_m[rows], st.sigma_m[rows]
            if len(np.unique(pts, axis=0)) < need:
                continue
            f = raim_fix(pts, z, s, self.dims, clock, side=self.opt.fix_side) if len(z) > need else \
                least_squares_fix(pts, z, s, self.dims, clock, side=self.opt.fix_side)
            if f.ok and np.all(np.isfinite(f.x)) and fix_sigma(f, self.dims) < 100.0 * float(np.median(s)):
                a = np.zeros(3)
                a[: self.dims] = f.x
                out[int(self.timeline.fix_kf[m])] = a
        return out

    def fix(self, i: int, R_wb: np.ndarray):
        a = self._fixes.get(int(i))
        if a is None:
            return None, None
        p = a - R_wb @ self.model.lever_b
        if self.dims == 2:
            p[2] = 0.0
        return p, None

    def _init_beacons(self, values, i1: int, force: bool) -> None:
        """Initialise the unknown beacons the keyframes estimated so far determine.

        With ``beacon_init: search``, beacons whose ranges leave a second minimum of the cost (however
        much worse) wait while others are initialised: the track they are seen from is then solved with
        those others' ranges (the initialiser solves the window again when a variable is added) before
        their side of it is decided.  Measured on the mirror set (docs/ranges.md): from the wheel track
        alone, a beacon beside the nearly straight first stretch preferred its mirror image by 76
        (chi-square), from the track solved with the three other beacons it did not.
        """
        todo = [int(j) for j in np.flatnonzero(~self.ready)]
        if self.opt.beacon_init == "search" and len(todo) > 1:
            for j in todo:
                self._init_beacon(values, j, i1, force=False, certain_only=True)
            if any(self.ready[j] for j in todo):
                return
        for j in todo:
            if not self.ready[j]:
                self._init_beacon(values, j, i1, force=force)

    def _init_beacon(self, values, j: int, i1: int, force: bool, certain_only: bool = False) -> None:
        """Initialise unknown beacon ``j`` from the keyframes estimated so far (``certain_only``: only
        when its ranges leave no second minimum within ten times ``init_ambiguity_chi2``)."""
        st = self.stream
        sel = np.flatnonzero(((st.beacon == j) | (st.ref == j)) & (self.timeline.kf2 <= i1))
        sel = sel[self.timeline.have_states(values, sel)]
        if len(sel) < self.dims + 2:
            if force:
                self._give_up(j, f"only {len(sel)} ranges to it")
            return
        a = self._antenna_rows(values, sel)
        rng = st.range_m[sel].copy()
        good = np.ones(len(sel), bool)
        if self.kind == "toa":
            for n, k in enumerate(sel):
                key = self.key_clock(int(self.epoch_of[k]))
                if values.exists(key):
                    rng[n] -= values.atVector(key)[0]
                else:
                    good[n] = False
        elif self.kind == "tdoa":
            for n, k in enumerate(sel):
                other = st.ref[k] if st.beacon[k] == j else st.beacon[k]
                if not self.ready[other]:
                    good[n] = False
                    continue
                rho_o, _ = self.model.geometry(np.eye(3)[None], a[n][None], self._beacon_w(values, np.array([other])))
                rng[n] = rng[n] + rho_o[0] if st.beacon[k] == j else rho_o[0] - rng[n]
        a, rng, sig = a[good], rng[good], st.sigma_m[sel][good]
        if self.kind == "range":
            rng = self._calibrated(values, j, rng)
        if len(rng) < self.dims + 2 or np.any(rng <= 0):
            if force:
                self._give_up(j, "not enough usable ranges")
            return
        limit = self.opt.init_max_sigma * float(np.median(sig))
        if self.opt.beacon_init == "closed_form":
            found = self._closed_form(a, rng, sig, j, force)
        else:
            found = self._search(a, rng, sig, j, force, limit, certain_only)
        if found is None:
            return
        x, sigma, remark = found
        if sigma > limit and not force:
            return
        values.insert(self.key_beacon(j), np.asarray(x[: self.dims], float))
        self.ready[j] = True
        self.init_sigma[j] = max(sigma, float(np.median(sig)))
        msg = (f"beacon {self.ids[j]}: initialised by {'multilateration' if self.opt.beacon_init == 'closed_form' else 'a global search over the range circles, then GNC,'} "
               f"from {len(rng)} ranges at t <= {float(self.ctx.t_kf[i1]):.1f} s at ({', '.join(f'{v:.2f}' for v in x[: self.dims])}) m "
               f"(predicted 1-sigma {sigma:.3g} m)")
        if sigma > limit:
            msg += f"; the geometry is weak (limit {limit:.3g} m): its position may be ambiguous"
        msg += remark
        self.notes.append(msg)
        log.info(msg)

    def _calibrated(self, values, j: int, rng: np.ndarray) -> np.ndarray:
        """Two-way ranges to beacon ``j`` corrected by the offset and scale estimated so far."""
        cal = self._calibration(values)
        off = cal[self.off_col[j]] if self.off_col[j] >= 0 else 0.0
        sc = cal[self.scale_col[j]] if self.scale_col[j] >= 0 else 0.0
        return (rng - off) / (1.0 + sc)

    def _closed_form(self, a, rng, sig, j: int, force: bool):
        """Closed-form multilateration refined by Huber IRLS (``beacon_init: closed_form``, the former
        initialiser: it takes whichever minimum is nearer to the closed form)."""
        lin = linear_fix(a, rng, sig, self.dims)
        if not lin.ok:
            if force:
                self._give_up(j, lin.reason)
            return None
        f = robust_fix(a, rng, sig, self.dims, kernel="huber", threshold=3.0, gnc=False)
        if not f.ok:
            if force:
                self._give_up(j, f.reason)
            return None
        scale = max(1.0, f.chi2 / max(f.dof, 1))
        return f.x, float(np.sqrt(np.max(np.linalg.eigvalsh(lin.P[: self.dims, : self.dims])) * scale)), ""

    def _search(self, a, rng, sig, j: int, force: bool, limit: float, certain_only: bool = False):
        """Every local minimum of the Huber cost over the range circles (:func:`~fgnav.multilateration.search_fixes`);
        the best is taken once no second minimum fits within ``init_ambiguity_chi2`` of it (a mirror image
        about a straight track does until the track turns), then refined by GNC (Geman-McClure)."""
        minima = search_fixes(a, rng, sig, self.dims, threshold=3.0)
        if not minima:
            if force:
                self._give_up(j, "no minimum of the range cost")
            return None
        best = minima[0]
        misfit = max(1.0, best.chi2 / max(best.dof, 1))
        sigma = float(np.sqrt(np.max(np.linalg.eigvalsh(best.P[: self.dims, : self.dims])) * misfit))
        gap = ambiguity(minima)
        bend = track_bend(a, self.dims)
        ambiguous = gap < self.opt.init_ambiguity_chi2 or bend < self.opt.init_min_bend
        if certain_only and gap < 10.0 * self.opt.init_ambiguity_chi2:
            return None
        if (ambiguous or sigma > limit) and not force:
            return None
        f = robust_fix(a, rng, sig, self.dims, kernel="gm", threshold=3.0, gnc=True, x0=best.x)
        x = f.x if f.ok and np.linalg.norm(f.x - best.x) < 10.0 * max(sigma, float(np.median(sig))) else best.x
        remark = f"; the next minimum fits {gap:.3g} (chi-square) worse, track bend {bend:.3g}"
        if ambiguous:
            other = minima[1].x if len(minima) > 1 else best.x
            remark = (f"; AMBIGUOUS: the track it is seen from is nearly straight (bend {bend:.3g}, needed "
                      f"{self.opt.init_min_bend:g})" if bend < self.opt.init_min_bend else
                      f"; AMBIGUOUS: a second minimum at ({', '.join(f'{v:.2f}' for v in other)}) m fits only "
                      f"{gap:.1f} (chi-square) worse (a mirror image about the track?)")
            log.warning(f"beacon {self.ids[j]}{remark}")
        return x, sigma, remark

    def _give_up(self, j: int, why: str) -> None:
        msg = f"beacon {self.ids[j]}: cannot be initialised ({why}); its ranges are not used"
        if msg not in self.notes:
            self.notes.append(msg)
            log.warning(msg)
