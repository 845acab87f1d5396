"""Profile segments: the start state and the manoeuvres flown (or driven) in sequence.

Every record is a frozen dataclass in SI units and radians, validated on construction
(a bad value raises :class:`aidnav.errors.ConfigError` naming the field). A segment
starts and ends wings level, in level flight; :func:`aidnav.truth.build_profile`
chains them from a :class:`Start`.

The aircraft segments are :class:`Level`, :class:`Turn`, :class:`Climb` and
:class:`Accelerate`. A ground vehicle uses :class:`Level` and :class:`Accelerate` too
(straight road, speed changes and stops), with :class:`RoadTurn` (a flat turn of given
radius), :class:`Grade` (a hill) and :class:`Static` (standing still). On every segment the
body x axis lies along the velocity and the bank is that of a coordinated turn (zero
on the ground segments): a ground vehicle has no sideslip and no vertical velocity in
its body frame, ``v_b = (V, 0, 0)``, unless :mod:`aidnav.truth.ride` gives it the ride of a
real car.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from aidnav.errors import field_error

MAX_BANK_RAD = math.radians(80.0)
"""Largest accepted bank angle [rad] (load factor 5.8): the turn model is kinematic and
the heading integral loses its spectral accuracy as the bank approaches 90 deg."""
REST_TOL_MPS = 1e-9
"""An :class:`Accelerate` ending within this of 0 m/s ends at rest exactly [m/s] (sums of
speed changes round)."""


def _check(obj, name: str, ok, expected: str) -> None:
    """Convert field ``name`` to float and raise a ConfigError unless ``ok(value)`` holds."""
    raw = getattr(obj, name)
    try:
        value = float(raw)
    except (TypeError, ValueError):
        raise field_error(f"{type(obj).__name__}.{name}", "a real number", raw) from None
    if not math.isfinite(value) or not ok(value):
        raise field_error(f"{type(obj).__name__}.{name}", expected, raw)
    object.__setattr__(obj, name, value)


def _check_ramps(obj) -> None:
    """A segment with a ramp in and a ramp out: ``transition_s > 0`` and ``duration_s >= 2 transition_s``."""
    _check(obj, "transition_s", _positive, "> 0 s")
    _check(obj, "duration_s", lambda x: x >= 2.0 * obj.transition_s, f">= 2 * transition_s = {2.0 * obj.transition_s!r} s")


def _positive(x: float) -> bool:
    return x > 0.0


def _any(x: float) -> bool:
    return True


@dataclass(frozen=True)
class Start:
    """Initial state of a profile: wings level, level flight.

    Attributes
    ----------
    lat_rad, lon_rad : float
        Geodetic latitude in (-pi/2, pi/2) and longitude [rad], WGS84.
    h_m : float
        Ellipsoidal height [m].
    heading_rad : float
        True heading, clockwise from north [rad]; with no wind it is the track.
    speed_mps : float
        Speed along the path [m/s], >= 0 (0 gives a stationary vehicle).
    """

    lat_rad: float
    lon_rad: float
    h_m: float
    heading_rad: float
    speed_mps: float

    def __post_init__(self):
        _check(self, "lat_rad", lambda x: abs(x) < math.pi / 2, "a latitude in (-pi/2, pi/2) rad")
        _check(self, "lon_rad", _any, "a finite longitude [rad]")
        _check(self, "h_m", _any, "a finite height [m]")
        _check(self, "heading_rad", _any, "a finite heading [rad]")
        _check(self, "speed_mps", lambda x: x >= 0.0, ">= 0 m/s")


@dataclass(frozen=True)
class Level:
    """Straight and level flight at constant speed and heading (a rhumb line).

    Attributes
    ----------
    duration_s : float
        > 0 [s].
    """

    duration_s: float

    def __post_init__(self):
        _check(self, "duration_s", _positive, "> 0 s")


@dataclass(frozen=True)
class Turn:
    """Coordinated level turn: ``tan(bank) = V psi_dot / g0`` with ``g0`` = :data:`aidnav.units.G0`.

    The bank rolls in and out along a smooth step over ``transition_s`` each, so roll
    rate and roll acceleration are continuous. The duration follows from the speed,
    the bank and the heading change. A heading change too small to reach ``bank_rad``
    with two transitions is flown with a lower peak bank (roll-in straight into roll-out).

    Attributes
    ----------
    heading_change_rad : float
        Signed heading change [rad], != 0; > 0 turns right (clockwise seen from above).
    bank_rad : float
        Bank magnitude [rad] in (0, :data:`MAX_BANK_RAD`]; its sign follows the heading change.
    transition_s : float
        Roll-in and roll-out time [s], > 0.
    """

    heading_change_rad: float
    bank_rad: float
    transition_s: float = 5.0

    def __post_init__(self):
        _check(self, "heading_change_rad", lambda x: x != 0.0, "a non-zero heading change [rad]")
        _check(self, "bank_rad", lambda x: 0.0 < x <= MAX_BANK_RAD, f"a bank magnitude in (0, {MAX_BANK_RAD:.6f}] rad")
        _check(self, "transition_s", _positive, "> 0 s")


@dataclass(frozen=True)
class Climb:
    """Climb (or descent) at a vertical speed, with smooth ramps in and out, ending level.

    The speed along the path is kept; the pitch is the flight-path angle
    ``asin(h_dot / V)``. The height gained is ``rate_mps * (duration_s - transition_s)``.

    Attributes
    ----------
    duration_s : float
        Total duration including both ramps [s], >= 2 ``transition_s``.
    rate_mps : float
        Vertical speed on the plateau [m/s], > 0 up; ``|rate_mps|`` must be below the speed.
    transition_s : float
        Duration of each ramp [s], > 0.
    """

    duration_s: float
    rate_mps: float
    transition_s: float = 10.0

    def __post_init__(self):
        _check_ramps(self)
        _check(self, "rate_mps", _any, "a finite vertical speed [m/s]")


@dataclass(frozen=True)
class Accelerate:
    """Level, straight speed change along a smooth step over the whole duration.

    Attributes
    ----------
    duration_s : float
        > 0 [s].
    speed_change_mps : float
        Signed speed change [m/s]; the final speed must be >= 0.
    """

    duration_s: float
    speed_change_mps: float

    def __post_init__(self):
        _check(self, "duration_s", _positive, "> 0 s")
        _check(self, "speed_change_mps", _any, "a finite speed change [m/s]")


@dataclass(frozen=True)
class RoadTurn:
    """Flat turn of a ground vehicle: no bank, no sideslip, at the speed it is entered with.

    The yaw rate ramps along the smooth step to ``V / radius_m`` over ``transition_s``,
    holds, and ramps back to zero over ``transition_s``; a heading change too small for
    both ramps is driven at a lower peak rate (ramp-in straight into ramp-out).

    Attributes
    ----------
    heading_change_rad : float
        Signed heading change [rad], != 0; > 0 turns right.
    radius_m : float
        Turn radius of the steady part [m], > 0 (lateral acceleration ``V^2 / radius_m``).
    transition_s : float
        Ramp-in and ramp-out time [s], > 0.
    """

    heading_change_rad: float
    radius_m: float
    transition_s: float = 2.0

    def __post_init__(self):
        _check(self, "heading_change_rad", lambda x: x != 0.0, "a non-zero heading change [rad]")
        _check(self, "radius_m", _positive, "> 0 m")
        _check(self, "transition_s", _positive, "> 0 s")


@dataclass(frozen=True)
class Grade:
    """A hill at constant speed: the road grade ramps in, holds and ramps out, ending level.

    It is a :class:`Climb` at the vertical speed ``V sin(atan(grade))``: the pitch is the
    grade angle ``atan(grade)`` on the plateau.

    Attributes
    ----------
    duration_s : float
        Total duration including both ramps [s], >= 2 ``transition_s``.
    grade : float
        Rise over run of the plateau, in (-1, 1); > 0 uphill.
    transition_s : float
        Duration of each ramp [s], > 0.
    """

    duration_s: float
    grade: float
    transition_s: float = 5.0

    def __post_init__(self):
        _check_ramps(self)
        _check(self, "grade", lambda x: abs(x) < 1.0, "a grade (rise over run) in (-1, 1)")


@dataclass(frozen=True)
class Static:
    """Standing still for ``duration_s`` [s] (> 0): zero velocity and zero angular rate
    relative to the Earth. The speed must already be zero (an :class:`Accelerate` to rest)."""

    duration_s: float

    def __post_init__(self):
        _check(self, "duration_s", _positive, "> 0 s")


Segment = Level | Turn | Climb | Accelerate | RoadTurn | Grade | Static
"""Any profile segment."""
