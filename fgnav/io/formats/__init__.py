"""Readers and converters of the formats users already have, each writing a standard fgnav dataset.

One module per format, each a thin adapter over a well-kept library; every converter writes
``conversion.md`` (what it found and assumed) beside the dataset and reads the dataset back with
:func:`fgnav.io.dataset.read_dataset`. The formats, their units, frames and calls: docs/formats.md.

- :mod:`.rosbag`, :mod:`.rosbag_convert` -- rosbag 1 and rosbag 2 (sqlite3, mcap) through ``rosbags``;
  :mod:`.bag_writer` writes bags (tests, round trip);
- :mod:`.nmea` -- NMEA 0183 GGA/RMC/GST/VTG/GSA through ``pynmea2``;
- :mod:`.ubx` -- u-blox UBX NAV-PVT / NAV-COV through ``pyubx2``;
- :mod:`.rtklib_pos` -- any RTKLIB ``.pos`` (llh or xyz);
- :mod:`.imu_table` -- a generic IMU CSV with a YAML column mapping;
- :mod:`.euroc`, :mod:`.kitti` -- EuRoC/ASL and KITTI raw OXTS folders.
"""
