"""The gradiometer's calibration errors (scale factors, angles) as EKF states.

They act on the whole sensed tensor, which on a body-fixed unit is dominated by the rotation
terms (some 1e5 E in a turn, against a few thousand E of gradients). Oracles: the nonlinear
sensor model of :mod:`aidnav.sensors.gradiometer` (the first-order map and the error model's
columns must be its derivative) and the chi-square band of the NEES of a consistent filter.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aidnav.analysis.consistency import monte_carlo_consistency
from aidnav.errors import ConfigError
from aidnav.estimation import BlockSpec, ErrorModel, ErrorModelParams, StateLayout
from aidnav.estimation.ekf import settings_from_config
from aidnav.io.scenario import load_scenario
from aidnav.gravity.gradiometer_floats import COMMON_CALIBRATION_NAMES, common_calibration_sensitivity, float_outputs, tensor_from_float_outputs
from aidnav.units import EOTVOS
from test_body_gradiometer import SCENARIO, _nees

RNG = np.random.default_rng(12)
W = np.array([0.004, -0.02, 0.03])  # body rate of a banked turn [rad/s]
A = RNG.standard_normal((3, 3)) * 3000 * EOTVOS
G_SENSED = 0.5 * (A + A.T) - (np.outer(W, W) - W @ W * np.eye(3))  # gradients and rotation terms [1/s^2]
C_EM = Rotation.from_euler("xyz", [0.4, -0.3, 1.2]).as_matrix()
V_E = np.array([150.0, -180.0, 20.0])


def rebuilt_error(x: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Error of the rebuilt trace-free components from the nonlinear sensor model, errors ``x``."""
    y0 = float_outputs(G[None])
    y = (1.0 + x[:6]) * float_outputs(G[None], theta_rad=x[6:12], psi_rad=-x[12:15])  # rho = xi - psi
    d = tensor_from_float_outputs(y, 0.0)[0] - tensor_from_float_outputs(y0, 0.0)[0]
    return np.array([d[0, 0], d[0, 1], d[0, 2], d[1, 1], d[1, 2]])


def test_the_first_order_map_is_the_derivative_of_the_sensor_model():
    """Central differences of the nonlinear float outputs, per parameter, against ``N G``."""
    N = common_calibration_sensitivity()
    assert N.shape == (5, len(COMMON_CALIBRATION_NAMES), 9)
    h = 1e-6
    for p in range(len(COMMON_CALIBRATION_NAMES)):
        e = np.eye(len(COMMON_CALIBRATION_NAMES))[p] * h
        numeric = (rebuilt_error(e, G_SENSED) - rebuilt_error(-e, G_SENSED)) / (2 * h)
        np.testing.assert_allclose(N[:, p] @ G_SENSED.ravel(), numeric, rtol=1e-6, atol=1e-9 * np.abs(G_SENSED).max(), err_msg=COMMON_CALIBRATION_NAMES[p])
    # xi and psi act only through their difference: a common float misalignment is a unit misalignment
    x = RNG.standard_normal(3) * 1e-5
    y_xi = float_outputs(G_SENSED[None], xi_rad=x)
    y_psi = float_outputs(G_SENSED[None], psi_rad=-x)
    np.testing.assert_allclose(y_xi, y_psi, rtol=0, atol=1e-9 * np.abs(y_xi).max())


def test_error_model_columns_are_the_growth_of_the_gravity_error():
    """``dgamma' = C_em dD C_me v`` for the calibration columns of ``F``, dD from the sensor model."""
    layout = StateLayout((BlockSpec("pos", 1.0), BlockSpec("vel", 1.0), BlockSpec("att", 1.0), BlockSpec("gravity", 1.0), BlockSpec("gradiometer_calibration", 1.0)))
    model = ErrorModel(layout, ErrorModelParams(gravity="gradiometer", gradiometer_mounting="body"))
    assert model.needs_G_m and model.needs_C_em
    F, _, _ = model.continuous(V_E, C_EM, [0.0, 0.0, -9.8], W, np.zeros((3, 3)), C_EM, G_SENSED)
    cols = F[layout.slice("gravity"), layout.slice("gradiometer_calibration")]
    h = 1e-6
    for p in range(len(COMMON_CALIBRATION_NAMES)):
        e = np.eye(len(COMMON_CALIBRATION_NAMES))[p] * h
        d = (rebuilt_error(e, G_SENSED) - rebuilt_error(-e, G_SENSED)) / (2 * h)
        dD = np.array([[d[0], d[1], d[2]], [d[1], d[3], d[4]], [d[2], d[4], -d[0] - d[3]]])
        np.testing.assert_allclose(cols[:, p], C_EM @ dD @ C_EM.T @ V_E, rtol=1e-6, atol=1e-9 * np.abs(cols).max())
    with pytest.raises(Exception, match="continuous.G_m"):
        model.continuous(V_E, C_EM, [0.0, 0.0, -9.8], W, np.zeros((3, 3)), C_EM)


