"""``fgnav convert FORMAT SOURCE --out DIR`` (one sub-command per format) and ``fgnav inspect BAG``.

Each converter writes a fgnav dataset (docs/dataset-format.md), reads it back with fgnav's reader and
says what it found and assumed in ``conversion.md`` (the public-recording converters: ``README.md``).
The formats, their units and frames: docs/formats.md. Registered by :func:`add_parsers`.
"""
from __future__ import annotations

import argparse
import contextlib
import shutil
from pathlib import Path


@contextlib.contextmanager
def _writing(args, source, join: bool = False):
    """The output transaction of a conversion (docs/exit-codes.md, "The output folder"): yields the
    staging folder.  ``join``: the format adds to a dataset already in ``--out`` (a GNSS file beside an
    IMU, an IMU table beside a GNSS file; docs/formats.md), whose files are copied into the staging
    folder first so that the swap keeps them."""
    from .io.transaction import MARKER, output_transaction

    out = Path(args.out)
    src = None if source is None or str(source) in ("1", "2") and not Path(str(source)).exists() else source
    with output_transaction(out, inputs=[src], command="convert") as stage:
        if join and out.is_dir():
            for p in out.iterdir():
                if p.name == MARKER or p.name.startswith("."):
                    continue
                (shutil.copytree if p.is_dir() else shutil.copy2)(p, stage / p.name)
        yield stage


def _print_report(source, out, report, notes_file: str = "conversion.md") -> int:
    print(f"converted {source} into {out}: " + ", ".join(f"{k} {v}" for k, v in report.counts.items()))
    for name, value in report.time_offsets_s.items():
        print(f"  time offset, {name}: {value:.4f} s")
    if notes_file == "conversion.md":  # the public-recording converters print as they always did
        for a in report.assumptions:
            print(f"  assumed: {a}")
    for w in report.warnings:
        print(f"  warning: {w}")
    print(f"  findings and assumptions: {Path(out) / notes_file}")
    return 0


def cmd_convert_recording(args) -> int:
    """The public recordings' converters (fgnav.io.converters): they write README.md."""
    from .io import converters
    from .io.converters.ranging import convert_librsf_uwb, convert_plaza  # range beacons (docs/ranges.md)

    fn = {"rtklib-drive": converters.convert_rtklib_drive, "comma2k19": converters.convert_comma2k19,
          "librsf-uwb": convert_librsf_uwb, "plaza": convert_plaza}[args.format]
    with _writing(args, args.source) as stage:
        rep = fn(args.source, stage)
    return _print_report(args.source, args.out, rep, "README.md")


def _settings(args) -> dict:
    from .io.formats.common import load_settings

    return load_settings(args.settings)


def cmd_rosbag(args) -> int:
    from .io.formats.rosbag_convert import BagTopics, convert_rosbag

    topics = BagTopics(imu=args.imu, gnss=args.gnss, gnss_velocity=args.gnss_velocity, odometry=args.odometry,
                       scan=args.scan, image=args.image, camera_info=args.camera_info)
    with _writing(args, args.bag) as stage:
        rep = convert_rosbag(args.bag, stage, topics, time=args.time, settings=_settings(args),
                             fix_sigma_m=tuple(args.gnss_sigma))
    return _print_report(args.bag, args.out, rep)


def cmd_gnss_file(args) -> int:
    from .io.formats import nmea, rtklib_pos, ubx

    with _writing(args, args.source, join=True) as stage:
        if args.format == "nmea":
            rep = nmea.convert_nmea(args.source, stage, settings=_settings(args), date=args.date)
        else:
            fn = {"ubx": ubx.convert_ubx, "rtklib-pos": rtklib_pos.convert_rtklib_pos}[args.format]
            rep = fn(args.source, stage, settings=_settings(args))
    return _print_report(args.source, args.out, rep)


def _date(text: str):
    import datetime as dt

    try:
        return dt.date.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"date {text!r}: expected YYYY-MM-DD") from None


def cmd_imu_table(args) -> int:
    from .io.formats.imu_table import convert_imu_table

    with _writing(args, args.source, join=True) as stage:
        rep = convert_imu_table(args.source, args.mapping, stage, settings=_settings(args))
    return _print_report(args.source, args.out, rep)


def cmd_euroc(args) -> int:
    from .io.formats.euroc import convert_euroc

    with _writing(args, args.source) as stage:
        rep = convert_euroc(args.source, stage, images=not args.no_images, settings=_settings(args))
    return _print_report(args.source, args.out, rep)


def cmd_kitti(args) -> int:
    from .io.formats.kitti import convert_kitti_oxts

    with _writing(args, args.source) as stage:
        rep = convert_kitti_oxts(args.source, stage, settings=_settings(args))
    return _print_report(args.source, args.out, rep)


def cmd_inspect(args) -> int:
    from .io.formats.rosbag import format_inspection, inspect_bag

    table, info = inspect_bag(args.bag)
    print(format_inspection(table, info))
    return 0


