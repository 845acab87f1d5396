"""Truth from tabulated motion: timed positions (waypoints or a motion file), with or without attitude.

The position is the quintic interpolating spline (not-a-knot) of the ECEF samples, so the
velocity and the acceleration are its exact first and second derivatives (the spline is
C^4). The attitude ``C_eb`` is the rotation spline of the attitude samples
(``scipy.spatial.transform.RotationSpline``: continuous angular rate and angular
acceleration, which it returns exactly). Without attitude samples the attitude is taken
from the path: body x along the velocity, body y horizontal (no roll), z completing the
frame (the ellipsoid normal's plane; nothing is singular at the poles); it is evaluated
at the samples and at least every ``ATTITUDE_STEP_S`` between them, and splined the same
way, so between those instants the body x axis may deviate from the velocity by a small
angle. Where the vehicle is slower than ``STILL_SPEED_MPS`` it keeps the attitude of
the nearest moving instant (level, north at rest everywhere).

Times are taken from the first sample (``t = 0`` there); the motion ends at the last one.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.spatial.transform import Rotation, RotationSpline

from aidnav import frames
from aidnav.errors import ConfigError, DataError, field_error
from aidnav.records import Motion
from aidnav.units import DEG

MIN_SAMPLES = 6
"""Fewest samples of a tabulated trajectory (the quintic spline's order)."""
ATTITUDE_STEP_S = 0.5
"""Largest step [s] of the attitude samples taken from the path between the given samples."""
STILL_SPEED_MPS = 0.05
"""Below this speed [m/s] the path gives no direction: the attitude is held."""

POSITION_COLUMNS = (("x_e_m", "y_e_m", "z_e_m"), ("lat_deg", "lon_deg", "h_m"))
"""Accepted position columns of a motion file: ECEF [m], or geodetic [deg, deg, m]."""
ATTITUDE_COLUMNS = (("qw_eb", "qx_eb", "qy_eb", "qz_eb"), ("roll_deg", "pitch_deg", "yaw_deg"))
"""Accepted attitude columns (optional): the scalar-first quaternion of ``C_eb``, or NED Euler angles [deg]."""


def _attitude_from_path(r_e: np.ndarray, v_e: np.ndarray) -> Rotation:
    """Body x along the velocity, y horizontal, no roll; held where the vehicle is still."""
    down = frames.C_en_at(r_e)[:, :, 2]
    speed = np.linalg.norm(v_e, axis=1)
    moving = np.flatnonzero(speed >= STILL_SPEED_MPS)
    if moving.size == 0:
        return Rotation.from_matrix(frames.C_en_at(r_e))  # at rest: level, facing north
    nearest = moving[np.clip(np.searchsorted(moving, np.arange(len(speed))), 0, moving.size - 1)]
    before = moving[np.clip(np.searchsorted(moving, np.arange(len(speed))) - 1, 0, moving.size - 1)]
    closer = np.abs(before - np.arange(len(speed))) < np.abs(nearest - np.arange(len(speed)))
    src = np.where(closer, before, nearest)
    x = v_e[src] / speed[src, None]
    y = np.cross(down, x)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    return Rotation.from_matrix(np.stack([x, y, np.cross(x, y)], axis=-1))


class TabulatedMotion:
    """Truth trajectory through timed samples; evaluate it with :meth:`motion`.

    Parameters
    ----------
    t_s : (n,) array_like
        Strictly increasing sample times [s], n >= :data:`MIN_SAMPLES`; the first is the start.
    r_e : (n, 3) array_like
        ECEF positions [m].
    C_eb : (n, 3, 3) array_like, optional
        Body-to-ECEF attitude at the samples; None takes it from the path.
    source : str
        Name of the input for messages (a file or ``"trajectory.waypoints"``).

    Attributes
    ----------
    duration_s : float
        Span of the samples [s]: the motion is defined on ``[0, duration_s]``.
    """

    def __init__(self, t_s, r_e, C_eb=None, source: str = "trajectory"):
        t = np.asarray(t_s, dtype=float)
        r = np.asarray(r_e, dtype=float)
        if t.ndim != 1 or t.size < MIN_SAMPLES:
            raise field_error(source, f"at least {MIN_SAMPLES} samples", t.size)
        if not (np.isfinite(t).all() and np.isfinite(r).all()):
            raise field_error(source, "finite times and positions", "a NaN or infinite value")
        steps = np.diff(t)
        if (steps <= 0.0).any():
            k = int(np.argmax(steps <= 0.0)) + 1
            raise field_error(f"{source} t_s[{k}]", f"a time after t_s[{k - 1}] = {float(t[k - 1])!r}", float(t[k]))
        self.source = source
        self.t_s = t - t[0]
        self.duration_s = float(self.t_s[-1])
        self._r = make_interp_spline(self.t_s, r, k=5)
        self._v, self._a = self._r.derivative(1), self._r.derivative(2)
        if C_eb is None:
            grid = np.union1d(self.t_s, np.linspace(0.0, self.duration_s, int(np.ceil(self.duration_s / ATTITUDE_STEP_S)) + 1))
            self._q = RotationSpline(grid, _attitude_from_path(self._r(grid), self._v(grid)))
        else:
            self._q = RotationSpline(self.t_s, Rotation.from_matrix(np.asarray(C_eb, dtype=float)))

    def __repr__(self) -> str:
        return f"TabulatedMotion(source={self.source!r}, duration_s={self.duration_s!r}, samples={self.t_s.size})"

    def motion(self, t_s) -> Motion:
        """Exact kinematics of the interpolant at ``t_s`` (strictly increasing, in ``[0, duration_s]``) [s]."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if t.ndim != 1 or t.size == 0 or not np.isfinite(t).all():
            raise DataError(f"t_s: expected a non-empty (n,) array of finite times, got shape {t.shape}")
        if t.min() < 0.0 or t.max() > self.duration_s:
            raise DataError(f"t_s: expected times within [0, {self.duration_s!r}] s ({self.source}), got [{float(t.min())!r}, {float(t.max())!r}]")
        return Motion(
            t_s=t,
            r_e=self._r(t),
            v_e=self._v(t),
            C_eb=self._q(t).as_matrix(),
            a_e=self._a(t),
            omega_eb_b=self._q(t, 1),
            omega_dot_eb_b=self._q(t, 2),
        )

    def geodetic(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Geodetic latitude, longitude [rad] and ellipsoidal height [m] at ``t_s``."""
        lat, lon, h = frames.ecef_to_geodetic(self._r(np.atleast_1d(np.asarray(t_s, dtype=float))))
        return np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(h)


def read_motion_file(path: str | Path, field: str = "trajectory.file") -> TabulatedMotion:
    """A :class:`TabulatedMotion` from a CSV motion file.

    The file is comma-separated text; lines starting with ``#`` are comments, the first
    other line names the columns. It needs ``t_s``, one set of :data:`POSITION_COLUMNS`
    and optionally one set of :data:`ATTITUDE_COLUMNS`; other columns (velocities, say)
    are ignored: the motion is the interpolant of the positions. An aidnav ``truth.csv``
    (from ``aidnav simulate``) is such a file.

    Raises
    ------
    ConfigError
        Missing or unreadable file, missing columns, non-numeric or too few rows.
    """
    path = Path(path)
    if not path.is_file():
        raise field_error(field, "an existing file", f"{str(path)!r} ({'a directory' if path.is_dir() else 'no such file'})")
    with path.open(newline="", encoding="utf-8") as fh:
        rows = [row for row in csv.reader(line for line in fh if line.strip() and not line.lstrip().startswith("#"))]
    if not rows:
        raise field_error(field, "a header line and samples", f"an empty file {str(path)!r}")
    header = [c.strip() for c in rows[0]]
    col = {name: i for i, name in enumerate(header)}
    pos = next((c for c in POSITION_COLUMNS if all(n in col for n in c)), None)
    if "t_s" not in col or pos is None:
        expected = " or ".join(", ".join(c) for c in POSITION_COLUMNS)
        raise field_error(f"{field} columns", f"t_s and {expected}", header)
    att = next((c for c in ATTITUDE_COLUMNS if all(n in col for n in c)), None)
    names = ["t_s", *pos, *(att or ())]
    data = np.empty((len(rows) - 1, len(names)))
    for i, row in enumerate(rows[1:]):
        try:
            data[i] = [float(row[col[n]]) for n in names]
        except (ValueError, IndexError):
            raise field_error(f"{field} row {i + 1}", f"numbers in the columns {names}", row) from None
    t = data[:, 0]
    if pos[0] == "x_e_m":
        r_e = data[:, 1:4]
    else:
        r_e = frames.geodetic_to_ecef(data[:, 1] * DEG, data[:, 2] * DEG, data[:, 3])
    C_eb = None
    if att is not None and att[0] == "qw_eb":
        q = data[:, 4:8]
        C_eb = Rotation.from_quat(np.column_stack([q[:, 1:], q[:, 0]])).as_matrix()
    elif att is not None:
        C_nb = frames.C_nb_from_euler(data[:, 4] * DEG, data[:, 5] * DEG, data[:, 6] * DEG)
        C_eb = frames.C_en_at(r_e) @ C_nb
    try:
        return TabulatedMotion(t, r_e, C_eb, source=str(path))
    except ConfigError as exc:
        raise ConfigError(f"{field}: {exc}") from None

