"""Anomalous masses: point masses and right rectangular prisms, kernels from choclo.

choclo's kernels are plain Cartesian and SI: its "gravity" is the gradient of the
potential ``V = G m / d`` (attraction, the same sign as our gravitation ``gamma``), its
``gravity_u`` is upward positive and its tensor components are second derivatives of
``V``.

* Point masses: the kernel holds in any Cartesian frame, so it is evaluated in ECEF
    directly (choclo's e, n, u arguments receive x, y, z).
* Prisms: each prism is a box in the local ENU frame whose origin is the ellipsoid point
    ``(lat, lon, 0)``; the observation point is rotated into that frame, choclo evaluates
    the vector and tensor there and they are rotated back, ``gamma_e = C gamma_enu``,
    ``Gamma_e = C Gamma_enu C^T`` with ``C = C_e_enu``.

Densities and masses may be negative (mass deficits). The fields are singular at a point
mass and on the faces and edges of a prism; inside a prism the tensor has the trace
``-4 pi G rho`` (Poisson).
"""

from __future__ import annotations

import math

import numpy as np
from choclo import point as choclo_point
from choclo import prism as choclo_prism
from numba import njit

from aidnav import earth
from aidnav.errors import field_error
from aidnav.frames import C_en, geodetic_to_ecef
from aidnav.gravity.field import PackedField, PackedSourceField, make_packed

_G = earth.G_NEWTON


@njit(cache=True)
def add_point_masses_gravitation(r_e, point_masses, out) -> None:
    """Add the gravitation [m/s^2] of packed point masses ``(k, 4)`` at ``r_e`` (3,) [m] to ``out`` (3,)."""
    x, y, z = r_e[0], r_e[1], r_e[2]
    for k in range(point_masses.shape[0]):
        xs, ys, zs, gm = point_masses[k, 0], point_masses[k, 1], point_masses[k, 2], _G * point_masses[k, 3]
        d = math.sqrt((x - xs) ** 2 + (y - ys) ** 2 + (z - zs) ** 2)
        out[0] += gm * choclo_point.kernel_e(x, y, z, xs, ys, zs, d)
        out[1] += gm * choclo_point.kernel_n(x, y, z, xs, ys, zs, d)
        out[2] += gm * choclo_point.kernel_u(x, y, z, xs, ys, zs, d)


@njit(cache=True)
def add_point_masses_gradient(r_e, point_masses, out) -> None:
    """Add the gravitation tensor [1/s^2] of packed point masses at ``r_e`` (3,) [m] to ``out`` (3, 3)."""
    x, y, z = r_e[0], r_e[1], r_e[2]
    for k in range(point_masses.shape[0]):
        xs, ys, zs, gm = point_masses[k, 0], point_masses[k, 1], point_masses[k, 2], _G * point_masses[k, 3]
        d = math.sqrt((x - xs) ** 2 + (y - ys) ** 2 + (z - zs) ** 2)
        gxx = gm * choclo_point.kernel_ee(x, y, z, xs, ys, zs, d)
        gyy = gm * choclo_point.kernel_nn(x, y, z, xs, ys, zs, d)
        gzz = gm * choclo_point.kernel_uu(x, y, z, xs, ys, zs, d)
        gxy = gm * choclo_point.kernel_en(x, y, z, xs, ys, zs, d)
        gxz = gm * choclo_point.kernel_eu(x, y, z, xs, ys, zs, d)
        gyz = gm * choclo_point.kernel_nu(x, y, z, xs, ys, zs, d)
        out[0, 0] += gxx
        out[1, 1] += gyy
        out[2, 2] += gzz
        out[0, 1] += gxy
        out[1, 0] += gxy
        out[0, 2] += gxz
        out[2, 0] += gxz
        out[1, 2] += gyz
        out[2, 1] += gyz


