"""Write a fgnav dataset's IMU, GNSS fixes (with ENU velocity) into a ROS bag, for the round trip
``dataset -> bag -> fgnav convert rosbag -> dataset`` (docs/formats.md#round-trip).

    .venv/bin/python tools/dataset_to_rosbag.py data/car-s1-demo /tmp/car.mcap_bag --kind mcap
    fgnav convert rosbag /tmp/car.mcap_bag --imu /imu/data --gnss /gnss/fix \
        --gnss-velocity /gnss/fix_velocity --settings SETTINGS.yaml --out /tmp/car-from-bag

Stamps are 1700000000 s + t_s; the IMU white noise and GNSS sigmas go into the message covariances.
"""
from __future__ import annotations

import argparse

from fgnav.io.formats.bag_writer import KINDS, dataset_to_bag


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dataset", help="fgnav dataset folder")
    p.add_argument("bag", help="bag to write (rosbag 1 file or rosbag 2 folder; must not exist)")
    p.add_argument("--kind", choices=KINDS, default="mcap", help="rosbag1, sqlite3 or mcap (rosbag 2); default mcap")
    a = p.parse_args()
    topics = dataset_to_bag(a.dataset, a.bag, a.kind)
    print(f"wrote {a.bag} ({a.kind}): topics {topics}")


if __name__ == "__main__":
    main()
