"""The vehicle's calibration states, owned by the problem and shared by the blocks that use them.

With an odometer in use: nodes ``O(j) = [k, theta_m, psi_m]`` -- the odometer's scale-factor error
(true speed = (1 + k) x measured) and the pitch and heading of the vehicle axis relative to the IMU
[rad] -- constant over the keyframes of a node's span (``odometer.calibration_interval_s``, default
60 s), linked by an exactly linear process: ``k`` a random walk (S1) or first-order Gauss-Markov process
(S2), the mounting angles a random walk of ``mounting_rw_deg_per_sqrt_h`` (default 0: constant, held by
a numerically tight 1e-6 rad link between nodes).  One vector per node keeps every measurement factor
on three keys (``X``, ``V``, ``O``), which GTSAM builds directly in C++.

Without an odometer (a non-holonomic constraint alone): a constant ``N(0) = [theta_m, psi_m]`` with the
prior of ``dataset.yaml``'s odometer section or ``nhc.mounting_sigma_deg``.

The odometer block (:mod:`fgnav.graph.odometer_block`) and the non-holonomic constraint
(:mod:`fgnav.graph.nhc_block`) read the states through :class:`VehicleCalibration`'s accessors; the
problem lists it among its blocks (name ``vehicle``, just before them) so that its priors, process and
outputs go where every block's do.
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import N, O

from .blocks import SensorBlock
from .linear import linear_container

#: link between consecutive nodes of a constant state [rad]: tight, yet conditioned like the IMU bias chain
_CONSTANT_LINK_RAD = 1e-6


class CalibrationNodes:
    """Nodes of a slowly varying calibration vector over the keyframes, and their exactly linear process.

    Parameters
    ----------
    t_kf : (K,) float
        Keyframe times [s].
    interval_s : float
        Node spacing; node ``j`` holds the keyframes with ``floor((t - t0) / interval_s) == j``.
    symbol : callable
        Key of node ``j`` (e.g. ``gtsam.symbol_shorthand.O``).
    t_origin : float, optional
        Start of the node grid.  None (a whole problem): the first keyframe, and a node's time is its
        first keyframe's.  A window of a stream (online mode) passes the stream's origin: the nodes
        are then those of the whole stream and a node's time is its start on the grid, which the
        window's keyframes cannot tell (the window may begin inside the node).
    """

    def __init__(self, t_kf: np.ndarray, interval_s: float, symbol, t_origin: float | None = None):
        origin = float(t_kf[0]) if t_origin is None else float(t_origin)
        raw = np.floor((t_kf - origin) / interval_s + 1e-9).astype(int)
        u, self.node_of_kf = np.unique(raw, return_inverse=True)
        self.J = int(self.node_of_kf.max()) + 1
        self.node_kf = np.array([int(np.flatnonzero(self.node_of_kf == j)[0]) for j in range(self.J)])
        #: start of each node on the grid: the same node has the same time in every window of a stream
        self.t_grid = origin + u * float(interval_s)
        self.t_node = t_kf[self.node_kf] if t_origin is None else self.t_grid
        self.symbol = symbol

    def key(self, j: int) -> int:
        return self.symbol(int(j))

    def nodes(self, i0: int, i1: int) -> np.ndarray:
        """Nodes touched by keyframes ``i0..i1``."""
        return np.arange(int(self.node_of_kf[i0]), int(self.node_of_kf[i1]) + 1)

    def process_factors(self, phi_sigma) -> list:
        """``(keyframe, factor)`` pairs linking node ``j`` to ``j+1``: ``O(j+1) - phi O(j) = w``.

        ``phi_sigma(dt_s) -> (phi, sigma_w)`` per component.
        """
        dim = len(phi_sigma(1.0)[0])
        lin = gtsam.Values()
        for j in range(self.J):
            lin.insert(self.key(j), np.zeros(dim))
        out = []
        for j in range(self.J - 1):
            phi, sw = phi_sigma(float(self.t_node[j + 1] - self.t_node[j]))
            f = linear_container([self.key(j + 1), self.key(j)], [np.diag(1 / sw), np.diag(-phi / sw)], np.zeros(dim), lin)
            out.append((int(self.node_kf[j + 1]), f))
        return out

    def select(self, factors, i0: int, i1: int) -> list:
        """Process factors inside keyframes ``i0..i1`` (both of their nodes touched by the window)."""
        return [f for kf, f in factors if i0 < kf <= i1]


def _gm_or_rw(sigma0: float, rw_per_sqrt_s: float, tau_s: float | None):
    """``(phi, sigma_w)`` of a scalar random walk (``tau_s`` None) or Gauss-Markov process (stationary sigma0)."""
    def f(dt):
        if tau_s is None:
            return 1.0, rw_per_sqrt_s * np.sqrt(dt)
        phi = np.exp(-dt / tau_s)
        return phi, sigma0 * np.sqrt(max(1.0 - phi * phi, 1e-18))
    return f


@dataclass(frozen=True)
class VehicleKalmanView:
    """What the Kalman baselines use of the vehicle calibration: its layout (with the odometer's scale
    factor or not), prior, nodes and their process ``phi_sigma(dt_s) -> (phi, sigma_w)``."""

    with_odometer: bool
    prior_mean: np.ndarray
    prior_sigma: np.ndarray
    nodes: CalibrationNodes | None
    phi_sigma: object


class VehicleCalibration(SensorBlock):
    """The vehicle calibration states (see the module documentation).

    Parameters
    ----------
    rec : Recording
    options : RunOptions
    with_odometer : bool
        An odometer block is in use: the nodes ``O(j)`` with the scale factor; else ``N(0)``.
    delay_s : float
        Online delay of the blocks that measure the states (their process factors go in with them).
    """

    name = "vehicle"

    def __init__(self, rec, options, with_odometer: bool, delay_s: float = 0.0):
        self.with_odometer = with_odometer
        self.delay_s = float(delay_s)
        odo = rec.config.odometer
        self.interval_s = options.aiding.odometer.calibration_interval_s
        if with_odometer:
            sf = odo.scale_factor
            self.scale = sf
            self.sigma_k0 = sf.initial_sigma
            self.k_process = _gm_or_rw(sf.initial_sigma, sf.rw_per_sqrt_h / 60.0, sf.corr_time_s)
        self.mount0 = np.radians([odo.mounting_pitch_deg, odo.mounting_heading_deg]) if odo is not None else np.zeros(2)
        sm = odo.mounting_sigma_deg if odo is not None else options.aiding.nhc.mounting_sigma_deg
        self.sigma_mount = np.radians(sm)
        self.mount_rw = np.radians(options.aiding.odometer.mounting_rw_deg_per_sqrt_h) / 60.0  # rad/sqrt(s)

    # ------------------------------------------------------------------ layout
    @property
    def prior_mean(self) -> np.ndarray:
        """``[k, theta_m, psi_m]`` (with the odometer) or ``[theta_m, psi_m]``."""
        return np.array([0.0, *self.mount0]) if self.with_odometer else self.mount0.copy()

    @property
    def prior_sigma(self) -> np.ndarray:
        if self.with_odometer:
            return np.array([self.sigma_k0, self.sigma_mount, self.sigma_mount])
        return np.full(2, self.sigma_mount)

    @property
    def mount_slice(self) -> slice:
        """Where the mounting angles are in the state vector."""
        return slice(1, 3) if self.with_odometer else slice(0, 2)

    def phi_sigma(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Transition and process sigma of the node process over ``dt_s``: ``O(j+1) = phi O(j) + w``."""
        phi_k, s_k = self.k_process(dt_s)
        s_m = max(self.mount_rw * np.sqrt(dt_s), _CONSTANT_LINK_RAD)
        return np.array([phi_k, 1.0, 1.0]), np.array([max(s_k, 1e-12), s_m, s_m])

    def attach(self, ctx) -> None:
        super().attach(ctx)
        self._prior_noise = gtsam.noiseModel.Diagonal.Sigmas(self.prior_sigma)
        if self.with_odometer:
            # a window of a stream (online mode) has the stream's time origin: nodes on the stream's grid
            self.nodes = CalibrationNodes(ctx.t_kf, self.interval_s, O, ctx.t_origin)
            self._process = self.nodes.process_factors(self.phi_sigma)

    def key(self, i: int) -> int:
        """Key of the calibration state used at keyframe ``i``."""
        return O(int(self.nodes.node_of_kf[i])) if self.with_odometer else N(0)

    def at(self, values, kf: np.ndarray) -> np.ndarray:
        """The states at keyframes ``kf``, ``(n, 3)`` or ``(n, 2)`` (one lookup per node)."""
        kf = np.asarray(kf, int)
        if not self.with_odometer:
            return np.broadcast_to(values.atVector(N(0)), (len(kf), 2))
        nodes = self.nodes.node_of_kf[kf]
        u, inv = np.unique(nodes, return_inverse=True)
        c = np.array([values.atVector(O(int(j))) for j in u]).reshape(-1, 3)
        return c[inv]

    def mount_at(self, values, kf: np.ndarray) -> np.ndarray:
        """Mounting angles ``[theta_m, psi_m]`` [rad] at keyframes ``kf``, ``(n, 2)``."""
        return self.at(values, kf)[:, self.mount_slice]

    # ------------------------------------------------------------------ the block interface
    def key_kinds(self) -> dict[str, str]:
        """Both layouts' kinds: an online window without odometer samples has ``N(0)`` while the
        smoother may hold ``O(j)`` from other windows (and the other way round)."""
        return {"o": "odometer calibration (scale factor, mounting angles)",
                "n": "vehicle mounting angles (non-holonomic constraint)"}

    def key_getters(self) -> dict[str, str]:
        return {"o": "atVector", "n": "atVector"}

    def key_time(self, char: str, index: int) -> float | None:
        if char == "o":  # the node's start on its grid: the same in every window (online mode)
            return float(self.nodes.t_grid[index])
        return None

    def insert_initial(self, values, i0: int, i1: int) -> None:
        if not self.with_odometer:
            if not values.exists(N(0)):
                values.insert(N(0), self.mount0.copy())
            return
        for j in self.nodes.nodes(i0, i1):
            k = self.nodes.key(j)
            if not values.exists(k):
                prev = self.nodes.key(j - 1) if j > 0 else None
                values.insert(k, values.atVector(prev) if prev is not None and values.exists(prev) else self.prior_mean)

    def static_factors(self, i0: int, i1: int, first_window: bool) -> list:
        if not self.with_odometer:
            return [gtsam.PriorFactorVector(N(0), self.mount0, self._prior_noise)] if first_window else []
        out = [gtsam.PriorFactorVector(O(0), self.prior_mean, self._prior_noise)] if first_window else []
        return out + self.nodes.select(self._process, i0, i1)

    def due_range(self, t0_s: float, t1_s: float) -> tuple[int, int] | None:
        """A node's process factor at the node's first keyframe (at or after the node's start on its
        grid, hence ``ahead=1``)."""
        return self.keyframe_span(t0_s, t1_s, back=1, ahead=1)

    def online_delay_s(self) -> float:
        return self.delay_s

    def window_priors(self, values, i0: int, i1: int) -> list:
        k = self.key(i0)
        return [gtsam.PriorFactorVector(k, values.atVector(k), self._prior_noise)]

    def factor_counts(self) -> dict[str, int]:
        return {"odometer_calibration_process": len(self._process)} if self.with_odometer else {}

    def kalman_view(self) -> VehicleKalmanView:
        """The calibration states for the Kalman baselines (:class:`fgnav.kalman.aiding.CalibrationStates`)."""
        return VehicleKalmanView(self.with_odometer, self.prior_mean, self.prior_sigma,
                                 self.nodes if self.with_odometer else None, self.phi_sigma)

    # ------------------------------------------------------------------ outputs
    def node_estimates(self, values, marginals) -> tuple[np.ndarray, np.ndarray]:
        """Calibration ``[k, theta_m, psi_m]`` and 1-sigma at every node, ``(J, 3)`` each."""
        est = np.array([values.atVector(O(j)) for j in range(self.nodes.J)])
        if marginals is None:
            return est, np.full_like(est, np.nan)
        sig = np.array([np.sqrt(np.diag(marginals.covariance(O(j)))) for j in range(self.nodes.J)])
        return est, sig

    def prior_sigma_nodes(self) -> np.ndarray:
        """Prior 1-sigma of ``[k, theta_m, psi_m]`` at every node (the process alone), ``(J, 3)``."""
        t = self.nodes.t_node - self.nodes.t_node[0]
        sf = self.scale
        if sf.corr_time_s is None:
            sk = np.sqrt(self.sigma_k0**2 + (sf.rw_per_sqrt_h / 60.0) ** 2 * t)
        else:
            sk = np.full(len(t), self.sigma_k0)
        sm = np.sqrt(self.sigma_mount**2 + self.mount_rw**2 * t)
        return np.column_stack([sk, sm, sm])

    def calibration_entries(self, values, marginals) -> list[dict]:
        """Scale factor and mounting angles for :mod:`fgnav.calibration` (first node; all nodes
        summarised), or the constant mounting angles without an odometer."""
        d = np.degrees(1.0)
        if not self.with_odometer:
            est = values.atVector(N(0))
            sig = np.sqrt(np.diag(marginals.covariance(N(0)))) if marginals is not None else np.full(2, np.nan)
            return [{"name": f"nhc.mounting_{c}", "unit": "deg", "estimate": np.array([est[i] * d]),
                     "sigma": np.array([sig[i] * d]), "prior_sigma": np.array([self.sigma_mount * d]),
                     "t_s": np.array([self.ctx.t_kf[0]]), "constant": True}
                    for i, c in enumerate(("pitch", "heading"))]
        est, sig = self.node_estimates(values, marginals)
        prior = self.prior_sigma_nodes()
        names = [("odometer.scale_factor", "1", 1.0), ("odometer.mounting_pitch", "deg", d),
                 ("odometer.mounting_heading", "deg", d)]
        out = []
        for c, (name, unit, f) in enumerate(names):
            out.append({"name": name, "unit": unit, "estimate": est[:, c] * f, "sigma": sig[:, c] * f,
                        "prior_sigma": prior[:, c] * f, "t_s": self.nodes.t_node,
                        "constant": c > 0 and self.mount_rw == 0.0})
        return out

    def tables(self, values, marginals) -> dict[str, pd.DataFrame]:
        """``odometer_calibration``: the node estimates with their sigmas (with an odometer)."""
        if not self.with_odometer:
            return {}
        est, sig = self.node_estimates(values, marginals)
        d = np.degrees(1.0)
        return {"odometer_calibration": pd.DataFrame({
            "t_s": self.nodes.t_node, "scale_factor": est[:, 0], "mounting_pitch_deg": est[:, 1] * d,
            "mounting_heading_deg": est[:, 2] * d, "sigma_scale_factor": sig[:, 0],
            "sigma_mounting_pitch_deg": sig[:, 1] * d, "sigma_mounting_heading_deg": sig[:, 2] * d})}
