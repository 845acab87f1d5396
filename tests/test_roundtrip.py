"""Round trip: simulate -> export the sensor files -> run a recorded scenario on them -> the same estimates."""

from __future__ import annotations

import numpy as np
import pytest

from aidnav.errors import ConfigError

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


def test_a_reference_given_as_arrays_starts_and_scores_as_the_truth_file(simulated, tmp_path):
    """The truth written as NumPy arrays (latitude/longitude/height, NED velocity, roll/pitch/heading)
    starts the filter and scores it as the aidnav truth file does."""
    from aidnav import frames
    from aidnav.io.export import read_sensor_file
    from aidnav.units import DEG

    cfg, out, summary = simulated
    written, _ = simulate_scenario(cfg, tmp_path / "files", "csv")
    truth = read_sensor_file(written["truth"], "truth")
    lat, lon, h = frames.ecef_to_geodetic(truth.r_e)
    C_ne = np.swapaxes(frames.C_en_at(truth.r_e), 1, 2)
    roll, pitch, heading = frames.euler_from_C_nb(C_ne @ truth.C_eb)
    np.savez(tmp_path / "ref.npz", t=truth.t_s, llh=np.column_stack([lat / DEG, lon / DEG, h]),
             v_ned=np.einsum("nij,nj->ni", C_ne, truth.v_e), rpy=np.column_stack([roll, pitch, heading]) / DEG)  # fmt: skip
    files = {k: str(v) for k, v in written.items()}
    raw = scenario_to_dict(_recorded(cfg, files, "aidnav-csv"))
    raw["data"]["reference"] = {
        "file": str(tmp_path / "ref.npz"), "format": "arrays", "time_column": "t",
        "position_columns": ["llh[0]", "llh[1]", "llh[2]"], "velocity_columns": ["v_ned[0]", "v_ned[1]", "v_ned[2]"],
        "rpy_columns": ["rpy[0]", "rpy[1]", "rpy[2]"],
    }  # fmt: skip
    rec_summary = run_scenario(scenario_from_dict(raw), tmp_path / "run", report=False)
    assert rec_summary["reference"] == "track"
    sim, rec = _arrays(out / "run" / "arrays" / "ekf.npz"), _arrays(tmp_path / "run" / "arrays" / "ekf.npz")
    np.testing.assert_allclose(rec["r_e"], sim["r_e"], rtol=0, atol=1e-5)
    np.testing.assert_allclose(rec["v_e"], sim["v_e"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(rec["dr_n_m"], sim["dr_n_m"], rtol=0, atol=1e-5)
    np.testing.assert_array_equal(rec["accepted"], sim["accepted"])
    # without angles the track cannot start a run
    del raw["data"]["reference"]["rpy_columns"]
    with pytest.raises(ConfigError, match=r"reference\.format: expected an aidnav truth file or arrays with rpy_columns"):
        scenario_from_dict(raw)


def test_reference_arrays_without_velocity_take_central_differences(tmp_path):
    """The velocity of a reference track given without one: the central difference of the positions."""
    from aidnav import frames
    from aidnav.io.recorded import _reference_track
    from aidnav.io.schema_data import ReferenceDataConfig

    t = np.arange(0.0, 10.0, 0.1)
    v_ned = np.array([3.0, -4.0, 0.5])
    r0 = frames.geodetic_to_ecef(np.radians(45.0), np.radians(7.0), 300.0)[0]
    r_e = r0 + np.outer(t, frames.C_en_at(r0[None])[0] @ v_ned)
    np.savez(tmp_path / "ref.npz", t=t, xyz=r_e)
    cfg = ReferenceDataConfig(file="ref.npz", format="arrays", time_column="t", position_columns=["xyz[0]", "xyz[1]", "xyz[2]"], position_frame="ecef-m")
    t_ref, r, v_e, C_eb = _reference_track(cfg, tmp_path)
    assert C_eb is None
    np.testing.assert_array_equal(r, r_e)
    # exact for a straight track, to the rounding of ECEF positions of 6e6 m over 0.2 s
    np.testing.assert_allclose(v_e, np.broadcast_to(frames.C_en_at(r0[None])[0] @ v_ned, v_e.shape), rtol=0, atol=1e-7)


@pytest.mark.parametrize("file_format", ["csv", "hdf5"])
def test_exported_fix_velocities_and_wheel_speeds_feed_a_recorded_run(tmp_path, file_format):
    """Simulated receiver velocities (columns of the fixes file) and odometer speeds (their own
    file) come back from the exported files as the recorded run's ``gnss_velocity`` and ``odometer``."""
    from aidnav.pipeline import build_inputs, simulate_sensors, build_truth

    over = [*OVERRIDES, "scenario.duration_s=120", "sensors.fixes.velocity_sigma_mps=[0.02, 0.02, 0.05]", "sensors.odometer.enabled=true"]
    cfg = load_scenario("scenarios/cruise-fixes.toml", over)
    cfg = cfg.model_copy(update={"estimators": {"ekf": cfg.estimators["ekf-normal-gravity"]}})
    sim = simulate_sensors(cfg, build_truth(cfg))
    written, _ = simulate_scenario(cfg, tmp_path / "files", file_format)
    if file_format == "csv":
        files, fmt = {k: str(v) for k, v in written.items()}, "aidnav-csv"
    else:
        files, fmt = {k: str(written["hdf5"]) for k in ("imu", "fixes", "baro", "truth", "odometer")}, "aidnav-hdf5"
    rec = _recorded(cfg, files, fmt)
    raw = scenario_to_dict(rec)
    raw["data"]["odometer"] = {"file": files["odometer"], "format": fmt}
    _, data = build_inputs(scenario_from_dict(raw))
    for name in ("t_s", "v_n_mps", "sigma_v_n_mps"):
        np.testing.assert_array_equal(getattr(data.gnss_velocity, name), getattr(sim.gnss_velocity, name))
    np.testing.assert_array_equal(data.odometer.t_s, sim.odometer.t_s)
    np.testing.assert_array_equal(data.odometer.speed_mps, sim.odometer.speed_mps)
