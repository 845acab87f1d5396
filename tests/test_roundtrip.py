"""Round trip: simulate -> export the sensor files -> run a recorded scenario on them -> the same estimates."""

from __future__ import annotations

import numpy as np
import pytest

from aidnav.io.scenario import load_scenario, scenario_from_dict, scenario_to_dict
from aidnav.pipeline import run_scenario, simulate_scenario

OVERRIDES = [
    "scenario.duration_s=300",
    "sensors.fixes.interval_s=30",
    "sensors.fixes.outlier_probability=0.05",
    "sensors.fixes.outlier_m=1000",
    "estimators.ekf-normal-gravity.initial_error_scale=0",
    "estimators.ekf-normal-gravity.covariance_step_s=1.0",
]


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    cfg = load_scenario("scenarios/cruise-fixes.toml", OVERRIDES)
    cfg = cfg.model_copy(update={"estimators": {"ekf": cfg.estimators["ekf-normal-gravity"]}})
    out = tmp_path_factory.mktemp("sim")
    summary = run_scenario(cfg, out / "run", report=False)
    return cfg, out, summary


def _recorded(cfg, files: dict[str, str], fmt: str):
    """The simulated scenario turned into a recorded one reading ``files``."""
    raw = scenario_to_dict(cfg)
    for key in ("trajectory", "gravity"):
        raw.pop(key)
    raw["data"] = {
        "imu": {"file": files["imu"], "format": fmt},
        "fixes": {"file": files["fixes"], "format": fmt},
        "baro": {"file": files["baro"], "format": fmt},
        "reference": {"file": files["truth"], "format": fmt},
        "initial": {"source": "reference"},
    }
    return scenario_from_dict(raw)


def _arrays(path):
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("file_format", ["csv", "hdf5"])
def test_a_run_on_the_exported_files_gives_the_same_estimates(simulated, tmp_path, file_format):
    cfg, out, summary = simulated
    written, _ = simulate_scenario(cfg, tmp_path / "files", file_format)
    if file_format == "csv":
        files, fmt = {k: str(v) for k, v in written.items()}, "aidnav-csv"
    else:
        files, fmt = {k: str(written["hdf5"]) for k in ("imu", "fixes", "baro", "truth")}, "aidnav-hdf5"
    rec_summary = run_scenario(_recorded(cfg, files, fmt), tmp_path / "run", report=False)
    assert rec_summary["reference"] == "track" and summary["reference"] == "truth"
    sim, rec = _arrays(out / "run" / "arrays" / "ekf.npz"), _arrays(tmp_path / "run" / "arrays" / "ekf.npz")
    np.testing.assert_array_equal(sim["t_s"], rec["t_s"])
    # the truth file stores the attitude as a quaternion (CSV): equal to rounding, not bit for bit
    np.testing.assert_allclose(rec["r_e"], sim["r_e"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(rec["v_e"], sim["v_e"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec["sigma_r_n_m"], sim["sigma_r_n_m"], rtol=1e-9)
    np.testing.assert_allclose(rec["nis"], sim["nis"], rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(rec["accepted"], sim["accepted"])
    assert not sim["accepted"].all()  # the outlier fixes were gated in both runs
    # the errors against the reference track are the errors against the truth
    np.testing.assert_allclose(rec["dr_n_m"], sim["dr_n_m"], rtol=0, atol=1e-6)
    assert rec_summary["runs"]["ekf"]["rejected"] == summary["runs"]["ekf"]["rejected"]
