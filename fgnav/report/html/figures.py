"""Plotly figures as plain JSON-able dicts (``{"data": [...], "layout": {...}}``).

Built by hand rather than with ``plotly.graph_objects``: the objects validate every property in Python,
which costs more than the rest of the report on a 1 h run, and the page only needs the JSON that
``Plotly.newPlot`` reads.  Series are thinned to :data:`MAX_POINTS` per trace, always keeping the epochs
a reader must see (flagged, down-weighted, extremes).
"""
from __future__ import annotations

import numpy as np

MAX_POINTS = 4000

OUTAGE_FILL = "rgba(214,39,40,0.13)"
STOP_FILL = "rgba(120,120,120,0.13)"
WITHHELD_FILL = "rgba(255,127,14,0.13)"
COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]


def num(x, sig: int = 5) -> list:
    """Floats rounded to ``sig`` significant digits, NaN/inf as None (JSON null: a gap in the line)."""
    a = np.asarray(x, float)
    fin = np.isfinite(a)
    out = np.zeros_like(a)
    if fin.any():
        mag = np.floor(np.log10(np.maximum(np.abs(a[fin]), 1e-300)))
        scale = 10.0 ** (sig - 1 - mag)
        out[fin] = np.round(a[fin] * scale) / scale
    lst = out.tolist()
    if fin.all():
        return lst
    return [v if f else None for v, f in zip(lst, fin.tolist())]


def thin(n: int, keep: np.ndarray | None = None, max_points: int = MAX_POINTS) -> np.ndarray:
    """Indices of a regular subsample of ``n`` points (at most about ``max_points``) plus ``keep``."""
    if n <= max_points:
        return np.arange(n)
    idx = np.arange(0, n, int(np.ceil(n / max_points)))
    if keep is not None and np.any(keep):
        idx = np.union1d(idx, np.flatnonzero(keep))
    return idx


def spans(intervals, fill: str, xref: str = "x") -> list[dict]:
    """Vertical shaded bands (layout shapes) over ``[(t0, t1), ...]``."""
    return [{"type": "rect", "xref": xref, "yref": "paper", "x0": float(a), "x1": float(b), "y0": 0, "y1": 1,
             "fillcolor": fill, "line": {"width": 0}, "layer": "below"} for a, b in intervals]


def layout(title: str, xlabel: str, ylabel: str, height: int = 300, **extra) -> dict:
    height += 40  # room for the legend under the axis
    lay = {"title": {"text": title, "font": {"size": 13}}, "height": height,
           "margin": {"l": 60, "r": 20, "t": 40, "b": 80},
           "xaxis": {"title": {"text": xlabel}, "zeroline": False},
           "yaxis": {"title": {"text": ylabel}, "zeroline": False},
           "legend": {"orientation": "h", "yanchor": "top", "y": -0.3, "font": {"size": 10}},
           "hovermode": "closest", "template": None, "paper_bgcolor": "white", "plot_bgcolor": "#fafafa"}
    lay.update(extra)
    return lay


def line(t, y, name: str, color: str | None = None, width: float = 1.2, dash: str | None = None, sig: int = 5,
         **extra) -> dict:
    tr = {"type": "scatter", "mode": "lines", "x": num(t, 9), "y": num(y, sig), "name": name,
          "line": {"width": width}}
    if color:
        tr["line"]["color"] = color
    if dash:
        tr["line"]["dash"] = dash
    tr.update(extra)
    return tr


def markers(x, y, name: str, color=None, size: float = 5, symbol: str = "circle", text=None, sig: int = 7,
            **extra) -> dict:
    tr = {"type": "scatter", "mode": "markers", "x": num(x, sig), "y": num(y, sig), "name": name,
          "marker": {"size": size, "symbol": symbol}}
    if color is not None:
        tr["marker"]["color"] = color
    if text is not None:
        tr["text"] = list(text)
        tr["hovertemplate"] = "%{text}<extra></extra>"
    tr.update(extra)
    return tr


def band(t, lo, hi, name: str, color: str = "rgba(128,128,128,0.25)") -> list[dict]:
    """A filled envelope between ``lo`` and ``hi`` (two traces, the second filled to the first)."""
    return [{"type": "scatter", "mode": "lines", "x": num(t, 9), "y": num(lo), "line": {"width": 0},
             "showlegend": False, "hoverinfo": "skip", "name": name},
            {"type": "scatter", "mode": "lines", "x": num(t, 9), "y": num(hi), "line": {"width": 0},
             "fill": "tonexty", "fillcolor": color, "name": name, "hoverinfo": "skip"}]


def histogram_vs_normal(values: np.ndarray, title: str) -> dict:
    """Density histogram of normalised residuals with the unit normal density over it."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    lim = max(4.0, min(float(np.nanmax(np.abs(v))) if len(v) else 4.0, 10.0))
    edges = np.linspace(-lim, lim, 61)
    clipped = np.clip(v, -lim, lim)
    h, _ = np.histogram(clipped, bins=edges, density=True)
    c = 0.5 * (edges[1:] + edges[:-1])
    x = np.linspace(-lim, lim, 161)
    pdf = np.exp(-0.5 * x**2) / np.sqrt(2 * np.pi)
    title = f"{title} ({len(v)} values; beyond ±{lim:g} in the end bins)"
    data = [{"type": "bar", "x": num(c), "y": num(h), "name": "residuals",
             "marker": {"color": "#7fa7d1"}, "width": float(edges[1] - edges[0])},
            line(x, pdf, "unit normal", color="#d62728", width=1.6)]
    return {"data": data, "layout": layout(title, "normalised residual [sigma]", "density", bargap=0)}


def rgba(hex_color: str, alpha: float) -> str:
    """``#rrggbb`` with an opacity, as a CSS ``rgba()`` colour."""
    h = hex_color.lstrip("#")
    return f"rgba({int(h[0:2], 16)},{int(h[2:4], 16)},{int(h[4:6], 16)},{alpha})"
