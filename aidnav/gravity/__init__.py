"""Gravity fields in ECEF, SI: WGS84 normal field, anomalous masses, gradiometry.

* ``Field`` protocol: ``gravitation(r_e) -> (n, 3)`` [m/s^2] and
    ``gradient(r_e) -> (n, 3, 3)`` [1/s^2] at ECEF points, ``packed()`` for numba code.
* ``NormalField`` (WGS84, closed form), ``PointMasses``, ``Prisms``,
    sums with ``FieldSum`` or ``a + b``.
* Plumb line in the rotating frame: ``gravity``, ``gravity_tensor``.
* Numba-callable evaluation: ``gravitation_at``, ``gradient_at`` on a
    ``PackedField``.
* Gradiometry: ``integrate_step``, ``integrate_gradients``.
* Geodetic outputs: ``disturbance`` (deflections of the vertical, gravity disturbance).
"""

from aidnav.gravity.anomalies import PointMasses, Prisms
from aidnav.gravity.field import Field, FieldSum, PackedField, gravity, gravity_tensor, make_packed
from aidnav.gravity.geodetic import disturbance
from aidnav.gravity.gradiometry import FIRST_ORDER, TRAPEZOID, integrate_gradients, integrate_step
from aidnav.gravity.normal import J2N, NormalField
from aidnav.gravity.packed import gradient_at, gradient_many, gravitation_at, gravitation_many

__all__ = [
    "FIRST_ORDER",
    "J2N",
    "TRAPEZOID",
    "Field",
    "FieldSum",
    "NormalField",
    "PackedField",
    "PointMasses",
    "Prisms",
    "disturbance",
    "gradient_at",
    "gradient_many",
    "gravitation_at",
    "gravitation_many",
    "gravity",
    "gravity_tensor",
    "integrate_gradients",
    "integrate_step",
    "make_packed",
]
