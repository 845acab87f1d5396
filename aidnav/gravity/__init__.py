"""Gravity fields in ECEF, SI: WGS84 normal field, anomalous masses, gradiometry.

* :class:`Field` protocol: ``gravitation(r_e) -> (n, 3)`` [m/s^2] and
  ``gradient(r_e) -> (n, 3, 3)`` [1/s^2] at ECEF points, ``packed()`` for numba code.
* :class:`NormalField` (WGS84, closed form), :class:`PointMasses`, :class:`Prisms`,
  sums with :class:`FieldSum` or ``a + b``.
* Plumb line in the rotating frame: :func:`gravity`, :func:`gravity_tensor`.
* Numba-callable evaluation: :func:`gravitation_at`, :func:`gradient_at` on a
  :class:`PackedField`.
* Gradiometry: :func:`integrate_step`, :func:`integrate_gradients`.
* Geodetic outputs: :func:`disturbance` (deflections of the vertical, gravity disturbance).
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
