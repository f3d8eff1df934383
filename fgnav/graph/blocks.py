"""The interface between the graph assembly and one aiding sensor.

A :class:`SensorBlock` owns one sensor's variables (calibration states, receiver biases) and
factors.  :class:`~fgnav.graph.problem.Problem` owns the inertial backbone (keyframes, preintegrated
IMU factors, IMU bias nodes) and asks every block for its part, over a range of keyframes, so the
same blocks serve the whole-recording smoother, its windowed initialisation and other solvers.
A new sensor is a new block (and a reader, a config model, a simulator) -- nothing else changes.

Online use (``fgnav run --mode online``, :mod:`fgnav.online`) needs nothing more from a block: at
every new keyframe the streaming builder (:mod:`fgnav.graph.streaming`) constructs the blocks over a
short window of the stream (the last seconds of data) with :meth:`Problem.window
<fgnav.graph.problem.Problem.window>`, calls these same batch methods on it, and keeps the factors
that are *due*: those whose newest variable (keyframe, or a block variable by :meth:`key_time`) lies
in the time just released, less the block's :meth:`online_delay_s`.  Their keys are translated to the
smoother's: keyframes by position, a block's variables by ``(symbol character, key_time)``; a variable
whose ``key_time`` is None must have an index that means the same thing in every window (a
calibration constant ``L(0)``, an id taken from the data).  ``static_factors`` is called with
``first_window=False`` (the first window is a batch problem); ``linearized_factors`` and
``update_weights`` (robust weights from post-fit residuals) are re-run over the recent window to
relinearise and re-weight, and a changed factor is replaced in the smoother; ``window_priors`` seeds a
block's variables when its stream restarts after a gap longer than the online hold.  Factors must be
GTSAM C++ factors (``rekey`` works on them) or linear container factors built with
:func:`fgnav.graph.linear.linear_container`.
"""
from __future__ import annotations

import gtsam
import numpy as np
import pandas as pd

from ..errors import FgnavError

#: the typed accessors of ``gtsam.Values`` by the names blocks list in ``key_getters()``: GTSAM's Python
#: ``Values`` has no untyped ``at``, each value type its own accessor
_ACCESSORS = {
    "atPose3": gtsam.Values.atPose3, "atPose2": gtsam.Values.atPose2, "atRot3": gtsam.Values.atRot3,
    "atPoint3": gtsam.Values.atPoint3, "atUnit3": gtsam.Values.atUnit3, "atVector": gtsam.Values.atVector,
    "atDouble": gtsam.Values.atDouble, "atConstantBias": gtsam.Values.atConstantBias,
}


def speed_evidence(blocks) -> tuple[np.ndarray, np.ndarray]:
    """Every block's :meth:`SensorBlock.speed_evidence` (GNSS speed, odometer, wheels), concatenated:
    what the stop detectors (ZUPT, the Allan start of the noise calibration) are told of the speed."""
    pairs = [b.speed_evidence() for b in blocks]
    if not pairs:
        return np.empty(0), np.empty(0)
    return np.concatenate([t for t, _ in pairs]), np.concatenate([v for _, v in pairs])


def value_of(values: gtsam.Values, key: int, getter: str):
    """The value at ``key`` read with the accessor named ``getter`` (``"atPose3"``, ``"atVector"``, ...)."""
    if getter not in _ACCESSORS:
        raise FgnavError(f"unknown gtsam.Values accessor {getter!r}; known: {', '.join(_ACCESSORS)}")
    return _ACCESSORS[getter](values, key)


