"""A user's linear-Gaussian state-space model: its description (YAML or Python) and its matrices.

The model (docs/covariance.md, "The model file")::

    dx = F x dt + G dw          continuous-time dynamics, w white with diagonal PSD
    y_j = h_j x + v_j           scalar measurements at their own rates, v_j white

is described state by state: each state is driven by one ``dynamics`` entry (random walk,
first-order Gauss-Markov, random constant, integrator, a general linear row, or a shaping filter
that owns several states in companion form), each with its own white noise.  Measurements are
linear combinations of states (coloured measurement noise is a Markov state added to the
combination), with a rate, a noise given either as a discrete sigma or as a PSD (the variance of a
1-s average; per sample ``R = psd * rate_hz``), and intervals where they are absent.  ``outputs`` name
further linear combinations whose sigma is reported (every state is reported by itself too).

Units: every state declares its unit; a PSD of a state's driving noise is in ``unit^2/s`` of the
state it drives (for a shaping filter, of its last state ``sn``, whose derivative the noise drives).

:func:`load_model` reads a YAML file; :class:`ModelSpec` can be built in Python as well.
:meth:`ModelSpec.build` turns either into the matrices of :class:`LinearModel`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import ConfigError, DataError


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class StateSpec(_Strict):
    name: str
    unit: str
    #: 1-sigma of the state at t = 0; when omitted, the stationary sigma of its own (stable) dynamics
    initial_sigma: float | None = Field(default=None, ge=0)


class RandomWalk(_Strict):
    type: Literal["random_walk"]
    state: str
    #: PSD of the driving white noise [unit^2/s]: the variance grows by psd per second
    psd: float = Field(ge=0)


class GaussMarkov(_Strict):
    """First-order Gauss-Markov ``dx = -x/tau dt + dw``, ``psd = 2 sigma^2 / tau``."""

    type: Literal["gauss_markov"]
    state: str
    tau_s: float = Field(gt=0)
    #: stationary 1-sigma [unit]
    sigma: float = Field(ge=0)


class RandomConstant(_Strict):
    type: Literal["random_constant"]
    state: str


class Integrator(_Strict):
    """``d state / dt = gain * of + w`` (position of a velocity, ...)."""

    type: Literal["integrator"]
    state: str
    of: str
    gain: float = 1.0
    psd: float = Field(default=0.0, ge=0)


class LinearRow(_Strict):
    """A general row of F: ``d state / dt = sum F[s] * s + w``."""

    type: Literal["linear"]
    state: str
    F: dict[str, float]
    psd: float = Field(default=0.0, ge=0)


class ShapingFilter(_Strict):
    """A stable n-th order shaping filter in companion form over ``states`` [s1 .. sn]:

    ``s1' = s2, ..., s(n-1)' = sn, sn' = -a0 s1 - a1 s2 - ... - a(n-1) sn + w``, with
    ``denominator = [a(n-1), ..., a1, a0]`` (the coefficients of ``s^n + a(n-1) s^(n-1) + ... + a0`` after
    the leading 1).  With ``output`` and ``numerator = [b(n-1), ..., b0]`` the filter's output
    ``b0 s1 + b1 s2 + ... + b(n-1) sn`` is reported as the combination called ``output``.
    """

    type: Literal["shaping_filter"]
    states: list[str] = Field(min_length=1)
    denominator: list[float]
    psd: float = Field(ge=0)
    output: str | None = None
    numerator: list[float] | None = None

    @model_validator(mode="after")
    def _orders(self):
        n = len(self.states)
        if len(self.denominator) != n:
            raise ValueError(f"denominator needs {n} coefficients [a{n - 1} .. a0] for {n} states, got {len(self.denominator)}")
        if self.numerator is not None and len(self.numerator) > n:
            raise ValueError(f"numerator has {len(self.numerator)} coefficients, at most {n}")
        return self


Dynamics = Annotated[RandomWalk | GaussMarkov | RandomConstant | Integrator | LinearRow | ShapingFilter,
                     Field(discriminator="type")]


class MeasurementSpec(_Strict):
    name: str
    unit: str = ""
    rate_hz: float = Field(gt=0)
    #: y = sum of[s] * s
    of: dict[str, float] = Field(min_length=1)
    #: discrete 1-sigma of one sample [unit]
    sigma: float | None = Field(default=None, gt=0)
    #: PSD [unit^2 s]: the variance of the 1-s average of the noise; per sample R = psd * rate_hz
    psd: float | None = Field(default=None, gt=0)
    #: [start_s, end_s] intervals with no measurement
    gaps_s: list[tuple[float, float]] = Field(default_factory=list)

    @model_validator(mode="after")
    def _one_noise(self):
        if (self.sigma is None) == (self.psd is None):
            raise ValueError("give exactly one of sigma (discrete, per sample) or psd (of the 1-s average)")
        for a, b in self.gaps_s:
            if not b > a:
                raise ValueError(f"gap [{a}, {b}]: end must be after start")
        return self

    @property
    def variance(self) -> float:
        """Variance of one sample [unit^2]."""
        return self.sigma**2 if self.sigma is not None else self.psd * self.rate_hz


class OutputSpec(_Strict):
    name: str
    of: dict[str, float] = Field(min_length=1)
    unit: str = ""


class ModelSpec(_Strict):
    """The whole model file."""

    name: str = "model"
    #: epoch spacing [s]; every measurement rate must be 1 / (an integer multiple of it)
    step_s: float = Field(gt=0)
    duration_s: float = Field(gt=0)
    states: list[StateSpec] = Field(min_length=1)
    dynamics: list[Dynamics] = Field(min_length=1)
    measurements: list[MeasurementSpec] = Field(default_factory=list)
    outputs: list[OutputSpec] = Field(default_factory=list)

    def build(self, source: str = "<model>") -> LinearModel:
        """The matrices; raises :class:`ConfigError` naming the entry that does not fit."""
        return LinearModel(self, source)


class LinearModel:
    """Matrices of a :class:`ModelSpec` (SI-free: the user's own units throughout).

    Attributes
    ----------
    names, units : list of str
        States in order.
    F : (n, n), G : (n, m), Qw : (m,)
        Continuous dynamics and the PSDs of the m driving noises (one per dynamics entry with noise).
    P0 : (n, n)
        Covariance at t = 0.
    meas : list of MeasurementSpec
    h : (p, n)
        Row of each measurement.
    r : (p,)
        Variance of one sample of each measurement.
    period : (p,) int
        Epochs between samples of each measurement.
    combos : dict name -> (n,) row
        Reported linear combinations (every state, then the outputs and shaping-filter outputs).
    step_s, n_epochs
    """

    def __init__(self, spec: ModelSpec, source: str = "<model>"):
        self.spec = spec
        self.source = source
        self.name = spec.name
        self.names = [s.name for s in spec.states]
        self.units = [s.unit for s in spec.states]
        if len(set(self.names)) != len(self.names):
            raise ConfigError(f"{source}: states: a name is used twice ({self.names})")
        self.index = {s: i for i, s in enumerate(self.names)}
        n = len(self.names)
        self.n = n
        self.step_s = float(spec.step_s)
        self.n_epochs = int(round(spec.duration_s / spec.step_s)) + 1
        self.t_s = np.arange(self.n_epochs) * self.step_s
        self._build_dynamics(spec, source)
        self._build_measurements(spec, source)
        self._build_prior(spec, source)
        self.combos: dict[str, np.ndarray] = {}
        self.combo_units: dict[str, str] = {}
        for i, s in enumerate(self.names):
            self.combos[s] = np.eye(n)[i]
            self.combo_units[s] = self.units[i]
        for name, row, unit in self._extra_outputs:
            self.combos[name] = row
            self.combo_units[name] = unit
        for o in spec.outputs:
            if o.name in self.combos:
                raise ConfigError(f"{source}: outputs: '{o.name}' is already a state or output name")
            self.combos[o.name] = self._row(o.of, f"outputs.{o.name}.of")
            self.combo_units[o.name] = o.unit

    # ------------------------------------------------------------------ pieces
    def _idx(self, name: str, where: str) -> int:
        if name not in self.index:
            raise ConfigError(f"{self.source}: {where}: unknown state '{name}' (states: {', '.join(self.names)})")
        return self.index[name]

    def _row(self, coefs: dict[str, float], where: str) -> np.ndarray:
        row = np.zeros(self.n)
        for s, c in coefs.items():
            row[self._idx(s, where)] += float(c)
        return row

    def _build_dynamics(self, spec: ModelSpec, source: str) -> None:
        n = self.n
        F = np.zeros((n, n))
        G_cols, q = [], []
        owner: dict[int, str] = {}
        self._extra_outputs = []
        self._stationary: dict[int, float] = {}

        def own(i, where):
            if i in owner:
                raise ConfigError(f"{source}: {where}: state '{self.names[i]}' already has dynamics ({owner[i]})")
            owner[i] = where

        def noise(i, psd):
            if psd > 0:
                g = np.zeros(n)
                g[i] = 1.0
                G_cols.append(g)
                q.append(float(psd))

        for k, d in enumerate(spec.dynamics):
            where = f"dynamics[{k}] ({d.type})"
            if isinstance(d, ShapingFilter):
                idx = [self._idx(s, where) for s in d.states]
                for i in idx:
                    own(i, where)
                for a, b in zip(idx[:-1], idx[1:], strict=False):
                    F[a, b] = 1.0
                for c, i in zip(reversed(d.denominator), idx, strict=False):  # a0 multiplies s1
                    F[idx[-1], i] = -float(c)
                noise(idx[-1], d.psd)
                if d.output is not None:
                    num = d.numerator or [1.0]
                    row = np.zeros(n)
                    for c, i in zip(reversed(num), idx, strict=False):  # b0 multiplies s1
                        row[i] = float(c)
                    self._extra_outputs.append((d.output, row, self.units[idx[0]]))
                continue
            i = self._idx(d.state, where)
            own(i, where)
            if isinstance(d, RandomWalk):
                noise(i, d.psd)
            elif isinstance(d, GaussMarkov):
                F[i, i] = -1.0 / d.tau_s
                noise(i, 2.0 * d.sigma**2 / d.tau_s)
            elif isinstance(d, RandomConstant):
                pass
            elif isinstance(d, Integrator):
                F[i, self._idx(d.of, where)] += d.gain
                noise(i, d.psd)
            elif isinstance(d, LinearRow):
                F[i] += self._row(d.F, where + ".F")
                noise(i, d.psd)
        missing = [self.names[i] for i in range(n) if i not in owner]
        if missing:
            raise ConfigError(f"{source}: dynamics: no entry for state(s) {', '.join(missing)} "
                              f"(a state that does not change is 'random_constant')")
        self.F = F
        self.G = np.array(G_cols).T if G_cols else np.zeros((n, 0))
        self.Qw = np.array(q)
        self.Qc = self.G @ np.diag(self.Qw) @ self.G.T

    def _build_measurements(self, spec: ModelSpec, source: str) -> None:
        self.meas = list(spec.measurements)
        names = [m.name for m in self.meas]
        if len(set(names)) != len(names):
            raise ConfigError(f"{source}: measurements: a name is used twice ({names})")
        self.h = np.array([self._row(m.of, f"measurements.{m.name}.of") for m in self.meas]).reshape(len(self.meas), self.n)
        self.r = np.array([m.variance for m in self.meas])
        per = []
        for m in self.meas:
            p = 1.0 / (m.rate_hz * self.step_s)
            if abs(p - round(p)) > 1e-6 * p or round(p) < 1:
                raise ConfigError(f"{source}: measurements.{m.name}.rate_hz = {m.rate_hz}: the sample interval "
                                  f"{1 / m.rate_hz:g} s is not a whole number of steps of {self.step_s:g} s")
            per.append(int(round(p)))
        self.period = np.array(per, dtype=int)

    def _build_prior(self, spec: ModelSpec, source: str) -> None:
        from scipy.linalg import solve_continuous_lyapunov

        given = np.array([s.initial_sigma is not None for s in spec.states])
        P0 = np.diag([s.initial_sigma**2 if s.initial_sigma is not None else 0.0 for s in spec.states])
        free = np.flatnonzero(~given)
        if len(free):
            rest = np.flatnonzero(given)
            if np.any(self.F[np.ix_(free, rest)] != 0):
                bad = [self.names[i] for i in free if np.any(self.F[i, rest] != 0)]
                raise ConfigError(f"{source}: states {', '.join(bad)}: no initial_sigma, and their dynamics depend on "
                                  f"states outside their own block, so they have no stationary sigma of their own")
            Ff = self.F[np.ix_(free, free)]
            if np.any(np.linalg.eigvals(Ff).real >= 0):
                bad = ", ".join(self.names[i] for i in free)
                raise ConfigError(f"{source}: states {bad}: no initial_sigma, and their dynamics are not stable "
                                  f"(random walk, constant, integrator), so there is no stationary sigma: give initial_sigma")
            Pf = solve_continuous_lyapunov(Ff, -self.Qc[np.ix_(free, free)])
            P0[np.ix_(free, free)] = 0.5 * (Pf + Pf.T)
        self.P0 = P0

    # ------------------------------------------------------------------ schedule
    def schedule(self, gaps: dict[str, list[tuple[float, float]]] | None = None) -> np.ndarray:
        """(N, p) bool: measurement j is taken at epoch k (its rate, minus its gaps and any extra ``gaps``)."""
        k = np.arange(self.n_epochs)
        on = np.zeros((self.n_epochs, len(self.meas)), dtype=bool)
        for j, m in enumerate(self.meas):
            on[:, j] = (k % self.period[j]) == 0
            for a, b in list(m.gaps_s) + list((gaps or {}).get(m.name, [])) + list((gaps or {}).get("*", [])):
                on[:, j] &= ~((self.t_s >= a - 1e-9) & (self.t_s <= b + 1e-9))
        return on

    def gap_intervals(self, gaps: dict[str, list[tuple[float, float]]] | None = None) -> list[tuple[str, float, float]]:
        """Every gap (measurement, start_s, end_s), for plots and tables."""
        out = []
        for m in self.meas:
            for a, b in list(m.gaps_s) + list((gaps or {}).get(m.name, [])) + list((gaps or {}).get("*", [])):
                out.append((m.name, float(a), float(b)))
        return out


def _yaml_line(text: str, loc) -> int | None:
    """1-based line of the YAML node at a pydantic error location (or of the deepest parent that exists)."""
    try:
        node = yaml.compose(text)
    except yaml.YAMLError:
        return None
    if node is None:
        return None
    for key in loc:
        if isinstance(node, yaml.MappingNode):
            child = next((v for k, v in node.value if k.value == key), None)
        elif isinstance(node, yaml.SequenceNode) and isinstance(key, int) and key < len(node.value):
            child = node.value[key]
        else:
            child = None
        if child is None:
            break
        node = child
    return node.start_mark.line + 1


def load_model(path) -> LinearModel:
    """Read a model YAML file; errors name the file, line and field."""
    path = Path(path)
    try:
        text = path.read_text()
        raw = yaml.safe_load(text)
    except OSError as exc:
        raise DataError(path, f"cannot read the model: {exc}") from None
    except yaml.YAMLError as exc:
        line = exc.problem_mark.line + 1 if isinstance(exc, yaml.MarkedYAMLError) and exc.problem_mark else None
        raise DataError(path, f"not valid YAML: {exc}", line=line) from None
    if not isinstance(raw, dict):
        raise DataError(path, "a model file is a YAML mapping (name, step_s, duration_s, states, dynamics, ...)")
    try:
        spec = ModelSpec.model_validate(raw)
    except ValidationError as err:
        e = err.errors()[0]
        loc = [x for x in e["loc"] if not (isinstance(x, str) and x in {"random_walk", "gauss_markov", "random_constant",
                                                                         "integrator", "linear", "shaping_filter"})]
        raise DataError(path, e["msg"], line=_yaml_line(text, loc), field=".".join(map(str, loc))) from None
    return spec.build(str(path))
