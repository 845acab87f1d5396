"""Exact truth kinematics of a profile built from segments.

### Construction

A profile is a chain of *pieces*; in each piece at most one of four channels changes
along the septic smooth step ``s(x) = 35x^4 - 84x^5 + 70x^6 - 20x^7`` (zero first,
second and third derivatives at both ends, so the chained channels are C^3):

* speed along the path ``V(t)`` (``Accelerate``),
* vertical speed ``h_dot(t)`` (``Climb``, ``Grade``),
* bank ``phi(t)`` (``Turn``),
* yaw rate ``r(t)`` of a flat turn (``RoadTurn``).

The heading rate is ``psi_dot = g0 tan(phi) / V + r`` (the coordinated-turn law with
``g0`` = ``aidnav.units.G0``, plus the flat-turn rate); pitch is the flight-path angle
``theta = asin(h_dot / V)``; roll is the bank. The velocity in the local-level frame l
is ``v_l = (V cos(theta) cos(psi), V cos(theta) sin(psi), -h_dot)`` and the height is the
closed-form integral of ``h_dot``.

The heading is measured in one of two local-level frames (the profile's ``path``):

* ``"rhumb"``: l is NED and ``psi`` the true heading, so a straight leg keeps its heading
    (a rhumb line). Heading, geodetic latitude and longitude are integrated
    (``lat' = v_N / (M + h)``, ``lon' = v_E / ((N + h) cos(lat))``); the path must stay
    within ``MAX_ABS_LAT_RAD`` of the equator.
* ``"geodesic"``: l is a wander-azimuth frame (north at the start, then carried along the
    path without rotation about the vertical relative to the Earth) and ``psi`` the heading
    from its x axis, so a straight leg is a geodesic of the ellipsoid (a great circle on a
    sphere) and the heading comes from the path. The rotation ``C_el`` is integrated as a
    quaternion, ``C_el' = C_el [omega_el_l x]`` with the horizontal transport rate
    ``omega_el_l = J K v_l`` (``K`` the curvature of the ellipsoid in the tangent plane,
    written without the azimuth of north); position is ``r_e = (N + h) u_e - e^2 N sin(lat) z_e``
    with the up vector ``u_e`` from ``C_el``: nothing is singular at the poles, which a leg
    may cross.

Both are integrated by Chebyshev-Picard iteration (``aidnav.truth.picard``) on
sub-intervals of each piece, where everything is analytic: the dense output is accurate to
rounding (about 1e-16 rad, sub-micrometre). Acceleration, angular rate and angular
acceleration are then exact closed forms of that state:
``a_e = C_el (v_l_dot + omega_el_l x v_l)``, ``omega_eb_b = omega_lb_b + C_bl omega_el_l``
with the Euler-angle rates, and their time derivatives.

Beyond the last segment the vehicle goes on steadily: straight and level at its final
speed and height (at rest if it stopped). ``Profile.duration_s`` says where the
segments end; that tail is integrated on demand in fixed 60 s intervals, so a value does
not depend on which times were asked before.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from aidnav import earth, frames, units
from aidnav.errors import ConfigError, DataError, field_error
from aidnav.records import Motion
from aidnav.truth.picard import ChebyshevPicard, chebval_rows
from aidnav.truth.segments import REST_TOL_MPS, Accelerate, Climb, Grade, Level, RoadTurn, Segment, Start, Static, Turn

G_TURN_MPS2 = units.G0
"""Gravity of the coordinated-turn law ``tan(bank) = V psi_dot / g`` [m/s^2]."""
MAX_INTERVAL_S = 60.0
"""Longest Chebyshev-Picard interval [s]; shorter where the motion needs it."""
MAX_ABS_LAT_RAD = math.radians(89.9)
"""The NED parametrisation of ``path = "rhumb"`` is singular at the poles: its paths must
stay within this latitude (``path = "geodesic"`` has no limit)."""
PATHS = ("rhumb", "geodesic")
"""Local-level frames the heading is measured in: NED (rhumb lines) or wander azimuth (geodesics)."""

_PICARD = ChebyshevPicard(degree=24)
_ATOL = {
    "rhumb": np.array([1e-15, 1e-16, 1e-16]),  # heading, latitude, longitude [rad]
    "geodesic": np.array([1e-15, 1e-16, 1e-16, 1e-16, 1e-16]),  # heading [rad], quaternion of C_el
}
_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)
_GL_X, _GL_W = 0.5 * (_GL_X + 1.0), 0.5 * _GL_W  # on [0, 1]


def smoothstep(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Septic smooth step on [0, 1] with its derivatives and integral.

    Parameters
    ----------
    x : ndarray
        Argument, clipped to [0, 1].

    Returns
    -------
    s, ds, d2s, S : ndarray
        ``s(x)``, ``s'(x)``, ``s''(x)`` and ``S(x) = int_0^x s``; ``S(1) = 1/2``.
    """
    x = np.clip(x, 0.0, 1.0)
    u = 1.0 - x
    x2 = x * x
    s = x2 * x2 * (35.0 - 84.0 * x + 70.0 * x2 - 20.0 * x2 * x)
    ds = 140.0 * (x * u) ** 3
    d2s = 420.0 * (x * u) ** 2 * (1.0 - 2.0 * x)
    S = x2 * x2 * x * (7.0 - 14.0 * x + 10.0 * x2 - 2.5 * x2 * x)
    return s, ds, d2s, S


