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

A motion file may instead give the motion as rates, as gnss-ins-sim's motion definitions do:
the state (position, NED velocity, attitude) on its first row, and on every row the angular
rate of the body relative to the local NED frame and the rate of change of the NED velocity,
both in body axes (``RATE_COLUMNS``). The rates are linear between rows;
``integrate_rates`` integrates the navigation-frame kinematics

* ``dC_nb/dt = C_nb [omega_nb_b x]``, ``dv_n/dt = C_nb a_b``,
* ``dlat/dt = v_N / (M + h)``, ``dlon/dt = v_E / ((N + h) cos lat)``, ``dh/dt = -v_D``

(M, N the radii of curvature) to the positions and attitudes at the ends of steps of at most
``RATE_STEP_S`` that divide every row interval, which are then splined as above. Zero rates
are a rhumb line at constant speed and attitude relative to the local level; like rhumb
segments, the path must stay within 89.9 deg of the equator.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.spatial.transform import Rotation, RotationSpline

from aidnav import earth, frames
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
RATE_COLUMNS = ("omega_x_dps", "omega_y_dps", "omega_z_dps", "a_x_mps2", "a_y_mps2", "a_z_mps2")
"""Columns of a motion file given as rates: ``omega_nb_b`` [deg/s], the angular rate of the body
relative to the local NED frame, and ``a_b = C_bn dv_n/dt`` [m/s^2], the rate of change of the NED
velocity; both in body axes (x forward, y right, z down)."""
VELOCITY_COLUMNS = ("vn_mps", "ve_mps", "vd_mps")
"""Initial NED velocity [m/s] of a motion file given as rates (first row)."""
RATE_STEP_S = 0.1
"""Largest spacing [s] of the integrated samples of a motion given as rates."""
MAX_RATES_LAT_DEG = 89.9
"""Largest latitude [deg] a motion given as rates may reach (its NED rates are singular at a pole)."""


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


def _checked_times(t_s, source: str) -> np.ndarray:
    """Sample times: at least :data:`MIN_SAMPLES`, finite, strictly increasing [s]."""
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1 or t.size < MIN_SAMPLES:
        raise field_error(source, f"at least {MIN_SAMPLES} samples", t.size)
    if not np.isfinite(t).all():
        raise field_error(source, "finite times and positions", "a NaN or infinite value")
    steps = np.diff(t)
    if (steps <= 0.0).any():
        k = int(np.argmax(steps <= 0.0)) + 1
        raise field_error(f"{source} t_s[{k}]", f"a time after t_s[{k - 1}] = {float(t[k - 1])!r}", float(t[k]))
    return t


def _quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton products of scalar-first quaternions ``(..., 4)``."""
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw], axis=-1)  # fmt: skip


def _step_quaternions(w0: np.ndarray, w1: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Rotations over steps whose rate runs linearly from ``w0`` to ``w1`` [rad/s]: the fourth-order
    Magnus rotation vector ``dt (w0 + w1) / 2 + dt^2 / 12 (w0 x w1)``, as quaternions."""
    theta = 0.5 * dt[:, None] * (w0 + w1) + (dt[:, None] ** 2 / 12.0) * np.cross(w0, w1)
    angle = np.linalg.norm(theta, axis=1)
    return np.column_stack([np.cos(0.5 * angle), 0.5 * np.sinc(angle / (2.0 * np.pi))[:, None] * theta])


def _prefix_products(q: np.ndarray) -> np.ndarray:
    """``q_0 q_1 ... q_k`` for every k (a Hillis-Steele scan)."""
    out, d = q.copy(), 1
    while d < len(out):
        out[d:] = _quat_mul(out[:-d], out[d:])
        d *= 2
    return out


