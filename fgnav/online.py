"""Online mode: the same graph as the offline smoother, built and solved as the data arrive.

    nav = OnlineNavigator(config, frame, run_options, sink=MemorySink(frame))
    nav.push_imu(t_s, gyro_b, accel_b)           # body frame (FLU), SI; one sample or an array of them
    nav.push_gnss(gnss_chunk)                    # a GnssStream of one or more epochs
    nav.push("odometer", odometer_chunk)         # any other stream, in its reader's stream type
    est = nav.keyframe_estimate()                # newest keyframe, with covariance
    now = nav.propagated()                       # IMU-rate state at the newest IMU sample, with covariance
    nav.close()

or, for a recorded dataset, :func:`replay` / :func:`run_online` (``fgnav run DATASET --mode online``).

How it works (details in ``docs/online.md``):

- **Stream buffer.**  Each stream arrives in time order; the streams may be interleaved with a delay of
  up to ``online.max_delay_s``: a keyframe is made only once every aiding stream has delivered beyond
  it, or the IMU is ``max_delay_s`` ahead of it.  A measurement arriving later than that is dropped
  and counted (it can no longer be a keyframe).
- **Start-up.**  The first stretch of data (until the alignment can find a heading) is solved by the
  batch smoother (:func:`fgnav.graph.initial.WindowedInitializer` and batch LM) and loaded into the
  fixed-lag smoother, which marginalises all but the recent states.
- **Keyframes** are placed causally (:class:`fgnav.graph.streaming.CausalKeyframes`); the backbone
  factors (``ImuFactor`` between keyframes, bias process between bias nodes) are built as each
  keyframe arrives with :mod:`fgnav.graph.problem`'s own functions; the sensor blocks are the batch
  blocks run over a short window of the stream (:class:`fgnav.graph.streaming.BlockWindow`).
- **Fixed-lag smoother** (:mod:`fgnav.solvers.fixed_lag`): iSAM2 (QR) with marginalisation of
  keyframes older than ``lag_s`` (kept longer when a block's decisions are delayed, e.g. stop
  detection, and back to each aiding stream's last measurement, up to ``hold_s``, so chained states
  such as a receiver bias link across gaps).
- **Robust weights** are recomputed from post-fit residuals (IRLS over the linearised factors of the
  last ``relinearize_horizon_s``, as the batch outer loop does) when a new factor ends up far from the
  new estimate and every few updates; a factor whose weight or linearisation moved is replaced.
- **Outputs**: the estimate of each keyframe ``lag_s`` after it (``trajectory.csv``: the causal
  solution), right after its own update (``trajectory_filtered.csv``), bias nodes, sensor tables,
  per-update latency.
- **Failures** (an indeterminate system, a marginalisation that cannot be done, an IMU gap, a clock
  jump) are logged with the variable, its time and the aiding streams missing around it; the smoother
  is re-anchored on the last good marginals (or re-started) and the run goes on.
"""
from __future__ import annotations

import logging
import re
import time
from collections import deque
from dataclasses import dataclass, field

import gtsam
import numpy as np
import psutil
from gtsam.symbol_shorthand import B, M, V, X

from .alignment import align, nav_state
from .config import DatasetConfig
from .earth import LocalFrame
from .errors import ConfigError, FgnavError
from .graph.initial import WindowedInitializer, chain_attitude
from .graph.problem import MAX_IMU_GAP_S, Problem, bias_process_factor, build_blocks
from .graph.streaming import (
    BACKBONE_CHARS,
    AidingBuffer,
    BlockKeys,
    BlockWindow,
    CausalKeyframes,
    ImuBuffer,
    bias_node,
    getter_of,
    select_epochs,
    window_problem,
)
from .io.stream_outputs import MemorySink
from .options import RunOptions
from .recording import GnssStream, Recording
from .sensors.imu import ImuModel
from .solvers.batch import _linearization_change, levenberg_marquardt
from .solvers.fixed_lag import FixedLagSmoother, MarginalisationError, isam2_params
from .solvers.marginals import QrMarginals

log = logging.getLogger("fgnav")

M0 = M(0)
_SYMBOL_RE = re.compile(r"Symbol:\s*([A-Za-z])(\d+)")
_KINDS = {"x": "pose", "v": "velocity", "b": "IMU bias", "m": "IMU turn-on bias"}
#: how far back the blocks that classify new aiding epochs may look for a stream's previous epoch [s]
_CLASSIFY_CONTEXT_S = 2.0


# ------------------------------------------------------------------ records

@dataclass
class KeyframeRecord:
    """A keyframe estimate as the online mode had it at stream time ``available_s``.

    ``R_wb``, ``p_w``, ``v_w`` in the working frame; ``P_pose`` (6x6, GTSAM ``Pose3`` tangent:
    rotation then translation, body axes) and ``P_vel`` (3x3, ``w``), or None.
    """

    t_s: float
    R_wb: np.ndarray
    p_w: np.ndarray
    v_w: np.ndarray
    P_pose: np.ndarray | None
    P_vel: np.ndarray | None
    available_s: float
    bias: np.ndarray | None = None  #: IMU bias in use [accel m/s^2, gyro rad/s]


@dataclass
class BiasRecord:
    """An IMU bias node ([accel m/s^2, gyro rad/s], body) with covariance, at stream time ``available_s``."""

    t_s: float
    bias: np.ndarray
    P: np.ndarray | None
    available_s: float


@dataclass
class NavEstimate:
    """A navigation state with its covariance ``P`` (9x9 over ``[rotation, position, velocity]``: rotation
    and position in GTSAM's ``Pose3`` tangent space, body axes; velocity in ``w``)."""

    t_s: float
    R_wb: np.ndarray
    p_w: np.ndarray
    v_w: np.ndarray
    P: np.ndarray | None
    bias: np.ndarray


@dataclass
class _Kf:
    g: int  #: global keyframe index (the symbol index of X and V)
    t: float


@dataclass
class _Anchor:
    """The newest good state and its marginal sigmas: what a re-anchored smoother starts from."""

    kf: _Kf
    node: int
    values: gtsam.Values
    sigmas: dict  #: key -> marginal 1-sigma in its tangent space
    times: dict  #: key -> time (None: untimed)
    getters: dict  #: key -> Values accessor


@dataclass
class OnlineStats:
    """Counters of an online run (written to ``summary.json``)."""

    updates: int = 0
    late_dropped: dict = field(default_factory=dict)
    rejected: dict = field(default_factory=dict)
    recoveries: list = field(default_factory=list)
    restarts: int = 0
    irls_replacements: int = 0
    dropped_factors: int = 0
    window_skips: dict = field(default_factory=dict)
    init_attempts: int = 0
    init_wall_s: float = 0.0
    startups: list = field(default_factory=list)


def check_online_options(options: RunOptions) -> RunOptions:
    """Raise :class:`ConfigError` for settings the online mode cannot run with."""
    k = options.keyframes
    if k.max_interval_s + k.min_interval_s > k.bias_interval_s:
        raise ConfigError(
            f"online mode needs keyframes.max_interval_s + min_interval_s ({k.max_interval_s + k.min_interval_s:g} s) "
            f"no longer than keyframes.bias_interval_s ({k.bias_interval_s:g} s)")
    return options


