"""GNSS receivers' own outputs into gnss.csv: NMEA (written with pynmea2's sentence classes), UBX (written
with pyubx2's message constructor), RTKLIB .pos (llh and xyz of the same epochs; the real file of the
rtklibexplorer drive). Expected values come from the generating trajectory and an independent
UTC -> GPS computation (18 leap seconds since 2017)."""
from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from helpers import SHARED

from fgnav.cli import main
from fgnav.earth import LocalFrame, R_en, geodetic_to_ecef
from fgnav.io.converters.report import ConversionReport
from fgnav.io.dataset import read_dataset
from fgnav.io.formats.common import ASSUMED_SIGMA_BY_Q_M
from fgnav.io.formats.nmea import nmea_to_gnss
from fgnav.io.formats.rtklib_pos import pos_to_gnss, read_pos
from fgnav.io.formats.ubx import ubx_to_gnss

GPS_EPOCH = dt.datetime(1980, 1, 6, tzinfo=dt.UTC)
START = dt.datetime(2025, 7, 8, 23, 59, 50, tzinfo=dt.UTC)   # crosses midnight UTC
N = 20
SPEED, COURSE = 12.0, 60.0


def _rep():
    return ConversionReport(name="t", source="s", out_dir="o", time_base="")


def _gps_tow(utc: dt.datetime) -> float:
    """GPS seconds of week, independently: UTC + 18 s since 1980-01-06."""
    return ((utc - GPS_EPOCH).total_seconds() + 18.0) % 604800.0


def _track():
    """Straight line at 12 m/s, course 60 deg, 1 Hz."""
    frame = LocalFrame(48.1, 11.5, 520.0)
    k = np.arange(N)
    c = np.radians(COURSE)
    p = np.column_stack([SPEED * k * np.sin(c), SPEED * k * np.cos(c), 0.1 * k])
    lat, lon, h = frame.w_to_geodetic(p)
    return lat, lon, h


def _dm(x: float, deg_digits: int) -> str:
    a = abs(x)
    d = int(a)
    return f"{d:0{deg_digits}d}{(a - d) * 60:011.8f}"


def write_nmea(path: Path, gst_missing=(4,), invalid=(7,), corrupt_line=True) -> dict:
    import pynmea2

    lat, lon, h = _track()
    sep = 47.5
    lines = []
    for k in range(N):
        t = START + dt.timedelta(seconds=k)
        hms = t.strftime("%H%M%S") + ".00"
        q = "0" if k in invalid else ("4" if k % 2 else "1")
        gga = pynmea2.GGA("GP", "GGA", (hms, _dm(lat[k], 2), "N", _dm(lon[k], 3), "E", q, "12", "0.8",
                                        f"{h[k] - sep:.4f}", "M", f"{sep:.4f}", "M", "", ""))
        lines.append(str(gga))
        if k == 0:  # only the first epoch carries a date: the midnight crossing must add a day
            rmc = pynmea2.RMC("GP", "RMC", (hms, "A", _dm(lat[k], 2), "N", _dm(lon[k], 3), "E",
                                            f"{SPEED / (1852 / 3600):.5f}", f"{COURSE:.3f}", t.strftime("%d%m%y"), "", "", "A"))
            lines.append(str(rmc))
        else:
            vtg = pynmea2.VTG("GP", "VTG", (f"{COURSE:.3f}", "T", "", "M", "", "N", f"{SPEED * 3.6:.5f}", "K", "A"))
            lines.append(str(vtg))
        lines.append(str(pynmea2.GSA("GP", "GSA", ("A", "3", *(["01"] * 12), "1.6", "0.8", "1.4"))))
        if k not in gst_missing:
            lines.append(str(pynmea2.GST("GP", "GST", (hms, "0.5", "0.3", "0.2", "10.0", "0.021", "0.013", "0.037"))))
        if k == 5 and corrupt_line:
            lines.append(str(gga)[:-2] + "00")  # bad checksum
    path.write_text("\r\n".join(lines) + "\r\n")
    return {"lat": lat, "lon": lon, "h": h}


