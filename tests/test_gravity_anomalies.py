"""Anomalous masses, sums, packed numba evaluation and geodetic outputs."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest
from numba import njit

from aidnav import earth, frames
from aidnav.errors import ConfigError, DataError
from aidnav.gravity import (
    FieldSum,
    NormalField,
    PointMasses,
    Prisms,
    disturbance,
    gradient_at,
    gravitation_at,
    gravity,
    make_packed,
)
from aidnav.units import EOTVOS, MGAL

LAT0, LON0 = np.radians(48.1), np.radians(11.6)
G = earth.G_NEWTON
PRISM_BOUNDS = np.array([-1000.0, 1500.0, -800.0, 1200.0, -3000.0, -2000.0])


def _enu_to_ecef(enu, lat=LAT0, lon=LON0, h=0.0):
    """Independent ENU -> ECEF through pymap3d."""
    enu = np.atleast_2d(enu)
    x, y, z = pymap3d.enu2ecef(enu[:, 0], enu[:, 1], enu[:, 2], lat, lon, h, deg=False)
    return np.column_stack([x, y, z])


def _newton(r_e, sources_e, mass_kg):
    """Hand formula: gamma = -G m d / |d|^3, Gamma = G m (3 d d^T / |d|^2 - I) / |d|^3."""
    gamma = np.zeros((len(r_e), 3))
    tensor = np.zeros((len(r_e), 3, 3))
    for s, m in zip(sources_e, mass_kg):
        d = r_e - s
        dist = np.linalg.norm(d, axis=1)[:, None]
        gamma += -G * m * d / dist**3
        tensor += G * m * (3 * d[:, :, None] * d[:, None, :] / dist[:, :, None] ** 2 - np.eye(3)) / dist[:, :, None] ** 3
    return gamma, tensor


@pytest.fixture(scope="module")
def masses():
    return PointMasses(
        np.radians([48.3, 48.0, 47.9]), np.radians([12.1, 11.5, 11.8]), [-8000.0, -5000.0, -12000.0], [5e14, -2e14, 8e14]
    )


@pytest.fixture(scope="module")
def prisms():
    return Prisms([LAT0, LAT0 + 0.001], [LON0, LON0 - 0.002], [PRISM_BOUNDS, PRISM_BOUNDS + 500.0], [400.0, -250.0])


@pytest.fixture(scope="module")
def airborne_e():
    rng = np.random.default_rng(7)
    enu = np.column_stack([rng.uniform(-20e3, 20e3, 25), rng.uniform(-20e3, 20e3, 25), rng.uniform(500.0, 5000.0, 25)])
    return _enu_to_ecef(enu)


def test_point_masses_follow_newtons_law(masses, airborne_e):
    sources_e = frames.geodetic_to_ecef(np.radians([48.3, 48.0, 47.9]), np.radians([12.1, 11.5, 11.8]), [-8e3, -5e3, -12e3])
    gamma, tensor = _newton(airborne_e, sources_e, [5e14, -2e14, 8e14])
    np.testing.assert_allclose(masses.gravitation(airborne_e), gamma, rtol=0, atol=1e-12 * np.abs(gamma).max())
    np.testing.assert_allclose(masses.gradient(airborne_e), tensor, rtol=0, atol=1e-12 * np.abs(tensor).max())


def test_design_point_mass_gives_28_mgal_straight_above():
    # DESIGN: 5e14 kg at 8 km depth gives about 28 mGal at 3 km height above it
    lat, lon = np.radians(48.3), np.radians(12.1)
    field = PointMasses([lat], [lon], [-8000.0], [5e14])
    xi, eta, dg = disturbance(field, frames.geodetic_to_ecef(lat, lon, 3000.0))
    assert dg[0] == pytest.approx(G * 5e14 / 11000.0**2, rel=1e-12)
    assert dg[0] / MGAL == pytest.approx(27.6, abs=0.1)
    assert abs(xi[0]) < 1e-12 and abs(eta[0]) < 1e-12


def test_deflection_signs_follow_the_geodetic_convention():
    # a mass north-east of the point and below it pulls the plumb line north-east and down:
    # dg_N, dg_E > 0 so xi, eta < 0 (zenith tilted south-west), dg > 0
    offset_enu = np.array([4000.0, 3000.0, -9000.0])
    source_e = _enu_to_ecef(offset_enu)
    lat, lon, h = frames.ecef_to_geodetic(source_e)
    field = PointMasses(lat, lon, h, [3e14])
    xi, eta, dg = disturbance(field, _enu_to_ecef([0.0, 0.0, 0.0]))
    dist = np.linalg.norm(offset_enu)
    g0 = np.linalg.norm(gravity(NormalField(), _enu_to_ecef([0.0, 0.0, 0.0])))
    assert xi[0] == pytest.approx(-G * 3e14 * 3000.0 / dist**3 / g0, rel=1e-9)
    assert eta[0] == pytest.approx(-G * 3e14 * 4000.0 / dist**3 / g0, rel=1e-9)
    assert dg[0] == pytest.approx(G * 3e14 * 9000.0 / dist**3, rel=1e-9)


def test_prism_below_the_point_pulls_down_in_ned(prisms):
    single = Prisms([LAT0], [LON0], [PRISM_BOUNDS], [400.0])
    r_e = _enu_to_ecef([250.0, 200.0, 3000.0])  # above the prism's centre
    gamma_n = frames.C_en(LAT0, LON0)[0].T @ single.gravitation(r_e)[0]
    assert gamma_n[2] > 0.0
    assert np.hypot(gamma_n[0], gamma_n[1]) < 1e-12 * gamma_n[2] + 1e-15
    # the negative density flips the sign
    np.testing.assert_allclose(
        Prisms([LAT0], [LON0], [PRISM_BOUNDS], [-400.0]).gravitation(r_e), -single.gravitation(r_e), rtol=1e-14
    )


def test_prism_matches_a_fine_point_mass_discretisation():
    density, cells = 400.0, (25, 20, 10)
    west, east, south, north, bottom, top = PRISM_BOUNDS
    sizes = np.array([east - west, north - south, top - bottom]) / cells
    axes = [low + size * (np.arange(n) + 0.5) for low, size, n in zip((west, south, bottom), sizes, cells)]
    centres_enu = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    lat, lon, h = frames.ecef_to_geodetic(_enu_to_ecef(centres_enu))
    discretised = PointMasses(lat, lon, h, np.full(len(lat), density * np.prod(sizes)))
    prism = Prisms([LAT0], [LON0], [PRISM_BOUNDS], [density])
    r_e = _enu_to_ecef([[0.0, 0.0, 3000.0], [6000.0, -2000.0, 3000.0], [-3000.0, 4000.0, 500.0]])
    gamma, tensor = prism.gravitation(r_e), prism.gradient(r_e)
    # midpoint rule: relative error ~ (cell / distance)^2 / 24, about 1e-5 here
    np.testing.assert_allclose(discretised.gravitation(r_e), gamma, rtol=0, atol=2e-4 * np.abs(gamma).max())
    np.testing.assert_allclose(discretised.gradient(r_e), tensor, rtol=0, atol=2e-4 * np.abs(tensor).max())


@pytest.mark.parametrize("which", ["masses", "prisms", "sum"])
def test_tensor_is_the_jacobian_of_the_gravitation(which, masses, prisms, airborne_e):
    field = {"masses": masses, "prisms": prisms, "sum": NormalField() + masses + prisms}[which]
    step_m = 1.0
    tensor = field.gradient(airborne_e)
    for axis in range(3):
        d = np.zeros(3)
        d[axis] = step_m
        numeric = (field.gravitation(airborne_e + d) - field.gravitation(airborne_e - d)) / (2 * step_m)
        np.testing.assert_allclose(tensor[:, :, axis], numeric, atol=1e-4 * EOTVOS, rtol=0)


def test_tensors_are_symmetric_harmonic_outside_and_poisson_inside(masses, prisms, airborne_e):
    for field in (masses, prisms):
        tensor = field.gradient(airborne_e)
        np.testing.assert_allclose(tensor, np.transpose(tensor, (0, 2, 1)), atol=1e-9 * EOTVOS, rtol=0)
        assert np.max(np.abs(np.trace(tensor, axis1=1, axis2=2))) < 1e-6 * EOTVOS
    single = Prisms([LAT0], [LON0], [PRISM_BOUNDS], [400.0])
    inside_e = _enu_to_ecef([[100.0, 50.0, -2500.0], [-900.0, 1100.0, -2010.0]])
    trace = np.trace(single.gradient(inside_e), axis1=1, axis2=2)
    np.testing.assert_allclose(trace, -4 * np.pi * G * 400.0, rtol=1e-9)


def test_field_sum_superposes_and_concatenates(masses, prisms, airborne_e):
    normal = NormalField()
    total = normal + masses + prisms
    parts = normal.gravitation(airborne_e) + masses.gravitation(airborne_e) + prisms.gravitation(airborne_e)
    np.testing.assert_allclose(total.gravitation(airborne_e), parts, rtol=1e-14, atol=0)
    packed = total.packed()
    assert packed.normal == 1.0
    assert packed.point_masses.shape == (3, 4) and packed.prisms.shape == (2, 19)
    assert sum([masses, prisms]).packed().point_masses.shape == (3, 4)
    assert FieldSum(masses, FieldSum(masses, prisms)).packed().point_masses.shape == (6, 4)
    empty = FieldSum()
    np.testing.assert_array_equal(empty.gravitation(airborne_e), 0.0)
    np.testing.assert_array_equal(empty.gradient(airborne_e), 0.0)
    assert PointMasses([], [], [], []).packed().point_masses.shape == (0, 4)


@njit
def _user_loop(r_e, packed):
    """What the mechanization does: evaluate the packed field inside its own numba loop."""
    gamma = np.empty((r_e.shape[0], 3))
    tensor = np.empty((r_e.shape[0], 3, 3))
    for i in range(r_e.shape[0]):
        gamma[i] = gravitation_at(r_e[i], packed)
        tensor[i] = gradient_at(r_e[i], packed)
    return gamma, tensor


def test_packed_kernels_run_inside_user_numba_code(airborne_e):
    sources_e = frames.geodetic_to_ecef(np.radians([48.2, 48.0]), np.radians([11.7, 11.5]), [-6e3, -9e3])
    rows = np.column_stack([sources_e, [4e14, -1e14]])
    gamma, tensor = _user_loop(airborne_e, make_packed(point_masses=rows))
    gamma_ref, tensor_ref = _newton(airborne_e, sources_e, [4e14, -1e14])
    np.testing.assert_allclose(gamma, gamma_ref, rtol=0, atol=1e-12 * np.abs(gamma_ref).max())
    np.testing.assert_allclose(tensor, tensor_ref, rtol=0, atol=1e-12 * np.abs(tensor_ref).max())
    # the normal weight switches the WGS84 field in and out
    with_normal, _ = _user_loop(airborne_e, make_packed(1.0, rows))
    np.testing.assert_allclose(with_normal - gamma, NormalField().gravitation(airborne_e), rtol=1e-13)


@pytest.mark.parametrize(
    "build, field_name",
    [
        (lambda: PointMasses([2.0], [0.0], [0.0], [1.0]), "PointMasses.lat_rad"),
        (lambda: PointMasses([0.1, 0.2], [0.0], [0.0, 0.0], [1.0, 1.0]), "PointMasses.lon_rad"),
        (lambda: PointMasses([0.1], [0.0], [np.nan], [1.0]), "PointMasses.h_m"),
        (lambda: Prisms([0.1], [0.0], [[1.0, 0.0, 0.0, 1.0, 0.0, 1.0]], [1.0]), "Prisms.bounds_enu_m[0]"),
        (lambda: Prisms([0.1], [0.0], [[0.0, 1.0, 0.0, 1.0, 0.0]], [1.0]), "Prisms.bounds_enu_m"),
        (lambda: FieldSum(NormalField(), 3.0), "FieldSum.fields[1]"),
        (lambda: make_packed(point_masses=np.zeros((2, 3))), "packed.point_masses"),
    ],
)
def test_bad_sources_raise_config_error_naming_the_field(build, field_name):
    with pytest.raises(ConfigError, match=field_name.replace("[", r"\[").replace("]", r"\]")):
        build()


def test_bad_points_raise_data_error(masses):
    with pytest.raises(DataError, match="r_e"):
        masses.gravitation(np.zeros((4, 2)))
    with pytest.raises(DataError, match="r_e"):
        masses.gradient(np.array([[np.nan, 0.0, 7e6]]))