@njit(cache=True)
def _prism_vertex_sums(r_e, row, tensor, out):
    """choclo's prism kernels summed over the 8 shifted vertices, in the prism's ENU frame.

    Writes the vector kernel sums (e, n, u) or, if ``tensor``, the tensor kernel sums
    (ee, nn, uu, en, eu, nu) into ``out``, unscaled by ``G rho`` (the vertex loop of choclo's
    ``_evaluate_kernel``, which takes kernels as function arguments and so cannot be cached).
    The observation point must not lie on a face or an edge of the prism.
    """
    d0, d1, d2 = r_e[0] - row[0], r_e[1] - row[1], r_e[2] - row[2]
    easting = row[3] * d0 + row[6] * d1 + row[9] * d2
    northing = row[4] * d0 + row[7] * d1 + row[10] * d2
    upward = row[5] * d0 + row[8] * d1 + row[11] * d2
    out[:] = 0.0
    for i in range(2):
        x = row[13] - easting if i == 0 else row[12] - easting
        for j in range(2):
            y = row[15] - northing if j == 0 else row[14] - northing
            for k in range(2):
                z = row[17] - upward if k == 0 else row[16] - upward
                radius = math.sqrt(x * x + y * y + z * z)
                sign = 1.0 if (i + j + k) % 2 == 0 else -1.0
                if tensor:
                    out[0] += sign * choclo_prism.kernel_ee(x, y, z, radius)
                    out[1] += sign * choclo_prism.kernel_nn(x, y, z, radius)
                    out[2] += sign * choclo_prism.kernel_uu(x, y, z, radius)
                    out[3] += sign * choclo_prism.kernel_en(x, y, z, radius)
                    out[4] += sign * choclo_prism.kernel_eu(x, y, z, radius)
                    out[5] += sign * choclo_prism.kernel_nu(x, y, z, radius)
                else:
                    out[0] += sign * choclo_prism.kernel_e(x, y, z, radius)
                    out[1] += sign * choclo_prism.kernel_n(x, y, z, radius)
                    out[2] += sign * choclo_prism.kernel_u(x, y, z, radius)


@njit(cache=True)
def add_prisms_gravitation(r_e, prisms, out) -> None:
    """Add the gravitation [m/s^2] of packed prisms ``(k, 19)`` at ``r_e`` (3,) [m] to ``out`` (3,)."""
    if prisms.shape[0] == 0:
        return
    g_enu = np.empty(3)
    for k in range(prisms.shape[0]):
        row = prisms[k]
        _prism_vertex_sums(r_e, row, False, g_enu)
        g_rho = _G * row[18]
        for i in range(3):
            out[i] += g_rho * (row[3 + 3 * i] * g_enu[0] + row[4 + 3 * i] * g_enu[1] + row[5 + 3 * i] * g_enu[2])


@njit(cache=True)
def add_prisms_gradient(r_e, prisms, out) -> None:
    """Add the gravitation tensor [1/s^2] of packed prisms at ``r_e`` (3,) [m] to ``out`` (3, 3)."""
    if prisms.shape[0] == 0:
        return
    sums = np.empty(6)
    tensor_enu = np.empty((3, 3))
    for k in range(prisms.shape[0]):
        row = prisms[k]
        _prism_vertex_sums(r_e, row, True, sums)
        g_rho = _G * row[18]
        tensor_enu[0, 0], tensor_enu[1, 1], tensor_enu[2, 2] = sums[0], sums[1], sums[2]
        tensor_enu[0, 1] = tensor_enu[1, 0] = sums[3]
        tensor_enu[0, 2] = tensor_enu[2, 0] = sums[4]
        tensor_enu[1, 2] = tensor_enu[2, 1] = sums[5]
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for a in range(3):
                    for c in range(3):
                        acc += row[3 + 3 * i + a] * tensor_enu[a, c] * row[3 + 3 * j + c]
                out[i, j] += g_rho * acc


def _source_array(name: str, value, k: int | None = None) -> np.ndarray:
    array = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if array.ndim != 1 or (k is not None and array.size != k):
        expected = "a 1-D array" if k is None else f"shape ({k},)"
        raise field_error(name, expected, array.shape)
    if not np.all(np.isfinite(array)):
        raise field_error(name, "finite values", f"{np.count_nonzero(~np.isfinite(array))} non-finite of {array.size}")
    return array


def _latitudes(name: str, lat_rad, k: int | None = None) -> np.ndarray:
    lat = _source_array(name, lat_rad, k)
    if np.any(np.abs(lat) > np.pi / 2):
        raise field_error(name, "latitudes within [-pi/2, pi/2] rad", float(np.max(np.abs(lat))))
    return lat


class PointMasses(PackedSourceField):
    """Point masses at geodetic positions.

    Parameters
    ----------
    lat_rad, lon_rad : (k,) array_like
        Geodetic latitude and longitude of each source [rad].
    h_m : (k,) array_like
        Ellipsoidal height [m]; negative is below the ellipsoid (a source at depth).
    mass_kg : (k,) array_like
        Mass [kg]; negative for a mass deficit.

    Attributes
    ----------
    r_e : (k, 3) ndarray
        ECEF source positions [m].
    mass_kg : (k,) ndarray
    """

    def __init__(self, lat_rad, lon_rad, h_m, mass_kg):
        lat = _latitudes("PointMasses.lat_rad", lat_rad)
        k = lat.size
        lon = _source_array("PointMasses.lon_rad", lon_rad, k)
        h = _source_array("PointMasses.h_m", h_m, k)
        self.mass_kg = _source_array("PointMasses.mass_kg", mass_kg, k)
        self.r_e = geodetic_to_ecef(lat, lon, h) if k else np.zeros((0, 3))
        self._packed = make_packed(point_masses=np.column_stack([self.r_e, self.mass_kg]))

    def packed(self) -> PackedField:
        """Rows ``[x_e, y_e, z_e, mass_kg]``."""
        return self._packed

    def __repr__(self) -> str:
        return f"PointMasses(k={self.mass_kg.size}, total_mass_kg={self.mass_kg.sum():.3e})"