def test_nmea_positions_time_sigmas_velocity(tmp_path):
    truth = write_nmea(tmp_path / "log.nmea")
    rep = _rep()
    g = nmea_to_gnss(tmp_path / "log.nmea", rep)
    keep = [k for k in range(N) if k != 7]  # quality 0 dropped
    assert len(g) == len(keep)
    np.testing.assert_allclose(g.lat_deg, truth["lat"][keep], atol=2e-10)
    np.testing.assert_allclose(g.lon_deg, truth["lon"][keep], atol=2e-10)
    np.testing.assert_allclose(g.h_m, truth["h"][keep], atol=1e-4)  # MSL altitude + geoid separation
    tow = np.array([_gps_tow(START + dt.timedelta(seconds=k)) for k in keep])
    np.testing.assert_allclose(g.t_s, tow, atol=1e-6)  # continuous across midnight
    gst = np.array([k not in (4,) for k in keep])
    np.testing.assert_allclose(g.sigma_enu_m[gst], np.tile([0.013, 0.021, 0.037], (gst.sum(), 1)))
    k4 = keep.index(4)  # no GST: by quality (k = 4: GGA quality 1, single) from the table
    np.testing.assert_allclose(g.sigma_enu_m[k4], [ASSUMED_SIGMA_BY_Q_M[5][0]] * 2 + [ASSUMED_SIGMA_BY_Q_M[5][1]])
    c = np.radians(COURSE)
    np.testing.assert_allclose(g.vel_enu_mps[:, :2], np.tile([SPEED * np.sin(c), SPEED * np.cos(c)], (len(g), 1)), atol=1e-4)
    assert np.isnan(g.vel_enu_mps[:, 2]).all()
    assert any("checksum" in w for w in rep.warnings)


def test_nmea_without_rmc_needs_a_date(tmp_path):
    import pynmea2

    from fgnav.errors import DataError

    gga = pynmea2.GGA("GP", "GGA", ("120000.00", "4806.0000000", "N", "01130.0000000", "E", "1", "08", "0.9",
                                    "500.0", "M", "47.0", "M", "", ""))
    (tmp_path / "a.nmea").write_text(str(gga) + "\n")
    with pytest.raises(DataError, match="RMC"):
        nmea_to_gnss(tmp_path / "a.nmea", _rep())
    g = nmea_to_gnss(tmp_path / "a.nmea", _rep(), date=dt.date(2025, 7, 8))
    assert g.t_s[0] == pytest.approx(_gps_tow(dt.datetime(2025, 7, 8, 12, tzinfo=dt.UTC)))


def write_ubx(path: Path, cov_every=2, nofix=(3,)) -> dict:
    from pyubx2 import GET, UBXMessage

    lat, lon, h = _track()
    t0 = dt.datetime(2025, 7, 8, 19, 34, 18, tzinfo=dt.UTC)
    out = b""
    for k in range(N):
        t = t0 + dt.timedelta(seconds=k)
        itow = int(round(_gps_tow(t) * 1000))
        out += UBXMessage("NAV", "NAV-PVT", GET, iTOW=itow, year=t.year, month=t.month, day=t.day, hour=t.hour, min=t.minute,
                          second=t.second, nano=0, validDate=1, validTime=1, fixType=0 if k in nofix else 3,
                          gnssFixOk=0 if k in nofix else 1, carrSoln=2, numSV=20, lat=float(lat[k]), lon=float(lon[k]),
                          height=int(round(h[k] * 1000)), hMSL=int(round((h[k] - 47) * 1000)), hAcc=40, vAcc=60,
                          velN=3000, velE=-4000, velD=500, sAcc=90).serialize()
        if k % cov_every == 0:
            out += UBXMessage("NAV", "NAV-COV", GET, iTOW=itow, posCovValid=1, velCovValid=1, posCovNN=0.0004,
                              posCovNE=0.0001, posCovND=0.0, posCovEE=0.0009, posCovED=0.0, posCovDD=0.0025, velCovNN=0.01,
                              velCovNE=0.0, velCovND=0.0, velCovEE=0.0004, velCovED=0.0, velCovDD=0.04).serialize()
    path.write_bytes(out)
    return {"lat": lat, "lon": lon, "h": h, "t0": t0}


