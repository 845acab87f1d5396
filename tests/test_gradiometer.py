"""Gradiometer error model: float outputs, the report's first-order error equations, statistics."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from scipy.signal import welch

from aidnav import units
from aidnav.earth import G_NEWTON
from aidnav.errors import AidnavError, ConfigError, DataError
from aidnav.frames import skew
from aidnav.io.schema_aiding import GradiometerConfig
from aidnav.io.sensor_schema import PRESET_DIR, resolve_presets
from aidnav.records import GradiometerSamples
from aidnav.gravity.gradiometer_floats import CALIBRATION_NAMES, calibration_sensitivity, closure, float_outputs, tensor_from_float_outputs
from aidnav.sensors.gradiometer import corrupt_gradients, laplace_trace

VEC6 = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
"""The report's ordering of the six gradients: xx, xy, xz, yy, yz, zz."""


def vec6(G):
    return np.stack([G[..., i, j] for i, j in VEC6], axis=-1)


def point_mass_tensor(r_m: np.ndarray, gm: float = 3.986004418e14) -> np.ndarray:
    """Gravitation tensor of a point mass, ``GM/r^3 (3 u u^T - I)`` [1/s^2] (independent oracle, trace 0)."""
    r = np.linalg.norm(r_m, axis=-1)[..., None, None]
    u = r_m / r[..., 0]
    return gm / r**3 * (3.0 * np.einsum("...i,...j->...ij", u, u) - np.eye(3))


def earth_like_tensors(n: int, seed: int = 1) -> np.ndarray:
    """Tensors of about 1500-3000 E with all six components non-zero (rotated point-mass field)."""
    rng = np.random.default_rng(seed)
    r = rng.normal(size=(n, 3))
    r *= 6.4e6 / np.linalg.norm(r, axis=1, keepdims=True)
    return point_mass_tensor(r)


def stabilised(G, rate_hz=10.0):
    n = len(G)
    return GradiometerSamples(t_s=np.arange(n) / rate_hz, G_m=G, mounting="stabilised")


def config(**kw):
    return GradiometerConfig(**{"mounting": "stabilised", **kw})


# --- error-free chain ---------------------------------------------------------------------


def test_error_free_outputs_rebuild_the_input_tensor():
    G = earth_like_tensors(50) + 7e-9 * np.eye(3)  # a trace as a rotating frame gives
    y = float_outputs(G)
    rebuilt = tensor_from_float_outputs(y, np.trace(G, axis1=1, axis2=2))
    assert np.max(np.abs(rebuilt - G)) < 1e-21  # 1e-12 E
    assert np.max(np.abs(closure(y))) < 1e-21


def test_outputs_are_the_report_combinations():
    G = earth_like_tensors(3)
    y = float_outputs(G)
    expected = np.stack(
        [
            G[:, 2, 0] + G[:, 2, 1],  # XY float, X channel (eq. 7.2.14a)
            G[:, 1, 1] - G[:, 0, 0],  # XY float, Z channel (c)
            G[:, 2, 2] - G[:, 1, 1],  # YZ float, X channel (d)
            G[:, 0, 1] + G[:, 0, 2],  # YZ float, Y channel (e)
            -(G[:, 1, 0] + G[:, 1, 2]),  # ZX float, X channel (g)
            G[:, 0, 0] - G[:, 2, 2],  # ZX float, Y channel (h)
        ],
        axis=1,
    )
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e-22)


def test_perfect_body_unit_returns_the_symmetric_part_of_the_sensed_tensor():
    """G_m = C Gamma C^T - (dOmega + Omega Omega) (eq. 4.8): a perfect unit returns its symmetric
    part Gamma - Omega Omega exactly; the antisymmetric -dOmega is not sensed by the floats."""
    rng = np.random.default_rng(3)
    n = 40
    Gamma = earth_like_tensors(n)
    omega = rng.normal(scale=0.05, size=(n, 3))
    omega_dot = rng.normal(scale=0.01, size=(n, 3))
    W = skew(omega)
    G = Gamma - (skew(omega_dot) + W @ W)
    ideal = GradiometerSamples(t_s=np.arange(n) / 10.0, G_m=G, mounting="body")
    meas, err = corrupt_gradients(ideal, config(mounting="body").spec, np.random.default_rng(0))
    assert np.max(np.abs(meas.G_m - (Gamma - W @ W))) < 1e-15 * np.max(np.abs(G))
    np.testing.assert_allclose(err.trace_per_s2, 2.0 * np.sum(omega**2, axis=1), rtol=1e-12)


