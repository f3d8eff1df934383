"""The walk's graph: every foot's backbone, the magnetometer and floor factors and the bounds between the
feet (what the offline smoother, :mod:`fgnav.pedestrian.walk`, optimises and the online walk,
:mod:`fgnav.pedestrian.online`, feeds its fixed-lag smoother with; docs/pedestrian.md)."""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import gtsam
import numpy as np

from ..io.dataset import read_imu
from ..recording import ImuStream, Recording
from ..sensors.imu import ImuModel
from ..solution import Solution
from .backbone import FootBackbone, FootKeyframes, WalkOptions, foot_keyframes
from .magnetometer import flat_floor_factors, mag_factors, read_mag, stance_means

_KEYS = ("xvb", "ywc", "zud")


@dataclass(frozen=True)
class WalkSettings:
    """What of the walk's knowledge a run uses (the S7 columns)."""

    feet: tuple[str, ...] | None = None  #: None: every foot of the dataset
    closure: bool = True  #: use a declared closed loop
    foot_bound: bool = True  #: the inter-foot bound (two feet)
    bound_sigma_m: float = 0.05
    #: (mean, sigma) [m] of the feet's distance at the moving foot's mid-swing, a two-sided range factor
    #: (Huber) beside the bound; None: the dataset's ``pedestrian.mid_swing_distance_m`` (when declared)
    mid_swing_distance_m: tuple[float, float] | None = None
    marginals: bool = True  #: the sigmas (most of the run time; tools/s7_table.py needs none)
    magnetometer: bool = True  #: the stance heading from the feet's magnetometers, when the dataset has them
    flat_floor: bool = True  #: the declared flat floor, when the dataset declares it


def walk_options(rec: Recording) -> WalkOptions:
    """:class:`WalkOptions` with the dataset's declared stance model (``pedestrian.stance``) applied."""
    opt = WalkOptions()
    st = rec.config.pedestrian.stance
    if st is None:
        return opt
    over = {k: v for k, v in (("sigma_zupt_mps", st.speed_sigma_mps), ("sigma_hold_deg_per_sqrt_s", st.hold_deg_per_sqrt_s),
                              ("sigma_hold_m_per_sqrt_s", st.hold_m_per_sqrt_s)) if v is not None}
    if st.trim_s is not None:
        over["shoe"] = replace(opt.shoe, trim_s=st.trim_s)
    if st.standstill_gyro_bias is not None:
        over["standstill_gyro_bias"] = st.standstill_gyro_bias
    return replace(opt, **over)


def foot_imus(rec: Recording) -> dict[str, ImuStream]:
    """Every foot's IMU stream (the dataset's ``imu`` is the first foot's; the others are read here)."""
    ped = rec.config.pedestrian
    folder = Path(rec.source)
    out = {}
    for foot in ped.feet:
        if foot.imu_file == rec.config.imu.file:
            out[foot.name] = rec.imu
        else:
            out[foot.name], _ = read_imu(folder / foot.imu_file, rec.config.imu.model_copy(update={"file": foot.imu_file}))
    return out


@dataclass
class WalkResult:
    """Per foot: a :class:`~fgnav.solution.Solution` and its keyframes; the solver's figures."""

    solutions: dict[str, Solution]
    keyframes: dict[str, FootKeyframes]
    stats: dict
    integrity: dict


def _bound_pairs(a: FootBackbone, b: FootBackbone) -> list[tuple[int, int]]:
    """``(i in a, j in b)``: a's mid-swing keyframes and b's stance keyframe nearest in time, when b stands."""
    out = []
    tb = b.kf.t_s
    starts = np.array([s for s, _ in b.kf.stances])
    ends = np.array([e for _, e in b.kf.stances])
    for i in a.kf.mid_swing:
        t = a.kf.t_s[i]
        n = np.searchsorted(starts, t, side="right") - 1
        if n < 0 or t > ends[n]:
            continue  # b is not standing then (both feet in the air: a misdetection)
        cand = np.flatnonzero(b.kf.stance == n)
        out.append((int(i), int(cand[np.argmin(np.abs(tb[cand] - t))])))
    return out


@dataclass
class WalkGraph:
    """The walk's factors, initial values and foot backbones (what :func:`solve_walk` optimises and the
    online walk feeds its smoother with); ``bounds`` / ``sides``: inter-foot bound and mid-swing factors;
    ``core``: every factor but the magnetometer's, ``mag_gauss``: the magnetometer's without their kernel
    (the marginals' graph, :func:`fgnav.pedestrian.magnetometer.inlier_factors`)."""

    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    feet: dict[str, FootBackbone]
    bounds: int
    sides: int
    core: gtsam.NonlinearFactorGraph
    mag_gauss: gtsam.NonlinearFactorGraph


