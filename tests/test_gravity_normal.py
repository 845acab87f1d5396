"""WGS84 normal field: published constants, boule oracle, finite differences, Laplace."""

from __future__ import annotations

import warnings

import boule
import numpy as np
import pytest

from aidnav import earth, frames
from aidnav.gravity import J2N, NormalField, gravity, gravity_tensor
from aidnav.units import EOTVOS, MICROGAL

OMEGA2 = earth.OMEGA_IE_RAD_PER_S**2
FIELD = NormalField()


def _grid(heights_m, n_lat=37, n_lon=4):
    lat, lon, h = np.meshgrid(
        np.linspace(-90.0, 90.0, n_lat), np.linspace(-170.0, 130.0, n_lon), np.asarray(heights_m, float), indexing="ij"
    )
    return lat.ravel(), lon.ravel(), h.ravel()


def _ecef(lat_deg, lon_deg, h_m):
    return frames.geodetic_to_ecef(np.radians(lat_deg), np.radians(lon_deg), h_m)


def _centrifugal_potential(r_e):
    return 0.5 * OMEGA2 * (r_e[:, 0] ** 2 + r_e[:, 1] ** 2)


def _boule(method, *args, **kwargs):
    # boule warns below the ellipsoid; its closed forms continue analytically down to -400 m
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return getattr(boule.WGS84, method)(*args, **kwargs)


def test_zonal_coefficients_match_wgs84_published_values():
    # NIMA TR8350.2 (3rd ed.), table 3.x: fully normalised C(2n,0) of the WGS84 ellipsoid
    c_bar = np.array([-0.484166774985e-3, 0.790303733511e-6, -0.168724961151e-8, 0.346052468394e-11, -0.265002225747e-14])
    n = 2 * np.arange(1, 6)
    np.testing.assert_allclose(J2N, -np.sqrt(2 * n + 1) * c_bar, rtol=1e-10)


def test_equatorial_and_polar_gravity_match_wgs84_published_values():
    # NIMA TR8350.2: gamma_e = 9.7803253359 m/s^2, gamma_p = 9.8321849378 m/s^2
    r_e = _ecef(np.array([0.0, 90.0, -90.0]), np.array([30.0, 0.0, 0.0]), np.zeros(3))
    magnitude = np.linalg.norm(gravity(FIELD, r_e), axis=1)
    np.testing.assert_allclose(magnitude, [9.7803253359, 9.8321849378, 9.8321849378], atol=0.1 * MICROGAL)


def test_ellipsoid_is_an_equipotential_surface_with_gravity_along_its_normal():
    lat, lon, h = _grid([0.0])
    r_e = _ecef(lat, lon, h)
    potential = FIELD.potential(r_e) + _centrifugal_potential(r_e)
    np.testing.assert_allclose(potential, boule.WGS84.reference_normal_gravity_potential, atol=1e-6, rtol=0)
    g_n = np.einsum("nji,nj->ni", frames.C_en(np.radians(lat), np.radians(lon)), gravity(FIELD, r_e))
    assert np.max(np.abs(g_n[:, :2])) < 1e-3 * MICROGAL  # no horizontal component on the ellipsoid
    assert np.all(g_n[:, 2] > 9.78)


def test_gravity_magnitude_against_boule_from_minus_400_m_to_40_km():
    lat, lon, h = _grid([-400.0, 0.0, 500.0, 3000.0, 10000.0, 20000.0, 40000.0])
    r_e = _ecef(lat, lon, h)
    magnitude = np.linalg.norm(gravity(FIELD, r_e), axis=1)
    # boule's normal_gravity is the u-component gamma_u of the ellipsoidal-harmonic gradient only
    # (HWM 2-151 drops gamma_beta, zero on the ellipsoid). Rebuild |grad U| with gamma_beta from
    # the beta-derivative of boule's closed-form potential at constant u.
    gamma_u = _boule("normal_gravity", (lon, lat, h), si_units=True)
    lon_ell, beta_deg, u = _boule("geodetic_to_ellipsoidal_harmonic", (lon, lat, h))
    step_rad = 1e-4
    potential = [
        _boule(
            "normal_gravity_potential",
            (lon_ell, beta_deg + sign * np.degrees(step_rad), u),
            coordinate_system="ellipsoidal harmonic",
        )
        for sign in (1.0, -1.0)
    ]
    big_e = boule.WGS84.linear_eccentricity
    gamma_beta = (potential[0] - potential[1]) / (2 * step_rad) / np.sqrt(u**2 + big_e**2 * np.sin(np.radians(beta_deg)) ** 2)
    interior = np.abs(lat) < 89.0  # the beta difference straddles the pole beyond this
    oracle = np.where(interior, np.hypot(gamma_u, np.where(interior, gamma_beta, 0.0)), gamma_u)
    assert np.max(np.abs(magnitude - oracle)) < 1.0 * MICROGAL
    # and boule's gamma_u alone is within 1 uGal of |g| up to 20 km (gamma_beta^2/2g grows as h^2)
    low = h <= 20000.0
    assert np.max(np.abs(magnitude[low] - gamma_u[low])) < 1.0 * MICROGAL


