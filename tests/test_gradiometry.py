"""Gravitation from gradients integrated along a path: exactness, the loop drift, errors."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from aidnav import frames
from aidnav.errors import ConfigError, DataError
from aidnav.gravity import FIRST_ORDER, TRAPEZOID, NormalField, PointMasses, integrate_gradients, integrate_step
from aidnav.units import MGAL


def _cubic_field(r):
    """Harmonic cubic potential V = x^3 - 3 x y^2 + x y z (scaled): gradient and Hessian."""
    x, y, z = r[:, 0], r[:, 1], r[:, 2]
    gamma = np.column_stack([3 * x**2 - 3 * y**2 + y * z, -6 * x * y + x * z, x * y])
    tensor = np.empty((len(r), 3, 3))
    tensor[:, 0, 0], tensor[:, 1, 1], tensor[:, 2, 2] = 6 * x, -6 * x, 0.0
    tensor[:, 0, 1] = tensor[:, 1, 0] = -6 * y + z
    tensor[:, 0, 2] = tensor[:, 2, 0] = y
    tensor[:, 1, 2] = tensor[:, 2, 1] = x
    return gamma, tensor


def test_trapezoid_is_exact_for_gradients_linear_in_position():
    rng = np.random.default_rng(11)
    r = np.cumsum(rng.normal(scale=0.1, size=(200, 3)), axis=0)
    gamma, tensor = _cubic_field(r)
    trapezoid = integrate_gradients(r, tensor, gamma[0], rule="trapezoid")
    np.testing.assert_allclose(trapezoid, gamma, rtol=0, atol=1e-12 * np.abs(gamma).max())
    # the first-order rule misses the second-order term 1/2 dGamma dr of every step
    first_order = integrate_gradients(r, tensor, gamma[0], rule="first-order")
    missing = 0.5 * np.einsum("nij,nj->ni", np.diff(tensor, axis=0), np.diff(r, axis=0)).cumsum(axis=0)
    np.testing.assert_allclose(gamma[1:] - first_order[1:], missing, rtol=0, atol=1e-12 * np.abs(gamma).max())
    assert np.abs(missing).max() > 1e-3 * np.abs(gamma).max()


@njit(cache=True)
def _user_integration(gamma0, tensors, steps, rule_code):
    gamma = gamma0.copy()
    for i in range(steps.shape[0]):
        gamma = integrate_step(gamma, tensors[i], tensors[i + 1], steps[i], rule_code)
    return gamma


def test_integrate_step_runs_inside_user_numba_code():
    rng = np.random.default_rng(3)
    r = np.cumsum(rng.normal(scale=0.1, size=(50, 3)), axis=0)
    gamma, tensor = _cubic_field(r)
    for rule, code in (("trapezoid", TRAPEZOID), ("first-order", FIRST_ORDER)):
        reference = integrate_gradients(r, tensor, gamma[0], rule=rule)[-1]
        np.testing.assert_allclose(_user_integration(gamma[0], tensor, np.diff(r, axis=0), code), reference, rtol=1e-14)


@pytest.fixture(scope="module")
def loop():
    """1 h at 250 m/s on a 15 km circle in the horizontal plane at 3 km height, sampled at 1 Hz."""
    lat0, lon0, h0 = np.radians(48.1), np.radians(11.6), 3000.0
    radius_m, speed_mps = 15000.0 / (2 * np.pi), 250.0
    angle = speed_mps / radius_m * np.arange(3601.0)
    c_en = frames.C_en(lat0, lon0)[0]
    centre_e = frames.geodetic_to_ecef(lat0, lon0, h0)[0]
    r_e = centre_e + np.outer(radius_m * np.cos(angle), c_en[:, 0]) + np.outer(radius_m * np.sin(angle), c_en[:, 1])
    # an anomaly: the DESIGN scenario's 5e14 kg at 8 km depth, 10 km east of the loop's centre
    lat, lon, h = frames.ecef_to_geodetic(centre_e + 10000.0 * c_en[:, 1] + (8000.0 + h0) * c_en[:, 2])
    chord_m = 2 * radius_m * np.sin(speed_mps / radius_m / 2)
    return r_e, PointMasses(lat, lon, h, [5e14]), -c_en[:, 2], chord_m


def test_closed_loop_first_order_drifts_by_mgal_trapezoid_stays_at_microgal(loop):
    r_e, anomaly, _, _ = loop
    field = NormalField() + anomaly
    gamma, tensor = field.gravitation(r_e), field.gradient(r_e)
    error = {
        rule: np.linalg.norm(integrate_gradients(r_e, tensor, gamma[0], rule=rule) - gamma, axis=1) / MGAL
        for rule in ("first-order", "trapezoid")
    }
    print(
        f"\n1 h loop: first-order end {error['first-order'][-1]:.3f} mGal, "
        f"trapezoid max {error['trapezoid'].max():.2e} mGal, end {error['trapezoid'][-1]:.2e} mGal"
    )
    assert 1.0 < error["first-order"][-1] < 100.0
    assert error["trapezoid"].max() < 0.01
    # over whole laps the trapezoid sum of a periodic integrand is spectrally accurate
    assert error["trapezoid"][-1] < 1e-4


def test_first_order_drift_of_the_normal_field_matches_the_laplace_prediction(loop):
    # per step the first-order rule misses 1/2 d_k Gamma_ij dr_j dr_k. Where the third derivatives
    # are uniform over the loop (the normal field: sources far away), dr_j dr_k averages over a
    # horizontal circle to ds^2 (I - n n^T)/2 and, by Laplace, the drift per step is -ds^2/4 d_n(Gamma n):
    # about 8 mGal in the hour, mostly up.
    r_e, _, up_e, chord_m = loop
    field = NormalField()
    gamma, tensor = field.gravitation(r_e), field.gradient(r_e)
    drift = gamma[-1] - integrate_gradients(r_e, tensor, gamma[0], rule="first-order")[-1]
    step_m = 5.0
    d_up_tensor = (field.gradient(r_e + step_m * up_e) - field.gradient(r_e - step_m * up_e)) / (2 * step_m)
    predicted = -0.25 * chord_m**2 * np.einsum("nij,j->i", d_up_tensor[:-1], up_e)
    print(f"\nnormal field, first-order drift {np.linalg.norm(drift) / MGAL:.3f} mGal (up {drift @ up_e / MGAL:.3f})")
    np.testing.assert_allclose(drift, predicted, rtol=0, atol=1e-4 * np.linalg.norm(predicted))
    assert 5.0 < drift @ up_e / MGAL < 12.0


def test_unknown_rule_raises_config_error():
    r = np.zeros((2, 3))
    tensor = np.zeros((2, 3, 3))
    with pytest.raises(ConfigError, match="rule"):
        integrate_gradients(r, tensor, np.zeros(3), rule="simpson")
    with pytest.raises(ConfigError, match="rule_code"):
        integrate_step(np.zeros(3), tensor[0], tensor[1], np.ones(3), 7)


def test_inconsistent_shapes_raise_data_error():
    with pytest.raises(DataError, match="Gamma_e"):
        integrate_gradients(np.zeros((3, 3)), np.zeros((2, 3, 3)), np.zeros(3))
    with pytest.raises(DataError, match="gamma0_e"):
        integrate_gradients(np.zeros((3, 3)), np.zeros((3, 3, 3)), np.zeros(2))
    with pytest.raises(DataError, match="r_e"):
        integrate_gradients(np.full((3, 3), np.nan), np.zeros((3, 3, 3)), np.zeros(3))
