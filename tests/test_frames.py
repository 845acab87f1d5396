"""Frames and Earth: conventions, round trips and special points."""

import numpy as np
import pytest

from aidnav import earth, frames

LATS = np.radians([-90.0, -89.999, -45.0, 0.0, 30.0, 89.999, 90.0])
LONS = np.radians([-180.0, -179.9999, 0.0, 11.64, 179.9999, 180.0])
HEIGHTS = np.array([-400.0, 0.0, 3000.0, 40000.0])


def grid():
    la, lo, h = np.meshgrid(LATS, LONS, HEIGHTS, indexing="ij")
    return la.ravel(), lo.ravel(), h.ravel()


def test_geodetic_round_trip_including_poles_and_date_line():
    lat, lon, h = grid()
    r_e = frames.geodetic_to_ecef(lat, lon, h)
    lat2, lon2, h2 = frames.ecef_to_geodetic(r_e)
    np.testing.assert_allclose(frames.geodetic_to_ecef(lat2, lon2, h2), r_e, atol=1e-6)
    np.testing.assert_allclose(h2, h, atol=1e-6)
    np.testing.assert_allclose(lat2, lat, atol=1e-12)
    away_from_poles = np.abs(lat) < np.radians(89.9)
    dlon = np.angle(np.exp(1j * (lon2 - lon)))  # the date line: -180 and 180 deg are one meridian
    assert np.abs(dlon[away_from_poles]).max() < 1e-12


def test_special_points():
    r = frames.geodetic_to_ecef(np.array([0.0, np.pi / 2, 0.0]), np.array([0.0, 0.0, np.pi / 2]), np.zeros(3))
    np.testing.assert_allclose(r[0], [earth.A_M, 0, 0], atol=1e-6)
    np.testing.assert_allclose(r[1], [0, 0, earth.B_M], atol=1e-6)
    np.testing.assert_allclose(r[2], [0, earth.A_M, 0], atol=1e-6)


def test_C_en_columns_are_north_east_down():
    lat, lon, h = np.radians(48.08), np.radians(11.64), 3000.0
    C = frames.C_en(lat, lon)[0]
    np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(C) == pytest.approx(1.0)
    d = 1e-6
    r0 = frames.geodetic_to_ecef(lat, lon, h)[0]
    north = frames.geodetic_to_ecef(lat + d, lon, h)[0] - r0
    east = frames.geodetic_to_ecef(lat, lon + d, h)[0] - r0
    down = r0 - frames.geodetic_to_ecef(lat, lon, h + 1.0)[0]
    for col, v in zip(C.T, [north, east, down]):
        np.testing.assert_allclose(col, v / np.linalg.norm(v), atol=1e-6)


def test_dcm_composition_convention():
    rng = np.random.default_rng(0)
    C_ab = frames.rotvec_to_dcm(rng.normal(size=3))[0]
    C_bc = frames.rotvec_to_dcm(rng.normal(size=3))[0]
    v_c = rng.normal(size=3)
    np.testing.assert_allclose(C_ab @ (C_bc @ v_c), (C_ab @ C_bc) @ v_c)
    phi = rng.normal(size=(5, 3))
    np.testing.assert_allclose(frames.dcm_to_rotvec(frames.rotvec_to_dcm(phi)), phi, atol=1e-12)


def test_euler_round_trip_and_meaning():
    roll, pitch, yaw = np.radians([10.0]), np.radians([-5.0]), np.radians([120.0])
    C_nb = frames.C_nb_from_euler(roll, pitch, yaw)
    # the body x axis (forward) points along the heading, tilted up by the pitch
    fwd = C_nb[0] @ [1.0, 0.0, 0.0]
    np.testing.assert_allclose(fwd, [np.cos(pitch[0]) * np.cos(yaw[0]), np.cos(pitch[0]) * np.sin(yaw[0]), -np.sin(pitch[0])], atol=1e-15)
    r2, p2, y2 = frames.euler_from_C_nb(C_nb)
    np.testing.assert_allclose([r2[0], p2[0], y2[0]], [roll[0], pitch[0], yaw[0]], atol=1e-14)


def test_skew_is_cross_product():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(2, 4, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", frames.skew(a), b), np.cross(a, b), atol=1e-15)


def test_eci_ecef_rotation_follows_earth_rate():
    t = np.array([0.0, 3600.0, 86164.0905])
    C = frames.C_ie(t)
    np.testing.assert_allclose(C[0], np.eye(3))
    # a point fixed on the equator at longitude 0 moves east in ECI at omega * a
    r_e = np.array([earth.A_M, 0.0, 0.0])
    dt = 1e-3
    v_i = (frames.C_ie(dt)[0] @ r_e - r_e) / dt
    np.testing.assert_allclose(v_i, np.cross(earth.OMEGA_IE_E, r_e), atol=1e-4)  # m/s; the omega^2 a dt/2 chord term is 2e-5
    # one sidereal day is close to a full turn
    np.testing.assert_allclose(C[2], np.eye(3), atol=1e-4)


def test_radii_of_curvature_match_numerical_geometry():
    lat = np.radians(48.0)
    M, N = earth.radii_of_curvature(lat)
    d = 1e-7
    arc_n = np.linalg.norm(frames.geodetic_to_ecef(lat + d, 0.0, 0.0) - frames.geodetic_to_ecef(lat - d, 0.0, 0.0)) / (2 * d)
    arc_e = np.linalg.norm(frames.geodetic_to_ecef(lat, d, 0.0) - frames.geodetic_to_ecef(lat, -d, 0.0)) / (2 * d)
    assert arc_n == pytest.approx(M, rel=1e-8)
    assert arc_e == pytest.approx(N * np.cos(lat), rel=1e-8)


def test_closed_form_euler_matches_scipy_rotation():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(2)
    ypr = rng.uniform(-np.pi / 2 + 0.01, np.pi / 2 - 0.01, size=(50, 3)) * [2.0, 1.0, 2.0]
    expected = Rotation.from_euler("ZYX", ypr).as_matrix()
    np.testing.assert_allclose(frames.C_nb_from_euler(ypr[:, 2], ypr[:, 1], ypr[:, 0]), expected, atol=1e-15)


def test_conversions_accept_read_only_record_arrays():
    phi = np.array([[0.1, -0.2, 0.3]])
    phi.setflags(write=False)
    C = frames.rotvec_to_dcm(phi)
    C.setflags(write=False)
    np.testing.assert_allclose(frames.dcm_to_rotvec(C), phi, atol=1e-15)
    assert len(frames.euler_from_C_nb(C)[0]) == 1
