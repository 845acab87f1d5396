"""Gravitation from gradients integrated along a path (gradiometer-aided gravity).

Starting from a known gravitation ``gamma_0`` at ``r_0``, the gradients ``Gamma_i``
measured at the points ``r_i`` of a path propagate the gravitation:

* first order, the 1979 report's eq. 5.2.4 (*report mode*):
    ``gamma_i = gamma_{i-1} + Gamma_{i-1} (r_i - r_{i-1})``. Its local error is
    ``-(1/2) dGamma dr``, second order in the step, and it does not average out on a
    closed path: on a 15 km loop flown at 250 m/s and sampled at 1 Hz it builds up mGal
    within an hour;
* trapezoid (the default): ``gamma_i = gamma_{i-1} + (1/2)(Gamma_{i-1} + Gamma_i) (r_i - r_{i-1})``, exact for gradients linear along each step (local error third
    order), microgal on the same loop.

Both are frame-free: use any one Cartesian frame for all of ``gamma``, ``Gamma`` and
``r`` (ECEF here). The integration does not remove the vertical instability: a position
error ``dr`` still maps into ``Gamma dr`` of gravitation error.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from aidnav.errors import ConfigError, DataError, field_error

TRAPEZOID = 0
"""Rule code of the trapezoid rule ``(1/2)(Gamma_{i-1} + Gamma_i) dr``."""
FIRST_ORDER = 1
"""Rule code of the report's first-order rule ``Gamma_{i-1} dr`` (eq. 5.2.4)."""

RULES = {"trapezoid": TRAPEZOID, "first-order": FIRST_ORDER}
"""Rule names accepted by :func:`integrate_gradients` and their codes."""


@njit(cache=True)
def integrate_step(gamma_prev_e, Gamma_prev_e, Gamma_e, dr_e, rule_code):
    """One step of gradient integration.

    Parameters
    ----------
    gamma_prev_e : (3,) float64 array
        Gravitation at the previous point [m/s^2].
    Gamma_prev_e, Gamma_e : (3, 3) float64 arrays
        Gradient tensors at the previous and the current point [1/s^2].
    dr_e : (3,) float64 array
        Displacement ``r_i - r_{i-1}`` [m].
    rule_code : int
        :data:`TRAPEZOID` or :data:`FIRST_ORDER`.

    Returns
    -------
    (3,) float64 ndarray
        Gravitation at the current point [m/s^2].

    Raises
    ------
    ConfigError
        On an unknown ``rule_code``.
    """
    if rule_code == TRAPEZOID:
        weight_prev, weight_now = 0.5, 0.5
    elif rule_code == FIRST_ORDER:
        weight_prev, weight_now = 1.0, 0.0
    else:
        raise ConfigError("rule_code: expected 0 (TRAPEZOID) or 1 (FIRST_ORDER), got another value")
    gamma_e = np.empty(3)
    for i in range(3):
        acc = gamma_prev_e[i]
        for j in range(3):
            acc += (weight_prev * Gamma_prev_e[i, j] + weight_now * Gamma_e[i, j]) * dr_e[j]
        gamma_e[i] = acc
    return gamma_e


@njit(cache=True)
def _integrate(r_e, Gamma_e, gamma0_e, rule_code):
    out = np.empty((r_e.shape[0], 3))
    out[0] = gamma0_e
    for i in range(1, r_e.shape[0]):
        out[i] = integrate_step(out[i - 1], Gamma_e[i - 1], Gamma_e[i], r_e[i] - r_e[i - 1], rule_code)
    return out


def integrate_gradients(r_e, Gamma_e, gamma0_e, rule: str = "trapezoid") -> np.ndarray:
    """Gravitation along a path from gradients and a known initial gravitation.

    Parameters
    ----------
    r_e : (n, 3) array_like
        Path points [m] (ECEF or any one Cartesian frame).
    Gamma_e : (n, 3, 3) array_like
        Gradient tensors at those points [1/s^2], same frame.
    gamma0_e : (3,) array_like
        Gravitation at ``r_e[0]`` [m/s^2].
    rule : {"trapezoid", "first-order"}
        Integration rule; ``"first-order"`` is the report's eq. 5.2.4.

    Returns
    -------
    (n, 3) ndarray
        Gravitation at every point [m/s^2]; row 0 is ``gamma0_e``.

    Raises
    ------
    ConfigError
        On an unknown rule.
    DataError
        On inconsistent shapes or non-finite input.
    """
    if rule not in RULES:
        raise field_error("rule", " or ".join(repr(name) for name in RULES), rule, ConfigError)
    r_e = np.ascontiguousarray(r_e, dtype=np.float64)
    Gamma_e = np.ascontiguousarray(Gamma_e, dtype=np.float64)
    gamma0_e = np.ascontiguousarray(gamma0_e, dtype=np.float64)
    if r_e.ndim != 2 or r_e.shape[1] != 3 or r_e.shape[0] < 1:
        raise field_error("r_e", "shape (n, 3) with n >= 1", r_e.shape, DataError)
    if Gamma_e.shape != (r_e.shape[0], 3, 3):
        raise field_error("Gamma_e", f"shape ({r_e.shape[0]}, 3, 3)", Gamma_e.shape, DataError)
    if gamma0_e.shape != (3,):
        raise field_error("gamma0_e", "shape (3,)", gamma0_e.shape, DataError)
    for name, value in (("r_e", r_e), ("Gamma_e", Gamma_e), ("gamma0_e", gamma0_e)):
        if not np.all(np.isfinite(value)):
            raise field_error(name, "finite values", "non-finite entries", DataError)
    return _integrate(r_e, Gamma_e, gamma0_e, RULES[rule])
