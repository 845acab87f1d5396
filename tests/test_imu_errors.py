"""IMU error model: seeded statistics, exact linear maps, quantisation, seeds, config and presets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.signal import welch

from aidnav import units
from aidnav.errors import DataError
from aidnav.io.schema_imu import ImuConfig
from aidnav.io.sensor_schema import PRESET_DIR, resolve_presets
from aidnav.records import ImuSamples
from aidnav.sensors.imu import corrupt_imu

OMEGA_E = 7.292115e-5  # WGS84 Earth rate [rad/s]


def static_imu(n: int, rate_hz: float, lat_deg: float = 48.0) -> ImuSamples:
    """Level, north-pointing IMU at rest (body = NED): f_b = -g down, omega = Earth rate."""
    lat = math.radians(lat_deg)
    t = np.arange(n) / rate_hz
    f = np.tile([0.0, 0.0, -9.81], (n, 1))
    w = np.tile([OMEGA_E * math.cos(lat), 0.0, -OMEGA_E * math.sin(lat)], (n, 1))
    return ImuSamples(t_s=t, f_b=f, omega_ib_b=w)


def moving_imu(n: int, rate_hz: float, seed: int = 99) -> ImuSamples:
    """Arbitrary non-degenerate specific force and rate on all three axes."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    f = rng.normal(0.0, 5.0, (n, 3)) + [1.0, -2.0, -9.8]
    w = rng.normal(0.0, 0.5, (n, 3))
    return ImuSamples(t_s=t, f_b=f, omega_ib_b=w)


def run(ideal: ImuSamples, seed: int = 0, **keys):
    params = ImuConfig(rate_hz=1.0 / (ideal.t_s[1] - ideal.t_s[0]), **keys).spec
    return corrupt_imu(ideal, params, np.random.default_rng(seed))


def residuals(out: ImuSamples, ideal: ImuSamples) -> np.ndarray:
    """(n, 6): accelerometer then gyro output error."""
    return np.hstack([out.f_b - ideal.f_b, out.omega_ib_b - ideal.omega_ib_b])


# ----------------------------------------------------------------------------- white noise


def test_white_noise_variance_and_psd_match_the_densities():
    rate, n = 100.0, 200_000
    vrw_ug, arw_dph = 50.0, 0.1
    ideal = static_imu(n, rate)
    out, _ = run(ideal, 1, accel_vrw_ug_per_sqrt_hz=vrw_ug, gyro_arw_deg_per_sqrt_h=arw_dph)
    e = residuals(out, ideal)
    density = np.r_[[vrw_ug * units.MICRO_G_PER_SQRT_HZ] * 3, [arw_dph * units.DEG_PER_SQRT_H] * 3]
    # sample variance: N(0, d^2/dt) has a relative standard error sqrt(2/n)
    ratio = e.var(axis=0) / (density**2 * rate)
    assert np.all(np.abs(ratio - 1.0) < 5.0 * math.sqrt(2.0 / n))
    # one-sided Welch PSD of white noise of density d (IEEE 952 convention) is 2 d^2
    f, psd = welch(e, fs=rate, nperseg=1024, axis=0)
    band = psd[1:-1] / (2.0 * density**2)
    se = band.std(axis=0, ddof=1) / math.sqrt(band.shape[0])
    assert np.all(np.abs(band.mean(axis=0) - 1.0) < 5.0 * se)
    assert np.all(se < 0.01)


# ----------------------------------------------------------------------------- Gauss-Markov


