"""Readers for GNSS receiver logs: u-blox UBX ``NAV-PVT`` (pyubx2) and NMEA ``GGA``/``RMC``/``VTG`` (pynmeagps).

Both return the same records as :func:`aidnav.io.readers.read_rtklib_pos`: the position fixes
and a :class:`aidnav.io.readers.RtkSolutionInfo` with the solution status mapped onto RTKLIB's
``Q`` (1 fix, 2 float, 4 DGPS, 5 single), so that ``quality`` and the per-status sigma scales
of a scenario work the same on every format.

Time
----
Times are GPST seconds since 1970 (module :mod:`aidnav.io.readers`). ``NAV-PVT`` carries the
GPS time of week ``iTOW``; its week is the one that puts ``iTOW`` nearest the message's UTC
date and time. NMEA times are UTC (time of day in ``GGA``, the date in ``RMC`` or given):
GPST = UTC + the leap seconds of :data:`GPS_UTC_LEAP_S`.

u-blox ``NAV-PVT``
------------------
Epochs with ``gnssFixOK`` and a 3-D fix (``fixType`` 3, or 4 with dead reckoning) are kept;
``carrSoln`` 2 is Q = 1, 1 is Q = 2, otherwise ``diffSoln`` gives Q = 4 and the rest Q = 5.
Positions are latitude, longitude and the height above the ellipsoid; the sigmas are
``hAcc`` for north and east and ``vAcc`` for down (u-blox calls them accuracy estimates
without naming the statistic; scale them with ``sigma_scale``), the velocity ``velN, velE,
velD`` with ``sAcc`` on each axis.

NMEA
----
``GGA`` gives the fixes: latitude, longitude, the altitude above mean sea level plus the geoid
separation (the ellipsoidal height), the quality (1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float
become Q = 5, 4, 1, 2; 0 invalid, 6 dead reckoning, 7 manual and 8 simulated epochs are
dropped) and the satellite count. ``GGA`` has no sigmas: the caller gives them (a scenario's
``sigma_m``). ``RMC`` (date, speed and course over ground) or ``VTG`` (speed and course)
of the same second gives the horizontal velocity; the down velocity is taken as 0 with a
sigma of :data:`NMEA_SIGMA_VD_MPS`.
"""

from __future__ import annotations

import datetime as dt
import io
from pathlib import Path

import numpy as np

from aidnav import frames
from aidnav.errors import DataError
from aidnav.io.readers import GPS_EPOCH_UNIX_S, RtkSolutionInfo, read_bytes
from aidnav.records import PositionFixes
from aidnav.units import DEG

__all__ = ["GPS_UTC_LEAP_S", "NMEA_SIGMA_VD_MPS", "gpst_from_utc", "read_nmea", "read_ubx_nav_pvt"]

_WEEK_S = 604800.0
_KNOT_MPS = 1852.0 / 3600.0

GPS_UTC_LEAP_S = (
    (dt.date(1981, 7, 1), 1), (dt.date(1982, 7, 1), 2), (dt.date(1983, 7, 1), 3), (dt.date(1985, 7, 1), 4),
    (dt.date(1988, 1, 1), 5), (dt.date(1990, 1, 1), 6), (dt.date(1991, 1, 1), 7), (dt.date(1992, 7, 1), 8),
    (dt.date(1993, 7, 1), 9), (dt.date(1994, 7, 1), 10), (dt.date(1996, 1, 1), 11), (dt.date(1997, 7, 1), 12),
    (dt.date(1999, 1, 1), 13), (dt.date(2006, 1, 1), 14), (dt.date(2009, 1, 1), 15), (dt.date(2012, 7, 1), 16),
    (dt.date(2015, 7, 1), 17), (dt.date(2017, 1, 1), 18),
)  # fmt: skip
"""GPST - UTC [s] from each date on (IERS bulletin C; none announced after 2017)."""
NMEA_SIGMA_VD_MPS = 1.0
"""Sigma of the down velocity NMEA does not give (taken as 0) [m/s]."""

_NMEA_Q = {1: 5, 2: 4, 3: 5, 4: 1, 5: 2}
"""NMEA GGA quality -> RTKLIB Q (3: PPS fix, a single solution)."""


