"""Outage studies: how far the filter's and the smoother's sigmas rise in a measurement gap of length T.

For each T a gap ``[c - T/2, c + T/2]`` (``c``: the middle of the run unless given) removes the chosen
measurement (``"*"``: all), the chain is solved again, and the largest sigma inside the gap is
reported for the filter and the smoother (and every requested lag).  The filter peaks at the end of
the gap, the smoother near its middle.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import ConfigError
from .analysis import analyse
from .model import LinearModel


def outage_study(model: LinearModel, durations_s, measurement: str = "*", centre_s: float | None = None,
                 show: list[str] | None = None, lags_s=()) -> tuple[pd.DataFrame, dict]:
    """Table (one row per duration and combination) of peak sigmas in the gap, and the analyses by T.

    Columns: ``gap_s, start_s, end_s, name, unit, filter_peak, smoother_peak, lag_<L>s_peak,
    filter_before`` (the filter's sigma just before the gap).
    """
    if measurement != "*" and measurement not in {m.name for m in model.meas}:
        raise ConfigError(f"--outage-measurement {measurement}: not a measurement of the model "
                          f"({', '.join(m.name for m in model.meas)})")
    c = model.t_s[-1] / 2 if centre_s is None else float(centre_s)
    rows, runs = [], {}
    for T in durations_s:
        a, b = c - T / 2, c + T / 2
        an = analyse(model, lags_s=lags_s, gaps={measurement: [(a, b)]}, check=False, show=show)
        runs[float(T)] = an
        inside = (an.t_s >= a - 1e-9) & (an.t_s <= b + 1e-9)
        before = np.flatnonzero(an.t_s < a - 1e-9)
        for k, name in enumerate(an.names):
            r = {"gap_s": float(T), "start_s": a, "end_s": b, "name": name, "unit": model.combo_units[name],
                 "filter_before": float(an.sigma_filter[before[-1], k]) if len(before) else np.nan,
                 "filter_peak": float(an.sigma_filter[inside, k].max()),
                 "smoother_peak": float(an.sigma_smoother[inside, k].max())}
            for lag, s in an.sigma_lag.items():
                r[f"lag_{lag:g}s_peak"] = float(s[inside, k].max())
            rows.append(r)
    return pd.DataFrame(rows), runs
