"""Sensor and truth records as CSV files: writers, readers and the folder manifest.

File format (one file per record)
---------------------------------
UTF-8 text. Lines starting with ``#`` are comments; ``# @key=value`` comments are metadata
(``@kind`` always; a gradiometer file also carries ``@mounting``, ``@C_bm`` and ``@C_im`` as
nine row-major numbers). The first other line is the header of comma-separated column
names, each carrying its unit; then one line per sample. Numbers are written with
``%.17g``, so reading a file back gives the record bit for bit. All values are SI (the
gradient columns are in 1/s^2, not Eotvos, because an Eotvos conversion cannot round-trip
every double exactly).

============  ===============  =========================================================================
kind          file             columns
============  ===============  =========================================================================
truth         ``truth.csv``    ``t_s, x_e_m, y_e_m, z_e_m, vx_e_mps, vy_e_mps, vz_e_mps, qw_eb, qx_eb, qy_eb, qz_eb``
imu           ``imu.csv``      ``t_s, f_x_mps2, f_y_mps2, f_z_mps2, omega_x_radps, omega_y_radps, omega_z_radps``
gradiometer   ``gradiometer.csv``  ``t_s, G_xx_per_s2, G_xy_per_s2, ..., G_zz_per_s2`` (all nine, row major)
baro          ``baro.csv``     ``t_s, h_m``
fixes         ``fixes.csv``    ``t_s, x_e_m, y_e_m, z_e_m, sigma_n_m, sigma_e_m, sigma_d_m``
                               optionally ``vn_mps, ve_mps, vd_mps, sigma_vn_mps, sigma_ve_mps, sigma_vd_mps``
odometer      ``odometer.csv`` ``t_s, speed_mps``
============  ===============  =========================================================================

A fixes file may carry the receiver's velocities at the fixes (NED, with their sigmas): the
six columns of :data:`FIX_VELOCITY_COLUMNS` (CSV) or the datasets ``v_ned_mps`` and
``sigma_v_ned_mps`` (HDF5); :func:`read_fix_velocity` reads them (the ``gnss_velocity`` aid).

The truth attitude is the unit quaternion of ``C_eb`` (scalar first, Hamilton,
``v_e = q v_b q*``); reading rebuilds ``C_eb`` to machine precision (not bit for bit).
:func:`write_sensor_csvs` adds ``manifest.json`` and ``README.txt`` listing the files and
their columns. Every file is written to a temporary file in the target folder and moved
into place with :func:`os.replace`, so a reader never sees a half-written file.

HDF5 file (all records in one file)
-----------------------------------
:func:`write_sensor_hdf5` writes the same records into one HDF5 file: one group per kind
(``/truth``, ``/imu``, ``/gradiometer``, ``/baro``, ``/fixes``, ``/odometer``), one float64 dataset per
record array, time first, its unit in its name and in its ``unit`` attribute (with a
``description``); see :data:`HDF5_DATASETS`. The root carries ``format = "aidnav-sensor-hdf5"``
and ``version``; each group ``kind`` and ``rows``; the gradiometer group also ``mounting``,
``C_bm`` and ``C_im`` (3x3 arrays). The truth attitude is stored as the ``C_eb`` matrices,
so every record, truth included, reads back bit for bit. The file is built in memory and
written atomically like the CSV files. :func:`read_sensor_file` reads either format by the
file suffix (``.csv``, ``.h5``, ``.hdf5``).
"""

from __future__ import annotations

import io
from pathlib import Path

import h5py
import numpy as np
from scipy.spatial.transform import Rotation

from aidnav._version import __version__
from aidnav.errors import DataError
from aidnav.io.results import write_atomic, write_json_atomic, write_text_atomic
from aidnav.records import BaroSamples, GnssVelocity, GradiometerSamples, ImuSamples, PositionFixes, Trajectory, WheelSpeeds

FORMAT_VERSION = 1