def gpst_from_utc(utc: dt.datetime) -> float:
    """GPST seconds since 1970 of a UTC date and time (naive, UTC)."""
    leap = next((s for day, s in reversed(GPS_UTC_LEAP_S) if utc.date() >= day), 0)
    return (utc - dt.datetime(1970, 1, 1)).total_seconds() + leap


def _info(t_s, q, n_sat, sigma_n, v_n, sigma_v) -> RtkSolutionInfo:
    nan = np.full(len(t_s), np.nan)
    cov = np.zeros((len(t_s), 3, 3))
    cov[:, [0, 1, 2], [0, 1, 2]] = sigma_n**2
    return RtkSolutionInfo(t_s=t_s, quality=q, n_sat=n_sat, age_s=nan, ratio=nan, cov_n_m2=cov, v_n_mps=v_n, sigma_v_n_mps=sigma_v)


def _records(path: Path, t_s, lat_deg, lon_deg, h_m, sigma_n, q, n_sat, v_n, sigma_v, what: str) -> tuple[PositionFixes, RtkSolutionInfo]:
    """The fixes and their info in time order; a repeated epoch is an error naming it."""
    if not len(t_s):
        raise DataError(f"{path}: expected {what}, got none")
    t_s = np.asarray(t_s, dtype=float)
    order = np.argsort(t_s, kind="stable")
    t_s = t_s[order]
    if (np.diff(t_s) <= 0).any():
        k = int(np.argmax(np.diff(t_s) <= 0)) + 1
        raise DataError(f"{path}: expected one {what.split(' ')[0]} epoch per time, got two at GPST {t_s[k]!r} s")
    lat, lon, h = (np.asarray(a, dtype=float)[order] for a in (lat_deg, lon_deg, h_m))
    r_e = frames.geodetic_to_ecef(lat * DEG, lon * DEG, h)
    sigma_n, v_n, sigma_v = (np.asarray(a, dtype=float)[order] for a in (sigma_n, v_n, sigma_v))
    q, n_sat = (np.asarray(a, dtype=float)[order] for a in (q, n_sat))
    return PositionFixes(t_s=t_s, r_e=r_e, sigma_n_m=sigma_n), _info(t_s, q, n_sat, sigma_n, v_n, sigma_v)


def read_ubx_nav_pvt(path) -> tuple[PositionFixes, RtkSolutionInfo]:
    """Read the ``NAV-PVT`` messages of a u-blox UBX log (other messages and NMEA lines skipped).

    Parameters
    ----------
    path : str or Path
        Binary UBX log (``*.gz`` read as gzip).

    Returns
    -------
    fixes : PositionFixes
        GPST [s], ECEF [m], ``hAcc, hAcc, vAcc`` as the NED sigmas [m] (module notes).
    info : RtkSolutionInfo
        Q mapped from ``carrSoln``/``diffSoln``, ``numSV``, the NED velocity and ``sAcc``.

    Raises
    ------
    DataError
        No ``NAV-PVT`` message with a valid 3-D fix; two messages of one epoch.
    """
    from pyubx2 import UBXReader

    path = Path(path)
    rows = []
    for _, msg in UBXReader(io.BytesIO(read_bytes(path)), protfilter=2, quitonerror=0):
        if msg is None or msg.identity != "NAV-PVT" or not (msg.gnssFixOk and msg.fixType in (3, 4) and msg.validDate and msg.validTime):
            continue
        utc = dt.datetime(msg.year, msg.month, msg.day, msg.hour, msg.min, msg.second) + dt.timedelta(microseconds=msg.nano / 1000.0)
        approx = gpst_from_utc(utc)
        week = np.round((approx - GPS_EPOCH_UNIX_S - msg.iTOW * 1e-3) / _WEEK_S)
        q = 1 if msg.carrSoln == 2 else 2 if msg.carrSoln == 1 else 4 if msg.diffSoln else 5
        rows.append((GPS_EPOCH_UNIX_S + week * _WEEK_S + msg.iTOW * 1e-3, msg.lat, msg.lon, msg.height * 1e-3, msg.hAcc * 1e-3, msg.vAcc * 1e-3,
                     q, msg.numSV, msg.velN * 1e-3, msg.velE * 1e-3, msg.velD * 1e-3, msg.sAcc * 1e-3))  # fmt: skip
    a = np.array(rows, dtype=float).reshape(-1, 12)
    sigma_n = a[:, [4, 4, 5]]
    return _records(path, a[:, 0], a[:, 1], a[:, 2], a[:, 3], sigma_n, a[:, 6], a[:, 7], a[:, 8:11], a[:, [11, 11, 11]], "NAV-PVT messages with a 3-D fix")