@dataclass(frozen=True)
class _Pieces:
    """Piece table: start time, duration and channel start value and change per piece."""

    t0: np.ndarray
    T: np.ndarray
    V0: np.ndarray
    dV: np.ndarray
    c0: np.ndarray  # vertical speed h_dot
    dc: np.ndarray
    p0: np.ndarray  # bank
    dp: np.ndarray
    r0: np.ndarray  # flat-turn yaw rate
    dr: np.ndarray
    h0: np.ndarray


@dataclass(frozen=True)
class _Channels:
    """Analytic channels at sample times: value, first and second time derivative."""

    V: np.ndarray
    V_d: np.ndarray
    V_dd: np.ndarray
    c: np.ndarray
    c_d: np.ndarray
    c_dd: np.ndarray
    phi: np.ndarray
    phi_d: np.ndarray
    phi_dd: np.ndarray
    r: np.ndarray
    r_d: np.ndarray
    h: np.ndarray


def _channels(p: _Pieces, k: np.ndarray, t: np.ndarray) -> _Channels:
    """Evaluate the channels of piece ``k[i]`` at ``t[i]``."""
    T = p.T[k]
    x = (t - p.t0[k]) / T
    s, ds, d2s, S = smoothstep(x)
    dc = p.dc[k]
    return _Channels(
        V=p.V0[k] + p.dV[k] * s,
        V_d=p.dV[k] * ds / T,
        V_dd=p.dV[k] * d2s / T**2,
        c=p.c0[k] + dc * s,
        c_d=dc * ds / T,
        c_dd=dc * d2s / T**2,
        phi=p.p0[k] + p.dp[k] * s,
        phi_d=p.dp[k] * ds / T,
        phi_dd=p.dp[k] * d2s / T**2,
        r=p.r0[k] + p.dr[k] * s,
        r_d=p.dr[k] * ds / T,
        h=p.h0[k] + p.c0[k] * (t - p.t0[k]) + dc * T * S,
    )


def _psi_dot(ch: _Channels) -> tuple[np.ndarray, np.ndarray]:
    """Heading rate (coordinated turn plus flat turn) and its derivative [rad/s, rad/s^2]."""
    V = np.where(ch.V > 0.0, ch.V, 1.0)  # turns need V > 0; elsewhere tan(phi) = 0
    tan_phi = np.tan(ch.phi)
    psi_d = G_TURN_MPS2 * tan_phi / V + ch.r
    psi_dd = G_TURN_MPS2 * (ch.phi_d / np.cos(ch.phi) ** 2 / V - tan_phi * ch.V_d / V**2) + ch.r_d
    return psi_d, psi_dd


