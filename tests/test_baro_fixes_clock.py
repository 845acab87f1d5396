"""Barometer, position fixes and sampling clock: statistics, ISA table values, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from aidnav.errors import ConfigError, DataError
from aidnav.frames import C_en, ecef_to_geodetic, geodetic_to_ecef
from aidnav.io.schema_aiding import BaroConfig, ClockConfig, FixesConfig
from aidnav.io.sensor_schema import PRESET_DIR, resolve_presets
from aidnav.records import BaroSamples, Trajectory
from aidnav.sensors.baro import corrupt_baro, height_to_pressure_pa, pressure_to_height_m
from aidnav.sensors.clock import sample_times
from aidnav.sensors.fixes import hermite_position, simulate_fixes

# --- barometer -------------------------------------------------------------------------------


def flat_baro(n, rate_hz=1.0, h_m=1000.0):
    return BaroSamples(t_s=np.arange(n) / rate_hz, h_m=np.full(n, h_m))


def test_baro_bias_and_noise_statistics():
    sigma_b, tau, sigma_w, n = 2.0, 60.0, 0.1, 200_000
    cfg = BaroConfig(enabled=True, bias_sigma_m=sigma_b, bias_tau_s=tau, noise_m=sigma_w)
    meas, err = corrupt_baro(flat_baro(n), cfg.spec, np.random.default_rng(21))
    np.testing.assert_allclose(meas.h_m - 1000.0, err.bias_m + err.white_m, rtol=0, atol=1e-12)
    # AR(1), phi = exp(-1/60): sample variance to about 2.4 % (1 sigma)
    assert abs(np.mean(err.bias_m**2) / sigma_b**2 - 1.0) < 0.10
    rho = np.mean(err.bias_m[60:] * err.bias_m[:-60]) / np.mean(err.bias_m**2)
    assert abs(rho - np.exp(-1.0)) < 0.08
    assert abs(np.std(err.white_m) / sigma_w - 1.0) < 0.01  # 0.16 % (1 sigma)
    lag1 = np.mean(err.white_m[1:] * err.white_m[:-1]) / sigma_w**2
    assert abs(lag1) < 4 / np.sqrt(n)


def test_baro_preset_initial_bias_is_stationary():
    """The DESIGN's baro: the bias at the first sample already has its 2 m sigma (unknown at start)."""
    table = resolve_presets({"baro": {"preset": "baro", "enabled": True}}, [PRESET_DIR])["baro"]
    cfg = BaroConfig.from_table(table, "baro")
    assert (cfg.bias_sigma_m, cfg.bias_tau_s, cfg.noise_m) == (2.0, 3600.0, 0.1)
    first = [corrupt_baro(flat_baro(2), cfg.spec, np.random.default_rng(s))[1].bias_m[0] for s in range(2000)]
    assert abs(np.std(first) / 2.0 - 1.0) < 0.07  # 1.6 % (1 sigma)


def test_baro_scale_factor_and_constant_bias():
    cfg = BaroConfig(enabled=True, scale_factor_ppm=100.0, bias_m=-1.5)
    meas, err = corrupt_baro(flat_baro(5, h_m=3000.0), cfg.spec, np.random.default_rng(0))
    np.testing.assert_allclose(meas.h_m, 3000.0 * (1 + 1e-4) - 1.5, rtol=0, atol=1e-9)
    np.testing.assert_allclose(err.scale_m, 0.3, atol=1e-12)


def test_baro_same_seed_same_numbers():
    cfg = BaroConfig(enabled=True, bias_sigma_m=2.0, noise_m=0.1)
    a = corrupt_baro(flat_baro(100), cfg.spec, np.random.default_rng(3))[0].h_m
    b = corrupt_baro(flat_baro(100), cfg.spec, np.random.default_rng(3))[0].h_m
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, corrupt_baro(flat_baro(100), cfg.spec, np.random.default_rng(4))[0].h_m)


def test_baro_rate_must_match_samples():
    with pytest.raises(DataError, match="sample interval"):
        corrupt_baro(flat_baro(10, rate_hz=10.0), BaroConfig(rate_hz=1.0).spec, np.random.default_rng(0))


