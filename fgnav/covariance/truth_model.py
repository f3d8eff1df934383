"""The truth model of ``fgnav predict --true-noise``: what the noise of some rows really is.

The estimator (the filter model) weights each row with the sigma of its run option; the truth model
says what the error on those rows really is, per option key (docs/covariance.md, "Actual error"):

- a number: white noise of that sigma (0: the row is exact);
- ``truth-rms``: white noise at the RMS of the error the truth itself shows on those rows;
- ``truth``: that error itself, a known signal (the same in every simulated run of the route), whose
  effect is a deterministic bias of the estimate (:mod:`fgnav.covariance.actual`).

The error on the rows is taken from the truth, never from an estimate: for the non-holonomic
constraint it is the velocity of the constraint's point in vehicle axes, from ``truth.csv``
(attitude, velocity), the IMU's gyro less the true bias (``truth_imu_bias.csv``) for the lever-arm
term, and the true mounting of the IMU in the vehicle (``truth_odometer.csv``
``mount_pitch_deg``, ``mount_heading_deg``), through the block's own model
(:class:`fgnav.sensors.odometer.NonHolonomicModel`), i.e. exactly the residual the constraint
would show at the true state.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gtsam
import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import V, X

from ..errors import ConfigError, DataError
from ..options import RunOptions
from ..recording import Recording

#: run-option key -> (sensor block, row within each of the block's factors)
TRUE_NOISE_KEYS = {
    "aiding.nhc.sigma_lateral_mps": ("nhc", 0),
    "aiding.nhc.sigma_vertical_mps": ("nhc", 1),
}
#: the values of --true-noise that are not a sigma
FROM_TRUTH = ("truth", "truth-rms")


@dataclass(frozen=True)
class TrueNoise:
    """One entry of the truth model: run-option ``key`` and its true ``value`` (a sigma in the option's
    unit, or one of :data:`FROM_TRUTH`)."""

    key: str
    value: float | str

    @classmethod
    def parse(cls, key: str, value) -> TrueNoise:
        if key not in TRUE_NOISE_KEYS:
            raise ConfigError(f"--true-noise {key}: not a key of the truth model; known: {', '.join(TRUE_NOISE_KEYS)}")
        if isinstance(value, str) and value in FROM_TRUTH:
            return cls(key, value)
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"--true-noise {key}={value}: expected a sigma >= 0 or one of {', '.join(FROM_TRUTH)}") from None
        if not v >= 0:
            raise ConfigError(f"--true-noise {key}={value}: a sigma must be >= 0")
        return cls(key, v)

    def assumed(self, options: RunOptions) -> float:
        """The estimator's sigma for these rows (the run option's value)."""
        node = options.model_dump()
        for p in self.key.split("."):
            node = node[p]  # the key is one of TRUE_NOISE_KEYS, each a run option
        return float(node)


@dataclass
class RowModel:
    """Per block: the rows of each factor the truth model covers, the true over the assumed variance
    per row, and the known error per factor and row (whitened by the assumed sigma) or None."""

    block: str
    rows: list[int]
    s: np.ndarray
    u: np.ndarray | None
    true_rms: dict[str, float]


def nhc_true_velocity(problem, values: gtsam.Values, rec: Recording) -> np.ndarray:
    """(n, 2) [m/s]: lateral and vertical velocity of the NHC point in vehicle axes at the truth, for the
    block's constrained keyframes (the residual of the constraint at the true state and mounting)."""
    block = problem.block("nhc")
    path = Path(rec.source) / "truth_odometer.csv" if rec.source else None
    if path is None or not path.exists():
        raise DataError(rec.source, "--true-noise ...=truth needs the true mounting of the IMU in the vehicle "
                        "(truth_odometer.csv, mount_pitch_deg and mount_heading_deg, as fgnav simulate writes it)")
    tab = pd.read_csv(path)
    for c in ("t_s", "mount_pitch_deg", "mount_heading_deg"):
        if c not in tab:
            raise DataError(path, "missing column", field=c)
    ctx = block.ctx
    kf = block.kf
    t = ctx.t_kf[kf]
    R = np.array([values.atPose3(X(int(i))).rotation().matrix() for i in kf]).reshape(-1, 3, 3)
    v = np.array([values.atVector(V(int(i))) for i in kf]).reshape(-1, 3)
    w = ctx.corrected_gyro(values, kf)  # values hold the true IMU bias (truth_values)
    mount = np.radians(np.stack([np.interp(t, tab["t_s"], tab["mount_pitch_deg"]),
                                 np.interp(t, tab["t_s"], tab["mount_heading_deg"])], axis=1))
    return block.model.residual(R, v, w, ctx.frame.omega_ie_w, mount)


#: block -> the error its rows show at the truth, in the rows' unit, one row per factor
TRUE_ERROR = {"nhc": nhc_true_velocity}


def row_models(entries: list[TrueNoise], problem, values, rec: Recording, options: RunOptions) -> list[RowModel]:
    """The truth model grouped per block, with the true errors taken from the truth where asked for."""
    by_block: dict[str, list[TrueNoise]] = {}
    for e in entries:
        by_block.setdefault(TRUE_NOISE_KEYS[e.key][0], []).append(e)
    out = []
    for name, es in by_block.items():
        if problem.block(name) is None:
            raise ConfigError(f"--true-noise {es[0].key}: the {name} block is not in the problem (left out, or no data)")
        es = sorted(es, key=lambda e: TRUE_NOISE_KEYS[e.key][1])
        rows = [TRUE_NOISE_KEYS[e.key][1] for e in es]
        if len(set(rows)) != len(rows):
            raise ConfigError(f"--true-noise {es[0].key}: given twice")
        err = TRUE_ERROR[name](problem, values, rec) if any(isinstance(e.value, str) for e in es) else None
        n = len(problem.block(name).kf)
        s = np.empty((n, len(es)))
        u = np.zeros((n, len(es))) if any(e.value == "truth" for e in es) else None
        rms = {}
        for j, e in enumerate(es):
            a = e.assumed(options)
            if e.value == "truth":
                s[:, j] = 0.0
                u[:, j] = err[:, rows[j]] / a
            elif e.value == "truth-rms":
                s[:, j] = np.mean(err[:, rows[j]] ** 2) / a**2
            else:
                s[:, j] = (e.value / a) ** 2
            if err is not None:
                rms[e.key] = float(np.sqrt(np.mean(err[:, rows[j]] ** 2)))
        out.append(RowModel(name, rows, s.ravel(), None if u is None else u.ravel(), rms))
    return out