def _cumulative(f: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Integral from 0 of ``f`` given at the nodes (even indices) and the step midpoints (odd ones):
    Simpson's rule to the nodes, the step's interpolating parabola to the midpoints."""
    f0, fm, f1 = f[0:-1:2], f[1::2], f[2::2]
    w = dt.reshape((-1,) + (1,) * (f.ndim - 1))
    out = np.empty_like(f)
    out[0::2] = np.concatenate([np.zeros_like(f[:1]), np.cumsum(w / 6.0 * (f0 + 4.0 * fm + f1), axis=0)])
    out[1::2] = out[0:-1:2] + w / 24.0 * (5.0 * f0 + 8.0 * fm - f1)
    return out


def integrate_rates(t_s, r0_e, v0_n_mps, C0_nb, omega_nb_b_radps, a_b_mps2, source: str = "trajectory") -> TabulatedMotion:
    """The motion of a body driven by rates from an initial state (module notes).

    The row intervals are cut into equal steps of at most :data:`RATE_STEP_S`; over a step the
    attitude turns by the fourth-order Magnus rotation of the linear rate, the velocity and the
    position are Simpson integrals over the step and its midpoint (latitude and height by a
    fixed point: the radii of curvature change slowly). The result is the
    :class:`TabulatedMotion` through the positions and attitudes at the step ends.

    Parameters
    ----------
    t_s : (n,) array_like
        Strictly increasing row times [s], n >= :data:`MIN_SAMPLES`.
    r0_e : (3,) array_like
        Initial ECEF position [m].
    v0_n_mps : (3,) array_like
        Initial NED velocity [m/s].
    C0_nb : (3, 3) array_like
        Initial body-to-NED attitude.
    omega_nb_b_radps, a_b_mps2 : (n, 3) array_like
        Angular rate of the body relative to the local NED frame [rad/s] and rate of change of
        the NED velocity [m/s^2], both in body axes, at the rows.
    source : str
        Name of the input for messages.

    Raises
    ------
    ConfigError
        Bad times or rates, or a path that comes within :data:`MAX_RATES_LAT_DEG` of a pole.
    """
    t = _checked_times(t_s, source)
    t = t - t[0]
    omega, acc = np.asarray(omega_nb_b_radps, dtype=float), np.asarray(a_b_mps2, dtype=float)
    if omega.shape != (t.size, 3) or acc.shape != (t.size, 3) or not (np.isfinite(omega).all() and np.isfinite(acc).all()):
        raise field_error(source, f"finite rates, (n, 3) arrays with n = {t.size}", f"shapes {omega.shape}, {acc.shape} or a NaN or infinite value")
    n = np.maximum(1, np.ceil(np.diff(t) / RATE_STEP_S).astype(int))
    row = np.repeat(np.arange(n.size), n)
    j = np.arange(row.size) - np.repeat(np.cumsum(n) - n, n)
    nodes = np.append(t[row] + np.diff(t)[row] * j / n[row], t[-1])
    dt = np.diff(nodes)
    tau = np.empty(2 * nodes.size - 1)
    tau[0::2], tau[1::2] = nodes, nodes[:-1] + 0.5 * dt
    w = np.column_stack([np.interp(tau, t, omega[:, i]) for i in range(3)])
    a = np.column_stack([np.interp(tau, t, acc[:, i]) for i in range(3)])
    x, y, z, s = Rotation.from_matrix(np.asarray(C0_nb, dtype=float)).as_quat()
    q = _prefix_products(np.vstack([[s, x, y, z], _step_quaternions(w[:-1], w[1:], np.repeat(0.5 * dt, 2))]))
    C_nb = Rotation.from_quat(np.column_stack([q[:, 1:], q[:, :1]])).as_matrix()
    v_n = np.asarray(v0_n_mps, dtype=float) + _cumulative(np.einsum("nij,nj->ni", C_nb, a), dt)
    lat0, lon0, h0 = (float(np.squeeze(c)) for c in frames.ecef_to_geodetic(np.asarray(r0_e, dtype=float)[None]))
    h = h0 + _cumulative(-v_n[:, 2], dt)
    lat = np.full(tau.size, lat0)
    for _ in range(3):
        M, _N = earth.radii_of_curvature(lat)
        lat = lat0 + _cumulative(v_n[:, 0] / (M + h), dt)
    if not np.isfinite(lat).all() or np.abs(lat).max() > MAX_RATES_LAT_DEG * DEG:
        raise field_error(source, f"a path within {MAX_RATES_LAT_DEG} deg of the equator (the rates are NED rates)", f"{np.degrees(np.nanmax(np.abs(lat))):.2f} deg")
    _M, N = earth.radii_of_curvature(lat)
    lon = lon0 + _cumulative(v_n[:, 1] / ((N + h) * np.cos(lat)), dt)
    lat, lon, h = lat[0::2], lon[0::2], h[0::2]
    return TabulatedMotion(nodes, frames.geodetic_to_ecef(lat, lon, h), frames.C_en(lat, lon) @ C_nb[0::2], source=source)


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
        t = _checked_times(t_s, source)
        r = np.asarray(r_e, dtype=float)
        if not np.isfinite(r).all():
            raise field_error(source, "finite times and positions", "a NaN or infinite value")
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


def _read_rows(path: Path, field: str) -> tuple[list[str], list[list[str]]]:
    """Header and rows of a CSV motion file (``#`` comment lines and blank lines left out)."""
    if not path.is_file():
        raise field_error(field, "an existing file", f"{str(path)!r} ({'a directory' if path.is_dir() else 'no such file'})")
    with path.open(newline="", encoding="utf-8") as fh:
        rows = [row for row in csv.reader(line for line in fh if line.strip() and not line.lstrip().startswith("#"))]
    if not rows:
        raise field_error(field, "a header line and samples", f"an empty file {str(path)!r}")
    return [c.strip() for c in rows[0]], rows[1:]


def _numbers(rows: list[list[str]], col: dict[str, int], names: Sequence[str], field: str) -> np.ndarray:
    """The columns ``names`` of ``rows`` as numbers; an error names the row and the column."""
    data = np.empty((len(rows), len(names)))
    for i, row in enumerate(rows):
        for k, name in enumerate(names):
            try:
                data[i, k] = float(row[col[name]])
            except (ValueError, IndexError):
                cell = row[col[name]] if col[name] < len(row) else "nothing"
                raise field_error(f"{field} row {i + 1} column {name}", "a number", cell) from None
    return data


def _attitude(att: tuple[str, ...], values: np.ndarray, r_e: np.ndarray) -> np.ndarray:
    """``C_eb`` from the attitude columns ``att`` (:data:`ATTITUDE_COLUMNS`) at the positions ``r_e``."""
    if att[0] == "qw_eb":
        return Rotation.from_quat(np.column_stack([values[:, 1:4], values[:, 0]])).as_matrix()
    return frames.C_en_at(r_e) @ frames.C_nb_from_euler(values[:, 0] * DEG, values[:, 1] * DEG, values[:, 2] * DEG)


def _positions(pos: tuple[str, ...], values: np.ndarray) -> np.ndarray:
    """ECEF positions from the position columns ``pos`` (:data:`POSITION_COLUMNS`)."""
    if pos[0] == "x_e_m":
        return values
    return frames.geodetic_to_ecef(values[:, 0] * DEG, values[:, 1] * DEG, values[:, 2])


def read_motion_file(path: str | Path, field: str = "trajectory.file") -> TabulatedMotion:
    """A :class:`TabulatedMotion` from a CSV motion file.

    The file is comma-separated text; lines starting with ``#`` are comments, the first
    other line names the columns. It needs ``t_s``, one set of :data:`POSITION_COLUMNS`
    and optionally one set of :data:`ATTITUDE_COLUMNS`; other columns (velocities, say)
    are ignored: the motion is the interpolant of the positions. An aidnav ``truth.csv``
    (from ``aidnav simulate``) is such a file.

    A file with any of :data:`RATE_COLUMNS` gives the motion as rates (module notes): it needs
    all of them on every row, and on its first row the initial state, one set of
    :data:`POSITION_COLUMNS`, :data:`VELOCITY_COLUMNS` and one set of :data:`ATTITUDE_COLUMNS`;
    later rows leave the state columns empty.

    Raises
    ------
    ConfigError
        Missing or unreadable file, missing columns, non-numeric or too few rows, a state
        column filled after the first row of a file given as rates.
    """
    path = Path(path)
    header, rows = _read_rows(path, field)
    col = {name: i for i, name in enumerate(header)}
    pos = next((c for c in POSITION_COLUMNS if all(n in col for n in c)), None)
    if "t_s" not in col or pos is None:
        expected = " or ".join(", ".join(c) for c in POSITION_COLUMNS)
        raise field_error(f"{field} columns", f"t_s and {expected}", header)
    att = next((c for c in ATTITUDE_COLUMNS if all(n in col for n in c)), None)
    if any(n in col for n in RATE_COLUMNS):
        return _read_rates(rows, col, pos, att, field, str(path))
    data = _numbers(rows, col, ["t_s", *pos, *(att or ())], field)
    r_e = _positions(pos, data[:, 1:4])
    try:
        return TabulatedMotion(data[:, 0], r_e, None if att is None else _attitude(att, data[:, 4:], r_e), source=str(path))
    except ConfigError as exc:
        raise ConfigError(f"{field}: {exc}") from None


def _read_rates(rows, col, pos, att, field: str, source: str) -> TabulatedMotion:
    """The rates form of :func:`read_motion_file`."""
    for name in (*RATE_COLUMNS, *VELOCITY_COLUMNS):
        if name not in col:
            raise field_error(f"{field} columns", f"{name} in a file given as rates", list(col))
    if att is None:
        expected = " or ".join(", ".join(c) for c in ATTITUDE_COLUMNS)
        raise field_error(f"{field} columns", f"the initial attitude, {expected}, in a file given as rates", list(col))
    if not rows:
        raise field_error(field, f"at least {MIN_SAMPLES} samples", 0)
    state = [*pos, *VELOCITY_COLUMNS, *att]
    for i, row in enumerate(rows[1:], start=2):
        for name in state:
            if col[name] < len(row) and row[col[name]].strip():
                raise field_error(f"{field} row {i} column {name}", "empty (a file given as rates takes the state from its first row)", row[col[name]])
    first = _numbers(rows[:1], col, state, field)[0]
    rates = _numbers(rows, col, ["t_s", *RATE_COLUMNS], field)
    r0_e = _positions(pos, first[None, :3])
    C0_nb = frames.C_en_at(r0_e)[0].T @ _attitude(att, first[None, 6:], r0_e)[0]
    try:
        return integrate_rates(rates[:, 0], r0_e[0], first[3:6], C0_nb, rates[:, 1:4] * DEG, rates[:, 4:7], source=source)
    except ConfigError as exc:
        raise ConfigError(f"{field}: {exc}") from None