# ICAO standard atmosphere (Doc 7488), geopotential height [m] -> pressure [Pa], temperature [K]
ISA_TABLE = [
    (0.0, 101325.0),
    (1000.0, 89874.6),
    (2000.0, 79495.2),
    (3000.0, 70108.5),
    (5000.0, 54019.9),
    (8000.0, 35599.8),
    (10000.0, 26436.3),
    (11000.0, 22632.1),
]


@pytest.mark.parametrize("h_m, p_pa", ISA_TABLE)
def test_isa_table_values(h_m, p_pa):
    assert height_to_pressure_pa(h_m) == pytest.approx(p_pa, abs=0.06)  # the table rounds to 0.1 Pa
    assert pressure_to_height_m(p_pa) == pytest.approx(h_m, abs=0.06 / (p_pa * 9.80665 / (287.053 * (288.15 - 0.0065 * h_m))))


def test_isa_inverse_and_hydrostatic_slope():
    h = np.linspace(-400.0, 11000.0, 101)
    np.testing.assert_allclose(pressure_to_height_m(height_to_pressure_pa(h)), h, rtol=0, atol=1e-8)
    # hydrostatic equilibrium of an ideal gas: dh/dp = -R_d T / (p g0), R_d = 287.053 J/(kg K)
    for p0, T0 in ((101325.0, 288.15), (102000.0, 303.15)):
        dp = 1.0
        slope = (pressure_to_height_m(p0 + dp, p0, T0) - pressure_to_height_m(p0 - dp, p0, T0)) / (2 * dp)
        assert slope == pytest.approx(-287.053 * T0 / (p0 * 9.80665), rel=1e-5)
        assert pressure_to_height_m(p0, p0, T0) == 0.0


@pytest.mark.parametrize("p", [np.nan, -1.0, 20000.0])
def test_isa_rejects_pressures_outside_the_troposphere(p):
    with pytest.raises(DataError, match="p_pa"):
        pressure_to_height_m(np.array([101325.0, p]))


@pytest.mark.parametrize(
    "key, value",
    [("noise_m", -0.1), ("bias_sigma_m", -2.0), ("bias_tau_s", 0.0), ("rate_hz", 0.0), ("rate_hz", float("inf")), ("bias_sd_m", 1.0)],
)
def test_baro_bad_values_rejected(key, value):
    with pytest.raises(ConfigError, match=rf"sensors\.baro\.{key}: expected .*, got {value!r}"):
        BaroConfig.from_table({key: value}, "baro")


def test_baro_unknown_preset_rejected():
    with pytest.raises(ConfigError, match=r"sensors\.baro\.preset: expected one of \['baro', 'perfect', 'precise'\], got 'bar'"):
        resolve_presets({"baro": {"preset": "bar"}}, [PRESET_DIR])


# --- position fixes --------------------------------------------------------------------------


def line_truth(duration_s=1000.0, dt_s=1.0):
    """Straight ECEF line at 45 deg latitude, 3 km height, 200 m/s (C_eb = I: unused)."""
    t = np.arange(0.0, duration_s + dt_s / 2, dt_s)
    r0 = geodetic_to_ecef(np.radians(45.0), np.radians(10.0), 3000.0)[0]
    v = np.array([120.0, -80.0, 140.0])
    return Trajectory(t_s=t, r_e=r0 + t[:, None] * v, v_e=np.tile(v, (len(t), 1)), C_eb=np.tile(np.eye(3), (len(t), 1, 1)))


def test_hermite_interpolation_of_a_circle():
    """Cubic Hermite of a 10 km circle sampled at 1 s: O(h^4) error against the analytic position."""
    w, R = 0.02, 10_000.0
    t = np.arange(0.0, 100.0)
    r = R * np.column_stack([np.cos(w * t), np.sin(w * t), np.zeros_like(t)])
    v = R * w * np.column_stack([-np.sin(w * t), np.cos(w * t), np.zeros_like(t)])
    traj = Trajectory(t_s=t, r_e=r + 7e6, v_e=v, C_eb=np.tile(np.eye(3), (len(t), 1, 1)))
    tq = np.arange(0.5, 99.0, 1.0)
    exact = R * np.column_stack([np.cos(w * tq), np.sin(w * tq), np.zeros_like(tq)]) + 7e6
    err = np.abs(hermite_position(traj, tq) - exact).max()
    assert err < R * w**4 / 384 * 1.01  # the Hermite remainder bound h^4 max|r''''| / 384
    np.testing.assert_array_equal(hermite_position(traj, t[:5]), traj.r_e[:5])


