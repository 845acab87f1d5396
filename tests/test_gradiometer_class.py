"""The gradiometer-class study: derived configurations, the s* interpolation, and the physics of a short run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from aidnav import cli
from aidnav.studies.gradiometer_class import ERROR_FIELDS, ERROR_GROUPS, RESULT_FILE, derive_config, gradiometer_class_study, scale_at_ratio
from aidnav.errors import ConfigError
from aidnav.estimation.ekf import default_block, settings_from_config
from aidnav.io.schema_aiding import GradiometerConfig
from aidnav.io.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "cruise-gradiometer.toml"
SHORT = ["scenario.duration_s=600"]
MANUAL = ["sensors.imu.preset=perfect", "estimators.ekf-normal-gravity.initial_error_scale=0", "estimators.ekf-gradiometer.initial_error_scale=0"]


def test_error_groups_are_every_error_term_of_the_schema_once():
    """A new error key of ``sensors.gradiometer`` must be placed in a group (or declared not an error here)."""
    not_errors = {"enabled", "preset", "rate_hz", "mounting", "gm_tau_s", "medium_density_kg_per_m3"}
    assert set(GradiometerConfig.model_fields) == set(ERROR_FIELDS) | not_errors
    assert len(ERROR_FIELDS) == len(set(ERROR_FIELDS)) and set(ERROR_GROUPS) == {"noise", "bias", "calibration"}


def test_scale_one_is_the_manual_perfect_imu_run():
    """At s = 1 the derived scenario is the one of the hand-written --set overrides."""
    assert derive_config(load_scenario(SCENARIO), {}) == load_scenario(SCENARIO, MANUAL)


@pytest.mark.parametrize("s", [0.0, 0.03, 0.3])
def test_scaled_instrument_and_the_filter_stay_matched(s):
    """Every error term of the resolved preset is multiplied by s, nothing else changes, and the
    gradiometer EKF's noise density and gradiometer-bias sigmas follow the instrument."""
    cfg = load_scenario(SCENARIO)
    derived = derive_config(cfg, {f: s for f in ERROR_FIELDS})
    g0, g = cfg.sensors.gradiometer, derived.sensors.gradiometer
    assert g0.preset == "airborne" and np.any(np.asarray(g0.bias_E) != 0)
    for key in GradiometerConfig.model_fields:
        if key in ERROR_FIELDS:
            np.testing.assert_allclose(getattr(g, key), s * np.asarray(getattr(g0, key)), rtol=1e-15, atol=0, err_msg=key)
        else:
            assert getattr(g, key) == getattr(g0, key), key
    assert derived.sensors.imu == load_scenario(SCENARIO, ["sensors.imu.preset=perfect"]).sensors.imu
    assert all(e.initial_error_scale == 0.0 for e in derived.estimators.values())
    est0, est = cfg.estimators["ekf-gradiometer"], derived.estimators["ekf-gradiometer"]
    np.testing.assert_allclose(
        settings_from_config(est, derived.sensors).model.gradiometer_noise_density,
        s * settings_from_config(est0, cfg.sensors).model.gradiometer_noise_density, rtol=1e-12, atol=0,
    )  # fmt: skip
    b0, b = default_block("gradiometer_bias", "gradiometer", cfg.sensors), default_block("gradiometer_bias", "gradiometer", derived.sensors)
    np.testing.assert_allclose(b.sigma0, s * b0.sigma0, rtol=1e-12, atol=0)


def test_a_group_keeps_its_terms_and_zeroes_the_others():
    cfg = load_scenario(SCENARIO)
    for group, fields in ERROR_GROUPS.items():
        g = derive_config(cfg, {f: float(f in fields) for f in ERROR_FIELDS}).sensors.gradiometer
        for key in ERROR_FIELDS:
            kept = np.asarray(getattr(g, key)) == np.asarray(getattr(cfg.sensors.gradiometer, key))
            assert np.all(kept) if key in fields else not np.any(getattr(g, key)), (group, key)


def test_s_star_on_a_synthetic_table():
    """A ratio linear in log s, r = 2 - 3 log10 s, reaches 5 at s = 0.1 and 6.5 at 10**-1.5,
    whatever the order of the rows; the other outcomes are named."""
    scales = [0.3, 1.0, 0.0, 0.03, 0.1]
    ratios = [2.0 - 3.0 * math.log10(s) if s > 0 else 20.0 for s in scales]
    at5 = scale_at_ratio(scales, ratios, 5.0)
    assert at5["status"] == "reached" and at5["bracket"] == [0.1, 0.3] and at5["value"] == pytest.approx(0.1, rel=1e-12)
    assert scale_at_ratio(scales, ratios, 6.5)["value"] == pytest.approx(10**-1.5, rel=1e-12)
    assert scale_at_ratio(scales, ratios, 1.5) == {"value": None, "bracket": None, "status": "always"}
    assert scale_at_ratio(scales, ratios, 50.0) == {"value": None, "bracket": None, "status": "never"}
    assert scale_at_ratio(scales, ratios, 15.0) == {"value": None, "bracket": [0.0, 0.03], "status": "below"}


