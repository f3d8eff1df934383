"""Where each noise group's stated sigmas live, and a recording and options with them scaled.

A factor ``F`` multiplies the 1-sigma (the variance by ``F^2``) of every measurement of its group.
The sensors' groups are their own (:mod:`fgnav.noise.sensors`, named by the registry's
``Sensor.noise``); the IMU backbone's are here:

==================  ==========================================================  =====================
group               scaled                                                      stated value reported
==================  ==========================================================  =====================
``gnss_pos``        ``gnss.csv`` position sigmas (``sigma_e_m`` ...)             median horizontal [m]
``gnss_vel``        ``gnss.csv`` velocity sigmas                                 median [m/s]
``odometer``        the odometer stream's sample sigma (speed or distance form)  [m/s] or [m]
``nhc``             ``aiding.nhc.sigma_lateral_mps`` and ``sigma_vertical_mps``  lateral [m/s]
``imu_gyro``        ``imu.noise.gyro_arw_deg_per_sqrt_h``                        [deg/sqrt(h)]
``imu_accel``       ``imu.noise.accel_vrw_mps_per_sqrt_h``                       [m/s/sqrt(h)]
``imu_gyro_bias``   gyro bias instability (Gauss-Markov) or random walk          [deg/h] or [deg/h/sqrt(h)]
``imu_accel_bias``  accelerometer bias instability or random walk                [m/s^2] or [m/s^2/sqrt(h)]
==================  ==========================================================  =====================
"""
from __future__ import annotations

from dataclasses import replace

from ..recording import Recording


def _imu_fields(noise) -> dict[str, str]:
    """group -> the ``ImuNoise`` field its factor scales."""
    gyro_bias = ("gyro_bias_instability_deg_per_h" if noise.gyro_bias_corr_time_s is not None
                 else "gyro_bias_rw_deg_per_h_per_sqrt_h")
    accel_bias = ("accel_bias_instability_mps2" if noise.accel_bias_corr_time_s is not None
                  else "accel_bias_rw_mps2_per_sqrt_h")
    return {"imu_gyro": "gyro_arw_deg_per_sqrt_h", "imu_accel": "accel_vrw_mps_per_sqrt_h",
            "imu_gyro_bias": gyro_bias, "imu_accel_bias": accel_bias}


def sensor_noise(rec: Recording):
    """``[(sensor name, its noise groups' object)]`` for the sensors present in the recording, in
    registry order."""
    from ..registry import SENSORS

    return [(s.name, s.noise()) for s in SENSORS if s.noise is not None and s.present(rec)]


def stated(rec: Recording, opt) -> dict[str, dict]:
    """``{group: {"value": v, "unit": u, "field": where}}``: the stated noise of every group present."""
    out = {}
    for _, noise in sensor_noise(rec):
        out.update(noise.stated(rec, opt))
    if rec.imu is not None:
        noise = rec.config.imu.noise
        for group, fld in _imu_fields(noise).items():
            out[group] = {"value": float(noise.model_dump()[fld]), "unit": _unit_of(fld), "field": f"imu.noise.{fld}"}
    return out


def _unit_of(field: str) -> str:
    for suffix, unit in (("deg_per_h_per_sqrt_h", "deg/h/sqrt(h)"), ("mps2_per_sqrt_h", "m/s^2/sqrt(h)"),
                         ("deg_per_sqrt_h", "deg/sqrt(h)"), ("mps_per_sqrt_h", "m/s/sqrt(h)"),
                         ("deg_per_h", "deg/h"), ("mps2", "m/s^2")):
        if field.endswith(suffix):
            return unit
    return ""


def scaled(rec: Recording, opt, factors: dict[str, float]) -> tuple[Recording, object]:
    """``(recording, options)`` with every group's sigmas multiplied by its factor (absent groups: 1).

    Neither input is changed; the options are a copy when a sensor's scaling changes them.
    """
    f = {k: float(v) for k, v in factors.items()}
    for _, noise in sensor_noise(rec):
        rec, opt = noise.scaled(rec, opt, f)
    if rec.imu is not None:
        config = rec.config
        noise = config.imu.noise
        dump = noise.model_dump()
        update = {fld: dump[fld] * f[group] for group, fld in _imu_fields(noise).items()
                  if f.get(group, 1.0) != 1.0}
        if update:
            imu = config.imu.model_copy(update={"noise": noise.model_copy(update=update)})
            rec = replace(rec, config=config.model_copy(update={"imu": imu}))
    return rec, opt
