"""The range block's initialisation without random guessing: snapshot fixes from beacons of known
position, and unknown beacons initialised once the trajectory so far determines them (a part of
:class:`fgnav.graph.range_block.RangeBlock`)."""
from __future__ import annotations

import logging

import numpy as np

from ..multilateration import fix_sigma, least_squares_fix, linear_fix, raim_fix, robust_fix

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
        order = np.argsort(self.fix_of, kind="stable")
        bounds = np.searchsorted(self.fix_of[order], np.arange(len(self.fix_kf) + 1))
        for m in range(len(self.fix_kf)):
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
                out[int(self.fix_kf[m])] = a
        return out

    def fix(self, i: int, R_wb: np.ndarray):
        a = self._fixes.get(int(i))
        if a is None:
            return None, None
        p = a - R_wb @ self.model.lever_b
        if self.dims == 2:
            p[2] = 0.0
        return p, None

    def _init_beacon(self, values, j: int, i1: int, force: bool) -> None:
        """Initialise unknown beacon ``j`` by multilateration from the keyframes estimated so far."""
        st = self.stream
        sel = np.flatnonzero(((st.beacon == j) | (st.ref == j)) & (self.kf2 <= i1))
        sel = sel[self._have_states(values, sel)]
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
        if len(rng) < self.dims + 2 or np.any(rng <= 0):
            if force:
                self._give_up(j, "not enough usable ranges")
            return
        lin = linear_fix(a, rng, sig, self.dims)
        if not lin.ok:
            if force:
                self._give_up(j, lin.reason)
            return
        f = robust_fix(a, rng, sig, self.dims, kernel="huber", threshold=3.0, gnc=False)
        if not f.ok:
            if force:
                self._give_up(j, f.reason)
            return
        scale = max(1.0, f.chi2 / max(f.dof, 1))
        sigma = float(np.sqrt(np.max(np.linalg.eigvalsh(lin.P[: self.dims, : self.dims])) * scale))
        limit = self.opt.init_max_sigma * float(np.median(sig))
        if sigma > limit and not force:
            return
        values.insert(self.key_beacon(j), np.asarray(f.x[: self.dims], float))
        self.ready[j] = True
        self.init_sigma[j] = max(sigma, float(np.median(sig)))
        msg = (f"beacon {self.ids[j]}: initialised by multilateration from {len(rng)} ranges at "
               f"t <= {float(self.ctx.t_kf[i1]):.1f} s (predicted 1-sigma {sigma:.3g} m)")
        if sigma > limit:
            msg += f"; the geometry is weak (limit {limit:.3g} m): its position may be ambiguous"
        self.notes.append(msg)
        log.info(msg)

    def _give_up(self, j: int, why: str) -> None:
        msg = f"beacon {self.ids[j]}: cannot be initialised ({why}); its ranges are not used"
        if msg not in self.notes:
            self.notes.append(msg)
            log.warning(msg)
