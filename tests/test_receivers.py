"""Receiver logs: u-blox UBX NAV-PVT and NMEA GGA/RMC/VTG, on real receiver samples and on the
real drive's RTK track written through pyubx2 and pynmeagps and read back."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pytest

from aidnav import frames
from aidnav.errors import DataError
from aidnav.io.readers import GPS_EPOCH_UNIX_S, read_rtklib_pos
from aidnav.io.receivers import gpst_from_utc, read_nmea, read_ubx_nav_pvt
from aidnav.units import DEG

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "tests" / "data"
POS = REPO / "data" / "rtklibexplorer-drive-0708" / "gnss_1934_sf.pos.gz"


def _ned_error(r_e, ref_e):
    C_ne = np.swapaxes(frames.C_en_at(ref_e), 1, 2)
    return np.einsum("nij,nj->ni", C_ne, r_e - ref_e)


def test_gpst_is_utc_plus_the_leap_seconds():
    assert gpst_from_utc(dt.datetime(2025, 7, 8, 19, 34, 0)) - dt.datetime(2025, 7, 8, 19, 34, 0).replace(tzinfo=dt.timezone.utc).timestamp() == 18.0
    assert gpst_from_utc(dt.datetime(2016, 12, 31, 23, 59, 59)) % 60 == (59 + 17) % 60
    assert gpst_from_utc(dt.datetime(1980, 1, 6)) == GPS_EPOCH_UNIX_S


def test_ubx_nav_pvt_of_a_real_receiver():
    fixes, info = read_ubx_nav_pvt(SAMPLES / "ubx" / "pygpsdata-MIXED.log")
    assert len(fixes) == 39 and np.allclose(np.diff(fixes.t_s), 1.0, atol=1e-3)
    tow = fixes.t_s - GPS_EPOCH_UNIX_S - 604800.0 * np.floor((fixes.t_s - GPS_EPOCH_UNIX_S) / 604800.0)
    assert tow[0] == pytest.approx(473613.0) and tow[-1] == pytest.approx(473651.0)  # iTOW 473613000..473651000 ms
    lat, lon, _ = frames.ecef_to_geodetic(fixes.r_e)
    assert np.allclose(lat / DEG, 53.4507, atol=2e-4) and np.allclose(lon / DEG, -2.2403, atol=2e-4)
    assert 5.0 < fixes.sigma_n_m[:, 0].min() and fixes.sigma_n_m[:, 0].max() < 8.0  # hAcc 6-7 m
    assert set(info.quality) == {5.0} and set(info.n_sat) <= set(range(12, 18))  # no differential, 15 SV
    assert (np.abs(info.v_n_mps) < 3.0 * info.sigma_v_n_mps).all()  # a static receiver, within its sAcc


def test_nmea_gga_rmc_of_a_real_receiver():
    fixes, info = read_nmea(SAMPLES / "nmea" / "pygpsdata-um981.log", 3.0)
    assert len(fixes) == 2
    t0 = gpst_from_utc(dt.datetime(2026, 2, 24, 13, 0, 58))  # RMC date 240226, GGA 130058.00
    np.testing.assert_allclose(fixes.t_s, [t0, t0 + 1.0])
    lat, lon, h = (np.atleast_1d(a) for a in frames.ecef_to_geodetic(fixes.r_e[:1]))
    assert lat[0] / DEG == pytest.approx(53 + 27.03598945 / 60, abs=1e-9)
    assert lon[0] / DEG == pytest.approx(-(2 + 14.41467156 / 60), abs=1e-9)
    assert h[0] == pytest.approx(36.3017 + 51.6775, abs=1e-4)  # altitude + geoid separation
    speed = 0.097 * 1852 / 3600
    np.testing.assert_allclose(info.v_n_mps[0, :2], speed * np.array([np.cos(125.7 * DEG), np.sin(125.7 * DEG)]), atol=1e-9)
    assert np.isnan(info.v_n_mps[1]).all()  # no RMC in the second second
    assert set(info.quality) == {5.0} and (fixes.sigma_n_m == 3.0).all()


def test_nmea_without_a_date_needs_one():
    log = SAMPLES / "nmea" / "pygpsdata-mixed.log"
    with pytest.raises(DataError, match="RMC"):
        read_nmea(log, 5.0)
    fixes, _ = read_nmea(log, 5.0, date="2021-03-01")
    assert fixes.t_s[0] == pytest.approx(gpst_from_utc(dt.datetime(2021, 3, 1, 10, 41, 13)))
    with pytest.raises(DataError, match="sigma_n_m"):
        read_nmea(log, 0.0, date="2021-03-01")


@pytest.fixture(scope="module")
def drive_track():
    fixes, info = read_rtklib_pos(POS, quality=None)
    return fixes.take(slice(0, 400)), info.take(slice(0, 400))


def test_the_drive_through_ubx_reads_back(tmp_path, drive_track):
    from pyubx2 import GET, UBXMessage

    fixes, info = drive_track
    lat, lon, h = frames.ecef_to_geodetic(fixes.r_e)
    out = bytearray()
    for k, t in enumerate(fixes.t_s):
        gps = t - GPS_EPOCH_UNIX_S
        utc = dt.datetime(1970, 1, 1) + dt.timedelta(milliseconds=round((float(t) - 18.0) * 1000.0))
        out += UBXMessage("NAV", "NAV-PVT", GET, iTOW=int(round((gps % 604800.0) * 1000)), year=utc.year, month=utc.month, day=utc.day,
                          hour=utc.hour, min=utc.minute, second=utc.second, nano=utc.microsecond * 1000, validDate=1, validTime=1,
                          fixType=3, gnssFixOk=1, carrSoln=2 if info.quality[k] == 1 else 1, numSV=int(info.n_sat[k]),
                          lat=float(lat[k] / DEG), lon=float(lon[k] / DEG), height=int(round(h[k] * 1000)),
                          hAcc=int(round(fixes.sigma_n_m[k, 0] * 1000)), vAcc=int(round(fixes.sigma_n_m[k, 2] * 1000)),
                          velN=int(round(info.v_n_mps[k, 0] * 1000)), velE=int(round(info.v_n_mps[k, 1] * 1000)),
                          velD=int(round(info.v_n_mps[k, 2] * 1000)), sAcc=20).serialize()  # fmt: skip
    path = tmp_path / "drive.ubx"
    path.write_bytes(bytes(out))
    back, binfo = read_ubx_nav_pvt(path)
    np.testing.assert_allclose(back.t_s, fixes.t_s, rtol=0, atol=1e-6)
    e = _ned_error(back.r_e, fixes.r_e)
    assert np.abs(e[:, :2]).max() < 0.0112 and np.abs(e[:, 2]).max() < 0.0006  # one step of 1e-7 deg (1.1 cm) and of 1 mm
    np.testing.assert_array_equal(binfo.quality, np.where(info.quality == 1, 1.0, 2.0))
    np.testing.assert_allclose(binfo.v_n_mps, info.v_n_mps, atol=6e-4)


def test_the_drive_through_nmea_reads_back(tmp_path, drive_track):
    from pynmeagps import GET, NMEAMessage

    fixes, info = drive_track
    lat, lon, h = frames.ecef_to_geodetic(fixes.r_e)
    sep = -17.3  # any geoid separation: the ellipsoidal height is alt + sep
    lines = []
    for k, t in enumerate(fixes.t_s):
        utc = dt.datetime(1970, 1, 1) + dt.timedelta(milliseconds=round((float(t) - 18.0) * 1000.0))
        tod = utc.strftime("%H%M%S.") + f"{utc.microsecond // 1000:03d}"
        q = 4 if info.quality[k] == 1 else 5
        lines.append(NMEAMessage("GN", "GGA", GET, time=tod, lat=float(lat[k] / DEG), lon=float(lon[k] / DEG), quality=q, numSV=int(info.n_sat[k]),
                                 HDOP=0.8, alt=round(float(h[k] - sep), 4), altUnit="M", sep=sep, sepUnit="M").serialize())  # fmt: skip
        v = info.v_n_mps[k]
        cog = float(np.degrees(np.arctan2(v[1], v[0])) % 360.0)
        lines.append(NMEAMessage("GN", "RMC", GET, time=tod, status="A", lat=float(lat[k] / DEG), lon=float(lon[k] / DEG),
                                 spd=float(np.hypot(v[0], v[1]) * 3600 / 1852), cog=cog, date=utc.date(), posMode="R").serialize())  # fmt: skip
    path = tmp_path / "drive.nmea"
    path.write_bytes(b"".join(lines))
    back, binfo = read_nmea(path, [0.02, 0.02, 0.05])
    np.testing.assert_allclose(back.t_s, fixes.t_s, rtol=0, atol=1e-6)
    e = _ned_error(back.r_e, fixes.r_e)
    assert np.abs(e[:, :2]).max() < 0.02 and np.abs(e[:, 2]).max() < 1e-3  # 1e-5 arc minutes (1.9 cm)
    np.testing.assert_array_equal(binfo.quality, np.where(info.quality == 1, 1.0, 2.0))
    fast = np.hypot(info.v_n_mps[:, 0], info.v_n_mps[:, 1]) > 1.0
    np.testing.assert_allclose(binfo.v_n_mps[fast, :2], info.v_n_mps[fast, :2], atol=0.01)
