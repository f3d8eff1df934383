"""Dilution of precision from the graph's marginal covariances (S11): pseudoranges plus pseudolites.

A static receiver measures pseudoranges (TOA with an unknown receiver clock, :mod:`fgnav.sensors.ranges`)
to GNSS satellites and to ground pseudolites.  :func:`dop_case` builds that recording in memory, runs
it through the ordinary pipeline (kinematic backbone, :class:`~fgnav.graph.range_block.RangeBlock`,
QR marginals) and reads the DOP from the range block's ``range_dop`` table: the marginal covariance
of the position (ENU) and of the clock term divided by the range variance.  It also returns the
textbook DOP, ``sqrt(diag((G^T G)^-1))`` with rows ``[-u_k^T, 1]`` of unit lines of sight, which the
graph's must reproduce (the only other information in the graph -- the loose first-state priors and
a nearly free motion model -- changes it by far less than 1 %).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .config import BeaconEntry, BeaconsFile, DatasetConfig, Origin, RangeScaleConfig, RangesConfig
from .earth import LocalFrame
from .io.ranges import Beacon, RangeStream
from .recording import Recording

#: a GNSS constellation seen from the receiver: (azimuth, elevation) [deg]
S11_SATELLITES = ((30.0, 65.0), (110.0, 40.0), (200.0, 55.0), (260.0, 20.0), (320.0, 30.0), (150.0, 15.0))
#: ground pseudolites (east, north, up) relative to the receiver [m]
S11_PSEUDOLITES = ((1500.0, 200.0, -20.0), (-800.0, 1300.0, 10.0), (-600.0, -1400.0, 35.0))
#: distance of the satellites from the receiver [m]
_SAT_RANGE_M = 2.02e7


def geometry_dop(los_enu: np.ndarray) -> dict:
    """Textbook DOP for unit lines of sight ``los_enu`` (from receiver to transmitter), with a clock."""
    G = np.hstack([-np.asarray(los_enu, float), np.ones((len(los_enu), 1))])
    Q = np.linalg.inv(G.T @ G)
    return {"hdop": float(np.sqrt(Q[0, 0] + Q[1, 1])), "vdop": float(np.sqrt(Q[2, 2])),
            "pdop": float(np.sqrt(np.trace(Q[:3, :3]))), "tdop": float(np.sqrt(Q[3, 3])), "gdop": float(np.sqrt(np.trace(Q)))}


def transmitters(satellites=S11_SATELLITES, pseudolites=S11_PSEUDOLITES, receiver_enu=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Positions (working frame, ENU at the receiver's origin) of satellites then pseudolites [m]."""
    rx = np.asarray(receiver_enu, float)
    out = []
    for az, el in satellites:
        a, e = np.radians(az), np.radians(el)
        out.append(rx + _SAT_RANGE_M * np.array([np.sin(a) * np.cos(e), np.cos(a) * np.cos(e), np.sin(e)]))
    out += [rx + np.asarray(p, float) for p in pseudolites]
    return np.array(out)


def dop_case(with_pseudolites: bool = True, sigma_m: float = 1.0, seed: int = 0, epochs: int = 2, options=None) -> dict:
    """Pseudorange (+ pseudolite) DOP from the graph's marginals and from the geometry.

    Returns ``{"graph": {...}, "geometry": {...}, "transmitters": n, "table": range_dop DataFrame}``.
    """
    from .options import RunOptions
    from .pipeline import run

    pl = S11_PSEUDOLITES if with_pseudolites else ()
    B = transmitters(S11_SATELLITES, pl)
    rx = np.zeros(3)
    los = (B - rx) / np.linalg.norm(B - rx, axis=1)[:, None]
    rng = np.random.default_rng(seed)
    n = len(B)
    t = np.repeat(np.arange(epochs, dtype=float) * 10.0, n)
    j = np.tile(np.arange(n), epochs)
    clock = np.repeat(rng.uniform(0.0, 3e5, epochs), n)
    z = np.linalg.norm(B[j] - rx, axis=1) + clock + rng.normal(0.0, sigma_m, len(j))
    entries = [BeaconEntry(id=k + 1, e_m=float(b[0]), n_m=float(b[1]), u_m=float(b[2])) for k, b in enumerate(B)]
    # the textbook DOP has no calibration states: no range scale factor (the dataset default has one)
    rcfg = RangesConfig(measurement="toa", dimensions=3, beacons=BeaconsFile(beacons=entries), scale=RangeScaleConfig(per="none"))
    cfg = DatasetConfig(name="pseudolite-s11", origin=Origin(lat_deg=45.0, lon_deg=10.0, h_m=100.0), ranges=rcfg)
    beacons = tuple(Beacon(k + 1, "known", b.copy(), None, None) for k, b in enumerate(B))
    stream = RangeStream(t, j.astype(np.int64), np.full(len(j), -1, np.int64), z, np.full(len(j), sigma_m), beacons,
                         np.zeros(3), rcfg, "in-memory")
    rec = Recording(cfg, LocalFrame(45.0, 10.0, 100.0), None, streams={"ranges": stream}, source="fgnav.dop.dop_case")
    opt = options or RunOptions()
    opt.progress = False
    # static receiver, epochs treated as independent: a motion model that constrains nothing
    opt.ranging.kinematic.accel_h_mps2_per_sqrt_hz = 1e4
    opt.ranging.kinematic.accel_v_mps2_per_sqrt_hz = 1e4
    opt.ranging.kinematic.planar = "no"
    opt.ranging.ranges.robust = "none"
    sol, _ = run(rec, None, opt)
    tab = sol.tables["range_dop"]
    g = tab.iloc[0]
    return {"graph": {k: float(g[k]) for k in ("hdop", "vdop", "pdop", "tdop", "gdop")}, "geometry": geometry_dop(los),
            "transmitters": n, "table": pd.DataFrame(tab)}
