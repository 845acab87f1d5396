"""Exact truth kinematics of a flight profile built from segments.

Construction
------------
A profile is a chain of *pieces*; in each piece at most one of three channels changes
along the septic smooth step ``s(x) = 35x^4 - 84x^5 + 70x^6 - 20x^7`` (zero first,
second and third derivatives at both ends, so the chained channels are C^3):

* speed along the path ``V(t)`` (:class:`~aidnav.truth.segments.Accelerate`),
* vertical speed ``h_dot(t)`` (:class:`~aidnav.truth.segments.Climb`),
* bank ``phi(t)`` (:class:`~aidnav.truth.segments.Turn`).

Heading follows the coordinated-turn law ``psi_dot = g0 tan(phi) / V`` with
``g0`` = :data:`aidnav.units.G0`; pitch is the flight-path angle
``theta = asin(h_dot / V)``; roll is the bank. The NED velocity is
``v_n = (V cos(theta) cos(psi), V cos(theta) sin(psi), -h_dot)`` and the height is the
closed-form integral of ``h_dot``. Heading, geodetic latitude and longitude are
integrated on the WGS84 ellipsoid (``lat' = v_N / (M + h)``,
``lon' = v_E / ((N + h) cos(lat))``) by Chebyshev-Picard iteration
(:mod:`aidnav.truth.picard`) on sub-intervals of each piece, where everything is
analytic: the dense output is accurate to rounding (about 1e-16 rad, sub-micrometre).
Acceleration, angular rate and angular acceleration are then exact closed forms of that
state: ``a_e = C_en (v_n_dot + omega_en_n x v_n)``,
``omega_eb_b = omega_nb_b + C_bn omega_en_n`` with the Euler-angle rates, and their
time derivatives.

Beyond the last segment the vehicle flies on straight and level (constant heading,
speed and height); that tail is integrated on demand in fixed 60 s intervals, so a
value does not depend on which times were asked before.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from aidnav import earth, frames, units
from aidnav.errors import ConfigError, DataError, field_error
from aidnav.records import Motion
from aidnav.truth.picard import ChebyshevPicard, chebval_rows
from aidnav.truth.segments import Accelerate, Climb, Level, Segment, Start, Turn

G_TURN_MPS2 = units.G0
"""Gravity of the coordinated-turn law ``tan(bank) = V psi_dot / g`` [m/s^2]."""
MAX_INTERVAL_S = 60.0
"""Longest Chebyshev-Picard interval [s]; shorter where the motion needs it."""
MAX_ABS_LAT_RAD = math.radians(89.9)
"""The NED parametrisation is singular at the poles: paths must stay within this latitude."""

_PICARD = ChebyshevPicard(degree=24)
_ATOL = np.array([1e-15, 1e-16, 1e-16])  # heading, latitude, longitude [rad]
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
        h=p.h0[k] + p.c0[k] * (t - p.t0[k]) + dc * T * S,
    )


def _psi_dot(ch: _Channels) -> tuple[np.ndarray, np.ndarray]:
    """Coordinated-turn heading rate and its derivative [rad/s, rad/s^2]."""
    V = np.where(ch.V > 0.0, ch.V, 1.0)  # turns need V > 0; elsewhere tan(phi) = 0
    tan_phi = np.tan(ch.phi)
    psi_d = G_TURN_MPS2 * tan_phi / V
    psi_dd = G_TURN_MPS2 * (ch.phi_d / np.cos(ch.phi) ** 2 / V - tan_phi * ch.V_d / V**2)
    return psi_d, psi_dd


def _horizontal_speed(ch: _Channels) -> np.ndarray:
    return np.sqrt(np.maximum(ch.V**2 - ch.c**2, 0.0))


def _heading_in_transition(bank_rad: float, speed_mps: float, transition_s: float) -> float:
    """Heading change [rad] while the bank rolls between 0 and ``bank_rad`` along the smooth step."""
    s = smoothstep(_GL_X)[0]
    return G_TURN_MPS2 / speed_mps * transition_s * float(_GL_W @ np.tan(bank_rad * s))


class Profile:
    """Truth trajectory of a chained flight profile; evaluate it with :meth:`motion`.

    Build it with :func:`build_profile`. Time ``t_s = 0`` is the start; it is also the
    epoch at which ECI and ECEF coincide for the sensors (:func:`aidnav.frames.C_ie`).

    Attributes
    ----------
    start : Start
    segments : tuple of segments
    duration_s : float
        Sum of the segment durations [s].
    segment_bounds_s : (len(segments) + 1,) ndarray
        Start time of each segment and the end of the last [s].
    breakpoints_s : (k,) ndarray
        Times [s] where a channel starts or stops changing (segment ends and the ends of
        turn and climb transitions); the channels are C^3 there and the motion is
        analytic in between.
    """

    def __init__(self, start: Start, segments: tuple[Segment, ...], segment_bounds_s: np.ndarray, pieces: _Pieces):
        self.start = start
        self.segments = segments
        self._p = pieces
        self.duration_s = float(pieces.t0[-1])
        self.segment_bounds_s = np.array(segment_bounds_s, dtype=float)
        self.breakpoints_s = np.array(pieces.t0[1:], dtype=float)
        self.segment_bounds_s.setflags(write=False)
        self.breakpoints_s.setflags(write=False)
        self._a: list[float] = []
        self._b: list[float] = []
        self._coef: list[np.ndarray] = []
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._y_end = np.array([start.heading_rad, start.lat_rad, start.lon_rad])
        for k in range(len(pieces.t0) - 1):
            self._integrate(k, float(pieces.t0[k]), float(pieces.t0[k] + pieces.T[k]))

    def __repr__(self) -> str:
        return f"Profile(duration_s={self.duration_s!r}, segments={len(self.segments)}, intervals={len(self._a)})"

    # -- integration of heading, latitude and longitude --------------------------------

    def _rhs(self, k: int):
        """Right-hand side ``d(psi, lat, lon)/dt`` inside piece ``k``."""
        p = self._p

        def f(t: np.ndarray, Y: np.ndarray) -> np.ndarray:
            ch = _channels(p, np.full(t.shape, k), t)
            psi, lat = Y[:, 0], Y[:, 1]
            r_m, r_n = earth.radii_of_curvature(lat)
            v_h = _horizontal_speed(ch)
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
            coef, resolved = _PICARD.solve(f, lo, hi, self._y_end, _ATOL)
            if not resolved:
                if hi - lo < 1e-3:
                    raise RuntimeError(f"Profile: the Chebyshev series does not resolve the motion on [{lo!r}, {hi!r}] s")
                mid = 0.5 * (lo + hi)
                stack += [(mid, hi), (lo, mid)]
                continue
            y = coef.sum(axis=0)  # the series at tau = 1
            if abs(y[1]) > MAX_ABS_LAT_RAD:
                raise ConfigError(
                    f"trajectory.segments: expected a path within +-{math.degrees(MAX_ABS_LAT_RAD):.1f} deg latitude, "
                    f"got {math.degrees(y[1]):.4f} deg at t = {hi:.3f} s"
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

    def _state(self, t_s) -> tuple[np.ndarray, _Channels, np.ndarray, np.ndarray, np.ndarray]:
        """Times, channels and integrated heading, latitude, longitude at ``t_s``."""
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
        return t, _channels(self._p, k, t), y[:, 0], y[:, 1], y[:, 2]

    def geodetic(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Geodetic latitude, longitude (wrapped to [-pi, pi)) [rad] and ellipsoidal height [m].

        Parameters
        ----------
        t_s : (n,) array_like
            Times >= 0 [s], in any order.
        """
        _, ch, _, lat, lon = self._state(t_s)
        return lat, (lon + math.pi) % (2.0 * math.pi) - math.pi, ch.h

    def motion(self, t_s) -> Motion:
        """Exact kinematics at ``t_s``.

        Parameters
        ----------
        t_s : (n,) array_like
            Strictly increasing times >= 0 [s]; beyond :attr:`duration_s` the vehicle
            flies on straight and level.

        Returns
        -------
        Motion
            ECEF position, velocity and acceleration, ``C_eb``, ``omega_eb_b`` and its
            time derivative.
        """
        t, ch, psi, lat, lon = self._state(t_s)
        psi_d, psi_dd = _psi_dot(ch)

        # pitch = flight-path angle, from u = sin(theta) = h_dot / V
        V = np.where(ch.V > 0.0, ch.V, 1.0)  # h_dot = 0 wherever V can reach 0
        u = ch.c / V
        u_d = ch.c_d / V - ch.c * ch.V_d / V**2
        u_dd = ch.c_dd / V - (2.0 * ch.c_d * ch.V_d + ch.c * ch.V_dd) / V**2 + 2.0 * ch.c * ch.V_d**2 / V**3
        cos_theta = np.sqrt(1.0 - u * u)
        theta_d = u_d / cos_theta
        theta_dd = u_dd / cos_theta + u * u_d**2 / cos_theta**3

        # NED velocity and its derivative
        v_h = ch.V * cos_theta
        v_h_d = ch.V_d * cos_theta - ch.c * theta_d
        cp, sp = np.cos(psi), np.sin(psi)
        v_n = np.column_stack([v_h * cp, v_h * sp, -ch.c])
        v_n_d = np.column_stack([v_h_d * cp - v_h * sp * psi_d, v_h_d * sp + v_h * cp * psi_d, -ch.c_d])

        # transport rate and its derivative
        sl, cl = np.sin(lat), np.cos(lat)
        r_m, r_n = earth.radii_of_curvature(lat)
        w2 = 1.0 - earth.E2 * sl**2
        R_m, R_n = r_m + ch.h, r_n + ch.h
        lat_d = v_n[:, 0] / R_m
        R_m_d = 3.0 * r_m * earth.E2 * sl * cl / w2 * lat_d + ch.c
        R_n_d = r_n * earth.E2 * sl * cl / w2 * lat_d + ch.c
        tan_lat = sl / cl
        vN, vE = v_n[:, 0], v_n[:, 1]
        vN_d, vE_d = v_n_d[:, 0], v_n_d[:, 1]
        omega_en_n = np.column_stack([vE / R_n, -vN / R_m, -vE * tan_lat / R_n])
        omega_en_n_d = np.column_stack(
            [
                vE_d / R_n - vE * R_n_d / R_n**2,
                -vN_d / R_m + vN * R_m_d / R_m**2,
                -(vE_d * tan_lat + vE * lat_d / cl**2) / R_n + vE * tan_lat * R_n_d / R_n**2,
            ]
        )

        # Euler-angle (yaw psi, pitch theta, roll phi) rates to body rates and their derivative
        sf, cf = np.sin(ch.phi), np.cos(ch.phi)
        st, ct = u, cos_theta
        phi_d, phi_dd = ch.phi_d, ch.phi_dd
        omega_nb_b = np.column_stack(
            [phi_d - psi_d * st, theta_d * cf + psi_d * ct * sf, -theta_d * sf + psi_d * ct * cf]
        )
        omega_nb_b_d = np.column_stack(
            [
                phi_dd - psi_dd * st - psi_d * theta_d * ct,
                theta_dd * cf - theta_d * phi_d * sf + psi_dd * ct * sf - psi_d * theta_d * st * sf + psi_d * phi_d * ct * cf,
                -theta_dd * sf - theta_d * phi_d * cf + psi_dd * ct * cf - psi_d * theta_d * st * cf - psi_d * phi_d * ct * sf,
            ]
        )

        C_en = frames.C_en(lat, lon)
        C_nb = frames.C_nb_from_euler(ch.phi, np.arcsin(u), psi)
        omega_en_b = np.einsum("nji,nj->ni", C_nb, omega_en_n)
        return Motion(
            t_s=t,
            r_e=frames.geodetic_to_ecef(lat, lon, ch.h),
            v_e=np.einsum("nij,nj->ni", C_en, v_n),
            C_eb=C_en @ C_nb,
            a_e=np.einsum("nij,nj->ni", C_en, v_n_d + np.cross(omega_en_n, v_n)),
            omega_eb_b=omega_nb_b + omega_en_b,
            omega_dot_eb_b=omega_nb_b_d
            + np.einsum("nji,nj->ni", C_nb, omega_en_n_d)
            - np.cross(omega_nb_b, omega_en_b),
        )


