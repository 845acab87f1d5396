"""Vertical-channel study: loop design, stability, final values, unaided growth, Kalman consistency."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from aidnav.studies import vertical as v
from aidnav.errors import ConfigError
from aidnav.io.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "cruise-gradiometer.toml"


@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("tau_s", [30.0, 100.0, 400.0, 2000.0])
def test_poles_are_the_designed_multiple_pole(order, tau_s):
    gains = v.loop_gains(order, tau_s)
    A, _ = v.loop_matrices(gains)
    # state-space eigenvalues (independent of the polynomial) and the polynomial's roots
    for poles in (np.linalg.eigvals(A), v.closed_loop_poles(gains)):
        assert len(poles) == order
        # an n-fold root is perturbed by ~eps^(1/n) in relative terms
        np.testing.assert_allclose(poles, -1.0 / tau_s, rtol=2e-4 if order == 3 else 1e-6, atol=0)
    np.testing.assert_allclose(v.characteristic_polynomial(gains), np.poly(np.full(order, -1.0 / tau_s)), rtol=1e-9, atol=1e-14)


def _max_real_pole(tau_s: float) -> float:
    A, _ = v.loop_matrices(v.loop_gains(3, tau_s, compensate=False))
    return float(np.max(np.linalg.eigvals(A).real))


def test_uncompensated_third_order_loop_goes_unstable_near_930_s():
    assert _max_real_pole(600.0) < 0.0
    assert _max_real_pole(1200.0) > 0.0
    lo, hi = 600.0, 1200.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _max_real_pole(mid) < 0.0 else (lo, mid)
    tau_star = 0.5 * (lo + hi)
    assert tau_star == pytest.approx(v.stability_threshold_tau_s(), abs=0.01)
    assert tau_star == pytest.approx(math.sqrt(8.0 / 3.0) * v.TAU_V_S, rel=1e-9)
    assert 925.0 < tau_star < 936.0
    # with 2g/R in k2 the same τ is stable
    A, _ = v.loop_matrices(v.loop_gains(3, 1200.0))
    assert np.max(np.linalg.eigvals(A).real) < 0.0


@pytest.mark.parametrize("order", [2, 3])
def test_steady_state_matches_simulation(order):
    tau_s, b, e = 40.0, 2.0e-4, 3.0  # 600 s = 15 τ: the t² e^{-t/τ} transient is below 1e-4
    n = 600
    h = v.simulate_loop(v.loop_gains(order, tau_s), 1.0, np.full(n, b), np.full(n, e))
    expected = v.steady_state_height_m(order, tau_s, b, e)
    assert h[-1] == pytest.approx(expected, rel=1e-4)
    if order == 2:  # by hand: 1600 s² · 2e-4 m/s² + (1 + ω² 1600 s²) · 3 m
        assert expected == pytest.approx(0.32 + 3.0 * (1.0 + 1600.0 * v.OMEGA_V2_PER_S2), rel=1e-12)
    else:
        assert expected == e


def test_unaided_growth_is_cosh():
    t = np.arange(601.0)
    h = v.simulate_loop(None, 1.0, np.zeros(600), np.zeros(600), dh0_m=1.0)
    np.testing.assert_allclose(h, np.cosh(t / v.TAU_V_S), rtol=1e-10)
    b = 1.0e-4
    h_b = v.simulate_loop(None, 1.0, np.full(600, b), np.zeros(600))
    np.testing.assert_allclose(h_b, b * v.TAU_V_S**2 * (np.cosh(t / v.TAU_V_S) - 1.0), rtol=1e-8, atol=1e-12)
    # DESIGN's figure: 1 m of initial error becomes about 277 m in one hour
    assert math.cosh(3600.0 / v.TAU_V_S) == pytest.approx(277.0, rel=0.02)


def test_kalman_sigma_covers_its_error():
    tuning = v.KalmanTuning(
        sigma_h0_m=0.5, sigma_v0_mps=0.01, sigma_accel_bias_mps2=2.5e-4, q_accel_bias_m2ps5=0.0, q_v_m2ps3=(5e-4) ** 2,
        sigma_baro_bias_m=2.0, tau_baro_bias_s=600.0, sigma_baro_noise_m=0.3,
    )
    rng = np.random.default_rng(7)
    n, dt, runs = 600, 1.0, 40
    phi = math.exp(-dt / tuning.tau_baro_bias_s)
    nees = []
    for _ in range(runs):
        da = tuning.sigma_accel_bias_mps2 * rng.standard_normal() + math.sqrt(tuning.q_v_m2ps3 / dt) * rng.standard_normal(n)
        dh = v.simulate_loop(None, dt, da, np.zeros(n), tuning.sigma_h0_m * rng.standard_normal(), tuning.sigma_v0_mps * rng.standard_normal())
        bias = np.empty(n)
        bias_prev = tuning.sigma_baro_bias_m * rng.standard_normal()
        for k in range(n):
            bias_prev = phi * bias_prev + tuning.sigma_baro_bias_m * math.sqrt(1 - phi**2) * rng.standard_normal()
            bias[k] = bias_prev
        e = bias + tuning.sigma_baro_noise_m * rng.standard_normal(n)
        err, sig = v.kalman_vertical(tuning, dt, dh, e)
        nees.append((err / sig) ** 2)
    nees = np.array(nees)
    # time-averaged normalised squared error over 40 runs: a χ² mean of 1; the samples within a
    # run are correlated, so the bound is loose but still fails for a 2× wrong σ (mean 4 or 0.25)
    assert 0.6 < nees.mean() < 1.5
    assert np.mean(nees <= 9.0) > 0.98
    # a filter that ignored the baro bias would be badly overconfident: its σ cannot explain the bias
    assert sig[-1] < 2.0


def test_gravity_forcing_of_the_sources():
    from aidnav.io.scenario import load_scenario
    from aidnav.pipeline import build_truth, simulate_sensors

    cfg = load_scenario(SCENARIO, ["scenario.duration_s=600"])
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    t = np.arange(0.5, 600.0, 1.0)
    normal = v.gravity_error_up("normal", truth, data, t)
    grad = v.gravity_error_up("gradiometer", truth, data, t)
    # the scenario's disturbances run to ±40 mGal (22 mGal RMS over the hour)
    rms_normal = np.sqrt(np.mean(normal**2))
    assert 5e-5 < rms_normal < 5e-4
    # the integrated gradients are a far better gravity model than the normal field
    assert np.sqrt(np.mean(grad**2)) < 0.2 * rms_normal
    assert not np.any(v.gravity_error_up("truth", truth, data, t))


def test_vertical_study_writes_json_and_plot(tmp_path):
    result = v.vertical_study(load_scenario(SCENARIO, ["scenario.duration_s=600"]), tau_s=100.0, baro_levels=("precise",))
    assert result.write(tmp_path) == tmp_path / "vertical.json"
    doc = result.document
    on_disk = json.loads((tmp_path / "vertical.json").read_text())
    assert set(on_disk["methods"]) == set(v.METHODS)
    for m in v.METHODS:
        assert 0.0 < on_disk["methods"][m]["h_rms_m"] <= on_disk["methods"][m]["h_max_m"]
    assert {(c["baro"], c["gravity"]) for c in doc["cases"]} == {(b, g) for b in ("baro", "precise") for g in v.GRAVITY_SOURCES}
    # the baro-aided channels beat the free one, and the filter the fixed-gain loops
    m = doc["methods"]
    assert m["kalman"]["h_rms_m"] < m["loop3"]["h_rms_m"] < m["unaided"]["h_rms_m"]
    assert m["loop2"]["h_rms_m"] < m["unaided"]["h_rms_m"]
    assert all(c["kalman_fraction_within_3sigma"] > 0.95 for c in doc["cases"])
    poles = np.array(doc["analytic"]["poles"]["loop3"])
    np.testing.assert_allclose(poles[:, 0], -0.01, rtol=1e-3)
    assert (tmp_path / "vertical.png").stat().st_size > 10_000


def test_bad_input_is_rejected():
    with pytest.raises(ConfigError, match="order"):
        v.loop_gains(4, 100.0)
    with pytest.raises(ConfigError, match="tau_s"):
        v.loop_gains(3, -1.0)


def test_perfect_gradiometer_integrates_to_the_true_gravitation():
    from aidnav.io.scenario import load_scenario
    from aidnav.pipeline import build_truth, simulate_sensors

    cfg = load_scenario(SCENARIO, ["scenario.duration_s=60", "sensors.gradiometer.preset=perfect"])
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    t = np.arange(0.5, 60.0, 1.0)
    # trapezoid rule over 25 m steps: the residual is far below a µGal (1e-8 m/s²)
    assert np.max(np.abs(v.gravity_error_up("gradiometer", truth, data, t))) < 1e-8
