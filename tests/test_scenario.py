"""Scenario schema and loader: validation, one-line errors, --set overrides, presets, the default scenario."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from aidnav import frames
from aidnav.errors import ConfigError
from aidnav.io.scenario import apply_overrides, load_scenario, scenario_from_dict, scenario_to_dict, vary
from aidnav.io.schema import ESTIMATOR_KINDS, InsEstimator, ScenarioConfig
from aidnav.io.sensor_schema import PRESET_DIR
from aidnav.units import ARCSEC, DEG, MGAL

REPO = Path(__file__).resolve().parents[1]
DEFAULT = REPO / "scenarios" / "free-inertial.toml"

MINIMAL = """\
[scenario]
name = "minimal"
duration_s = 100.0
seed = 1

[trajectory]
start = { lat_deg = 45.0, lon_deg = 10.0, h_m = 1000.0, heading_deg = 0.0, speed_mps = 100.0 }
segments = [
  { kind = "level", duration_s = 50.0 },
  { kind = "turn", heading_change_deg = 90.0, bank_deg = 20.0 },
  { kind = "level", duration_s = 40.0 },
]

[sensors.imu]
preset = "perfect"
rate_hz = 100.0

[estimators.ins]
kind = "ins"
gravity = "normal"
"""


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def load_error(path: Path, overrides=()) -> str:
    with pytest.raises(ConfigError) as info:
        load_scenario(path, overrides)
    msg = str(info.value)
    assert "\n" not in msg, f"error message is not one line: {msg!r}"
    return msg


# --------------------------------------------------------------------------- valid files


def test_minimal_scenario_fills_defaults(tmp_path):
    cfg = load_scenario(write(tmp_path, MINIMAL))
    assert cfg.scenario.duration_s == 100.0 and cfg.scenario.description == ""
    assert cfg.gravity.normal is True and cfg.gravity.anomalies == []
    assert cfg.output.decimate_hz == 1.0
    assert cfg.trajectory.segments[1].transition_s == 5.0
    assert cfg.estimators["ins"].gradient_rule == "trapezoid"


def test_default_scenario_contract():
    cfg = load_scenario(DEFAULT)
    assert cfg.scenario.duration_s == 3600.0
    s = cfg.trajectory.start
    assert (s.lat_deg, s.lon_deg, s.h_m, s.heading_deg, s.speed_mps) == (48.08, 11.64, 3000.0, 90.0, 250.0)
    assert cfg.sensors.imu.preset == "perfect" and cfg.sensors.imu.rate_hz == 100.0
    g = cfg.sensors.gradiometer
    assert (g.enabled, g.preset, g.rate_hz, g.mounting) == (True, "perfect", 10.0, "stabilised")
    assert {n: e.gravity for n, e in cfg.estimators.items()} == {
        "ins-truth-gravity": "truth",
        "ins-normal-gravity": "normal",
        "ins-gradiometer": "gradiometer",
    }
    kinds = [seg.kind for seg in cfg.trajectory.segments]
    assert kinds.count("turn") >= 3 and kinds.count("climb") >= 2
    climbs = [seg for seg in cfg.trajectory.segments if seg.kind == "climb"]
    # a climb gains rate * (duration - transition): the descent returns to the start height
    assert sum(c.rate_mps * (c.duration_s - c.transition_s) for c in climbs) == pytest.approx(0.0, abs=1e-9)


def test_default_scenario_segments_fly_its_duration():
    from aidnav.pipeline import build_profile_from_config

    cfg = load_scenario(DEFAULT)
    profile = build_profile_from_config(cfg.trajectory)
    assert profile.duration_s == pytest.approx(cfg.scenario.duration_s, abs=0.01)


def test_default_scenario_gravity_figures():
    """Deflections of 10-30" and disturbances of tens of mGal along the track, as the file says.

    Independent oracle: Newton's point-mass attraction summed directly, rotated into local NED.
    """
    from aidnav.pipeline import build_profile_from_config

    cfg = load_scenario(DEFAULT)
    t_s = np.arange(0.0, cfg.scenario.duration_s + 1e-9, 5.0)
    r_e = build_profile_from_config(cfg.trajectory).motion(t_s).r_e
    G = 6.67430e-11
    dgamma_e = np.zeros_like(r_e)
    for a in cfg.gravity.anomalies:
        assert a.kind == "point_mass"
        d = frames.geodetic_to_ecef(a.lat_deg * DEG, a.lon_deg * DEG, -a.depth_m).reshape(3) - r_e
        dgamma_e += G * a.mass_kg * d / np.linalg.norm(d, axis=1, keepdims=True) ** 3
    lat, lon, _ = frames.ecef_to_geodetic(r_e)
    dgamma_n = np.einsum("nji,nj->ni", frames.C_en(lat, lon), dgamma_e)
    deflection = np.hypot(dgamma_n[:, 0], dgamma_n[:, 1]) / 9.81
    assert deflection.max() <= 30 * ARCSEC
    assert np.mean((deflection >= 10 * ARCSEC) & (deflection <= 30 * ARCSEC)) >= 0.4  # 10-30" over much of the hour
    assert 20 * MGAL <= np.abs(dgamma_n[:, 2]).max() <= 80 * MGAL
    assert np.sqrt(np.mean(dgamma_n[:, 2] ** 2)) >= 10 * MGAL  # tens of mGal, not a few spikes


def test_round_trip_through_json():
    cfg = load_scenario(DEFAULT)
    d = json.loads(json.dumps(scenario_to_dict(cfg), allow_nan=False))
    assert scenario_from_dict(d) == cfg
    assert d["sensors"]["imu"]["preset"] == "perfect"


def test_estimator_kinds_are_a_registry():
    assert InsEstimator in ESTIMATOR_KINDS
    tags = [k.model_fields["kind"].annotation.__args__[0] for k in ESTIMATOR_KINDS]
    assert len(tags) == len(set(tags))


# --------------------------------------------------------------------------- invalid files


BAD_FILES = [
    # (old text, new text, key the message must name, value it must show)
    ('duration_s = 100.0\n', 'duration_s = 100.0\ndurration_s = 5\n', "scenario.durration_s", "unknown key 'durration_s'"),
    ("duration_s = 100.0", "duration_s = -3.0", "scenario.duration_s: expected > 0", "got -3.0"),
    ("duration_s = 100.0", "duration_s = nan", "scenario.duration_s: expected a finite number", "got nan"),
    ("seed = 1", "seed = -1", "scenario.seed: expected >= 0", "got -1"),
    ("seed = 1", "seed = 1.5", "scenario.seed: expected an integer", "got 1.5"),
    ("seed = 1", "seed = true", "scenario.seed: expected an integer", "got True"),
    ("duration_s = 100.0", 'duration_s = "100"', "scenario.duration_s: expected a number", "got '100'"),
    ("lat_deg = 45.0", "lat_deg = 95.0", "trajectory.start.lat_deg: expected <= 90", "got 95.0"),
    ("speed_mps = 100.0", "speed_mps = -1.0", "trajectory.start.speed_mps: expected >= 0", "got -1.0"),
    ("bank_deg = 20.0", "bank_deg = 85.0", "trajectory.segments[1].bank_deg: expected < 80", "got 85.0"),
    ("heading_change_deg = 90.0", "heading_change_deg = 0.0", "trajectory.segments[1].heading_change_deg", "got 0.0"),
    ('kind = "turn"', 'kind = "loop"', "trajectory.segments[1].kind: expected one of 'level'", "got 'loop'"),
    ("bank_deg = 20.0 }", "bank_deg = 20.0, roll_rate = 3 }", "trajectory.segments[1].roll_rate", "unknown key"),
    ('preset = "perfect"', 'preset = "nonexistent"', "sensors.imu.preset: expected one of [", "got 'nonexistent'"),
    ('gravity = "normal"', 'gravity = "moon"', "estimators.ins.gravity: expected one of 'truth'", "got 'moon'"),
    ('kind = "ins"', 'kind = "kalman"', "estimators.ins.kind: expected one of 'ins'", "got 'kalman'"),
    ("[estimators.ins]", "[estimators.truth]", "estimators.truth: expected a name", "got 'truth'"),
    ("[sensors.imu]", "[output]\ndecimate_hz = 200.0\n[sensors.imu]", "output.decimate_hz: expected <= sensors.imu.rate_hz", "got 200.0"),
]


@pytest.mark.parametrize("old,new,key,value", BAD_FILES, ids=[b[2].split(":")[0] for b in BAD_FILES])
def test_bad_value_is_one_line_naming_key_and_value(tmp_path, old, new, key, value):
    assert old in MINIMAL
    msg = load_error(write(tmp_path, MINIMAL.replace(old, new, 1)))
    assert key in msg and value in msg


def test_gradiometer_gravity_needs_an_enabled_gradiometer(tmp_path):
    text = MINIMAL.replace('gravity = "normal"', 'gravity = "gradiometer"') + "\n[sensors.gradiometer]\nenabled = false\n"
    msg = load_error(write(tmp_path, text))
    assert msg.startswith("estimators.ins.gravity:") and "sensors.gradiometer.enabled" in msg and "'gradiometer'" in msg


def test_anomaly_errors(tmp_path):
    point = '[gravity]\nanomalies = [{ kind = "point_mass", lat_deg = 45.0, lon_deg = 10.0, depth_m = -5.0, mass_kg = 1e12 }]\n'
    assert "gravity.anomalies[0].depth_m: expected >= 0" in load_error(write(tmp_path, MINIMAL + point))
    prism = (
        '[gravity]\nanomalies = [{ kind = "prism", lat_deg = 45.0, lon_deg = 10.0, size_east_m = 1e3, size_north_m = 1e3,'
        " depth_top_m = 2000.0, depth_bottom_m = 1000.0, density_kg_per_m3 = 300.0 }]\n"
    )
    msg = load_error(write(tmp_path, MINIMAL + prism))
    assert msg == "gravity.anomalies[0].depth_bottom_m: expected > depth_top_m = 2000.0, got 1000.0"


@pytest.mark.parametrize(
    "segments,key",
    [
        ('{ kind = "accelerate", duration_s = 10.0, speed_change_mps = -150.0 }', "trajectory.segments[0].speed_change_mps"),
        ('{ kind = "climb", duration_s = 60.0, rate_mps = 120.0 }', "trajectory.segments[0].rate_mps"),
        ('{ kind = "climb", duration_s = 15.0, rate_mps = 5.0 }', "trajectory.segments[0].transition_s"),
        (
            '{ kind = "accelerate", duration_s = 10.0, speed_change_mps = -100.0 },'
            ' { kind = "turn", heading_change_deg = 90.0, bank_deg = 20.0 }',
            "trajectory.segments[1]",
        ),
    ],
)
def test_infeasible_speed_profile(tmp_path, segments, key):
    text = MINIMAL.replace('{ kind = "level", duration_s = 50.0 },', segments + ",", 1)
    assert load_error(write(tmp_path, text)).startswith(key + ":")


def test_missing_table_and_several_errors_on_one_line(tmp_path):
    text = MINIMAL.replace("lat_deg = 45.0", "lat_deg = 95.0").replace("[estimators.ins]\nkind", "[estimators.ins]\nxkind")
    msg = load_error(write(tmp_path, text))
    assert "trajectory.start.lat_deg" in msg and "estimators.ins.kind" in msg and "; " in msg
    no_traj = MINIMAL[: MINIMAL.index("[trajectory]")] + MINIMAL[MINIMAL.index("[sensors.imu]") :]
    assert load_error(write(tmp_path, no_traj)) == "trajectory: expected a value (required key), got nothing"


def test_toml_syntax_error_names_file_and_line(tmp_path):
    path = write(tmp_path, MINIMAL.replace("seed = 1", "seed = = 1"))
    msg = load_error(path)
    assert msg.startswith(f"{path}:4:") and "TOML" in msg


def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    msg = load_error(path)
    assert str(path) in msg and "no such file" in msg


# --------------------------------------------------------------------------- --set overrides


def test_contract_overrides(tmp_path):
    cfg = load_scenario(
        DEFAULT,
        [
            "scenario.duration_s=600",
            "scenario.seed=7",
            "sensors.imu.preset=navigation-grade",
            "estimators.ins-gradiometer.gravity=normal",
        ],
    )
    assert cfg.scenario.duration_s == 600.0 and cfg.scenario.seed == 7
    assert cfg.estimators["ins-gradiometer"].gravity == "normal"
    with (PRESET_DIR / "imu" / "navigation-grade.toml").open("rb") as fh:
        preset = tomllib.load(fh)
    imu = cfg.sensors.imu
    assert imu.preset == "navigation-grade"
    for key in ("gyro_bias_deg_per_h", "accel_bias_ug", "gyro_arw_deg_per_sqrt_h"):
        assert getattr(imu, key) == preset[key]
    # an explicit key beats the preset
    cfg = load_scenario(DEFAULT, ["sensors.imu.preset=navigation-grade", "sensors.imu.gyro_bias_deg_per_h=0.5"])
    assert cfg.sensors.imu.gyro_bias_deg_per_h == 0.5


def test_overrides_of_schema_keys_absent_from_the_file(tmp_path):
    path = write(tmp_path, MINIMAL)
    cfg = load_scenario(
        path,
        [
            "output.decimate_hz=10",
            "sensors.gradiometer.enabled=false",
            "scenario.description=no quotes needed",
            "scenario.name=2024",
            "trajectory.segments[1].transition_s=2.5",
            'trajectory.segments[2]={kind = "climb", duration_s = 60, rate_mps = 3}',
            "estimators.second.kind=ins",
            "estimators.second.gravity=truth",
        ],
    )
    assert cfg.output.decimate_hz == 10.0
    assert cfg.sensors.gradiometer.enabled is False
    assert cfg.scenario.description == "no quotes needed"
    assert cfg.scenario.name == "2024"  # a text key keeps the text
    assert cfg.trajectory.segments[1].transition_s == 2.5
    assert cfg.trajectory.segments[2].kind == "climb" and cfg.trajectory.segments[2].rate_mps == 3.0
    assert cfg.estimators["second"].gravity == "truth"


@pytest.mark.parametrize(
    "item,expected",
    [
        ("scenario.durration_s=1", "scenario.durration_s: expected a key of [scenario] (name, duration_s, seed, description)"),
        ("trajectory.start.latitude=1", "trajectory.start.latitude: expected a key of [trajectory.start]"),
        ("sensors.sonar.enabled=true", "sensors.sonar: expected a key of [sensors]"),
        ("estimators.x.gravity=truth", "estimators.x.gravity: expected a key of [estimators.x] (set its kind first)"),
        ("trajectory.segments[7].duration_s=1", "trajectory.segments[7]: expected an index below 3"),
        ("scenario.name.first=1", "scenario.name: expected a table to set 'first' in"),
        ("scenario.duration_s", "--set: expected key=value"),
        ("scenario..seed=1", "--set: expected a dotted key"),
    ],
)
def test_bad_override(tmp_path, item, expected):
    msg = load_error(write(tmp_path, MINIMAL), [item])
    assert msg.startswith(expected), msg


def test_override_then_validation_error(tmp_path):
    msg = load_error(write(tmp_path, MINIMAL), ["scenario.duration_s=-600"])
    assert msg == "scenario.duration_s: expected > 0.0, got -600"


def test_apply_overrides_copies():
    raw = {"scenario": {"seed": 1}}
    out = apply_overrides(raw, ["scenario.seed=2"])
    assert raw == {"scenario": {"seed": 1}} and out == {"scenario": {"seed": 2}}


def test_preset_beside_the_scenario_comes_first(tmp_path):
    (tmp_path / "sensors" / "imu").mkdir(parents=True)
    (tmp_path / "sensors" / "imu" / "navigation-grade.toml").write_text("gyro_bias_deg_per_h = 0.25\n")
    (tmp_path / "sensors" / "imu" / "own.toml").write_text("accel_bias_ug = 7.0\n")
    path = write(tmp_path, MINIMAL)
    assert load_scenario(path, ["sensors.imu.preset=navigation-grade"]).sensors.imu.gyro_bias_deg_per_h == 0.25
    assert load_scenario(path, ["sensors.imu.preset=own"]).sensors.imu.accel_bias_ug == 7.0
    assert math.isclose(load_scenario(path).sensors.imu.accel_bias_ug, 0.0)  # "perfect" from the repository


def test_root_model_is_frozen(tmp_path):
    cfg = load_scenario(write(tmp_path, MINIMAL))
    assert isinstance(cfg, ScenarioConfig)
    with pytest.raises(ValueError):
        cfg.scenario.seed = 3


def test_vary_equals_loading_with_every_override_at_once(tmp_path):
    """A varied preset is expanded afresh, a local preset and a relative path still resolve from
    the scenario's folder, and a varied configuration varies again."""
    (tmp_path / "sensors" / "imu").mkdir(parents=True)
    (tmp_path / "sensors" / "imu" / "own.toml").write_text("accel_bias_ug = 7.0\n")
    path = write(tmp_path, MINIMAL)
    first = ["scenario.seed=5", "sensors.imu.preset=navigation-grade"]
    cfg = load_scenario(path, first)
    varied = vary(cfg, "sensors.imu.preset=own", "scenario.duration_s=60")
    assert varied == load_scenario(path, [*first, "sensors.imu.preset=own", "scenario.duration_s=60"])
    assert varied.sensors.imu.accel_bias_ug == 7.0 and varied.sensors.imu.gyro_bias_deg_per_h != cfg.sensors.imu.gyro_bias_deg_per_h
    assert vary(varied, "scenario.seed=6").scenario.seed == 6 and cfg.scenario.seed == 5
    drive = REPO / "scenarios" / "real-drive.toml"
    assert vary(load_scenario(drive), "scenario.seed=3") == load_scenario(drive, ["scenario.seed=3"])