_AXES = ("x", "y", "z")
COLUMNS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "truth": (
        ("t_s", "s", "time"),
        *((f"{a}_e_m", "m", f"position, ECEF {a}") for a in _AXES),
        *((f"v{a}_e_mps", "m/s", f"velocity relative to the Earth, ECEF {a}") for a in _AXES),
        *((f"q{c}_eb", "-", f"attitude quaternion of C_eb (body to ECEF), component {c}, scalar first") for c in ("w", "x", "y", "z")),
    ),
    "imu": (
        ("t_s", "s", "sample time"),
        *((f"f_{a}_mps2", "m/s^2", f"specific force, body {a}") for a in _AXES),
        *((f"omega_{a}_radps", "rad/s", f"angular rate of b relative to i, body {a}") for a in _AXES),
    ),
    "gradiometer": (
        ("t_s", "s", "sample time"),
        *((f"G_{a}{b}_per_s2", "1/s^2", f"sensed tensor G_m, instrument axes, element {a}{b}") for a in _AXES for b in _AXES),
    ),
    "baro": (("t_s", "s", "sample time"), ("h_m", "m", "barometric height above the WGS84 ellipsoid")),
    "fixes": (
        ("t_s", "s", "fix time"),
        *((f"{a}_e_m", "m", f"measured position, ECEF {a}") for a in _AXES),
        ("sigma_n_m", "m", "one-sigma error, north"),
        ("sigma_e_m", "m", "one-sigma error, east"),
        ("sigma_d_m", "m", "one-sigma error, down"),
    ),
    "odometer": (("t_s", "s", "sample time"), ("speed_mps", "m/s", "speed along the vehicle's forward axis")),
}
"""Columns of each file kind: ``(name, unit, description)``."""

_NED = ("n", "e", "d")
FIX_VELOCITY_COLUMNS: tuple[tuple[str, str, str], ...] = (
    *((f"v{a}_mps", "m/s", f"receiver velocity relative to the Earth, {n}") for a, n in zip(_NED, ("north", "east", "down"))),
    *((f"sigma_v{a}_mps", "m/s", f"one-sigma velocity error, {n}") for a, n in zip(_NED, ("north", "east", "down"))),
)
"""Optional columns of a fixes CSV: the receiver's velocities at the fixes and their sigmas."""

FILE_NAMES = {kind: f"{kind}.csv" for kind in COLUMNS}
"""File name of each kind inside an export folder."""

_RECORD_TYPES = (
    ("imu", ImuSamples),
    ("gradiometer", GradiometerSamples),
    ("baro", BaroSamples),
    ("fixes", PositionFixes),
    ("odometer", WheelSpeeds),
    ("truth", Trajectory),
)


def _kind_of(record) -> str:
    for kind, cls in _RECORD_TYPES:
        if isinstance(record, cls):
            return kind
    raise DataError(f"record: expected one of {[c.__name__ for _, c in _RECORD_TYPES]}, got {type(record).__name__}")


def _given_records(**records) -> dict:
    """The records that are not None, ``kind -> record``, each checked against its slot."""
    for kind, record in records.items():
        if record is not None and _kind_of(record) != kind:
            raise DataError(f"{kind}: expected a {dict(_RECORD_TYPES)[kind].__name__}, got {type(record).__name__}")
    return {kind: record for kind, record in records.items() if record is not None}


def _fmt_numbers(a) -> str:
    return " ".join("%.17g" % v for v in np.asarray(a, dtype=float).ravel())


