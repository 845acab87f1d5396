"""Error budget (linear covariance analysis per source): additivity, agreement with the EKF's
own covariance, an analytic single-source case, the command's outputs and bad input.

The scenario is the first minutes of ``scenarios/cruise-fixes.toml`` (250 m/s, level and east
for the first 480 s).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from aidnav import frames
from aidnav.analysis.budget import budget_command, error_budget
from aidnav.errors import ConfigError
from aidnav.estimation.ekf import run_ekf, settings_from_config
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, gravity_source, initial_state, simulate_sensors

SCENARIO = "scenarios/cruise-fixes.toml"


def setup(*overrides: str, estimator: str):
    cfg = load_scenario(SCENARIO, overrides)
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    est = cfg.estimators[estimator]
    return cfg, truth, data, est, settings_from_config(est, cfg.sensors, baro=True)


@pytest.fixture(scope="module")
def command_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("budget")
    summary = budget_command(SCENARIO, out, ["scenario.duration_s=300", "sensors.fixes.interval_s=120"], estimator="ekf-normal-gravity")
    return out, summary


def test_contributions_add_up_to_the_total(command_out):
    out, summary = command_out
    on_disk = json.loads((out / "budget.json").read_text())
    assert on_disk["estimator"] == "ekf-normal-gravity" and on_disk["duration_s"] == 300.0
    assert (out / "budget.png").stat().st_size > 10_000
    src = on_disk["sources"]
    assert {"measurement:fix", "measurement:baro", "noise:acc", "noise:gyro", "initial:pos", "noise:gravity"} <= set(src)
    for key in ("var_n_m2", "var_e_m2", "var_d_m2", "var_3d_m2", "mean_var_3d_m2"):
        total = on_disk["total"][key]
        assert sum(e[key] for e in src.values()) == pytest.approx(total, rel=1e-9)
    assert sum(e["share_3d"] for e in src.values()) == pytest.approx(1.0, rel=1e-9)
    assert min(e["var_3d_m2"] for e in src.values()) >= -1e-12 * on_disk["total"]["var_3d_m2"]  # every source is PSD
    assert on_disk["check"]["sum_minus_total_rel"] <= 1e-9


def test_source_matrices_sum_to_the_total_and_total_matches_the_ekf():
    """The total is the EKF's covariance: the filter linearises along its estimate, the budget
    along the truth. Started from the truth with this IMU the estimate stays within metres and
    tens of microradians of it, which changes ``F`` (``f_b``, ``C_eb``) and ``H`` by ~1e-5
    relative. The budget uses every measurement, the EKF gates them (0.999: about one of
    the 360 is rejected), so they are compared up to the first rejection; there the
    two covariances agree to a few 1e-5 in sigma; the tolerance is 1e-3. A wrong gain, a missing
    update or a mis-scaled noise source changes them by per cent to tens of per cent."""
    cfg, truth, data, est, settings = setup(
        "scenario.duration_s=300", "estimators.ekf-gradiometer.initial_error_scale=0", estimator="ekf-gradiometer"
    )
    b = error_budget(settings, data.truth_at_imu, truth.field, fixes=data.fixes, baro=data.baro, gradiometer=data.gradiometer)
    d = np.sqrt(np.diag(b.P_total))
    assert np.max(np.abs(b.P_sources.sum(axis=0) - b.P_total) / np.outer(d, d)) < 1e-9
    np.testing.assert_allclose(b.var_ned_m2.sum(axis=1), b.total_ned_m2, rtol=1e-9)

    ref = data.truth_at_imu
    res = run_ekf(data.imu, initial_state(ref), gravity_source(est, truth, data), settings, fixes=data.fixes, baro=data.baro, gradiometer=data.gradiometer)
    np.testing.assert_allclose(ref.t_s[res.k], b.t_s, atol=1e-12)
    inn = res.innovations
    t_end = inn.t_s[~inn.accepted].min() - 0.5 if not inn.accepted.all() else np.inf  # the budget uses every measurement
    upto = b.t_s < t_end
    assert b.t_s[upto][-1] > 100.0
    lat, lon, _ = frames.ecef_to_geodetic(ref.r_e[res.k])
    C = frames.C_en(lat, lon)
    var_ekf = np.einsum("nji,njk,nki->ni", C, res.P_nav[:, :3, :3], C)
    np.testing.assert_allclose(np.sqrt(b.total_ned_m2[upto]), np.sqrt(var_ekf[upto]), rtol=1e-3)


def test_accelerometer_bias_alone_grows_as_t4():
    """Free inertial, level east at 250 m/s: a constant accelerometer bias ``b`` gives
    ``dr = b t^2 / 2``, so the position variance is ``C_nb diag(sigma_b^2) C_bn t^4 / 4``.
    Schuler (``(omega_s t)^2 / 12``), the unstable vertical channel (``2 omega_s^2 t^2 / 12``)
    and Coriolis terms change it by < 0.2 % at 60 s; tolerance 0.5 %."""
    cfg, truth, data, est, settings = setup("scenario.duration_s=60", "sensors.baro.enabled=false", "sensors.fixes.enabled=false", estimator="ekf-normal-gravity")
    b = error_budget(settings, data.truth_at_imu, truth.field)
    j = b.sources.index("initial:acc_bias")
    sb = settings.layout.slice("acc_bias")
    var_b = np.diag(settings.initial_covariance[sb, sb])
    ref = data.truth_at_imu
    k = np.searchsorted(ref.t_s, b.t_s)
    lat, lon, _ = frames.ecef_to_geodetic(ref.r_e[k])
    C_nb = np.swapaxes(frames.C_en(lat, lon), 1, 2) @ ref.C_eb[k]
    t = b.t_s - b.t_s[0]
    expected = np.einsum("nij,j,nij->ni", C_nb, var_b, C_nb) * (t**4 / 4)[:, None]
    late = t > 10.0
    np.testing.assert_allclose(b.var_ned_m2[late, j], expected[late], rtol=5e-3)
    assert b.var_ned_m2[-1, j, 0] > 0.9 * b.var_ned_m2[-1, j, 1] > 0  # isotropic bias: north and east alike


def test_bad_estimator_name_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="estimator"):
        budget_command(SCENARIO, tmp_path, ["scenario.duration_s=300"], estimator="ekf-nonexistent")
