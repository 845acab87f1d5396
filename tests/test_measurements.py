"""Measurement models: Jacobians against finite differences, covariances against their NED definition."""

from __future__ import annotations

import numpy as np
import pytest

from aidnav import frames
from aidnav.errors import DataError
from aidnav.estimation import BlockSpec, StateLayout
from aidnav.estimation.measurements import MIN_SIGMA_M, baro_height, position_fix, up_direction
from aidnav.units import DEG

LAYOUT = StateLayout((BlockSpec("pos", 1.0), BlockSpec("vel", 1.0), BlockSpec("att", 1.0), BlockSpec("baro_bias", 1.0)))
R_HAT = frames.geodetic_to_ecef(48.1 * DEG, 11.6 * DEG, 3000.0)[0]
V_HAT = np.array([120.0, -200.0, 15.0])


def height(r_e) -> float:
    return float(frames.ecef_to_geodetic(np.asarray(r_e)[None])[2][0])


def test_up_direction_is_the_gradient_of_the_geodetic_height():
    """Central differences of pymap3d's ellipsoidal height (an independent implementation)."""
    h = 1.0
    grad = np.array([(height(R_HAT + h * e) - height(R_HAT - h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(up_direction(R_HAT), grad, atol=1e-8)
    assert np.linalg.norm(up_direction(R_HAT)) == pytest.approx(1.0, abs=1e-14)


def test_baro_row_predicts_the_height_change_of_a_position_error():
    """z(r_hat + dr) - z(r_hat) = H_pos dr to second order; the bias enters with -1."""
    m0 = baro_height(LAYOUT, 10.0, R_HAT, V_HAT, 0.0, 2990.0, 0.1, bias_hat_m=0.5)
    assert m0.z[0] == pytest.approx(height(R_HAT) + 0.5 - 2990.0, abs=1e-6)
    dr = np.array([30.0, -20.0, 40.0])
    m1 = baro_height(LAYOUT, 10.0, R_HAT + dr, V_HAT, 0.0, 2990.0, 0.1, bias_hat_m=0.5)
    assert m1.z[0] - m0.z[0] == pytest.approx(m0.H[0, LAYOUT.slice("pos")] @ dr, abs=1e-3)
    # x_b = b - b_hat: raising the compensation b_hat by 1 m lowers x_b by 1 m and raises z by 1 m
    m2 = baro_height(LAYOUT, 10.0, R_HAT, V_HAT, 0.0, 2990.0, 0.1, bias_hat_m=1.5)
    assert m2.z[0] - m0.z[0] == pytest.approx(-m0.H[0, LAYOUT.slice("baro_bias")][0] * 1.0, abs=1e-12)
    assert m0.H[0, LAYOUT.slice("baro_bias")][0] == -1.0
    assert m0.R[0, 0] == pytest.approx(0.01)


def test_baro_without_bias_block_and_with_a_perfect_sensor():
    layout = StateLayout((BlockSpec("pos", 1.0), BlockSpec("vel", 1.0), BlockSpec("att", 1.0)))
    m = baro_height(layout, 0.0, R_HAT, V_HAT, 0.0, 3000.0, 0.0)
    assert m.H.shape == (1, 9) and np.count_nonzero(m.H) == 3
    assert m.R[0, 0] == MIN_SIGMA_M**2  # a perfect sensor still has a positive-definite R


def test_fix_covariance_is_the_ned_covariance_rotated_to_ecef():
    sigma_n = np.array([1.0, 2.0, 5.0])
    r_fix = R_HAT + np.array([3.0, -4.0, 1.0])
    m = position_fix(LAYOUT, 5.0, R_HAT, V_HAT, 0.0, r_fix, sigma_n)
    lat, lon, _ = frames.ecef_to_geodetic(r_fix[None])
    C_en = frames.C_en(lat, lon)[0]
    np.testing.assert_allclose(C_en.T @ m.R @ C_en, np.diag(sigma_n**2), atol=1e-12)
    # the down axis carries the largest variance: the eigenvector of 25 m^2 is the local vertical
    w, V = np.linalg.eigh(m.R)
    assert w[-1] == pytest.approx(25.0)
    assert abs(V[:, -1] @ up_direction(r_fix)) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(m.z, R_HAT - r_fix, atol=1e-9)
    np.testing.assert_array_equal(m.H[:, :3], np.eye(3))
    assert not m.H[:, 3:].any()


def test_measurements_are_carried_to_their_time_with_the_nominal_velocity():
    dt = 0.004
    m = position_fix(LAYOUT, 5.004, R_HAT, V_HAT, dt, R_HAT, [1.0, 1.0, 1.0])
    np.testing.assert_allclose(m.z, V_HAT * dt, atol=1e-9)
    b0 = baro_height(LAYOUT, 5.0, R_HAT, V_HAT, 0.0, 3000.0, 0.1)
    b1 = baro_height(LAYOUT, 5.004, R_HAT, V_HAT, dt, 3000.0, 0.1)
    assert b1.z[0] - b0.z[0] == pytest.approx(up_direction(R_HAT) @ V_HAT * dt, abs=1e-6)


@pytest.mark.parametrize(
    "call",
    [
        lambda: position_fix(LAYOUT, 0.0, R_HAT, V_HAT, 0.0, [np.nan, 0.0, 0.0], [1.0, 1.0, 1.0]),
        lambda: position_fix(LAYOUT, 0.0, R_HAT, V_HAT, 0.0, R_HAT, [1.0, -1.0, 1.0]),
        lambda: position_fix(LAYOUT, 0.0, R_HAT * np.inf, V_HAT, 0.0, R_HAT, [1.0, 1.0, 1.0]),
        lambda: baro_height(LAYOUT, 0.0, R_HAT, V_HAT, 0.0, np.inf, 0.1),
        lambda: baro_height(LAYOUT, 0.0, R_HAT, V_HAT, 0.0, 3000.0, -0.1),
    ],
)
def test_bad_measurement_input_raises(call):
    with pytest.raises(DataError):
        call()


def test_scalar_geodetic_conversion_matches_pymap3d_over_the_globe():
    """The per-measurement conversion against the geodetic_to_ecef inverse (pole to pole, -10..100 km)."""
    from aidnav.estimation.measurements import geodetic

    rng = np.random.default_rng(5)
    lat = rng.uniform(-np.pi / 2 + 1e-6, np.pi / 2 - 1e-6, 500)
    lon = rng.uniform(-np.pi, np.pi, 500)
    h = rng.uniform(-1e4, 1e5, 500)
    r = frames.geodetic_to_ecef(lat, lon, h)
    got = np.array([geodetic(ri) for ri in r])
    np.testing.assert_allclose(got[:, 0], lat, atol=1e-12)
    np.testing.assert_allclose(got[:, 1], lon, atol=1e-12)
    np.testing.assert_allclose(got[:, 2], h, atol=1e-6)
