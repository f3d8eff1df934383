"""Ranges to beacons as a sensor block: known, uncertain and unknown beacons, offsets, scale factors, clocks.

Variables (GTSAM symbols)
-------------------------
``a(j)``  position of beacon ``j`` in the working frame [m] (3-D, or east/north for 2-D ranges), for
          beacons known with an uncertainty (prior) and unknown ones (range-only SLAM)
``q(0)``  range calibration ``[offsets [m]..., scale factors [-]...]``, per sensor or per beacon
``c(m)``  emission-time / receiver-clock term of TOA epoch ``m`` [m] (free at every epoch)

Factors
-------
- one linearised factor per range (:mod:`fgnav.sensors.ranges`: residual and Jacobians), a
  ``JacobianFactor`` in a ``LinearContainerFactor`` rebuilt by the outer loop with IRLS weights of the
  sensor's robust kernel (Huber, Cauchy, Tukey, Geman-McClure, optionally GNC-annealed:
  :mod:`fgnav.graph.robust`); it converges to the exact non-linear cost like Gauss-Newton.  Ranges
  stamped between keyframes (``timing: interpolate``) tie to both neighbours' poses and velocities,
  one factor per interval (:mod:`fgnav.graph.range_timing`);
- priors on uncertain beacons and on the calibration states (exactly linear, C++ ``PriorFactorVector``).

Initialisation (no random guessing)
-----------------------------------
Epochs with enough ranges to beacons of known position give snapshot fixes
(:func:`fgnav.multilateration.raim_fix`), offered to the initialisers through :meth:`fix`.  An
unknown beacon is initialised once the trajectory estimated so far sees it from positions that
determine it: closed-form multilateration (:func:`fgnav.multilateration.linear_fix`, whose covariance
reveals a mirror ambiguity as a near-singular system), refined by Huber-IRLS Gauss-Newton.  Until
then its ranges stay out of the initialisation windows.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import gtsam
import numpy as np
from gtsam.symbol_shorthand import V, X

from ..errors import ConfigError, InitialisationError
from ..sensors.ranges import RangeModel, TdoaModel
from .blocks import SensorBlock
from .keyframes import index_of
from .linear import linear_container, robust_weight
from .range_init import BeaconInitialisation
from .range_outputs import RangeOutputs
from .range_timing import RangeTimeline
from .robust import kernel_from_options

log = logging.getLogger("fgnav")


@dataclass(frozen=True)
class RangeKalmanView:
    """What the Kalman baselines use of the ranges (two-way ranges to beacons of known or uncertain
    position): the model, each range's beacon index, value ``z`` [m], variance ``var`` [m^2] and
    keyframe ``kf``; the beacons' positions ``b_w``, prior sigmas and status; the calibration layout
    (``off_col``/``scale_col``: the column of each beacon's offset and scale in the calibration vector,
    -1 for none; ``cal_sigma``) and its keys; the robust kernel."""

    model: object
    beacon: np.ndarray
    z: np.ndarray
    var: np.ndarray
    kf: np.ndarray
    dims: int
    b_w: np.ndarray
    prior_sigma: np.ndarray
    status: np.ndarray
    off_col: np.ndarray
    scale_col: np.ndarray
    cal_sigma: np.ndarray
    key_cal: int
    key_beacon: object
    robust: str

    @property
    def n_cal(self) -> int:
        return len(self.cal_sigma)


@dataclass(frozen=True)
class CalibrationLayout:
    """Columns of the range calibration vector ``q(0)``: offsets first, then scale factors.

    ``off_col`` / ``scale_col`` (per beacon): the column of its offset / scale, -1 for none; ``names``,
    ``kinds`` (``offset`` or ``scale``) and prior ``sigma`` (m, or relative for a scale) per column."""

    off_col: np.ndarray
    scale_col: np.ndarray
    names: list
    kinds: list
    sigma: np.ndarray
    notes: list


def calibration_layout(cfg, kind: str, ids: np.ndarray) -> CalibrationLayout:
    """The calibration states the ranges' ``offset`` and ``scale`` sections declare (per sensor or beacon)."""
    nb = len(ids)
    off_per, sc_per = cfg.offset.per, cfg.scale.per
    notes = []
    if kind == "tdoa" and off_per == "sensor":
        notes.append("a per-sensor range offset cancels in range differences (TDOA): not modelled")
        off_per = "none"
    off_col, scale_col = np.full(nb, -1), np.full(nb, -1)
    names, kinds, sig = [], [], []
    if off_per == "sensor":
        off_col[:] = 0
        names, kinds, sig = ["offset (sensor)"], ["offset"], [cfg.offset.sigma_m]
    elif off_per == "beacon":
        off_col = np.arange(nb)
        names, kinds, sig = [f"offset beacon {i}" for i in ids], ["offset"] * nb, [cfg.offset.sigma_m] * nb
    base = len(names)
    if sc_per == "sensor":
        scale_col[:] = base
        names, kinds, sig = names + ["scale (sensor)"], kinds + ["scale"], sig + [cfg.scale.sigma_ppm * 1e-6]
    elif sc_per == "beacon":
        scale_col = base + np.arange(nb)
        names = names + [f"scale beacon {i}" for i in ids]
        kinds, sig = kinds + ["scale"] * nb, sig + [cfg.scale.sigma_ppm * 1e-6] * nb
    return CalibrationLayout(off_col, scale_col, names, kinds, np.array(sig, float), notes)


