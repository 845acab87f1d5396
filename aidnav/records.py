"""Frozen records passed between stages (truth -> sensors -> estimators -> analysis).

Every record is a frozen dataclass of time-first arrays. Construction validates
shapes, finiteness and strictly increasing time, so a record in hand is usable.
Arrays are made read-only so that no stage can change what another produced.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Literal

import numpy as np

from aidnav import frames

from aidnav.errors import DataError


def _freeze(obj, name: str, shape_tail: tuple[int, ...], n: int | None) -> int:
    """Validate one array field of a record, make it read-only and return its length."""
    a = np.asarray(getattr(obj, name), dtype=float)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        raise DataError(f"{type(obj).__name__}.{name}: expected shape (n, {', '.join(map(str, shape_tail))}), got {a.shape}")
    if n is not None and a.shape[0] != n:
        raise DataError(f"{type(obj).__name__}.{name}: expected {n} samples (as t_s), got {a.shape[0]}")
    bad = ~np.isfinite(a.reshape(a.shape[0], int(np.prod(shape_tail)))).all(axis=1)
    if bad.any():
        raise DataError(f"{type(obj).__name__}.{name}: expected finite values, got a non-finite sample at index {int(np.argmax(bad))}")
    a = np.array(a, copy=True)
    a.setflags(write=False)
    object.__setattr__(obj, name, a)
    return a.shape[0]


def _check_time(obj) -> int:
    n = _freeze(obj, "t_s", (), None)
    if n >= 2:
        dt = np.diff(obj.t_s)
        if (dt <= 0).any():
            k = int(np.argmax(dt <= 0)) + 1
            raise DataError(
                f"{type(obj).__name__}.t_s: expected strictly increasing time, got t[{k}]={float(obj.t_s[k])!r} after t[{k - 1}]={float(obj.t_s[k - 1])!r}"
            )
    return n


class FrozenArrays:
    """Mixin for frozen dataclasses whose every field is an array: each is stored as a
    read-only float copy (realised sensor errors, sample-time pairs, ...)."""

    def __post_init__(self):
        for f in fields(self):
            a = np.array(getattr(self, f.name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, f.name, a)


class _Record:
    """Mixin: validate every array field declared in ``_shapes`` after construction."""

    _shapes: dict[str, tuple[int, ...]] = {}

    def __post_init__(self):
        n = _check_time(self)
        for f in fields(self):
            if f.name in self._shapes:
                _freeze(self, f.name, self._shapes[f.name], n)

    def __len__(self) -> int:
        return len(self.t_s)

    def take(self, sel):
        """The same record at the samples ``sel`` (indices, a slice or a boolean mask); the
        fields that are not time series (a gradiometer's mounting) are kept."""
        return replace(self, t_s=self.t_s[sel], **{name: getattr(self, name)[sel] for name in self._shapes})


def nearest_sample(t_s: np.ndarray, t_query) -> np.ndarray:
    """Index of the sample of ``t_s`` (increasing, at least 2) nearest each of ``t_query``
    (ties to the earlier one)."""
    t_query = np.asarray(t_query, dtype=float)
    j = np.clip(np.searchsorted(t_s, t_query), 1, len(t_s) - 1)
    return np.where(np.abs(t_s[j - 1] - t_query) <= np.abs(t_s[j] - t_query), j - 1, j)


@dataclass(frozen=True, eq=False)
class Trajectory(_Record):
    """Navigation states in ECEF: truth or estimate.

    Attributes
    ----------
    t_s : (n,) time [s]
    r_e : (n, 3) position [m], ECEF
    v_e : (n, 3) velocity relative to the Earth, ``d r_e / dt`` [m/s], ECEF
    C_eb : (n, 3, 3) body-to-ECEF rotation
    """

    t_s: np.ndarray
    r_e: np.ndarray
    v_e: np.ndarray
    C_eb: np.ndarray

    _shapes = {"r_e": (3,), "v_e": (3,), "C_eb": (3, 3)}


@dataclass(frozen=True, eq=False)
class Motion(Trajectory):
    """Exact truth kinematics: a :class:`Trajectory` with its derivatives.

    Attributes
    ----------
    a_e : (n, 3) ``d^2 r_e / dt^2`` [m/s^2], ECEF (coordinate acceleration in the rotating frame)
    omega_eb_b : (n, 3) angular rate of b relative to e [rad/s], body axes
    omega_dot_eb_b : (n, 3) ``d omega_eb_b / dt`` [rad/s^2], body axes
    """

    a_e: np.ndarray
    omega_eb_b: np.ndarray
    omega_dot_eb_b: np.ndarray

    _shapes = {**Trajectory._shapes, "a_e": (3,), "omega_eb_b": (3,), "omega_dot_eb_b": (3,)}


@dataclass(frozen=True, eq=False)
class ImuSamples(_Record):
    """Strapdown IMU output sampled at instants ``t_s`` (not integrated increments).

    Attributes
    ----------
    t_s : (n,) sample times [s]
    f_b : (n, 3) specific force [m/s^2], body axes
    omega_ib_b : (n, 3) angular rate of b relative to i [rad/s], body axes
    """

    t_s: np.ndarray
    f_b: np.ndarray
    omega_ib_b: np.ndarray

    _shapes = {"f_b": (3,), "omega_ib_b": (3,)}


@dataclass(frozen=True, eq=False)
class GradiometerSamples(_Record):
    """Gravity-gradiometer output: the sensed tensor in the instrument frame m.

    The sensed tensor is ``G_m = C_me (Gamma_e) C_em - (dOmega_im/dt + Omega_im Omega_im)``
    with ``Gamma`` the gravitation tensor and ``Omega_im`` the skew matrix of the
    inertial angular rate of the instrument frame (the report's eq. 4.8). An
    inertially stabilised unit has ``Omega_im = 0`` and senses ``Gamma`` alone.

    Attributes
    ----------
    t_s : (n,) sample times [s]
    G_m : (n, 3, 3) sensed tensor [1/s^2], instrument axes
    mounting : "body" or "stabilised"
    C_bm : (3, 3) instrument-to-body rotation, for ``mounting == "body"``
    C_im : (3, 3) instrument-to-ECI rotation (constant), for ``mounting == "stabilised"``
    """

    t_s: np.ndarray
    G_m: np.ndarray
    mounting: Literal["body", "stabilised"] = "body"
    C_bm: np.ndarray = None  # type: ignore[assignment]
    C_im: np.ndarray = None  # type: ignore[assignment]

    _shapes = {"G_m": (3, 3)}

    def __post_init__(self):
        super().__post_init__()
        if self.mounting not in ("body", "stabilised"):
            raise DataError(f"GradiometerSamples.mounting: expected 'body' or 'stabilised', got {self.mounting!r}")
        for name in ("C_bm", "C_im"):
            C = np.eye(3) if getattr(self, name) is None else np.array(getattr(self, name), dtype=float)
            if C.shape != (3, 3) or not np.allclose(C @ C.T, np.eye(3), atol=1e-9):
                raise DataError(f"GradiometerSamples.{name}: expected a 3x3 rotation matrix, got {C!r}")
            C.setflags(write=False)
            object.__setattr__(self, name, C)

    def C_em_at(self, t_s, C_eb) -> np.ndarray:
        """Instrument-to-ECEF rotation: ``C_eb C_bm`` (body) or ``C_ie(t_s)^T C_im`` (stabilised).

        Parameters
        ----------
        t_s : float or (k,) array_like
            Times [s] (stabilised mounting).
        C_eb : (3, 3) or (k, 3, 3) array_like
            Body-to-ECEF attitude at those times (body mounting).
        """
        if self.mounting == "body":
            return np.asarray(C_eb, dtype=float) @ self.C_bm
        return np.swapaxes(frames.C_ie(t_s), -1, -2) @ self.C_im


@dataclass(frozen=True, eq=False)
class BaroSamples(_Record):
    """Barometric altimeter output.

    Attributes
    ----------
    t_s : (n,) sample times [s]
    h_m : (n,) height above the WGS84 ellipsoid [m]
    """

    t_s: np.ndarray
    h_m: np.ndarray

    _shapes = {"h_m": ()}


@dataclass(frozen=True, eq=False)
class PositionFixes(_Record):
    """Position fixes with their standard deviations.

    Attributes
    ----------
    t_s : (n,) fix times [s]
    r_e : (n, 3) measured position [m], ECEF
    sigma_n_m : (n, 3) one-sigma error per local axis (north, east, down) [m]
    """

    t_s: np.ndarray
    r_e: np.ndarray
    sigma_n_m: np.ndarray

    _shapes = {"r_e": (3,), "sigma_n_m": (3,)}


@dataclass(frozen=True, eq=False)
class GnssVelocity(FrozenArrays):
    """Velocity of the GNSS antenna relative to the Earth, NED.

    Attributes
    ----------
    t_s : (n,) epochs [s]
    v_n_mps : (n, 3) velocity, north-east-down [m/s]
    sigma_v_n_mps : (n, 3) one-sigma per axis [m/s]
    """

    t_s: np.ndarray
    v_n_mps: np.ndarray
    sigma_v_n_mps: np.ndarray

    @property
    def speed_mps(self) -> np.ndarray:
        """Horizontal speed [m/s]."""
        return np.hypot(self.v_n_mps[:, 0], self.v_n_mps[:, 1])


@dataclass(frozen=True, eq=False)
class WheelSpeeds(_Record):
    """Odometer or wheel-speed output.

    Attributes
    ----------
    t_s : (n,) sample times [s]
    speed_mps : (n,) speed along the vehicle's forward axis [m/s] (negative reversing)
    """

    t_s: np.ndarray
    speed_mps: np.ndarray

    _shapes = {"speed_mps": ()}
