"""Readers reject bad input with a clear error naming file, line and field."""
import numpy as np
import pandas as pd
import pytest
import yaml
from helpers import straight_drive

from fgnav.errors import ConfigError, DataError
from fgnav.io.dataset import read_dataset


@pytest.fixture()
def ds(tmp_path):
    return straight_drive(tmp_path / "ds", duration_s=20.0)


def _edit_csv(path, fn):
    df = pd.read_csv(path)
    df = fn(df)
    df.to_csv(path, index=False)


def test_valid_dataset_reads(ds):
    rec = read_dataset(ds)
    assert len(rec.imu) == 2000 and len(rec.gnss) == 20
    assert np.allclose(rec.imu.dt_s, 0.01)
    # specific force reads about +g on body z (FLU) for a level vehicle
    assert 9.7 < rec.imu.accel_mps2[:, 2].mean() < 9.9


def test_missing_column(ds):
    _edit_csv(ds / "imu.csv", lambda d: d.drop(columns=["wy_radps"]))
    with pytest.raises(DataError, match=r"imu.csv, line 1: missing required column\(s\) \['wy_radps'\]"):
        read_dataset(ds)


def test_unknown_column_with_unit_hint(ds):
    _edit_csv(ds / "imu.csv", lambda d: d.rename(columns={"wx_radps": "wx_dps"}))
    with pytest.raises(DataError, match=r"unknown column\(s\) \['wx_dps'\] \(angular rate must be in rad/s"):
        read_dataset(ds)


def test_nan_value_names_line_and_field(ds):
    # one NaN in the IMU: the row is dropped and the lost sample bridged (interpolated) - the stream
    # keeps its 2000 samples at 100 Hz and the report names file, line and field
    df = pd.read_csv(ds / "imu.csv")
    def f(d):
        d.loc[41, "ay_mps2"] = np.nan
        return d
    _edit_csv(ds / "imu.csv", f)
    rec = read_dataset(ds)
    assert len(rec.imu) == 2000 and np.allclose(np.diff(rec.imu.t_s), 0.01)
    assert rec.input_report == ({"file": "imu.csv", "line": 43, "field": "ay_mps2", "reason": "value is empty or NaN"},)
    # the bridged sample lies on the straight line between its neighbours
    assert rec.imu.accel_mps2[41, 1] == pytest.approx(0.5 * (df.ay_mps2[40] + df.ay_mps2[42]))
    # NaNs on more than 1 % of the rows: the stream is not trusted, the first bad line is named
    def g(d):
        d.loc[41:70, "ay_mps2"] = np.nan
        return d
    _edit_csv(ds / "imu.csv", g)
    with pytest.raises(DataError, match=r"imu.csv, line 43, field 'ay_mps2': value is empty or NaN \(30 bad row"):
        read_dataset(ds)


