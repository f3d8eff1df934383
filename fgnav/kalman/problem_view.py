"""The one place where the Kalman baselines read a :class:`~fgnav.graph.problem.Problem`'s GNSS part.

The Problem holds GNSS in a sensor block (``problem.gnss``: prepared epochs ``gd``, the shared
models, the configured receiver bias).  Everything else the filter needs (keyframes, IMU, bias
process, priors, frame) is the Problem's backbone.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GnssView:
    """What the filter uses of the GNSS sensor.

    Attributes
    ----------
    gd : prepared epochs (``t_s``, ``kf``, ``z_w``, ``C_wn``, ``sigma_p``, ``vel_n``, ``sigma_v``)
    pos_model, vel_model : :mod:`fgnav.sensors.gnss` models (shared with the graph's factors)
    use_velocity : bool
    bias : fgnav.config.GnssBias or None
        Configured receiver position bias (Gauss-Markov, ENU).
    """

    gd: object
    pos_model: object
    vel_model: object
    use_velocity: bool
    bias: object | None

    @property
    def bias_sigma(self) -> np.ndarray | None:
        b = self.bias
        return None if b is None else np.array([b.sigma_e_m, b.sigma_n_m, b.sigma_u_m], float)


def gnss_view(problem) -> GnssView:
    """The GNSS part of ``problem``.

    Raises
    ------
    fgnav.errors.ConfigError
        The problem has no GNSS (the filter is initialised and anchored by it).
    """
    from ..errors import ConfigError

    blk = problem.block("gnss")
    if blk is None:
        raise ConfigError("the Kalman baselines need GNSS (their initial state and anchor); this recording has none "
                          "or it was left out with RunOptions.without")
    return GnssView(blk.gd, blk.pos_model, blk.vel_model, bool(blk.use_velocity), blk.bias)


def zupt_view(problem):
    """The Problem's stationary-constraint block (``kf_still``, ``pairs``, ``opt`` sigmas), or None."""
    return problem.block("zupt")


#: sensor blocks the Kalman baselines have measurement updates for (:mod:`fgnav.kalman.aiding`); some
#: modes of them are still refused (:func:`fgnav.kalman.aiding.unsupported_mode`)
SUPPORTED_BLOCKS = frozenset({"gnss", "zupt", "odometer", "nhc", "baseline", "ranges", "depth"})


def check_supported(problem) -> None:
    """Refuse a Problem with sensors, or sensor modes, the filter has no update for (the comparison
    would not be like for like).

    Raises
    ------
    fgnav.errors.ConfigError
        Naming the sensors and how to leave them out (``RunOptions.without``), or the mode and the
        setting that selects it.
    """
    from ..errors import ConfigError
    from .aiding import unsupported_mode

    blocks = list(problem.blocks)
    others = sorted(b.name for b in blocks if b.name not in SUPPORTED_BLOCKS)
    if others:
        raise ConfigError(
            f"the Kalman baselines have no measurement update for {', '.join(others)} (supported: "
            f"{', '.join(sorted(SUPPORTED_BLOCKS))}); a comparison would not use the same data -- leave them "
            f"out of every method with RunOptions.without = {others}"
        )
    for b in blocks:
        reason = unsupported_mode(b)
        if reason:
            raise ConfigError(f"the Kalman baselines cannot use this configuration: {reason}")


def unsupported_mode_of(name: str, rec, options) -> str | None:
    """Why a supported sensor of ``rec`` would still be refused as configured (see
    :func:`fgnav.kalman.aiding.unsupported_mode`), judged from the recording and the options alone."""
    if name == "odometer":
        st = rec.streams.get("odometer")
        if st is not None and st.kind == "distance" and options.aiding.odometer.distance_window_m > 0:
            return "odometer distance windows"
    if name == "ranges":
        st = rec.streams["ranges"]
        if st.config.measurement != "range":
            return f"{st.config.measurement} ranges"
        if options.ranging.ranges.beacons == "unknown" or any(b.status == "unknown" for b in st.beacons):
            return "beacons of unknown position"
    return None


def unsupported_sensors(rec, options) -> list[str]:
    """Aiding sensors a Problem would build for ``rec`` that the Kalman baselines cannot use (no
    update, or a mode of it the filter refuses)."""
    from ..graph.problem import BLOCKS  # the registry imports every block: only when asked

    skip = set(options.without)
    out = []
    for name, (present, _) in BLOCKS.items():
        if name in skip or not present(rec):
            continue
        if name not in SUPPORTED_BLOCKS or unsupported_mode_of(name, rec, options):
            out.append(name)
    return sorted(out)
