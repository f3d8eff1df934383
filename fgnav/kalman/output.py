"""Filter/smoother states at the keyframes -> :class:`fgnav.solution.Solution` (the graph's conventions).

Covariances are mapped to the Solution's: ``P_pose`` in GTSAM's Pose3 tangent ``[rotation,
translation]`` in body axes (:func:`fgnav.kalman.state.pose_covariance`), ``P_vel`` in ``w``; the IMU
bias is reported at the graph's bias-node times, the GNSS bias at the GNSS epochs, in the same
tables the graph's GNSS block writes (``gnss_residuals``, ``gnss_bias``).

Calibration (:func:`add_calibration`): the graph's report (:func:`fgnav.calibration.collect` and
:func:`~fgnav.calibration.calibration_table`, with every block's own ``calibration_entries``) is
produced from the filter's estimates by handing it the states under the graph's keys
(:class:`KeyframeValues`), so names, units, prior sigmas and estimability are computed by the same
code.  Which keyframe stands for a graph variable: an IMU bias node ``B(j)`` the node's first
keyframe (as ``Solution.bias``); an odometer calibration node ``O(j)`` the *last* keyframe of its
span (for the filter, the estimate from all of the span's data; for the smoother every keyframe of
the span holds the same constant); a constant (``M(0)``, ``N(0)``, ``q(0)``, ``a(j)``) the last
keyframe (filtered with all data; the smoother's equals it there).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from ..solution import Solution
from .history import StateArrays
from .problem_view import GnssView
from .state import StateLayout, pose_covariance

_HAS_TABLES = "tables" in {f.name for f in dataclasses.fields(Solution)}


def gnss_bias_table(gnss: GnssView, layout: StateLayout, x: StateArrays, P: np.ndarray) -> pd.DataFrame | None:
    """GNSS receiver bias (ENU, m) with 1-sigma at the GNSS epochs, or None when not estimated."""
    if layout.G is None:
        return None
    kf = gnss.gd.kf
    b = x.g_n[kf]
    sig = np.sqrt(np.einsum("kii->ki", P[kf][:, layout.G, layout.G]))
    data = {"t_s": gnss.gd.t_s}
    for i, c in enumerate("enu"):
        data[f"bias_{c}_m"] = b[:, i]
    for i, c in enumerate("enu"):
        data[f"sigma_bias_{c}_m"] = sig[:, i]
    return pd.DataFrame(data)


def to_solution(problem, gnss: GnssView, layout: StateLayout, x: StateArrays, P: np.ndarray, method: str,
                residuals: pd.DataFrame | None = None) -> Solution:
    """Build a Solution from keyframe states ``x`` and error covariances ``P`` (K, n, n)."""
    L = layout
    idx = layout.pose_index
    P_pose = pose_covariance(P[:, idx[:, None], idx[None, :]], x.R_wb)
    P_vel = P[:, L.V, L.V].copy()
    j = problem.node_kf
    bias = x.b[j].copy()
    P_bias = P[j][:, L.B, L.B].copy()
    args = (problem.frame, problem.t_kf.copy(), x.R_wb.copy(), x.p_w.copy(), x.v_w.copy(), P_pose, P_vel,
            problem.t_node.copy(), bias, P_bias)
    gb = gnss_bias_table(gnss, layout, x, P)
    if _HAS_TABLES:
        sol = Solution(*args, method=method)
        if residuals is not None:
            sol.tables["gnss_residuals"] = residuals
        if gb is not None:
            sol.tables["gnss_bias"] = gb
    else:  # Solution without sensor tables: GNSS outputs as attributes
        kw = {}
        if gb is not None:
            kf = gnss.gd.kf
            kw = {"gnss_bias_t_s": gnss.gd.t_s.copy(), "gnss_bias_n": x.g_n[kf].copy(), "P_gnss_bias": P[kf][:, L.G, L.G].copy()}
        sol = Solution(*args, method=method, **kw)
        sol.gnss_residuals = residuals
    return sol


class KeyframeMarginals:
    """What :mod:`fgnav.calibration` asks of ``gtsam.Marginals``: ``covariance(key)``, from the filter's covariances."""

    def __init__(self):
        self._cov = {}

    def set(self, key: int, cov: np.ndarray) -> None:
        self._cov[int(key)] = np.atleast_2d(np.asarray(cov, float))

    def covariance(self, key: int) -> np.ndarray:
        return self._cov[int(key)]


