"""Exceptions that fgnav raises on purpose; each names what is wrong and where."""
from __future__ import annotations


class FgnavError(Exception):
    """Base class of every error fgnav reports to a user (the CLI prints it without a traceback)."""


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


class UnderconstrainedError(FgnavError):
    """The graph does not determine some state: which variable, at which time, and what is missing."""

    def __init__(self, message: str, variable: str | None = None, t_s: float | None = None):
        self.variable = variable
        self.t_s = t_s
        super().__init__(message)