def test_gauss_markov_bias_variance_and_correlation_time():
    rate, n, tau_s = 10.0, 200_000, 5.0
    sigma_ug, sigma_dph = 40.0, 2.0
    ideal = static_imu(n, rate)
    out, err = run(
        ideal,
        2,
        accel_bias_instability_ug=sigma_ug,
        accel_bias_instability_tau_s=tau_s,
        gyro_bias_instability_deg_per_h=sigma_dph,
        gyro_bias_instability_tau_s=tau_s,
    )
    e = residuals(out, ideal)
    np.testing.assert_allclose(e, np.hstack([err.accel.bias, err.gyro.bias]), rtol=0, atol=1e-12)
    sigma = np.r_[[sigma_ug * units.MICRO_G] * 3, [sigma_dph * units.DEG_PER_H] * 3]
    x = e / sigma  # six independent unit-variance AR(1) series
    phi = math.exp(-1.0 / (rate * tau_s))
    # variance: the sample variance of an AR(1) has variance ~ 2 (1 + phi^2) / (1 - phi^2) / n
    se_var = math.sqrt(2.0 * (1 + phi**2) / (1 - phi**2) / n) / math.sqrt(6)
    assert abs(np.mean(x.var(axis=0)) - 1.0) < 4.0 * se_var
    # autocorrelation at lag T (Bartlett's variance of r_k for an AR(1)) -> exp(-1)
    k = int(rate * tau_s)
    xc = x - x.mean(axis=0)
    r = (xc[k:] * xc[:-k]).sum(axis=0) / (xc * xc).sum(axis=0)
    var_r = ((1 + phi**2) * (1 - phi ** (2 * k)) / (1 - phi**2) - 2 * k * phi ** (2 * k)) / n
    se_r = math.sqrt(var_r / 6)
    assert abs(r.mean() - math.exp(-1.0)) < 4.0 * se_r
    tau_hat = -k / rate / math.log(r.mean())
    assert abs(tau_hat / tau_s - 1.0) < 4.0 * se_r / math.exp(-1.0)


# ----------------------------------------------------------------------------- random walk


def test_random_walk_variance_grows_linearly():
    rate, n, runs = 10.0, 1001, 300
    rrw_dph, brw_ug = 5.0, 30.0
    ideal = static_imu(n, rate)
    ends = []
    for seed in range(runs):
        out, _ = run(ideal, seed, accel_bias_random_walk_ug_per_sqrt_h=brw_ug, gyro_rrw_deg_per_h_per_sqrt_h=rrw_dph)
        ends.append(residuals(out, ideal)[[250, 500, 1000]])
    x = np.array(ends)  # (runs, 3 times, 6 channels)
    K = np.r_[[brw_ug * units.MICRO_G / math.sqrt(units.HOUR)] * 3, [rrw_dph * units.DEG_PER_H_PER_SQRT_H] * 3]
    t = np.array([25.0, 50.0, 100.0])
    ratio = np.mean(x**2 / K**2, axis=(0, 2)) / t
    # E x^2 = K^2 t, each pooled over runs*6 independent walks: relative SE sqrt(2 / (6 runs))
    assert np.all(np.abs(ratio - 1.0) < 4.0 * math.sqrt(2.0 / (6 * runs)))


# ----------------------------------------------------------------------------- turn-on bias


def test_turn_on_bias_is_constant_and_drawn_from_its_sigma():
    ideal = static_imu(5, 100.0)
    draws = []
    for seed in range(2000):
        out, err = run(ideal, seed, accel_bias_ug=25.0, gyro_bias_deg_per_h=0.0035)
        e = residuals(out, ideal)
        np.testing.assert_array_equal(e, np.broadcast_to(e[0], e.shape))
        draws.append(np.r_[err.accel.turn_on_bias / units.MICRO_G, err.gyro.turn_on_bias / units.DEG_PER_H])
    sd = np.array(draws).std(axis=0)
    expected = np.r_[[25.0] * 3, [0.0035] * 3]
    assert np.all(np.abs(sd / expected - 1.0) < 4.0 / math.sqrt(2 * 2000))