def _table(record, kind: str) -> tuple[np.ndarray, dict[str, str]]:
    """Data matrix (n, columns) and metadata of a record."""
    n = len(record)
    meta = {"kind": kind, "version": str(FORMAT_VERSION)}
    if kind == "truth":
        q_xyzw = Rotation.from_matrix(record.C_eb).as_quat()
        q = np.column_stack([q_xyzw[:, 3], q_xyzw[:, :3]])
        q *= np.where(q[:, :1] < 0.0, -1.0, 1.0)
        cols = [record.t_s[:, None], record.r_e, record.v_e, q]
    elif kind == "imu":
        cols = [record.t_s[:, None], record.f_b, record.omega_ib_b]
    elif kind == "gradiometer":
        cols = [record.t_s[:, None], record.G_m.reshape(n, 9)]
        meta.update(mounting=record.mounting, C_bm=_fmt_numbers(record.C_bm), C_im=_fmt_numbers(record.C_im))
    elif kind == "baro":
        cols = [record.t_s[:, None], record.h_m[:, None]]
    elif kind == "odometer":
        cols = [record.t_s[:, None], record.speed_mps[:, None]]
    else:
        cols = [record.t_s[:, None], record.r_e, record.sigma_n_m]
    return np.hstack(cols), meta


def write_sensor_csv(path, record, velocity=None) -> Path:
    """Write one record (Trajectory/Motion, ImuSamples, GradiometerSamples, BaroSamples,
    PositionFixes or WheelSpeeds) as CSV.

    Parameters
    ----------
    path : str or Path
        Target file; its folder must exist.
    record
        The record; a :class:`aidnav.records.Motion` is written as its trajectory.
    velocity : aidnav.records.GnssVelocity, optional
        PositionFixes only: the receiver's velocities at the fixes, written as the
        :data:`FIX_VELOCITY_COLUMNS`.

    Returns
    -------
    Path
    """
    path = Path(path)
    kind = _kind_of(record)
    data, meta = _table(record, kind)
    columns = COLUMNS[kind]
    if velocity is not None:
        data = np.hstack([data, _velocity_table(record, velocity)])
        columns = columns + FIX_VELOCITY_COLUMNS

    def write(fh):
        fh.write(f"# aidnav {kind} samples ({len(record)} rows); columns: name_unit, SI, see the manifest\n")
        for key, value in meta.items():
            fh.write(f"# @{key}={value}\n")
        fh.write(",".join(c[0] for c in columns) + "\n")
        if len(data):
            np.savetxt(fh, data, fmt="%.17g", delimiter=",")

    write_text_atomic(path, write)
    return path


