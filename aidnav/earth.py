"""WGS84 constants and radii of curvature."""

from __future__ import annotations

import numpy as np

A_M = 6378137.0
"""WGS84 semi-major axis [m]."""
F = 1.0 / 298.257223563
"""WGS84 flattening [-]."""
B_M = A_M * (1.0 - F)
"""WGS84 semi-minor axis [m]."""
E2 = F * (2.0 - F)
"""First eccentricity squared [-]."""
GM_M3_PER_S2 = 3.986004418e14
"""Geocentric gravitational constant, including the atmosphere [m^3/s^2]."""
OMEGA_IE_RAD_PER_S = 7.292115e-5
"""Earth rotation rate [rad/s]."""
OMEGA_IE_E = np.array([0.0, 0.0, OMEGA_IE_RAD_PER_S])
"""Earth rotation vector in ECEF [rad/s]."""
G_NEWTON = 6.6743e-11
"""Newtonian constant of gravitation [m^3/(kg s^2)] (CODATA 2018)."""
MEAN_RADIUS_M = (2.0 * A_M + B_M) / 3.0
"""Mean radius R1 = (2a + b)/3 [m]."""


def radii_of_curvature(lat_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Meridian and prime-vertical radii of curvature.

    Parameters
    ----------
    lat_rad : array_like
        Geodetic latitude [rad].

    Returns
    -------
    r_meridian_m, r_prime_vertical_m : ndarray
        M and N [m].
    """
    s2 = np.sin(np.asarray(lat_rad, dtype=float)) ** 2
    w = np.sqrt(1.0 - E2 * s2)
    return A_M * (1.0 - E2) / w**3, A_M / w
