"""Graph assembly: keyframes, variables and every factor -- the one place used by every solver mode.

The problem is an inertial backbone plus one :class:`~fgnav.graph.blocks.SensorBlock` per aiding
sensor (GNSS, ...).

Backbone variables (GTSAM symbols)
----------------------------------
``X(i)``  body pose ``(R_wb, p_w)`` at keyframe ``i`` (Pose3; working frame, metres)
``V(i)``  body velocity ``v_w`` at keyframe ``i`` [m/s]
``B(j)``  IMU bias node ``j`` ([accel m/s^2, gyro rad/s], body frame), constant over its span
``M(0)``  turn-on (constant) part of the IMU bias, when a bias component is Gauss-Markov

Backbone factors
----------------
- ``gtsam.ImuFactor`` between consecutive keyframes (exact Earth-fixed mechanisation, see
  :mod:`fgnav.sensors.imu`);
- IMU bias process: Gauss-Markov ``B(j+1) - phi B(j) - (1 - phi) M = w`` or random walk, and the
  turn-on prior -- exactly linear, built once;
- loose priors on the first pose and velocity (they only regularise; their sigmas are options).

Each block adds its variables and factors (see :mod:`fgnav.graph.gnss_block`).
"""
from __future__ import annotations

import logging

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, M, V, X

from .. import registry
from ..errors import ConfigError, FgnavError, InitialisationError, UnderconstrainedError
from ..options import RunOptions
from ..recording import Recording
from ..sensors.imu import ImuModel
from .blocks import SensorBlock, speed_evidence, value_of
from .context import BlockContext
from .gauge import StartGauge, needs_gauge
from .gnss_block import GnssBlock
from .imu_backbone import MAX_IMU_GAP_S, bias_prior_factors, bias_process_factor  # re-exported (fgnav.online)
from .imu_scale import ImuScaleBlock, effective_bias_key
from .initial import WindowedInitializer
from .keyframes import choose_keyframes
from .vehicle import VehicleCalibration

log = logging.getLogger("fgnav")

_BACKBONE_KINDS = {"x": "pose", "v": "velocity", "b": "IMU bias", "m": "IMU turn-on bias"}
_BACKBONE_GETTERS = {"x": "atPose3", "v": "atVector", "b": "atConstantBias", "m": "atConstantBias"}


def build_blocks(rec: Recording, options: RunOptions, with_imu: bool = True, skipped: dict | None = None) -> list[SensorBlock]:
    """The sensor blocks a recording calls for (one per configured aiding sensor not in ``options.without``),
    with the vehicle calibration they share (:class:`~fgnav.graph.vehicle.VehicleCalibration`, just
    before the first block that uses it) -- the one place blocks are made.

    ``with_imu`` False: the blocks that need an IMU are left out.  ``skipped``: a block that cannot be
    built (too little data on a short stretch of a stream: an online window) is left out and its reason
    recorded there instead of raising.
    """
    sensors = registry.SENSORS  # read when called: a test may add a sensor
    withheld_after = [s.name for s in sensors if s.withheld_after]
    unknown = set(options.without) - {s.name for s in sensors}
    if unknown:
        raise ConfigError(f"--without {', '.join(sorted(unknown))}: unknown sensor; known: {', '.join(s.name for s in sensors)}")
    not_after = sorted(set(options.aiding.withhold_after_s) - set(withheld_after))
    if not_after:
        raise ConfigError(f"cannot withhold {', '.join(not_after)} after a time; sensors that can: {', '.join(withheld_after)}")
    skip = set(options.without) | (set() if options.zupt.enabled else {"zupt"})
    skip |= set() if with_imu else {s.name for s in sensors if s.needs_imu}
    blocks, users = [], []
    for sensor in sensors:
        if sensor.name in skip or not sensor.present(rec):
            continue
        try:
            block = sensor.block(rec, options)
        except (FgnavError, ValueError, KeyError, IndexError) as exc:  # too little data on a short stretch
            if skipped is None:
                raise
            skipped[sensor.name] = str(exc)
            continue
        if sensor.vehicle:
            users.append(len(blocks))
        blocks.append(block)
    if users:
        odo = next((b for b in blocks if b.name == "odometer"), None)
        vehicle = VehicleCalibration(rec, options, with_odometer=odo is not None,
                                     delay_s=odo.online_delay_s() if odo is not None else 0.0)
        blocks.insert(users[0], vehicle)
    return blocks


