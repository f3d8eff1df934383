"""Exceptions that fgnav raises on purpose; each names what is wrong and where.

Every class carries the process exit code the command line returns for it (``exit_code``); the codes
are documented in docs/exit-codes.md and are part of fgnav's interface for scripts:

====  =========================================================================================
0     success: the solution's integrity status is ``ok`` (or ``degraded`` without ``--fail-on degraded``)
1     an unexpected internal error (a bug: please report it with the output of ``-v``)
2     usage or configuration error: a bad flag, option value, options file or dataset.yaml
3     input data error: a file that is missing, unreadable, malformed or physically implausible
4     integrity: a solution was computed but cannot be trusted (status ``failed``, or ``degraded``
      with ``--fail-on degraded``); the outputs are written, with the status and its reasons
5     output error: ``--out`` not writable, in use by another run, inside the input, or the disk full
6     numerical failure: the solver could not solve the problem (indeterminate or singular system)
130   interrupted by SIGINT (Ctrl-C); 143 terminated by SIGTERM. The previous outputs are kept.
====  =========================================================================================
"""
from __future__ import annotations

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_DATA = 3
EXIT_INTEGRITY = 4
EXIT_OUTPUT = 5
EXIT_NUMERICAL = 6
EXIT_SIGINT = 130
EXIT_SIGTERM = 143


class FgnavError(Exception):
    """Base class of every error fgnav reports to a user (the CLI prints it without a traceback)."""

    exit_code = EXIT_USAGE


class DataError(FgnavError):
    """Bad input data: names the file, and where known the line and the field.

    Parameters
    ----------
    path : str
        File the problem is in.
    message : str
        What is wrong and what was expected.
    line : int, optional
        1-based line number in the file (the header is line 1).
    field : str, optional
        Column or YAML key concerned.
    """

    exit_code = EXIT_DATA

    def __init__(self, path, message: str, line: int | None = None, field: str | None = None):
        self.path = str(path)
        self.line = line
        self.field = field
        self.message = message
        where = self.path
        if line is not None:
            where += f", line {line}"
        if field is not None:
            where += f", field '{field}'"
        super().__init__(f"{where}: {message}")


class ConfigError(FgnavError):
    """Bad configuration (dataset.yaml or run options)."""


class InitialisationError(FgnavError):
    """The data cannot initialise the navigation solution (and why)."""

    exit_code = EXIT_DATA


class UnderconstrainedError(FgnavError):
    """The graph does not determine some state: which variable, at which time, and what is missing."""

    exit_code = EXIT_NUMERICAL

    def __init__(self, message: str, variable: str | None = None, t_s: float | None = None):
        self.variable = variable
        self.t_s = t_s
        super().__init__(message)


class OutputError(FgnavError):
    """The output folder cannot take this run's outputs: not writable, locked by a running run,
    inside the input dataset, or the disk full. The previous outputs are left as they were."""

    exit_code = EXIT_OUTPUT


class SolveError(FgnavError):
    """The solver failed on a problem that passed the input checks (singular or indeterminate system)."""

    exit_code = EXIT_NUMERICAL


class IntegrityFailure(FgnavError):
    """A solution was computed and written but its integrity status says it cannot be trusted.

    ``status`` is ``failed`` or ``degraded`` (the latter only with ``--fail-on degraded``);
    ``reasons`` are the plain-words reasons also written to ``summary.json``.
    """

    exit_code = EXIT_INTEGRITY

    def __init__(self, status: str, reasons: list[str]):
        self.status = status
        self.reasons = list(reasons)
        more = f" (and {len(self.reasons) - 2} more reasons in summary.json)" if len(self.reasons) > 2 else ""
        super().__init__(f"solution integrity {status}: " + "; ".join(self.reasons[:2]) + more)
