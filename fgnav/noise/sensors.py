"""Each sensor's noise groups for the noise calibration: where their stated sigmas live, how a
factor scales them, and which of the sensor's factors belong to which group.

One object per sensor, named by its registry entry (``Sensor.noise``), so that a sensor's noise
calibration is its own code plus that one line, as its block is (docs/api.md, "Adding a sensor").
The IMU's groups are the backbone's, not a sensor's: :mod:`fgnav.noise.groups`.

A factor ``F`` multiplies the 1-sigma (the variance by ``F^2``) of every measurement of its group.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..recording import Recording


class SensorNoise:
    """The interface: ``groups``, and for each of them the stated value, the scaling, the rows."""

    #: the group names, in the order the calibration reports them
    groups: tuple[str, ...] = ()

    def stated(self, rec: Recording, opt) -> dict[str, dict]:
        """``{group: {"value": v, "unit": u, "field": where it is stated}}`` for the groups present."""
        raise NotImplementedError

    def scaled(self, rec: Recording, opt, factors: dict[str, float]) -> tuple[Recording, object]:
        """``(recording, options)`` with the groups' sigmas multiplied by their factors (absent: 1).
        Neither input is changed."""
        raise NotImplementedError

    def group_of(self, variable_chars: set[str]) -> str | None:
        """The group of one of the sensor's factors, from the kinds of variables it is on (``x`` pose,
        ``v`` velocity ...); None: in no group (a prior, a calibration process)."""
        if len(self.groups) != 1:
            raise NotImplementedError
        return self.groups[0] if variable_chars & {"x", "v"} else None


class GnssNoise(SensorNoise):
    """``gnss_pos``: the ``gnss.csv`` position sigmas (median horizontal reported [m]);
    ``gnss_vel``: its velocity sigmas (median [m/s])."""

    groups = ("gnss_pos", "gnss_vel")

    def stated(self, rec, opt):
        g = rec.gnss
        out = {"gnss_pos": {"value": float(np.nanmedian(g.sigma_enu_m[:, :2])), "unit": "m",
                            "field": "gnss.csv sigma_e_m, sigma_n_m, sigma_u_m"}}
        if g.sigma_vel_enu_mps is not None and np.isfinite(g.sigma_vel_enu_mps).any():
            out["gnss_vel"] = {"value": float(np.nanmedian(g.sigma_vel_enu_mps)), "unit": "m/s",
                               "field": "gnss.csv velocity sigmas"}
        return out

    def scaled(self, rec, opt, factors):
        fp, fv = factors.get("gnss_pos", 1.0), factors.get("gnss_vel", 1.0)
        if fp == 1.0 and fv == 1.0:
            return rec, opt
        g = rec.gnss
        sv = g.sigma_vel_enu_mps
        g = replace(g, sigma_enu_m=g.sigma_enu_m * fp, sigma_vel_enu_mps=None if sv is None else sv * fv)
        return replace(rec, gnss=g), opt

    def group_of(self, variable_chars):
        return "gnss_vel" if "v" in variable_chars else "gnss_pos" if "x" in variable_chars else None


class OdometerNoise(SensorNoise):
    """``odometer``: the odometer stream's sample sigma, speed [m/s] or distance [m] form."""

    groups = ("odometer",)

    def stated(self, rec, opt):
        odo = rec.streams["odometer"]
        unit = "m/s" if odo.kind == "speed" else "m"
        return {"odometer": {"value": float(odo.sigma), "unit": unit, "field": f"odometer sample sigma ({odo.kind})"}}

    def scaled(self, rec, opt, factors):
        f = factors.get("odometer", 1.0)
        if f == 1.0:
            return rec, opt
        streams = dict(rec.streams)
        streams["odometer"] = replace(streams["odometer"], sigma=streams["odometer"].sigma * f)
        return replace(rec, streams=streams), opt


class NhcNoise(SensorNoise):
    """``nhc``: ``aiding.nhc.sigma_lateral_mps`` and ``sigma_vertical_mps`` (lateral reported [m/s])."""

    groups = ("nhc",)

    def stated(self, rec, opt):
        nhc = opt.aiding.nhc
        return {"nhc": {"value": float(nhc.sigma_lateral_mps), "unit": "m/s",
                        "field": "aiding.nhc.sigma_lateral_mps, sigma_vertical_mps"}}

    def scaled(self, rec, opt, factors):
        f = factors.get("nhc", 1.0)
        if f == 1.0:
            return rec, opt
        opt = opt.model_copy(deep=True)
        opt.aiding.nhc.sigma_lateral_mps *= f
        opt.aiding.nhc.sigma_vertical_mps *= f
        return rec, opt