# --- Laplace condition ----------------------------------------------------------------------


def airborne() -> GradiometerConfig:
    with (PRESET_DIR / "gradiometer" / "airborne.toml").open("rb") as fh:
        return config(**tomllib.load(fh))


def test_rebuilt_tensor_obeys_the_laplace_condition_stabilised():
    ideal = stabilised(earth_like_tensors(200))
    meas, _ = corrupt_gradients(ideal, airborne().spec, np.random.default_rng(5))
    assert np.max(np.abs(np.trace(meas.G_m, axis1=1, axis2=2))) < 1e-20  # 1e-11 E: rounding
    np.testing.assert_array_equal(meas.G_m, np.swapaxes(meas.G_m, 1, 2))
    rho = 1.225  # air at sea level: -4 pi G rho is about -1.03 E
    cfg = config(**{**airborne().model_dump(), "medium_density_kg_per_m3": rho})
    meas, err = corrupt_gradients(ideal, cfg.spec, np.random.default_rng(5))
    np.testing.assert_allclose(np.trace(meas.G_m, axis1=1, axis2=2), -4 * np.pi * G_NEWTON * rho, rtol=1e-12)
    assert abs(err.trace_per_s2[0] / units.EOTVOS + 1.027) < 0.001


def test_body_unit_trace_from_the_supplied_rate():
    n = 20
    omega = np.tile([0.0, 0.0, 0.1], (n, 1))  # a 0.1 rad/s turn: 2 w^2 = 2e7 E
    W = skew(omega)
    G = earth_like_tensors(n) - W @ W
    ideal = GradiometerSamples(t_s=np.arange(n) / 10.0, G_m=G, mounting="body")
    cfg = config(mounting="body")
    measured_rate = omega * (1.0 + 1e-6)  # a 1 ppm gyro scale error
    meas, err = corrupt_gradients(ideal, cfg.spec, np.random.default_rng(0), omega_im_m=measured_rate)
    dT = 2 * 0.1**2 * ((1 + 1e-6) ** 2 - 1)  # 4e-8 s^-2 of trace error, a third on each diagonal
    np.testing.assert_allclose(np.trace(meas.G_m - G, axis1=1, axis2=2), dT, rtol=1e-6)
    np.testing.assert_allclose(np.diagonal(meas.G_m - G, axis1=1, axis2=2), dT / 3, rtol=1e-6)
    with pytest.raises(DataError, match="omega_im_m"):
        laplace_trace(stabilised(G), 0.0, omega)


def test_calibration_sensitivity_is_the_simulated_error_to_first_order():
    """A body-fixed unit in 1-2 deg/s turns (rotation terms of 1e5-1e6 E): the rebuilt tensor's
    error from the airborne preset's scale factors and angles (noise and biases off) equals
    the sensitivity times the configured errors within second order (1e-3 of the error, which
    is tens of E), and each parameter's column matches a finite difference of the simulation."""
    rng = np.random.default_rng(11)
    n = 30
    W = skew(rng.normal(scale=0.03, size=(n, 3)))
    G = earth_like_tensors(n) - W @ W
    ideal = GradiometerSamples(t_s=np.arange(n) / 10.0, G_m=G, mounting="body")
    calibration = {k: v for k, v in airborne().model_dump().items() if k in ("scale_factor_ppm", "theta_arcsec", "psi_arcsec", "xi_arcsec")}
    cfg = config(mounting="body", **calibration)
    meas, _ = corrupt_gradients(ideal, cfg.spec, np.random.default_rng(0))
    error = meas.G_m - G  # the trace comes from the ideal tensor: the error is trace-free
    S = calibration_sensitivity(G)
    assert S.shape == (n, len(CALIBRATION_NAMES), 3, 3)
    predicted = np.einsum("npij,p->nij", S, cfg.spec.calibration)
    assert np.abs(error).max() > 10.0 * units.EOTVOS
    assert np.abs(predicted - error).max() < 1e-3 * np.abs(error).max()
    for p in (0, 6, 25, 34):  # one scale factor, theta, psi and xi: a one-parameter simulation
        c = np.zeros(len(CALIBRATION_NAMES))
        c[p] = 1e-5
        one = config(
            mounting="body", scale_factor_ppm=tuple(c[:6] / units.PPM),
            theta_arcsec=tuple(map(tuple, c[6:24].reshape(3, 6) / units.ARCSEC)),
            psi_arcsec=tuple(map(tuple, c[24:33].reshape(3, 3) / units.ARCSEC)), xi_arcsec=tuple(c[33:] / units.ARCSEC),
        )  # fmt: skip
        np.testing.assert_allclose(one.spec.calibration, c, rtol=1e-12, atol=1e-20)
        d = corrupt_gradients(ideal, one.spec, np.random.default_rng(0))[0].G_m - G
        np.testing.assert_allclose(d, 1e-5 * S[:, p], rtol=0, atol=1e-4 * np.abs(1e-5 * S[:, p]).max())