def _horizontal_speed(ch: _Channels) -> np.ndarray:
    return np.sqrt(np.maximum(ch.V**2 - ch.c**2, 0.0))


def _heading_in_transition(bank_rad: float, speed_mps: float, transition_s: float) -> float:
    """Heading change [rad] while the bank rolls between 0 and ``bank_rad`` along the smooth step."""
    s = smoothstep(_GL_X)[0]
    return G_TURN_MPS2 / speed_mps * transition_s * float(_GL_W @ np.tan(bank_rad * s))


# -- the two local-level frames -------------------------------------------------------


def _ned_transport(lat, h, v_n, v_n_d, h_d):
    """NED transport rate ``omega_en_n`` and its time derivative [rad/s, rad/s^2]."""
    sl, cl = np.sin(lat), np.cos(lat)
    r_m, r_n = earth.radii_of_curvature(lat)
    w2 = 1.0 - earth.E2 * sl**2
    R_m, R_n = r_m + h, r_n + h
    lat_d = v_n[:, 0] / R_m
    R_m_d = 3.0 * r_m * earth.E2 * sl * cl / w2 * lat_d + h_d
    R_n_d = r_n * earth.E2 * sl * cl / w2 * lat_d + h_d
    tan_lat = sl / cl
    vN, vE = v_n[:, 0], v_n[:, 1]
    vN_d, vE_d = v_n_d[:, 0], v_n_d[:, 1]
    omega = np.column_stack([vE / R_n, -vN / R_m, -vE * tan_lat / R_n])
    omega_d = np.column_stack(
        [
            vE_d / R_n - vE * R_n_d / R_n**2,
            -vN_d / R_m + vN * R_m_d / R_m**2,
            -(vE_d * tan_lat + vE * lat_d / cl**2) / R_n + vE * tan_lat * R_n_d / R_n**2,
        ]
    )
    return omega, omega_d