def write_sensor_csvs(out_dir, truth=None, imu=None, gradiometer=None, baro=None, fixes=None, odometer=None, fix_velocity=None) -> dict[str, Path]:
    """Write every given record into ``out_dir`` plus ``manifest.json`` and ``README.txt``.

    Parameters
    ----------
    out_dir : str or Path
        Output folder, created if missing.
    truth : Trajectory, optional
    imu : ImuSamples, optional
    gradiometer : GradiometerSamples, optional
    baro : BaroSamples, optional
    fixes : PositionFixes, optional
    odometer : WheelSpeeds, optional
    fix_velocity : GnssVelocity, optional
        The receiver's velocities at the fixes, as extra columns of ``fixes.csv``.

    Returns
    -------
    dict
        ``kind -> path`` of each written CSV, plus ``"manifest"`` and ``"readme"``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    given = _given_records(truth=truth, imu=imu, gradiometer=gradiometer, baro=baro, fixes=fixes, odometer=odometer)
    written: dict[str, Path] = {}
    manifest = {"format": "aidnav-sensor-csv", "version": FORMAT_VERSION, "files": []}
    for kind, record in given.items():
        velocity = fix_velocity if kind == "fixes" else None
        written[kind] = write_sensor_csv(out / FILE_NAMES[kind], record, velocity)
        entry = {
            "file": FILE_NAMES[kind],
            "kind": kind,
            "rows": len(record),
            "columns": [{"name": n, "unit": u, "description": d} for n, u, d in COLUMNS[kind] + (FIX_VELOCITY_COLUMNS if velocity is not None else ())],
        }
        if kind == "gradiometer":
            entry.update(mounting=record.mounting, C_bm=record.C_bm.tolist(), C_im=record.C_im.tolist())
        manifest["files"].append(entry)
    write_json_atomic(out / "manifest.json", manifest)
    written["manifest"] = out / "manifest.json"
    lines = [
        "aidnav sensor export",
        "====================",
        "One CSV per record; '#' lines are comments, '# @key=value' lines metadata; SI units;",
        "numbers in %.17g (exact round trip). Read them with aidnav.io.export.read_sensor_csv.",
        "",
    ]
    for entry in manifest["files"]:
        lines.append(f"{entry['file']}  ({entry['kind']}, {entry['rows']} rows)")
        lines.extend(f"  {c['name']:<16} [{c['unit']}]  {c['description']}" for c in entry["columns"])
        lines.append("")
    write_text_atomic(out / "README.txt", lambda fh: fh.write("\n".join(lines)))
    written["readme"] = out / "README.txt"
    return written


def parse_header(path: Path) -> tuple[dict[str, str], list[str], int]:
    """Metadata, column names and the 0-based line index of the header."""
    meta: dict[str, str] = {}
    with path.open("r", encoding="utf-8") as fh:
        for i, line in enumerate(fh):
            s = line.strip()
            if s.startswith("#"):
                body = s[1:].strip()
                if body.startswith("@") and "=" in body:
                    key, value = body[1:].split("=", 1)
                    meta[key.strip()] = value.strip()
                continue
            if s:
                return meta, [c.strip() for c in s.split(",")], i
    raise DataError(f"{path}: expected a header line of column names, got none")


def _infer_kind(path: Path, header: list[str]) -> str:
    names = set(header)
    matches = [k for k, cols in COLUMNS.items() if {c[0] for c in cols} <= names]
    if len(matches) == 1:
        return matches[0]
    if not matches:
        best = max(COLUMNS, key=lambda k: len({c[0] for c in COLUMNS[k]} & names))
        missing = [c[0] for c in COLUMNS[best] if c[0] not in names]
        raise DataError(f"{path}: expected the columns of a {best} file, got no column {missing[0]!r}")
    raise DataError(f"{path}: expected the columns of exactly one kind, got those of {matches}")


def _matrix(path: Path, meta: dict[str, str], key: str) -> np.ndarray:
    if key not in meta:
        return np.eye(3)
    try:
        return np.array([float(v) for v in meta[key].split()]).reshape(3, 3)
    except ValueError:
        raise DataError(f"{path}: @{key}: expected nine numbers, got {meta[key]!r}") from None


def line_number(path: Path, header_line: int, row: int) -> int:
    """1-based file line of data row ``row`` (comment and blank lines skipped, as the parser does)."""
    with path.open("r", encoding="utf-8") as fh:
        k = -1
        for i, line in enumerate(fh):
            if i > header_line and line.strip() and not line.lstrip().startswith("#"):
                k += 1
                if k == row:
                    return i + 1
    return -1


def locate_bad_field(path: Path, header: list[str], header_line: int) -> DataError:
    """The error for the first data line with a wrong field count or a field that is no number."""
    with path.open("r", encoding="utf-8") as fh:
        for i, line in enumerate(fh):
            s = line.strip()
            if i <= header_line or not s or s.startswith("#"):
                continue
            fields = s.split(",")
            if len(fields) != len(header):
                return DataError(f"{path}: line {i + 1}: expected {len(header)} fields ({', '.join(header)}), got {len(fields)}")
            for name, field in zip(header, fields):
                try:
                    float(field)
                except ValueError:
                    return DataError(f"{path}: line {i + 1}, column {name}: expected a number, got {field.strip()!r}")
    return DataError(f"{path}: expected a table of numbers, got a file numpy cannot parse")


def read_sensor_csv(path, kind: str | None = None):
    """Read a CSV written by :func:`write_sensor_csv` (or any CSV with the same columns).

    Parameters
    ----------
    path : str or Path
    kind : str, optional
        ``truth``, ``imu``, ``gradiometer``, ``baro`` or ``fixes``; default: the file's
        ``@kind`` metadata, else inferred from the columns. Extra columns are ignored.

    Returns
    -------
    Trajectory, ImuSamples, GradiometerSamples, BaroSamples or PositionFixes

    Raises
    ------
    DataError
        Missing column, unparsable number, non-finite value or non-increasing time; the
        message names the file, the column and the line number (1-based, in the file).
    """
    path = Path(path)
    meta, header, header_line = parse_header(path)
    kind = kind or meta.get("kind") or _infer_kind(path, header)
    if kind not in COLUMNS:
        raise DataError(f"{path}: kind: expected one of {sorted(COLUMNS)}, got {kind!r}")
    names = [c[0] for c in COLUMNS[kind]]
    missing = [c for c in names if c not in header]
    if missing:
        raise DataError(f"{path}: expected a column {missing[0]!r} ({kind} file), got columns {header}")
    index = [header.index(c) for c in names]
    try:
        raw = np.loadtxt(path, delimiter=",", comments="#", skiprows=header_line + 1, ndmin=2)
    except ValueError:
        raise locate_bad_field(path, header, header_line) from None
    data = raw.reshape(-1, len(header))[:, index]
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DataError(f"{path}: line {line_number(path, header_line, r)}: expected a finite {names[c]}, got {float(data[r, c])!r}")
    t = data[:, 0]
    if len(t) >= 2 and (np.diff(t) <= 0).any():
        r = int(np.argmax(np.diff(t) <= 0)) + 1
        raise DataError(
            f"{path}: line {line_number(path, header_line, r)}: expected t_s > {float(t[r - 1])!r} (strictly increasing), got {float(t[r])!r}"
        )
    n = len(t)
    if kind == "truth":
        q = data[:, 7:11]
        C_eb = Rotation.from_quat(np.column_stack([q[:, 1:], q[:, :1]])).as_matrix() if n else np.zeros((0, 3, 3))
        return Trajectory(t_s=t, r_e=data[:, 1:4], v_e=data[:, 4:7], C_eb=C_eb)
    if kind == "imu":
        return ImuSamples(t_s=t, f_b=data[:, 1:4], omega_ib_b=data[:, 4:7])
    if kind == "gradiometer":
        return GradiometerSamples(
            t_s=t,
            G_m=data[:, 1:10].reshape(n, 3, 3),
            mounting=meta.get("mounting", "body"),
            C_bm=_matrix(path, meta, "C_bm"),
            C_im=_matrix(path, meta, "C_im"),
        )
    if kind == "baro":
        return BaroSamples(t_s=t, h_m=data[:, 1])
    if kind == "odometer":
        return WheelSpeeds(t_s=t, speed_mps=data[:, 1])
    return PositionFixes(t_s=t, r_e=data[:, 1:4], sigma_n_m=data[:, 4:7])


# --------------------------------------------------------------------------- HDF5

HDF5_FORMAT = "aidnav-sensor-hdf5"
"""Value of the root ``format`` attribute of a sensor HDF5 file."""

HDF5_DATASETS: dict[str, tuple[tuple[str, str, tuple[int, ...], str, str], ...]] = {
    "truth": (
        ("t_s", "t_s", (), "s", "time"),
        ("r_e_m", "r_e", (3,), "m", "position, ECEF"),
        ("v_e_mps", "v_e", (3,), "m/s", "velocity relative to the Earth, ECEF"),
        ("C_eb", "C_eb", (3, 3), "-", "attitude: body-to-ECEF rotation matrix"),
    ),
    "imu": (
        ("t_s", "t_s", (), "s", "sample time"),
        ("f_b_mps2", "f_b", (3,), "m/s^2", "specific force, body axes"),
        ("omega_ib_b_radps", "omega_ib_b", (3,), "rad/s", "angular rate of b relative to i, body axes"),
    ),
    "gradiometer": (
        ("t_s", "t_s", (), "s", "sample time"),
        ("G_m_per_s2", "G_m", (3, 3), "1/s^2", "sensed tensor G_m, instrument axes"),
    ),
    "baro": (
        ("t_s", "t_s", (), "s", "sample time"),
        ("h_m", "h_m", (), "m", "barometric height above the WGS84 ellipsoid"),
    ),
    "fixes": (
        ("t_s", "t_s", (), "s", "fix time"),
        ("r_e_m", "r_e", (3,), "m", "measured position, ECEF"),
        ("sigma_ned_m", "sigma_n_m", (3,), "m", "one-sigma error per local axis: north, east, down"),
    ),
    "odometer": (
        ("t_s", "t_s", (), "s", "sample time"),
        ("speed_mps", "speed_mps", (), "m/s", "speed along the vehicle's forward axis"),
    ),
}
"""Datasets of each group: ``(dataset, record field, shape after the time axis, unit, description)``."""

_FRAME_ATTRS = ("C_bm", "C_im")
"""Gradiometer group attributes holding a 3x3 rotation."""


def write_sensor_hdf5(path, truth=None, imu=None, gradiometer=None, baro=None, fixes=None, odometer=None, fix_velocity=None) -> Path:
    """Write every given record into one HDF5 file, one group per kind (layout in the module docstring).

    Parameters
    ----------
    path : str or Path
        Target file (``.h5`` or ``.hdf5`` by convention); its folder is created if missing.
        An existing file is replaced atomically.
    truth : Trajectory, optional
        A :class:`aidnav.records.Motion` is written as its trajectory.
    imu : ImuSamples, optional
    gradiometer : GradiometerSamples, optional
    baro : BaroSamples, optional
    fixes : PositionFixes, optional
    odometer : WheelSpeeds, optional
    fix_velocity : GnssVelocity, optional
        The receiver's velocities at the fixes: datasets ``v_ned_mps``, ``sigma_v_ned_mps`` of ``/fixes``.

    Returns
    -------
    Path

    Raises
    ------
    DataError
        A record in the wrong slot, velocities not at the fixes.
    """
    path = Path(path)
    given = _given_records(truth=truth, imu=imu, gradiometer=gradiometer, baro=baro, fixes=fixes, odometer=odometer)
    buffer = io.BytesIO()
    with h5py.File(buffer, "w") as h5:
        h5.attrs.update(format=HDF5_FORMAT, version=FORMAT_VERSION, writer=f"aidnav {__version__}")
        for kind, record in given.items():
            group = h5.create_group(kind)
            group.attrs.update(kind=kind, rows=len(record))
            for name, field, _, unit, description in HDF5_DATASETS[kind]:
                ds = group.create_dataset(name, data=np.asarray(getattr(record, field), dtype=np.float64))
                ds.attrs.update(unit=unit, description=description)
            if kind == "fixes" and fix_velocity is not None:
                table = _velocity_table(record, fix_velocity)
                for (name, _, _, unit, description), cols in zip(FIX_VELOCITY_DATASETS, (table[:, :3], table[:, 3:])):
                    ds = group.create_dataset(name, data=cols)
                    ds.attrs.update(unit=unit, description=description)
            if kind == "gradiometer":
                group.attrs["mounting"] = record.mounting
                for attr in _FRAME_ATTRS:
                    group.attrs[attr] = np.asarray(getattr(record, attr), dtype=np.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, lambda fh: fh.write(buffer.getbuffer()))
    return path


def _open_hdf5(path: Path) -> h5py.File:
    path.stat()  # FileNotFoundError for a missing file, as the CSV reader
    if not h5py.is_hdf5(path):
        raise DataError(f"{path}: expected an HDF5 file, got a file without the HDF5 signature")
    h5 = h5py.File(path, "r")
    fmt, version = h5.attrs.get("format"), h5.attrs.get("version")
    if fmt != HDF5_FORMAT:
        h5.close()
        raise DataError(f"{path}: format attribute: expected {HDF5_FORMAT!r}, got {fmt!r}")
    if version is None or int(version) > FORMAT_VERSION:
        h5.close()
        raise DataError(f"{path}: version attribute: expected <= {FORMAT_VERSION}, got {version!r}")
    return h5


def _read_dataset(path: Path, group: h5py.Group, name: str, tail: tuple[int, ...], n: int | None) -> np.ndarray:
    """One dataset as float64, checked for presence, type, shape and finiteness."""
    where = f"{path}: {group.name}/{name}"
    ds = group.get(name)
    if not isinstance(ds, h5py.Dataset):
        raise DataError(f"{path}: {group.name}: expected a dataset {name!r}, got members {sorted(group)}")
    if ds.dtype.kind not in "fiu":
        raise DataError(f"{where}: expected real numbers, got dtype {ds.dtype}")
    expected = ((n if n is not None else "n"), *tail)
    if ds.ndim != 1 + len(tail) or ds.shape[1:] != tail or (n is not None and ds.shape[0] != n):
        raise DataError(f"{where}: expected shape ({', '.join(map(str, expected))}){' (as t_s)' if n is not None else ''}, got {ds.shape}")
    a = np.asarray(ds[()], dtype=np.float64)
    bad = ~np.isfinite(a)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        column = "" if not tail else f", column {index[1] if len(index) == 2 else index[1:]}"
        raise DataError(f"{where}: row {index[0]} (0-based){column}: expected a finite value, got {float(a[index])!r}")
    return a


def read_sensor_hdf5(path, kind: str | None = None):
    """Read one record from a file written by :func:`write_sensor_hdf5`.

    Parameters
    ----------
    path : str or Path
    kind : str, optional
        ``truth``, ``imu``, ``gradiometer``, ``baro`` or ``fixes``; default: the file's only
        group.

    Returns
    -------
    Trajectory, ImuSamples, GradiometerSamples, BaroSamples or PositionFixes
        Bit for bit the record that was written.

    Raises
    ------
    DataError
        Not an aidnav sensor HDF5 file, a missing group, dataset or attribute, a wrong shape,
        a non-finite value or non-increasing time; the message names the file, the dataset,
        the row (0-based) and, for vector or tensor datasets, the column.
    """
    path = Path(path)
    with _open_hdf5(path) as h5:
        groups = sorted(h5)
        if kind is None:
            if len(groups) != 1:
                raise DataError(f"{path}: kind: expected one of the groups {groups} to be named, got none")
            kind = groups[0]
        if kind not in HDF5_DATASETS:
            raise DataError(f"{path}: kind: expected one of {sorted(HDF5_DATASETS)}, got {kind!r}")
        group = h5.get(kind)
        if not isinstance(group, h5py.Group):
            raise DataError(f"{path}: expected a group /{kind}, got groups {groups}")
        t = _read_dataset(path, group, "t_s", (), None)
        if len(t) >= 2 and (np.diff(t) <= 0).any():
            r = int(np.argmax(np.diff(t) <= 0)) + 1
            raise DataError(
                f"{path}: {group.name}/t_s: row {r} (0-based): expected t_s > {float(t[r - 1])!r} (strictly increasing), got {float(t[r])!r}"
            )
        values = {field: _read_dataset(path, group, name, tail, len(t)) for name, field, tail, _, _ in HDF5_DATASETS[kind][1:]}
        if kind == "gradiometer":
            for attr in ("mounting", *_FRAME_ATTRS):
                if attr not in group.attrs:
                    raise DataError(f"{path}: {group.name}: expected an attribute {attr!r}, got attributes {sorted(group.attrs)}")
            mounting = group.attrs["mounting"]
            values["mounting"] = mounting.decode() if isinstance(mounting, bytes) else str(mounting)
            for attr in _FRAME_ATTRS:
                C = np.asarray(group.attrs[attr], dtype=np.float64)
                if C.shape != (3, 3):
                    raise DataError(f"{path}: {group.name}: attribute {attr}: expected shape (3, 3), got {C.shape}")
                values[attr] = C
    return dict(_RECORD_TYPES)[kind](t_s=t, **values)


FIX_VELOCITY_DATASETS = (
    ("v_ned_mps", "v_n_mps", (3,), "m/s", "receiver velocity relative to the Earth: north, east, down"),
    ("sigma_v_ned_mps", "sigma_v_n_mps", (3,), "m/s", "one-sigma velocity error: north, east, down"),
)
"""Optional datasets of the HDF5 ``/fixes`` group: the receiver's velocities and their sigmas."""