def test_vary_of_a_validated_dict_and_its_errors(tmp_path):
    cfg = load_scenario(write(tmp_path, MINIMAL))
    again = scenario_from_dict(scenario_to_dict(cfg))
    assert again == cfg and vary(again, "scenario.seed=9").scenario.seed == 9
    direct = ScenarioConfig.model_validate(scenario_to_dict(cfg))
    assert vary(direct, "scenario.seed=8").scenario.seed == 8
    with pytest.raises(ConfigError, match=r"^scenario\.duration_s: expected > 0"):
        vary(cfg, "scenario.duration_s=-1")
    with pytest.raises(ConfigError, match="unknown key 'sed'"):
        vary(cfg, "scenario.sed=1")


@pytest.mark.parametrize(
    "item, new",
    [
        ("sensors.gradiometer.noise_E_per_sqrt_Hz=1.0", "noise_E_per_sqrt_hz"),
        ('gravity.anomalies=[{kind="prism", lat_deg=45.0, lon_deg=7.0, size_east_m=1e3, size_north_m=1e3, depth_top_m=100.0, '
         'depth_bottom_m=200.0, density_kg_m3=300.0}]', "density_kg_per_m3"),
        ('estimators.e={kind="ekf", gravity="normal", states=["pos", "vel", "att", "acc_bias"]}', "accel_bias"),
    ],
)
def test_a_key_under_its_former_name_is_told_the_new_one(item, new):
    """A renamed key or state block, in a file or with --set."""
    with pytest.raises(ConfigError, match=f"renamed to '{new}'"):
        load_scenario(DEFAULT, [item])