# --- the report's first-order error equations ------------------------------------------------


def report_C_xi(xi):
    """Eq. 7.2.22b: g^I = C g^G to first order, rows/columns xx, xy, xz, yy, yz, zz (typed from the report)."""
    x, y, z = xi
    return np.array(
        [
            [1, 2 * z, -2 * y, 0, 0, 0],
            [-z, 1, x, z, -y, 0],
            [y, -x, 1, 0, z, -y],
            [0, -2 * z, 0, 1, 2 * x, 0],
            [0, y, -z, -x, 1, x],
            [0, 0, 2 * y, 0, -2 * x, 1],
        ]
    )


def test_unit_misalignment_is_eq_7_2_22b_to_first_order():
    Gamma = earth_like_tensors(30)
    norm = np.max(np.abs(Gamma))
    residuals = []
    for scale in (1.0, 0.5):
        xi = scale * np.array([2e-4, -1.5e-4, 1e-4])  # about 40 arcsec
        rebuilt = tensor_from_float_outputs(float_outputs(Gamma, xi_rad=xi), 0.0)
        first_order = vec6(Gamma) - np.einsum("ij,nj->ni", report_C_xi(xi), vec6(rebuilt))
        residuals.append(np.max(np.abs(first_order)))
        assert np.max(np.abs(rebuilt - Gamma)) > 50 * residuals[-1]  # the first-order effect dominates
        assert residuals[-1] < 4 * np.sum(xi**2) * norm
    assert 3.0 < residuals[0] / residuals[1] < 5.0  # second order remainder


def report_xy_float_psi(G, psi):
    """Eqs. 7.2.12-7.2.13: XY-float X and Z channels with float misalignment, first order."""
    p1, p2, p3 = psi
    gx = lambda i, j: G[:, i, j]  # noqa: E731
    x_, y_, z_ = 0, 1, 2
    g_zx = gx(z_, x_) - gx(y_, x_) * p1 + (gx(x_, x_) - gx(z_, z_)) * p2 + gx(z_, y_) * p3
    g_zy = gx(z_, y_) + (gx(z_, z_) - gx(y_, y_)) * p1 + gx(x_, y_) * p2 - gx(z_, x_) * p3
    d = gx(y_, y_) - gx(x_, x_) + 2 * gx(y_, z_) * p1 + 2 * gx(x_, z_) * p2 - 4 * gx(x_, y_) * p3
    return g_zx + g_zy, d


def cycle(G, times):
    """Relabel axes x->y->z->x ``times`` times: the XY float of the result is the YZ (1) or ZX (2) float."""
    p = np.roll(np.arange(3), -times)
    return G[:, p][:, :, p]


def test_float_misalignment_is_eq_7_2_12_to_first_order():
    Gamma = earth_like_tensors(30)
    psi = np.array([[1.2e-4, -0.8e-4, 0.5e-4], [-0.6e-4, 1.0e-4, 0.9e-4], [0.7e-4, 0.4e-4, -1.1e-4]])
    y = float_outputs(Gamma, psi_rad=psi)
    y0 = float_outputs(Gamma)
    # float k sees the XY-float equations in axes cycled k times; ZX's X channel has the opposite sign
    for k, (i_off, i_diag, sign) in enumerate(((0, 1, 1.0), (3, 2, 1.0), (4, 5, -1.0))):
        off, diag = report_xy_float_psi(cycle(Gamma, k), np.roll(psi[k], -k))
        scale = np.sum(psi[k] ** 2) * np.max(np.abs(Gamma))
        assert np.max(np.abs(y[:, i_off] - sign * off)) < 6 * scale
        assert np.max(np.abs(y[:, i_diag] - diag)) < 6 * scale
        assert np.max(np.abs(y[:, i_off] - y0[:, i_off])) > 100 * scale


