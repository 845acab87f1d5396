r"""The ride of a ground vehicle: sideslip and suspension on the move, creep at rest.

A profile of segments (:mod:`aidnav.truth.profiles`) has no sideslip and no vertical velocity
in its body frame and stands exactly still at its stops. A :class:`Ride` gives the body what a
real car has: a displacement ``d`` in its own axes (x forward, y right, z down),

``r_e = r0_e + C_eb d``,
``v_e = v0_e + C_eb (u + omega x d)``,
``a_e = a0_e + C_eb (u_dot + 2 omega x u + omega_dot x d + omega x (omega x d))``,

with ``u = d_dot`` and ``omega``, ``omega_dot`` the profile's ``omega_eb_b`` and its rate; the
attitude, angular rate and angular acceleration stay the profile's, so the motion is as
exact as the profile's and an ideal IMU on it reproduces it. The body velocity gains
``u + omega x d`` (the second term is the turn rate times the displacement: micrometres per
second on a straight road).

The velocity ``u`` of each axis is white noise on knots ``t_k = k dt``: independent
``N(0, sigma_k^2)`` values, blended between consecutive knots along the septic smooth step
``s`` of the profiles (``u = u_k + (u_{k+1} - u_k) s(x)``, ``x = t / dt - k``: C^3, its
integral ``d`` in closed form). Sampled at the knots it is white with exactly the sigmas
below; between them its variance dips to half at the midpoints, and over long times the
displacement is a random walk of ``sigma^2 dt`` [m^2/s] per axis. Two such processes add up:

* on the move (``interval_s``): lateral and vertical velocity, ``lateral_sigma_mps`` and
  ``vertical_sigma_mps`` scaled by ``min(1, V / full_speed_mps)`` at the knot's speed ``V``
  (tyre sideslip and suspension travel, none at rest);
* at rest (``creep_interval_s``): ``creep_sigma_mps`` on each axis at the knots where the
  profile stands still (creep and rocking of a parked car; nothing on the move).

The defaults are the statistics the non-holonomic constraint and the zero-velocity update
assume (:mod:`aidnav.estimation.vehicle_aids`, :mod:`aidnav.io.schema_aids`): their epochs
fall on these knots (the constraint every :data:`NHC_INTERVAL_S` from the start, the ZUPT on
the multiples of :data:`ZUPT_INTERVAL_S` inside a stop), where the ride's velocity is the
white noise of their R. A white lateral velocity of 0.1 m/s at 10 Hz is a rough road: 1.8 m/s^2
RMS of lateral and vertical acceleration between the knots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aidnav.errors import field_error
from aidnav.records import Motion
from aidnav.truth.profiles import Profile, smoothstep
from aidnav.truth.segments import REST_TOL_MPS, _check

NHC_SIGMA_MPS = 0.1
"""Lateral and vertical velocity of a car on the move [m/s] (sideslip, suspension): the ride's
default and the non-holonomic constraint's default sigma."""
NHC_INTERVAL_S = 0.1
"""Knot spacing of the ride on the move [s]: the non-holonomic constraint's default interval."""
ZUPT_SIGMA_MPS = 0.01
"""Velocity of a parked car per axis [m/s] (creep, rocking): the ride's default at rest and the
zero-velocity update's default sigma."""
ZUPT_INTERVAL_S = 0.5
"""Knot spacing of the ride at rest [s]: the default spacing of the ZUPT and ZARU epochs."""


@dataclass(frozen=True)
class Ride:
    """Parameters of the ride (see the module docstring); SI units.

    Attributes
    ----------
    lateral_sigma_mps, vertical_sigma_mps : float
        Sigma of the body's lateral and vertical velocity on the move [m/s], >= 0.
    interval_s : float
        Knot spacing on the move [s], > 0.
    full_speed_mps : float
        Speed from which the lateral and vertical sigmas are whole [m/s], > 0 (below it they
        shrink in proportion).
    creep_sigma_mps : float
        Sigma of the velocity at rest, per body axis [m/s], >= 0.
    creep_interval_s : float
        Knot spacing at rest [s], > 0.
    """

    lateral_sigma_mps: float = NHC_SIGMA_MPS
    vertical_sigma_mps: float = NHC_SIGMA_MPS
    interval_s: float = NHC_INTERVAL_S
    full_speed_mps: float = 1.0
    creep_sigma_mps: float = ZUPT_SIGMA_MPS
    creep_interval_s: float = ZUPT_INTERVAL_S

    def __post_init__(self):
        for name in ("lateral_sigma_mps", "vertical_sigma_mps", "creep_sigma_mps"):
            _check(self, name, lambda x: x >= 0.0, ">= 0 m/s")
        for name, unit in (("interval_s", "s"), ("full_speed_mps", "m/s"), ("creep_interval_s", "s")):
            _check(self, name, lambda x: x > 0.0, f"> 0 {unit}")


