"""A logger's own IMU table read as it is: ``imu.columns`` with ``time_unit``, ``gyro_unit``, ``accel_unit``
(docs/dataset-format.md#a-loggers-own-imu-table), against the same data as an ``imu.csv``."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml
from helpers import SHARED, straight_drive

from fgnav.errors import ConfigError, DataError
from fgnav.io.dataset import read_dataset

G0 = 9.80665
HEADER = {"t_s": "time [ms]", "gyro_x": "gx (dps)", "gyro_y": "gy (dps)", "gyro_z": "gz (dps)",
          "accel_x": "ax (g)", "accel_y": "ay (g)", "accel_z": "az (g)"}


def _as_logged(ds, repeat_line: int | None = None, extra: bool = True):
    """Rewrite the dataset's imu.csv as a logger would: ms, deg/s, g, its own header, a magnetometer
    column nobody maps; optionally the data line ``repeat_line`` written twice. Declares it in dataset.yaml."""
    df = pd.read_csv(ds / "imu.csv")
    out = pd.DataFrame({HEADER["t_s"]: df.t_s * 1e3})
    for a in "xyz":
        out[HEADER[f"gyro_{a}"]] = np.degrees(df[f"w{a}_radps"])
    if extra:
        out["mag x (uT)"] = 48.0
    for a in "xyz":
        out[HEADER[f"accel_{a}"]] = df[f"a{a}_mps2"] / G0
    text = out.to_csv(index=False, float_format="%.17g").split("\n")
    if repeat_line is not None:
        text.insert(repeat_line, text[repeat_line - 1])  # file line repeat_line + 1 repeats line repeat_line
    (ds / "logged.csv").write_text("\n".join(text))
    cfg = yaml.safe_load((ds / "dataset.yaml").read_text())
    cfg["imu"].update(file="logged.csv", columns=HEADER, time_unit="ms", gyro_unit="deg/s", accel_unit="g")
    (ds / "dataset.yaml").write_text(yaml.safe_dump(cfg))
    return df


def test_declared_units_read_the_same_samples_as_imu_csv(tmp_path):
    ds = straight_drive(tmp_path / "ds", duration_s=10.0)
    ref = read_dataset(ds).imu
    _as_logged(ds, repeat_line=120)
    rec = read_dataset(ds)
    np.testing.assert_allclose(rec.imu.t_s, ref.t_s, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec.imu.gyro_radps, ref.gyro_radps, rtol=1e-13, atol=1e-18)
    np.testing.assert_allclose(rec.imu.accel_mps2, ref.accel_mps2, rtol=1e-13, atol=0)
    assert any("1 line(s) repeating the line before them" in n and "line 121" in n for n in rec.notes)


def test_a_bad_value_keeps_its_line_number_after_a_repeat_is_dropped(tmp_path):
    ds = straight_drive(tmp_path / "ds", duration_s=10.0)
    _as_logged(ds, repeat_line=50)
    lines = (ds / "logged.csv").read_text().split("\n")
    k = 300  # file line 301
    cells = lines[k].split(",")
    cells[1] = "nan"
    lines[k] = ",".join(cells)
    (ds / "logged.csv").write_text("\n".join(lines))
    rec = read_dataset(ds)
    # the file's line and the file's own column name
    assert [(r["line"], r["field"]) for r in rec.input_report] == [(k + 1, HEADER["gyro_x"])]


def test_a_repeated_stamp_with_other_values_stays_an_error(tmp_path):
    ds = straight_drive(tmp_path / "ds", duration_s=10.0)
    _as_logged(ds)
    lines = (ds / "logged.csv").read_text().split("\n")
    cells = lines[100].split(",")
    cells[1] = "0.5"
    lines.insert(101, ",".join(cells))  # line 102: line 101's stamp, another rate
    (ds / "logged.csv").write_text("\n".join(lines))
    with pytest.raises(DataError, match="duplicated time stamp") as e:
        read_dataset(ds)
    assert e.value.line == 102 and e.value.path.endswith("logged.csv")


def test_a_mapped_column_missing_from_the_header_names_file_line_and_field(tmp_path):
    ds = straight_drive(tmp_path / "ds", duration_s=5.0)
    _as_logged(ds)
    cfg = yaml.safe_load((ds / "dataset.yaml").read_text())
    cfg["imu"]["columns"]["gyro_z"] = "Gyroscope Z (deg/s)"
    (ds / "dataset.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(DataError, match=r"imu.columns.gyro_z names column 'Gyroscope Z \(deg/s\)'") as e:
        read_dataset(ds)
    assert e.value.line == 1 and e.value.field == "Gyroscope Z (deg/s)" and e.value.path.endswith("logged.csv")


@pytest.mark.parametrize("change, message", [
    ({"columns": None}, "gyro_unit, accel_unit given without imu.columns"),
    ({"gyro_unit": "deg"}, "gyro_unit 'deg' is an increment but imu.format is 'rate'"),
    ({"accel_unit": "mg"}, "accel_unit"),
])
def test_units_are_validated_with_the_field_named(tmp_path, change, message):
    ds = straight_drive(tmp_path / "ds", duration_s=5.0)
    _as_logged(ds)
    cfg = yaml.safe_load((ds / "dataset.yaml").read_text())
    for k, v in change.items():
        if v is None:
            del cfg["imu"][k]
            del cfg["imu"]["time_unit"]
        else:
            cfg["imu"][k] = v
    (ds / "dataset.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(ConfigError, match=message) as e:
        read_dataset(ds)
    assert "dataset.yaml" in str(e.value) and "'imu" in str(e.value)


@pytest.mark.parametrize("walk", ["short_walk.csv", "long_walk.csv"])
def test_the_xio_walks_read_as_they_are(tmp_path, walk):
    src = SHARED / "gait-tracking-walks" / walk
    if not src.is_file():
        pytest.skip(f"{src} not present (../shared/data is not part of a user's clone)")
    raw = pd.read_csv(src)
    cols = list(raw.columns)
    noise = {"gyro_arw_deg_per_sqrt_h": 0.6, "accel_vrw_mps_per_sqrt_h": 0.18, "gyro_bias_initial_sigma_deg_per_h": 6000,
             "accel_bias_initial_sigma_mps2": 0.2, "gyro_bias_rw_deg_per_h_per_sqrt_h": 20, "accel_bias_rw_mps2_per_sqrt_h": 0.01}
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump({
        "name": "xio", "origin": {"lat_deg": 51.45, "lon_deg": -2.59, "h_m": 50.0},
        "imu": {"file": str(src), "rate_hz": 400, "noise": noise, "gyro_unit": "deg/s", "accel_unit": "g",
                "columns": dict(zip(HEADER, cols, strict=True))}}))
    rec = read_dataset(tmp_path)
    kept = raw[~raw.duplicated()]  # the logger's exact repeats are all that is dropped
    assert any(f"{len(raw) - len(kept)} line(s) repeating" in n for n in rec.notes)
    t = kept.iloc[:, 0].to_numpy()
    k = np.searchsorted(rec.imu.t_s, t)  # every recorded sample is there (bridged gaps add others)
    np.testing.assert_allclose(rec.imu.t_s[k], t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec.imu.gyro_radps[k], np.radians(kept.iloc[:, 1:4].to_numpy()), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rec.imu.accel_mps2[k], kept.iloc[:, 4:7].to_numpy() * G0, rtol=1e-12)
    # standing at the start: 1 g, i.e. the units are right
    still = rec.imu.t_s < rec.imu.t_s[0] + 0.5
    assert np.linalg.norm(rec.imu.accel_mps2[still], axis=1).mean() == pytest.approx(G0, rel=0.02)