def add_parsers(sub) -> None:
    """Add ``convert`` (with one sub-command per format) and ``inspect`` to ``fgnav``'s subparsers."""
    c = sub.add_parser("convert", help="convert a recording (rosbag, NMEA, UBX, RTKLIB, IMU table, EuRoC, KITTI, "
                       "public sets) into a fgnav dataset (docs/formats.md)")
    fs = c.add_subparsers(dest="format", required=True, metavar="FORMAT")

    def common(p, source_help):
        p.add_argument("source", help=source_help)
        p.add_argument("--out", required=True, help="dataset folder to write")

    def with_settings(p):
        p.add_argument("--settings", metavar="YAML", help="a partial dataset.yaml merged over what the converter assumes "
                       "(IMU noise, lever arms, origin, extrinsics)")

    for name, text in (("rtklib-drive", "rtklibexplorer drive_0708 folder"), ("comma2k19", "comma2k19 segment folder"),
                       ("librsf-uwb", "libRSF UWB data set folder"),
                       ("plaza", "1 or 2 for the gtsam package's Plaza1/Plaza2, or a .mat file")):
        p = fs.add_parser(name, help=f"public recording: {text}")
        common(p, text)
        p.set_defaults(func=cmd_convert_recording)

    r = fs.add_parser("rosbag", help="rosbag 1 or rosbag 2 (sqlite3, mcap): IMU, NavSatFix, odometry, scans, images",
                      formatter_class=argparse.RawDescriptionHelpFormatter,
                      epilog="frames: ROS REP-103/105 (body x forward, y left, z up; ENU); what was assumed goes to "
                             "conversion.md (docs/formats.md)\n\nexample:\n  fgnav inspect run.bag\n"
                             "  fgnav convert rosbag run.bag --imu /imu/data --gnss /fix --gnss-velocity /fix_velocity "
                             "--odometry /odom --out data/run")
    r.add_argument("bag", help="rosbag 1 file or rosbag 2 folder")
    r.add_argument("--out", required=True, help="dataset folder to write")
    r.add_argument("--imu", required=True, metavar="TOPIC", help="sensor_msgs/Imu topic")
    r.add_argument("--gnss", metavar="TOPIC", help="sensor_msgs/NavSatFix topic")
    r.add_argument("--gnss-velocity", metavar="TOPIC", help="ENU velocity of the receiver (Twist[WithCovariance]Stamped)")
    r.add_argument("--odometry", metavar="TOPIC", help="wheel odometry (nav_msgs/Odometry or TwistStamped): forward speed")
    r.add_argument("--scan", metavar="TOPIC", help="sensor_msgs/LaserScan or PointCloud2 topic: lidar scans")
    r.add_argument("--image", metavar="TOPIC", help="sensor_msgs/Image or CompressedImage: feature tracks (OpenCV front end)")
    r.add_argument("--camera-info", metavar="TOPIC", help="sensor_msgs/CameraInfo of --image: camera.yaml")
    r.add_argument("--time", choices=["header", "receive"], default="header",
                   help="t_s from header.stamp (default) or the bag's receive time; the offset is reported")
    r.add_argument("--gnss-sigma", nargs=2, type=float, default=(3.0, 6.0), metavar=("H_M", "V_M"),
                   help="sigma per horizontal axis and vertical for fixes without a covariance (default 3 6)")
    with_settings(r)
    r.set_defaults(func=cmd_rosbag)

    for name, text in (("nmea", "NMEA 0183 log (GGA, RMC, GST, VTG, GSA)"), ("ubx", "u-blox UBX log (NAV-PVT, NAV-COV)"),
                       ("rtklib-pos", "RTKLIB solution file (.pos, llh or xyz)")):
        p = fs.add_parser(name, help=f"{text}: gnss.csv, added to the dataset in --out when there is one")
        common(p, text)
        with_settings(p)
        if name == "nmea":
            p.add_argument("--date", type=_date, metavar="YYYY-MM-DD",
                           help="UTC date of the first epoch, for a log without RMC (NMEA times are UTC time of day)")
        p.set_defaults(func=cmd_gnss_file)

    t = fs.add_parser("imu-table", help="an IMU CSV with a YAML column mapping (axes, units, time unit)")
    common(t, "IMU CSV file")
    t.add_argument("--mapping", required=True, metavar="YAML", help="column mapping (docs/formats.md#imu-table)")
    with_settings(t)
    t.set_defaults(func=cmd_imu_table)

    e = fs.add_parser("euroc", help="EuRoC / ASL folder (mav0/imu0, cam0, state_groundtruth_estimate0)")
    common(e, "folder holding mav0/")
    e.add_argument("--no-images", action="store_true", help="skip cam0 (no feature tracking)")
    with_settings(e)
    e.set_defaults(func=cmd_euroc)

    k = fs.add_parser("kitti", help="KITTI raw OXTS folder (oxts/data/*.txt, oxts/timestamps.txt)")
    common(k, "drive folder holding oxts/ (or the oxts folder)")
    with_settings(k)
    k.set_defaults(func=cmd_kitti)

    i = sub.add_parser("inspect", help="list a bag's topics: types, message counts, rates, time spans")
    i.add_argument("bag", help="rosbag 1 file or rosbag 2 folder")
    i.set_defaults(func=cmd_inspect)