def test_gradient_map_columns_are_the_derivative_of_the_measurement():
    """A body-fixed record corrupted by calibration errors ``x`` (nonlinear sensor model) moves the
    map measurement by ``H x`` to first order; the window's sensed tensor is the ``G_m`` argument."""
    from aidnav import frames
    from aidnav.estimation.measurements import gradient_map_match
    from aidnav.gravity import NormalField
    from aidnav.gravity.gradient_map import GradientMap
    from aidnav.records import GradiometerSamples

    layout = StateLayout((BlockSpec("pos", 1.0), BlockSpec("vel", 1.0), BlockSpec("att", 1.0), BlockSpec("gravity", 1.0), BlockSpec("gradiometer_calibration", 1.0)))
    r_e = frames.geodetic_to_ecef(np.radians(48.1), np.radians(11.6), 3000.0)[0]
    gmap = GradientMap.around_track(NormalField(), r_e[None], 1000.0, 3000.0)
    C_bm = frames.rotvec_to_dcm(np.array([0.05, 0.1, -0.02]))[0]
    grad = GradiometerSamples(np.array([0.0, 1.0]), np.zeros((2, 3, 3)), "body", C_bm=C_bm)
    C_eb = C_EM
    T_true = C_eb.T @ gmap.gradient(r_e)[0] @ C_eb  # rotation-free tensor, body axes

    def z(x):
        d = rebuilt_error(x, G_SENSED)
        dD = np.array([[d[0], d[1], d[2]], [d[1], d[3], d[4]], [d[2], d[4], -d[0] - d[3]]])
        T = T_true + C_bm @ dD @ C_bm.T
        return gradient_map_match(layout, 10.0, r_e, V_E, C_eb, np.zeros(3), 0.0, T, 1.0, grad, gmap, np.eye(5) * EOTVOS, EOTVOS, G_SENSED)

    H = z(np.zeros(15)).H[:, layout.slice("gradiometer_calibration")]
    x = np.concatenate([np.full(6, 100e-6), np.full(9, 2e-5)]) * np.sign(RNG.standard_normal(15))
    dz = 0.5 * (z(x).z - z(-x).z)
    np.testing.assert_allclose(dz, H @ x, rtol=0, atol=1e-6 * np.abs(dz).max())
    assert np.abs(dz).max() > 10 * EOTVOS  # the rotation terms, not the gradients


STATES = (
    '["pos", "vel", "att", "accel_bias", "gyro_bias", "accel_bias_instability", "gyro_bias_instability", "accel_scale", "gyro_scale",'
    ' "accel_misalignment", "gyro_misalignment", "gravity", "gradiometer_bias", "gradiometer_bias_instability",'
    ' "gradiometer_calibration", "baro_bias", "baro_bias_instability"]'
)
BODY = [
    "trajectory.segments[0].duration_s=60",  # level, then the 25 deg banked turn and the climb
    "sensors.gradiometer.mounting=body",  # with every error of the airborne preset
    f"estimators.ekf-gradiometer.states={STATES}",
]


def test_the_default_block_takes_the_preset_and_refuses_per_float_angles():
    cfg = load_scenario(SCENARIO, BODY)
    g = cfg.sensors.gradiometer
    spec = settings_from_config(cfg.estimators["ekf-gradiometer"], cfg.sensors).layout["gradiometer_calibration"]
    assert spec.process == "constant" and spec.sigma0[0] == pytest.approx(abs(g.scale_factor_ppm[0]) * 1e-6)
    per_float = load_scenario(SCENARIO, [*BODY, "sensors.gradiometer.theta_arcsec=[[1, 2, 3, 4, 5, 6], [1, 2, 3, 4, 5, 6], [0, 0, 0, 0, 0, 0]]"])
    with pytest.raises(ConfigError, match="sensors.gradiometer.theta_arcsec"):
        settings_from_config(per_float.estimators["ekf-gradiometer"], per_float.sensors)


@pytest.mark.slow
def test_twenty_seed_monte_carlo_with_the_calibration_errors_is_consistent():
    """20 seeds of 400 s through the turn, the full airborne preset: mean NEES inside the 95 % band,
    at least 90 % of the epochs inside theirs (without the calibration states: 17.1)."""
    rep = monte_carlo_consistency(_nees(range(1, 21), 400.0, BODY), 9)
    assert rep.mean_inside and rep.fraction_inside >= 0.9