class _KnotWhite:
    """Body velocity white on knots ``k dt``, smooth-step blended, with its integral (see the
    module docstring); knots are drawn in order as later times are asked for, so a value does
    not depend on which times were asked before."""

    def __init__(self, dt: float, sigma_b: np.ndarray, gain, rng: np.random.Generator):
        self.dt, self.sigma_b, self.gain, self.rng = dt, sigma_b, gain, rng
        self.w = np.zeros((0, 3))  # velocity at the knots [m/s], body axes
        self.c = np.zeros((0, 3))  # displacement at the knots [m]

    def _extend_to(self, t_max: float) -> None:
        n = int(math.floor(t_max / self.dt)) + 2
        if n <= len(self.w):
            return
        n = max(n, 2 * len(self.w), 64)
        k = np.arange(len(self.w), n)
        w = self.rng.standard_normal((k.size, 3)) * self.sigma_b * self.gain(k * self.dt)[:, None]
        w_all = np.vstack([self.w, w])
        prev = self.w[-1:] if len(self.w) else w[:1]
        steps = 0.5 * self.dt * (np.vstack([prev, w[:-1]]) + w)
        c0 = self.c[-1] if len(self.c) else np.zeros(3)
        if not len(self.w):
            steps[0] = 0.0
        self.w, self.c = w_all, np.vstack([self.c, c0 + np.cumsum(steps, axis=0)])

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Displacement [m], velocity [m/s] and acceleration [m/s^2] at ``t`` (n,), body axes."""
        self._extend_to(float(t.max()))
        k = np.minimum(np.floor(t / self.dt).astype(int), len(self.w) - 2)
        x = (t / self.dt - k)[:, None]
        s, ds, _, S = smoothstep(x)
        w0, dw = self.w[k], self.w[k + 1] - self.w[k]
        return self.c[k] + self.dt * (w0 * x + dw * S), w0 + dw * s, dw * ds / self.dt


class RiddenProfile:
    """A :class:`~aidnav.truth.Profile` with a :class:`Ride`: evaluate it with :meth:`motion`.

    Parameters
    ----------
    profile : Profile
    ride : Ride
    rng : numpy.random.Generator
        Draws the knots (two independent streams are spawned from it: on the move, at rest).

    Attributes
    ----------
    profile : Profile
        The motion without the ride; its ``stops_s`` are the stops (the car creeps there).
    ride : Ride
    duration_s : float
        The profile's.
    """

    def __init__(self, profile: Profile, ride: Ride, rng: np.random.Generator):
        if not isinstance(profile, Profile):
            raise field_error("trajectory.ride", "a trajectory of start and segments", type(profile).__name__)
        self.profile, self.ride, self.duration_s = profile, ride, profile.duration_s
        move, rest = (np.random.default_rng(s) for s in rng.integers(2**63, size=2))

        def speed(t):
            return np.linalg.norm(profile.motion(t).v_e, axis=1)

        self._parts = (
            _KnotWhite(ride.interval_s, np.array([0.0, ride.lateral_sigma_mps, ride.vertical_sigma_mps]),
                       lambda t: np.minimum(1.0, speed(t) / ride.full_speed_mps), move),
            _KnotWhite(ride.creep_interval_s, np.full(3, ride.creep_sigma_mps), lambda t: (speed(t) < REST_TOL_MPS).astype(float), rest),
        )  # fmt: skip

    def __repr__(self) -> str:
        return f"RiddenProfile({self.profile!r}, {self.ride!r})"

    @property
    def stops_s(self) -> np.ndarray:
        """The profile's intervals at rest (m, 2) [s]."""
        return self.profile.stops_s

    def motion(self, t_s) -> Motion:
        """Exact kinematics at ``t_s`` (strictly increasing times >= 0 [s]), the ride included."""
        m = self.profile.motion(t_s)
        d, u, u_d = (sum(parts) for parts in zip(*(p.at(m.t_s) for p in self._parts)))
        w, w_d, C = m.omega_eb_b, m.omega_dot_eb_b, m.C_eb
        v_b = u + np.cross(w, d)
        a_b = u_d + 2.0 * np.cross(w, u) + np.cross(w_d, d) + np.cross(w, np.cross(w, d))
        r_e, v_e, a_e = (x_e + np.einsum("nij,nj->ni", C, x_b) for x_e, x_b in ((m.r_e, d), (m.v_e, v_b), (m.a_e, a_b)))
        return Motion(t_s=m.t_s, r_e=r_e, v_e=v_e, C_eb=C, a_e=a_e, omega_eb_b=w, omega_dot_eb_b=w_d)
