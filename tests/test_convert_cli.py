"""``fgnav convert FORMAT ...``: one sub-command per format; the public-recording converters keep their arguments."""
from __future__ import annotations

import pytest

from fgnav.cli import build_parser, main
from fgnav.convert_cli import cmd_convert_recording, cmd_gnss_file, cmd_rosbag


@pytest.mark.parametrize("fmt", ["rtklib-drive", "comma2k19", "librsf-uwb", "plaza"])
def test_recording_converters_keep_their_arguments(fmt):
    a = build_parser().parse_args(["convert", fmt, "SRC", "--out", "OUT"])
    assert a.func is cmd_convert_recording and a.format == fmt and a.source == "SRC" and a.out == "OUT"


def test_new_formats_parse():
    p = build_parser()
    a = p.parse_args(["convert", "rosbag", "B", "--imu", "/imu", "--gnss", "/fix", "--time", "receive", "--out", "O"])
    assert a.func is cmd_rosbag and a.time == "receive" and a.gnss_sigma == (3.0, 6.0)
    a = p.parse_args(["convert", "nmea", "log.nmea", "--date", "2025-07-08", "--out", "O"])
    assert a.func is cmd_gnss_file and str(a.date) == "2025-07-08"


def test_unknown_format_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["convert", "nope", "x", "--out", "y"])
    assert e.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_missing_input_is_reported_without_a_traceback(tmp_path, capsys):
    rc = main(["convert", "rtklib-pos", str(tmp_path / "none.pos"), "--out", str(tmp_path / "o")])
    assert rc != 0
    assert "not found" in capsys.readouterr().err