class Prisms(PackedSourceField):
    """Right rectangular prisms, each aligned with the local ENU frame of an ellipsoid point.

    Parameters
    ----------
    lat_rad, lon_rad : (k,) array_like
        Geodetic latitude and longitude of each prism's frame origin, the ellipsoid point
        ``(lat, lon, 0)`` [rad].
    bounds_enu_m : (k, 6) array_like
        ``west, east, south, north, bottom, top`` in that ENU frame [m]; ``bottom < 0``
        is below the ellipsoid's tangent plane.
    density_kg_per_m3 : (k,) array_like
        Density (contrast) [kg/m^3]; may be negative.
    """

    def __init__(self, lat_rad, lon_rad, bounds_enu_m, density_kg_per_m3):
        lat = _latitudes("Prisms.lat_rad", lat_rad)
        k = lat.size
        lon = _source_array("Prisms.lon_rad", lon_rad, k)
        density = _source_array("Prisms.density_kg_per_m3", density_kg_per_m3, k)
        bounds = np.asarray(bounds_enu_m, dtype=np.float64)
        if k == 0 and bounds.size == 0:
            bounds = np.zeros((0, 6))
        if bounds.shape != (k, 6):
            raise field_error("Prisms.bounds_enu_m", f"shape ({k}, 6)", bounds.shape)
        if not np.all(np.isfinite(bounds)):
            raise field_error("Prisms.bounds_enu_m", "finite values [m]", "non-finite entries")
        for axis, (low, high) in enumerate((("west", "east"), ("south", "north"), ("bottom", "top"))):
            bad = bounds[:, 2 * axis] >= bounds[:, 2 * axis + 1]
            if np.any(bad):
                index = int(np.argmax(bad))
                raise field_error(
                    f"Prisms.bounds_enu_m[{index}]", f"{low} < {high}", bounds[index, 2 * axis : 2 * axis + 2].tolist()
                )
        self.bounds_enu_m = bounds
        self.density_kg_per_m3 = density
        if k:
            origin_e = geodetic_to_ecef(lat, lon, np.zeros(k))
            c_en = C_en(lat, lon)
            # columns east, north, up of the ENU frame in ECEF
            c_e_enu = np.stack([c_en[:, :, 1], c_en[:, :, 0], -c_en[:, :, 2]], axis=2)
            rows = np.column_stack([origin_e, c_e_enu.reshape(k, 9), bounds, density])
        else:
            rows = None
        self._packed = make_packed(prisms=rows)

    def packed(self) -> PackedField:
        """Rows ``[origin_e (3), C_e_enu row-major (9), bounds (6), density]``."""
        return self._packed

    def __repr__(self) -> str:
        return f"Prisms(k={self.density_kg_per_m3.size})"


def correlated_weights(r_e, correlation_length_m: float, rng: np.random.Generator) -> np.ndarray:
    """Random strengths of anomalies whose correlation decays with distance (a random crust).

    ``w = V sqrt(Lambda) z`` with ``C = V Lambda V^T``, ``C_ij = exp(-d_ij / L)``, ``d_ij`` the
    distance between the anomalies' centres and ``z`` standard normal: ``w`` is a zero-mean
    normal vector of covariance ``C`` (negative eigenvalues of rounding clipped to 0).

    Parameters
    ----------
    r_e : (k, 3) array_like
        The anomalies' centres, ECEF [m].
    correlation_length_m : float
        ``L`` [m].
    rng : numpy.random.Generator
        Draws ``z`` (k,).

    Returns
    -------
    (k,) ndarray
        The weights [-] that multiply each anomaly's mass or density.
    """
    r_e = np.asarray(r_e, dtype=float)
    d_m = np.linalg.norm(r_e[:, None, :] - r_e[None, :, :], axis=-1)
    lam, V = np.linalg.eigh(np.exp(-d_m / correlation_length_m))
    return V @ (np.sqrt(np.clip(lam, 0.0, None)) * rng.standard_normal(len(r_e)))
