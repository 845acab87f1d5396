"""End to end: scenario file -> truth -> sensors -> estimators -> results bundle."""

import json

import numpy as np
import pytest

from aidnav.cli import main
from aidnav.io.results import validate_summary
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import rngs, run_scenario, simulate_sensors, build_truth

SCENARIO = "scenarios/free-inertial.toml"


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert main(["run", SCENARIO, "--out", str(out), "--set", "scenario.duration_s=600"]) == 0
    return out


def test_bundle_holds_the_contract_files(short_run):
    summary = json.loads((short_run / "summary.json").read_text())
    validate_summary(summary)
    assert summary["scenario"] == "free-inertial" and summary["duration_s"] == 600.0
    assert set(summary["runs"]) == {"ins-truth-gravity", "ins-normal-gravity", "ins-gradiometer"}
    assert not (short_run / "FAILED.json").exists()
    for name in ["truth", *summary["runs"]]:
        with np.load(short_run / "arrays" / f"{name}.npz") as a:
            assert np.isfinite(a["t_s"]).all() and len(a["t_s"]) == 601  # 1 Hz decimation
    assert json.loads((short_run / "config.json").read_text())["scenario"]["duration_s"] == 600.0


def test_gravity_is_the_only_error_source_of_a_perfect_imu(short_run):
    runs = json.loads((short_run / "summary.json").read_text())["runs"]
    # noise-free INS with the true field reproduces the truth (numerical error only)
    assert runs["ins-truth-gravity"]["pos_max_m"] < 0.01
    # the anomalies (tens of mGal) drive the normal-gravity INS off by metres in 10 min ...
    assert runs["ins-normal-gravity"]["pos_max_m"] > 1.0
    # ... while gravity integrated from ideal gradients stays at the truth-gravity level
    assert runs["ins-gradiometer"]["pos_max_m"] < 0.01


def test_the_same_seed_gives_the_same_sensor_data_bit_for_bit():
    cfg = load_scenario(SCENARIO, ["scenario.duration_s=60", "sensors.imu.preset=navigation-grade"])
    truth = build_truth(cfg)
    a, b = simulate_sensors(cfg, truth), simulate_sensors(cfg, truth)
    assert np.array_equal(a.imu.f_b, b.imu.f_b) and np.array_equal(a.imu.omega_ib_b, b.imu.omega_ib_b)
    other = load_scenario(SCENARIO, ["scenario.duration_s=60", "sensors.imu.preset=navigation-grade", "scenario.seed=43"])
    assert not np.array_equal(simulate_sensors(other, truth).imu.f_b, a.imu.f_b)


def test_streams_are_independent_of_each_other():
    first, second = rngs(1), rngs(1)
    assert [g.random() for g in first.values()] == [g.random() for g in second.values()]
    assert len({g.random() for g in rngs(1).values()}) == len(first)


def test_a_failed_run_says_why(tmp_path, monkeypatch):
    import aidnav.pipeline as pipeline

    cfg = load_scenario(SCENARIO, ["scenario.duration_s=10"])

    def broken(*args, **kwargs):
        raise RuntimeError("solver diverged")

    monkeypatch.setattr(pipeline, "mechanize", broken)
    with pytest.raises(RuntimeError):
        run_scenario(cfg, tmp_path)
    failed = json.loads((tmp_path / "FAILED.json").read_text())
    assert "solver diverged" in failed["message"]
    assert not (tmp_path / "summary.json").exists()


def test_simulate_writes_readable_csvs(tmp_path):
    from aidnav.io.export import read_sensor_csv

    assert main(["simulate", SCENARIO, "--out", str(tmp_path), "--set", "scenario.duration_s=20"]) == 0
    imu = read_sensor_csv(tmp_path / "imu.csv")
    assert len(imu) == 2001 and imu.t_s[-1] == 20.0
    assert (tmp_path / "manifest.json").exists() and (tmp_path / "gradiometer.csv").exists()
