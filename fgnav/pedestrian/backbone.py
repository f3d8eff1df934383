"""One foot's backbone in the factor graph: keyframes at the stance boundaries, IMU factors, bias nodes,
zero velocity and zero angular rate over each stance, the start gauge and the closure.

Keyframes (:func:`foot_keyframes`): every stance (SHOE, :mod:`fgnav.pedestrian.stance`) gets one at its
start, its middle and its end, a long standstill one every ``standstill_keyframe_s``; every swing one at
its middle (more when it is longer than ``max_swing_interval_s``: a missed stance).  A step is thus
four keyframes and three GTSAM ``ImuFactor`` intervals, whatever the IMU rate.

Factors, all GTSAM C++ (nothing evaluated in Python during the solve):

- ``ImuFactor`` between consecutive keyframes (fgnav's preintegration, :class:`fgnav.sensors.imu.ImuModel`:
  WGS84 gravity and the Earth rate in the working frame), the bias of the interval's bias node;
  bias nodes every ``bias_interval_s`` tied by ``BetweenFactorConstantBias`` with the bias process of
  ``dataset.yaml`` (its increment over the node spacing), a prior on the first;
- **ZUPT**: ``PriorFactorVector`` ``v = 0`` at every keyframe inside a stance;
- **zero angular rate and heading hold**: ``BetweenFactorPose3`` identity between consecutive keyframes
  of one stance, a random walk (sigmas per sqrt(s), so that a stance holds the same whatever its
  keyframes): the foot neither turns nor moves while it stands, which is what makes the gyro's
  vertical bias, hence the heading drift, observable between steps;
- **gauge** (no GNSS): ``PriorFactorPose3`` at the first keyframe (the starting standstill): the
  declared start position and heading, roll and pitch loose (the accelerometers level the foot);
- **closure**: ``BetweenFactorPose3`` between the first and the last keyframe (first and last
  standstill) with the position equal within ``closure_sigma_m`` and the rotation free.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from ..earth import LocalFrame
from ..errors import DataError
from ..masks import true_runs
from ..recording import ImuStream
from ..sensors.imu import ImuModel
from ..transform import euler_to_R_nb
from .foot_model import standstill_gyro_bias
from .stance import ShoeOptions, detect_stance


@dataclass(frozen=True)
class WalkOptions:
    """Settings of the pedestrian smoother (docs/pedestrian.md); units in the names.

    The stance sigmas are for a foot that is flat and still in stance (the simulator's ``walk-s7``);
    a real foot rolls from heel to toe, which SHOE's stance window mostly leaves out.
    """

    shoe: ShoeOptions = field(default_factory=ShoeOptions)
    #: zero velocity over a stance [m/s]
    sigma_zupt_mps: float = 0.01
    #: zero angular rate / heading hold and no displacement over a stance, random walks [deg/sqrt(s)], [m/sqrt(s)]
    sigma_hold_deg_per_sqrt_s: float = 0.05
    sigma_hold_m_per_sqrt_s: float = 0.002
    #: roll and pitch prior at the start (loose: the accelerometers level the foot) [deg]
    start_tilt_sigma_deg: float = 10.0
    #: spacing of the bias nodes [s]
    bias_interval_s: float = 5.0
    #: keyframe spacing in a long standstill [s]
    standstill_keyframe_s: float = 1.0
    #: the longest IMU interval in a swing [s].  GTSAM 4.3's preintegrated rotation over a turning step of
    #: walk-s7 (0.5 s interval, error-free IMU) was 0.14 deg off at 200 Hz and 0.028 deg at 1000 Hz -- first
    #: order in the step -- while the product of the samples' own rotations was within 0.005 deg: its error
    #: grows with the rotation an interval accumulates.  Swing intervals of 0.26 s left 0.08 deg of roll and
    #: 7.5 cm RMS horizontal on the 93.5 s walk, 0.1 s: 0.005 deg and 2 mm
    max_swing_interval_s: float = 0.1
    #: a walk must start with a standstill at least this long [s]
    min_standstill_s: float = 1.0
    #: the first bias node's gyro prior from the quiet part of the starting standstill instead of zero
    #: with the turn-on sigma (fgnav.pedestrian.foot_model; docs/pedestrian.md, Real walks)
    standstill_gyro_bias: bool = False
    #: LM settings
    max_iterations: int = 50
    relative_error_tol: float = 1e-6


@dataclass
class FootKeyframes:
    """Keyframe times of one foot and what each one is."""

    t_s: np.ndarray
    #: index of the stance each keyframe lies in (-1: in a swing)
    stance: np.ndarray
    #: (start_s, end_s) of every stance
    stances: list
    #: keyframes at a swing's middle (the inter-foot bound's anchors)
    mid_swing: np.ndarray


def foot_keyframes(imu: ImuStream, opt: WalkOptions, name: str, path) -> FootKeyframes:
    """Stance detection and keyframe placement (see the module docstring)."""
    t = imu.t_s
    still = detect_stance(t, imu.gyro_radps, imu.accel_mps2, opt.shoe)
    runs = true_runs(still)
    if not runs or runs[0][0] != 0 or t[runs[0][1] - 1] - t[0] < opt.min_standstill_s:
        raise DataError(path, f"foot {name!r}: the walk must start standing still for at least {opt.min_standstill_s:g} s "
                              "(the start gauge and the bias are taken there; docs/pedestrian.md)", field="t_s")
    stances = [(float(t[a]), float(t[b - 1])) for a, b in runs]
    kf, tag, mids = [], [], []
    for n, (a, b) in enumerate(stances):
        m = max(int(np.ceil((b - a) / opt.standstill_keyframe_s)), 2)
        times = np.linspace(a, b, m + 1) if b > a else np.array([a])
        kf += list(times)
        tag += [n] * len(times)
        nxt = stances[n + 1][0] if n + 1 < len(stances) else float(t[-1])
        if nxt > b:  # the swing after this stance (or the end of the recording while moving)
            k = max(int(np.ceil((nxt - b) / opt.max_swing_interval_s)), 2)
            inner = np.linspace(b, nxt, k + 1)[1:-1]
            mids.append(len(kf) + (len(inner) - 1) // 2)
            kf += list(inner)
            tag += [-1] * len(inner)
            if n + 1 == len(stances):
                kf.append(nxt)
                tag.append(-1)
    kf, tag = np.array(kf), np.array(tag)
    keep = np.concatenate([[True], np.diff(kf) > 1e-6])
    # indices of the mid-swing keyframes after dropping duplicates
    new_index = np.cumsum(keep) - 1
    return FootKeyframes(kf[keep], tag[keep], stances, np.unique(new_index[np.array(mids, int)]))


def level_attitude(accel_mps2: np.ndarray, heading_deg: float) -> np.ndarray:
    """``R_nb`` of a still IMU from its mean specific force (roll, pitch) and a heading [deg].

    At rest ``f_b = R_nb^T [0, 0, g]``: ``f_x = g sin(pitch)`` (nose up), ``f_y = g sin(roll) cos(pitch)``
    (right side down), in fgnav's conventions (checked in ``tests/test_pedestrian.py``).
    """
    f = accel_mps2.mean(axis=0)
    roll = np.degrees(np.arctan2(f[1], f[2]))
    pitch = np.degrees(np.arctan2(f[0], np.hypot(f[1], f[2])))
    return euler_to_R_nb(np.array([roll]), np.array([pitch]), np.array([heading_deg]))[0]


class FootBackbone:
    """The factors and initial values of one foot (keys ``X``/``V``/``B`` with the foot's own characters).

    Parameters
    ----------
    name : str
    imu : ImuStream
    model : ImuModel
    frame : LocalFrame
    start_w_m : (3,) float
        Start position in the working frame [m].
    heading_deg : float or None
        Start heading (None: held at 0, the track's orientation arbitrary).
    kf : FootKeyframes
    opt : WalkOptions
    keys : str
        Three characters for the pose, velocity and bias keys (``"xvb"``, ``"ywc"``, ...).
    imu_path : path, optional
        The foot's IMU file, named in errors.
    """

    def __init__(self, name, imu: ImuStream, model: ImuModel, frame: LocalFrame, start_w_m, heading_deg,
                 kf: FootKeyframes, opt: WalkOptions, keys: str = "xvb", imu_path=None):
        self.name, self.imu, self.model, self.frame, self.opt, self.kf = name, imu, model, frame, opt, kf
        self.imu_path = imu_path  #: the foot's imu file (for error messages)
        self.start_w = np.asarray(start_w_m, float)
        self.heading_deg = 0.0 if heading_deg is None else float(heading_deg)
        self._c = keys
        t = kf.t_s
        self.bias_of_kf = np.floor((t - t[0]) / opt.bias_interval_s).astype(int)
        self.n_bias = int(self.bias_of_kf.max()) + 1
        #: (mean, sigma) of the first bias node's gyro part [rad/s] from the standstill (initial_guess);
        #: None: zero with the turn-on sigma
        self.gyro_prior = None

    def X(self, i):
        return gtsam.symbol(self._c[0], int(i))

    def V(self, i):
        return gtsam.symbol(self._c[1], int(i))

    def B(self, j):
        return gtsam.symbol(self._c[2], int(j))

    # ------------------------------------------------------------------------------------------
    def initial_guess(self) -> tuple[list, np.ndarray]:
        """Navigation states by dead reckoning with velocity resets in stance (the graph's start).

        Returns the ``NavState`` of every keyframe and the gyro bias taken from the first standstill.
        """
        imu, t = self.imu, self.kf.t_s
        a, b = self.kf.stances[0]
        m = (imu.t_s >= a) & (imu.t_s <= b)
        R_nb = level_attitude(imu.accel_mps2[m], self.heading_deg)
        R_wb = self.frame.R_wn_at(self.start_w) @ R_nb
        bg = imu.gyro_radps[m].mean(axis=0) - R_wb.T @ self.frame.omega_ie_w
        if self.opt.standstill_gyro_bias:
            proc = self.model.bias
            instability = np.where(proc.is_gauss_markov, proc.sigma, proc.sigma * np.sqrt(b - a))[3:]
            quiet = standstill_gyro_bias(imu.t_s[m], imu.gyro_radps[m], instability)
            if quiet is not None:
                bg = quiet[0] - R_wb.T @ self.frame.omega_ie_w
                self.gyro_prior = (bg, quiet[1])
        self.bias0 = gtsam.imuBias.ConstantBias(np.zeros(3), bg)
        g_w = np.tile(self.frame.gravity_w(self.start_w), (len(t) - 1, 1))
        pims, params = self.model.preintegrate(imu, t, g_w, [self.bias0] * (len(t) - 1))
        states = [gtsam.NavState(gtsam.Rot3(R_wb), self.start_w, np.zeros(3))]
        for i, pim in enumerate(pims):
            nxt = pim.predict(states[-1], self.bias0)
            if self.kf.stance[i + 1] >= 0:
                nxt = gtsam.NavState(nxt.attitude(), nxt.position(), np.zeros(3))
            states.append(nxt)
        # gravity where the guess puts each interval: set in the params the measurements share
        p = np.array([s.position() for s in states])
        self.g_w = self.model.gtsam_gravity(p[:-1], 0.5 * (p[:-1] + p[1:]))
        for prm, g in zip(params, self.g_w, strict=True):
            prm.n_gravity = g
        self.pims = pims
        return states, bg

    def factors(self, closure: bool, closure_sigma_m: float, start_sigma_m: float, heading_sigma_deg: float,
                states) -> gtsam.NonlinearFactorGraph:
        opt, kf, t = self.opt, self.kf, self.kf.t_s
        g = gtsam.NonlinearFactorGraph()
        for i, pim in enumerate(self.pims):
            g.add(gtsam.ImuFactor(self.X(i), self.V(i), self.X(i + 1), self.V(i + 1), self.B(self.bias_of_kf[i]), pim))
        bias = self.model.bias
        mean, sig0 = gtsam.imuBias.ConstantBias(), bias.initial_sigma()
        if self.gyro_prior is not None:
            mean, sig0 = gtsam.imuBias.ConstantBias(np.zeros(3), self.gyro_prior[0]), np.r_[sig0[:3], self.gyro_prior[1]]
        g.add(gtsam.PriorFactorConstantBias(self.B(0), mean, gtsam.noiseModel.Diagonal.Sigmas(sig0)))
        for j in range(1, self.n_bias):
            _, sig = bias.transition(opt.bias_interval_s)
            g.add(gtsam.BetweenFactorConstantBias(self.B(j - 1), self.B(j), gtsam.imuBias.ConstantBias(),
                                                  gtsam.noiseModel.Diagonal.Sigmas(sig)))
        zupt = gtsam.noiseModel.Isotropic.Sigma(3, opt.sigma_zupt_mps)
        for i in np.flatnonzero(kf.stance >= 0):
            g.add(gtsam.PriorFactorVector(self.V(i), np.zeros(3), zupt))
        hold = np.array([np.radians(opt.sigma_hold_deg_per_sqrt_s)] * 3 + [opt.sigma_hold_m_per_sqrt_s] * 3)
        same = np.flatnonzero((kf.stance[:-1] >= 0) & (kf.stance[:-1] == kf.stance[1:]))
        for i in same:
            noise = gtsam.noiseModel.Diagonal.Sigmas(hold * np.sqrt(t[i + 1] - t[i]))
            g.add(gtsam.BetweenFactorPose3(self.X(i), self.X(i + 1), gtsam.Pose3(), noise))
        tilt = np.radians(opt.start_tilt_sigma_deg)
        start = gtsam.Pose3(states[0].attitude(), self.start_w)
        g.add(gtsam.PriorFactorPose3(self.X(0), start, gtsam.noiseModel.Diagonal.Sigmas(
            np.array([tilt, tilt, np.radians(heading_sigma_deg)] + [start_sigma_m] * 3))))
        self.n_zupt, self.n_hold, self.closed = int((kf.stance >= 0).sum()), len(same), False
        if closure:
            last = len(t) - 1
            if kf.stance[last] < 0 or kf.stance[last] == 0:
                raise DataError(self.imu_path, f"foot {self.name!r}: closure needs the walk to end standing still "
                                                "(its last samples are not a stance)", field="t_s")
            noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e3] * 3 + [closure_sigma_m] * 3))  # rotation free
            g.add(gtsam.BetweenFactorPose3(self.X(0), self.X(last), gtsam.Pose3(), noise))
            self.closed = True
        return g

    def insert_initial(self, values: gtsam.Values, states, bg) -> None:
        for i, s in enumerate(states):
            values.insert(self.X(i), s.pose())
            values.insert(self.V(i), s.velocity())
        for j in range(self.n_bias):
            values.insert(self.B(j), gtsam.imuBias.ConstantBias(np.zeros(3), bg))