def _velocity_table(fixes: PositionFixes, velocity) -> np.ndarray:
    """The velocities and sigmas (n, 6) of ``velocity``, checked to be at the fixes' epochs."""
    if len(velocity.t_s) != len(fixes) or not np.array_equal(velocity.t_s, fixes.t_s):
        raise DataError(f"fix_velocity.t_s: expected the {len(fixes)} epochs of the fixes, got {len(velocity.t_s)} other epochs")
    return np.hstack([velocity.v_n_mps, velocity.sigma_v_n_mps])


def read_fix_velocity(path):
    """The receiver velocities a fixes file (CSV or HDF5) carries, or None without them.

    Returns
    -------
    aidnav.records.GnssVelocity or None
        At the fixes' epochs, NED [m/s] and sigmas [m/s].

    Raises
    ------
    DataError
        Part of the velocity columns only, a non-finite value, a negative sigma.
    """
    path = Path(path)
    fixes = read_sensor_file(path, "fixes")
    if path.suffix.lower() == ".csv":
        meta, header, header_line = parse_header(path)
        names = [c[0] for c in FIX_VELOCITY_COLUMNS]
        present = [c for c in names if c in header]
        if not present:
            return None
        if len(present) < len(names):
            raise DataError(f"{path}: expected all velocity columns {names} or none, got {present}")
        raw = np.loadtxt(path, delimiter=",", comments="#", skiprows=header_line + 1, ndmin=2).reshape(-1, len(header))
        table = raw[:, [header.index(c) for c in names]]
        v, sigma = table[:, :3], table[:, 3:]
    else:
        with _open_hdf5(path) as h5:
            group = h5["fixes"]
            present = [d[0] for d in FIX_VELOCITY_DATASETS if d[0] in group]
            if not present:
                return None
            if len(present) < len(FIX_VELOCITY_DATASETS):
                raise DataError(f"{path}: /fixes: expected the datasets {[d[0] for d in FIX_VELOCITY_DATASETS]} or none, got {present}")
            v, sigma = (_read_dataset(path, group, name, tail, len(fixes)) for name, _, tail, _, _ in FIX_VELOCITY_DATASETS)
    bad = ~(np.isfinite(v).all(axis=1) & np.isfinite(sigma).all(axis=1) & (sigma >= 0).all(axis=1))
    if bad.any():
        r = int(np.argmax(bad))
        raise DataError(f"{path}: fix {r} (0-based): expected a finite velocity and sigmas >= 0 [m/s], got {v[r].tolist()}, {sigma[r].tolist()}")
    return GnssVelocity(fixes.t_s, v, sigma)


SENSOR_FILE_SUFFIXES = {".csv": read_sensor_csv, ".h5": read_sensor_hdf5, ".hdf5": read_sensor_hdf5}
"""Reader of each sensor file suffix (case-insensitive)."""


def read_sensor_file(path, kind: str | None = None):
    """Read a sensor record from a CSV or HDF5 file, chosen by the file suffix.

    Parameters
    ----------
    path : str or Path
        ``*.csv`` (:func:`read_sensor_csv`), ``*.h5`` or ``*.hdf5`` (:func:`read_sensor_hdf5`).
    kind : str, optional
        Record kind; default: the CSV's ``@kind`` (or its columns), the HDF5 file's only group.

    Returns
    -------
    Trajectory, ImuSamples, GradiometerSamples, BaroSamples or PositionFixes

    Raises
    ------
    DataError
        An unknown suffix, or the reader's error.
    """
    path = Path(path)
    reader = SENSOR_FILE_SUFFIXES.get(path.suffix.lower())
    if reader is None:
        raise DataError(f"{path}: file suffix: expected one of {sorted(SENSOR_FILE_SUFFIXES)}, got {path.suffix!r}")
    return reader(path, kind)