def report_T_theta(t):
    """Eq. 7.2.8, M_F = T M_E, angles [XY, XZ, YX, YZ, ZX, ZY] (typed from the report)."""
    t_xy, t_xz, t_yx, t_yz, t_zx, t_zy = t
    return np.array([[1, -t_yz, t_zy], [t_xz, 1, -t_zx], [-t_xy, t_yx, 1]])


def test_electronic_nonorthogonality_is_eq_7_2_9_to_first_order():
    Gamma = earth_like_tensors(30)
    theta = np.array([1e-4, -2e-4, 1.5e-4, -0.5e-4, 0.8e-4, -1.2e-4])
    y = float_outputs(Gamma, theta_rad=theta)
    # float torques of eq. 7.2.7, three channels each, then M_E = (2 I - T) M_F (first-order inverse)
    a_xy = Gamma[:, 2, 0] + Gamma[:, 2, 1]
    a_yz = Gamma[:, 0, 1] + Gamma[:, 0, 2]
    a_zx = Gamma[:, 1, 0] + Gamma[:, 1, 2]
    M_F = [
        np.stack([a_xy, -a_xy, Gamma[:, 1, 1] - Gamma[:, 0, 0]], 1),
        np.stack([Gamma[:, 2, 2] - Gamma[:, 1, 1], a_yz, -a_yz], 1),
        np.stack([-a_zx, Gamma[:, 0, 0] - Gamma[:, 2, 2], a_zx], 1),
    ]
    used = ((0, 2), (0, 1), (0, 1))
    inv1 = 2 * np.eye(3) - report_T_theta(theta)
    scale = np.sum(theta**2) * np.max(np.abs(Gamma))
    for k in range(3):
        M_E = M_F[k] @ inv1.T
        np.testing.assert_allclose(y[:, 2 * k : 2 * k + 2], M_E[:, used[k]], rtol=0, atol=4 * scale)
    assert np.max(np.abs(y - float_outputs(Gamma))) > 100 * scale


def test_per_float_angles_act_on_their_float_only():
    Gamma = earth_like_tensors(5)
    theta = np.zeros((3, 6))
    theta[1] = 1e-4
    psi = np.zeros((3, 3))
    psi[1] = [1e-4, -1e-4, 2e-4]
    d = float_outputs(Gamma, theta_rad=theta, psi_rad=psi) - float_outputs(Gamma)
    assert np.all(d[:, [0, 1, 4, 5]] == 0.0)
    assert np.all(np.abs(d[:, [2, 3]]) > 1e-13)


def test_bias_on_one_output_maps_through_the_least_squares_rebuild():
    ideal = stabilised(earth_like_tensors(4))
    b = 3.0  # E on XY.z = G_yy - G_xx
    meas, err = corrupt_gradients(ideal, config(bias_E=[0, b, 0, 0, 0, 0]).spec, np.random.default_rng(0))
    dG = (meas.G_m - ideal.G_m) / units.EOTVOS
    np.testing.assert_allclose(np.diagonal(dG, axis1=1, axis2=2), np.tile([-b / 3, b / 3, 0.0], (4, 1)), atol=1e-6)
    np.testing.assert_allclose(err.closure_per_s2 / units.EOTVOS, b, rtol=1e-9)


# --- statistics ------------------------------------------------------------------------------


def test_white_noise_psd_level():
    q = 1.0  # E/sqrt(Hz) per float output
    rate = 10.0
    n = 2**16
    ideal = stabilised(np.repeat(earth_like_tensors(1), n, axis=0), rate)
    meas, err = corrupt_gradients(ideal, config(noise_E_per_sqrt_hz=q, rate_hz=rate).spec, np.random.default_rng(11))
    e = (meas.G_m - ideal.G_m) / units.EOTVOS

    def psd(x):
        f, p = welch(x, fs=rate, nperseg=1024, return_onesided=False, axis=0)
        return np.mean(p, axis=0)

    np.testing.assert_allclose(psd(err.white_per_s2 / units.EOTVOS), q**2, rtol=0.03)
    # rebuild: off-diagonals carry 3/4 and diagonals 2/9 of the output PSD
    np.testing.assert_allclose(psd(e[:, 0, 1]), 0.75 * q**2, rtol=0.03)
    np.testing.assert_allclose(psd(e[:, 1, 2]), 0.75 * q**2, rtol=0.03)
    np.testing.assert_allclose(psd(e[:, 2, 2]), 2 / 9 * q**2, rtol=0.03)