def keyframe_values(problem, layout: StateLayout, cal, x: StateArrays, P: np.ndarray):
    """The filter's estimates under the graph's keys (``gtsam.Values``) and their covariances (:class:`KeyframeMarginals`).

    Holds the poses ``X(i)`` and velocities ``V(i)``, the IMU bias nodes ``B(j)``, the turn-on bias ``M(0)``, and the calibration variables of
    the blocks the filter estimates (odometer ``O(j)``, non-holonomic ``N(0)``, range calibration and
    uncertain beacons); see the module docstring for the keyframe that stands for each.
    """
    import gtsam
    from gtsam.symbol_shorthand import B, M, N, O, V, X

    L = layout
    K = len(x)
    values, mg = gtsam.Values(), KeyframeMarginals()
    for i in range(K):
        values.insert(X(i), gtsam.Pose3(gtsam.Rot3(x.R_wb[i]), x.p_w[i]))
        values.insert(V(i), x.v_w[i])
    for j, i in enumerate(problem.node_kf):
        i = int(i)
        values.insert(B(j), gtsam.imuBias.ConstantBias(x.b[i, :3], x.b[i, 3:]))
        mg.set(B(j), P[i][L.B, L.B])
    if L.M is not None:
        values.insert(M(0), gtsam.imuBias.ConstantBias(x.m[-1, :3], x.m[-1, 3:]))
        mg.set(M(0), P[-1][L.M, L.M])
    if cal is None or not cal.n:
        return values, mg

    def put(key, name, i):
        s = cal.slices[name]
        values.insert(key, x.c[i, cal.rel(name)].copy())
        mg.set(key, P[i][s, s])

    if "odometer" in cal.slices:
        nodes = problem.block("vehicle").nodes
        last = np.append(nodes.node_kf[1:] - 1, K - 1)
        for j in range(nodes.J):
            put(O(j), "odometer", int(last[j]))
    if "nhc_mount" in cal.slices:
        put(N(0), "nhc_mount", K - 1)
    rg = problem.block("ranges")
    if "range_cal" in cal.slices:
        put(rg.key_cal, "range_cal", K - 1)
    for name in cal.slices:
        if name.startswith("beacon "):
            put(rg.key_beacon(int(name.split()[1])), name, K - 1)
    return values, mg


def add_calibration(sol: Solution, problem, layout: StateLayout, cal, x: StateArrays, P: np.ndarray) -> None:
    """Put the calibration report (``tables["calibration"]``) and ``odometer_calibration`` into ``sol``."""
    if not _HAS_TABLES:
        return
    from ..calibration import calibration_table, collect

    values, mg = keyframe_values(problem, layout, cal, x, P)
    sol.tables["calibration"] = calibration_table(collect(problem, values, mg))
    veh = problem.block("vehicle")
    if veh is not None and cal is not None and "odometer" in cal.slices:
        # the vehicle calibration's own table (the odometer's residual table carries the graph's IRLS
        # weights, which the filter has not)
        sol.tables["odometer_calibration"] = veh.tables(values, mg)["odometer_calibration"]


def residual_table(gnss: GnssView, measurements, x: StateArrays, weights_p=None, weights_v=None) -> pd.DataFrame:
    """GNSS residuals (predicted - measured) at states ``x``, in measurement sigmas, as the graph reports them."""
    gd = gnss.gd
    n = len(gd.t_s)
    rp = np.empty((n, 3))
    rv = np.full((n, 3), np.nan)
    for m in range(n):
        xs = x[int(gd.kf[m])]
        rp[m] = measurements.position_residual(xs, m) / gd.sigma_p[m]
        if gnss.use_velocity:
            rv[m] = measurements.velocity_residual(xs, m) / gd.sigma_v[m]
    data = {"t_s": gd.t_s}
    for i, c in enumerate("enu"):
        data[f"pos_{c}_sigma"] = rp[:, i]
    data["pos_weight"] = np.ones(n) if weights_p is None else weights_p
    if gnss.use_velocity:
        for i, c in enumerate("enu"):
            data[f"vel_{c}_sigma"] = rv[:, i]
        data["vel_weight"] = np.ones(n) if weights_v is None else weights_v
    return pd.DataFrame(data)