def test_ubx_nav_pvt_and_cov(tmp_path):
    truth = write_ubx(tmp_path / "log.ubx")
    rep = _rep()
    g = ubx_to_gnss(tmp_path / "log.ubx", rep)
    keep = [k for k in range(N) if k != 3]
    assert len(g) == len(keep)
    np.testing.assert_allclose(g.lat_deg, truth["lat"][keep], atol=1e-7)  # 1e-7 deg is UBX's resolution
    np.testing.assert_allclose(g.h_m, truth["h"][keep], atol=1e-3)
    tow = np.array([_gps_tow(truth["t0"] + dt.timedelta(seconds=k)) for k in keep])
    np.testing.assert_allclose(g.t_s, tow, atol=1e-6)
    np.testing.assert_allclose(g.vel_enu_mps, np.tile([-4.0, 3.0, -0.5], (len(g), 1)))
    with_cov = np.array([k % 2 == 0 for k in keep])
    # NAV-COV: sqrt of EE, NN, DD (float32 in the message)
    np.testing.assert_allclose(g.sigma_enu_m[with_cov], np.tile([0.03, 0.02, 0.05], (with_cov.sum(), 1)), rtol=1e-6)
    np.testing.assert_allclose(g.sigma_vel_enu_mps[with_cov][:, 0], np.sqrt(0.5 * (0.01 + 0.0004)), rtol=1e-6)
    # without: hAcc / sqrt(2), vAcc, sAcc / sqrt(3)
    np.testing.assert_allclose(g.sigma_enu_m[~with_cov], np.tile([0.04 / np.sqrt(2), 0.04 / np.sqrt(2), 0.06],
                                                                 ((~with_cov).sum(), 1)))
    np.testing.assert_allclose(g.sigma_vel_enu_mps[~with_cov], 0.09 / np.sqrt(3))
    assert (g.quality == 1).all()


def _write_pos(path: Path, form: str, with_sd: bool = True) -> dict:
    """The same epochs as llh (sdn, sde, sdu, sdne, ...) or xyz (sdx ... sdzx of the ECEF covariance)."""
    lat, lon, h = _track()
    C_enu = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.0], [0.0, 0.0, 0.25]])  # E, N, U [m^2]
    t0 = dt.datetime(2025, 7, 8, 19, 34, 18, 500000)
    ss = lambda c: np.sign(c) * np.sqrt(abs(c))  # noqa: E731
    rows = []
    for k in range(N):
        t = (t0 + dt.timedelta(seconds=k)).strftime("%Y/%m/%d %H:%M:%S.%f")[:-3]
        q = 1 if k % 3 else 2
        if form == "llh":
            sd = (f"{np.sqrt(C_enu[1, 1]):.4f} {np.sqrt(C_enu[0, 0]):.4f} {np.sqrt(C_enu[2, 2]):.4f} {ss(C_enu[0, 1]):.4f} "
                  "0.0000 0.0000 ") if with_sd else ""
            rows.append(f"{t} {lat[k]:14.9f} {lon[k]:14.9f} {h[k]:10.4f} {q:3d} {12:3d} {sd}0.00 0.0")
        else:
            R = R_en(lat[k], lon[k])
            C = R @ C_enu @ R.T
            x = geodetic_to_ecef(lat[k], lon[k], h[k])
            rows.append(f"{t} {x[0]:14.4f} {x[1]:14.4f} {x[2]:14.4f} {q:3d} {12:3d} {np.sqrt(C[0, 0]):.4f} {np.sqrt(C[1, 1]):.4f} "
                        f"{np.sqrt(C[2, 2]):.4f} {ss(C[0, 1]):.4f} {ss(C[1, 2]):.4f} {ss(C[2, 0]):.4f} 0.00 0.0")
    if form == "llh":
        head = "%  GPST          latitude(deg) longitude(deg)  height(m)   Q  ns" + (
            "   sdn(m)   sde(m)   sdu(m)  sdne(m)  sdeu(m)  sdun(m)" if with_sd else "") + " age(s)  ratio"
    else:
        head = ("%  GPST          x-ecef(m)      y-ecef(m)      z-ecef(m)   Q  ns   sdx(m)   sdy(m)   sdz(m)  sdxy(m)  "
                "sdyz(m)  sdzx(m) age(s)  ratio")
    path.write_text("% program   : RTKLIB\n% height=ellipsoidal\n" + head + "\n" + "\n".join(rows) + "\n")
    return {"lat": lat, "lon": lon, "h": h, "sig": np.sqrt(np.diag(C_enu)),
            "tow": [_gps_tow(t0.replace(tzinfo=dt.UTC) + dt.timedelta(seconds=k)) - 18 for k in range(N)]}