class OnlineNavigator:
    """Streaming navigation: push measurements, read estimates (see the module documentation).

    Parameters
    ----------
    config : DatasetConfig
        What the sensors are (the ``dataset.yaml`` of the stream).
    frame : LocalFrame
        Working frame.
    options : RunOptions
        Run options; ``options.online`` holds the online settings.
    sink : FolderSink or MemorySink, optional
        Where estimates go as they become available (default: a :class:`MemorySink`).
    streams : iterable of str
        Keys of the aiding streams beyond GNSS that will be pushed (``Recording.streams`` keys).
    """

    def __init__(self, config: DatasetConfig, frame: LocalFrame, options: RunOptions, sink=None, streams=()):
        self.cfg = config
        self.frame = frame
        self.opt = check_online_options(options)
        #: what the online mode does differently from the offline one with these options
        self.notes: list[str] = []
        if self.opt.aiding.odometer.distance_window_m > 0 and config.odometer is not None:
            # a distance window ties two states a kilometre apart (a minute or more): the online
            # smoother has long marginalised the first when the second arrives
            self.notes.append(
                f"odometer.distance_window_m = {self.opt.aiding.odometer.distance_window_m:g} m is not used online (a window's "
                "ends are further apart than the smoother keeps states); the odometer enters as speed at keyframes")
            log.warning("online: %s", self.notes[-1])
            self.opt = self.opt.model_copy(deep=True)
            self.opt.aiding.odometer.distance_window_m = 0.0
        self.oo = self.opt.online
        self.sink = sink if sink is not None else MemorySink(frame)
        self.imu_model = ImuModel(config.imu.noise, frame)
        self.bias_proc = self.imu_model.bias
        self.use_M = bool(self.bias_proc.is_gauss_markov.any())
        self.policy = CausalKeyframes(self.opt.keyframes.max_interval_s, self.opt.keyframes.min_interval_s)
        self._view_opt = self.opt.model_copy(deep=True)
        self._view_opt.gnss.outages = []  # withheld at the source (the replay never pushes them)
        self._view_opt.progress = False
        self.stats = OnlineStats()
        self.imu = ImuBuffer()
        self.aiding: dict[str, AidingBuffer] = {}
        if config.gnss is not None:
            self.aiding["gnss"] = AidingBuffer("gnss")
        for name in streams:
            self.aiding[name] = AidingBuffer(name)
        self._imu_dt0 = 1.0 / config.imu.rate_hz
        self._delay_of: dict[str, float] = {}
        #: aiding stream -> [epochs classified, of them keyframes, of them no other stream's epoch]
        self._stream_counts: dict[str, list] = {}
        self._block_dims: dict[str, int] = {}  # block variable symbol -> tangent dimension
        self._t_released = -np.inf
        self._retry_start_at = -np.inf
        self.alignment: dict = {}
        self.latency = LatencyHistogram()  # until the estimate is published
        self.work = LatencyHistogram()  # the whole update
        self._n_prop = 0
        self._closed = False
        self._reset_solver_state()

    def _reset_solver_state(self) -> None:
        self.phase = "init"
        self.kfs: deque[_Kf] = deque()
        self.smoother: FixedLagSmoother | None = None
        self.estimate = gtsam.Values()
        self.block_keys = BlockKeys()
        self.key_time: dict[int, float | None] = {}  # every variable in the smoother -> its time
        #: timed block variable -> time of the newest factor on it (a calibration node spans many
        #: keyframes: it is marginalised with the last keyframe it touches, as a bias node is)
        self._last_use: dict[int, float] = {}
        self._startup_blocks: list = []
        self.node_t: dict[int, float] = {}  # bias node -> its start time (first keyframe of the node)
        self.t_origin = 0.0
        self._due: dict[str, float] = {}
        self._lin_records: dict[tuple, tuple] = {}  # factor signature -> (smoother index, factor)
        self._required: set = set()
        self._classified_to = -np.inf
        self._pending_lag: deque[_Kf] = deque()
        self._emitted_bias: set = set()
        self._table_emitted: dict[str, float] = {}
        self._tables_to = -np.inf
        self._newest = None
        self._newest_joint = None
        self._anchor: _Anchor | None = None
        self._anchor_sig: dict = {}
        self._tail = None
        self._tail_t = -np.inf
        self._g_last = None
        self._fail_streak = 0
        self._contributors: list = []  # blocks that added factors to the current update
        self._exclude: set = set()  # blocks left out of the current attempt
        self._quarantine: dict = self.__dict__.get("_quarantine", {})  # block -> left out until [s]
        self._offences: set = self.__dict__.get("_offences", set())
        self._disabled: set = self.__dict__.get("_disabled", set())
        self._busy = False  # this update added aiding factors
        self._chores = None  # what the update does after its estimate is published (_do_chores)
        self._irls_pending = None  # a periodic re-weighting planned, its replacements not yet made
        self._fresh_window = False
        self._full_due = True
        self._window_t = -np.inf  # keyframe time of the last block window
        self._gravity = None  # (p0, g0, J) of the gravity model around the last exact evaluation
        self._last_window: BlockWindow | None = None
        self._g_next = 0
        self._t_init_attempt = -np.inf

    # ================================================================== pushing
    def push_imu(self, t_s, gyro_radps, accel_mps2, dt_s=None) -> None:
        """IMU sample(s) in the body frame: mean angular rate [rad/s] and specific force [m/s^2] over
        ``(t_s - dt_s, t_s]`` (``dt_s`` defaults to the time since the previous sample)."""
        t = np.atleast_1d(np.asarray(t_s, float))
        w = np.asarray(gyro_radps, float).reshape(len(t), 3)
        f = np.asarray(accel_mps2, float).reshape(len(t), 3)
        dt = None if dt_s is None else np.broadcast_to(np.asarray(dt_s, float), t.shape).copy()
        ok = np.isfinite(t) & np.isfinite(w).all(axis=1) & np.isfinite(f).all(axis=1)
        if dt is not None:
            ok &= np.isfinite(dt) & (dt > 0)
        if not ok.all():
            self._reject("imu", int((~ok).sum()), "non-finite values")
            t, w, f = t[ok], w[ok], f[ok]
            dt = None if dt is None else dt[ok]
        if len(t) == 0:
            return
        if t[0] < self.imu.t_last - self.oo.clock_reset_s:
            self._clock_reset(float(t[0]), self.imu.t_last)
        t_prev = self.imu.t_last
        running = np.maximum.accumulate(np.concatenate([[t_prev], t]))[:-1]
        order = t > running
        if not order.all():
            self._reject("imu", int((~order).sum()), "time not increasing")
            t, w, f = t[order], w[order], f[order]
            dt = None if dt is None else dt[order]
            if len(t) == 0:
                return
        if dt is None:
            dt = np.diff(np.concatenate([[t_prev], t]))
            if not np.isfinite(t_prev):
                dt[0] = self._imu_dt0
        self.imu.append(t, dt, w, f)
        if self.phase == "run":
            self._extend_tail(t, dt, w, f)
        self._advance()

    def push_gnss(self, chunk: GnssStream) -> None:
        """GNSS epoch(s) (a :class:`~fgnav.recording.GnssStream` of one or more epochs)."""
        self.push("gnss", chunk)

    def push(self, name: str, chunk) -> None:
        """Epoch(s) of an aiding stream, as a stream object of its reader's type (with a ``t_s`` array)."""
        buf = self.aiding.get(name)
        if buf is None:
            raise FgnavError(f"stream {name!r} was not declared: known streams are {sorted(self.aiding)}")
        t = np.asarray(chunk.t_s, float)
        good = np.isfinite(t)
        if name == "gnss":
            good &= np.isfinite(chunk.lat_deg) & np.isfinite(chunk.lon_deg) & np.isfinite(chunk.h_m)
            good &= np.isfinite(chunk.sigma_enu_m).all(axis=1) & (chunk.sigma_enu_m > 0).all(axis=1)
        running = np.maximum.accumulate(np.concatenate([[buf.t_last], np.where(np.isfinite(t), t, -np.inf)]))[:-1]
        good &= t > running
        if not good.all():
            self._reject(name, int((~good).sum()), "non-finite value, non-positive sigma or time not increasing")
            chunk, t = select_epochs(chunk, good), t[good]
        if len(t) == 0:
            return
        # late: the stream was already released beyond it (keyframes and keyframe decisions were made)
        released = max(self._t_released, self._classified_to) if self.phase == "run" else self._t_released
        late = t <= released
        if late.any():
            n = int(late.sum())
            self.stats.late_dropped[name] = self.stats.late_dropped.get(name, 0) + n
            if self.stats.late_dropped[name] <= 5:
                log.warning("%s epoch at t = %.3f s arrived after the stream was released to %.3f s "
                            "(more than online.max_delay_s = %g s late): not used", name, t[late][0],
                            released, self.oo.max_delay_s)
            buf.t_last = max(buf.t_last, float(t[-1]))
            chunk = select_epochs(chunk, ~late)
        if len(chunk.t_s):
            buf.append(chunk)
        self._advance()

    def _reject(self, name: str, n: int, why: str) -> None:
        self.stats.rejected[name] = self.stats.rejected.get(name, 0) + n
        if self.stats.rejected[name] <= 5:
            log.warning("%s: %d measurement(s) rejected (%s)", name, n, why)

    # ================================================================== estimates
    def keyframe_estimate(self) -> NavEstimate | None:
        """The newest keyframe's estimate with its covariance (None before the start-up)."""
        if self.phase != "run" or self._newest is None:
            return None
        rec, P9 = self._newest
        return NavEstimate(rec.t_s, rec.R_wb, rec.p_w, rec.v_w, P9, rec.bias)

    def propagated(self) -> NavEstimate | None:
        """The state at the newest IMU sample: the newest keyframe propagated with the IMU since, with
        its covariance (first order, through the linearised ``ImuFactor`` of that stretch)."""
        if self.phase != "run" or self._tail is None or self._newest is None:
            return None
        rec, _ = self._newest
        if self._tail_t <= rec.t_s:
            return self.keyframe_estimate()
        bias = gtsam.imuBias.ConstantBias(rec.bias[:3], rec.bias[3:])
        ns = self._tail.predict(nav_state(rec.R_wb, rec.p_w, rec.v_w), bias)
        P = None if self._newest_joint is None else self._propagate_cov(rec, bias, ns, self._newest_joint)
        return NavEstimate(self._tail_t, ns.attitude().matrix(), ns.position(), ns.velocity(), P, rec.bias)

    def _propagate_cov(self, rec, bias, ns, joint) -> np.ndarray:
        """``x_p = -A_p^{-1} (A_k dx_k + w)`` of the whitened linearised ImuFactor from the keyframe
        (pose, velocity, bias; covariance ``joint``) to the propagated state."""
        vals = gtsam.Values()
        vals.insert(X(0), gtsam.Pose3(gtsam.Rot3(rec.R_wb), rec.p_w))
        vals.insert(V(0), rec.v_w)
        vals.insert(X(1), gtsam.Pose3(ns.attitude(), ns.position()))
        vals.insert(V(1), ns.velocity())
        vals.insert(B(0), bias)
        f = gtsam.ImuFactor(X(0), V(0), X(1), V(1), B(0), self._tail)
        A, _ = gtsam.JacobianFactor(f.linearize(vals)).jacobian()  # columns: x0, v0, x1, v1, b
        Ak = np.hstack([A[:, 0:9], A[:, 18:24]])
        Api = np.linalg.inv(A[:, 9:18])
        return Api @ (Ak @ joint @ Ak.T + np.eye(A.shape[0])) @ Api.T

    # ================================================================== the loop
    def _advance(self) -> None:
        if self._closed:
            return
        if self.phase == "init":
            self._maybe_start()
        while self.phase == "run":
            if not self._step(self._release_time()):
                break

    def _release_time(self) -> float:
        """Stream time up to which every stream is complete (or waited for long enough)."""
        t_imu = self.imu.t_last
        if not self.aiding:
            return t_imu
        seen = min(b.t_last for b in self.aiding.values())
        return float(min(t_imu, max(seen, t_imu - self.oo.max_delay_s)))

    # ------------------------------------------------------------------ start-up
    def _maybe_start(self) -> None:
        T = self._release_time()
        if not np.isfinite(T) or len(self.imu) < 2:
            return
        oo = self.oo
        if T - self.imu.t_first > oo.init_max_s:  # waiting for motion too long: forget the oldest data
            cut = T - oo.init_max_s
            self.imu.trim_before(cut)
            for b in self.aiding.values():
                b.trim_before(cut)
        if T - self.imu.t_first < oo.init_min_s:
            return
        ready = False
        g = self.aiding.get("gnss")
        win = g.window(self.imu.t_first, T) if g is not None else None
        if win is not None:
            if win.has_velocity:
                speed = np.hypot(win.vel_enu_mps[:, 0], win.vel_enu_mps[:, 1])
            elif len(win.t_s) >= 2:
                zw = self.frame.geodetic_to_w(win.lat_deg, win.lon_deg, win.h_m)
                d = np.gradient(zw[:, :2], win.t_s, axis=0)
                speed = np.hypot(d[:, 0], d[:, 1])
            else:
                speed = np.zeros(len(win.t_s))
            fast = np.flatnonzero(speed > self.opt.init.min_course_speed_mps)
            ready = len(fast) >= 5 or (len(fast) > 0 and T - float(win.t_s[fast[0]]) >= oo.init_after_motion_s)
        # without motion yet the alignment may still work (a baseline, gyrocompassing): try now and then
        if not ready and T - self._t_init_attempt < oo.init_retry_s:
            return
        if T < self._retry_start_at:  # the last start-up could not be loaded (_start)
            return
        self._t_init_attempt = T
        self._start(T)

    def _recording(self, t0: float, t1: float, imu=None, lead: bool = False) -> Recording:
        """A Recording of the buffered data: IMU covering ``[t0, t1]``, aiding epochs inside it.

        ``lead``: a stream none of whose epochs is a keyframe (an odometer: its samples are fitted
        around keyframes) also brings its last epoch before ``t0``, so that a window of a single short
        keyframe interval (10 Hz keyframes just after a re-anchor) still holds two of its samples.
        Without it the block cannot be built there, and a block that shares its variables (the
        non-holonomic constraint, on the odometer's calibration nodes) falls back to a variable of its
        own that the rest of the stream does not have.
        """
        imu = imu if imu is not None else self.imu.covering(t0, t1)
        gnss = self.aiding["gnss"].window(t0, t1) if "gnss" in self.aiding else None
        streams = {}
        for name, buf in self.aiding.items():
            if name != "gnss":
                prev = buf.last_before(t0) if lead and self._leads(name) else None
                s = buf.window(t0 if prev is None else prev, t1)
                if s is not None:
                    streams[name] = s
        return Recording(self.cfg, self.frame, imu, gnss, None, streams=streams, source="online")

    def _start(self, T: float) -> None:
        """Solve the buffered data with the batch smoother and hand it over to the fixed-lag smoother."""
        wall0 = time.perf_counter()
        self.stats.init_attempts += 1
        imu = self.imu.stream(self.imu.base, self.imu.first_index_ending_at_or_after(T) + 1).slice_time(-np.inf, T)
        try:
            if len(imu) < 2:
                raise FgnavError("not enough IMU data")
            rec = self._recording(float(imu.t_s[0]), T, imu=imu)
            opt = self.opt.model_copy(deep=True)
            opt.keyframes.max_interval_s = max(self.opt.keyframes.max_interval_s, self.oo.startup_keyframe_interval_s)
            problem = Problem(rec, opt)
            al = align(problem, lambda R, bg, i: chain_attitude(problem, R, bg, i))
            if not getattr(al, "heading_observable", True):
                raise FgnavError(f"heading not observable yet ({al.method})")
            values, graph, init = self._batch_solve(problem)
        except FgnavError as exc:
            log.info("online start-up at t = %.1f s not possible yet: %s", T, exc)
            self.stats.init_wall_s += time.perf_counter() - wall0
            return
        try:
            self._load_batch(problem, values, graph, init, T)
        except (RuntimeError, MarginalisationError, ValueError) as exc:
            if isinstance(exc, FgnavError):
                raise
            # the batch solution is good but the fixed-lag smoother could not take it: start afresh later
            text = (f"online start-up at t = {T:.1f} s: the batch solution could not be loaded into the "
                    f"fixed-lag smoother ({type(exc).__name__}: {exc})")
            self._reset_solver_state()
            self._t_init_attempt = T
            self._retry_start_at = T + self.oo.init_retry_s
            self.stats.init_wall_s += time.perf_counter() - wall0
            self._log_recovery(T, text, f"start-up tried again after {self.oo.init_retry_s:g} s")
            return
        dt = time.perf_counter() - wall0
        self.stats.init_wall_s += dt
        self.stats.startups.append({"t_s": T, "keyframes": int(problem.K), "wall_s": dt})
        log.info("online start-up at t = %.1f s: %d keyframes from the batch smoother (%.2f s)", T, problem.K, dt)

    def _batch_solve(self, problem):
        """The batch smoother's initialisation and outer loop (as :func:`fgnav.solvers.batch.smooth`)."""
        opts = problem.opt.solver
        init = WindowedInitializer(problem)
        values = init.run(lambda g, v: levenberg_marquardt(problem, g, v, opts)[0])
        lin = problem.linearization_point(values)
        for _ in range(opts.max_outer_iterations):
            values, _, _ = levenberg_marquardt(problem, problem.graph(values), values, opts)
            d_grav = problem.refresh_gravity(values)
            d_w = problem.update_weights(values)
            new = problem.linearization_point(values)
            d_lin = _linearization_change(lin, new)
            lin = new
            if d_lin < opts.outer_tol_sigma and d_w < 1e-3 and d_grav < 1e-6:
                break
        return values, problem.graph(values), init

    def _load_batch(self, problem, values, graph, init, T: float) -> None:
        self.t_origin = float(problem.t_kf[0])
        bi = self.opt.keyframes.bias_interval_s
        raw = np.array([bias_node(t, self.t_origin, bi) for t in problem.t_kf[:-1]])
        if not np.array_equal(raw, problem.node_of):
            raise FgnavError("internal: the start-up problem's bias nodes do not follow the online node grid")
        self.alignment = init.alignment.as_dict() if init.alignment else {}
        self._startup_blocks = list(problem.blocks)  # accessors of their variables (before any window)
        for b in problem.blocks:
            self._delay_of[b.name] = float(b.online_delay_s())
            for c in b.key_kinds():
                d = self._dim_of_kind(problem, values, b, c)
                if d is not None:
                    self._block_dims.setdefault(c, d)
        self.smoother = self._new_smoother()
        self.kfs = deque(_Kf(i, float(t)) for i, t in enumerate(problem.t_kf))
        self._g_next = problem.K
        for j in range(problem.J):
            self.node_t[j] = float(problem.t_node[j])
        for k in values.keys():
            s = gtsam.Symbol(k)
            c, i = chr(s.chr()), int(s.index())
            if c in "xv":
                t = float(problem.t_kf[i])
            elif c == "b":
                last = int(np.flatnonzero(problem.node_of == i)[-1])
                t = float(problem.t_kf[last + 1])
            elif c == "m":
                t = None
            else:
                blk = next((b for b in problem.blocks if c in b.key_kinds()), None)
                t = blk.key_time(c, i) if blk is not None else None
                if t is not None:
                    self.block_keys.register(c, t, i)
            self._set_time(k, t)
        factors = [graph.at(n) for n in range(graph.size()) if graph.at(n) is not None]
        for f in factors:  # the newest factor on each block variable (a calibration node spans keyframes)
            keys = list(f.keys())
            ts = [self.key_time.get(k) for k in keys]
            ts = [t for t in ts if t is not None]
            if ts:
                for k in keys:
                    if chr(gtsam.Symbol(k).chr()) not in BACKBONE_CHARS:
                        self._use(k, max(ts))
        self._t_released = T
        t_last = float(problem.t_kf[-1])
        for b in problem.blocks:
            self._due[b.name] = t_last
        self._classified_to = T
        self.phase = "run"
        # the batch estimate of every keyframe is what the online mode has at T
        cov = self._batch_covariances(graph, values)
        L = self.oo.lag_s
        for i, t in enumerate(problem.t_kf):
            rec = self._record(values, X(i), V(i), problem.bias_key_of_kf(i), float(t), T, cov)
            self.sink.keyframe(rec, "filtered")
            if t <= T - L:
                self.sink.keyframe(rec, "lag")
            else:
                self._pending_lag.append(_Kf(i, float(t)))
        for j in range(problem.J - 1):  # the last node is still in use
            self.sink.bias(BiasRecord(float(problem.t_node[j]), values.atConstantBias(B(j)).vector(), cov(B(j)), T))
            self._emitted_bias.add(j)
        for b in problem.blocks:
            for stem, tab in b.tables(values, None).items():
                if "t_s" in tab:
                    rows = tab[tab["t_s"] <= t_last]
                    self.sink.table_rows(stem, rows)
                    self._table_emitted[stem] = t_last
        self._tables_to = t_last
        marg = self._to_marginalize(t_last, force=True)
        # elimination order of the loaded tree: by time, a bias node after its last keyframe
        order = {k: (None if t is None else t + (1e-6 if chr(gtsam.Symbol(k).chr()) == "b" else 0.0))
                 for k, t in self.key_time.items()}
        self.smoother.load(factors, values, order, marginalize=marg)
        self._forget(marg)
        self.estimate = self.smoother.estimate()
        self._after_update(T, wall=None)

    @staticmethod
    def _dim_of_kind(problem, values, block, char: str) -> int | None:
        """Tangent dimension of a block's variables of symbol ``char`` (None when none exists yet)."""
        for k in values.keys():
            if chr(gtsam.Symbol(k).chr()) == char:
                return _tangent_dim(values, k, getter_of(char, problem.blocks))
        return None

    def _batch_covariances(self, graph, values):
        if not self.oo.covariances:
            return lambda k: None
        mg = QrMarginals(graph, values)
        return mg.covariance

    def _new_smoother(self) -> FixedLagSmoother:
        self._full_due = True  # its first block window is looked at whole (BlockWindow.due)
        self._irls_pending = None  # planned on the old smoother's factors
        oo = self.oo
        thr = {"x": [oo.relinearize_rotation_rad] * 3 + [oo.relinearize_position_m] * 3,
               "v": [oo.relinearize_velocity_mps] * 3, "b": [oo.relinearize_other] * 6, "m": [oo.relinearize_other] * 6}
        for c, d in self._block_dims.items():
            thr.setdefault(c, [oo.relinearize_block] * d)
        return FixedLagSmoother(oo.engine, isam2_params(oo.factorization, thr))

    def _use(self, key: int, t: float) -> None:
        """A factor at time ``t`` touches block variable ``key``: it stays until that keyframe goes, and
        the ``isam2`` engine eliminates it after that keyframe (as a bias node after its last interval)."""
        t0 = self.key_time.get(key)
        if t0 is None or t <= self._last_use.get(key, t0):
            return
        self._last_use[key] = t
        if self.smoother is not None:
            self.smoother.set_time(key, t, bias_node=True)

    def _set_time(self, key: int, t: float | None) -> None:
        """Record a variable (in the smoother from this update on) and its time (None: untimed)."""
        self.key_time[key] = t
        if self.smoother is not None:
            self.smoother.set_time(key, t, bias_node=chr(gtsam.Symbol(key).chr()) == "b")

    # ------------------------------------------------------------------ keyframe updates
    def _required_between(self, t0: float, t1: float) -> np.ndarray:
        """Aiding epochs in ``(t0, t1]`` that the blocks want as keyframes."""
        if t1 > self._classified_to:
            a = self._classified_to
            new_times = np.concatenate([b.times_in(a, t1) for b in self.aiding.values()] + [np.empty(0)])
            if len(new_times):
                self._required.update(self._classify(a, t1, new_times))
            self._classified_to = t1
        return np.array(sorted(t for t in self._required if t0 < t <= t1))

    def _classify(self, a: float, t1: float, new_times: np.ndarray) -> list:
        """Which new aiding epochs must be keyframes: the blocks built over just those epochs say."""
        lo = float(new_times.min())
        # the blocks are built from each stream's previous epoch on (and a few IMU samples before):
        # over the new epochs alone a block may refuse the data (an odometer needs two samples, a
        # single new epoch covers one IMU sample), and every epoch of a stream that no block ties to
        # a state would then become a keyframe (10 Hz keyframes from a 10 Hz odometer).  Only the
        # new epochs' answers are used.
        t0 = lo - 2.0 * self._imu_dt0
        for buf in self.aiding.values():
            prev = buf.last_before(lo)
            if prev is not None and prev >= lo - _CLASSIFY_CONTEXT_S:
                t0 = min(t0, prev)
        rec = self._recording(t0, t1)
        out = [float(t) for t in new_times]
        if len(rec.imu) >= 2:
            try:
                blocks = build_blocks(rec, self._view_opt)
                req = np.concatenate([np.asarray(b.required_epochs(), float) for b in blocks] + [np.empty(0)])
                out = [float(t) for t in req if a < t <= t1]
            except FgnavError as exc:
                log.debug("classifying aiding epochs in (%.3f, %.3f] s failed (%s): all become keyframes", a, t1, exc)
                return out
            self._count_required(a, t1, out)
        return out

    def _count_required(self, a: float, t1: float, required: list) -> None:
        """Per stream, how many of its epochs in ``(a, t1]`` the blocks want as keyframes, and how many of
        those are no other stream's epoch (what the blocks say, not the fallback)."""
        times = {name: buf.times_in(a, t1) for name, buf in self.aiding.items()}
        for name, t in times.items():
            if not len(t):
                continue
            req = np.isin(t, required)
            others = np.concatenate([u for n, u in times.items() if n != name] + [np.empty(0)])
            c = self._stream_counts.setdefault(name, [0, 0, 0])
            c[0] += len(t)
            c[1] += int(req.sum())
            c[2] += int((req & ~np.isin(t, others)).sum())

    def _leads(self, name: str) -> bool:
        """Whether no epoch of stream ``name`` is a keyframe of its own (an odometer: its epochs that
        are keyframes are another stream's epochs too, and most are not keyframes)."""
        c = self._stream_counts.get(name)
        return c is not None and c[2] == 0 and c[1] < c[0]

    def _step(self, T: float) -> bool:
        """Add the next keyframe if the stream has been released far enough; True if one was added."""
        kf_last = self.kfs[-1]
        gap = self._imu_gap_after(kf_last.t, T)
        if gap is not None:
            self._bridge_gap(*gap)
            return self.phase == "run"
        req = self._required_between(kf_last.t, T)
        t_new = self.policy.next(kf_last.t, req, T)
        if t_new is None or t_new > self.imu.t_last:
            return False
        wall0, cpu0 = time.perf_counter(), time.thread_time()
        try:
            info = self._add_keyframe(kf_last, t_new)
        except _NewKind as kind:  # rebuild the smoother with relinearisation settings for it, then retry
            log.info("online: the blocks bring variables of a new kind (%s) at t = %.3f s: smoother rebuilt", kind, t_new)
            self._due.update(self._due_backup)
            self._reanchor()
            return self.phase == "run"
        except (RuntimeError, MarginalisationError, ValueError) as exc:
            if isinstance(exc, FgnavError):
                raise
            self._recover(exc, t_new)
            return self.phase == "run"
        self._fail_streak = 0
        self._t_released = max(self._t_released, t_new)
        self._after_update(t_new, wall=(wall0, cpu0), info=info)
        return True

    def _imu_gap_after(self, t_last: float, T: float):
        """``(t_last, t_after)`` when the next keyframe interval would cross an IMU gap longer than
        :data:`fgnav.graph.problem.MAX_IMU_GAP_S` (``t_after``: end of the first sample after it)."""
        seg = self.imu.samples_between(t_last, min(T, self.imu.t_last))
        if len(seg) == 0:
            return None
        big = np.flatnonzero(seg.dt_s > MAX_IMU_GAP_S)
        if not len(big):
            return None
        k = int(big[0])
        if seg.t_s[k] - seg.dt_s[k] > t_last + self.policy.max_interval_s + self.policy.min_interval_s:
            return None  # keyframes still fit before the gap
        return t_last, float(seg.t_s[k])

    def _add_keyframe(self, kf_last: _Kf, t_new: float) -> dict:
        tic = time.perf_counter()
        self._chores = None
        self._due_backup = dict(self._due)
        self._contributors = []
        est = self.estimate
        g_last, g_new = kf_last.g, self._g_next
        bi = self.opt.keyframes.bias_interval_s
        j = bias_node(kf_last.t, self.t_origin, bi)  # node of the interval kf_last -> new
        new_values = gtsam.Values()
        factors = []
        new_node = not est.exists(B(j))
        if new_node:
            j_prev = max(n for n in self.node_t if n < j and est.exists(B(n)))
            new_values.insert(B(j), est.atConstantBias(B(j_prev)))
            factors.append(bias_process_factor(self.bias_proc, self.use_M, kf_last.t - self.node_t[j_prev], B(j_prev), B(j)))
        bias = new_values.atConstantBias(B(j)) if new_node else est.atConstantBias(B(j))
        # backbone: preintegration over (t_last, t_new], gravity at the predicted midpoint
        seg = self.imu.samples_between(kf_last.t, t_new)
        pose = est.atPose3(X(g_last))
        p0, R0, v0 = pose.translation(), pose.rotation().matrix(), est.atVector(V(g_last))
        g0 = self._g_last if self._g_last is not None else self._gravity_at(p0, p0)
        pims, params = self.imu_model.preintegrate(seg, np.array([kf_last.t, t_new]), g0[None], [gtsam.imuBias.ConstantBias()])
        pim = pims[0]
        ns = pim.predict(nav_state(R0, p0, v0), bias)
        g_mid = self._gravity_at(p0, 0.5 * (p0 + ns.position()))
        params[0].n_gravity = g_mid
        ns = pim.predict(nav_state(R0, p0, v0), bias)
        self._g_last = g_mid
        new_values.insert(X(g_new), gtsam.Pose3(ns.attitude(), ns.position()))
        new_values.insert(V(g_new), ns.velocity())
        factors.append(gtsam.ImuFactor(X(g_last), V(g_last), X(g_new), V(g_new), B(j), pim))
        n_backbone = len(factors)
        # the smoother's bookkeeping before the blocks look at the window
        self._g_next += 1
        if new_node:
            self.node_t[j] = kf_last.t
        self.kfs.append(_Kf(g_new, t_new))
        self._set_time(X(g_new), t_new)
        self._set_time(V(g_new), t_new)
        self._set_time(B(j), t_new)
        # the blocks over a window of the stream
        t_backbone = time.perf_counter()
        sigs = [None] * n_backbone
        win = self._window(t_new, new_values) if self._window_needed(kf_last.t, t_new) else None
        t_window = time.perf_counter()
        if win is not None:
            self._window_t = t_new
            t_due = {}
            for b in win.blocks:
                # the window's blocks have the online keyframe settings (the start-up problem's are coarser)
                d = self._delay_of[b.name] = float(b.online_delay_s())
                t_due[b.name] = (self._due.get(b.name, t_new - d), t_new - d)
                if self._excluded(b.name, t_new):  # its factors in this stretch are skipped
                    t_due[b.name] = (t_new - d, t_new - d)
            # the blocks are asked for the factors of the time just released only, except in the first
            # window of a new smoother (a factor between block variables may then link a new one from
            # before that time)
            ranges = None if self._full_due else win.due_ranges(t_due)
            self._prepare(win, new_values, ranges)
            alive_chars = {chr(gtsam.Symbol(k).chr()) for k in self.key_time}
            due = win.due(t_due, self.key_time.__contains__, alive_chars, ranges)
            self._full_due = False
            self.stats.dropped_factors += due.dropped
            for gk in due.values.keys():
                c = chr(gtsam.Symbol(gk).chr())
                getter = getter_of(c, win.blocks)
                if c not in self._block_dims:  # a kind of variable the smoother's settings do not know yet
                    self._block_dims[c] = _tangent_dim(due.values, gk, getter)
                    raise _NewKind(c)
                new_values.insert(gk, getattr(due.values, getter)(gk))
                self._set_time(gk, due.times.get(gk))
            for gk, t in due.used.items():
                self._use(gk, t)
            self._contributors = sorted({name for name, _, _, _ in due.factors})
            for _, f, _, sig in due.factors:
                factors.append(f)
                sigs.append(sig)
            for name, (_, t1) in t_due.items():
                self._due[name] = max(self._due.get(name, -np.inf), t1)
        self._busy = len(factors) > n_backbone
        marg = self._to_marginalize(kf_last.t)
        t_due_done = time.perf_counter()
        res = self.smoother.update(factors, new_values)
        for idx, sig, f in zip(res.new_indices, sigs, factors, strict=True):
            if sig is not None:
                self._lin_records[sig] = (idx, f)
        self.estimate = self.smoother.estimate()
        if win is not None:
            prev, start = self._last_window, float(win.p.t_kf[0])
            if prev is not None and self._tables_to < start:
                # the window's start jumped (an aiding stream's previous epoch moved on after an outage):
                # the rows it leaves behind are written from the previous window
                self._emit_tables(prev, start - 1e-9, refresh=True, force=True)
            self._last_window = win
        self._fresh_window = win is not None
        t_update = time.perf_counter()
        irls = 0
        triggered = win is not None and self._irls_triggered(factors, sigs)
        if triggered:  # an outlier or a jump: re-weighted before the estimate is published
            irls = self._irls(win, t_new)
        # what can wait until the estimate is out (_after_update): the periodic re-weighting, the
        # table rows, the marginalisation
        self._chores = (win, marg, win is not None and not triggered and self._irls_periodic())
        return {"relinearized": res.relinearized, "marginalized": len(marg), "irls_replaced": irls,
                "factors_added": len(factors), "window_keyframes": 0 if win is None else win.p.K,
                "alive_keyframes": len(self.kfs),
                "backbone_ms": 1e3 * (t_backbone - tic), "window_ms": 1e3 * (t_window - t_backbone),
                "due_ms": 1e3 * (t_due_done - t_window), "update_ms": 1e3 * (t_update - t_due_done),
                "irls_ms": 1e3 * (time.perf_counter() - t_update)}

    def _do_chores(self, t_new: float) -> dict:
        """The update's work after its estimate is published: the periodic re-weighting, the blocks'
        table rows (with this update's weights, before any of the window is marginalised), the
        marginalisation (after both: they need the window's oldest states)."""
        chores, self._chores = self._chores, None
        if chores is None:
            return {}
        win, marg, periodic = chores
        tic = time.perf_counter()
        # the periodic re-weighting is planned on one update and its replacements (a re-elimination
        # reaching back over the horizon, ~10 ms) made on the next: the two halves on different updates
        irls = self._irls_apply(self._irls_pending) if self._irls_pending is not None else 0
        self._irls_pending = self._irls_plan(win, t_new) if periodic else None
        t_irls = time.perf_counter()
        if win is not None:
            self._emit_tables(win, t_new - self.oo.lag_s, refresh=True)
        t_tables = time.perf_counter()
        if marg:
            if self._last_window is not None:
                # its table rows may still be written (its start jumped, or the end of the stream):
                # its local values keep the states about to leave the smoother
                self._last_window.widen(0)
            self.smoother.update([], gtsam.Values(), marginalize=marg)
            self._forget(marg)
            self.estimate = self.smoother.estimate()
        out = {"irls_periodic_ms": 1e3 * (t_irls - tic), "tables_ms": 1e3 * (t_tables - t_irls),
               "marginalize_ms": 1e3 * (time.perf_counter() - t_tables)}
        if irls:
            out["irls_replaced_periodic"] = irls
        return out

    def _gravity_at(self, p_start: np.ndarray, p_mid: np.ndarray) -> np.ndarray:
        """:meth:`ImuModel.gtsam_gravity` for one interval, from a first-order model refreshed every
        200 m: exact evaluations cost a millisecond each (WGS84 geodetic conversion) and gravity is
        smooth enough (second derivative ~5e-13 s^-2 m^-1) for the linearisation error to stay below
        1e-8 m/s^2, under the batch path's refresh tolerance (1e-7 m/s^2)."""
        c = self._gravity
        if c is None or np.linalg.norm(p_mid - c[0]) > 200.0 or np.linalg.norm(p_start - c[0]) > 200.0:
            d = 50.0
            pts = p_mid + np.vstack([np.zeros(3), d * np.eye(3)])
            g = self.imu_model.frame.gravity_w(pts)
            J = (g[1:] - g[0]).T / d
            self._gravity = c = (p_mid.copy(), g[0], J)
        w = self.imu_model._omega_ie_w
        return c[1] + c[2] @ (p_mid - c[0]) + np.cross(w, np.cross(w, p_start))

    def _window(self, t_new: float, new_values: gtsam.Values):
        """The blocks over the recent stream, attached to the keyframes from the window start to ``t_new``."""
        kfs = list(self.kfs)
        t_start = self._view_start(t_new)
        i0 = next((n for n, k in enumerate(kfs) if k.t >= t_start), 0)
        sel = kfs[min(i0, len(kfs) - 2):]
        t_kf = np.array([k.t for k in sel])
        bi = self.opt.keyframes.bias_interval_s
        node_of = np.array([bias_node(t, self.t_origin, bi) for t in t_kf[:-1]], int)
        grid = max(1, round(self.cfg.imu.rate_hz))  # whole seconds of samples: detectors see a fixed grid
        imu = self.imu.covering(float(t_kf[0]), float(t_kf[-1]), grid=grid)
        rec = self._recording(float(t_kf[0]), float(t_kf[-1]), imu=imu, lead=True)
        prob = window_problem(rec, self._view_opt, t_kf, node_of, self.t_origin)
        for name, why in prob.skipped.items():
            n = self.stats.window_skips.get(name, 0) + 1
            self.stats.window_skips[name] = n
            if n == 1:
                log.info("online: block %s left out of the window ending at t = %.3f s: %s (not logged again)", name, t_new, why)
        return BlockWindow(prob, [k.g for k in sel], self.block_keys)

    def _prepare(self, win: BlockWindow, new_values: gtsam.Values, ranges: dict | None) -> None:
        """The window's local values: at the keyframes of the blocks' due ranges, or (``ranges`` None:
        the whole window is looked at) at the aiding epochs."""
        if ranges is not None:
            win.prepare(self.estimate, new_values, ranges=ranges)
            return
        t0, t1 = float(win.p.t_kf[0]), float(win.p.t_kf[-1])
        epochs = [b.times_in(t0 - 1e-9, t1) for b in self.aiding.values()]
        win.prepare(self.estimate, new_values, np.concatenate(epochs + [np.empty(0)]))

    def _phase(self) -> int:
        """Position of this update in a cycle of ten: the periodic chores (marginalisation, batched
        outputs, re-weighting, anchor refresh) fall on different updates so that no update does two."""
        return (self.stats.updates + 1) % 10

    def _window_needed(self, t_last: float, t_new: float) -> bool:
        """Whether the blocks are looked at for this keyframe: when an aiding epoch has arrived since
        the last look, when ``window_every_s`` has passed (blocks that decide from time, such as stop
        detection, then add what has become due), and for the periodic re-weighting."""
        if t_new - self._window_t >= self.oo.window_every_s or self._irls_periodic():
            return True
        return any(len(b.times_in(min(self._window_t, t_last), t_new)) for b in self.aiding.values())

    def _window_reach(self) -> float:
        """How far back from the newest keyframe the blocks' window reaches at least [s]: the
        relinearisation horizon, the blocks' delays plus some context."""
        return max(self.oo.relinearize_horizon_s, self.oo.context_s + self._max_delay())

    def _view_start(self, t_new: float) -> float:
        """Start of the blocks' window: :meth:`_window_reach` before ``t_new``, and the previous epoch
        of every stream (chained variables link to it)."""
        t = t_new - self._window_reach()
        t_due = min(self._due.values(), default=t_new)
        for buf in self.aiding.values():
            last = buf.last_before(t_due + 1e-9)
            if last is not None:
                t = min(t, last)
        return max(t, self.kfs[0].t)

    def _max_delay(self) -> float:
        return max(self._delay_of.values(), default=0.0)

    # ------------------------------------------------------------------ marginalisation
    def _to_marginalize(self, t_ref: float, force: bool = False) -> list:
        """Variables to drop: keyframes older than ``t_ref`` less the lag (or the blocks' delay, or the
        last epoch of an aiding stream within the hold), and the bias nodes and block variables older
        than the oldest keyframe kept.  ``t_ref`` is the previous keyframe's time, so every keyframe
        dropped has had its lag output written at the previous update."""
        oo = self.oo
        # the blocks' window reaches back this far (_view_start) and cannot start before the oldest
        # keyframe: at short lags the stop detector then lacked its context (lag 0 with 10 Hz keyframes:
        # the window was 3.6 s long, and two thirds of a stop's zero-velocity factors were never added)
        cut = t_ref - max(oo.lag_s, self._window_reach())
        for buf in self.aiding.values():
            t_last = buf.last_before(t_ref + 1e-9)
            if t_last is not None and t_ref - t_last <= oo.hold_s:
                cut = min(cut, t_last)
        if self._pending_lag:
            cut = min(cut, self._pending_lag[0].t)
        kfs = list(self.kfs)
        n = 0
        while n < len(kfs) - 2 and kfs[n].t < cut:
            n += 1
        if n == 0 or (not force and (n < self.oo.marginalize_every or self._phase() != 3)):
            return []  # marginalising costs about the same for one keyframe or a few: in batches
        t_keep = kfs[n].t
        out = [k for kf in kfs[:n] for k in (X(kf.g), V(kf.g))]
        # a bias node's time is the end of its last interval: it goes with the last keyframe it touches;
        # so does a block variable (its last use: a calibration node spans many keyframes)
        for key, t in self.key_time.items():
            if t is not None and max(t, self._last_use.get(key, t)) < t_keep and chr(gtsam.Symbol(key).chr()) not in "xvm":
                out.append(key)
        return out

    def _forget(self, keys: list) -> None:
        """Bookkeeping after marginalisation."""
        if not keys:
            return
        ks = {int(k) for k in keys}
        while self.kfs and X(self.kfs[0].g) in ks:
            self.kfs.popleft()
        for k in ks:
            t = self.key_time.pop(k, None)
            self._last_use.pop(k, None)
            c = chr(gtsam.Symbol(k).chr())
            if t is not None and c not in BACKBONE_CHARS:
                self.block_keys.forget(c, t)
        for s in [s for s in self._lin_records if any(int(k) in ks for k in s[1])]:
            del self._lin_records[s]
        self.block_keys.forget_before(self.kfs[0].t, alive=self.key_time.__contains__)

    # ------------------------------------------------------------------ robust weights and relinearisation
    def _irls_periodic(self) -> bool:
        return (self.stats.updates + 1) % self.oo.irls_every == 0

    def _irls_triggered(self, factors, sigs) -> bool:
        """Re-weighting is due at once when a new linearised factor ends up more than
        ``irls_trigger_sigma`` from the new estimate (an outlier, or a jump after an outage); it is also
        done every ``irls_every`` updates (relinearisation of lever arms, weights of the older
        factors), after the estimate is published (:meth:`_do_chores`)."""
        for f, sig in zip(factors, sigs, strict=True):
            if sig is not None and np.sqrt(2.0 * f.error(self.estimate)) > self.oo.irls_trigger_sigma:
                return True
        return False

    def _irls(self, win: BlockWindow, t_new: float) -> int:
        """Post-fit IRLS over the recent linearised factors (the batch outer loop's semantics), now:
        up to ``irls_iterations`` passes of :meth:`_irls_plan` and :meth:`_irls_apply`."""
        self._irls_pending = None  # a deferred plan would remove factors this replaces
        replaced = 0
        for _ in range(self.oo.irls_iterations):
            plan = self._irls_plan(win, t_new)
            if not plan[1]:
                break
            replaced += self._irls_apply(plan)
        return replaced

    def _irls_plan(self, win: BlockWindow, t_new: float) -> tuple[list, list, list]:
        """One re-weighting pass: the blocks recompute their robust weights at the current estimate and
        rebuild their factors; a factor is to be replaced when the rebuilt one differs from it by more
        than ``relinearize_tol_sigma`` (:func:`linearization_moved`).  Returns ``(smoother indices to
        remove, factors to add, their signatures)``."""
        oo = self.oo
        tol = oo.relinearize_tol_sigma
        i_h = int(np.searchsorted(win.p.t_kf, t_new - oo.relinearize_horizon_s, side="left"))
        win.refresh(self.estimate)
        win.widen(0)  # every block re-weights over the whole window
        for b in win.blocks:
            win.call(b.update_weights)
        win.weighted = True
        remove, add, sigs = [], [], []
        for _, sig, f in win.linearized(i_h):
            rec = self._lin_records.get(sig)
            if rec is None:
                continue
            idx, old = rec
            A0, b0 = gtsam.JacobianFactor(old.linearize(self.estimate)).jacobian()
            A1, b1 = gtsam.JacobianFactor(f.linearize(win.local)).jacobian()
            if linearization_moved(A0, b0, A1, b1, tol):
                remove.append(idx)
                add.append(win.to_global(f, win.local))
                sigs.append(sig)
        return remove, add, sigs

    def _irls_apply(self, plan) -> int:
        """Replace the factors of a :meth:`_irls_plan` in the smoother; the number replaced."""
        remove, add, sigs = plan
        if not add:
            return 0
        res = self.smoother.update(add, gtsam.Values(), remove=remove)
        for idx, sig, f in zip(res.new_indices, sigs, add, strict=True):
            self._lin_records[sig] = (idx, f)
        self.estimate = self.smoother.estimate()
        self.stats.irls_replacements += len(add)
        return len(add)

    # ------------------------------------------------------------------ outputs
    def _record(self, values, kx, kv, kb, t, available, cov) -> KeyframeRecord:
        pose = values.atPose3(kx)
        bias = values.atConstantBias(kb).vector() if values.exists(kb) else None
        return KeyframeRecord(t, pose.rotation().matrix(), pose.translation(), values.atVector(kv), cov(kx), cov(kv),
                              available, bias)

    def _current_node(self) -> int:
        kfs = self.kfs
        t = kfs[-2].t if len(kfs) > 1 else kfs[-1].t
        j = bias_node(t, self.t_origin, self.opt.keyframes.bias_interval_s)
        if not self.estimate.exists(B(j)):
            j = max(n for n in self.node_t if self.estimate.exists(B(n)))
        return j

    def _after_update(self, t_new: float, wall=None, info=None) -> None:
        """Publish the newest estimate (the filtered row, the IMU-rate tail), then do the update's
        remaining work (:meth:`_do_chores`), keep the anchor, write what has passed the lag.

        The update's *latency* (``latency_ms``, ``latency_cpu_ms`` in ``latency.csv``) ends when the
        estimate is published; its *work* (``compute_ms``, ``cpu_ms``) includes everything."""
        est = self.estimate
        kf = self.kfs[-1]
        jb = self._current_node()
        tic = time.perf_counter()
        # the newest keyframe's covariance before the chores: it is then at the root of the Bayes tree
        # (the keys of new factors are eliminated last); after a marginalisation or a re-weighting it
        # may not be, and the read-out cost 12 ms (measured)
        joint = self.smoother.joint_covariance([X(kf.g), V(kf.g), B(jb)])  # also what a re-anchor starts from
        pose = est.atPose3(X(kf.g))
        P9 = joint[:9, :9] if self.oo.covariances else None
        rec = KeyframeRecord(kf.t, pose.rotation().matrix(), pose.translation(), est.atVector(V(kf.g)),
                             None if P9 is None else P9[:6, :6], None if P9 is None else P9[6:9, 6:9], t_new,
                             est.atConstantBias(B(jb)).vector())
        self._newest = (rec, P9)
        self._newest_joint = joint
        if wall is not None:
            self.sink.keyframe(rec, "filtered")
            self._pending_lag.append(_Kf(kf.g, kf.t))
        self._reset_tail()
        t_pub = time.perf_counter()
        cpu_pub = time.thread_time()
        try:
            chores = self._do_chores(t_new) if wall is not None else {}
        except (RuntimeError, MarginalisationError, ValueError) as exc:
            if isinstance(exc, FgnavError):
                raise
            # the estimate is out and good: the smoother starts again from it
            self._store_anchor(kf, jb, self._anchor_keys(kf, jb), joint, query=False)
            self._log_recovery(t_new, self._diagnose(exc, t_new), "re-anchored on the newest estimate")
            self._reanchor()
            return
        t_chores = time.perf_counter()
        self._store_anchor(kf, jb, self._anchor_keys(kf, jb), joint)
        t_cov = time.perf_counter()
        self._emit_due(t_new)
        t_emit = time.perf_counter()
        if wall is not None and self._phase() in (2, 7, 9):
            # an update of the cycle without a periodic chore: outputs are appended to their files now
            # rather than in a batch on a busy update
            self.sink.idle()
        self._trim()
        t_flush = time.perf_counter()
        if wall is not None:
            self.stats.updates += 1
            row = {"t_s": kf.t, "stream_t_s": self.imu.t_last, "compute_ms": 1e3 * (time.perf_counter() - wall[0]),
                   "cpu_ms": 1e3 * (time.thread_time() - wall[1]), "data_delay_s": self.imu.t_last - kf.t,
                   "latency_ms": 1e3 * (t_pub - wall[0]), "latency_cpu_ms": 1e3 * (cpu_pub - wall[1])}
            row.update(info or {})
            row.update(chores)
            row.update(newest_ms=1e3 * (t_pub - tic), anchor_ms=1e3 * (t_cov - t_chores), emit_ms=1e3 * (t_emit - t_cov),
                       flush_ms=1e3 * (t_flush - t_emit))  # output files and buffer trimming
            if self.stats.updates % self.oo.memory_every == 0:
                row["rss_mb"] = psutil.Process().memory_info().rss / 2**20
                row["variables"] = len(self.key_time)
            self.sink.update(row)
            self.latency.add(row["latency_ms"])
            self.work.add(row["compute_ms"])

    def _emit_due(self, t_new: float, everything: bool = False) -> None:
        """Write the keyframes, bias nodes and table rows whose lag has passed."""
        L = self.oo.lag_s
        t_lim = np.inf if everything else t_new - L
        cov = self.smoother.covariance if self.oo.covariances else (lambda k: None)
        est = self.estimate
        newest = self._newest[0] if self._newest is not None else None
        # older keyframes are written a batch at a time, on the update of the cycle of ten that has no
        # other chore: their covariances share one walk up the Bayes tree (each lag L to L + 2
        # output_batch_s).  With 1 s keyframes a second's worth on such an update that added no aiding
        # factors; with 10 Hz keyframes (ten a cycle) what has passed the lag, whatever the update
        # added: with a vehicle constraint at every keyframe no update is without aiding factors, and
        # the batch then waited for its deadline and fell on any update, also with the periodic
        # re-weighting (measured)
        deep = self._pending_lag and newest is not None and self._pending_lag[0].t < newest.t_s
        batch = self.oo.output_batch_s
        oldest = self._pending_lag[0].t if self._pending_lag else np.inf
        if self.policy.max_interval_s < batch:  # several keyframes a batch: what has passed the lag, once a cycle
            ready = self._phase() == 6
        else:
            ready = self._phase() == 6 and not self._busy and oldest <= t_lim - batch
        if deep and not everything and not ready and oldest > t_lim - 2 * batch:
            t_lim = -np.inf  # not yet: wait for a quiet update (at most another batch)
        while self._pending_lag and self._pending_lag[0].t <= t_lim:
            k = self._pending_lag.popleft()
            if not est.exists(X(k.g)):
                continue
            if newest is not None and newest.t_s == k.t and newest.P_pose is not None:
                rec = KeyframeRecord(**{**newest.__dict__, "available_s": t_new})
            else:
                jb = bias_node(k.t, self.t_origin, self.opt.keyframes.bias_interval_s)
                kb = B(jb) if est.exists(B(jb)) else B(self._current_node())
                rec = self._record(est, X(k.g), V(k.g), kb, k.t, t_new, cov)
            self.sink.keyframe(rec, "lag")
        j_now = self._current_node()
        for j in sorted(self.node_t):
            if j in self._emitted_bias or not est.exists(B(j)):
                continue
            t_end = self.key_time.get(B(j))
            if everything or (j < j_now and t_end is not None and t_end <= t_lim):
                self.sink.bias(BiasRecord(self.node_t[j], est.atConstantBias(B(j)).vector(), cov(B(j)), t_new))
                self._emitted_bias.add(j)
        if everything and self._last_window is not None:
            self._last_window.refresh(self.estimate)
            self._emit_tables(self._last_window, np.inf, refresh=False)

    def _emit_tables(self, win: BlockWindow, t_lim: float, refresh: bool = False, force: bool = False) -> None:
        """Rows of the blocks' tables (``gnss_residuals``, ...) once their time has passed the lag, or
        when they are about to leave the blocks' window (at the estimate before the current update);
        tables without a ``t_s`` column are not written online.

        Computing the tables costs about as much for one row as for the whole window (5 ms with 10 Hz
        keyframes, measured), so with 10 Hz keyframes the rows are written a batch at a time, on one
        update of the cycle of ten, and on any other only when rows would otherwise leave the window
        before the next one (with 1 s keyframes: at every update, as before).  ``force``: the rows up to
        ``t_lim`` now (they are leaving the window)."""
        kf = self.opt.keyframes
        # the window's start moves by at most this before the next window is built (unless an aiding
        # stream's previous epoch moves on: the caller then forces the rows left behind out)
        step = self.oo.window_every_s + kf.max_interval_s + kf.min_interval_s
        start = float(win.p.t_kf[0])
        if force:
            lim = min(t_lim, float(win.p.t_kf[-1]))
        elif np.isfinite(t_lim) and self._phase() != 5 and self._tables_to >= start + step:
            return
        else:
            lim = min(max(t_lim, start + step + self.oo.output_batch_s), float(win.p.t_kf[-1]))
        if lim <= self._tables_to or not any(len(b.times_in(self._tables_to, lim)) for b in self.aiding.values()):
            return
        if refresh:
            win.refresh(self.estimate)
        win.widen(0)  # the tables cover the whole window
        if not win.weighted:
            # a window's blocks start with weight 1; the factors in the smoother carry the weights of the
            # last re-weighting: the tables show those (the weights at the current estimate), not 1
            for b in win.blocks:
                win.call(b.update_weights)
            win.weighted = True
        for stem, tab in win.tables().items():
            if "t_s" not in tab:
                continue
            prev = self._table_emitted.get(stem, -np.inf)
            rows = tab[(tab["t_s"] > max(prev, self._tables_to)) & (tab["t_s"] <= lim)]
            if len(rows):
                self.sink.table_rows(stem, rows)
                self._table_emitted[stem] = float(rows["t_s"].iloc[-1])
        self._tables_to = lim

    def _trim(self) -> None:
        """Forget buffered data and bookkeeping that no window can need any more."""
        t_keep = self.kfs[0].t - 2.0
        self.imu.trim_before(t_keep)
        for b in self.aiding.values():
            b.trim_before(t_keep, slack_s=2.0)
        if self._required:
            self._required = {t for t in self._required if t > self.kfs[-1].t - 1e-9}
        for j in [j for j in self.node_t if j in self._emitted_bias and not self.estimate.exists(B(j))]:
            del self.node_t[j]
            self._emitted_bias.discard(j)

    # ------------------------------------------------------------------ the IMU-rate state
    def _reset_tail(self) -> None:
        rec = self._newest[0]
        g = self._g_last if self._g_last is not None else self.imu_model.gtsam_gravity(rec.p_w[None], rec.p_w[None])[0]
        self._tail = gtsam.PreintegratedImuMeasurements(self.imu_model.params(g), gtsam.imuBias.ConstantBias())
        self._tail_t = rec.t_s
        seg = self.imu.samples_between(rec.t_s, self.imu.t_last)
        if len(seg):
            self._extend_tail(seg.t_s, seg.dt_s, seg.gyro_radps, seg.accel_mps2, report=False)

    def _extend_tail(self, t, dt, w, f, report: bool = True) -> None:
        if self._tail is None:
            return
        half = 0.5 * np.column_stack([w[:, 1] * f[:, 2] - w[:, 2] * f[:, 1], w[:, 2] * f[:, 0] - w[:, 0] * f[:, 2],
                                      w[:, 0] * f[:, 1] - w[:, 1] * f[:, 0]])  # rotation within a sample
        for k in range(len(t)):
            d = t[k] - max(t[k] - dt[k], self._tail_t)
            if d <= 0:
                continue
            self._tail.integrateMeasurement(f[k] + half[k] * d, w[k], d)
            self._tail_t = float(t[k])
        if report and self.oo.propagated_every:
            self._n_prop += len(t)
            if self._n_prop >= self.oo.propagated_every:
                self._n_prop = 0
                est = self.propagated()
                if est is not None:
                    self.sink.propagated_state(propagated_row(self.frame, est))

    # ------------------------------------------------------------------ failures
    def _anchor_keys(self, kf: _Kf, jb: int) -> list:
        """The newest keyframe, its bias node, the turn-on bias, the blocks' untimed variables and, of
        each kind of timed block variable, the newest one that has begun by the keyframe (the current
        calibration node ``O(j)``: the factors after the anchor go on it, and the non-holonomic
        constraint's rows alone leave its scale factor undetermined)."""
        keys = [X(kf.g), V(kf.g), B(jb)] + ([M0] if M0 in self.key_time else [])
        newest: dict[str, tuple] = {}
        for k, t in self.key_time.items():
            c = chr(gtsam.Symbol(k).chr())
            if c in BACKBONE_CHARS:
                continue
            if t is None:
                keys.append(k)
            elif t <= kf.t + 1e-9 and (c not in newest or t > newest[c][0]):
                newest[c] = (t, k)
        keys += [k for _, k in newest.values()]
        return keys

    def _store_anchor(self, kf: _Kf, jb: int, keys: list, joint, query: bool = True) -> None:
        """Keep the newest state and its marginal sigmas (what a re-anchored smoother starts from);
        ``query`` False: do not ask the smoother (it failed), the other variables keep their last sigmas."""
        est = self.estimate
        blocks = (self._last_window.blocks if self._last_window is not None else []) + self._startup_blocks
        getters = {k: getter_of(chr(gtsam.Symbol(k).chr()), blocks) for k in keys}
        vals = gtsam.Values()
        sig = {}
        col = 0
        for n, k in enumerate(keys):
            v = getattr(est, getters[k])(k)
            vals.insert(k, v)
            d = 6 if getters[k] in ("atPose3", "atConstantBias") else len(np.atleast_1d(v))
            if joint is not None and n < 3:
                sig[k] = np.sqrt(np.maximum(np.diag(joint[col:col + d, col:col + d]), 1e-18))
            elif query and joint is not None and (self._anchor_refresh_due() or k not in self._anchor_sig):
                sig[k] = np.sqrt(np.maximum(np.diag(self.smoother.covariance(k)), 1e-18))  # slow-moving: now and then
            elif k in self._anchor_sig:
                sig[k] = self._anchor_sig[k]
            col += d
        self._anchor_sig = sig
        self._anchor = _Anchor(kf, jb, vals, sig, {k: self.key_time.get(k) for k in keys}, getters)

    def _anchor_refresh_due(self) -> bool:
        """Whether the anchor's slow-moving sigmas (calibration nodes, turn-on bias, receiver bias) are
        read again: every 100th update, on the cycle's phase 8 -- each read walks the
        Bayes tree (8 ms with 10 Hz keyframes), and they change little in 10 s (a re-anchor starts
        from sigmas at most that old: larger, so conservative)."""
        return (self.stats.updates + 1) % 100 == 8

    def _diagnose(self, exc, t_new: float) -> str:
        """What failed: the variable, its time and the aiding streams missing around it."""
        msg = str(exc)
        m = _SYMBOL_RE.search(msg)
        t = t_new
        what = "the system"
        if m:
            c, i = m.group(1).lower(), int(m.group(2))
            tk = self.key_time.get(gtsam.symbol(c, i))
            t = t_new if tk is None else tk
            what = f"the {_KINDS.get(c, 'variable')} {c}{i} at t = {t:.3f} s"
        missing = [n for n, b in self.aiding.items() if not len(b.times_in(t - 10.0, t + 10.0))]
        why = (f"no {' and no '.join(missing)} within 10 s" if missing
               else "its information is numerically zero or negative (check sigmas and units)")
        kind = "indeterminate linear system" if "ndetermina" in msg else type(exc).__name__
        return f"online update at t = {t_new:.3f} s failed ({kind}): {what} is not determined; {why}"

    def _excluded(self, name: str, t: float) -> bool:
        return name in self._disabled or name in self._exclude or self._quarantine.get(name, -np.inf) > t

    def _recover(self, exc, t_new: float) -> None:
        """Log the failure and go on: re-anchor on the last good marginals; if the same keyframe fails
        again, find the block whose factors make it fail (the update without each contributing block in
        turn), leave that block out for ``quarantine_s`` (for good the second time); if none is to
        blame, skip the keyframe's aiding factors; a third failure restarts."""
        text = self._diagnose(exc, t_new)
        self._fail_streak += 1
        contributors = list(self._contributors)
        self._due.update(getattr(self, "_due_backup", {}))  # the factors of the failed update are due again
        if self._fail_streak == 1:
            self._log_recovery(t_new, text, "re-anchored on the last good marginals")
            self._reanchor()
        elif self._fail_streak == 2:
            culprit = self._find_culprit(t_new, contributors)
            if culprit is not None:
                if culprit in self._offences:
                    self._disabled.add(culprit)
                    what = f"block {culprit} is to blame and is left out of the online mode from now on (second time)"
                else:
                    self._offences.add(culprit)
                    self._quarantine[culprit] = t_new + self.oo.quarantine_s
                    what = f"block {culprit} is to blame and is left out for {self.oo.quarantine_s:g} s"
                self._log_recovery(t_new, text, "re-anchored; " + what)
            else:
                self._log_recovery(t_new, text, "re-anchored; the aiding factors due at this keyframe are skipped")
                self._reanchor(skip_aiding_to=t_new)
        else:
            self._log_recovery(t_new, text, "restarted (new start-up)")
            self._restart(t_new)

    def _log_recovery(self, t_new: float, text: str, action: str) -> None:
        log.warning("%s; %s", text, action)
        self.stats.recoveries.append({"t_s": t_new, "message": text, "action": action})

    def _find_culprit(self, t_new: float, contributors: list) -> str | None:
        """The block without whose factors the keyframe at ``t_new`` goes in (the update is then kept)."""
        due = dict(self._due)
        for name in contributors:
            self._due.update(due)
            self._reanchor()
            self._exclude = {name}
            try:
                wall0, cpu0 = time.perf_counter(), time.thread_time()
                info = self._add_keyframe(self.kfs[-1], t_new)
            except (RuntimeError, MarginalisationError, ValueError, _NewKind):
                continue
            finally:
                self._exclude = set()
            self._fail_streak = 0
            self._t_released = max(self._t_released, t_new)
            self._after_update(t_new, wall=(wall0, cpu0), info=info)
            return name
        self._due.update(due)
        return None

    def _flush_pending(self, values: gtsam.Values, t_avail: float) -> None:
        """Write pending lag outputs from ``values`` (no covariance: the smoother is being replaced)."""
        def none(k):
            return None

        while self._pending_lag:
            k = self._pending_lag.popleft()
            if values.exists(X(k.g)):
                jb = bias_node(k.t, self.t_origin, self.opt.keyframes.bias_interval_s)
                self.sink.keyframe(self._record(values, X(k.g), V(k.g), B(jb), k.t, t_avail, none), "lag")

    def _reanchor(self, skip_aiding_to: float | None = None, gap: tuple | None = None) -> None:
        """A new smoother holding the anchor state with priors from its marginals.

        ``gap = (t_before, t_after)``: the IMU is missing in between; the anchor is carried across at
        constant velocity with its sigmas grown by the unknown motion, to a new keyframe at ``t_after``.
        """
        a = self._anchor
        old_estimate = self.estimate
        t_avail = self.imu.t_last
        self._flush_pending(old_estimate, t_avail)
        vals = gtsam.Values()
        factors = []
        oo = self.oo
        kf = a.kf
        shift = {}
        if gap is not None:
            tau = gap[1] - gap[0]
            kf = _Kf(self._g_next, gap[1])
            self._g_next += 1
            pose = a.values.atPose3(X(a.kf.g))
            v = a.values.atVector(V(a.kf.g))
            shift[X(a.kf.g)] = (X(kf.g), gtsam.Pose3(pose.rotation(), pose.translation() + v * tau))
            shift[V(a.kf.g)] = (V(kf.g), v)
            s_att = oo.gap_rate_radps * tau
            s_acc = oo.gap_accel_mps2
            grow = {X(a.kf.g): np.array([s_att] * 3 + [0.5 * s_acc * tau**2] * 3), V(a.kf.g): np.full(3, s_acc * tau)}
        else:
            grow = {}
        self.smoother = self._new_smoother()
        self.key_time = {}
        self._last_use = {}
        self._lin_records = {}
        for k in a.values.keys():
            nk, val = shift.get(k, (k, getattr(a.values, a.getters[k])(k)))
            s = a.sigmas.get(k)
            if s is None:
                s = np.full(6 if a.getters[k] in ("atPose3", "atConstantBias") else len(np.atleast_1d(val)), 1.0)
            if k in grow:
                s = np.sqrt(s**2 + grow[k] ** 2)
            t = kf.t if k in shift or chr(gtsam.Symbol(k).chr()) in "xvb" else a.times.get(k)
            vals.insert(nk, val)
            noise = gtsam.noiseModel.Diagonal.Sigmas(s)
            if a.getters[k] == "atPose3":
                factors.append(gtsam.PriorFactorPose3(nk, val, noise))
            elif a.getters[k] == "atConstantBias":
                factors.append(gtsam.PriorFactorConstantBias(nk, val, noise))
            else:
                factors.append(gtsam.PriorFactorVector(nk, np.asarray(val, float), noise))
            self._set_time(nk, t)
            if t is not None and chr(gtsam.Symbol(nk).chr()) not in BACKBONE_CHARS:
                self._use(nk, kf.t)  # a block variable in use at the anchor keyframe
        self.smoother.update(factors, vals)
        self.estimate = self.smoother.estimate()
        self.kfs = deque([kf])
        self.node_t = {a.node: self.node_t.get(a.node, a.kf.t)}
        self._emitted_bias = set()
        if gap is not None:
            self._pending_lag.append(_Kf(kf.g, kf.t))
        for name in self._due:
            self._due[name] = max(self._due[name], kf.t, skip_aiding_to if skip_aiding_to is not None else -np.inf)
        self._classified_to = max(self._classified_to, kf.t)
        self._t_released = max(self._t_released, kf.t)
        self._after_update(kf.t, wall=None)

    def _bridge_gap(self, t_before: float, t_after: float) -> None:
        """An IMU gap: re-anchor across it when short, start again after it when long."""
        tau = t_after - t_before
        text = (f"IMU data missing for {tau:.3f} s after t = {t_before:.3f} s: the motion across the gap is unknown "
                "(no IMU samples)")
        if tau <= self.oo.max_bridge_s:
            log.warning("%s; the state is carried across at constant velocity with its uncertainty grown", text)
            self.stats.recoveries.append({"t_s": t_after, "message": text, "action": "bridged (re-anchored)"})
            self._reanchor(gap=(t_before, t_after))
        else:
            log.warning("%s; longer than online.max_bridge_s = %g s: starting again after it", text, self.oo.max_bridge_s)
            self.stats.recoveries.append({"t_s": t_after, "message": text, "action": "restarted (new start-up)"})
            self._restart(t_after - 1e-9)

    def _restart(self, t: float) -> None:
        """Write what is pending, drop the smoother and start up again from the data after ``t``."""
        if self.phase == "run":
            self._flush_pending(self.estimate, self.imu.t_last)
        self.stats.restarts += 1
        released = self._t_released
        self._reset_solver_state()
        self._t_released = released
        self._t_init_attempt = -np.inf
        self.imu.drop_until(t)  # a sample spanning a gap becomes the first one: its interval is not used
        for b in self.aiding.values():
            b.trim_before(t)

    def _clock_reset(self, t_new: float, t_prev: float) -> None:
        """The IMU clock jumped backwards: everything so far belongs to another time base."""
        log.warning("IMU time jumped back from %.3f s to %.3f s (a clock reset): starting again on the new time base",
                    t_prev, t_new)
        self.stats.recoveries.append({"t_s": t_new, "message": f"IMU time jumped back from {t_prev:.3f} s to {t_new:.3f} s",
                                      "action": "restarted (new start-up)"})
        if self.phase == "run":
            self._flush_pending(self.estimate, t_prev)
        self.stats.restarts += 1
        self._reset_solver_state()
        self._t_released = -np.inf
        self.imu = ImuBuffer()
        for name in list(self.aiding):
            self.aiding[name] = AidingBuffer(name)

    # ------------------------------------------------------------------ end
    def close(self) -> dict:
        """End of the stream: the remaining keyframes are written with the final estimate."""
        if self._closed:
            return self.summary()
        if self.phase == "init" and len(self.imu) >= 2:
            self._t_init_attempt = -np.inf
            self._start(self.imu.t_last)
        if self.phase == "run":
            self._t_released_final = self.imu.t_last
            while self.phase == "run" and self._step(self.imu.t_last):
                pass
            if self.phase == "run":
                self._emit_due(self.kfs[-1].t, everything=True)
        self._closed = True
        return self.summary()

    def summary(self) -> dict:
        """Latency percentiles and counters (the ``online`` section of ``summary.json``)."""
        s = self.stats
        return {
            "lag_s": self.oo.lag_s, "engine": self.oo.engine, "factorization": self.oo.factorization,
            "max_delay_s": self.oo.max_delay_s, "updates": s.updates,
            "latency_ms": self.latency.summary(), "work_ms": self.work.summary(),
            "late_dropped": s.late_dropped, "rejected": s.rejected, "recoveries": s.recoveries, "restarts": s.restarts,
            "irls_replacements": s.irls_replacements, "dropped_factors": s.dropped_factors,
            "blocks_quarantined": dict(self._quarantine), "blocks_disabled": sorted(self._disabled),
            "window_skips": s.window_skips, "notes": list(self.notes),
            "startup": {"attempts": s.init_attempts, "wall_s": s.init_wall_s, "startups": s.startups},
        }