def test_potential_against_boule():
    lat, lon, h = _grid([-400.0, 0.0, 3000.0, 40000.0])
    r_e = _ecef(lat, lon, h)
    v = FIELD.potential(r_e)
    np.testing.assert_allclose(v, _boule("normal_gravitational_potential", (lon, lat, h)), atol=1e-4, rtol=0)
    u = v + _centrifugal_potential(r_e)
    np.testing.assert_allclose(u, _boule("normal_gravity_potential", (lon, lat, h)), atol=1e-4, rtol=0)


@pytest.fixture(scope="module")
def points_e():
    lat, lon, h = _grid([-400.0, 1000.0, 40000.0], n_lat=13, n_lon=3)
    return _ecef(lat, lon, h)


def test_gravitation_is_the_gradient_of_the_potential(points_e):
    step_m = 100.0  # fourth-order stencil: truncation ~1e-14 m/s^2, rounding ~1e-10 m/s^2
    for axis in range(3):
        d = np.zeros(3)
        d[axis] = step_m
        v = {k: FIELD.potential(points_e + k * d) for k in (-2, -1, 1, 2)}
        numeric = (v[-2] - 8 * v[-1] + 8 * v[1] - v[2]) / (12 * step_m)
        np.testing.assert_allclose(FIELD.gravitation(points_e)[:, axis], numeric, atol=0.1 * MICROGAL, rtol=0)


def test_tensor_is_the_jacobian_of_the_gravitation(points_e):
    step_m = 10.0
    tensor = FIELD.gradient(points_e)
    for axis in range(3):
        d = np.zeros(3)
        d[axis] = step_m
        numeric = (FIELD.gravitation(points_e + d) - FIELD.gravitation(points_e - d)) / (2 * step_m)
        np.testing.assert_allclose(tensor[:, :, axis], numeric, atol=1e-3 * EOTVOS, rtol=0)


def test_tensor_is_symmetric_and_harmonic_and_gravity_tensor_has_trace_two_omega_squared(points_e):
    tensor = FIELD.gradient(points_e)
    np.testing.assert_allclose(tensor, np.transpose(tensor, (0, 2, 1)), atol=1e-9 * EOTVOS, rtol=0)
    assert np.max(np.abs(np.trace(tensor, axis1=1, axis2=2))) < 1e-6 * EOTVOS
    plumb = gravity_tensor(FIELD, points_e)
    np.testing.assert_allclose(np.trace(plumb, axis1=1, axis2=2), 2 * OMEGA2, atol=1e-6 * EOTVOS, rtol=0)


def test_plumb_line_tensor_at_45_deg_1_km_matches_the_design_reference():
    lat, lon = np.radians(45.0), np.radians(11.6)
    r_e = frames.geodetic_to_ecef(lat, lon, 1000.0)
    c_en = frames.C_en(lat, lon)[0]
    tensor_n = c_en.T @ gravity_tensor(FIELD, r_e)[0] @ c_en / EOTVOS
    assert tensor_n[0, 0] == pytest.approx(-1539.0, abs=2.0)
    assert tensor_n[1, 1] == pytest.approx(-1534.0, abs=2.0)
    assert tensor_n[2, 2] == pytest.approx(3084.0, abs=2.0)
    assert np.trace(tensor_n) == pytest.approx(10.6, abs=0.1)


def test_vertical_gradient_matches_height_derivative_of_boule_gravity():
    # d|g|/dh along the ellipsoidal normal is -Gamma_DD (plumb-line tensor, NED)
    lat_deg = np.linspace(-85.0, 85.0, 18)
    for h_m in (0.0, 3000.0, 20000.0):
        step_m = 10.0
        upper = _boule("normal_gravity", (0.0, lat_deg, h_m + step_m), si_units=True)
        lower = _boule("normal_gravity", (0.0, lat_deg, h_m - step_m), si_units=True)
        r_e = _ecef(lat_deg, 0.0 * lat_deg, np.full_like(lat_deg, h_m))
        down_e = frames.C_en(np.radians(lat_deg), 0.0 * lat_deg)[:, :, 2]
        gamma_dd = np.einsum("ni,nij,nj->n", down_e, gravity_tensor(FIELD, r_e), down_e)
        np.testing.assert_allclose(gamma_dd, -(upper - lower) / (2 * step_m), atol=0.05 * EOTVOS, rtol=0)
