"""Error budget (the EKF's covariance split by source): additivity, equality with the EKF's
own covariance for every aid, an analytic single-source case, the command's outputs and bad input.

The scenario is the first minutes of ``scenarios/cruise-fixes.toml`` (250 m/s, level and east
for the first 480 s).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from aidnav import frames
from aidnav.studies.budget import budget_study, error_budget
from aidnav.errors import ConfigError
from aidnav.estimation.ekf import settings_from_config
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_gradient_map, build_truth, gravity_source, initial_state, simulate_sensors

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
    result = budget_study(load_scenario(SCENARIO, ["scenario.duration_s=300", "sensors.fixes.interval_s=120"]), estimator="ekf-normal-gravity")
    result.write(out)
    return out, result.document


def test_contributions_add_up_to_the_total(command_out):
    out, summary = command_out
    on_disk = json.loads((out / "budget.json").read_text())
    assert on_disk["estimator"] == "ekf-normal-gravity" and on_disk["duration_s"] == 300.0
    assert (out / "budget.png").stat().st_size > 10_000
    src = on_disk["sources"]
    assert {"measurement:fixes", "measurement:baro", "noise:acc", "noise:gyro", "initial:pos", "noise:gravity"} <= set(src)
    for key in ("var_n_m2", "var_e_m2", "var_d_m2", "var_3d_m2", "mean_var_3d_m2"):
        total = on_disk["total"][key]
        assert sum(e[key] for e in src.values()) == pytest.approx(total, rel=1e-9)
    assert sum(e["share_3d"] for e in src.values()) == pytest.approx(1.0, rel=1e-9)
    assert min(e["var_3d_m2"] for e in src.values()) >= -1e-12 * on_disk["total"]["var_3d_m2"]  # every source is PSD
    assert on_disk["check"]["sum_minus_total_rel"] <= 1e-9


@pytest.mark.parametrize(
    "aids, overrides",
    [
        (("fixes",), ["sensors.fixes.interval_s=20"]),
        (("baro",), []),
        (("gradient_map",), ["estimators.ekf-gradiometer.gradient_map={from_truth=true, spacing_m=1000.0, margin_m=3000.0}"]),
    ],
)
def test_budget_total_is_the_filters_covariance_at_every_node(aids, overrides):
    """Each aid alone: the sum of the source covariances is the EKF's ``P`` at every node
    (whole matrix, inside the observer, and the position block against the result's
    ``P_nav``), to 1e-9 relative. A missed update, propagation step or inflation of one
    source moves it by far more than that (the position variance changes by orders of
    magnitude at each fix)."""
    est = "ekf-gradiometer"
    sel = "[" + ", ".join(f'"{a}"' for a in aids) + "]"
    cfg, truth, data, est_cfg, settings = setup(
        "scenario.duration_s=120", f"estimators.{est}.aids={sel}", *overrides, estimator=est
    )
    fixes = data.fixes if "fixes" in aids else None
    baro = data.baro if "baro" in aids else None
    settings = settings_from_config(est_cfg, cfg.sensors, baro=baro is not None)
    gmap = build_gradient_map(est_cfg, truth, data, cfg.scenario.seed)
    b, res = error_budget(
        data.imu, initial_state(data.truth_at_imu), gravity_source(est_cfg, truth, data), settings,
        fixes=fixes, baro=baro, gradiometer=data.gradiometer, gradient_map=gmap,
    )  # fmt: skip
    code = {"fixes": 0, "baro": 1, "gradient_map": 2}[aids[0]]
    assert res.innovations.accepted[res.innovations.aid == code].sum() >= 5  # the aid did act
    assert f"measurement:{aids[0]}" in b.sources
    assert b.sum_minus_total_rel <= 1e-9
    assert len(b.t_s) == len(res.k)
    var_sum = b.var_ned_m2.sum(axis=1)
    np.testing.assert_allclose(var_sum, b.total_ned_m2, rtol=1e-9)
    assert b.var_ned_m2[-1, b.sources.index(f"measurement:{aids[0]}")].sum() > 0.0


def test_budget_total_is_the_filters_covariance_with_the_land_vehicle_aids():
    """The first 80 s of scenarios/ground-vehicle.toml (parked for 60 s, then off to 50 km/h)
    with the receiver velocities, ZUPT and ZARU at the stop, the NHC and the odometer: every aid
    acts and has its source, and the sources add up to the EKF's ``P`` at every node to 1e-9."""
    from aidnav.pipeline import vehicle_aids

    cfg = load_scenario("scenarios/ground-vehicle.toml", ["scenario.duration_s=80", "sensors.fixes.velocity_sigma_mps=0.05",
                                                          'estimators.ekf.aids=["fixes", "gnss_velocity", "zupt", "zaru", "nhc", "odometer"]'])  # fmt: skip
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    est_cfg = cfg.estimators["ekf"]
    aids, _ = vehicle_aids(est_cfg, data)
    b, res = error_budget(
        data.imu, initial_state(data.truth_at_imu), gravity_source(est_cfg, truth, data), settings_from_config(est_cfg, cfg.sensors, baro=False),
        fixes=data.fixes, aids=aids,
    )  # fmt: skip
    for aid in aids:
        assert b.var_ned_m2[-1, b.sources.index(f"measurement:{aid.name}")].sum() > 0.0, aid.name
    assert b.sum_minus_total_rel <= 1e-9
    np.testing.assert_allclose(b.var_ned_m2.sum(axis=1), b.total_ned_m2, rtol=1e-9)


def test_accelerometer_bias_alone_grows_as_t4():
    """Free inertial, level east at 250 m/s: a constant accelerometer bias ``b`` gives
    ``dr = b t^2 / 2``, so the position variance is ``C_nb diag(sigma_b^2) C_bn t^4 / 4``.
    Schuler (``(omega_s t)^2 / 12``), the unstable vertical channel (``2 omega_s^2 t^2 / 12``)
    and Coriolis terms change it by < 0.2 % at 60 s; the filter linearises along its estimate,
    metres and microradians from the truth here; tolerance 0.5 %."""
    cfg, truth, data, est, settings = setup("scenario.duration_s=60", "sensors.baro.enabled=false", "sensors.fixes.enabled=false", estimator="ekf-normal-gravity")
    settings = settings_from_config(est, cfg.sensors, baro=False)
    ref = data.truth_at_imu
    b, _ = error_budget(data.imu, initial_state(ref), gravity_source(est, truth, data), settings)
    j = b.sources.index("initial:accel_bias")
    sb = settings.layout.slice("accel_bias")
    var_b = np.diag(settings.initial_covariance[sb, sb])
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
        budget_study(load_scenario(SCENARIO, ["scenario.duration_s=300"]), estimator="ekf-nonexistent")