class LatencyHistogram:
    """Update latencies in logarithmic bins (0.1 % wide, 1 us to 100 s): percentiles in bounded memory."""

    def __init__(self):
        self._edges = np.geomspace(1e-3, 1e5, 18000)  # ms
        self._counts = np.zeros(len(self._edges) + 1, np.int64)
        self.n, self.total, self.max = 0, 0.0, 0.0

    def add(self, ms: float) -> None:
        self._counts[np.searchsorted(self._edges, ms)] += 1
        self.n += 1
        self.total += ms
        self.max = max(self.max, ms)

    def percentile(self, q: float) -> float:
        k = int(np.searchsorted(np.cumsum(self._counts), q / 100.0 * self.n, side="left"))
        return float(self._edges[min(k, len(self._edges) - 1)])

    def summary(self) -> dict:
        if not self.n:
            return {}
        return {**{f"p{q:g}": self.percentile(q) for q in (50, 90, 99, 99.9)}, "max": self.max, "mean": self.total / self.n}


class _NewKind(Exception):
    """A block brought a kind of variable the smoother's relinearisation settings do not name."""


def linearization_moved(A0: np.ndarray, b0: np.ndarray, A1: np.ndarray, b1: np.ndarray, tol: float) -> bool:
    """Whether a rebuilt linearised factor ``(A1, b1)`` (whitened, at the current estimate) differs
    materially from the one in the smoother, ``(A0, b0)`` (the same factor carried to the current
    estimate: its Jacobian, and its residual moved along it).

    Both are measured in the factor's own whitened units, row by row:

    - the residual: ``|b1 - b0| > tol`` sigmas (the old linearisation mispredicts the residual at the
      current estimate by that much);
    - the Jacobian: ``|A1 - A0| > tol * max(1, |A0|)`` for a row's 2-norm, i.e. the change of the
      residual the row predicts for a step that moves it by one sigma (``|A0 dx| = 1``) is more than
      ``tol`` sigmas.  A robust weight that changed by ``w1 / w0`` moves the row by
      ``|sqrt(w1 / w0) - 1|``.  Relative, this does not scale with the Jacobian's own size: the
      constraint's rows on the attitude are ``speed / sigma`` per radian, and an absolute threshold
      replaced all of them after any attitude change of ``tol * sigma / speed`` (5e-5 rad at 20 m/s).
      Rows weaker than one sigma per unit step keep the absolute threshold.
    """
    if A0.shape != A1.shape or b0.shape != b1.shape:
        return True
    if np.max(np.abs(b1 - b0), initial=0.0) > tol:
        return True
    scale = np.maximum(np.linalg.norm(A0, axis=1), 1.0)
    return bool(np.any(np.linalg.norm(A1 - A0, axis=1) > tol * scale))


