"""``fgnav export`` and ``fgnav export-truth``: a run's trajectory, and a dataset's reference, in the
formats other tools read (:mod:`fgnav.export`; docs/outputs.md). Registered by :func:`add_parsers`.

- ``fgnav export OUT --format kml|gpx|geojson|tum|kitti|csv [--output FILE] [--time-origin ISO]``
- ``fgnav export-truth DATASET --format tum|kitti --output FILE [--at OUT] [--max-gap S]``
"""
from __future__ import annotations

import argparse
from datetime import UTC, datetime
from pathlib import Path

from .errors import ConfigError

EXTENSIONS = {"kml": "kml", "gpx": "gpx", "geojson": "geojson", "tum": "tum", "kitti": "txt", "csv": "csv"}


def _time_origin(text: str | None) -> datetime | None:
    if text is None:
        return None
    try:
        d = datetime.fromisoformat(text)
    except ValueError:
        raise ConfigError(f"--time-origin {text!r}: expected an ISO 8601 time, e.g. 2019-06-11T00:00:00Z") from None
    return d if d.tzinfo is not None else d.replace(tzinfo=UTC)


def cmd_export(args) -> int:
    from .export import export

    out = Path(args.output) if args.output else Path(args.out) / "export" / f"trajectory.{EXTENSIONS[args.format]}"
    files = export(args.out, out, args.format, _time_origin(args.time_origin))
    print(f"fgnav export: {args.format} written to {', '.join(str(f) for f in files)}")
    return 0


def cmd_export_truth(args) -> int:
    from .export import export_truth

    files = export_truth(args.dataset, args.output, args.format, at_run=args.at, max_gap_s=args.max_gap)
    where = f"at the keyframe times of {args.at}" if args.at else "at the reference's own samples"
    print(f"fgnav export-truth: reference poses of {args.dataset} ({where}) written to {', '.join(str(f) for f in files)}")
    if args.format == "tum":
        traj = f"{args.at}/trajectory.tum" if args.at else "OUT/trajectory.tum"
        print(f"  e.g. evo_ape tum {files[0]} {traj}   (equals fgnav evaluate's 3-D RMS with --at)")
    return 0


def add_parsers(sub) -> None:
    """Add ``export`` and ``export-truth`` to ``fgnav``'s subparsers."""
    ex = sub.add_parser("export", help="a run's trajectory as KML, GPX, GeoJSON, TUM, KITTI or CSV",
                        formatter_class=argparse.RawDescriptionHelpFormatter,
                        epilog="examples:\n  fgnav export out/car-s1 --format kml          # out/car-s1/export/trajectory.kml\n"
                               "  fgnav export out/car-s1 --format gpx --output drive.gpx --time-origin 2024-05-01T08:00:00Z\n"
                               "formats, frames and units: docs/outputs.md")
    ex.add_argument("out", help="output folder of 'fgnav run' (trajectory.csv, summary.json)")
    ex.add_argument("--format", required=True, choices=list(EXTENSIONS), help="file format")
    ex.add_argument("--output", "-o", metavar="FILE", help="file to write (default OUT/export/trajectory.EXT)")
    ex.add_argument("--time-origin", metavar="ISO", help="UTC time of t_s = 0 of the dataset, for GPX/KML time stamps")
    ex.set_defaults(func=cmd_export)

    et = sub.add_parser("export-truth", help="a dataset's reference trajectory as TUM or KITTI poses (for evo)",
                        formatter_class=argparse.RawDescriptionHelpFormatter,
                        epilog="example:\n  fgnav export-truth sim/car-s1 --format tum --output truth.tum --at out/car-s1\n"
                               "  evo_ape tum truth.tum out/car-s1/trajectory.tum     # = fgnav evaluate's 3-D RMS")
    et.add_argument("dataset", help="dataset folder with a truth")
    et.add_argument("--format", default="tum", choices=["tum", "kitti"], help="pose format (default tum)")
    et.add_argument("--output", "-o", required=True, metavar="FILE", help="file to write")
    et.add_argument("--at", metavar="OUT", help="a run's output folder: its frame, and the reference interpolated to "
                    "its keyframe times as fgnav evaluate does")
    et.add_argument("--max-gap", type=float, default=1.0, metavar="S",
                    help="with --at: never interpolate the reference across gaps longer than this (default 1, as evaluate)")
    et.set_defaults(func=cmd_export_truth)