@pytest.mark.parametrize("form", ["llh", "xyz"])
def test_rtklib_pos_llh_and_xyz(tmp_path, form):
    truth = _write_pos(tmp_path / f"{form}.pos", form)
    tab, info = read_pos(tmp_path / f"{form}.pos")
    g, _ = pos_to_gnss(tab, info, _rep(), "x")
    assert info["form"] == form
    np.testing.assert_allclose(g.lat_deg, truth["lat"], atol=1e-9)
    np.testing.assert_allclose(g.h_m, truth["h"], atol=2e-4)
    np.testing.assert_allclose(g.t_s, truth["tow"], atol=1e-6)  # GPST stamps: no leap seconds
    np.testing.assert_allclose(g.sigma_enu_m, np.tile(truth["sig"], (N, 1)), atol=2e-4)  # 4-decimal file values


def test_rtklib_pos_quality_to_sigma(tmp_path):
    _write_pos(tmp_path / "q.pos", "llh", with_sd=False)
    tab, info = read_pos(tmp_path / "q.pos")
    g, _ = pos_to_gnss(tab, info, _rep(), "x")
    exp = np.array([ASSUMED_SIGMA_BY_Q_M[1 if k % 3 else 2] for k in range(N)])
    np.testing.assert_allclose(g.sigma_enu_m, np.column_stack([exp[:, 0], exp[:, 0], exp[:, 1]]))


def test_rtklib_pos_real_drive_file_agrees_with_the_drive_reader():
    pos = SHARED / "rtklibexplorer-drive-0708" / "gnss_1934_sf.pos"
    if not pos.is_file():
        pytest.skip(f"{pos} not present (../shared/data is not part of a user's clone)")
    from fgnav.io.converters.rtklib import read_rtklib_pos

    ref = read_rtklib_pos(pos)
    tab, info = read_pos(pos)
    g, _ = pos_to_gnss(tab, info, _rep(), str(pos))
    assert len(g) == len(ref) == 2197
    np.testing.assert_allclose(g.lat_deg, ref["lat_deg"])
    np.testing.assert_allclose(g.t_s, ref["tow_s"] + (ref["week"] - ref["week"][0]) * 604800.0)
    np.testing.assert_allclose(g.sigma_enu_m[:, 0], np.maximum(ref["sde_m"], 1e-3))
    np.testing.assert_allclose(g.vel_enu_mps[:, 0], ref["ve_mps"])


def test_imu_table_then_nmea_into_one_dataset(tmp_path):
    """An IMU table on GPS time of week and an NMEA log land in one dataset that read_dataset accepts."""
    write_nmea(tmp_path / "log.nmea", corrupt_line=False)
    t = _gps_tow(START) + np.arange(0, N, 0.01)
    df = pd.DataFrame({"tow": t, "gx": 0.0, "gy": 0.0, "gz": 0.0, "ax": 0.0, "ay": 0.0, "az": 1.0})
    df.to_csv(tmp_path / "imu.csv", index=False)
    (tmp_path / "map.yaml").write_text(yaml.safe_dump({
        "time": {"column": "tow", "unit": "gps_tow_s"}, "gyro": {"columns": ["gx", "gy", "gz"], "unit": "deg/s"},
        "accel": {"columns": ["ax", "ay", "az"], "unit": "g"}, "axes": "FLU",
        "origin": {"lat_deg": 48.1, "lon_deg": 11.5, "h_m": 520.0}}))
    out = tmp_path / "ds"
    assert main(["convert", "imu-table", str(tmp_path / "imu.csv"), "--mapping", str(tmp_path / "map.yaml"), "--out", str(out)]) == 0
    assert main(["convert", "nmea", str(tmp_path / "log.nmea"), "--out", str(out)]) == 0
    rec = read_dataset(out)
    assert len(rec.gnss) == N - 1 and len(rec.imu) == len(t)
    assert "imu-table" in (out / "conversion.md").read_text()  # the earlier conversion's notes are kept