def _tangent_dim(values: gtsam.Values, key: int, getter: str) -> int:
    v = getattr(values, getter)(key)
    if getter in ("atPose3", "atConstantBias"):
        return 6
    if getter in ("atRot3", "atPoint3", "atUnit3"):
        return 3
    if getter == "atPose2":
        return 3
    if getter in ("atDouble",):
        return 1
    return len(np.atleast_1d(v))


def propagated_row(frame, est: NavEstimate) -> dict:
    """A row of ``propagated.csv``: the IMU-rate state (working frame) and its 1-sigma."""
    lat, lon, h = frame.w_to_geodetic(est.p_w)
    row = {"t_s": est.t_s, "lat_deg": float(lat), "lon_deg": float(lon), "h_m": float(h),
           "e_m": est.p_w[0], "n_m": est.p_w[1], "u_m": est.p_w[2],
           "vx_w_mps": est.v_w[0], "vy_w_mps": est.v_w[1], "vz_w_mps": est.v_w[2]}
    if est.P is not None:
        s = np.sqrt(np.maximum(np.diag(est.P), 0.0))
        names = ("sigma_rx_rad", "sigma_ry_rad", "sigma_rz_rad", "sigma_px_m", "sigma_py_m", "sigma_pz_m",
                 "sigma_vx_w_mps", "sigma_vy_w_mps", "sigma_vz_w_mps")
        row.update({n: float(x) for n, x in zip(names, s, strict=True)})
    return row


