"""Geodetic outputs of an anomalous field: deflections of the vertical, gravity disturbance.

Sign conventions (the usual geodetic ones, first order in the anomaly): with
``dgamma_n = (dg_N, dg_E, dg_D)`` the anomalous gravitation in local NED at the point and
``g`` the magnitude of plumb-line normal gravity there,

* ``xi = -dg_N / g``: north-south deflection, positive when the actual plumb line
  (downward) points south of the normal one, i.e. the zenith tilts north
  (astronomic latitude larger than geodetic);
* ``eta = -dg_E / g``: east-west deflection, positive when the plumb line points west
  of the normal one (the zenith tilts east);
* ``dg = dg_D``: gravity disturbance, positive when gravity is stronger (down).

The exact magnitude difference ``|g + dgamma| - |g|`` differs from ``dg`` by
``(dg_N^2 + dg_E^2)/(2 g)``, under 0.011 mGal for deflections up to 30 arcsec; the
geodetic NED frame differs from the normal plumb-line frame by the curvature of the
normal plumb line (about 0.17 arcsec per km of height times sin 2 lat), whose effect
on these quantities is second order as well.
"""

from __future__ import annotations

import numpy as np

from aidnav.frames import C_en, ecef_to_geodetic
from aidnav.gravity.field import Field, as_points, gravity
from aidnav.gravity.normal import NormalField


def disturbance(anomaly_field: Field, r_e) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Deflections of the vertical and gravity disturbance of an anomalous field.

    Parameters
    ----------
    anomaly_field : Field
        The anomalous masses only (no normal field).
    r_e : (n, 3) array_like
        ECEF points [m].

    Returns
    -------
    xi_rad : (n,) ndarray
        North deflection ``-dg_N / g`` [rad].
    eta_rad : (n,) ndarray
        East deflection ``-dg_E / g`` [rad].
    dg_mps2 : (n,) ndarray
        Gravity disturbance ``dg_D`` [m/s^2], positive down (stronger gravity).
    """
    r_e = as_points(r_e)
    lat, lon, _ = ecef_to_geodetic(r_e)
    dgamma_n = np.einsum("nji,nj->ni", C_en(lat, lon), anomaly_field.gravitation(r_e))
    g_mps2 = np.linalg.norm(gravity(NormalField(), r_e), axis=1)
    return -dgamma_n[:, 0] / g_mps2, -dgamma_n[:, 1] / g_mps2, dgamma_n[:, 2]