# ----------------------------------------------------------------------------- deterministic maps


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def test_scale_nonorthogonality_and_mounting_are_the_analytic_linear_map():
    ideal = moving_imu(64, 100.0)
    out, err = run(
        ideal,
        3,
        accel_scale_factor_ppm=[300.0, 500.0, 800.0],
        accel_nonorthogonality_arcsec=[10.0, 20.0, 30.0, 40.0, 50.0, 60.0],
        mounting_misalignment_arcsec=[100.0, 200.0, 300.0],
        gyro_scale_factor_ppm=200.0,
        gyro_nonorthogonality_arcsec=25.0,
    )
    m = err.mounting_misalignment_rad
    # Rodrigues' formula, written here independently of scipy
    theta = np.linalg.norm(m)
    K = _skew(m / theta)
    C_cb = np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * K @ K
    np.testing.assert_allclose(err.C_cb, C_cb, rtol=0, atol=1e-15)
    assert np.abs(C_cb - (np.eye(3) + _skew(m))).max() < theta**2  # eq. (7.1.6) to first order
    eXZ, eXY, eYZ, eYX, eZY, eZX = err.accel.nonorthogonality_rad  # eq. (7.1.4)
    Ca = np.array([[1.0, -eXZ, eXY], [eYZ, 1.0, -eYX], [-eZY, eZX, 1.0]]) + np.diag(err.accel.scale_factor)
    pYZ, pZY, pXZ, pZX, pXY, pYX = err.gyro.nonorthogonality_rad  # eq. (7.1.8)
    Cg = np.array([[1.0, -pYZ, pZY], [pXZ, 1.0, -pZX], [-pXY, pYX, 1.0]]) + np.diag(err.gyro.scale_factor)
    df = out.f_b - ideal.f_b
    dw = out.omega_ib_b - ideal.omega_ib_b
    np.testing.assert_allclose(df, ideal.f_b @ (Ca @ C_cb - np.eye(3)).T, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(dw, ideal.omega_ib_b @ (Cg @ C_cb - np.eye(3)).T, rtol=1e-10, atol=1e-15)
    # the realised draws are of the configured order (not zero, not the sigma itself)
    s_ppm = err.accel.scale_factor / units.PPM
    assert np.all(s_ppm != 0.0) and np.all(np.abs(s_ppm) < 5 * np.array([300.0, 500.0, 800.0]))


# ----------------------------------------------------------------------------- quantisation


def test_quantization_step_and_remainder_carry():
    ideal = moving_imu(5000, 100.0)
    qa, qg = 0.01, 1e-4
    out, _ = run(ideal, 4, accel_quantization_mps2=qa, gyro_quantization_radps=[qg, 2 * qg, 3 * qg])
    for y, x, q in ((out.f_b, ideal.f_b, np.array([qa] * 3)), (out.omega_ib_b, ideal.omega_ib_b, qg * np.array([1, 2, 3]))):
        counts = y / q
        np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)
        assert np.all(np.abs(y - x) <= q * (1 + 1e-9))  # difference of two carries in [-q/2, q/2]
        drift = np.abs(np.cumsum(y - x, axis=0))
        assert np.all(drift <= q / 2 * (1 + 1e-9))
        assert np.all(drift.max(axis=0) > q / 4)  # the carry is actually exercised


# ----------------------------------------------------------------------------- seeds


def test_same_seed_same_samples_different_seed_different():
    ideal = moving_imu(2000, 100.0)
    table = resolve_presets({"imu": {"preset": "navigation-grade"}}, [PRESET_DIR])["imu"]
    params = ImuConfig(**table).spec
    a, ea = corrupt_imu(ideal, params, np.random.default_rng(np.random.SeedSequence(7)))
    b, eb = corrupt_imu(ideal, params, np.random.default_rng(np.random.SeedSequence(7)))
    c, _ = corrupt_imu(ideal, params, np.random.default_rng(np.random.SeedSequence(8)))
    np.testing.assert_array_equal(a.f_b, b.f_b)
    np.testing.assert_array_equal(a.omega_ib_b, b.omega_ib_b)
    np.testing.assert_array_equal(ea.gyro.bias, eb.gyro.bias)
    assert not np.any(a.f_b == c.f_b)
    assert not np.any(a.omega_ib_b == c.omega_ib_b)


def test_non_uniform_time_is_rejected():
    ideal = static_imu(10, 100.0)
    params = ImuConfig(rate_hz=50.0).spec
    with pytest.raises(DataError, match="uniform step"):
        corrupt_imu(ideal, params, np.random.default_rng(0))


