"""Plain-text formatting shared by the generated READMEs and reports."""
from __future__ import annotations


def fmt_value(v) -> str:
    """A number with 6 significant digits, a list/tuple element-wise, anything else as ``str``."""
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    return str(v)
