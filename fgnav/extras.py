"""Optional dependencies ("extras") of the perception parts, imported only when a command needs them.

``pip install fgnav`` installs the navigation core; ``fgnav[lidar]`` adds Open3D (3-D lidar registration,
the synthetic lidar), ``fgnav[camera]`` OpenCV (image front end, lens distortion, target detection),
``fgnav[all]`` both. A command that needs a missing one stops with exit code 2 and the pip command,
instead of a traceback.
"""
from __future__ import annotations

import importlib
from types import ModuleType

from .errors import ConfigError

#: module -> (extra that installs it, what it is)
EXTRAS = {"open3d": ("lidar", "Open3D"), "cv2": ("camera", "OpenCV")}


class MissingExtraError(ConfigError):
    """A command needs an optional dependency that is not installed (exit code 2)."""

    def __init__(self, module: str, extra: str, what: str):
        self.module = module
        self.extra = extra
        super().__init__(f"this needs {what} ({module}), which is not installed: pip install 'fgnav[{extra}]' "
                         f"(or 'fgnav[all]')")


def require_extra(module: str) -> ModuleType:
    """Import ``module`` (a key of :data:`EXTRAS`), or raise :class:`MissingExtraError` naming the pip command."""
    extra, what = EXTRAS[module]
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if exc.name != module and not str(exc.name or "").startswith(module + "."):
            raise  # installed, but one of its own imports failed (e.g. a missing system library): show that
        raise MissingExtraError(module, extra, what) from None
