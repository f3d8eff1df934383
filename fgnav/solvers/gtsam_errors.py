"""GTSAM's failures, recognised in one place.

GTSAM's Python wrapper turns its C++ exceptions into built-in ones: ``IndeterminantLinearSystemException``
becomes a ``RuntimeError`` and ``std::invalid_argument`` (what ``ISAM2.marginalizeLeaves`` and the
variable index raise when asked to drop variables that are still in use) a ``ValueError``; neither
keeps its class, so the message is the only thing that tells them apart from a programming error.
These helpers are the only code in fgnav that reads those messages: everything else asks them, and a
``RuntimeError`` or ``ValueError`` they do not recognise is a bug and propagates.
"""
from __future__ import annotations

import re

import gtsam

#: the variable GTSAM names in an indeterminate-system message (``Symbol: x12`` or ``variable 123``)
_SYMBOL_RE = re.compile(r"Symbol:\s*([A-Za-z])(\d+)")
_KEY_RE = re.compile(r"variable\s+(\d+)")


class MarginalisationError(RuntimeError):
    """The requested variables could not be marginalised (the caller rebuilds the smoother)."""


def is_indeterminant(exc: BaseException) -> bool:
    """Whether ``exc`` is GTSAM's ``IndeterminantLinearSystemException`` (a variable the factors do not
    determine, or a numerically singular system)."""
    return isinstance(exc, RuntimeError) and "ndetermina" in str(exc)


def is_marginalisation_failure(exc: BaseException) -> bool:
    """Whether ``exc`` is a marginalisation GTSAM refused (fgnav's :class:`MarginalisationError`, or the
    ``std::invalid_argument`` of iSAM2 about variables that are not unused / not leaves)."""
    if isinstance(exc, MarginalisationError):
        return True
    msg = str(exc)
    return isinstance(exc, (RuntimeError, ValueError)) and ("arginaliz" in msg or "not unused" in msg)


def is_recoverable(exc: BaseException) -> bool:
    """The failures an online update recovers from (re-anchor, retry, restart): the two above."""
    return is_indeterminant(exc) or is_marginalisation_failure(exc)


def is_missing_value(exc: BaseException) -> bool:
    """Whether ``exc`` is ``gtsam.Values`` asked for a key it does not hold."""
    return isinstance(exc, RuntimeError) and "does not exist" in str(exc)


def failing_key(exc: BaseException, symbols_only: bool = False) -> int | None:
    """The variable key a GTSAM message names (``Symbol: x12``, or unless ``symbols_only`` a plain
    ``variable 123``), or None."""
    msg = str(exc)
    m = _SYMBOL_RE.search(msg)
    if m:
        return gtsam.symbol(m.group(1).lower(), int(m.group(2)))
    if symbols_only:
        return None
    m = _KEY_RE.search(msg)
    return int(m.group(1)) if m else None
