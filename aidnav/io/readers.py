"""Readers for recordings users bring: RTKLIB solution files and plain IMU CSV logs.

Both readers return the records of :mod:`aidnav.records` in SI units and aidnav frames, and
reject a bad file with a :class:`aidnav.errors.DataError` naming the file, the line (1-based,
in the file) and the column.

Time
----
Times are GPS time (GPST) as seconds since 1970-01-01 on the GPS scale, i.e. the GPST
calendar date and time counted without leap seconds (RTKLIB's ``gtime_t``): GPS week ``w``
and time of week ``s`` give ``315964800 + 604800 w + s``. A float64 of about 1.75e9 s
resolves 0.24 us.

RTKLIB solution files (``.pos``)
--------------------------------
Whitespace-separated columns; lines starting with ``%`` are the header, the last of which
names the columns, e.g.::

    %  GPST            latitude(deg) longitude(deg) height(m) Q ns sdn(m) sde(m) sdu(m) sdne(m) sdeu(m) sdun(m) age(s) ratio vn(m/s) ve(m/s) vu(m/s) sdvn sdve sdvu sdvne sdveu sdvun
    %  GPST                  x-ecef(m)      y-ecef(m)      z-ecef(m)   Q  ns   sdx(m)   sdy(m)   sdz(m)  sdxy(m)  sdyz(m)  sdzx(m) age(s)  ratio vx(m/s) ...

The time column ``GPST`` spans two fields, ``yyyy/mm/dd hh:mm:ss.sss`` or ``week tow``.
Positions are geodetic latitude and longitude in degrees with the ellipsoidal height, or
ECEF ``x, y, z``; the velocity columns are optional. RTKLIB writes each covariance as a
signed square root, ``sdne = sign(c_ne) sqrt(|c_ne|)``; the covariance of each epoch is
rebuilt from the six numbers and rotated to NED (north, east, down).

Plain IMU CSV logs
------------------
A comma-separated table, ``#`` comment lines, one header line of column names (or none, with
the names given in the spec), one line per sample. :class:`ImuLogSpec` declares the time
column and its unit, the accelerometer and gyro columns and their units, and the rotation
from the sensor axes to the body axes (forward, right, down). A first or last line cut while
it was written is skipped and reported (:class:`ImuLogInfo`); any other bad line is an error.

The sample times come from, in this order of preference:

* an RTKLIB time-tag file beside the log (``tag_file``, :func:`read_rtklib_tag`) and a counter
  column: the counter fitted by a straight line to the tags' write times;
* the tag file alone: each line's write time;
* a time column: ``time_origin_s + seconds_per_unit * column`` (the origin places a counter
  since power-up on the GPS time scale, any magnitude).

``time_offset_s`` (a latency) is added in each case. Any file ending in ``.gz`` is read as
gzip.
"""

from __future__ import annotations

import gzip
import re
import struct
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from aidnav import frames
from aidnav.errors import ConfigError, DataError, field_error
from aidnav.records import FrozenArrays, ImuSamples, PositionFixes
from aidnav.units import DEG, G0

__all__ = [
    "ACCEL_UNITS",
    "GPS_EPOCH_UNIX_S",
    "GYRO_UNITS",
    "ImuLogInfo",
    "ImuLogSpec",
    "RtkSolutionInfo",
    "TIME_UNITS",
    "array_columns",
    "read_bytes",
    "read_fix_arrays",
    "read_imu_arrays",
    "read_imu_log",
    "read_rtklib_pos",
    "read_rtklib_tag",
    "read_text",
    "tag_times",
]

GPS_EPOCH_UNIX_S = 315964800.0
"""1980-01-06 00:00:00 (the GPS epoch) in seconds since 1970 [s]."""
_WEEK_S = 604800.0

ACCEL_UNITS = {"g": G0, "m/s^2": 1.0}
"""Accelerometer units: factor to m/s^2 (``g`` is standard gravity)."""
GYRO_UNITS = {"deg/s": DEG, "rad/s": 1.0}
"""Gyro units: factor to rad/s."""
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9, "count": None}
"""Time-column units: factor to s; ``count`` takes ``ImuLogSpec.seconds_per_count``."""

_HEADER_UNITS = {
    "accel": {"g": "g", "mps2": "m/s^2", "ms2": "m/s^2", "m/s^2": "m/s^2", "m/s2": "m/s^2"},
    "gyro": {"dps": "deg/s", "degps": "deg/s", "deg/s": "deg/s", "radps": "rad/s", "rads": "rad/s", "rad/s": "rad/s"},
    "time": {"s": "s", "ms": "ms", "us": "us", "ns": "ns"},
}
"""Unit spellings recognised in column names (``acc_x_g``, ``gyro_z_dps``, ``t[ms]``, ``wz (rad/s)``)."""


def read_bytes(path: Path) -> bytes:
    """The content of a file, decompressed if its name ends in ``.gz``."""
    return gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()


def read_text(path: Path) -> str:
    """The text of a file (UTF-8, undecodable bytes replaced), decompressed if ``*.gz``."""
    return read_bytes(path).decode("utf-8", errors="replace")


# ----------------------------------------------------------------------------- RTKLIB .pos


