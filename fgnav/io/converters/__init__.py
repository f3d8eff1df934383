"""Converters from real recordings to fgnav dataset folders.

Each converter is a thin adapter: it parses the recording's own files, finds out (and reports)
units, axes, clock offsets and conventions, and writes a dataset through
:func:`fgnav.io.dataset.write_dataset` that :func:`fgnav.io.dataset.read_dataset` accepts.
They know nothing of factors.

- :func:`convert_rtklib_drive` -- rtklibexplorer GNSS_IMU ``drive_0708`` (RTKLIB .pos + raw IMU log);
- :func:`convert_comma2k19` -- one comma2k19 segment (phone IMU, u-blox fixes, comma's global pose).
"""
from .comma2k19 import convert_comma2k19, read_comma_can_speeds
from .report import ConversionReport
from .rtklib import floor_sigmas, read_rtklib_pos, read_rtklibexplorer_imu
from .rtklib_drive import convert_rtklib_drive, upstream_noise, upstream_R_bs
from .timing import OffsetEstimate, estimate_time_offset, gpst_to_week_tow, utc_ms_to_gpst_week_tow

__all__ = [
    "ConversionReport",
    "convert_rtklib_drive",
    "convert_comma2k19",
    "read_rtklib_pos",
    "read_rtklibexplorer_imu",
    "read_comma_can_speeds",
    "floor_sigmas",
    "estimate_time_offset",
    "OffsetEstimate",
    "gpst_to_week_tow",
    "utc_ms_to_gpst_week_tow",
    "upstream_noise",
    "upstream_R_bs",
]