def test_fix_noise_sigma_per_ned_axis():
    truth = line_truth(20_000.0)
    cfg = FixesConfig(enabled=True, interval_s=1.0, sigma_m=[1.0, 2.0, 3.0])
    fixes, outliers = simulate_fixes(truth, cfg, np.random.default_rng(31))
    assert not outliers.any()
    lat, lon, _ = ecef_to_geodetic(truth.r_e)
    e_n = np.einsum("nji,nj->ni", C_en(lat, lon), fixes.r_e - truth.r_e)
    np.testing.assert_allclose(np.std(e_n, axis=0), [1.0, 2.0, 3.0], rtol=0.025)  # 0.5 % (1 sigma)
    np.testing.assert_allclose(np.mean(e_n, axis=0), 0.0, atol=4 * 3.0 / np.sqrt(len(e_n)))
    np.testing.assert_array_equal(fixes.sigma_n_m, np.tile([1.0, 2.0, 3.0], (len(fixes), 1)))


def test_fix_interval_outages_and_single_fix():
    truth = line_truth(1000.0)
    cfg = FixesConfig(enabled=True, interval_s=10.0, sigma_m=1.0, outages_s=[[100.0, 200.0], [555.0, 565.0]])
    fixes, _ = simulate_fixes(truth, cfg, np.random.default_rng(0))
    expected = [t for t in np.arange(0.0, 1001.0, 10.0) if not (100 <= t < 200 or 555 <= t < 565)]
    np.testing.assert_array_equal(fixes.t_s, expected)
    assert 200.0 in fixes.t_s and 190.0 not in fixes.t_s
    one, _ = simulate_fixes(truth, FixesConfig(enabled=True, interval_s=0.0, sigma_m=2.0), np.random.default_rng(0))
    np.testing.assert_array_equal(one.t_s, [0.0])
    fine, _ = simulate_fixes(truth, FixesConfig(enabled=True, interval_s=0.25), np.random.default_rng(0))
    np.testing.assert_allclose(fine.r_e, truth.r_e[0] + fine.t_s[:, None] * truth.v_e[0], rtol=0, atol=1e-8)


def test_fix_outlier_rate_and_size():
    truth = line_truth(20_000.0)
    p, size = 0.05, 50.0
    cfg = FixesConfig(enabled=True, interval_s=1.0, outlier_probability=p, outlier_m=size)
    fixes, outliers = simulate_fixes(truth, cfg, np.random.default_rng(32))
    n = len(fixes)
    assert abs(outliers.sum() - p * n) < 4 * np.sqrt(n * p * (1 - p))
    d = np.linalg.norm(fixes.r_e - truth.r_e, axis=1)
    np.testing.assert_allclose(d[outliers], size, rtol=1e-9)
    assert np.all(d[~outliers] < 1e-6)


def test_fixes_same_seed_same_numbers():
    truth = line_truth(100.0)
    cfg = FixesConfig(enabled=True, interval_s=1.0, sigma_m=2.0, outlier_probability=0.1, outlier_m=30.0)
    a, ma = simulate_fixes(truth, cfg, np.random.default_rng(5))
    b, mb = simulate_fixes(truth, cfg, np.random.default_rng(5))
    np.testing.assert_array_equal(a.r_e, b.r_e)
    np.testing.assert_array_equal(ma, mb)


@pytest.mark.parametrize(
    "key, value",
    [
        ("sigma_m", -1.0),
        ("sigma_m", [1.0, 2.0]),
        ("interval_s", -1.0),
        ("outlier_probability", 1.5),
        ("outages_s", [[20.0, 10.0]]),
        ("outages_s", [[1.0]]),
    ],
)
def test_fixes_bad_values_rejected(key, value):
    with pytest.raises(ConfigError, match=rf"sensors\.fixes\.{key}: expected .*got"):
        FixesConfig.from_table({key: value}, "fixes")