def build_walk(rec: Recording, opt: WalkOptions, settings: WalkSettings, names: list[str],
               imus: dict[str, ImuStream]) -> WalkGraph:
    """Every foot's backbone (keyframes, initial guess, factors), the magnetometer and floor factors and
    the bounds between the feet."""
    ped = rec.config.pedestrian
    cfg = {f.name: f for f in ped.feet}
    model = ImuModel(rec.config.imu.noise, rec.frame)
    graph, values, feet = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
    mag_robust, mag_gauss = gtsam.NonlinearFactorGraph(), gtsam.NonlinearFactorGraph()
    for n, name in enumerate(names):
        f = cfg[name]
        path = Path(rec.source) / f.imu_file
        kf = foot_keyframes(imus[name], opt, name, path)
        fb = FootBackbone(name, imus[name], model, rec.frame, f.start_enu_m, f.start_heading_deg, kf, opt, _KEYS[n], path)
        states, bg = fb.initial_guess()
        graph.push_back(fb.factors(settings.closure and ped.closed_loop, ped.closure_sigma_m, ped.start_sigma_m,
                                   ped.start_heading_sigma_deg, states))
        fb.insert_initial(values, states, bg)
        fb.n_mag = fb.n_floor = 0
        if settings.flat_floor and ped.flat_floor:
            floor = flat_floor_factors(fb.X, kf.stance, fb.start_w[2], ped.flat_floor_sigma_m)
            graph.push_back(floor)
            fb.n_floor = floor.size()
        if settings.magnetometer and ped.magnetometer is not None and f.mag_file is not None:
            t_m, m_b = read_mag(Path(rec.source) / f.mag_file)
            means, counts = stance_means(t_m, m_b, kf.stances)
            mag = ped.magnetometer
            fm = mag_factors(fb.X, kf.stance, means, counts, mag.field_w_uT(), f.mag_hard_iron_uT,
                             mag.stance_sigma_uT(counts), mag.robust_k)
            fb.n_mag = fm.size()
            mag_robust.push_back(fm)  # into the graph after the bounds (the marginals' graph has its own)
            mag_gauss.push_back(mag_factors(fb.X, kf.stance, means, counts, mag.field_w_uT(), f.mag_hard_iron_uT,
                                            mag.stance_sigma_uT(counts), None))
        feet[name] = fb
    bounds = sides = 0
    if settings.foot_bound and len(feet) == 2:
        a, b = feet.values()
        s = settings.bound_sigma_m
        noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.L2WithDeadZone(ped.max_foot_separation_m / s),
                                               gtsam.noiseModel.Isotropic.Sigma(1, s))
        side, mid = None, settings.mid_swing_distance_m
        if mid is None and ped.mid_swing_distance_m is not None:
            mid = (ped.mid_swing_distance_m, ped.mid_swing_distance_sigma_m)
        if mid is not None:
            d, sd = mid
            side = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber(2.0), gtsam.noiseModel.Isotropic.Sigma(1, sd))
        for x, y in ((a, b), (b, a)):
            for i, j in _bound_pairs(x, y):
                graph.add(gtsam.RangeFactorPose3(x.X(i), y.X(j), 0.0, noise))
                if side is not None:
                    graph.add(gtsam.RangeFactorPose3(x.X(i), y.X(j), d, side))
                    sides += 1
                bounds += 1
    core = gtsam.NonlinearFactorGraph()
    core.push_back(graph)  # every factor but the magnetometer's (shared, not copied)
    graph.push_back(mag_robust)
    return WalkGraph(graph, values, feet, bounds, sides, core, mag_gauss)




def factor_counts(wg: WalkGraph) -> dict[str, int]:
    """The walk's factors by kind (``summary.json`` ``factors``), offline and online alike."""
    feet = wg.feet.values()
    return {"imu": sum(len(fb.pims) for fb in feet), "zero_velocity": sum(fb.n_zupt for fb in feet),
            "stance_hold": sum(fb.n_hold for fb in feet), "closure": sum(fb.closed for fb in feet),
            "foot_bound": wg.bounds, "mid_swing_distance": wg.sides, "magnetometer": sum(fb.n_mag for fb in feet),
            "flat_floor": sum(fb.n_floor for fb in feet)}


def stance_speed_check(feet: dict[str, FootBackbone], solutions: dict[str, Solution]) -> tuple[dict[str, float], list[str]]:
    """Per foot, the RMS velocity of its stance keyframes over the stated zero-velocity sigma, and the
    integrity reasons of the feet where it exceeds 3 (the stance model does not hold)."""
    scale = {}
    for name, fb in feet.items():
        v = solutions[name].v_w[fb.kf.stance >= 0]
        scale[name] = float(np.sqrt(np.mean(v ** 2)) / fb.opt.sigma_zupt_mps)
    reasons = [f"foot {n}: velocity in stance {z:.1f} times its stated sigma (RMS)" for n, z in scale.items() if z > 3.0]
    return scale, reasons