# ----------------------------------------------------------------------------- configuration


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("rate_hz", 0.0),
        ("rate_hz", -100.0),
        ("gyro_arw_deg_per_sqrt_h", -0.1),
        ("accel_vrw_ug_per_sqrt_hz", [1.0, -2.0, 3.0]),
        ("accel_bias_ug", -25.0),
        ("gyro_bias_instability_deg_per_h", -1.0),
        ("gyro_rrw_deg_per_h_per_sqrt_h", -1.0),
        ("accel_bias_random_walk_ug_per_sqrt_h", -1.0),
        ("accel_scale_factor_ppm", -1.0),
        ("gyro_quantization_radps", -1e-6),
        ("accel_bias_instability_tau_s", 0.0),
        ("gyro_bias_instability_tau_s", -5.0),
        ("accel_nonorthogonality_arcsec", 3601.0),
        ("gyro_nonorthogonality_arcsec", [0.0, 0.0, 0.0, 0.0, 0.0, 4000.0]),
        ("mounting_misalignment_arcsec", [7200.0, 0.0, 0.0]),
        ("gyro_bias_deg_per_h", float("nan")),
        ("accel_bias_ug", [1.0, 2.0]),
        ("gyro_scale_factor_ppm", "large"),
    ],
)
def test_config_rejects_non_physical_values_naming_key_and_value(key, value):
    with pytest.raises(ValidationError) as info:
        ImuConfig(**{key: value})
    message = str(info.value)
    assert key in message
    assert repr(value) in message or str(value) in message


def test_config_rejects_unknown_keys():
    with pytest.raises(ValidationError, match="gyro_arw_deg_per_h"):
        ImuConfig(gyro_arw_deg_per_h=0.1)


# ----------------------------------------------------------------------------- presets

PRESETS = sorted(p.stem for p in (PRESET_DIR / "imu").glob("*.toml"))


def load(name: str, **overrides) -> ImuConfig:
    return ImuConfig(**resolve_presets({"imu": {"preset": name, **overrides}}, [PRESET_DIR])["imu"])


def test_all_presets_are_present_and_valid():
    assert {"perfect", "navigation-grade", "tactical-grade", "mems", "grafarend-1979"} <= set(PRESETS)
    for name in PRESETS:
        assert load(name).preset == name


def test_perfect_preset_is_error_free():
    ideal = moving_imu(500, 100.0)
    out, _ = corrupt_imu(ideal, load("perfect").spec, np.random.default_rng(0))
    np.testing.assert_array_equal(out.f_b, ideal.f_b)
    np.testing.assert_array_equal(out.omega_ib_b, ideal.omega_ib_b)


def test_grade_presets_carry_their_class_figures_and_scenario_keys_override():
    nav = load("navigation-grade")
    assert (nav.gyro_bias_deg_per_h, nav.gyro_arw_deg_per_sqrt_h, nav.accel_bias_ug) == (0.0035, 0.002, 25.0)
    tac = load("tactical-grade")
    assert (tac.gyro_bias_deg_per_h, tac.gyro_arw_deg_per_sqrt_h, tac.accel_bias_ug) == (1.0, 0.125, 1000.0)
    mems = load("mems")
    assert math.isclose(mems.gyro_arw_deg_per_sqrt_h * units.DEG_PER_SQRT_H, 0.0038 * units.DEG_PER_S)  # 0.0038 deg/s/sqrt(Hz)
    assert mems.accel_vrw_ug_per_sqrt_hz == 70.0
    over = load("navigation-grade", gyro_arw_deg_per_sqrt_h=0.01, rate_hz=200.0)
    assert (over.gyro_arw_deg_per_sqrt_h, over.rate_hz, over.gyro_bias_deg_per_h) == (0.01, 200.0, 0.0035)


def test_grafarend_preset_reproduces_table_2_accelerometer_variance():
    """Table 2: dt = 0.1 s and var(A) = 0.01 m^2/s^4 per observation."""
    cfg = load("grafarend-1979")
    assert cfg.rate_hz == 10.0
    n = 100_000
    ideal = static_imu(n, cfg.rate_hz)
    out, _ = corrupt_imu(ideal, cfg.spec, np.random.default_rng(5))
    var = (out.f_b - ideal.f_b).var(axis=0)
    assert np.all(np.abs(var / 0.01 - 1.0) < 5.0 * math.sqrt(2.0 / n) + 1e-4)  # + rounding of the preset value
    np.testing.assert_array_equal(out.omega_ib_b, ideal.omega_ib_b)  # no gyro errors in Table 2