def test_non_numeric_value(ds):
    lines = (ds / "gnss.csv").read_text().splitlines()
    parts = lines[5].split(",")
    parts[1] = "55.7N"
    lines[5] = ",".join(parts)
    (ds / "gnss.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"gnss.csv, line 6, field 'lat_deg': value '55.7N' is not a number"):
        read_dataset(ds)


def test_infinite_value(ds):
    def f(d):
        d.loc[3, "h_m"] = np.inf
        return d
    _edit_csv(ds / "gnss.csv", f)
    with pytest.raises(DataError, match=r"line 5, field 'h_m': value is infinite"):
        read_dataset(ds)


def test_time_backwards(ds):
    def f(d):
        d.loc[100, "t_s"] = d.loc[98, "t_s"]
        return d
    _edit_csv(ds / "imu.csv", f)
    with pytest.raises(DataError, match=r"imu.csv, line 102, field 't_s': time goes backwards"):
        read_dataset(ds)


def test_duplicated_stamp(ds):
    def f(d):
        d.loc[7, "t_s"] = d.loc[6, "t_s"]
        return d
    _edit_csv(ds / "gnss.csv", f)
    with pytest.raises(DataError, match=r"gnss.csv, line 9, field 't_s': duplicated time stamp"):
        read_dataset(ds)


def test_rate_far_from_declared(ds):
    cfg = yaml.safe_load((ds / "dataset.yaml").read_text())
    cfg["imu"]["rate_hz"] = 200
    (ds / "dataset.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(DataError, match=r"imu samples are 100 Hz apart .* rate_hz declares 200 Hz"):
        read_dataset(ds)


def test_gyro_in_deg_per_s(ds):
    def f(d):
        d["wz_radps"] = np.degrees(d["wz_radps"]) + 40 * np.sin(np.arange(len(d)) / 50)  # a turning vehicle in deg/s
        return d
    _edit_csv(ds / "imu.csv", f)
    with pytest.raises(DataError, match=r"field 'wz_radps': angular rate .* look like deg/s"):
        read_dataset(ds)


def test_accel_in_g(ds):
    _edit_csv(ds / "imu.csv", lambda d: d.assign(ax_mps2=d.ax_mps2 / 9.80665, ay_mps2=d.ay_mps2 / 9.80665, az_mps2=d.az_mps2 / 9.80665))
    with pytest.raises(DataError, match=r"accelerometer looks like it is in g"):
        read_dataset(ds)


def test_empty_and_header_only_files(ds):
    (ds / "gnss.csv").write_text("")
    with pytest.raises(DataError, match=r"gnss file is empty"):
        read_dataset(ds)
    (ds / "gnss.csv").write_text("t_s,lat_deg,lon_deg,h_m,sigma_e_m,sigma_n_m,sigma_u_m\n")
    with pytest.raises(DataError, match=r"header but no data rows"):
        read_dataset(ds)


def test_zero_sigma(ds):
    _edit_csv(ds / "gnss.csv", lambda d: d.assign(sigma_n_m=np.where(d.index == 2, 0.0, d.sigma_n_m)))
    with pytest.raises(DataError, match=r"line 4, field 'sigma_n_m': sigma must be positive"):
        read_dataset(ds)


def test_partial_velocity_group(ds):
    _edit_csv(ds / "gnss.csv", lambda d: d.drop(columns=["sigma_v_mps"]))
    with pytest.raises(DataError, match=r"need \['sigma_v_mps'\] as well"):
        read_dataset(ds)


def test_latitude_out_of_range(ds):
    _edit_csv(ds / "gnss.csv", lambda d: d.assign(lat_deg=np.where(d.index == 0, 95.0, d.lat_deg)))
    with pytest.raises(DataError, match=r"line 2, field 'lat_deg': value 95.0 outside"):
        read_dataset(ds)


def test_yaml_errors_name_the_field(ds):
    cfg = yaml.safe_load((ds / "dataset.yaml").read_text())
    cfg["imu"]["noise"]["gyro_arw_deg_per_h"] = cfg["imu"]["noise"].pop("gyro_arw_deg_per_sqrt_h")
    (ds / "dataset.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(ConfigError) as ei:
        read_dataset(ds)
    msg = str(ei.value)
    assert "imu.noise.gyro_arw_deg_per_h': unknown key" in msg
    assert "imu.noise.gyro_arw_deg_per_sqrt_h': required key is missing" in msg


def test_increment_format(ds):
    df = pd.read_csv(ds / "imu.csv")
    inc = pd.DataFrame({"t_s": df.t_s, "dthx_rad": df.wx_radps * 0.01, "dthy_rad": df.wy_radps * 0.01,
                        "dthz_rad": df.wz_radps * 0.01, "dvx_mps": df.ax_mps2 * 0.01, "dvy_mps": df.ay_mps2 * 0.01,
                        "dvz_mps": df.az_mps2 * 0.01})
    inc.to_csv(ds / "imu.csv", index=False)
    with pytest.raises(DataError, match="holds increments but dataset.yaml says imu.format: rate"):
        read_dataset(ds)
    cfg = yaml.safe_load((ds / "dataset.yaml").read_text())
    cfg["imu"]["format"] = "increment"
    (ds / "dataset.yaml").write_text(yaml.safe_dump(cfg))
    rec = read_dataset(ds)
    assert np.allclose(rec.imu.accel_mps2[:, 0], df.ax_mps2, atol=1e-9)


def test_axes_rotate_into_body(ds):
    df = pd.read_csv(ds / "imu.csv")
    frd = df.assign(wy_radps=-df.wy_radps, wz_radps=-df.wz_radps, ay_mps2=-df.ay_mps2, az_mps2=-df.az_mps2)
    frd.to_csv(ds / "imu.csv", index=False)
    cfg = yaml.safe_load((ds / "dataset.yaml").read_text())
    cfg["imu"]["axes"] = "FRD"
    (ds / "dataset.yaml").write_text(yaml.safe_dump(cfg))
    rec = read_dataset(ds)
    assert np.allclose(rec.imu.accel_mps2[:, 2], df.az_mps2) and np.allclose(rec.imu.gyro_radps[:, 1], df.wy_radps)