class RangeBlock(BeaconInitialisation, RangeOutputs, SensorBlock):
    """Range, TOA or TDOA measurements to beacons.

    Parameters
    ----------
    rec : Recording
        ``rec.streams["ranges"]`` is a :class:`fgnav.io.ranges.RangeStream`.
    options : RunOptions
        ``options.ranging.ranges`` holds the kernel and the initialisation settings.
    """

    name = "ranges"
    CHR_BEACON, CHR_CAL, CHR_CLOCK = "a", "q", "c"

    def __init__(self, rec, options):
        st = rec.streams["ranges"]
        t0, t1 = rec.t_start_s, rec.t_end_s
        keep = (st.t_s >= t0) & (st.t_s <= t1)
        self.notes: list[str] = []
        if not keep.all():
            self.notes.append(f"{int((~keep).sum())} range(s) outside the recording's time span ignored")
            st = st.select(keep)
        if len(st) == 0:
            raise InitialisationError("no range measurement inside the recording's time span")
        self.stream = st
        self.opt = options.ranging.ranges
        self.cfg = st.config
        self.kind = self.cfg.measurement
        self.dims = int(self.cfg.dimensions)
        beacons = list(st.beacons)
        if self.opt.beacons == "unknown":
            beacons = [replace(b, status="unknown", enu_m=None, geodetic=None, sigma_enu_m=None) for b in beacons]
        self.beacons = beacons
        self.ids = np.array([b.id for b in beacons], dtype=np.int64)
        self.model = RangeModel(np.asarray(st.lever_b, float), self.dims)
        self.tdoa = TdoaModel(self.model)
        nb = len(beacons)
        self.b_w = np.full((nb, 3), np.nan)
        self.prior_sigma = np.full((nb, 3), np.nan)
        for j, b in enumerate(beacons):
            pos = b.position_w(rec.frame)
            if pos is not None:
                self.b_w[j] = pos
            if b.sigma_enu_m is not None:
                # ENU sigmas at the beacon; the working frame's axes are ENU at the origin (a local area)
                self.prior_sigma[j] = b.sigma_enu_m
        if self.dims == 2:
            self.b_w[:, 2] = np.where(np.isfinite(self.b_w[:, 2]), 0.0, np.nan)
        self.status = np.array([b.status for b in beacons])
        self.has_var = self.status != "known"
        self.ready = self.status != "unknown"
        self.init_sigma = np.full(nb, np.nan)
        unc = self.status == "uncertain"
        self.init_sigma[unc] = np.max(self.prior_sigma[unc], axis=1)
        lay = calibration_layout(self.cfg, self.kind, self.ids)
        self.notes += lay.notes
        self.off_col, self.scale_col, self.cal_names, self.cal_kinds = lay.off_col, lay.scale_col, lay.names, lay.kinds
        self.cal_sigma, self.n_cal = lay.sigma, len(lay.names)
        self.epoch_t, self.epoch_of = np.unique(st.t_s, return_inverse=True)
        self.timeline = RangeTimeline(st.t_s, self.epoch_t, self.epoch_of, self.opt.timing, self.opt.keyframe_interval_s)
        if self.timeline.note:
            self.notes.append(self.timeline.note)
        self.weights = np.ones(len(st))
        self.kernel = kernel_from_options(self.opt)
        self.frame = rec.frame
        self._i1_seen = -1

    # ------------------------------------------------------------------ layout
    def kalman_view(self) -> RangeKalmanView:
        """The ranges for the Kalman baselines (:mod:`fgnav.kalman.aiding`).

        Raises
        ------
        ConfigError
            For what the filter has no update for: TOA / TDOA (a clock term per epoch, differences to a
            reference beacon), beacons of unknown position (initialised by multilateration in the graph).
        """
        if self.kind != "range":
            raise ConfigError(f"ranges: {self.kind.upper()} measurements (a clock term per epoch"
                              f"{'' if self.kind == 'toa' else ', differences to a reference beacon'}) have no Kalman update; "
                              "only two-way ranges ('range') do")
        if self.timeline.interpolated:
            raise ConfigError("ranges at their own time stamps (ranging.ranges.timing: interpolate, or auto with range "
                              "epochs denser than ranging.ranges.keyframe_interval_s) have no Kalman update; set "
                              "ranging.ranges.timing: keyframe for the Kalman baselines (docs/ranges.md#ranges-at-their-own-time-stamps)")
        unknown = self.ids[self.status == "unknown"]
        if len(unknown):
            raise ConfigError(f"ranges: beacon(s) {', '.join(str(int(i)) for i in unknown)} of unknown position (range-only "
                              "SLAM, initialised by multilateration in the graph) have no Kalman update; give their positions "
                              "(known or uncertain) in the ranges file")
        st = self.stream
        return RangeKalmanView(self.model, st.beacon, st.range_m, st.sigma_m**2, self.timeline.kf, self.dims, self.b_w,
                               self.prior_sigma, self.status, self.off_col, self.scale_col, self.cal_sigma,
                               self.key_cal, self.key_beacon, self.kernel.kind)

    # ------------------------------------------------------------------ keys
    def key_beacon(self, j: int) -> int:
        return gtsam.symbol(self.CHR_BEACON, int(j))

    @property
    def key_cal(self) -> int:
        return gtsam.symbol(self.CHR_CAL, 0)

    def key_clock(self, m: int) -> int:
        return gtsam.symbol(self.CHR_CLOCK, int(m))

    def key_kinds(self) -> dict[str, str]:
        return {self.CHR_BEACON: "beacon position", self.CHR_CAL: "range calibration", self.CHR_CLOCK: "range clock term"}

    def key_getters(self) -> dict[str, str]:
        return {self.CHR_BEACON: "atVector", self.CHR_CAL: "atVector", self.CHR_CLOCK: "atVector"}

    def key_time(self, char: str, index: int) -> float | None:
        if char == self.CHR_CLOCK:
            return float(self.epoch_t[index])
        if char == self.CHR_BEACON:
            rows = np.flatnonzero((self.stream.beacon == index) | (self.stream.ref == index))
            return float(self.stream.t_s[rows[0]]) if len(rows) else None
        return None

    # ------------------------------------------------------------------ setup
    def attach(self, ctx) -> None:
        super().attach(ctx)
        self.timeline.assign(np.asarray(ctx.t_kf, float))
        if not self.timeline.interpolated:
            index_of(ctx.t_kf, self.epoch_t)  # every epoch is a keyframe (raises otherwise)
        if self.kernel.gnc:
            need = self.kernel.max_steps() + 4
            if ctx.opt.solver.max_outer_iterations < need:
                self.notes.append(f"GNC on ranges: solver.max_outer_iterations raised from "
                                  f"{ctx.opt.solver.max_outer_iterations} to {need}")
                ctx.opt.solver.max_outer_iterations = need
        self._fixes = self._snapshot_fixes()

    # ------------------------------------------------------------------ geometry helpers
    def _antenna_rows(self, values, rows: np.ndarray) -> np.ndarray:
        R, p, _, _ = self.timeline.poses_at(values, rows)
        return self.model.antenna_w(R, p)

    def required_epochs(self) -> np.ndarray:
        return self.timeline.required_epochs()

    def _interval_factors(self, values, rows: np.ndarray, e: dict) -> list:
        """One factor per keyframe interval holding its interpolated ranges (rows stacked).

        ``e`` is :meth:`evaluate` of ``rows``; its ``mid`` rows are the interpolated ones, ``J_xi`` ...
        ``J_vj`` their backbone Jacobians; :meth:`_other_blocks` adds beacons, calibration and clock.
        """
        st = self.stream
        sub = np.flatnonzero(e["mid"])
        out = []
        for i, grp in self.timeline.intervals(rows[sub]):
            keys = [X(i), V(i), X(i + 1), V(i + 1)]
            n_all = sub[grp]
            g = np.sqrt(self.weights[rows[n_all]]) / st.sigma_m[rows[n_all]]
            blocks = {key: e[name][grp] * g[:, None]
                      for key, name in ((X(i), "J_xi"), (V(i), "J_vi"), (X(i + 1), "J_xj"), (V(i + 1), "J_vj"))}
            for r, n in enumerate(n_all):
                for key, blk in self._other_blocks(e, rows, n, g[r]):
                    if key not in blocks:
                        keys.append(key)
                        blocks[key] = np.zeros((len(grp), blk.shape[1]))
                    blocks[key][r] += blk[0]
            out.append(linear_container(keys, [blocks[k] for k in keys], e["r"][n_all] * g, values))
        return out

    def _other_blocks(self, e: dict, rows: np.ndarray, n: int, g: float) -> list:
        """``(key, whitened 1 x d block)`` of row ``n`` of ``evaluate(rows)`` beyond the vehicle's states:
        beacons with a variable, the calibration, the TOA clock."""
        st = self.stream
        k = rows[n]
        pairs = []
        j1 = int(st.beacon[k])
        if self.has_var[j1]:
            pairs.append((self.key_beacon(j1), e["J_b1"][n][None, :] * g))
        if self.kind == "tdoa" and self.has_var[int(st.ref[k])]:
            pairs.append((self.key_beacon(int(st.ref[k])), e["J_b2"][n][None, :] * g))
        if self.n_cal and np.any(e["J_cal"][n] != 0):
            pairs.append((self.key_cal, e["J_cal"][n][None, :] * g))
        if self.kind == "toa":
            pairs.append((self.key_clock(int(self.epoch_of[k])), np.array([[g]])))
        return pairs

    def _beacon_w(self, values, j: np.ndarray) -> np.ndarray:
        """Current beacon positions (working frame, 3-D) for beacon indices ``j``."""
        out = self.b_w[j].copy()
        for n, jj in enumerate(j):
            if self.has_var[jj] and self.ready[jj] and values.exists(self.key_beacon(jj)):
                out[n] = 0.0  # 2-D: the height plays no part
                out[n, : self.dims] = values.atVector(self.key_beacon(jj))
        return out

    def _calibration(self, values) -> np.ndarray:
        if self.n_cal and values.exists(self.key_cal):
            return values.atVector(self.key_cal)
        return np.zeros(self.n_cal)

    def usable(self) -> np.ndarray:
        """Measurements whose beacon (and reference beacon) has a position (known or initialised)."""
        ok = self.ready[self.stream.beacon]
        if self.kind == "tdoa":
            ok &= self.ready[self.stream.ref]
        return ok

    def rows(self, i0: int, i1: int) -> np.ndarray:
        """Usable measurements whose keyframe (both keyframes, when interpolated) lies in ``[i0, i1]``."""
        return np.flatnonzero(self.usable() & (self.timeline.kf >= i0) & (self.timeline.kf2 <= i1))

    def evaluate(self, values, rows: np.ndarray) -> dict:
        """Residuals [m] (predicted minus measured) and Jacobians at ``values`` for measurements ``rows``.

        Returns a dict with ``r`` (N,), ``J_x`` (N,6) w.r.t. the pose ``[dtheta, dp]`` at the stamp, ``J_b1``,
        ``J_b2`` (N,dims) w.r.t. the beacon and the reference beacon, ``J_cal`` (N,n_cal), ``J_clock``
        (N,) and ``pred`` (N,) [m]; ``mid`` (N,) marks the ranges between keyframes, for which
        ``J_xi``, ``J_vi``, ``J_xj``, ``J_vj`` (rows of ``mid``) are the Jacobians w.r.t. the two
        keyframes' poses and velocities.
        """
        st = self.stream
        R, p, mid, J_int = self.timeline.poses_at(values, rows)
        j1 = st.beacon[rows]
        b1 = self._beacon_w(values, j1)
        cal = self._calibration(values)
        n = len(rows)
        off = np.zeros(n)
        oc1 = self.off_col[j1]
        off[oc1 >= 0] = cal[oc1[oc1 >= 0]]
        sc = np.zeros(n)
        scol = self.scale_col[j1]
        sc[scol >= 0] = cal[scol[scol >= 0]]
        J_cal = np.zeros((n, self.n_cal))
        z = st.range_m[rows]
        if self.kind == "tdoa":
            j2 = st.ref[rows]
            b2 = self._beacon_w(values, j2)
            oc2 = self.off_col[j2]
            off2 = np.zeros(n)
            off2[oc2 >= 0] = cal[oc2[oc2 >= 0]]
            r = self.tdoa.residual(R, p, b1, b2, z, off, off2, sc)
            J = self.tdoa.jacobians(R, p, b1, b2, sc)
            Jb1, Jb2, Jsc = J["beacon1"], J["beacon2"], J["scale"]
            for k in range(n):
                if oc1[k] >= 0:
                    J_cal[k, oc1[k]] += 1.0
                if oc2[k] >= 0:
                    J_cal[k, oc2[k]] -= 1.0
            clock = np.zeros(n)
        else:
            clock = np.zeros(n)
            if self.kind == "toa":
                m = self.epoch_of[rows]
                clock = np.array([values.atVector(self.key_clock(int(mm)))[0] if values.exists(self.key_clock(int(mm)))
                                  else 0.0 for mm in m])
            r = self.model.residual(R, p, b1, z, off, sc, clock)
            J = self.model.jacobians(R, p, b1, sc)
            Jb1, Jb2, Jsc = J["beacon"], None, J["scale"]
            J_cal[oc1 >= 0, oc1[oc1 >= 0]] = 1.0
        J_cal[scol >= 0, scol[scol >= 0]] = Jsc[scol >= 0]
        out = {"r": r, "pred": r + z, "J_x": np.hstack([J["rot"], J["pos"]]), "J_b1": Jb1[:, : self.dims],
               "J_b2": None if Jb2 is None else Jb2[:, : self.dims], "J_cal": J_cal,
               "J_clock": np.ones(n) if self.kind == "toa" else None, "mid": mid}
        if J_int is not None:
            ch = RangeTimeline.chain(out["J_x"][mid], R[mid], J_int)
            out.update(J_xi=ch["x_i"], J_vi=ch["v_i"], J_xj=ch["x_j"], J_vj=ch["v_j"])
        return out

    # ------------------------------------------------------------------ snapshot fixes

    # ------------------------------------------------------------------ initial values
    def insert_initial(self, values, i0: int, i1: int) -> None:
        self._i1_seen = max(self._i1_seen, i1)
        if self.n_cal and not values.exists(self.key_cal):
            values.insert(self.key_cal, np.zeros(self.n_cal))
        for j in np.flatnonzero(self.status == "uncertain"):
            if not values.exists(self.key_beacon(j)):
                values.insert(self.key_beacon(j), self.b_w[j, : self.dims].copy())
        last = i1 >= self.ctx.K - 1
        self._init_beacons(values, i1, force=last)
        if self.kind == "toa":
            self._insert_clocks(values, i1)

    def _insert_clocks(self, values, i1: int) -> None:
        st = self.stream
        rows = np.flatnonzero(self.usable() & (self.timeline.kf2 <= i1))
        if not len(rows):
            return
        m_all = self.epoch_of[rows]
        new = np.array([not values.exists(self.key_clock(int(m))) for m in m_all])
        rows, m_all = rows[new], m_all[new]
        if not len(rows):
            return
        have = self.timeline.have_states(values, rows)
        est = np.zeros(len(rows))
        if have.any():
            a = self._antenna_rows(values, rows[have])
            rho, _ = self.model.geometry(np.broadcast_to(np.eye(3), (int(have.sum()), 3, 3)), a,
                                         self._beacon_w(values, st.beacon[rows[have]]))
            est[have] = st.range_m[rows[have]] - rho
        for m in np.unique(m_all):
            sel = m_all == m
            values.insert(self.key_clock(int(m)), np.array([float(np.median(est[sel]))]))

    # ------------------------------------------------------------------ factors
    def static_factors(self, i0: int, i1: int, first_window: bool) -> list:
        if not first_window:
            return []
        out = []
        for j in np.flatnonzero(self.status == "uncertain"):
            out.append(gtsam.PriorFactorVector(self.key_beacon(j), self.b_w[j, : self.dims].copy(),
                                               gtsam.noiseModel.Diagonal.Sigmas(self.prior_sigma[j, : self.dims])))
        if self.n_cal:
            out.append(gtsam.PriorFactorVector(self.key_cal, np.zeros(self.n_cal), gtsam.noiseModel.Diagonal.Sigmas(self.cal_sigma)))
        return out

    def window_priors(self, values, i0: int, i1: int) -> list:
        rows = self.rows(i0, i1)
        if not len(rows):
            return []
        st = self.stream
        js = np.unique(np.concatenate([st.beacon[rows], st.ref[rows][st.ref[rows] >= 0]]))
        out = []
        for j in js:
            if self.has_var[j] and values.exists(self.key_beacon(j)):
                sig = self.prior_sigma[j, : self.dims] if self.status[j] == "uncertain" else np.full(self.dims, self.init_sigma[j])
                out.append(gtsam.PriorFactorVector(self.key_beacon(j), values.atVector(self.key_beacon(j)),
                                                   gtsam.noiseModel.Diagonal.Sigmas(sig)))
        if self.n_cal and values.exists(self.key_cal):
            out.append(gtsam.PriorFactorVector(self.key_cal, values.atVector(self.key_cal),
                                               gtsam.noiseModel.Diagonal.Sigmas(self.cal_sigma)))
        return out

    def linearized_factors(self, values, i0: int, i1: int) -> list:
        rows = self.rows(i0, i1)
        if not len(rows):
            return []
        e = self.evaluate(values, rows)
        mid = e["mid"]
        out = self._interval_factors(values, rows, e) if mid.any() else []
        for n in np.flatnonzero(~mid):
            k = rows[n]
            g = np.sqrt(self.weights[k]) / self.stream.sigma_m[k]
            keys = [X(int(self.timeline.kf[k]))]
            blocks = [e["J_x"][n][None, :] * g]
            pairs = self._other_blocks(e, rows, n, g)
            keys += [p[0] for p in pairs]
            blocks += [p[1] for p in pairs]
            out.append(linear_container(keys, blocks, np.array([e["r"][n] * g]), values))
        return out

    # ------------------------------------------------------------------ robust weights and the outer loop
    def _all_rows(self, values) -> np.ndarray:
        rows = np.flatnonzero(self.usable())
        if not len(rows):
            return rows
        return rows[self.timeline.have_states(values, rows)]

    def update_weights(self, values) -> float:
        rows = self._all_rows(values)
        if not len(rows):
            return 0.0
        e = self.evaluate(values, rows)
        d = np.abs(e["r"]) / self.stream.sigma_m[rows]
        w = self.kernel.weights(d)
        change = float(np.max(np.abs(w - self.weights[rows])))
        self.weights[rows] = w
        return max(change, 1.0) if self.kernel.annealing else change

    def init_weights(self, values, i0: int, i1: int) -> float:
        """Huber weights (convex, whatever the final kernel) for the ranges of an initialisation window."""
        rows = self.rows(i0, i1)
        if not len(rows) or self.kernel.kind == "none":
            return 0.0
        e = self.evaluate(values, rows)
        d = np.abs(e["r"]) / self.stream.sigma_m[rows]
        w = robust_weight(d, "huber", self.kernel.threshold)
        change = float(np.max(np.abs(w - self.weights[rows])))
        self.weights[rows] = w
        return change

    def linearization_point(self, values) -> np.ndarray | None:
        """Antenna positions at the range epochs and the estimated beacons, in range sigmas."""
        rows = self._all_rows(values)
        if not len(rows):
            return None
        a = self._antenna_rows(values, rows)
        js = [j for j in np.flatnonzero(self.has_var & self.ready) if values.exists(self.key_beacon(j))]
        b = self._beacon_w(values, np.array(js, dtype=int)) if js else np.zeros((0, 3))
        b = np.nan_to_num(b)
        return np.vstack([a, b]) / float(np.min(self.stream.sigma_m))

    # ------------------------------------------------------------------ outputs
    def factor_counts(self) -> dict[str, int]:
        n = int(self.usable().sum())
        return {f"range_{self.kind}": n, "range_priors": int((self.status == "uncertain").sum()) + (1 if self.n_cal else 0)}






