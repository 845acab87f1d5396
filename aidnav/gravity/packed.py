"""Numba-callable evaluation of packed fields, one point at a time.

The mechanization calls :func:`gravitation_at` and :func:`gradient_at` inside its own
``@njit`` loop::

    packed = field.packed()          # once, outside the loop

    @njit(cache=True)
    def step(r_e, packed):
        gamma_e = gravitation_at(r_e, packed)     # (3,) [m/s^2]
        Gamma_e = gradient_at(r_e, packed)        # (3, 3) [1/s^2]

:func:`gravitation_many` and :func:`gradient_many` loop the same functions over ``(n, 3)``
points; every field's vectorised methods use them, so there is one implementation of
each kernel. The layout is described in :class:`PackedField`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from aidnav.gravity.anomalies import (
    add_point_masses_gradient,
    add_point_masses_gravitation,
    add_prisms_gradient,
    add_prisms_gravitation,
)
from aidnav.gravity.field import PackedField, make_packed
from aidnav.gravity.normal import add_normal_gradient, add_normal_gravitation

__all__ = ["PackedField", "make_packed", "gravitation_at", "gradient_at", "gravitation_many", "gradient_many"]


@njit(cache=True)
def gravitation_at(r_e, packed):
    """Gravitation of a packed field at one point.

    Parameters
    ----------
    r_e : (3,) float64 array
        ECEF position [m].
    packed : PackedField

    Returns
    -------
    (3,) float64 ndarray
        Gravitation ``gamma_e`` [m/s^2], ECEF.
    """
    out = np.zeros(3)
    if packed.normal != 0.0:
        add_normal_gravitation(r_e, packed.normal, out)
    add_point_masses_gravitation(r_e, packed.point_masses, out)
    add_prisms_gravitation(r_e, packed.prisms, out)
    return out


@njit(cache=True)
def gradient_at(r_e, packed):
    """Gravitation tensor of a packed field at one point.

    Parameters
    ----------
    r_e : (3,) float64 array
        ECEF position [m].
    packed : PackedField

    Returns
    -------
    (3, 3) float64 ndarray
        ``Gamma_e = d gamma_e / d r_e`` [1/s^2], symmetric.
    """
    out = np.zeros((3, 3))
    if packed.normal != 0.0:
        add_normal_gradient(r_e, packed.normal, out)
    add_point_masses_gradient(r_e, packed.point_masses, out)
    add_prisms_gradient(r_e, packed.prisms, out)
    return out


@njit(cache=True)
def gravitation_many(r_e, packed):
    """:func:`gravitation_at` over ``r_e`` (n, 3) [m]; returns (n, 3) [m/s^2]."""
    out = np.empty((r_e.shape[0], 3))
    for i in range(r_e.shape[0]):
        out[i] = gravitation_at(r_e[i], packed)
    return out


@njit(cache=True)
def gradient_many(r_e, packed):
    """:func:`gradient_at` over ``r_e`` (n, 3) [m]; returns (n, 3, 3) [1/s^2]."""
    out = np.empty((r_e.shape[0], 3, 3))
    for i in range(r_e.shape[0]):
        out[i] = gradient_at(r_e[i], packed)
    return out
