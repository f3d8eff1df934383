"""Readers of the sensor streams beyond IMU, GNSS and truth, by their ``dataset.yaml`` key.

Each entry maps a top-level key of :class:`fgnav.config.DatasetConfig` to a function
``read(path, section) -> (stream, notes)`` that validates one CSV (see :mod:`fgnav.io.tables`) and
returns an in-memory stream (knowing nothing of factors) plus warning notes. A new sensor adds one line.
"""
from __future__ import annotations

from typing import Callable

#: dataset.yaml key -> reader(path of the stream file, configuration section) -> (stream, notes)
STREAM_READERS: dict[str, Callable] = {
}