def test_bad_arguments_and_scenarios_fail_before_any_run(tmp_path):
    cfg = load_scenario(SCENARIO, SHORT)
    for kwargs, key in [
        ({"scales": [1.0, -0.1]}, "scales"), ({"scales": [float("nan")]}, "scales"), ({"scales": []}, "scales"),
        ({"target": 1.0}, "target"), ({"target": float("inf")}, "target"), ({"seeds": 0}, "seeds"), ({"workers": 0}, "workers"),
    ]:  # fmt: skip
        with pytest.raises(ConfigError, match=f"^{key}: expected"):
            gradiometer_class_study(cfg, tmp_path / "bad", **kwargs)
    only_normal = cfg.model_copy(update={"estimators": {"ekf-normal-gravity": cfg.estimators["ekf-normal-gravity"]}})
    with pytest.raises(ConfigError, match=r"^estimators: expected exactly one estimator of kind 'ekf' with gravity = 'gradiometer', got \[\]"):
        gradiometer_class_study(only_normal, tmp_path / "bad")
    no_gradiometer = only_normal.model_copy(update={"sensors": cfg.sensors.model_copy(update={"gradiometer": GradiometerConfig(enabled=False)})})
    with pytest.raises(ConfigError, match="^sensors.gradiometer.enabled: expected true"):
        gradiometer_class_study(no_gradiometer, tmp_path / "bad")
    assert not (tmp_path / "bad").exists()


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """10 min of the cruise, s = 1 and s = 0 and the three groups, on one worker."""
    out = tmp_path_factory.mktemp("gradiometer-class")
    return out, gradiometer_class_study(load_scenario(SCENARIO, SHORT), out, scales=(1.0, 0.0), workers=1)


def _row(report, label):
    return next(r for r in [*report["scales"], *report["groups"]] if r["label"] == label)


def test_written_files(study):
    out, report = study
    assert json.loads((out / RESULT_FILE).read_text()) == json.loads(json.dumps(report))
    assert (out / "gradiometer_class.png").stat().st_size > 10_000
    assert [r["label"] for r in report["runs"]] == ["s=1", "s=0", "noise", "bias", "calibration"]
    assert all((Path(r["dir"]) / "summary.json").exists() for r in report["runs"])


def test_normal_gravity_does_not_see_the_gradiometer(study):
    """The normal-gravity EKF uses no gradiometer data, and every configuration has the same
    seed: its error is the same to the last bit in every run."""
    _, report = study
    assert len({json.dumps(r["normal"]) for r in [*report["scales"], *report["groups"]]}) == 1


def test_error_free_gradients_beat_normal_gravity_by_far_and_errors_cost(study):
    """With s = 0 the gradients are error-free and gravity is wrong only by the integration rule
    (trapezoid at 10 Hz) and the filter's own errors: over 10 min in a 10-20 arcsec field normal
    gravity costs tens of metres, gradiometer gravity stays near the metre of the start fix and
    the baro; the instrument's errors add to it."""
    _, report = study
    zero, one = _row(report, "s=0"), _row(report, "s=1")
    assert zero["ratio"] > 10.0
    assert zero["gradiometer"]["pos_rms_m"] < 2.0 < 20.0 < zero["normal"]["pos_rms_m"]
    assert one["gradiometer"]["pos_rms_m"] > 1.1 * zero["gradiometer"]["pos_rms_m"]


def test_each_group_alone_costs_at_most_about_all_of_them(study):
    """One group alone need not cost less than all terms together: the terms' position errors add
    as vectors, the constant biases and angles are given values rather than independent draws
    (no expectation argument applies), and the filter's model changes with the group, so the
    groups left out can cancel part of the kept one. Each group is bounded by the all-terms error
    up to a tenth of it, and the bias (constant plus Gauss-Markov drift, twice integrated into a
    position error that grows faster than the white noise's) carries most of the error."""
    _, report = study
    all_terms = _row(report, "s=1")["gradiometer"]["pos_rms_m"]
    rms = {g: _row(report, g)["gradiometer"]["pos_rms_m"] for g in ERROR_GROUPS}
    assert all(value <= 1.1 * all_terms for value in rms.values()), (rms, all_terms)
    assert max(rms, key=rms.get) == "bias" and rms["bias"] >= 0.8 * all_terms, (rms, all_terms)


def test_command_line_writes_the_study(tmp_path, capsys):
    args = ["studies", "gradiometer-class", str(SCENARIO), "--out", str(tmp_path), "--scales", "1", "--workers", "1", "--set", "scenario.duration_s=120"]
    assert cli.main(args) == 0
    report = json.loads((tmp_path / RESULT_FILE).read_text())
    assert [r["label"] for r in report["scales"]] == ["s=1"] and len(report["groups"]) == 3
    out = capsys.readouterr().out
    assert "ratio >= 5" in out and str(tmp_path / RESULT_FILE) in out
    assert cli.main([*args[:3], "--out", str(tmp_path), "--target", "0.5"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == ["aidnav: error: target: expected a finite number > 1 (normal / gradiometer RMS), got 0.5"]