def test_gauss_markov_variance_and_correlation_time():
    sigma, tau, rate, n = 2.0, 50.0, 10.0, 200_000
    ideal = stabilised(np.repeat(earth_like_tensors(1), n, axis=0), rate)
    cfg = config(gm_sigma_E=sigma, gm_tau_s=tau, bias_E=0.7, rate_hz=rate)
    _, err = corrupt_gradients(ideal, cfg.spec, np.random.default_rng(12))
    x = err.bias_per_s2 / units.EOTVOS - 0.7
    # AR(1) with phi = exp(-dt/tau): std of the sample variance about 3 % over six channels
    assert abs(np.mean(x**2) / sigma**2 - 1.0) < 0.12
    lag = int(tau * rate)
    rho = np.mean(x[lag:] * x[:-lag]) / np.mean(x**2)
    assert abs(rho - np.exp(-1.0)) < 0.06


def test_same_seed_same_numbers():
    ideal = stabilised(earth_like_tensors(300))
    a, ea = corrupt_gradients(ideal, airborne().spec, np.random.default_rng(7))
    b, eb = corrupt_gradients(ideal, airborne().spec, np.random.default_rng(7))
    c, _ = corrupt_gradients(ideal, airborne().spec, np.random.default_rng(8))
    np.testing.assert_array_equal(a.G_m, b.G_m)
    np.testing.assert_array_equal(ea.y_per_s2, eb.y_per_s2)
    assert not np.array_equal(a.G_m, c.G_m)


# --- presets and bad values ------------------------------------------------------------------


@pytest.mark.parametrize("name, noise", [("airborne", 1.0), ("future", 0.01), ("perfect", 0.0)])
def test_presets_validate(name, noise):
    table = resolve_presets({"gradiometer": {"preset": name}}, [PRESET_DIR])["gradiometer"]
    cfg = GradiometerConfig.from_table(table, "gradiometer")
    assert cfg.noise_E_per_sqrt_hz == (noise,) * 6


@pytest.mark.parametrize(
    "key, value, shown",
    [
        ("noise_E_per_sqrt_hz", -1.0, "-1.0"),
        ("gm_sigma_E", [1.0, 1.0, 1.0, 1.0, 1.0, -2.0], "-2.0"),
        ("gm_tau_s", 0.0, "0.0"),
        ("rate_hz", 0.0, "0.0"),
        ("theta_arcsec", [3601.0, 0.0, 0.0, 0.0, 0.0, 0.0], "3601.0"),
        ("psi_arcsec", [[0.0, 0.0, 0.0], [0.0, -3700.0, 0.0], [0.0, 0.0, 0.0]], "-3700.0"),
        ("xi_arcsec", 4000.0, "4000.0"),
        ("bias_E", [1.0, 2.0], "[1.0, 2.0]"),
        ("mounting", "gimballed", "gimballed"),
        ("noise_E_per_sqrt_Hz", 1.0, "1.0"),  # the key's former name: told its new one
    ],
)
def test_bad_values_rejected_with_key_and_value(key, value, shown):
    with pytest.raises(ConfigError) as exc:
        GradiometerConfig.from_table({key: value}, "gradiometer")
    msg = str(exc.value)
    assert f"sensors.gradiometer.{key}: expected" in msg
    assert ("renamed to 'noise_E_per_sqrt_hz'" in msg) == (key == "noise_E_per_sqrt_Hz")
    assert msg.endswith(shown) or f"{shown}]" in msg or f"{shown}'" in msg or f"{shown}," in msg


def test_unknown_preset_rejected():
    with pytest.raises(ConfigError, match="airborn'"):
        resolve_presets({"gradiometer": {"preset": "airborn"}}, [PRESET_DIR])


def test_inconsistent_samples_rejected():
    ideal = stabilised(earth_like_tensors(10), rate_hz=10.0)
    with pytest.raises(DataError, match="mounting"):
        corrupt_gradients(ideal, config(mounting="body").spec, np.random.default_rng(0))
    with pytest.raises(DataError, match="sample interval"):
        corrupt_gradients(ideal, config(rate_hz=1.0).spec, np.random.default_rng(0))
    with pytest.raises(AidnavError):
        float_outputs(np.zeros((4, 3)))

