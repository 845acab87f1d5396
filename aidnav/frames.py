"""Rotations and coordinate frames: skew matrices, geodetic <-> ECEF, NED, ECI <-> ECEF.

All functions are vectorised over a leading time axis: inputs of shape ``(n,)`` or
``(n, 3)`` give outputs of shape ``(n, 3)`` or ``(n, 3, 3)``. See :mod:`aidnav` for the
``C_ab`` convention.
"""

from __future__ import annotations

import numpy as np
import pymap3d
from scipy.spatial.transform import Rotation

from aidnav import earth

_WGS84 = pymap3d.Ellipsoid.from_name("wgs84")


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix: ``skew(a) @ b == cross(a, b)``.

    Parameters
    ----------
    v : (..., 3) array_like

    Returns
    -------
    (..., 3, 3) ndarray
    """
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def geodetic_to_ecef(lat_rad, lon_rad, h_m) -> np.ndarray:
    """WGS84 geodetic latitude, longitude [rad] and ellipsoidal height [m] to ECEF [m].

    Returns
    -------
    r_e : (n, 3) ndarray
    """
    x, y, z = pymap3d.geodetic2ecef(
        np.atleast_1d(lat_rad), np.atleast_1d(lon_rad), np.atleast_1d(h_m), ell=_WGS84, deg=False
    )
    return np.column_stack([x, y, z]).astype(float)


def ecef_to_geodetic(r_e) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ECEF [m] to WGS84 geodetic latitude, longitude [rad] and ellipsoidal height [m].

    Parameters
    ----------
    r_e : (n, 3) array_like
    """
    r_e = np.atleast_2d(np.asarray(r_e, dtype=float))
    lat, lon, h = pymap3d.ecef2geodetic(r_e[:, 0], r_e[:, 1], r_e[:, 2], ell=_WGS84, deg=False)
    return np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)


def C_en(lat_rad, lon_rad) -> np.ndarray:
    """Rotation from local NED to ECEF, ``v_e = C_en @ v_n``.

    Parameters
    ----------
    lat_rad, lon_rad : (n,) array_like
        Geodetic latitude and longitude [rad].

    Returns
    -------
    (n, 3, 3) ndarray
    """
    lat = np.atleast_1d(np.asarray(lat_rad, dtype=float))
    lon = np.atleast_1d(np.asarray(lon_rad, dtype=float))
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    out = np.empty(lat.shape + (3, 3))
    out[..., 0, 0] = -sl * co
    out[..., 1, 0] = -sl * so
    out[..., 2, 0] = cl
    out[..., 0, 1] = -so
    out[..., 1, 1] = co
    out[..., 2, 1] = 0.0
    out[..., 0, 2] = -cl * co
    out[..., 1, 2] = -cl * so
    out[..., 2, 2] = -sl
    return out


def C_en_at(r_e) -> np.ndarray:
    """:func:`C_en` at ECEF positions ``r_e`` (n, 3) [m] (their geodetic latitude and longitude)."""
    lat, lon, _ = ecef_to_geodetic(r_e)
    return C_en(lat, lon)


def C_nb_from_euler(roll_rad, pitch_rad, yaw_rad) -> np.ndarray:
    """Body-to-NED rotation from aerospace Euler angles (yaw, pitch, roll about z, y, x).

    ``C_nb = R_z(yaw) R_y(pitch) R_x(roll)``, in closed form.

    Returns
    -------
    (n, 3, 3) ndarray
    """
    sf, cf = np.sin(np.atleast_1d(roll_rad)), np.cos(np.atleast_1d(roll_rad))
    st, ct = np.sin(np.atleast_1d(pitch_rad)), np.cos(np.atleast_1d(pitch_rad))
    sp, cp = np.sin(np.atleast_1d(yaw_rad)), np.cos(np.atleast_1d(yaw_rad))
    sf, cf, st, ct, sp, cp = np.broadcast_arrays(sf, cf, st, ct, sp, cp)
    C = np.empty(sf.shape + (3, 3))
    C[..., 0, 0] = ct * cp
    C[..., 0, 1] = sf * st * cp - cf * sp
    C[..., 0, 2] = cf * st * cp + sf * sp
    C[..., 1, 0] = ct * sp
    C[..., 1, 1] = sf * st * sp + cf * cp
    C[..., 1, 2] = cf * st * sp - sf * cp
    C[..., 2, 0] = -st
    C[..., 2, 1] = sf * ct
    C[..., 2, 2] = cf * ct
    return C


def euler_from_C_nb(C_nb) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`C_nb_from_euler`: roll, pitch, yaw [rad] (yaw in (-pi, pi])."""
    ypr = Rotation.from_matrix(np.array(C_nb, dtype=float).reshape(-1, 3, 3)).as_euler("ZYX")
    return ypr[:, 2], ypr[:, 1], ypr[:, 0]


def rotvec_to_dcm(phi) -> np.ndarray:
    """Rotation vector [rad] to direction-cosine matrix (Rodrigues), ``(n, 3) -> (n, 3, 3)``."""
    return Rotation.from_rotvec(np.atleast_2d(np.array(phi, dtype=float))).as_matrix()


def dcm_to_rotvec(C) -> np.ndarray:
    """Direction-cosine matrix to rotation vector [rad], ``(n, 3, 3) -> (n, 3)``."""
    return Rotation.from_matrix(np.array(C, dtype=float).reshape(-1, 3, 3)).as_rotvec()


def C_ie(t_s) -> np.ndarray:
    """ECEF-to-ECI rotation at time ``t_s`` [s] after the epoch where both frames coincide.

    ECEF turns about +z at :data:`aidnav.earth.OMEGA_IE_RAD_PER_S`, so
    ``C_ie(t) = R_z(omega t)`` and ``r_i = C_ie(t) @ r_e``.

    Returns
    -------
    (n, 3, 3) ndarray
    """
    a = earth.OMEGA_IE_RAD_PER_S * np.atleast_1d(np.asarray(t_s, dtype=float))
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out
