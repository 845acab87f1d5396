"""The field protocol, packed source layout, sums of fields and plumb-line helpers.

A *field* gives the gravitation ``gamma = grad V`` [m/s^2] (mass attraction only, no
centrifugal term) and its gradient tensor ``Gamma = d gamma / d r`` [1/s^2] at ECEF
points. Every concrete field also packs its sources into a :class:`PackedField`, the
flat numeric form that :mod:`aidnav.gravity.packed` evaluates inside numba loops; the
vectorised methods of all fields run through those same kernels.

The plumb-line quantities of the rotating Earth follow from any field with
:func:`gravity` (``g = gamma - Omega (Omega r)``) and :func:`gravity_tensor`
(``Gamma - Omega^2``), ``Omega`` being the skew matrix of
:data:`aidnav.earth.OMEGA_IE_E`.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from aidnav import earth
from aidnav.errors import DataError, field_error
from aidnav.frames import skew

POINT_MASS_COLUMNS = 4
"""Columns of a packed point-mass row: ``x_e, y_e, z_e [m], mass [kg]``."""
PRISM_COLUMNS = 19
"""Columns of a packed prism row: ``origin_e (3) [m], C_e_enu row-major (9),
west, east, south, north, bottom, top [m] (local ENU), density [kg/m^3]``."""


class PackedField(NamedTuple):
    """Sources of a field in flat arrays, evaluable inside ``numba.njit`` code.

    Attributes
    ----------
    normal : float
        Weight of the WGS84 normal gravitation (1.0 present, 0.0 absent).
    point_masses : (k, 4) float64 ndarray
        ``[x_e, y_e, z_e, mass_kg]`` per source, ECEF [m], mass [kg] (may be negative).
    prisms : (k, 19) float64 ndarray
        ``[origin_e (3), C_e_enu row-major (9), west, east, south, north, bottom, top,
        density]`` per prism: ECEF origin of its local ENU frame [m], the rotation
        ``v_e = C_e_enu @ v_enu``, bounds in that frame [m], density [kg/m^3].
    """

    normal: float
    point_masses: np.ndarray
    prisms: np.ndarray


def make_packed(normal: float = 0.0, point_masses=None, prisms=None) -> PackedField:
    """Build a :class:`PackedField` with validated, C-contiguous float64 arrays.

    Parameters
    ----------
    normal : float
        Weight of the normal field.
    point_masses : (k, 4) array_like, optional
        Packed point masses; ``None`` for none.
    prisms : (k, 19) array_like, optional
        Packed prisms; ``None`` for none.

    Returns
    -------
    PackedField
    """
    return PackedField(
        float(normal),
        _packed_array("point_masses", point_masses, POINT_MASS_COLUMNS),
        _packed_array("prisms", prisms, PRISM_COLUMNS),
    )


def _packed_array(name: str, value, columns: int) -> np.ndarray:
    if value is None:
        return np.zeros((0, columns))
    array = np.ascontiguousarray(value, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != columns:
        raise field_error(f"packed.{name}", f"shape (k, {columns})", array.shape)
    if not np.all(np.isfinite(array)):
        raise field_error(f"packed.{name}", "finite values", "non-finite entries")
    return array


def concatenate_packed(parts: list[PackedField]) -> PackedField:
    """Sum of packed fields: weights add, source rows are stacked.

    Parameters
    ----------
    parts : list of PackedField

    Returns
    -------
    PackedField
    """
    return make_packed(
        sum(p.normal for p in parts),
        np.concatenate([np.zeros((0, POINT_MASS_COLUMNS))] + [p.point_masses for p in parts]),
        np.concatenate([np.zeros((0, PRISM_COLUMNS))] + [p.prisms for p in parts]),
    )


@runtime_checkable
class Field(Protocol):
    """A gravitation field in ECEF, SI units."""

    def gravitation(self, r_e: np.ndarray) -> np.ndarray:
        """Gravitation ``gamma = grad V`` [m/s^2], ``(n, 3)``, at ECEF points ``r_e`` ``(n, 3)`` [m]."""
        ...

    def gradient(self, r_e: np.ndarray) -> np.ndarray:
        """Gravitation tensor ``Gamma = d gamma / d r`` [1/s^2], ``(n, 3, 3)``, symmetric."""
        ...

    def packed(self) -> PackedField:
        """The field's sources in the flat layout of :class:`PackedField`."""
        ...


