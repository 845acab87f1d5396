"""``[gravity.draw]``: a new anomalous field per seed, Gaussian weights correlated exp(-d/L)."""

import numpy as np
import pytest

from aidnav import frames
from aidnav.errors import ConfigError
from aidnav.gravity import PointMasses
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, drawn_gravity
from aidnav.units import DEG

SCENARIO = "scenarios/cruise-fixes.toml"
L_M = 5.0e4


def three_masses(draw: bool):
    """Three point masses 0, ~22 km and ~111 km apart on a meridian (and one prism)."""
    sets = [
        "gravity.anomalies=["
        '{kind = "point_mass", lat_deg = 48.0, lon_deg = 11.0, depth_m = 5000.0, mass_kg = 1.0e15},'
        '{kind = "point_mass", lat_deg = 48.2, lon_deg = 11.0, depth_m = 5000.0, mass_kg = -2.0e15},'
        '{kind = "point_mass", lat_deg = 49.0, lon_deg = 11.0, depth_m = 5000.0, mass_kg = 3.0e15},'
        '{kind = "prism", lat_deg = 48.0, lon_deg = 11.0, size_east_m = 2000.0, size_north_m = 2000.0,'
        " depth_top_m = 4000.0, depth_bottom_m = 6000.0, density_kg_per_m3 = 300.0}]",
        "scenario.duration_s=60",
    ]
    if draw:
        sets.append(f"gravity.draw.correlation_length_m={L_M}")
    return load_scenario(SCENARIO, sets)


def weights(cfg, seed):
    drawn = drawn_gravity(cfg.gravity, seed).anomalies
    return np.array([d.mass_kg / a.mass_kg if a.kind == "point_mass" else d.density_kg_per_m3 / a.density_kg_per_m3 for a, d in zip(cfg.gravity.anomalies, drawn)])


def test_without_draw_the_configured_field_is_the_truth_of_every_seed():
    cfg = three_masses(draw=False)
    assert drawn_gravity(cfg.gravity, 1) is cfg.gravity


def test_the_draw_is_reproducible_and_new_for_every_seed():
    cfg = three_masses(draw=True)
    np.testing.assert_array_equal(weights(cfg, 7), weights(cfg, 7))
    assert not np.allclose(weights(cfg, 7), weights(cfg, 8))


def test_weights_are_standard_normal_and_correlated_exp_minus_d_over_L():
    cfg = three_masses(draw=True)
    n = 3000
    w = np.array([weights(cfg, seed) for seed in range(n)])
    a = cfg.gravity.anomalies
    depth = np.array([x.depth_m if x.kind == "point_mass" else 5000.0 for x in a])
    r = frames.geodetic_to_ecef(np.array([x.lat_deg for x in a]) * DEG, np.array([x.lon_deg for x in a]) * DEG, -depth)
    d = np.linalg.norm(r[:, None] - r[None], axis=-1)
    expected = np.exp(-d / L_M)
    assert expected[0, 1] == pytest.approx(0.64, abs=0.02) and expected[0, 2] < 0.12  # the geometry is as meant
    np.testing.assert_allclose(w.mean(axis=0), 0.0, atol=4.0 / np.sqrt(n))
    np.testing.assert_allclose(w.var(axis=0), 1.0, atol=4.0 * np.sqrt(2.0 / n))
    rho = np.corrcoef(w.T)
    # the sampling sigma of a correlation coefficient is (1 - rho^2) / sqrt(n)
    np.testing.assert_array_less(np.abs(rho - expected), 4.0 * (1.0 - expected**2) / np.sqrt(n) + 1e-12)


def test_the_truth_field_is_the_weighted_sum_of_the_configured_anomalies():
    cfg = load_scenario(SCENARIO, [f"gravity.draw.correlation_length_m={L_M}", "scenario.duration_s=60", "scenario.seed=3"])
    truth = build_truth(cfg)
    w = np.array([d.mass_kg / a.mass_kg for a, d in zip(cfg.gravity.anomalies, drawn_gravity(cfg.gravity, 3).anomalies)])
    r_e = truth.profile.motion(np.array([0.0, 30.0, 60.0])).r_e
    each = [
        PointMasses(np.array([a.lat_deg * DEG]), np.array([a.lon_deg * DEG]), np.array([-a.depth_m]), np.array([a.mass_kg])).gravitation(r_e)
        for a in cfg.gravity.anomalies
    ]
    expected = np.einsum("j,jtk->tk", w, np.array(each))
    np.testing.assert_allclose(truth.anomaly.gravitation(r_e), expected, rtol=1e-9, atol=1e-12)
    assert not np.allclose(expected, np.sum(each, axis=0))  # not the configured field


@pytest.mark.parametrize(("value", "field"), [("0.0", "correlation_length_m"), ("-1.0", "correlation_length_m")])
def test_a_bad_correlation_length_is_named(value, field):
    with pytest.raises(ConfigError, match=field):
        load_scenario(SCENARIO, [f"gravity.draw.correlation_length_m={value}"])


def test_an_unknown_draw_key_is_named():
    with pytest.raises(ConfigError, match="sigma"):
        load_scenario(SCENARIO, ["gravity.draw.correlation_length_m=1e5", "gravity.draw.sigma=2.0"])