def test_fixes_outliers_need_a_size():
    with pytest.raises(ConfigError, match="outlier_m: expected > 0"):
        FixesConfig.from_table({"outlier_probability": 0.1}, "fixes")


# --- clock -----------------------------------------------------------------------------------


def test_clock_disabled_is_exact():
    st = sample_times(0.0, 10.0, 100.0, ClockConfig(), np.random.default_rng(0))
    np.testing.assert_array_equal(st.t_true_s, st.t_tag_s)
    assert len(st.t_tag_s) == 1001 and st.t_tag_s[-1] == 10.0


def test_clock_jitter_statistics_and_random_walk():
    rate, sigma, bias = 100.0, 1e-4, 2e-6
    cfg = ClockConfig(enabled=True, interval_jitter_s=sigma, interval_bias_s=bias)
    st = sample_times(0.0, 1000.0, rate, cfg, np.random.default_rng(41))
    d = np.diff(st.t_true_s) - 1.0 / rate
    n = len(d)
    assert abs(np.std(d) / sigma - 1.0) < 4 * np.sqrt(0.5 / n)
    assert abs(np.mean(d) - bias) < 4 * sigma / np.sqrt(n)
    np.testing.assert_array_equal(np.diff(st.t_tag_s) > 0, True)
    # accumulated error after k intervals: a random walk of sigma sqrt(k) about k * bias
    k = 400
    last = np.array([sample_times(0.0, (k + 10) / rate, rate, cfg, np.random.default_rng(s)).error_s[k] for s in range(1500)])
    assert abs(np.std(last) / (sigma * np.sqrt(k)) - 1.0) < 0.08  # 1.8 % (1 sigma)


def test_clock_strictly_increasing_at_the_jitter_limit():
    rate = 50.0
    cfg = ClockConfig(enabled=True, interval_jitter_s=1.0 / rate / 6.01)
    st = sample_times(0.0, 20_000.0, rate, cfg, np.random.default_rng(42))
    d = np.diff(st.t_true_s)
    assert np.min(d) > 0.0
    assert abs(np.std(d) / cfg.interval_jitter_s - 1.0) < 4 * np.sqrt(0.5 / len(d))  # the floor does not bias it
    assert st.t_true_s[0] >= 0.0 and st.t_true_s[-1] <= 20_000.0


def test_clock_bias_and_offset_are_deterministic():
    cfg = ClockConfig(enabled=True, offset_s=0.003, interval_bias_s=1e-5)
    st = sample_times(0.0, 10.0, 10.0, cfg, np.random.default_rng(0))
    k = np.arange(len(st.t_tag_s))
    np.testing.assert_allclose(st.error_s, 0.003 + k * 1e-5, rtol=0, atol=1e-12)
    assert st.t_true_s[-1] <= 10.0 and len(k) == 100  # the last tag's true instant is past the truth span
    early = sample_times(0.0, 10.0, 10.0, ClockConfig(enabled=True, offset_s=-0.05), np.random.default_rng(0))
    assert early.t_tag_s[0] == 0.1 and early.t_true_s[0] == pytest.approx(0.05)


def test_clock_same_seed_same_numbers():
    cfg = ClockConfig(enabled=True, interval_jitter_s=1e-3)
    a = sample_times(0.0, 100.0, 10.0, cfg, np.random.default_rng(9)).t_true_s
    b = sample_times(0.0, 100.0, 10.0, cfg, np.random.default_rng(9)).t_true_s
    np.testing.assert_array_equal(a, b)


def test_clock_bad_values_rejected():
    with pytest.raises(ConfigError, match=r"clock\.interval_jitter_s: expected < .*, got 0\.01"):
        sample_times(0.0, 1.0, 100.0, ClockConfig(enabled=True, interval_jitter_s=0.01), np.random.default_rng(0))
    with pytest.raises(ConfigError, match=r"rate_hz: expected > 0, got 0\.0"):
        sample_times(0.0, 1.0, 0.0, ClockConfig(), np.random.default_rng(0))
    with pytest.raises(ConfigError, match=r"sensors\.clock\.interval_jitter_s: expected >= 0.0, got -1e-05"):
        ClockConfig.from_table({"interval_jitter_s": -1e-5}, "clock")