class SensorBlock:
    """Base class: every method has a do-nothing default, so a block overrides only what it uses."""

    #: short name used in messages, factor counts and output file names
    name: str = "sensor"

    def required_epochs(self) -> np.ndarray:
        """Times [s] that must be keyframes (measurements that tie to one exact state)."""
        return np.empty(0)

    def attach(self, ctx) -> None:
        """Called once the keyframes exist (``ctx``: a :class:`~fgnav.graph.context.BlockContext`, all
        the block may read of the problem): map epochs to keyframes, build what never changes."""
        self.ctx = ctx

    def insert_initial(self, values, i0: int, i1: int) -> None:
        """Insert initial values of the block's own variables touched by keyframes ``i0..i1``."""

    def static_factors(self, i0: int, i1: int, first_window: bool) -> list:
        """Factors that never change (exactly linear processes, priors), for keyframes ``i0..i1``.

        ``first_window`` is true when ``i0`` is the first keyframe: the block's true priors belong
        to the graph then; a later window gets :meth:`window_priors` instead.
        """
        return []

    def linearized_factors(self, values, i0: int, i1: int) -> list:
        """Factors rebuilt at ``values`` by every outer relinearisation."""
        return []

    def window_priors(self, values, i0: int, i1: int) -> list:
        """Priors holding the block's variables of a later window near their current estimate."""
        return []

    def update_weights(self, values) -> float:
        """Recompute robust weights at ``values``; return the largest change."""
        return 0.0

    def linearization_point(self, values) -> np.ndarray | None:
        """What the linearised factors depend on, scaled to measurement sigmas (the outer loop stops
        when it moves by less than ``outer_tol_sigma``)."""
        return None

    def fix(self, i: int, R_wb: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Body position and velocity in ``w`` measured at keyframe ``i`` (for initial guesses), or None."""
        return None, None

    def online_delay_s(self) -> float:
        """How long after time ``t`` the block's factors for states up to ``t`` are final [s] (online mode).

        A block that decides from data around a state (a stop detector looks at the windows after it)
        gets its factors for a keyframe added this long after the keyframe; the smoother keeps the
        keyframe until then whatever the lag.  Default 0: factors are final when their data arrive.
        """
        return 0.0

    def due_range(self, t0_s: float, t1_s: float) -> tuple[int, int] | None:
        """Keyframes ``i0..i1`` over which :meth:`static_factors` and :meth:`linearized_factors` give
        every factor whose newest variable lies in ``(t0_s, t1_s]``, or None when there is none
        (online mode).

        The streaming builder asks a block for its factors over this range only, at every new keyframe:
        a block whose factors tie to one or two neighbouring keyframes says so and is not linearised
        over its whole window to keep one factor.  Default: every keyframe (always correct).
        """
        return 0, self.ctx.K - 1

    def keyframe_span(self, t0_s: float, t1_s: float, back: int = 1, ahead: int = 0) -> tuple[int, int] | None:
        """The keyframes in ``(t0_s, t1_s]`` widened by ``back`` before and ``ahead`` after (clipped), or
        None when none lies there: a :meth:`due_range` for factors on at most ``back + 1``
        consecutive keyframes (``ahead``: a block variable's factor placed at the first keyframe after
        the variable's time)."""
        t = self.ctx.t_kf
        a = int(np.searchsorted(t, t0_s, side="right"))
        b = int(np.searchsorted(t, t1_s, side="right")) - 1
        if b < a and not ahead:
            return None
        return max(0, a - back), min(len(t) - 1, max(b, a - 1) + ahead)

    def speed_evidence(self) -> tuple[np.ndarray, np.ndarray]:
        """Times [s] and measured ground speeds [m/s] (for stationary detection); none by default."""
        return np.empty(0), np.empty(0)

    def factor_counts(self) -> dict[str, int]:
        """Number of factors by type."""
        return {}

    def tables(self, values, marginals) -> dict[str, pd.DataFrame]:
        """Output tables (file stem -> table): residuals, estimated biases, calibration."""
        return {}

    def key_kinds(self) -> dict[str, str]:
        """Symbol characters of the block's variables -> human-readable kind (for diagnostics)."""
        return {}

    def key_time(self, char: str, index: int) -> float | None:
        """Time of one of the block's variables, for diagnostics."""
        return None

    def key_getters(self) -> dict[str, str]:
        """Symbol characters of the block's variables -> ``gtsam.Values`` accessor (``atVector``, ...)."""
        return {}

    #: the block measures the vehicle's rotation (the kinematic backbone then needs no attitude random walk)
    constrains_rotation: bool = False

    def init_weights(self, values, i0: int, i1: int) -> float:
        """Convex (Huber) weights over an initialisation window; return the largest change (none by default)."""
        return 0.0

    def calibration_entries(self, values, marginals) -> list[dict]:
        """The block's calibration states for ``calibration.yaml`` (see :mod:`fgnav.calibration`)."""
        return []

    def diagnostics(self, sol) -> list[str]:
        """Messages about the solved block for ``summary.json`` (e.g. what was unobservable)."""
        return []