def _quat_dcm(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of scalar-first quaternions (n, 4), ``v_e = C v_l``."""
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def _quat_rate(q: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """``q' = q (x) (0, omega) / 2``: the rate of the quaternion of ``C`` with ``C' = C [omega x]``."""
    w, v = q[:, :1], q[:, 1:]
    return 0.5 * np.hstack([-np.einsum("ni,ni->n", v, omega)[:, None], w * omega + np.cross(v, omega)])


def _wander_transport(C_el, h, v_l, v_l_d=None, h_d=None):
    """Transport rate ``omega_el_l`` of a wander-azimuth frame (no vertical component), and
    with ``v_l_d`` and ``h_d`` its time derivative [rad/s, rad/s^2].

    ``omega = J K v_h`` with ``J (a, b) = (b, -a)`` and the tangent-plane curvature
    ``K = I / (N + h) + B z_h z_h^T``: ``z_h`` is the horizontal part of the ECEF z axis
    in l (``cos(lat)`` times the north direction) and ``B = a e^2 / (W^3 (M + h) (N + h))``
    makes the north curvature ``1 / (M + h)``; no term needs the azimuth of north.
    """
    z = C_el[:, 2, :]  # the ECEF z axis in l
    s = -z[:, 2]  # sin(lat)
    W = np.sqrt(1.0 - earth.E2 * s * s)
    r_n, r_m = earth.A_M / W, earth.A_M * (1.0 - earth.E2) / W**3
    A, R_m, R_n = 1.0 / (r_n + h), r_m + h, r_n + h
    B = earth.A_M * earth.E2 / (W**3 * R_m * R_n)
    zh, vh = z[:, :2], v_l[:, :2]
    zv = np.einsum("ni,ni->n", zh, vh)
    Kv = A[:, None] * vh + (B * zv)[:, None] * zh
    omega = np.column_stack([Kv[:, 1], -Kv[:, 0], np.zeros(len(h))])
    if v_l_d is None:
        return omega
    z_d = np.cross(z, omega)
    s_d = -z_d[:, 2]
    W_d = -earth.E2 * s * s_d / W
    r_n_d, r_m_d = -earth.A_M * W_d / W**2, -3.0 * earth.A_M * (1.0 - earth.E2) * W_d / W**4
    A_d = -(r_n_d + h_d) * A**2
    B_d = B * (-3.0 * W_d / W - (r_m_d + h_d) / R_m - (r_n_d + h_d) / R_n)
    zh_d, vh_d = z_d[:, :2], v_l_d[:, :2]
    zv_d = np.einsum("ni,ni->n", zh_d, vh) + np.einsum("ni,ni->n", zh, vh_d)
    Kv_d = A_d[:, None] * vh + A[:, None] * vh_d + ((B_d * zv + B * zv_d)[:, None] * zh) + (B * zv)[:, None] * zh_d
    return omega, np.column_stack([Kv_d[:, 1], -Kv_d[:, 0], np.zeros(len(h))])


def _wander_position(C_el, h) -> np.ndarray:
    """ECEF position (n, 3) [m] at height ``h`` under the frame ``C_el``: ``(N + h) u - e^2 N sin(lat) z``."""
    up = -C_el[:, :, 2]
    s = up[:, 2]
    r_n = earth.A_M / np.sqrt(1.0 - earth.E2 * s * s)
    r = (r_n + h)[:, None] * up
    r[:, 2] -= earth.E2 * r_n * s
    return r


class Profile:
    """Truth trajectory of a chained profile; evaluate it with :meth:`motion`.

    Build it with :func:`build_profile`. Time ``t_s = 0`` is the start; it is also the
    epoch at which ECI and ECEF coincide for the sensors (:func:`aidnav.frames.C_ie`).

    Attributes
    ----------
    start : Start
    segments : tuple of segments
    path : {"rhumb", "geodesic"}
        Frame of the heading (:data:`PATHS`): straight legs are rhumb lines or geodesics.
    duration_s : float
        Sum of the segment durations [s]; beyond it the vehicle goes on straight and level
        at its final speed (at rest if that is zero).
    segment_bounds_s : (len(segments) + 1,) ndarray
        Start time of each segment and the end of the last [s].
    breakpoints_s : (k,) ndarray
        Times [s] where a channel starts or stops changing (segment ends and the ends of
        turn and climb transitions); the channels are C^3 there and the motion is
        analytic in between.
    stops_s : (m, 2) ndarray
        Start and end [s] of each interval at rest (zero velocity and zero angular rate
        relative to the Earth), merged where they touch; ``inf`` ends one that lasts
        beyond :attr:`duration_s`.
    """

    def __init__(self, start: Start, segments: tuple[Segment, ...], segment_bounds_s: np.ndarray, pieces: _Pieces, path: str):
        self.start = start
        self.segments = segments
        self.path = path
        self._p = pieces
        self.duration_s = float(pieces.t0[-1])
        self.segment_bounds_s = np.array(segment_bounds_s, dtype=float)
        self.breakpoints_s = np.array(pieces.t0[1:], dtype=float)
        self.stops_s = _stops(pieces)
        for a in (self.segment_bounds_s, self.breakpoints_s, self.stops_s):
            a.setflags(write=False)
        self._a: list[float] = []
        self._b: list[float] = []
        self._coef: list[np.ndarray] = []
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if path == "rhumb":
            self._y_end = np.array([start.heading_rad, start.lat_rad, start.lon_rad])
        else:  # the wander frame is NED at the start
            q = Rotation.from_matrix(frames.C_en(start.lat_rad, start.lon_rad)[0]).as_quat()
            self._y_end = np.concatenate([[start.heading_rad], q[3:], q[:3]])
        for k in range(len(pieces.t0) - 1):
            self._integrate(k, float(pieces.t0[k]), float(pieces.t0[k] + pieces.T[k]))

    def __repr__(self) -> str:
        return f"Profile(path={self.path!r}, duration_s={self.duration_s!r}, segments={len(self.segments)}, intervals={len(self._a)})"

    # -- integration of the heading and the local-level frame --------------------------

    def _rhs(self, k: int):
        """Right-hand side ``d(psi, lat, lon)/dt`` (rhumb) or ``d(psi, q_el)/dt`` (geodesic) inside piece ``k``."""
        p = self._p

        def f(t: np.ndarray, Y: np.ndarray) -> np.ndarray:
            ch = _channels(p, np.full(t.shape, k), t)
            psi = Y[:, 0]
            v_h = _horizontal_speed(ch)
            if self.path == "geodesic":
                q = Y[:, 1:]
                v_l = np.column_stack([v_h * np.cos(psi), v_h * np.sin(psi), np.zeros(t.shape)])
                return np.column_stack([_psi_dot(ch)[0], _quat_rate(q, _wander_transport(_quat_dcm(q), ch.h, v_l))])
            lat = Y[:, 1]
            r_m, r_n = earth.radii_of_curvature(lat)
            return np.column_stack(
                [
                    _psi_dot(ch)[0],
                    v_h * np.cos(psi) / (r_m + ch.h),
                    v_h * np.sin(psi) / ((r_n + ch.h) * np.cos(lat)),
                ]
            )

        return f

    def _integrate(self, k: int, a: float, b: float) -> None:
        """Integrate piece ``k`` over [a, b] from the current end state, in intervals of
        at most :data:`MAX_INTERVAL_S`, bisected until the Chebyshev series resolves the motion."""
        f = self._rhs(k)
        n = max(1, math.ceil((b - a) / MAX_INTERVAL_S - 1e-9))
        edges = np.linspace(a, b, n + 1)
        stack = list(zip(edges[:-1], edges[1:]))[::-1]
        while stack:
            lo, hi = stack.pop()
            coef, resolved = _PICARD.solve(f, lo, hi, self._y_end, _ATOL[self.path])
            if not resolved:
                if hi - lo < 1e-3:
                    raise RuntimeError(f"Profile: the Chebyshev series does not resolve the motion on [{lo!r}, {hi!r}] s")
                mid = 0.5 * (lo + hi)
                stack += [(mid, hi), (lo, mid)]
                continue
            y = coef.sum(axis=0)  # the series at tau = 1
            if self.path == "rhumb" and abs(y[1]) > MAX_ABS_LAT_RAD:
                raise ConfigError(
                    f"trajectory.segments: expected a path within +-{math.degrees(MAX_ABS_LAT_RAD):.1f} deg latitude "
                    f"(or trajectory.path = 'geodesic'), got {math.degrees(y[1]):.4f} deg at t = {hi:.3f} s"
                )
            self._a.append(float(lo))
            self._b.append(float(hi))
            self._coef.append(coef)
            self._y_end = y
            self._cache = None
    def _extend_to(self, t_max: float) -> None:
        """Integrate the straight-and-level tail in fixed intervals until it covers ``t_max``."""
        tail = len(self._p.t0) - 1
        while not self._b or self._b[-1] < t_max:
            lo = self._b[-1] if self._b else self.duration_s
            self._integrate(tail, lo, lo + MAX_INTERVAL_S)

    def _tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._cache is None:
            self._cache = (np.array(self._a), np.array(self._b), np.stack(self._coef))
        return self._cache

    # -- evaluation ------------------------------------------------------------------

    def _state(self, t_s) -> tuple[np.ndarray, _Channels, np.ndarray]:
        """Times, channels and the integrated state (heading first) at ``t_s``."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if t.ndim != 1 or t.size == 0:
            raise DataError(f"t_s: expected a non-empty (n,) array of times, got shape {t.shape}")
        if not np.isfinite(t).all() or (t < 0.0).any():
            bad = int(np.argmax(~np.isfinite(t) | (t < 0.0)))
            raise DataError(f"t_s: expected finite times >= 0 s, got t_s[{bad}] = {float(t[bad])!r}")
        self._extend_to(float(t.max()))
        a, b, coef = self._tables()
        # a time on an interval boundary uses the interval that ends there, which exists
        # whatever later tail intervals were integrated since
        j = np.clip(np.searchsorted(a, t, side="left") - 1, 0, a.size - 1)
        tau = np.clip((2.0 * t - a[j] - b[j]) / (b[j] - a[j]), -1.0, 1.0)
        y = chebval_rows(coef, j, tau)
        k = np.clip(np.searchsorted(self._p.t0, t, side="right") - 1, 0, self._p.t0.size - 1)
        return t, _channels(self._p, k, t), y

    def geodetic(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Geodetic latitude, longitude (wrapped to [-pi, pi)) [rad] and ellipsoidal height [m].

        Parameters
        ----------
        t_s : (n,) array_like
            Times >= 0 [s], in any order.
        """
        _, ch, y = self._state(t_s)
        if self.path == "geodesic":
            q = y[:, 1:] / np.linalg.norm(y[:, 1:], axis=1, keepdims=True)
            lat, lon, _ = frames.ecef_to_geodetic(_wander_position(_quat_dcm(q), ch.h))
            return np.atleast_1d(lat), np.atleast_1d(lon), ch.h
        return y[:, 1], (y[:, 2] + math.pi) % (2.0 * math.pi) - math.pi, ch.h

    def motion(self, t_s) -> Motion:
        """Exact kinematics at ``t_s``.

        Parameters
        ----------
        t_s : (n,) array_like
            Strictly increasing times >= 0 [s]; beyond :attr:`duration_s` the vehicle
            goes on straight and level.

        Returns
        -------
        Motion
            ECEF position, velocity and acceleration, ``C_eb``, ``omega_eb_b`` and its
            time derivative.
        """
        t, ch, y = self._state(t_s)
        psi = y[:, 0]
        psi_d, psi_dd = _psi_dot(ch)

        # pitch = flight-path angle, from u = sin(theta) = h_dot / V
        V = np.where(ch.V > 0.0, ch.V, 1.0)  # h_dot = 0 wherever V can reach 0
        u = ch.c / V
        u_d = ch.c_d / V - ch.c * ch.V_d / V**2
        u_dd = ch.c_dd / V - (2.0 * ch.c_d * ch.V_d + ch.c * ch.V_dd) / V**2 + 2.0 * ch.c * ch.V_d**2 / V**3
        cos_theta = np.sqrt(1.0 - u * u)
        theta_d = u_d / cos_theta
        theta_dd = u_dd / cos_theta + u * u_d**2 / cos_theta**3

        # local-level velocity and its derivative
        v_h = ch.V * cos_theta
        v_h_d = ch.V_d * cos_theta - ch.c * theta_d
        cp, sp = np.cos(psi), np.sin(psi)
        v_l = np.column_stack([v_h * cp, v_h * sp, -ch.c])
        v_l_d = np.column_stack([v_h_d * cp - v_h * sp * psi_d, v_h_d * sp + v_h * cp * psi_d, -ch.c_d])

        # the local-level frame, its transport rate and the position
        if self.path == "geodesic":
            C_el = _quat_dcm(y[:, 1:] / np.linalg.norm(y[:, 1:], axis=1, keepdims=True))
            omega_el_l, omega_el_l_d = _wander_transport(C_el, ch.h, v_l, v_l_d, ch.c)
            r_e = _wander_position(C_el, ch.h)
        else:
            lat, lon = y[:, 1], y[:, 2]
            omega_el_l, omega_el_l_d = _ned_transport(lat, ch.h, v_l, v_l_d, ch.c)
            C_el = frames.C_en(lat, lon)
            r_e = frames.geodetic_to_ecef(lat, lon, ch.h)

        # Euler-angle (yaw psi, pitch theta, roll phi) rates to body rates and their derivative
        sf, cf = np.sin(ch.phi), np.cos(ch.phi)
        st, ct = u, cos_theta
        phi_d, phi_dd = ch.phi_d, ch.phi_dd
        omega_lb_b = np.column_stack(
            [phi_d - psi_d * st, theta_d * cf + psi_d * ct * sf, -theta_d * sf + psi_d * ct * cf]
        )
        omega_lb_b_d = np.column_stack(
            [
                phi_dd - psi_dd * st - psi_d * theta_d * ct,
                theta_dd * cf - theta_d * phi_d * sf + psi_dd * ct * sf - psi_d * theta_d * st * sf + psi_d * phi_d * ct * cf,
                -theta_dd * sf - theta_d * phi_d * cf + psi_dd * ct * cf - psi_d * theta_d * st * cf - psi_d * phi_d * ct * sf,
            ]
        )

        C_lb = frames.C_nb_from_euler(ch.phi, np.arcsin(u), psi)
        omega_el_b = np.einsum("nji,nj->ni", C_lb, omega_el_l)
        return Motion(
            t_s=t,
            r_e=r_e,
            v_e=np.einsum("nij,nj->ni", C_el, v_l),
            C_eb=C_el @ C_lb,
            a_e=np.einsum("nij,nj->ni", C_el, v_l_d + np.cross(omega_el_l, v_l)),
            omega_eb_b=omega_lb_b + omega_el_b,
            omega_dot_eb_b=omega_lb_b_d
            + np.einsum("nji,nj->ni", C_lb, omega_el_l_d)
            - np.cross(omega_lb_b, omega_el_b),
        )


def _stops(p: _Pieces) -> np.ndarray:
    """Intervals at rest (pieces with no speed), merged, the tail's ending at ``inf`` (m, 2) [s]."""
    still = (p.V0 == 0.0) & (p.dV == 0.0)
    ends = p.t0 + np.where(np.arange(p.t0.size) == p.t0.size - 1, np.inf, p.T)
    out: list[list[float]] = []
    for a, b in zip(p.t0[still], ends[still]):
        if out and out[-1][1] == a:
            out[-1][1] = float(b)
        else:
            out.append([float(a), float(b)])
    return np.array(out, dtype=float).reshape(-1, 2)


def build_profile(start: Start, segments: Sequence[Segment], path: str = "rhumb") -> Profile:
    """Chain segments from a start state into a :class:`Profile`.

    Parameters
    ----------
    start : Start
    segments : sequence of Level, Turn, Climb, Accelerate, RoadTurn, Grade, Static
        Flown in order; each starts and ends wings level in level flight.
    path : {"rhumb", "geodesic"}
        Frame of the heading (:data:`PATHS`): ``"rhumb"`` keeps the true heading on
        straight legs, ``"geodesic"`` flies them along geodesics, across the poles if they lead there.

    Returns
    -------
    Profile

    Raises
    ------
    ConfigError
        For a segment of unknown kind, a turn, flat turn or grade at zero speed, a climb
        rate not below the speed, a speed change to below zero, a standstill entered
        moving, or (``"rhumb"``) a path that reaches the poles.
    """
    if not isinstance(start, Start):
        raise field_error("start", "a Start", start)
    if path not in PATHS:
        raise field_error("path", f"one of {list(PATHS)}", path)
    segments = tuple(segments)
    rows: list[tuple[float, ...]] = []  # t0, T, V0, dV, c0, dc, p0, dp, r0, dr, h0
    t, V, h = 0.0, start.speed_mps, start.h_m

    def piece(T: float, dV=0.0, c0=0.0, dc=0.0, p0=0.0, dp=0.0, r0=0.0, dr=0.0) -> None:
        nonlocal t, V, h
        if T > 0.0:
            rows.append((t, T, V, dV, c0, dc, p0, dp, r0, dr, h))
            t, V, h = t + T, V + dV, h + c0 * T + 0.5 * dc * T

    def climb(duration_s: float, rate_mps: float, transition_s: float) -> None:
        piece(transition_s, dc=rate_mps)
        piece(duration_s - 2.0 * transition_s, c0=rate_mps)
        piece(transition_s, c0=rate_mps, dc=-rate_mps)

    bounds = [0.0]
    for i, seg in enumerate(segments):
        name = f"segments[{i}]"
        if isinstance(seg, Level):
            piece(seg.duration_s)
        elif isinstance(seg, Static):
            if V != 0.0:
                raise field_error(name, "a standstill entered at speed 0 m/s (an accelerate to rest before it)", f"speed {V!r} m/s")
            piece(seg.duration_s)
        elif isinstance(seg, Turn):
            if V <= 0.0:
                raise field_error(f"{name}.heading_change_rad", "a turn flown at speed > 0 m/s", V)
            sign = math.copysign(1.0, seg.heading_change_rad)
            target = abs(seg.heading_change_rad)
            bank = seg.bank_rad
            if 2.0 * _heading_in_transition(bank, V, seg.transition_s) > target:
                bank = brentq(
                    lambda b: 2.0 * _heading_in_transition(b, V, seg.transition_s) - target, 0.0, bank, xtol=1e-15, rtol=1e-15
                )
            hold_s = (target - 2.0 * _heading_in_transition(bank, V, seg.transition_s)) * V / (G_TURN_MPS2 * math.tan(bank))
            piece(seg.transition_s, dp=sign * bank)
            piece(max(hold_s, 0.0), p0=sign * bank)
            piece(seg.transition_s, p0=sign * bank, dp=-sign * bank)
        elif isinstance(seg, RoadTurn):
            if V <= 0.0:
                raise field_error(f"{name}.heading_change_rad", "a turn driven at speed > 0 m/s", V)
            target = abs(seg.heading_change_rad)
            rate, hold_s = V / seg.radius_m, 0.0  # each ramp turns rate * transition_s / 2
            if rate * seg.transition_s < target:
                hold_s = target / rate - seg.transition_s
            else:
                rate = target / seg.transition_s
            rate_signed = math.copysign(rate, seg.heading_change_rad)
            piece(seg.transition_s, dr=rate_signed)
            piece(hold_s, r0=rate_signed)
            piece(seg.transition_s, r0=rate_signed, dr=-rate_signed)
        elif isinstance(seg, Climb):
            if abs(seg.rate_mps) >= V:
                raise field_error(f"{name}.rate_mps", f"|rate| below the speed {V!r} m/s", seg.rate_mps)
            climb(seg.duration_s, seg.rate_mps, seg.transition_s)
        elif isinstance(seg, Grade):
            if V <= 0.0:
                raise field_error(f"{name}.grade", "a grade driven at speed > 0 m/s", V)
            climb(seg.duration_s, V * math.sin(math.atan(seg.grade)), seg.transition_s)
        elif isinstance(seg, Accelerate):
            dV = seg.speed_change_mps
            if abs(V + dV) <= REST_TOL_MPS:  # to rest: exactly, whatever the rounding of the sums
                dV = -V
            if V + dV < 0.0:
                raise field_error(f"{name}.speed_change_mps", f">= {-V!r} m/s (final speed >= 0)", seg.speed_change_mps)
            piece(seg.duration_s, dV=dV)
        else:
            raise field_error(name, "a Level, Turn, Climb, Accelerate, RoadTurn, Grade or Static segment", seg)
        bounds.append(t)
    rows.append((t, 1.0, V, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, h))  # straight-and-level tail
    table = np.array(rows)
    pieces = _Pieces(*(np.ascontiguousarray(table[:, j]) for j in range(table.shape[1])))
    return Profile(start, segments, np.array(bounds), pieces, path)
