"""Kinematic backbone for a vehicle without IMU, and its initialiser.

:class:`KinematicProblem` has the solver-facing methods of :class:`fgnav.graph.problem.Problem`
(``graph``, ``K``, ``t_kf``, ``blocks``, ``key_info``, ``subset``, ``priors``, ``window_priors``,
``update_weights``, ``linearization_point``, ``refresh_gravity``, ``factor_counts``), so the batch
solver and the sensor blocks (ranges, wheel odometry, GNSS) work unchanged; it also offers
:meth:`KinematicProblem.initializer`, which the batch solver uses instead of the inertial
:class:`~fgnav.graph.initial.WindowedInitializer`.

Backbone variables: ``X(i)`` pose (Pose3, working frame), ``V(i)`` velocity ``v_w`` [m/s].

Backbone factors
----------------
- white-noise acceleration (constant velocity) between consecutive keyframes, per axis with density
  ``q`` [m/s^2/sqrt(Hz)]::

      [p_j - p_i - v_i dt, v_j - v_i] ~ N(0, q^2 [[dt^3/3, dt^2/2], [dt^2/2, dt]])

  and, when no block measures rotation (wheel odometry does), an attitude random walk.  Both are one
  GTSAM C++ ``ImuFactor`` per interval whose preintegration saw zero specific force and zero rate
  (gravity zero): it predicts exactly ``p_i + v_i dt``, ``v_i``, ``R_i`` in the working frame, and its
  covariance is the white-noise-acceleration one above (accelerometer density ``q``, 20 sub-steps:
  within 0.1 % of the continuous ``dt^3/3``; gyro density the attitude random walk).  Exact and
  evaluated in C++ (a linearised factor on the Pose3 translation would couple rotation and position
  through the chart and converge slowly).  The factors' bias variable ``n(0)`` is held at zero.
  The accelerometer noise is given in body axes: horizontal and vertical densities are exact for a
  level vehicle;
- a planar vehicle (2-D ranges, or ``kinematic.planar: yes``): height held at the first state's
  (``PoseTranslationPrior3D`` with zero precision on east and north) and tilt held level
  (``AttitudeFactorPose3``), at every keyframe;
- when nothing measures the attitude and nothing depends on it (no rotation sensor, ranges from the
  body origin, no GNSS), it is held at its initial guess (level, heading along the course) by tight
  priors: it is not estimated then, and the linearised factors' Pose3 chart cannot turn under them;
- priors on the first pose and velocity: loose when something anchors the trajectory absolutely
  (GNSS, or enough beacons of known position), otherwise a tight gauge prior (range-only SLAM: the
  map is then in the frame of the first pose).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import gtsam
import numpy as np
from gtsam.symbol_shorthand import V, X

from ..errors import InitialisationError
from ..multilateration import least_squares_fix
from ..options import RunOptions
from ..recording import Recording
from .blocks import SensorBlock
from .initial import GrowingWindows, next_window
from .keyframes import choose_keyframes
from .problem import BlockHost, build_blocks

log = logging.getLogger("fgnav")

_KINDS = {"x": "pose", "v": "velocity", "n": "motion-model bias (held at zero)"}
_GETTERS = {"x": "atPose3", "v": "atVector", "n": "atConstantBias"}
#: bias variable of the motion model's ImuFactors (held at zero by a tight prior)
NULL_BIAS = gtsam.symbol("n", 0)
_NULL_BIAS_NOISE = gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)
#: preintegration sub-steps of the motion model (covariance within 0.1 % of the continuous one)
_SUBSTEPS = 20
#: gyro density making the attitude free when a block measures rotation [rad/sqrt(s)]
_FREE_ROTATION = 1e3
#: most relinearisations of one initialisation window
_WINDOW_PASSES = 5
#: attitude held at its initial guess when nothing measures or needs it [rad]
_HOLD_NOISE = gtsam.noiseModel.Isotropic.Sigma(3, 1e-4)
#: gauge prior of range-only SLAM (the first pose defines the map frame) [m, rad]
_GAUGE_SIGMA = 1e-3


class KinematicProblem(BlockHost):
    """An IMU-less recording turned into GTSAM variables and factors.

    Parameters
    ----------
    rec : Recording
        ``rec.imu`` may be None.
    options : RunOptions
        ``options.ranging.kinematic`` holds the motion model.
    blocks : list of SensorBlock, optional
    """

    def __init__(self, rec: Recording, options: RunOptions, blocks: list[SensorBlock] | None = None):
        self.rec = rec
        self.opt = options
        self.kopt = options.ranging.kinematic
        self.frame = rec.frame
        self.imu = None
        self.blocks = build_blocks(rec, options, with_imu=False) if blocks is None else blocks
        if not self.blocks:
            raise InitialisationError("no sensor to estimate the trajectory from (no IMU, GNSS, ranges or wheels)")
        t0, t1 = rec.t_start_s, rec.t_end_s
        required = np.unique(np.concatenate([b.required_epochs() for b in self.blocks]))
        required = required[(required >= t0) & (required <= t1)]
        self.t_kf = choose_keyframes(t0, t1, required, self.kopt.max_interval_s, options.keyframes.min_interval_s)
        self.K = len(self.t_kf)
        if self.K < 2:
            raise InitialisationError("the recording spans a single epoch: nothing to smooth")
        self.J = 0
        self.t_node = np.empty(0)
        self.use_M = False
        self.node_of = np.empty(0, int)
        self.ctx = self.block_context(None)
        for b in self.blocks:
            b.attach(self.ctx)
        self.rotation_measured = any(b.constrains_rotation for b in self.blocks)
        # nothing measures the attitude and nothing depends on it (ranges from the body origin, no GNSS):
        # it is held at its initial guess (heading along the course), so that the linearised factors'
        # Pose3 chart (translation in body axes) cannot turn under them while it drifts freely
        lever = np.linalg.norm(self.block("ranges").model.lever_b) if self.block("ranges") is not None else 0.0
        self.hold_attitude = (not self.rotation_measured and self.block("gnss") is None and lever == 0.0)
        self.held_rotation: dict[int, gtsam.Rot3] = {}
        rb = self.block("ranges")
        if self.kopt.planar == "auto":
            self.planar = bool(rb is not None and rb.dims == 2)
        else:
            self.planar = self.kopt.planar == "yes"
        positioned = int(np.sum(rb.status != "unknown")) if rb is not None else 0
        need = (2 if rb.dims == 2 else 3) if rb is not None else 99
        self.anchored = self.block("gnss") is not None or positioned >= need
        self.gauge = not self.anchored
        self._motion = self._build_motion_factors()
        self._planar = []
        self._h0 = 0.0
        self._prior_pose0 = gtsam.Pose3()
        self._prior_vel0 = np.zeros(3)

    # ------------------------------------------------------------------ keys
    BACKBONE_KINDS = _KINDS
    BACKBONE_GETTERS = _GETTERS

    def backbone_time(self, c: str, i: int) -> float:
        return self.t_kf[min(i, self.K - 1)]

    def gyro_at(self, values: gtsam.Values, t_s: np.ndarray, kf: np.ndarray) -> np.ndarray:
        """Angular rate w.r.t. inertial space at keyframes ``kf`` [rad/s], body axes: the rotation between
        neighbouring keyframes plus the Earth rate (what a gyro would read; for GNSS velocity lever arms)."""
        out = np.zeros((len(kf), 3))
        w_ie = self.frame.omega_ie_w
        for n, i in enumerate(kf):
            i = int(i)
            a, b = (i, i + 1) if i + 1 < self.K else (i - 1, i)
            Ra, Rb = values.atPose3(X(a)).rotation(), values.atPose3(X(b)).rotation()
            w_eb = gtsam.Rot3.Logmap(Ra.between(Rb)) / (self.t_kf[b] - self.t_kf[a])
            out[n] = w_eb + values.atPose3(X(i)).rotation().matrix().T @ w_ie
        return out

    # ------------------------------------------------------------------ motion model
    def motion_params(self) -> gtsam.PreintegrationParams:
        """Preintegration parameters of the motion model (zero gravity; accelerometer density = ``q``)."""
        k = self.kopt
        prm = gtsam.PreintegrationParams(np.zeros(3))
        prm.setAccelerometerCovariance(np.diag([k.accel_h_mps2_per_sqrt_hz**2] * 2 + [k.accel_v_mps2_per_sqrt_hz**2]))
        rw = _FREE_ROTATION if (self.rotation_measured or self.hold_attitude) else np.radians(k.attitude_rw_deg_per_sqrt_s)
        prm.setGyroscopeCovariance(np.eye(3) * rw**2)
        prm.setIntegrationCovariance(np.eye(3) * 1e-16)
        return prm

    def _build_motion_factors(self) -> list:
        prm = self.motion_params()
        zero3 = np.zeros(3)
        bias = gtsam.imuBias.ConstantBias()
        out = []
        for i in range(self.K - 1):
            dt = float(self.t_kf[i + 1] - self.t_kf[i])
            pim = gtsam.PreintegratedImuMeasurements(prm, bias)
            for _ in range(_SUBSTEPS):
                pim.integrateMeasurement(zero3, zero3, dt / _SUBSTEPS)
            out.append(gtsam.ImuFactor(X(i), V(i), X(i + 1), V(i + 1), NULL_BIAS, pim))
        return out

    def _build_planar_factors(self) -> list:
        k = self.kopt
        up = gtsam.Unit3(np.array([0.0, 0.0, 1.0]))
        h_noise = gtsam.noiseModel.Diagonal.Precisions(np.array([0.0, 0.0, 1.0 / k.planar_sigma_m**2]))
        t_noise = gtsam.noiseModel.Isotropic.Sigma(2, np.radians(k.planar_sigma_deg))
        target = np.array([0.0, 0.0, self._h0])
        return [(gtsam.PoseTranslationPrior3D(X(i), target, h_noise), gtsam.AttitudeFactorPose3(X(i), up, t_noise, up))
                for i in range(self.K)]

    # ------------------------------------------------------------------ priors
    def refresh_gravity(self, values, tol_mps2: float = 1e-7) -> float:
        """No IMU: nothing to refresh."""
        return 0.0

    def set_prior_means(self, pose0: gtsam.Pose3, vel0: np.ndarray) -> None:
        self._prior_pose0 = pose0
        self._prior_vel0 = np.asarray(vel0, dtype=float)
        self._h0 = float(pose0.translation()[2])
        self._planar = self._build_planar_factors() if self.planar else []

    def priors(self) -> list:
        io = self.opt.init
        if self.gauge:
            pose_noise = gtsam.noiseModel.Isotropic.Sigma(6, _GAUGE_SIGMA)
        else:
            att = np.radians(io.prior_attitude_deg)
            pose_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([att] * 3 + [io.prior_position_m] * 3))
        return [gtsam.PriorFactorPose3(X(0), self._prior_pose0, pose_noise),
                gtsam.PriorFactorVector(V(0), self._prior_vel0, gtsam.noiseModel.Isotropic.Sigma(3, io.prior_velocity_mps))]

    def window_priors(self, values, i0: int, i1: int) -> list:
        pose_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([np.radians(2.0)] * 3 + [0.5] * 3))
        out = [gtsam.PriorFactorPose3(X(i0), values.atPose3(X(i0)), pose_noise),
               gtsam.PriorFactorVector(V(i0), values.atVector(V(i0)), gtsam.noiseModel.Isotropic.Sigma(3, 0.5))]
        for b in self.blocks:
            out += b.window_priors(values, i0, i1)
        return out

    # ------------------------------------------------------------------ the graph
    def graph(self, values, i0: int = 0, i1: int | None = None, extra=()) -> gtsam.NonlinearFactorGraph:
        """Factor graph over keyframes ``i0..i1`` (see :meth:`fgnav.graph.problem.Problem.graph`)."""
        i1 = self.K - 1 if i1 is None else i1
        first = i0 == 0
        g = gtsam.NonlinearFactorGraph()
        for f in self.priors() if first else ():
            g.add(f)
        for f in extra:
            g.add(f)
        g.add(gtsam.PriorFactorConstantBias(NULL_BIAS, gtsam.imuBias.ConstantBias(), _NULL_BIAS_NOISE))
        for f in self._motion[i0:i1]:
            g.add(f)
        for fh, ft in self._planar[i0:i1 + 1]:
            g.add(fh)
            g.add(ft)
        if self.hold_attitude:
            for i in range(i0, i1 + 1):
                R = self.held_rotation.get(i)
                if R is None:
                    R = self.held_rotation[i] = values.atPose3(X(i)).rotation()
                g.add(gtsam.PoseRotationPrior3D(X(i), gtsam.Pose3(R, np.zeros(3)), _HOLD_NOISE))
        for f in self.block_factors(values, i0, i1, first):
            g.add(f)
        return g

    def init_weights(self, values, i0: int, i1: int) -> float:
        """Convex (Huber) weights for the blocks that offer them, over an initialisation window."""
        return max((b.init_weights(values, i0, i1) for b in self.blocks), default=0.0)

    def factor_counts(self) -> dict[str, int]:
        counts = {"motion_prior": self.K - 1,
                  "attitude_random_walk": 0 if (self.rotation_measured or self.hold_attitude) else self.K - 1,
                  "attitude_held": self.K if self.hold_attitude else 0,
                  "planar": 2 * self.K if self.planar else 0, "priors": 3}
        for b in self.blocks:
            counts.update(b.factor_counts())
        return counts

    def initializer(self, progress=None) -> KinematicInitializer:
        """The initialiser the batch solver uses for this backbone."""
        return KinematicInitializer(self, window_s=self.kopt.init_window_s, progress=progress)


# ======================================================================================== initialiser

@dataclass
class KinematicAlignment:
    """How the first state was found."""

    t_s: float
    method: str
    heading_deg: float
    notes: list = field(default_factory=list)
    #: what :func:`fgnav.alignment.alignment_diagnostics` reads
    details: dict = field(default_factory=dict)
    heading_observable: bool = True
    sigma_rph_deg: tuple = (float("nan"),) * 3

    @property
    def heading_method(self) -> str:
        return self.method

    def as_dict(self) -> dict:
        return {"t_s": self.t_s, "method": self.method, "heading_deg": self.heading_deg, "notes": self.notes,
                "roll_deg": 0.0, "pitch_deg": 0.0}


def _yaw_rot(psi: float) -> gtsam.Rot3:
    return gtsam.Rot3.Yaw(float(psi))


class KinematicInitializer(GrowingWindows):
    """Initial values for a :class:`KinematicProblem`: first state, then windows solved in turn.

    First state, in order of preference: position fixes offered by the blocks (GNSS, snapshot
    multilateration), with the heading from their course; wheel odometry aligned to ranges to
    positioned beacons (a grid over the initial heading, each candidate's position by least squares,
    the best fit kept); ranges to positioned beacons while standing (multilateration); the origin
    (range-only SLAM: the first pose defines the map frame).  Then windows growing to
    ``window_s`` are dead-reckoned (wheel odometry, or constant velocity), reset to fixes, and solved
    with the full graph, relinearised until they settle.
    """

    window_s = 30.0
    overlap_s = 5.0
    alignment: KinematicAlignment | None

    # ------------------------------------------------------------------ helpers
    def _fixes(self) -> list[tuple[int, np.ndarray]]:
        eye3 = np.eye(3)
        out = []
        for i in range(self.p.K):
            pf, _ = self._fix(i, eye3)
            if pf is not None:
                out.append((i, np.asarray(pf, float)))
        return out

    # ------------------------------------------------------------------ first state
    def _first_state(self):
        p = self.p
        t = p.t_kf
        fixes = self._fixes()
        wheels = p.block("wheels")
        rb = p.block("ranges")
        if fixes:
            i_f, p_f = fixes[0]
            near = [(i, q) for i, q in fixes if t[i] - t[i_f] <= 10.0]
            if len(near) >= 2:
                ti = np.array([t[i] for i, _ in near])
                Q = np.array([q for _, q in near])
                v = np.polyfit(ti - ti[0], Q, 1)[0] if len(near) > 2 else (Q[-1] - Q[0]) / (ti[-1] - ti[0])
            else:
                v = np.zeros(3)
            psi = float(np.arctan2(v[1], v[0])) if np.hypot(v[0], v[1]) > 0.5 else 0.0
            if wheels is not None:
                v = np.zeros(3) if np.hypot(v[0], v[1]) < 0.2 else v
            p0 = p_f - v * (t[i_f] - t[0])
            method = f"position fixes ({len(fixes)} keyframes with a fix), heading from their course"
            return _yaw_rot(psi), p0, v, method
        if rb is not None and np.any(rb.status != "unknown"):
            if wheels is not None:
                out = self._align_wheels(rb, wheels)
                if out is not None:
                    return out
            out = self._standing_fix(rb)
            if out is not None:
                return out
        if rb is not None and not p.anchored:
            return gtsam.Rot3(), np.zeros(3), np.zeros(3), "range-only SLAM: the first pose defines the map frame"
        raise InitialisationError(
            "cannot find the first position: no GNSS, no epoch with enough ranges to beacons of known position "
            "for a snapshot fix, and no wheel odometry to align with the ranges")

    def _window_rows(self, rb, i_end: int) -> np.ndarray:
        st = rb.stream
        ok = (rb.timeline.kf_near <= i_end) & (rb.status[st.beacon] != "unknown")
        if rb.kind == "tdoa":
            ok &= rb.status[st.ref] != "unknown"
        return np.flatnonzero(ok)

    def _align_wheels(self, rb, wheels):
        """Grid over the initial heading: dead-reckoned antenna positions rotated by each candidate,
        the start position by least squares (ranges only), the best robust fit kept, then refined."""
        p = self.p
        if rb.kind != "range":
            return None
        sig = float(np.median(rb.stream.sigma_m))
        # dead-reckoned poses from the start, until enough motion for the heading
        poses = [gtsam.Pose3()]
        dist, i_end = 0.0, 0
        need = max(20.0 * sig, 0.5)
        for i in range(p.K - 1):
            rel = wheels.relative_pose(i)
            rel = gtsam.Pose3() if rel is None else rel
            poses.append(poses[-1].compose(rel))
            dist += float(np.linalg.norm(rel.translation()))
            i_end = i + 1
            if dist >= need and len(self._window_rows(rb, i_end)) >= 4 * (rb.dims + 1) \
                    and p.t_kf[i_end] - p.t_kf[0] >= 2.0:
                break
        rows = self._window_rows(rb, i_end)
        if len(rows) < rb.dims + 2:
            return None
        st = rb.stream
        kf = rb.timeline.kf_near[rows]
        q = np.array([poses[int(i)].translation() + poses[int(i)].rotation().matrix() @ rb.model.lever_b for i in kf])
        b = rb.b_w[st.beacon[rows]]
        z, s = st.range_m[rows], st.sigma_m[rows]

        def fit(psi):
            c, sn = np.cos(psi), np.sin(psi)
            Rz = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1.0]])
            w = q @ Rz.T - b
            f = least_squares_fix(-w, z, s, rb.dims)
            if not f.ok:
                return np.inf, None
            p0 = f.x
            rho = np.linalg.norm((p0[None, :] + w[:, : rb.dims]), axis=1)
            d = np.abs(rho - z) / s
            cost = float(np.sum(np.where(d <= 3.0, d * d, 6.0 * d - 9.0)))  # Huber, k = 3
            return cost, p0

        grid = np.radians(np.arange(0.0, 360.0, 2.0))
        costs = [fit(psi) for psi in grid]
        k = int(np.argmin([c for c, _ in costs]))
        if not np.isfinite(costs[k][0]):
            return None
        fine = grid[k] + np.radians(np.arange(-2.0, 2.001, 0.1))
        cf = [fit(psi) for psi in fine]
        kk = int(np.argmin([c for c, _ in cf]))
        psi, (cost, p0) = float(fine[kk]), cf[kk]
        pos = np.zeros(3)
        pos[: rb.dims] = p0
        method = (f"wheel odometry aligned to {len(rows)} ranges over the first {p.t_kf[i_end] - p.t_kf[0]:.1f} s "
                  f"({dist:.2f} m travelled): heading grid search, robust cost {cost:.1f}")
        return _yaw_rot(psi), pos, np.zeros(3), method

    def _standing_fix(self, rb):
        """Multilateration from the ranges of the first seconds, the vehicle taken as standing."""
        p = self.p
        if rb.kind != "range":
            return None
        st = rb.stream
        for span in (2.0, 5.0, 10.0, 30.0):
            i_end = int(np.searchsorted(p.t_kf, p.t_kf[0] + span, side="right")) - 1
            rows = self._window_rows(rb, i_end)
            if len(np.unique(st.beacon[rows])) < rb.dims + 1:
                continue
            f = least_squares_fix(rb.b_w[st.beacon[rows]], st.range_m[rows], st.sigma_m[rows], rb.dims)
            if f.ok:
                pos = np.zeros(3)
                pos[: rb.dims] = f.x
                return gtsam.Rot3(), pos, np.zeros(3), f"multilateration over the first {span:g} s (vehicle taken as standing)"
        return None

    # ------------------------------------------------------------------ propagation
    def _propagate(self, values, i_from: int, i_to: int) -> None:
        p = self.p
        wheels = p.block("wheels")
        for i in range(i_from, i_to):
            if values.exists(X(i + 1)):
                continue
            Ti = values.atPose3(X(i))
            vi = values.atVector(V(i))
            dt = float(p.t_kf[i + 1] - p.t_kf[i])
            rel = wheels.relative_pose(i) if wheels is not None else None
            if rel is not None:
                Tj = Ti.compose(rel)
                pj, Rj = Tj.translation(), Tj.rotation()
                vj = (pj - Ti.translation()) / dt
            else:
                pj = Ti.translation() + vi * dt
                vj = vi.copy()
                Rj = Ti.rotation()
                if np.hypot(vi[0], vi[1]) > 1.0 and not p.rotation_measured:
                    Rj = _yaw_rot(np.arctan2(vi[1], vi[0]))
            pf, _ = self._fix(i + 1, Rj.matrix())
            if pf is not None:
                pf_prev, _ = self._fix(i, Ti.rotation().matrix())
                if pf_prev is not None:
                    vj = (pf - pf_prev) / dt
                pj = pf
            if p.planar:
                pj = np.array([pj[0], pj[1], p._h0])
            values.insert(X(i + 1), gtsam.Pose3(Rj, np.asarray(pj, float)))
            values.insert(V(i + 1), np.asarray(vj, float))

    # ------------------------------------------------------------------ windows
    def run(self, solve_window) -> gtsam.Values:
        """Initial values for the whole problem; ``solve_window(graph, values) -> values`` (the solver's LM)."""
        p = self.p
        R0, p0, v0, method = self._first_state()
        self.alignment = KinematicAlignment(float(p.t_kf[0]), method, float(np.degrees(R0.yaw())))
        pose0 = gtsam.Pose3(R0, np.asarray(p0, float))
        p.set_prior_means(pose0, v0)
        values = gtsam.Values()
        values.insert(X(0), pose0)
        values.insert(V(0), np.asarray(v0, float))
        values.insert(NULL_BIAS, gtsam.imuBias.ConstantBias())
        t = p.t_kf
        rb = p.block("ranges")
        # windows are relinearised until no position moves by more than a tenth of a range sigma (the
        # global solve then converges from there)
        tol = 0.1 * float(np.median(rb.stream.sigma_m)) if rb is not None else 1e-2
        i0, done = 0, 0
        length = min(5.0, self.window_s)
        while True:
            i1 = int(np.searchsorted(t, t[i0] + length, side="right")) - 1
            i1 = min(max(i1, i0 + 1), p.K - 1)
            if i1 - i0 < 3 and i1 < p.K - 1:
                i1 = min(i0 + 3, p.K - 1)
            self._propagate(values, done, i1)
            p.insert_block_initial(values, i0, i1)
            for _ in range(_WINDOW_PASSES):
                extra = p.window_priors(values, i0, i1) if i0 > 0 else []
                graph = p.graph(values, i0, i1, extra=extra)
                result = solve_window(graph, p.subset(values, graph.keyVector()))
                move = max(float(np.linalg.norm(result.atPose3(X(i)).translation() - values.atPose3(X(i)).translation()))
                           for i in range(i0, i1 + 1))
                values.update(result)
                dw = p.init_weights(values, i0, i1)
                n_vars = values.size()
                p.insert_block_initial(values, i0, i1)
                # a variable added (a beacon initialised) is solved with the window before it ends
                if move < tol and dw < 1e-3 and values.size() == n_vars:
                    break
            done = i1
            if self.progress is not None:
                self.progress(i1 + 1, p.K)
            if i1 >= p.K - 1:
                break
            i0, length = next_window(t, i0, i1, length, self.overlap_s, self.window_s)
        return values