class BlockHost:
    """What every backbone (inertial :class:`Problem`, IMU-less :class:`~fgnav.graph.kinematic.KinematicProblem`)
    offers about its variables: the blocks by name, and for any key its kind, time and accessor.

    A subclass sets ``blocks``, ``t_kf`` and the class attributes ``BACKBONE_KINDS`` /
    ``BACKBONE_GETTERS`` (symbol character -> kind / ``gtsam.Values`` accessor) and implements
    :meth:`backbone_time` for its own symbols; the blocks' variables are answered by the blocks.
    """

    BACKBONE_KINDS: dict[str, str] = {}
    BACKBONE_GETTERS: dict[str, str] = {}

    def block(self, name: str) -> SensorBlock | None:
        """The sensor block called ``name``, or None."""
        return next((b for b in self.blocks if b.name == name), None)

    @property
    def gnss(self) -> GnssBlock | None:
        return self.block("gnss")

    def backbone_time(self, c: str, i: int) -> float:
        """Time [s] of the backbone variable ``c i``."""
        raise NotImplementedError

    def block_context(self, t_origin: float | None) -> BlockContext:
        """What the blocks attach to (:class:`~fgnav.graph.context.BlockContext`): the keyframes, the
        vehicle calibration, every block's speed evidence, a rough position from GNSS."""
        gnss = self.block("gnss")
        return BlockContext(self.t_kf, self.node_of, t_origin, self.imu, self.frame, self.opt,
                            vehicle=self.block("vehicle"), speed_evidence=speed_evidence(self.blocks),
                            position_guess=gnss.position_guess if gnss is not None else None)

    def block_factors(self, values: gtsam.Values, i0: int, i1: int, first: bool):
        """Every block's factors over keyframes ``i0..i1``: static ones, then those linearised at ``values``."""
        for b in self.blocks:
            yield from b.static_factors(i0, i1, first)
            yield from b.linearized_factors(values, i0, i1)

    def insert_block_initial(self, values: gtsam.Values, i0: int, i1: int) -> None:
        """Let every block insert initial values of its variables touched by keyframes ``i0..i1``."""
        for b in self.blocks:
            b.insert_initial(values, i0, i1)

    def update_weights(self, values: gtsam.Values) -> float:
        """Recompute every block's robust weights; return the largest change."""
        return max((b.update_weights(values) for b in self.blocks), default=0.0)

    def linearization_point(self, values: gtsam.Values) -> list:
        """What the linearised factors depend on, per block (in measurement sigmas)."""
        return [b.linearization_point(values) for b in self.blocks]

    def key_info(self, key: int) -> tuple[str, int, float]:
        """``(kind, index, t_s)`` of a variable key, for diagnostics."""
        s = gtsam.Symbol(key)
        c, i = chr(s.chr()), int(s.index())
        if c in self.BACKBONE_KINDS:
            return self.BACKBONE_KINDS[c], i, float(self.backbone_time(c, i))
        for b in self.blocks:
            if c in b.key_kinds():
                t = b.key_time(c, i)
                return b.key_kinds()[c], i, float(self.t_kf[0] if t is None else t)
        return c, i, float(self.t_kf[0])

    def getter(self, key: int) -> str:
        """Name of the ``gtsam.Values`` accessor for a key (``atPose3``, ``atVector``, ...)."""
        c = chr(gtsam.Symbol(key).chr())
        if c in self.BACKBONE_GETTERS:
            return self.BACKBONE_GETTERS[c]
        for b in self.blocks:
            g = b.key_getters()
            if c in g:
                return g[c]
        raise KeyError(f"no accessor known for variable {c}{gtsam.Symbol(key).index()}")

    def subset(self, values: gtsam.Values, keys) -> gtsam.Values:
        """Values restricted to ``keys``."""
        out = gtsam.Values()
        for k in keys:
            out.insert(k, value_of(values, k, self.getter(k)))
        return out