def build_profile(start: Start, segments: Sequence[Segment]) -> Profile:
    """Chain segments from a start state into a :class:`Profile`.

    Parameters
    ----------
    start : Start
    segments : sequence of Level, Turn, Climb, Accelerate
        Flown in order; each starts and ends wings level in level flight.

    Returns
    -------
    Profile

    Raises
    ------
    ConfigError
        For a segment of unknown kind, a turn at zero speed, a climb rate not below the
        speed, a speed change to below zero, or a path that reaches the poles.
    """
    if not isinstance(start, Start):
        raise field_error("start", "a Start", start)
    segments = tuple(segments)
    rows: list[tuple[float, ...]] = []  # t0, T, V0, dV, c0, dc, p0, dp, h0
    t, V, h = 0.0, start.speed_mps, start.h_m

    def piece(T: float, dV: float = 0.0, c0: float = 0.0, dc: float = 0.0, p0: float = 0.0, dp: float = 0.0) -> None:
        nonlocal t, V, h
        if T > 0.0:
            rows.append((t, T, V, dV, c0, dc, p0, dp, h))
            t, V, h = t + T, V + dV, h + c0 * T + 0.5 * dc * T

    bounds = [0.0]
    for i, seg in enumerate(segments):
        name = f"segments[{i}]"
        if isinstance(seg, Level):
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
        elif isinstance(seg, Climb):
            if abs(seg.rate_mps) >= V:
                raise field_error(f"{name}.rate_mps", f"|rate| below the speed {V!r} m/s", seg.rate_mps)
            piece(seg.transition_s, dc=seg.rate_mps)
            piece(seg.duration_s - 2.0 * seg.transition_s, c0=seg.rate_mps)
            piece(seg.transition_s, c0=seg.rate_mps, dc=-seg.rate_mps)
        elif isinstance(seg, Accelerate):
            if V + seg.speed_change_mps < 0.0:
                raise field_error(f"{name}.speed_change_mps", f">= {-V!r} m/s (final speed >= 0)", seg.speed_change_mps)
            piece(seg.duration_s, dV=seg.speed_change_mps)
        else:
            raise field_error(name, "a Level, Turn, Climb or Accelerate segment", seg)
        bounds.append(t)
    rows.append((t, 1.0, V, 0.0, 0.0, 0.0, 0.0, 0.0, h))  # straight-and-level tail
    table = np.array(rows)
    return Profile(start, segments, np.array(bounds), _Pieces(*(np.ascontiguousarray(table[:, j]) for j in range(table.shape[1]))))