@dataclass(frozen=True, eq=False)
class RtkSolutionInfo(FrozenArrays):
    """What a ``.pos`` file holds beyond the position fixes, at the same epochs.

    Attributes
    ----------
    t_s : (n,) GPST [s] since 1970, as the fixes
    quality : (n,) solution status Q (1 fix, 2 float, 3 SBAS, 4 DGPS, 5 single, 6 PPP)
    n_sat : (n,) number of satellites
    age_s : (n,) age of the differential corrections [s]
    ratio : (n,) ambiguity ratio-test value
    cov_n_m2 : (n, 3, 3) position covariance, NED [m^2]
    v_n_mps : (n, 3) velocity relative to the Earth, NED [m/s]; all NaN if the file has none
    sigma_v_n_mps : (n, 3) its one-sigma per NED axis [m/s]; all NaN if the file has none
    """

    t_s: np.ndarray
    quality: np.ndarray
    n_sat: np.ndarray
    age_s: np.ndarray
    ratio: np.ndarray
    cov_n_m2: np.ndarray
    v_n_mps: np.ndarray
    sigma_v_n_mps: np.ndarray

    @property
    def has_velocity(self) -> bool:
        return bool(np.isfinite(self.v_n_mps).all()) and len(self.t_s) > 0

    def take(self, sel) -> RtkSolutionInfo:
        """The same record at the epochs ``sel`` (indices, a slice or a boolean mask)."""
        return RtkSolutionInfo(**{f.name: getattr(self, f.name)[sel] for f in fields(self)})


_POS_TIME_SYSTEMS = ("GPST", "UTC", "JST")
_POS_LAYOUTS = {
    "llh": (("latitude", "deg"), ("longitude", "deg"), ("height", "m")),
    "xyz": (("x-ecef", "m"), ("y-ecef", "m"), ("z-ecef", "m")),
}
_POS_SIGMAS = {"llh": ("sdn", "sde", "sdu", "sdne", "sdeu", "sdun"), "xyz": ("sdx", "sdy", "sdz", "sdxy", "sdyz", "sdzx")}
_POS_VELOCITY = {"llh": ("vn", "ve", "vu"), "xyz": ("vx", "vy", "vz")}
_POS_VELOCITY_SIGMAS = {"llh": ("sdvn", "sdve", "sdvu", "sdvne", "sdveu", "sdvun"), "xyz": ("sdvx", "sdvy", "sdvz", "sdvxy", "sdvyz", "sdvzx")}
_POS_DATUM = re.compile(r"lat/lon/height=(\w+)/(\w+)")
_NAME_UNIT = re.compile(r"^([^()]+?)(?:\((.*)\))?$")


def _pos_header(path: Path) -> tuple[list[str], list[str | None], int, list[str]]:
    """Column names and units (the time label first), the 0-based header line index and the other ``%`` lines."""
    names: list[str] | None = None
    units: list[str | None] = []
    header_line = -1
    comments: list[str] = []
    for i, line in enumerate(read_text(path).splitlines()):
        if not line.startswith("%"):
            if line.strip():
                break
            continue
        tokens = line[1:].split()
        if tokens and tokens[0] in _POS_TIME_SYSTEMS:
            parsed = [_NAME_UNIT.match(t) for t in tokens]
            names = [m.group(1) if m else t for m, t in zip(parsed, tokens)]
            units = [m.group(2) if m else None for m in parsed]
            header_line = i
        else:
            comments.append(line[1:].strip())
    if names is None:
        raise DataError(f"{path}: expected a '%  GPST  latitude(deg) ...' column header line (RTKLIB .pos), got none")
    return names, units, header_line, comments


def _signed_square(sd: np.ndarray) -> np.ndarray:
    """Covariance from RTKLIB's signed square root ``sign(c) sqrt(|c|)``."""
    return np.sign(sd) * sd * sd


def _covariance(six: np.ndarray) -> np.ndarray:
    """(n, 3, 3) covariance from the columns (s11, s22, s33, s12, s23, s31) in RTKLIB's signed-root form."""
    c = _signed_square(six)
    P = np.empty((len(c), 3, 3))
    P[:, 0, 0], P[:, 1, 1], P[:, 2, 2] = c[:, 0], c[:, 1], c[:, 2]
    P[:, 0, 1] = P[:, 1, 0] = c[:, 3]
    P[:, 1, 2] = P[:, 2, 1] = c[:, 4]
    P[:, 2, 0] = P[:, 0, 2] = c[:, 5]
    return P


_NEU_TO_NED = np.diag([1.0, 1.0, -1.0])


