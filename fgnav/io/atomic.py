"""Atomic file writing: a reader never sees a half-written output, and a failed write keeps the old file.

Files get the permissions ``open()`` would give them (0666 less the umask), not ``mkstemp``'s 0600:
an output folder is for the user's other tools and colleagues to read.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import numpy as np


def _umask() -> int:
    """The process umask (read by setting and restoring it: the only portable way)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def temp_file(path, suffix: str = ".tmp") -> Path:
    """A new empty temporary file beside ``path`` with normal permissions (0666 less the umask)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
    finally:
        os.close(fd)
    return Path(tmp)


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path``; on success it is renamed over ``path``.

    The rename is atomic on POSIX file systems; on error the temporary file is removed and any
    existing ``path`` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_file(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _float_csv(df, float_format: str) -> str | None:
    """The text ``df.to_csv(index=False, float_format=...)`` writes, for a frame of float64 columns
    without NaN and with plain column names (None otherwise).

    Hand-written because pandas formats a value at a time: one ``%`` per row instead is 5x faster
    (a walk's 5 510 x 31 trajectory table: 0.37 -> 0.08 s of CPU, the text identical; the three
    tables of a two-foot 10-minute walk took 0.95 s to write).
    """
    if df.empty or not all(dt == np.float64 for dt in df.dtypes):
        return None
    names = [str(c) for c in df.columns]
    values = df.to_numpy()
    if any(ch in c for c in names for ch in ',"\n\r') or np.isnan(values).any():  # pandas quotes / writes ""
        return None
    fmt = ",".join([float_format] * len(names)) + "\n"
    return ",".join(names) + "\n" + "".join([fmt % tuple(r) for r in values.tolist()])


def write_csv(path, df, float_format: str = "%.12g") -> None:
    """Write a pandas DataFrame as CSV (no index) atomically."""
    text = _float_csv(df, float_format)
    with atomic_path(path) as tmp:
        if text is not None:
            tmp.write_text(text)
        else:
            df.to_csv(tmp, index=False, float_format=float_format)