def read_nmea(path, sigma_n_m, date: dt.date | str | None = None) -> tuple[PositionFixes, RtkSolutionInfo]:
    """Read the ``GGA`` fixes of an NMEA log, with the velocity of ``RMC`` or ``VTG`` (module notes).

    Parameters
    ----------
    path : str or Path
        NMEA text log (``*.gz`` read as gzip); other sentences and binary messages are skipped.
    sigma_n_m : float or (3,) array_like
        One-sigma of the fixes per NED axis [m] (``GGA`` gives none).
    date : datetime.date or "YYYY-MM-DD", optional
        UTC date of the first ``GGA`` when no ``RMC`` gives it; later days follow from the
        time of day wrapping through midnight.

    Returns
    -------
    fixes : PositionFixes
        GPST [s], ECEF [m], ``sigma_n_m`` at every epoch.
    info : RtkSolutionInfo
        Q mapped from the GGA quality, the satellite count, the velocity (NaN without
        ``RMC``/``VTG``).

    Raises
    ------
    DataError
        No date (no ``RMC`` and none given), no valid ``GGA``, two ``GGA`` of one epoch, a
        sigma that is not finite and positive.
    """
    from pynmeagps import NMEAReader

    path = Path(path)
    sigma = np.asarray(sigma_n_m, dtype=float)
    if sigma.shape not in ((), (3,)) or not (np.isfinite(sigma).all() and (sigma > 0).all()):
        raise DataError(f"{path}: sigma_n_m: expected one or three sigmas > 0 [m] (GGA has none), got {sigma_n_m!r}")
    day = dt.date.fromisoformat(date) if isinstance(date, str) else date
    gga, vel = [], {}
    for _, msg in NMEAReader(io.BytesIO(read_bytes(path)), quitonerror=0):
        if msg is None:
            continue
        kind = msg.msgID
        if kind == "RMC" and msg.status == "A" and isinstance(msg.date, dt.date):
            day = day or msg.date
            vel[(msg.date, msg.time)] = (msg.spd, msg.cog)
        elif kind == "VTG" and gga and msg.sogk != "":
            vel[("last", gga[-1][0])] = (msg.sogn, msg.cogt)
        elif kind == "GGA" and msg.quality in _NMEA_Q and msg.lat != "" and msg.alt != "":
            gga.append((msg.time, msg.lat, msg.lon, float(msg.alt) + float(msg.sep or 0.0), _NMEA_Q[msg.quality], msg.numSV))
    if not gga:
        raise DataError(f"{path}: expected GGA sentences with a fix (quality 1, 2, 4 or 5), got none")
    if day is None:
        raise DataError(f"{path}: expected an RMC sentence with the date (or the date given), got none")
    t, speed_course, d = [], [], day
    for k, (tod, *_rest) in enumerate(gga):
        if k and tod < gga[k - 1][0]:
            d = d + dt.timedelta(days=1)  # through midnight
        t.append(gpst_from_utc(dt.datetime.combine(d, tod)))
        speed_course.append(vel.get((d, tod), vel.get(("last", tod), (np.nan, np.nan))))
    g = np.array([row[1:] for row in gga], dtype=float)
    sc = np.array([[np.nan if x == "" else float(x) for x in row] for row in speed_course])
    speed, course = sc[:, 0] * _KNOT_MPS, sc[:, 1] * DEG
    v_n = np.column_stack([speed * np.cos(course), speed * np.sin(course), np.where(np.isfinite(speed), 0.0, np.nan)])
    sigma_v = np.where(np.isfinite(v_n), np.array([np.nan, np.nan, NMEA_SIGMA_VD_MPS]), np.nan)
    sigma_n = np.broadcast_to(sigma, (len(t), 3))
    return _records(path, t, g[:, 0], g[:, 1], g[:, 2], sigma_n, g[:, 3], g[:, 4], v_n, sigma_v, "GGA sentences with a fix")