class Problem(BlockHost):
    """A recording turned into GTSAM variables and factors.

    Parameters
    ----------
    rec : Recording
        Validated input.
    options : RunOptions
        Keyframe, sensor and prior settings.
    blocks : list of SensorBlock, optional
        Aiding sensors; by default :func:`build_blocks`.
    """

    def __init__(self, rec: Recording, options: RunOptions, blocks: list[SensorBlock] | None = None):
        self._setup(rec, options, blocks)
        imu = self.imu
        if self.block("gnss") is None:  # VIO without GNSS: the gauge is fixed at the start
            if not needs_gauge(self):
                raise InitialisationError("no GNSS stream and no camera: nothing to anchor the trajectory (odometry "
                                          "without GNSS needs a camera: docs/camera-lidar.md#visual-inertial-odometry-without-gnss)")
            self.gauge = StartGauge(self)
        t0, t1 = float(imu.t_s[0]), float(imu.t_s[-1])
        required = np.unique(np.concatenate([b.required_epochs() for b in self.blocks]))
        required = required[(required >= t0) & (required <= t1)]
        kopt = options.keyframes
        self.t_kf = choose_keyframes(t0, t1, required, kopt.max_interval_s, kopt.min_interval_s)
        self.K = len(self.t_kf)
        self._check_imu_coverage()

        # bias nodes: interval i uses node node_of[i]; node j starts at keyframe node_kf[j]
        rel = (self.t_kf[:-1] - self.t_kf[0]) / kopt.bias_interval_s
        raw = np.floor(rel + 1e-9).astype(int)
        _, self.node_of = np.unique(raw, return_inverse=True)
        self.J = int(self.node_of.max()) + 1
        self.node_kf = np.array([int(np.flatnonzero(self.node_of == j)[0]) for j in range(self.J)])
        self.t_node = self.t_kf[self.node_kf]
        self.ctx = self.block_context(None)

        for b in self.blocks:
            b.attach(self.ctx)

        # IMU: gravity from a rough position guess; refreshed by the solvers as the estimate moves
        p_kf = (self.gnss.position_guess if self.gauge is None else self.gauge.position_guess)(self.t_kf)
        self.g_mid = self.imu_model.gtsam_gravity(p_kf[:-1], 0.5 * (p_kf[:-1] + p_kf[1:]))
        zero = gtsam.imuBias.ConstantBias()
        self.pims, self.params = self.imu_model.preintegrate(imu, self.t_kf, self.g_mid, [zero] * (self.K - 1))
        self.ctx.pims = self.pims
        # IMU scale factors as states: each interval's factor on its effective bias w(i) (docs/calibration.md)
        scale = ImuScaleBlock(self, options.aiding.imu_scale) if options.aiding.imu_scale.estimate else None
        self._imu_factors = [
            gtsam.ImuFactor(X(i), V(i), X(i + 1), V(i + 1),
                            B(int(self.node_of[i])) if scale is None else effective_bias_key(i), self.pims[i])
            for i in range(self.K - 1)
        ]
        if scale is not None:
            scale.attach(self.ctx)
            self.blocks.append(scale)
        self._bias_factors = self._build_bias_factors()

    def _setup(self, rec: Recording, options: RunOptions, blocks: list[SensorBlock] | None) -> None:
        """What every problem holds before its keyframes exist: input, options, IMU model, blocks."""
        self.rec = rec
        self.opt = options
        self.frame = rec.frame
        self.imu = rec.imu
        self.imu_model = ImuModel(rec.config.imu.noise, rec.frame)
        self.bias_proc = self.imu_model.bias
        self.use_M = bool(self.bias_proc.is_gauss_markov.any())
        self.blocks = build_blocks(rec, options) if blocks is None else blocks
        #: the start-of-trajectory gauge when nothing anchors the trajectory (fgnav.graph.gauge), else None
        self.gauge = None

    @classmethod
    def window(cls, rec: Recording, options: RunOptions, t_kf: np.ndarray, node_of: np.ndarray,
               t_origin: float | None = None) -> Problem:
        """The blocks of a stretch of a stream, attached to given keyframes (the online mode's view).

        Unlike a full problem it has no backbone factors (the online smoother builds those as
        keyframes arrive) and needs no GNSS; a block that cannot be built or attached on so short a
        stretch is left out (``skipped``: name -> reason).  Keyframe ``i`` here is local to the window;
        ``node_of[i]`` is the *global* IMU-bias node of the interval starting at keyframe ``i``, so the
        bias keys blocks ask for (:meth:`bias_key_of_kf`) are the smoother's own.

        Parameters
        ----------
        rec : Recording
            The data of the window (IMU covering it; aiding epochs inside ``[t_kf[0], t_kf[-1]]``).
        t_kf : (K,) float
            Keyframe times [s], increasing.
        node_of : (K-1,) int
            Global bias node of each interval.
        t_origin : float, optional
            Start of the stream's time grids (the first keyframe of the start-up problem): blocks whose
            variables live on a grid (the vehicle calibration's nodes) place them on the stream's grid,
            so that a node is the same in every window.
        """
        offline_only = [k for k, on in (("aiding.imu_scale.estimate", options.aiding.imu_scale.estimate),
                                        ("aiding.gnss_time_offset.estimate", options.aiding.gnss_time_offset.estimate)) if on]
        if offline_only:  # the IMU scale and the GNSS time offset as states (docs/calibration.md)
            raise ConfigError(f"{', '.join(offline_only)}: offline only; set it to false for --mode online (docs/calibration.md)")
        self = cls.__new__(cls)
        self.skipped = {}  #: block name -> why it could not be built on this stretch
        self._setup(rec, options, build_blocks(rec, options, skipped=self.skipped))
        self.t_kf = np.asarray(t_kf, dtype=float)
        self.K = len(self.t_kf)
        self.node_of = np.asarray(node_of, dtype=int)
        nodes, first = np.unique(self.node_of, return_index=True)
        self.J = len(nodes)
        self.node_kf = first
        self.t_node = self.t_kf[first]
        self.ctx = self.block_context(t_origin)
        for b in list(self.blocks):
            try:
                b.attach(self.ctx)
            except (FgnavError, ValueError, KeyError, IndexError, RuntimeError) as exc:
                self.skipped[b.name] = str(exc)
                self.blocks.remove(b)
        return self

    def initializer(self, progress=None) -> WindowedInitializer:
        """The initialiser of the inertial backbone (alignment, then growing windows solved forward)."""
        return WindowedInitializer(self, progress=progress)

    # ------------------------------------------------------------------ checks
    def _check_imu_coverage(self):
        imu = self.imu
        gap = np.flatnonzero(imu.dt_s[1:] > MAX_IMU_GAP_S) + 1
        if len(gap):
            k = int(gap[0])
            raise UnderconstrainedError(
                f"IMU data missing for {imu.dt_s[k]:.3f} s before t = {imu.t_s[k]:.3f} s "
                f"(imu file line {k + 2}): the motion across the gap is unknown and no other sensor "
                f"bridges it; split the recording at the gap",
                variable="X", t_s=float(imu.t_s[k]),
            )
        n = self.imu_model.samples_per_interval(imu, self.t_kf)
        bad = np.flatnonzero(n <= 0)
        if len(bad):
            i = int(bad[0])
            raise UnderconstrainedError(
                f"no IMU sample between keyframes at t = {self.t_kf[i]:.3f} s and {self.t_kf[i + 1]:.3f} s",
                variable=f"x{i + 1}", t_s=float(self.t_kf[i + 1]),
            )

    # ------------------------------------------------------------------ keys and times
    BACKBONE_KINDS = _BACKBONE_KINDS
    BACKBONE_GETTERS = _BACKBONE_GETTERS

    def backbone_time(self, c: str, i: int) -> float:
        return self.t_node[i] if c == "b" else self.t_kf[0] if c == "m" else self.t_kf[i]

    def bias_key_of_kf(self, i: int) -> int:
        """Bias node key used by the interval starting at keyframe ``i``."""
        return B(int(self.node_of[min(i, self.K - 2)]))

    # ------------------------------------------------------------------ backbone factors
    def _build_bias_factors(self) -> list:
        """Bias process factors between nodes and the turn-on priors (exactly linear; built once)."""
        bp = self.bias_proc
        out = [(0, f) for f in bias_prior_factors(bp, self.use_M, B(0))]
        for j in range(self.J - 1):
            f = bias_process_factor(bp, self.use_M, float(self.t_node[j + 1] - self.t_node[j]), B(j), B(j + 1))
            out.append((int(self.node_kf[j + 1]), f))
        return out

    def refresh_gravity(self, values: gtsam.Values, tol_mps2: float = 1e-7) -> float:
        """Re-evaluate gravity at the current positions; update the shared params in place.

        Returns the largest change [m/s^2].
        """
        p = np.array([values.atPose3(X(i)).translation() for i in range(self.K)])
        g = self.imu_model.gtsam_gravity(p[:-1], 0.5 * (p[:-1] + p[1:]))
        d = np.linalg.norm(g - self.g_mid, axis=1)
        for i in np.flatnonzero(d > tol_mps2):
            self.params[i].n_gravity = g[i]
            self.g_mid[i] = g[i]
        return float(d.max()) if len(d) else 0.0

    def set_prior_means(self, pose0: gtsam.Pose3, vel0: np.ndarray, vel_sigma_mps: float | None = None) -> None:
        """Fix the means of the loose priors on the first pose and velocity (from the alignment).

        ``vel_sigma_mps``: the first velocity's sigma when the alignment knows it (at rest on a
        stationary start), else ``init.prior_velocity_mps``.
        """
        self._prior_pose0 = pose0
        self._prior_vel0 = np.asarray(vel0, dtype=float)
        self._prior_vel_sigma = self.opt.init.prior_velocity_mps if vel_sigma_mps is None else float(vel_sigma_mps)

    def priors(self) -> list:
        """Loose priors on the first pose and velocity, centred on the alignment (see :meth:`set_prior_means`)."""
        io = self.opt.init
        att = np.radians(io.prior_attitude_deg)
        sig = np.array([att] * 3 + [io.prior_position_m] * 3) if self.gauge is None else self.gauge.pose_prior_sigmas()
        pose_noise = gtsam.noiseModel.Diagonal.Sigmas(sig)
        vel_noise = gtsam.noiseModel.Isotropic.Sigma(3, self._prior_vel_sigma)
        return [
            gtsam.PriorFactorPose3(X(0), self._prior_pose0, pose_noise),
            gtsam.PriorFactorVector(V(0), self._prior_vel0, vel_noise),
        ]

    # ------------------------------------------------------------------ the graph
    def graph(self, values: gtsam.Values, i0: int = 0, i1: int | None = None, extra=()) -> gtsam.NonlinearFactorGraph:
        """Factor graph over keyframes ``i0..i1`` with the linearised factors built at ``values``.

        For the whole recording (``i0 = 0``) the IMU-bias and the blocks' priors are the true priors;
        a window starting later gets the process factors inside it and whatever ``extra`` priors the
        caller supplies for its first states (see :meth:`window_priors`).
        """
        g = gtsam.NonlinearFactorGraph()
        for _, f in self.labelled_factors(values, i0, i1, extra):
            g.add(f)
        return g

    def labelled_factors(self, values: gtsam.Values, i0: int = 0, i1: int | None = None, extra=()):
        """The factors of :meth:`graph`, in its order, each as ``(source, factor)``: source ``"prior"``,
        ``"imu"`` (preintegrated), ``"imu_bias"`` (process and turn-on priors) or the block's name (the
        noise calibration groups residuals by it, :mod:`fgnav.noise.vce`)."""
        i1 = self.K - 1 if i1 is None else i1
        first = i0 == 0
        for f in self.priors() if first else ():
            yield "prior", f
        for f in extra:
            yield "prior", f
        for i in range(i0, i1):
            yield "imu", self._imu_factors[i]
        for kf, f in self._bias_factors:
            if (first and kf == 0) or (i0 < kf <= i1):
                yield "imu_bias", f
        for b in self.blocks:
            for f in b.static_factors(i0, i1, first):
                yield b.name, f
            for f in b.linearized_factors(values, i0, i1):
                yield b.name, f

    def window_priors(self, values: gtsam.Values, i0: int, i1: int, loose: bool = False) -> list:
        """Priors holding a later window's first states near the current estimate (initialisation only).

        ``loose``: the previous windows could not determine those states (too few fixes): the first
        state's loose priors (``init.prior_*``) instead, so that the new window is not clamped to a guess.
        """
        if loose:
            io = self.opt.init
            pose_sig = np.array([np.radians(io.prior_attitude_deg)] * 3 + [io.prior_position_m] * 3)
            vel_sig = io.prior_velocity_mps
        else:
            pose_sig, vel_sig = np.array([np.radians(0.5)] * 3 + [0.5] * 3), 0.1
        out = [
            gtsam.PriorFactorPose3(X(i0), values.atPose3(X(i0)), gtsam.noiseModel.Diagonal.Sigmas(pose_sig)),
            gtsam.PriorFactorVector(V(i0), values.atVector(V(i0)), gtsam.noiseModel.Isotropic.Sigma(3, vel_sig)),
        ]
        bkey = self.bias_key_of_kf(i0)
        sig_b = self.bias_proc.initial_sigma()
        out.append(gtsam.PriorFactorConstantBias(bkey, values.atConstantBias(bkey), gtsam.noiseModel.Diagonal.Sigmas(sig_b)))
        if self.use_M:
            out.append(gtsam.PriorFactorConstantBias(M(0), values.atConstantBias(M(0)),
                                                     gtsam.noiseModel.Diagonal.Sigmas(self.bias_proc.sigma0)))
        for b in self.blocks:
            out += b.window_priors(values, i0, i1)
        return out

    def factor_counts(self) -> dict[str, int]:
        """Number of factors by type in the full graph."""
        counts = {"imu_preintegrated": self.K - 1, "imu_bias_process": len(self._bias_factors), "priors": 2}
        for b in self.blocks:
            counts.update(b.factor_counts())
        return counts
