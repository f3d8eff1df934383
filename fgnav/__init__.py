"""fgnav: factor-graph smoothing for integrated navigation (IMU, GNSS, ...) on GTSAM.

The Python API mirrors the command line (docs/api.md)::

    import fgnav
    rec = fgnav.read_dataset("data/car-s1-demo")
    solution, summary = fgnav.run(rec, out_dir="out/demo")          # offline batch smoother
    metrics, errors = fgnav.evaluate.evaluate(solution.navigation_table(), rec.truth)
    fgnav.export.export("out/demo", "out/demo/track.kml", "kml")

Every name here is imported on first use (PEP 562 module ``__getattr__`` over the fixed tables
:data:`_LAZY` and :data:`_SUBMODULES`), so that ``import fgnav`` -- and ``fgnav --help`` -- do not pay
for GTSAM, pandas or scipy. ``evaluate``, ``compare`` and ``export`` are the modules (their functions of
the same name are ``fgnav.evaluate.evaluate`` ...): Python binds a package's attribute to its submodule
once that is imported, so a function of the same name could not stay there. The package is typed
(``py.typed``).
"""
from __future__ import annotations

import importlib
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: public name -> module that defines it (imported when the name is first used)
_LAZY = {
    "RunOptions": "fgnav.options", "load_options": "fgnav.options",
    "Recording": "fgnav.recording", "Truth": "fgnav.recording", "Solution": "fgnav.solution",
    "CompareOptions": "fgnav.compare", "export_truth": "fgnav.export", "read_run": "fgnav.export",
    "FgnavError": "fgnav.errors", "DataError": "fgnav.errors", "ConfigError": "fgnav.errors",
    "OutputError": "fgnav.errors", "SolveError": "fgnav.errors", "IntegrityFailure": "fgnav.errors",
}

#: submodules that are part of the API: ``fgnav.evaluate.evaluate``, ``fgnav.compare.compare``, ``fgnav.export.export``
_SUBMODULES = ("evaluate", "compare", "export")

__all__ = ["__version__", "read_dataset", "read_truth", "run", "run_online", "simulate", *_LAZY, *_SUBMODULES]

if TYPE_CHECKING:  # what type checkers and IDEs see for the lazy names
    from . import compare, evaluate, export
    from .compare import CompareOptions
    from .errors import ConfigError, DataError, FgnavError, IntegrityFailure, OutputError, SolveError
    from .export import export_truth, read_run
    from .options import RunOptions, load_options
    from .recording import Recording, Truth
    from .solution import Solution

PathLike = str | os.PathLike


def __getattr__(name: str) -> Any:
    if name in _SUBMODULES:
        return importlib.import_module(f"fgnav.{name}")  # the import binds it as an attribute
    if name in _LAZY:
        value = vars(importlib.import_module(_LAZY[name]))[name]
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fgnav' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)


def read_dataset(folder: PathLike, with_truth: bool = True) -> Recording:
    """Read a dataset folder (``dataset.yaml`` + CSV files, docs/dataset-format.md) into a :class:`Recording`."""
    from .io.dataset import read_dataset as _read

    return _read(folder, with_truth=with_truth)


def read_truth(path: PathLike) -> Truth:
    """Read a reference trajectory CSV (``truth.csv`` format)."""
    from .io.dataset import read_truth as _read

    return _read(path)


def run(dataset: PathLike | Recording, out_dir: PathLike | None = None, options: RunOptions | None = None,
        progress: bool | None = None) -> tuple[Solution, dict]:
    """Smooth a dataset offline (``fgnav run``); write the outputs into ``out_dir`` when given.

    Returns ``(solution, summary)``; ``summary`` is what ``summary.json`` holds. With
    ``options.mode == "online"`` the recording is replayed through the fixed-lag smoother instead.
    """
    from .pipeline import run as _run

    return _run(dataset, out_dir, options, progress)


def run_online(dataset: PathLike | Recording, out_dir: PathLike | None = None, options: RunOptions | None = None,
               progress: bool | None = None, keep_solution: bool = True) -> tuple[Solution | None, dict]:
    """Replay a dataset through the online fixed-lag smoother (``fgnav run --mode online``, docs/online.md)."""
    from .online import run_online as _run

    return _run(dataset, out_dir, options, progress, keep_solution=keep_solution)


def simulate(preset: str, out_dir: PathLike, seed: int = 0, duration_s: float | None = None,
             imu_rate_hz: float | None = None, **overrides: Any) -> Path:
    """Simulate a preset (``fgnav simulate``) into a dataset folder with its truth; returns the folder."""
    from .sim import simulate as _sim

    return _sim(preset, out_dir, seed=seed, duration_s=duration_s, imu_rate_hz=imu_rate_hz, **overrides)