# ================================================================== replaying a recording

def _events(rec: Recording, options: RunOptions):
    """Arrival order of a recording's measurements: ``(arrival_s, kind, payload)``, IMU first on ties."""
    from .graph.gnss_block import withhold_outages

    lat = options.online.replay_latency_s
    ev = []
    if rec.gnss is not None and rec.config.gnss is not None:
        g = withhold_outages(rec.gnss, options.gnss.outages)
        for m in range(len(g.t_s)):
            ev.append((float(g.t_s[m]) + lat, 1, "gnss", m))
        gnss = g
    else:
        gnss = None
    for name, s in rec.streams.items():
        for m in range(len(s.t_s)):
            ev.append((float(s.t_s[m]) + lat, 1, name, m))
    ev.sort(key=lambda e: (e[0], e[1]))
    return ev, gnss


def replay(rec: Recording, options: RunOptions, sink=None, progress: bool = False, imu_chunk: int = 10):
    """Play a recording through an :class:`OnlineNavigator` in arrival order; returns the navigator (closed).

    IMU samples are pushed in chunks of at most ``imu_chunk`` samples and never past the arrival of
    the next aiding measurement, which arrives ``online.replay_latency_s`` after its time stamp.
    With ``online.realtime`` the replay waits for the wall clock to reach each sample's time.
    """
    from tqdm.auto import tqdm

    nav = OnlineNavigator(rec.config, rec.frame, options, sink=sink, streams=list(rec.streams))
    events, gnss = _events(rec, options)
    imu = rec.imu
    n = len(imu.t_s)
    k = 0
    realtime = options.online.realtime
    wall0, t0 = time.perf_counter(), float(imu.t_s[0])
    bar = tqdm(total=float(imu.t_s[-1] - imu.t_s[0]), disable=not progress, unit="s", desc="online", leave=False,
               bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s [{elapsed}<{remaining}]")
    shown = t0

    def pace(t):
        if realtime:
            lag = (t - t0) - (time.perf_counter() - wall0)
            if lag > 0:
                time.sleep(lag)

    def push_imu_until(t_arrival):
        nonlocal k, shown
        while k < n and imu.t_s[k] <= t_arrival:
            e = int(min(n, k + imu_chunk, np.searchsorted(imu.t_s, t_arrival, side="right")))
            pace(float(imu.t_s[e - 1]))
            nav.push_imu(imu.t_s[k:e], imu.gyro_radps[k:e], imu.accel_mps2[k:e], imu.dt_s[k:e])
            k = e
            if imu.t_s[k - 1] - shown >= 10.0:
                bar.update(float(imu.t_s[k - 1] - shown))
                shown = float(imu.t_s[k - 1])

    for t_arr, _, name, m in events:
        push_imu_until(t_arr)
        pace(t_arr)
        if name == "gnss":
            nav.push_gnss(gnss.select(np.array([m])))
        else:
            from .graph.streaming import select_epochs
            nav.push(name, select_epochs(rec.streams[name], np.array([m])))
    push_imu_until(np.inf)
    bar.close()
    nav.close()
    return nav


class _Table:
    """What :func:`fgnav.report.plots.plot_solution` reads of a solution, from a written trajectory.csv."""

    def __init__(self, tab):
        self._tab = tab

    def navigation_table(self):
        return self._tab


def table_view(tab):
    """A written ``trajectory.csv`` (DataFrame) seen as a solution by the plots."""
    return _Table(tab)


def run_online(dataset, out_dir=None, options: RunOptions | None = None, progress: bool | None = None,
               keep_solution: bool = True):
    """Replay a dataset through the online mode; write its outputs when ``out_dir`` is given.

    Returns ``(solution, summary)`` like :func:`fgnav.pipeline.run`; the solution is the causal one
    (``trajectory.csv``), or None when ``keep_solution`` is false (then nothing grows in memory with
    the length of the recording).
    """
    from . import __version__
    from .evaluate import gnss_outages, gnss_withheld
    from .io.dataset import read_dataset
    from .integrity.online import IntegrityMonitor
    from .io.stream_outputs import FolderSink, MemorySink

    options = options or RunOptions(mode="online")
    progress = options.progress if progress is None else progress
    t_start = time.perf_counter()
    rec = dataset if isinstance(dataset, Recording) else read_dataset(dataset, with_truth=False)
    t_read = time.perf_counter()
    mem = MemorySink(rec.frame) if (keep_solution or out_dir is None) else None
    folder = FolderSink(out_dir, rec.frame, propagated=options.online.propagated_every > 0) if out_dir is not None else None
    sink = _Tee(folder, mem) if folder is not None and mem is not None else (folder or mem)
    monitor = sink = IntegrityMonitor(sink, options.integrity)  # a status with every update (docs/integrity.md)
    ok = False
    try:
        nav = replay(rec, options, sink, progress=progress)
        ok = True
    finally:
        if not ok and folder is not None:
            folder.close(None, ok=False)
    t_done = time.perf_counter()
    integrity = monitor.report()
    duration = rec.t_end_s - rec.t_start_s
    processing = t_done - t_read
    _, used = _events(rec, options)
    if used is not None and "gnss" in options.aiding.withhold_after_s:  # --without gnss --after T: not used after T
        used = used.select(used.t_s <= options.aiding.withhold_after_s["gnss"])
    peak = psutil.Process().memory_info().rss / 2**20
    try:
        import resource
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    except (ImportError, OSError):
        pass
    online = nav.summary()
    summary = {
        "fgnav_version": __version__,
        "dataset": {"name": rec.config.name, "source": rec.source, "t_start_s": rec.t_start_s, "t_end_s": rec.t_end_s,
                    "duration_s": duration, "imu_samples": len(rec.imu),
                    "gnss_epochs_total": 0 if rec.gnss is None else len(rec.gnss),
                    "gnss_epochs_used": 0 if used is None else len(used.t_s) - sum(nav.stats.late_dropped.values())},
        "origin": {"lat_deg": rec.frame.lat0_deg, "lon_deg": rec.frame.lon0_deg, "h_m": rec.frame.h0_m},
        "mode": "online",
        "options": options.model_dump(mode="json"),
        "alignment": nav.alignment,
        "solver": {"keyframes": online["updates"] + sum(s["keyframes"] for s in online["startup"]["startups"]),
                   "engine": online["engine"], "factorization": online["factorization"]},
        "online": online,
        "timings_s": {"read_s": t_read - t_start, "processing_s": processing, "total_s": t_done - t_start,
                      "startup_s": online["startup"]["wall_s"]},
        "real_time_factor": duration / processing if processing > 0 else None,
        "peak_memory_mb": peak,
        "gnss_withheld": gnss_withheld(options, rec.t_end_s),
        "gnss_outages": [list(o) for o in gnss_outages(used.t_s, t_end_s=rec.t_end_s)] if used is not None else [],
        "diagnostics": online["notes"] + [r["message"] + "; " + r["action"] for r in online["recoveries"]],
        "notes": list(rec.notes),
        "integrity": integrity,
    }
    if folder is not None:
        folder.close(summary, ok=True)
    sol = mem.solution("lag") if mem is not None else None
    if sol is not None:
        sol.method = "online"
        sol.alignment = nav.alignment
        sol.stats.update(online=online)
        sol.diagnostics += summary["diagnostics"]
    return sol, summary


class _Tee:
    """Both sinks at once."""

    def __init__(self, *sinks):
        self.sinks = sinks

    def __getattr__(self, name):
        def call(*a, **k):
            for s in self.sinks:
                getattr(s, name)(*a, **k)
        return call


def run_method(rec: Recording, opt: RunOptions, kopt=None):
    """The online mode as a method of :mod:`fgnav.compare`: ``fn(recording, run_options, kalman_options) -> Solution``.

    Replays ``rec`` with ``opt`` (its ``online`` section: lag, engine, ...) and returns the causal
    solution: each keyframe as it was estimated ``opt.online.lag_s`` after it.
    """
    o = opt.model_copy(deep=True)
    o.mode = "online"
    o.progress = False
    sol, _ = run_online(rec, None, o, progress=False)
    return sol
