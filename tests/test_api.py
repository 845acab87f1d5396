"""The Python API: its examples run, and a run in memory is the run ``aidnav run`` writes."""

from __future__ import annotations

import doctest
import json

import numpy as np
import pytest

import aidnav
import aidnav.api
from aidnav.errors import ConfigError
from aidnav.io import scenario
from aidnav.pipeline import run_scenario

OVERRIDES = ["scenario.duration_s=120", "sensors.fixes.interval_s=30"]


def test_the_examples_of_the_api_run():
    result = doctest.testmod(aidnav.api, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 10 and result.failed == 0


def test_the_examples_of_loading_and_varying_run():
    result = doctest.testmod(scenario, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 4 and result.failed == 0
    cfg = aidnav.load("scenarios/cruise-fixes.toml", OVERRIDES)
    assert aidnav.vary(cfg, "scenario.seed=3") == aidnav.load("scenarios/cruise-fixes.toml", [*OVERRIDES, "scenario.seed=3"])


@pytest.fixture(scope="module")
def in_memory():
    return aidnav.run("scenarios/cruise-fixes.toml", OVERRIDES)


def _without_wall(figures):
    if isinstance(figures, dict):
        return {k: _without_wall(v) for k, v in figures.items() if k not in ("wall_s", "timings_s")}
    return figures


def test_a_run_in_memory_is_the_bundle_of_aidnav_run(in_memory, tmp_path):
    summary = run_scenario(aidnav.load("scenarios/cruise-fixes.toml", OVERRIDES), tmp_path / "cli", report=False)
    assert _without_wall(dict(in_memory.summary)) == _without_wall(summary)
    for name in ["truth", *in_memory.estimators]:
        with np.load(tmp_path / "cli" / "arrays" / f"{name}.npz") as z:
            assert set(z.files) == set(in_memory.arrays[name])
            for key in z.files:
                np.testing.assert_array_equal(in_memory.arrays[name][key], z[key], err_msg=f"{name}.{key}")
    with pytest.raises(ValueError):
        in_memory.arrays["ekf-gradiometer"]["dr_n_m"][0, 0] = 1.0  # read-only


def test_write_gives_the_bundle_and_its_report(in_memory, tmp_path):
    summary = in_memory.write(tmp_path / "api")
    assert json.loads((tmp_path / "api" / "summary.json").read_text()) == json.loads(json.dumps(summary))
    assert (tmp_path / "api" / "report.html").is_file()
    with np.load(tmp_path / "api" / "arrays" / "ekf-gradiometer.npz") as z:
        np.testing.assert_array_equal(z["r_e"], in_memory.arrays["ekf-gradiometer"]["r_e"])


def test_plot_draws_every_report_figure(in_memory):
    for what in ("track", "vertical", "position", "velocity", "attitude"):
        assert in_memory.plot(what).axes
    for what in ("position", "states", "innovations"):
        assert in_memory.plot(what, "ekf-gradiometer").axes
    with pytest.raises(ConfigError, match=r"what: expected one of \['track'"):
        in_memory.plot("map")
    with pytest.raises(ConfigError, match=r"estimator: expected one of \['ekf-normal-gravity', 'ekf-gradiometer'\] for 'position', got 'ekf'"):
        in_memory.plot("position", "ekf")


def test_a_configuration_takes_no_overrides():
    cfg = aidnav.load("scenarios/cruise-fixes.toml", OVERRIDES)
    with pytest.raises(ConfigError, match="overrides: expected none with a configuration"):
        aidnav.run(cfg, ["scenario.seed=1"])