def read_rtklib_pos(path, quality: tuple[int, ...] | None = (1,)) -> tuple[PositionFixes, RtkSolutionInfo]:
    """Read an RTKLIB solution file (``.pos``) as position fixes.

    Parameters
    ----------
    path : str or Path
        The ``.pos`` file (GPST time, ``yyyy/mm/dd hh:mm:ss`` or ``week tow``; positions as
        latitude/longitude/height in degrees and metres or as ECEF x/y/z).
    quality : tuple of int, optional
        Solution statuses Q to keep (default: fixed solutions only); None keeps all.

    Returns
    -------
    fixes : PositionFixes
        ``t_s`` GPST seconds since 1970, ``r_e`` ECEF [m], ``sigma_n_m`` the one-sigma
        per NED axis (the diagonal of the rotated covariance; ``sdu`` is the down sigma).
    info : RtkSolutionInfo
        Q, satellite count, age, ratio, full NED covariance and (when present) the NED
        velocity and its sigmas, at the epochs of ``fixes``.

    Raises
    ------
    DataError
        No column header; a time system other than GPST; positions in degree-minute-second
        or heights that are not ellipsoidal; a missing column; a line with a wrong field
        count, a field that is no number, or a NaN; time not strictly increasing; no epoch
        of the requested quality. The message names the file, the line and the column.
    """
    path = Path(path)
    names, units, header_line, comments = _pos_header(path)
    where = f"{path}: line {header_line + 1}"
    if names[0] != "GPST":
        raise DataError(f"{where}, column {names[0]}: expected GPST time (RTKLIB 'time system = gpst'), got {names[0]}")
    for c in comments:  # RTKLIB: "(lat/lon/height=WGS84/ellipsoidal,Q=1:fix,...)"
        m = _POS_DATUM.search(c)
        if m and (m.group(1) != "WGS84" or m.group(2) != "ellipsoidal"):
            raise DataError(f"{where}: expected WGS84 ellipsoidal heights (lat/lon/height=WGS84/ellipsoidal), got {m.group(1)}/{m.group(2)}")
    layout = next((k for k, cols in _POS_LAYOUTS.items() if cols[0][0] in names), None)
    if layout is None:
        raise DataError(f"{where}: expected position columns latitude/longitude/height or x-ecef/y-ecef/z-ecef, got columns {names}")
    required = [c for c, _ in _POS_LAYOUTS[layout]] + ["Q", "ns", *_POS_SIGMAS[layout], "age", "ratio"]
    for col in required:
        if col not in names:
            raise DataError(f"{where}: expected a column {col!r} ({layout} layout), got columns {names}")
    for col, unit in _POS_LAYOUTS[layout]:
        if units[names.index(col)] != unit:
            raise DataError(f"{where}, column {col}: expected unit ({unit}), got ({units[names.index(col)]})")
    has_velocity = _POS_VELOCITY[layout][0] in names
    if has_velocity:
        for col in _POS_VELOCITY[layout] + _POS_VELOCITY_SIGMAS[layout]:
            if col not in names:
                raise DataError(f"{where}: expected a column {col!r} with the velocities, got columns {names}")

    # the time label spans two fields: column j of the header is field j + 1 of a line (j >= 1)
    n_fields = len(names) + 1
    time_text: list[str] = []
    rows: list[list[float]] = []
    lines: list[int] = []
    field_names = ["GPST date/week", "GPST time/tow", *names[1:]]
    for i, line in enumerate(read_text(path).splitlines()):
        if i <= header_line or line.startswith("%") or not line.strip():
            continue
        tokens = line.split()
        if len(tokens) != n_fields:
            raise DataError(f"{path}: line {i + 1}: expected {n_fields} fields (GPST in two, then {', '.join(names[1:])}), got {len(tokens)}")
        try:
            values = [float(t) for t in tokens[2:]]
        except ValueError:
            bad = next(k for k, t in enumerate(tokens[2:]) if not _is_number(t))
            raise DataError(f"{path}: line {i + 1}, column {names[bad + 1]}: expected a number, got {tokens[bad + 2]!r}") from None
        time_text.append(f"{tokens[0]} {tokens[1]}")
        rows.append(values)
        lines.append(i + 1)
    if not rows:
        raise DataError(f"{path}: expected solution lines after the header (line {header_line + 1}), got none")
    data = np.array(rows)
    line_no = np.array(lines)
    col = {name: k - 1 for k, name in enumerate(names) if k >= 1}
    t_s = _gpst_seconds(path, time_text, line_no, field_names)

    used = required + (list(_POS_VELOCITY[layout] + _POS_VELOCITY_SIGMAS[layout]) if has_velocity else [])
    sub = data[:, [col[c] for c in used]]
    bad = ~np.isfinite(sub)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DataError(f"{path}: line {line_no[r]}, column {used[c]}: expected a finite number, got {float(sub[r, c])!r}")
    _check_increasing(path, t_s, line_no, "GPST")

    q = data[:, col["Q"]].astype(int)
    keep = np.ones(len(q), bool) if quality is None else np.isin(q, np.asarray(quality, dtype=int))
    if not keep.any():
        raise DataError(f"{path}: Q: expected at least one epoch with Q in {tuple(quality)}, got statuses {sorted(set(q.tolist()))}")
    data, t_s = data[keep], t_s[keep]

    c3 = [col[c] for c, _ in _POS_LAYOUTS[layout]]
    if layout == "llh":
        lat, lon = data[:, c3[0]] * DEG, data[:, c3[1]] * DEG
        r_e = frames.geodetic_to_ecef(lat, lon, data[:, c3[2]])
        cov_n = _NEU_TO_NED @ _covariance(data[:, [col[c] for c in _POS_SIGMAS[layout]]]) @ _NEU_TO_NED
    else:
        r_e = data[:, c3]
        C_ne = np.swapaxes(frames.C_en_at(r_e), 1, 2)
        cov_n = C_ne @ _covariance(data[:, [col[c] for c in _POS_SIGMAS[layout]]]) @ np.swapaxes(C_ne, 1, 2)
    sigma_n = np.sqrt(np.maximum(np.einsum("nii->ni", cov_n), 0.0))

    nan3 = np.full((len(t_s), 3), np.nan)
    v_n, sigma_v = nan3, nan3
    if has_velocity:
        v = data[:, [col[c] for c in _POS_VELOCITY[layout]]]
        P_v = _covariance(data[:, [col[c] for c in _POS_VELOCITY_SIGMAS[layout]]])
        if layout == "llh":
            v_n, P_vn = v @ _NEU_TO_NED, _NEU_TO_NED @ P_v @ _NEU_TO_NED
        else:
            v_n, P_vn = np.einsum("nij,nj->ni", C_ne, v), C_ne @ P_v @ np.swapaxes(C_ne, 1, 2)
        sigma_v = np.sqrt(np.maximum(np.einsum("nii->ni", P_vn), 0.0))

    fixes = PositionFixes(t_s=t_s, r_e=r_e, sigma_n_m=sigma_n)
    info = RtkSolutionInfo(
        t_s=t_s,
        quality=data[:, col["Q"]],
        n_sat=data[:, col["ns"]],
        age_s=data[:, col["age"]],
        ratio=data[:, col["ratio"]],
        cov_n_m2=cov_n,
        v_n_mps=v_n,
        sigma_v_n_mps=sigma_v,
    )
    return fixes, info


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _gpst_seconds(path: Path, time_text: list[str], line_no: np.ndarray, field_names: list[str]) -> np.ndarray:
    """GPST seconds since 1970 from ``yyyy/mm/dd hh:mm:ss.sss`` or ``week tow`` fields."""
    first = time_text[0].split()[0]
    if "/" in first:
        iso = [t.replace("/", "-").replace(" ", "T") for t in time_text]
        try:
            stamps = np.array(iso, dtype="datetime64[ns]")
        except ValueError:
            for k, s in enumerate(iso):
                try:
                    np.datetime64(s, "ns")
                except ValueError:
                    raise DataError(f"{path}: line {line_no[k]}, column GPST: expected yyyy/mm/dd hh:mm:ss.sss, got {time_text[k]!r}") from None
            raise
        ns = stamps.astype(np.int64)
        return (ns // 1_000_000_000).astype(float) + (ns % 1_000_000_000) * 1e-9
    week_tow = []
    for k, t in enumerate(time_text):
        w, s = t.split()
        if not (w.isdigit() and _is_number(s)):
            raise DataError(f"{path}: line {line_no[k]}, column GPST: expected a GPS week and time of week, got {t!r}")
        week_tow.append((int(w), float(s)))
    wt = np.array(week_tow)
    return GPS_EPOCH_UNIX_S + _WEEK_S * wt[:, 0] + wt[:, 1]


def _check_increasing(path: Path, t_s: np.ndarray, line_no: np.ndarray, column: str) -> None:
    if len(t_s) >= 2 and (np.diff(t_s) <= 0).any():
        r = int(np.argmax(np.diff(t_s) <= 0)) + 1
        raise DataError(f"{path}: line {line_no[r]}, column {column}: expected time > {float(t_s[r - 1])!r} (strictly increasing), got {float(t_s[r])!r}")


# ----------------------------------------------------------------------------- IMU CSV logs


@dataclass(frozen=True)
class ImuLogSpec:
    """How to read a plain IMU CSV log (built from a scenario's data table).

    Attributes
    ----------
    time_column : str or None
        Column of the sample times (or of a sample counter); None only with ``tag_file`` (the
        times are then the tags' write times of the lines).
    accel_columns : (str, str, str)
        Specific-force columns along the sensor x, y, z axes.
    gyro_columns : (str, str, str)
        Angular-rate columns along the sensor x, y, z axes.
    accel_unit : {"g", "m/s^2"}
        ``g`` is standard gravity, 9.80665 m/s^2.
    gyro_unit : {"deg/s", "rad/s"}
    time_unit : {"s", "ms", "us", "ns", "count"}
        Unit of ``time_column``; ``count`` is a counter of ``seconds_per_count`` ticks.
    seconds_per_count : float, optional
        Tick of a counter time column [s] (required with ``time_unit = "count"``).
    time_origin_s : float
        Time of a zero in the time column [s], any magnitude (the GPST of a counter's zero);
        not with ``tag_file``, whose start is the origin.
    time_offset_s : float
        Added to the times [s]: a logging latency, ``t_true = t_tag + time_offset_s``.
    tag_file : str or Path, optional
        An RTKLIB time-tag file of the log (:func:`read_rtklib_tag`). With a time column the
        column is fitted to the tags' write times by a straight line ``t = a + b * column``
        (the sensor's ticks on the GPS time scale, the clock's rate error included); without
        one each line gets its write time.
    sensor_to_body_rpy_deg : (float, float, float)
        Roll, pitch, yaw [deg] that turn the sensor axes into the body axes (forward, right,
        down), applied like attitude angles (yaw about z, pitch about the new y, roll about
        the new x): ``C_sb = C_nb_from_euler(roll, pitch, yaw)`` and ``f_b = C_sb^T f_s``.
        This is the convention of Groves' ``Euler_to_CTM`` used by RTKLIB-explorer's
        GNSS_IMU (``(180, -6.79, 185.35)`` for its drive_0708 car).
    column_names : tuple of str, optional
        Names of the columns of a file without a header line; None: the first line that is
        not a ``#`` comment is the header.
    max_gap_factor : float
        A time step longer than this many mean steps is rejected as a gap.

    Raises
    ------
    ConfigError
        Unknown unit, missing counter tick, wrong number of columns or angles, or a
        non-positive gap factor.
    """

    time_column: str | None
    accel_columns: tuple[str, str, str]
    gyro_columns: tuple[str, str, str]
    accel_unit: str = "m/s^2"
    gyro_unit: str = "rad/s"
    time_unit: str = "s"
    seconds_per_count: float | None = None
    time_origin_s: float = 0.0
    time_offset_s: float = 0.0
    tag_file: str | Path | None = None
    sensor_to_body_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    column_names: tuple[str, ...] | None = None
    max_gap_factor: float = 5.0

    def __post_init__(self):
        for f in fields(self):  # TOML arrays arrive as lists
            if isinstance(getattr(self, f.name), list):
                object.__setattr__(self, f.name, tuple(getattr(self, f.name)))
        for name in ("accel_columns", "gyro_columns"):
            v = getattr(self, name)
            if not (isinstance(v, tuple) and len(v) == 3 and all(isinstance(c, str) and c for c in v)):
                raise field_error(name, "three column names (x, y, z)", v)
        if self.time_column is None and self.tag_file is None:
            raise field_error("time_column", "a column name (or a tag_file)", self.time_column)
        if self.time_column is not None and not (isinstance(self.time_column, str) and self.time_column):
            raise field_error("time_column", "a column name", self.time_column)
        if self.tag_file is not None and self.time_origin_s != 0.0:
            raise field_error("time_origin_s", "0 with a tag_file (the tags give the origin)", self.time_origin_s)
        for name, table in (("accel_unit", ACCEL_UNITS), ("gyro_unit", GYRO_UNITS), ("time_unit", TIME_UNITS)):
            if getattr(self, name) not in table:
                raise field_error(name, f"one of {list(table)}", getattr(self, name))
        if self.time_unit == "count":
            if self.seconds_per_count is None or not self.seconds_per_count > 0:
                raise field_error("seconds_per_count", "a counter tick > 0 [s] (time_unit = 'count')", self.seconds_per_count)
        elif self.seconds_per_count is not None:
            raise field_error("seconds_per_count", f"none unless time_unit = 'count' (time_unit = {self.time_unit!r})", self.seconds_per_count)
        rpy = self.sensor_to_body_rpy_deg
        if not (isinstance(rpy, tuple) and len(rpy) == 3 and np.isfinite(np.asarray(rpy, dtype=float)).all()):
            raise field_error("sensor_to_body_rpy_deg", "three finite angles (roll, pitch, yaw) [deg]", rpy)
        if self.column_names is not None:
            missing = [c for c in (self.time_column, *self.accel_columns, *self.gyro_columns) if c is not None and c not in self.column_names]
            if missing:
                raise field_error("column_names", f"names including {missing[0]!r}", self.column_names)
        if not (np.isfinite(self.max_gap_factor) and self.max_gap_factor > 1.0):
            raise field_error("max_gap_factor", "> 1 (median time steps)", self.max_gap_factor)
        for name in ("time_offset_s", "time_origin_s"):
            if not np.isfinite(getattr(self, name)):
                raise field_error(name, "a finite number [s]", getattr(self, name))

    @property
    def C_sb(self) -> np.ndarray:
        """(3, 3) rotation from body to sensor coordinates, ``f_s = C_sb f_b``."""
        r, p, y = np.asarray(self.sensor_to_body_rpy_deg, dtype=float) * DEG
        return frames.C_nb_from_euler(r, p, y)[0]

    @property
    def seconds_per_unit(self) -> float:
        """Factor from the time column to seconds."""
        return self.seconds_per_count if self.time_unit == "count" else TIME_UNITS[self.time_unit]

    @property
    def tag_path(self) -> Path | None:
        return None if self.tag_file is None else Path(self.tag_file)


def _header_unit(name: str, quantity: str) -> str | None:
    """The unit a column name declares (``acc_x_g``, ``t[ms]``, ``wz (rad/s)``), if recognised."""
    known = _HEADER_UNITS[quantity]
    m = re.search(r"[\[(]\s*([^\])]+?)\s*[\])]\s*$", name)
    if m:
        return known.get(m.group(1).lower(), m.group(1))
    suffix = name.rsplit("_", 1)[-1].lower() if "_" in name else None
    return known.get(suffix) if suffix else None


@dataclass(frozen=True)
class ImuLogInfo:
    """What :func:`read_imu_log` found beyond the samples.

    Attributes
    ----------
    skipped_lines : tuple of int
        1-based file lines dropped as partial (a first or last data line with a wrong field
        count or a field that is no number: a log cut while a line was written).
    mean_rate_hz : float
        ``(n - 1) / (t_last - t_first)`` [Hz].
    time_source : {"column", "tags", "column fitted to tags"}
        Where the sample times come from.
    tag_residual_s : float
        With a tag file and a time column: RMS of the tag write times about the fitted line
        ``t = a + b * column`` [s] (NaN otherwise).
    """

    skipped_lines: tuple[int, ...]
    mean_rate_hz: float
    time_source: str
    tag_residual_s: float = float("nan")


def _data_lines(path: Path, spec: ImuLogSpec) -> tuple[list[str], list[str], int, np.ndarray]:
    """Header, the text of the data lines, the 0-based header index (-1: none) and each data
    line's 0-based index in the file."""
    lines = read_text(path).split("\n")
    body = [i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    if spec.column_names is None:
        if not body:
            raise DataError(f"{path}: expected a header line of column names, got none")
        header_line, body = body[0], body[1:]
        header = [c.strip() for c in lines[header_line].split(",")]
    else:
        header, header_line = list(spec.column_names), -1
    return header, [lines[i] for i in body], header_line, np.asarray(body, dtype=np.int64)


def _bad_line(text: str, header: list[str]) -> str | None:
    """Why a data line cannot be read (``: wrong field count`` or ``, column X: no number``), or None."""
    fields = text.split(",")
    if len(fields) != len(header):
        return f": expected {len(header)} fields ({', '.join(header)}), got {len(fields)}"
    for name, field in zip(header, fields):
        if not _is_number(field.strip()):
            return f", column {name}: expected a number, got {field.strip()!r}"
    return None


def read_imu_log(path, spec: ImuLogSpec) -> tuple[ImuSamples, ImuLogInfo]:
    """Read a plain IMU CSV log into body-frame SI samples.

    Parameters
    ----------
    path : str or Path
        Comma-separated file (``*.gz`` read as gzip), ``#`` comments; a header line unless
        ``spec.column_names``.
    spec : ImuLogSpec
        Columns, units, time base and the sensor-to-body rotation.

    Returns
    -------
    imu : ImuSamples
        ``t_s`` [s] (module notes: a time column, a counter anchored at ``time_origin_s``, or
        RTKLIB time tags), plus ``time_offset_s``; ``f_b`` [m/s^2] and ``omega_ib_b`` [rad/s]
        rotated into the body axes.
    info : ImuLogInfo
        Skipped partial lines, the mean rate, the time source.

    Raises
    ------
    DataError
        A declared column missing; a column whose name declares another unit than the spec
        (``acc_x_g`` read as m/s^2); a line (other than a partial first or last one) with a
        wrong field count or a field that is no number; a NaN or infinity; time not strictly
        increasing; a gap of more than ``max_gap_factor`` mean steps; tags that do not cover
        the log. The message names the file, the line and the column.
    """
    path = Path(path)
    if not isinstance(spec, ImuLogSpec):
        raise ConfigError(f"spec: expected an ImuLogSpec, got {type(spec).__name__}")
    header, text, header_line, line_index = _data_lines(path, spec)
    where = f"{path}: line {header_line + 1}" if spec.column_names is None else f"{path}: spec.column_names"
    roles = [("time", spec.time_column, spec.time_unit)] if spec.time_column is not None else []
    roles += [("accel", c, spec.accel_unit) for c in spec.accel_columns]
    roles += [("gyro", c, spec.gyro_unit) for c in spec.gyro_columns]
    for quantity, name, unit in roles:
        if name not in header:
            raise DataError(f"{where}: expected a column {name!r} ({quantity}), got columns {header}")
        declared = _header_unit(name, quantity)
        if declared is not None and declared != unit and not (quantity == "time" and unit == "count"):
            raise DataError(f"{where}, column {name}: expected unit {unit!r} (the spec), got a column name declaring {declared!r}")
    skipped = []
    for end in (0, -1):  # a log cut while a line was written
        if text and _bad_line(text[end], header) is not None:
            skipped.append(int(line_index[end]) + 1)
            text, line_index = (text[1:], line_index[1:]) if end == 0 else (text[:-1], line_index[:-1])
    if len(text) < 2:
        raise DataError(f"{path}: expected at least 2 samples after line {header_line + 1}, got {len(text)}")
    try:
        raw = np.loadtxt(text, delimiter=",", ndmin=2)
    except ValueError:
        raw = None
    if raw is None or raw.shape[1] != len(header):
        k = next(k for k, line in enumerate(text) if _bad_line(line, header) is not None)
        raise DataError(f"{path}: line {line_index[k] + 1}{_bad_line(text[k], header)}")
    names = [name for _, name, _ in roles]
    data = raw[:, [header.index(name) for name in names]]
    return _imu_from_columns(path, spec, data, names, line_index + 1, "line", tuple(skipped))


def _imu_from_columns(path: Path, spec: ImuLogSpec, data: np.ndarray, names: list[str], rows: np.ndarray, row_word: str, skipped=()) -> tuple[ImuSamples, ImuLogInfo]:
    """Samples from the (n, 6 or 7) columns of a log (time first, unless tags give it): units,
    time base, clock checks, rotation to the body axes. ``rows`` are the file's line numbers (or
    the arrays' row indices) for the messages."""
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DataError(f"{path}: {row_word} {rows[r]}, column {names[c]}: expected a finite number, got {float(data[r, c])!r}")
    if len(data) < 2:
        raise DataError(f"{path}: expected at least 2 samples, got {len(data)}")
    t_col = data[:, 0] * spec.seconds_per_unit if spec.time_column is not None else None
    residual = float("nan")
    if spec.tag_file is not None:
        t_write = tag_times(spec.tag_path, path, rows - 1)
        if t_col is None:
            t_s, source = t_write + spec.time_offset_s, "tags"
        else:  # the sensor's own ticks, put on the tags' time scale by a straight line
            x = t_col - t_col[0]
            A = np.column_stack([np.ones_like(x), x])
            coef, *_ = np.linalg.lstsq(A, t_write - t_write[0], rcond=None)
            resid = t_write - t_write[0] - A @ coef
            residual = float(np.sqrt(np.mean(resid**2)))
            t_s, source = t_write[0] + coef[0] + coef[1] * x + spec.time_offset_s, "column fitted to tags"
    else:
        t_s, source = spec.time_origin_s + spec.time_offset_s + t_col, "column"
    time_name = spec.time_column or "tags"
    dt = np.diff(t_s)
    if (dt <= 0).any():
        r = int(np.argmax(dt <= 0)) + 1
        raise DataError(
            f"{path}: {row_word} {rows[r]}, column {time_name}: "
            f"expected time > {float(t_s[r - 1])!r} s (strictly increasing), got {float(t_s[r])!r} s"
        )
    mean_step = float(t_s[-1] - t_s[0]) / (len(t_s) - 1)
    limit = spec.max_gap_factor * mean_step
    if (dt > limit).any():
        r = int(np.argmax(dt > limit)) + 1
        raise DataError(
            f"{path}: {row_word} {rows[r]}, column {time_name}: "
            f"expected a step <= {limit!r} s ({spec.max_gap_factor} mean steps), got a gap of {float(dt[r - 1])!r} s"
        )
    C_sb = spec.C_sb
    j = 1 if spec.time_column is not None else 0
    f_s = data[:, j : j + 3] * ACCEL_UNITS[spec.accel_unit]
    omega_s = data[:, j + 3 : j + 6] * GYRO_UNITS[spec.gyro_unit]
    # f_b = C_sb^T f_s, row by row: f_b_row = f_s_row @ C_sb
    info = ImuLogInfo(tuple(skipped), 1.0 / mean_step, source, residual)
    return ImuSamples(t_s=t_s, f_b=f_s @ C_sb, omega_ib_b=omega_s @ C_sb), info


_COLUMN_OF = re.compile(r"^(.+)\[(\d+)\]$")


def array_columns(path, names, column_names=None) -> np.ndarray:
    """Columns of NumPy or HDF5 arrays, chosen by name, as an (n, len(names)) float array.

    Parameters
    ----------
    path : str or Path
        ``*.npz`` (arrays by key), ``*.h5`` / ``*.hdf5`` (datasets by path, ``"imu/accel"``) or
        ``*.npy`` (one 2-D array whose columns ``column_names`` names).
    names : sequence of str
        A 1-D array's name, or ``"name[k]"`` for column ``k`` of a 2-D array.
    column_names : sequence of str, optional
        The columns of a ``*.npy`` array.

    Raises
    ------
    DataError
        An unknown suffix or name, a column out of range, arrays of different lengths.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        a = np.load(path, allow_pickle=False)
        if a.ndim != 2 or column_names is None or a.shape[1] != len(column_names):
            raise DataError(f"{path}: expected a 2-D array with the {0 if column_names is None else len(column_names)} columns of column_names, got shape {a.shape}")
        arrays = {n: a[:, k] for k, n in enumerate(column_names)}
        get = arrays.get
    elif suffix == ".npz":
        z = np.load(path, allow_pickle=False)
        arrays = {k: z[k] for k in z.files}
        get = arrays.get
    elif suffix in (".h5", ".hdf5"):
        import h5py

        fh = h5py.File(path, "r")
        arrays = fh

        def get(key):
            return np.asarray(fh[key]) if key in fh and isinstance(fh[key], h5py.Dataset) else None
    else:
        raise DataError(f"{path}: expected a .npy, .npz, .h5 or .hdf5 file, got {suffix!r}")
    try:
        cols = []
        for name in names:
            m = _COLUMN_OF.match(name)
            a = get(m.group(1) if m else name)
            if a is None:
                raise DataError(f"{path}: expected an array {(m.group(1) if m else name)!r}, got {sorted(arrays.keys()) if hasattr(arrays, 'keys') else []}")
            a = np.asarray(a, dtype=float)
            if m:
                k = int(m.group(2))
                if a.ndim != 2 or k >= a.shape[1]:
                    raise DataError(f"{path}: {name}: expected a 2-D array with a column {k}, got shape {a.shape}")
                a = a[:, k]
            elif a.ndim != 1:
                raise DataError(f"{path}: {name}: expected a 1-D array (or name[k] for a column), got shape {a.shape}")
            cols.append(a)
    finally:
        if suffix in (".h5", ".hdf5"):
            fh.close()
    n = {len(c) for c in cols}
    if len(n) != 1:
        raise DataError(f"{path}: expected arrays of one length, got lengths {dict(zip(names, map(len, cols)))}")
    return np.column_stack(cols)


def read_imu_arrays(path, spec: ImuLogSpec) -> tuple[ImuSamples, ImuLogInfo]:
    """Read IMU samples from NumPy or HDF5 arrays (:func:`array_columns`) with the columns,
    units, time base and axes of ``spec`` (as :func:`read_imu_log`; no tag file)."""
    path = Path(path)
    if spec.tag_file is not None:
        raise ConfigError("tag_file: expected none with arrays (a tag file times the lines of a text log)")
    names = ([spec.time_column] if spec.time_column is not None else []) + list(spec.accel_columns) + list(spec.gyro_columns)
    data = array_columns(path, names, spec.column_names)
    return _imu_from_columns(path, spec, data, names, np.arange(len(data)), "row")


@dataclass(frozen=True, eq=False)
class TrackArrays:
    """A track read from arrays (:func:`read_track_arrays`).

    Attributes
    ----------
    t_s : (n,) epochs [s], increasing
    r_e : (n, 3) positions [m], ECEF
    columns : dict of str to (n, 3) ndarray
        The other triples asked for, by the name they were asked under (None when not asked).
    """

    t_s: np.ndarray
    r_e: np.ndarray
    columns: dict


def read_track_arrays(path, time_column: str, position_columns, position_frame: str, **triples) -> TrackArrays:
    """A track from NumPy or HDF5 arrays chosen by name (:func:`array_columns`).

    Parameters
    ----------
    path : str or Path
    time_column : str
        GPST seconds since 1970 (or the time scale of the IMU) [s].
    position_columns : (str, str, str)
        Latitude, longitude [deg] and ellipsoidal height [m] (``position_frame = "llh-deg"``) or
        ECEF x, y, z [m] (``"ecef-m"``).
    position_frame : {"llh-deg", "ecef-m"}
    **triples : (str, str, str) or None
        Further columns read by three, returned under their keyword (sigmas, velocities,
        angles; their units are the caller's).

    Raises
    ------
    DataError
        What :func:`array_columns` rejects; a non-finite value; time not increasing.
    ConfigError
        An unknown frame.
    """
    path = Path(path)
    if position_frame not in ("llh-deg", "ecef-m"):
        raise field_error("position_frame", "one of ['llh-deg', 'ecef-m']", position_frame)
    given = {key: list(cols) for key, cols in triples.items() if cols is not None}
    names = [time_column, *position_columns, *(c for cols in given.values() for c in cols)]
    a = array_columns(path, names)
    bad = ~np.isfinite(a)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DataError(f"{path}: row {r}, column {names[c]}: expected a finite number, got {float(a[r, c])!r}")
    _check_increasing(path, a[:, 0], np.arange(len(a)), time_column)
    r_e = frames.geodetic_to_ecef(a[:, 1] * DEG, a[:, 2] * DEG, a[:, 3]) if position_frame == "llh-deg" else a[:, 1:4]
    columns = dict.fromkeys(triples)
    for j, key in enumerate(given):
        columns[key] = a[:, 4 + 3 * j : 7 + 3 * j]
    return TrackArrays(a[:, 0], r_e, columns)


def read_fix_arrays(path, time_column: str, position_columns, position_frame: str, sigma_columns=None, sigma_m=None) -> PositionFixes:
    """Position fixes from NumPy or HDF5 arrays chosen by name (:func:`read_track_arrays`).

    Parameters
    ----------
    path, time_column, position_columns, position_frame
        As :func:`read_track_arrays`.
    sigma_columns : (str, str, str), optional
        One-sigma north, east, down [m] per fix.
    sigma_m : float or (3,), optional
        One sigma for every fix [m] (without ``sigma_columns``).

    Raises
    ------
    DataError
        What :func:`read_track_arrays` rejects; no sigmas.
    """
    if sigma_columns is None and sigma_m is None:
        raise DataError(f"{path}: expected sigma_columns or sigma_m (one-sigma of the fixes [m]), got neither")
    track = read_track_arrays(path, time_column, position_columns, position_frame, sigma=sigma_columns)
    sigma = track.columns["sigma"]
    if sigma is None:
        sigma = np.broadcast_to(np.asarray(sigma_m, dtype=float), (len(track.t_s), 3))
    return PositionFixes(t_s=track.t_s, r_e=track.r_e, sigma_n_m=sigma)


# ----------------------------------------------------------------------------- RTKLIB time tags

_TAG_HEADER = 60
_TAG_START = struct.Struct("<IId")  # tick_f, time_time, time_sec


def read_rtklib_tag(path) -> tuple[float, np.ndarray, np.ndarray]:
    """Read an RTKLIB time-tag file (``.tag``, written beside a log by ``str2str -t``).

    Layout: a 60-byte ASCII header (``TIMETAG RTKLIB ...``), ``uint32 tick_f``, ``uint32
    time_time``, ``float64 time_sec`` (the start, GPST seconds since 1970 on the GPS scale,
    ``time_time + time_sec``), then records of ``uint32`` milliseconds since the start and
    ``uint32`` bytes of the log written by then (little-endian).

    Returns
    -------
    t0_s : float
        Start time [s] (GPST since 1970).
    elapsed_s : (m,) ndarray
        Time of each record since the start [s].
    byte_pos : (m,) ndarray
        Bytes of the log written at that time.

    Raises
    ------
    DataError
        No ``TIMETAG`` header, a truncated start, or no records.
    """
    path = Path(path)
    buf = read_bytes(path)
    if not buf.startswith(b"TIMETAG"):
        raise DataError(f"{path}: expected an RTKLIB time-tag file (header 'TIMETAG RTKLIB ...'), got {buf[:16]!r}")
    start = _TAG_HEADER + _TAG_START.size
    if len(buf) < start + 8:
        raise DataError(f"{path}: expected a start time and at least one record after the header, got {len(buf)} bytes")
    _, time_time, time_sec = _TAG_START.unpack_from(buf, _TAG_HEADER)
    n = (len(buf) - start) // 8
    rec = np.frombuffer(buf, dtype="<u4", count=2 * n, offset=start).reshape(n, 2).astype(float)
    return float(time_time) + float(time_sec), rec[:, 0] * 1e-3, rec[:, 1]


def tag_times(tag_path, log_path, line_index) -> np.ndarray:
    """Write time of each given line of a log from its RTKLIB time tags [s].

    A line counts as written when the tags' byte count passes its end; between records the
    time is interpolated linearly in bytes. A log stored with LF line ends whose tags count the
    CRLF original (the tags' last count exceeds the file by up to its number of lines) has one
    byte added per line before it.

    Parameters
    ----------
    tag_path, log_path : str or Path
        The ``.tag`` file and its log (either may be ``*.gz``).
    line_index : (n,) array_like of int
        0-based line numbers in the log.

    Raises
    ------
    DataError
        Tags that stop before the log or count more bytes than a CRLF copy of it would have,
        or lines outside the tagged span.
    """
    t0, elapsed, pos = read_rtklib_tag(tag_path)
    buf = np.frombuffer(read_bytes(Path(log_path)), dtype=np.uint8)
    ends = np.flatnonzero(buf == 10) + 1
    if len(buf) and buf[-1] != 10:
        ends = np.append(ends, len(buf))
    if pos[-1] > len(buf):
        if pos[-1] > len(buf) + len(ends):
            raise DataError(f"{tag_path}: expected byte counts up to the log's {len(buf)} bytes, got {int(pos[-1])}")
        ends = ends + np.arange(1, len(ends) + 1)
    k = np.asarray(line_index, dtype=np.int64)
    e = ends[k].astype(float)
    outside = (e < pos[0]) | (e > pos[-1])
    if outside.any():
        j = int(np.argmax(outside))
        raise DataError(f"{log_path}: line {k[j] + 1}: expected a line inside the tagged bytes [{int(pos[0])}, {int(pos[-1])}], ends at byte {int(e[j])}")
    return t0 + np.interp(e, pos, elapsed)