def as_points(r_e) -> np.ndarray:
    """Validate ECEF points: ``(n, 3)`` (or a single ``(3,)``) finite, returned ``(n, 3)`` float64.

    Raises
    ------
    DataError
        On a wrong shape or non-finite coordinates.
    """
    r_e = np.asarray(r_e, dtype=np.float64)
    if r_e.ndim == 1:
        r_e = r_e[np.newaxis, :]
    if r_e.ndim != 2 or r_e.shape[1] != 3:
        raise field_error("r_e", "shape (n, 3)", r_e.shape, DataError)
    if not np.all(np.isfinite(r_e)):
        raise field_error("r_e", "finite ECEF coordinates [m]", "non-finite entries", DataError)
    return np.ascontiguousarray(r_e)


class PackedSourceField:
    """Base of the concrete fields: vectorised evaluation through the packed kernels.

    Subclasses implement :meth:`packed`; ``a + b`` gives a :class:`FieldSum`.
    """

    def packed(self) -> PackedField:
        """The field's sources in the flat layout of :class:`PackedField`."""
        raise NotImplementedError

    def gravitation(self, r_e) -> np.ndarray:
        """Gravitation [m/s^2], ``(n, 3)`` ECEF, at ECEF points ``r_e`` ``(n, 3)`` [m]."""
        # Deferred: aidnav.gravity.packed imports the kernels of the modules that subclass this.
        from aidnav.gravity.packed import gravitation_many

        return gravitation_many(as_points(r_e), self.packed())

    def gradient(self, r_e) -> np.ndarray:
        """Gravitation tensor [1/s^2], ``(n, 3, 3)`` ECEF, at ECEF points ``r_e`` ``(n, 3)`` [m]."""
        from aidnav.gravity.packed import gradient_many

        return gradient_many(as_points(r_e), self.packed())

    def __add__(self, other: Field) -> FieldSum:
        return FieldSum(self, other)

    def __radd__(self, other):
        # sum() starts from 0
        if isinstance(other, int) and other == 0:
            return FieldSum(self)
        return FieldSum(other, self)


class FieldSum(PackedSourceField):
    """Superposition of fields; its packed form concatenates the members' sources.

    Parameters
    ----------
    *fields : Field
        Fields to add; none gives the zero field.
    """

    def __init__(self, *fields: Field):
        for index, f in enumerate(fields):
            if not callable(getattr(f, "packed", None)):
                raise field_error(f"FieldSum.fields[{index}]", "a Field with packed()", type(f).__name__)
        self.fields = tuple(fields)
        self._packed = concatenate_packed([f.packed() for f in self.fields])

    def packed(self) -> PackedField:
        """Concatenated sources of all members."""
        return self._packed

    def __repr__(self) -> str:
        return f"FieldSum({', '.join(repr(f) for f in self.fields)})"


def _centrifugal_tensor() -> np.ndarray:
    omega = skew(earth.OMEGA_IE_E)
    return -(omega @ omega)


def gravity(field: Field, r_e) -> np.ndarray:
    """Plumb-line gravity in the rotating frame, ``g = gamma - Omega (Omega r)``.

    Parameters
    ----------
    field : Field
    r_e : (n, 3) array_like
        ECEF points [m].

    Returns
    -------
    (n, 3) ndarray
        Gravity [m/s^2], ECEF.
    """
    r_e = as_points(r_e)
    return field.gravitation(r_e) + r_e @ _centrifugal_tensor().T


def gravity_tensor(field: Field, r_e) -> np.ndarray:
    """Plumb-line gravity tensor in the rotating frame, ``Gamma - Omega^2``.

    Its trace in free air is ``2 omega^2`` (about 10.6 E).

    Parameters
    ----------
    field : Field
    r_e : (n, 3) array_like
        ECEF points [m].

    Returns
    -------
    (n, 3, 3) ndarray
        Gravity tensor [1/s^2], ECEF.
    """
    return field.gradient(as_points(r_e)) + _centrifugal_tensor()
