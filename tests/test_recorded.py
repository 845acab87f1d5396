"""Recorded scenarios: the [data] schema, the loader, and the EKF on the real car drive."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from aidnav import frames
from aidnav.errors import ConfigError, DataError
from aidnav.io.recorded import initial_covariance, interpolate_track, resolve_data_file, uniform_clock
from aidnav.pipeline import load_recorded
from aidnav.io.scenario import load_scenario, scenario_from_dict
from aidnav.io.schema_data import resolve_data_paths
from aidnav.records import PositionFixes
from aidnav.units import DEG

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "real-drive.toml"
DRIVE = REPO / "data" / "rtklibexplorer-drive-0708"


def _raw() -> dict:
    with SCENARIO.open("rb") as fh:
        return tomllib.load(fh)


# ----------------------------------------------------------------------------- schema


def test_schema_accepts_the_real_drive_and_keeps_simulated_scenarios_unchanged():
    cfg = load_scenario(SCENARIO)
    assert cfg.trajectory is None and cfg.data.imu.time_offset_s == pytest.approx(-0.255)
    assert cfg.data.fixes.lever_arm_b_m == [0.0, -0.05, 0.0]
    assert cfg.gravity.normal and not cfg.gravity.anomalies  # gravity defaults to the normal field
    for name in ("cruise-fixes.toml", "free-inertial.toml", "cruise-gradiometer.toml"):
        sim = load_scenario(REPO / "scenarios" / name)
        assert sim.data is None and sim.trajectory is not None


def _bad(mutate) -> str:
    raw = _raw()
    mutate(raw)
    with pytest.raises(ConfigError) as exc:
        scenario_from_dict(raw)
    return str(exc.value)


def test_commands_that_simulate_reject_a_recorded_scenario_by_name():
    """budget, the vertical study and simulate build the truth: a [data] scenario has none."""
    from aidnav.pipeline import build_truth

    with pytest.raises(ConfigError, match=r"trajectory: expected a \[trajectory\] section"):
        build_truth(load_scenario(SCENARIO))


def test_schema_rejects_bad_data_tables_with_clear_errors():
    assert "data.imu.time_column: expected a value (format = 'imu-log')" in _bad(lambda r: r["data"]["imu"].pop("time_column"))
    assert "data.imu.bogus: expected a key of [data.imu]" in _bad(lambda r: r["data"]["imu"].update(bogus=1))
    assert "data.imu.format: expected one of" in _bad(lambda r: r["data"]["imu"].update(format="xls"))
    assert "data.fixes.lever_arm_b_m: expected at most 3" in _bad(lambda r: r["data"]["fixes"].update(lever_arm_b_m=[0, 0, 0, 0]))
    assert "data.fixes.quality: expected RTKLIB statuses among 1..6" in _bad(lambda r: r["data"]["fixes"].update(quality=[0]))
    assert "data.fixes.sigma_scale: expected > 0" in _bad(lambda r: r["data"]["fixes"].update(sigma_scale=0.0))
    assert "data.imu.end_s: expected > start_s" in _bad(lambda r: r["data"]["imu"].update(start_s=10.0, end_s=5.0))
    assert "data.fixes: expected a [data.fixes] table" in _bad(lambda r: r["data"].pop("fixes"))
    both = _bad(lambda r: r.update(trajectory={"start": {"lat_deg": 0, "lon_deg": 0, "h_m": 0, "heading_deg": 0, "speed_mps": 0}, "segments": [{"kind": "level", "duration_s": 1.0}]}))
    assert "trajectory: expected exactly one of [trajectory] (simulated) and [data] (recorded), got 'both'" in both
    assert _bad(lambda r: r.pop("data")) == "trajectory: expected a value (required key), got nothing"
    truth = _bad(lambda r: r["estimators"]["ekf"].update(gravity="truth"))
    assert "estimators.ekf.gravity: expected 'normal' with recorded [data]" in truth


def test_a_missing_file_names_the_key_and_the_resolved_path(tmp_path):
    with pytest.raises(ConfigError, match=r"data\.fixes\.file: expected an existing file, got 'nope\.pos' \(resolved to '.*nope\.pos': no such file\)"):
        resolve_data_file("fixes", "nope.pos", tmp_path)
    raw = _raw()
    raw["data"]["imu"]["file"] = "missing/imu.csv"
    cfg = scenario_from_dict(raw)
    with pytest.raises(ConfigError, match=r"data\.imu\.file: expected an existing file, got 'missing/imu\.csv'"):
        load_recorded(cfg, SCENARIO.parent)


def test_relative_paths_resolve_from_the_scenario_folder(monkeypatch, tmp_path):
    """A scenario naming the drive by paths relative to its own folder reads the same files
    whatever the working folder (the loader makes them absolute before validation)."""
    import os

    folder = tmp_path / "scenarios"
    folder.mkdir()
    text = SCENARIO.read_text()
    rel = os.path.relpath(DRIVE, folder)
    (folder / "drive.toml").write_text(text.replace("../data/rtklibexplorer-drive-0708", rel))
    raw = tomllib.loads((folder / "drive.toml").read_text())
    assert raw["data"]["imu"]["file"].startswith("../")
    resolved = resolve_data_paths(raw, folder)
    assert raw["data"]["imu"]["file"].startswith("../")  # the input is not modified
    monkeypatch.chdir(tmp_path)
    cfg = load_scenario(folder / "drive.toml")
    for key in ("imu", "fixes", "reference"):
        assert Path(getattr(cfg.data, key).file).resolve().parent == DRIVE.resolve()
        assert resolve_data_file(key, resolved["data"][key]["file"], tmp_path).resolve().parent == DRIVE.resolve()


# ----------------------------------------------------------------------------- uniform clock


def test_uniform_clock_recovers_the_sampling_line_from_quantised_tags():
    rng = np.random.default_rng(3)
    n = 20000
    t_true = 1.7e9 + 0.25 + 0.0100013 * np.arange(n)
    tags = np.floor((t_true + rng.uniform(0, 1.5e-3, n)) * 1000.0) / 1000.0  # ms counter, late by up to 1.5 ms
    keep = np.ones(n, bool)
    keep[[500, 9000, 9001]] = False  # dropped samples keep their slots
    t = uniform_clock(tags[keep])
    slope = np.polyfit(np.arange(n)[keep], t - t[0], 1)[0]
    assert slope == pytest.approx(0.0100013, rel=1e-7)
    # the line sits at the mean lateness (1.25 ms = 0.75 ms of jitter + 0.5 ms of flooring, minus)
    # the fitted line sits at the mean lateness; about it the error is the fit's own (microseconds, against 1 ms of jitter)
    assert np.abs((t - t_true[keep]) - np.mean(t - t_true[keep])).max() < 2e-5
    steps = np.diff(t) / slope  # whole sample periods, 2 or 3 across the dropped samples
    assert np.abs(steps - np.round(steps)).max() < 1e-3 and sorted(set(np.round(steps))) == [1.0, 2.0, 3.0]


def test_uniform_clock_rejects_tags_of_no_single_clock():
    t = np.concatenate([np.arange(0, 10, 0.01), 10.0 + np.arange(0, 10, 0.0102)])
    with pytest.raises(DataError, match="uniform_clock"):
        uniform_clock(t)


# ----------------------------------------------------------------------------- the real drive


@pytest.fixture(scope="module")
def drive():
    cfg = load_scenario(SCENARIO)
    return cfg, load_recorded(cfg, SCENARIO.parent)


def test_loaded_drive_alignment_and_time_base(drive):
    cfg, d = drive
    al = d.alignment
    assert d.initial.t_s[0] == d.imu.t_s[0] == al.t_start_s
    assert np.diff(d.imu.t_s).std() < 1e-6  # the uniform clock (float64 resolution at 1.75e9 s: 2.4e-7 s)
    # README: static while the RTK speed stays below a few cm/s, until about 31-34 s into the IMU record
    t_first_imu = 1752003261.9871 + cfg.data.imu.time_offset_s
    assert 30.0 < al.static_window_s[1] - t_first_imu < 36.0
    # levelled: the mounting rotation brings the body within 1.4 deg of level (test_readers)
    assert abs(al.roll_rad) < 1.5 * DEG and abs(al.pitch_rad) < 1.5 * DEG
    # the start heading agrees with the RTK course 10 s later to the turn the gyros saw
    assert al.sigma_att_n_rad[2] < 1.0 * DEG
    assert np.all(al.sigma_pos_n_m < 0.02) and np.all(al.sigma_vel_n_mps < 0.05)
    # static gyro mean: README (0.00, -0.05, 0.17) deg/s in sensor axes; z flips with the 180 deg roll
    assert d.gyro_bias_removed_b_radps[2] / DEG == pytest.approx(-0.17, abs=0.02)
    ref = d.reference
    assert np.all(np.diff(ref.t_s) > 0) and len(ref.t_s) > 0.95 * len(d.imu)
    assert ref.k.dtype == np.int64 and np.array_equal(d.imu.t_s[ref.k], ref.t_s)
    # the 2.25 s gap of the dropped float epochs (39-41 s into the record) is not interpolated across
    t_fix = d.fixes.t_s
    g = int(np.argmax(np.diff(t_fix)))
    assert np.diff(t_fix)[g] == pytest.approx(2.25) and 38.0 < t_fix[g] - t_first_imu < 40.0
    assert not np.any((ref.t_s > t_fix[g]) & (ref.t_s < t_fix[g + 1]))


def test_hermite_reference_reproduces_held_out_rtk_epochs():
    """Interpolating the RTK track from every other epoch predicts the held-out ones to the RTK noise."""
    from aidnav.io.readers import read_rtklib_pos

    fixes, info = read_rtklib_pos(DRIVE / "gnss_1934_sf.pos.gz")
    lat, lon, _ = frames.ecef_to_geodetic(fixes.r_e)
    v_e = np.einsum("nij,nj->ni", frames.C_en(lat, lon), info.v_n_mps)
    even, odd = slice(0, None, 2), slice(1, None, 2)
    k, r, v = interpolate_track(fixes.t_s[even], fixes.r_e[even], v_e[even], fixes.t_s[odd])
    err = np.linalg.norm(r - fixes.r_e[odd][k], axis=1)
    assert len(k) > 0.95 * len(fixes.t_s[odd])
    # 0.5 s spacing, up to 16 m/s: a few cm (RTK noise about 1 cm per axis, jerk of the car)
    assert np.median(err) < 0.03 and np.percentile(err, 95) < 0.10
    # linear interpolation, the oracle it improves on, is worse
    lin = np.column_stack([np.interp(fixes.t_s[odd][k], fixes.t_s[even], fixes.r_e[even][:, j]) for j in range(3)])
    assert np.median(np.linalg.norm(lin - fixes.r_e[odd][k], axis=1)) > np.median(err)


def test_time_offset_of_the_drive_matches_the_scenario_value():
    """The offset against the position time base (differenced fixes) is the scenario's; the
    .pos file's own velocities are late by about 0.14 s (RTKLIB's kinematic filter)."""
    from aidnav.ins.alignment import estimate_time_offset, gnss_velocity
    from aidnav.io.readers import ImuLogSpec, read_imu_log, read_rtklib_pos

    cfg = load_scenario(SCENARIO)
    c = cfg.data.imu
    spec = ImuLogSpec(c.time_column, c.accel_columns, c.gyro_columns, c.accel_unit, c.gyro_unit, sensor_to_body_rpy_deg=c.sensor_to_body_rpy_deg)
    imu, _ = read_imu_log(resolve_data_file("imu", c.file, SCENARIO.parent), spec)
    imu = type(imu)(uniform_clock(imu.t_s), imu.f_b, imu.omega_ib_b)
    fixes, info = read_rtklib_pos(DRIVE / "gnss_1934_sf.pos.gz")
    est = estimate_time_offset(imu, gnss_velocity(fixes))
    print(f"real drive time offset: {est.offset_s:.4f} +- {est.sigma_s:.4f} s over {est.windows} windows")
    assert est.windows > 500 and est.sigma_s < 0.01
    assert abs(est.offset_s - c.time_offset_s) < 2 * est.sigma_s + 0.002
    assert est.scale == pytest.approx(1.0, abs=0.02)
    late = estimate_time_offset(imu, gnss_velocity(fixes, info.v_n_mps, info.sigma_v_n_mps))
    assert 0.10 < late.offset_s - est.offset_s < 0.18
    # the same data with the scenario's offset applied: no offset left
    shifted = type(imu)(imu.t_s + c.time_offset_s, imu.f_b, imu.omega_ib_b)
    assert abs(estimate_time_offset(shifted, gnss_velocity(fixes)).offset_s) < 2 * est.sigma_s + 0.002


def _run(cfg, d, fixes):
    from aidnav.estimation.ekf import run_ekf, settings_from_config
    from aidnav.ins import make_gravity_source

    s = settings_from_config(cfg.estimators["ekf"], cfg.sensors, baro=False)
    s = dataclasses.replace(s, initial_covariance=initial_covariance(s.initial_covariance, d.P_nav), fix_lever_arm_b_m=d.fix_lever_arm_b_m)
    return run_ekf(d.imu, d.initial, make_gravity_source("normal"), s, fixes=fixes)


def _horizontal_errors(res, d, t0, t1):
    """NED error of the estimated antenna against the reference, and the EKF NED position covariance, at the nodes in [t0, t1)."""
    tr, ref = res.trajectory, d.reference
    i = np.searchsorted(ref.t_s, tr.t_s)
    i = np.minimum(i, len(ref.t_s) - 1)
    sel = np.flatnonzero((tr.t_s >= t0) & (tr.t_s < t1) & (np.abs(ref.t_s[i] - tr.t_s) < 1e-9))
    r_ant = tr.r_e[sel] + tr.C_eb[sel] @ ref.lever_arm_b_m
    lat, lon, _ = frames.ecef_to_geodetic(ref.r_e[i[sel]])
    C_ne = np.swapaxes(frames.C_en(lat, lon), 1, 2)
    e_n = np.einsum("nij,nj->ni", C_ne, r_ant - ref.r_e[i[sel]])
    P_n = C_ne @ res.P_nav[sel][:, :3, :3] @ np.swapaxes(C_ne, 1, 2)
    return e_n, P_n


def test_ekf_on_the_drive_with_all_fixes_is_consistent(drive):
    cfg, d = drive
    res = _run(cfg, d, d.fixes)
    inn = res.innovations
    print(f"real drive, all fixes: NIS mean {inn.nis.mean():.2f} (3 expected), {int((~inn.accepted).sum())} of {len(inn.nis)} rejected")
    assert 1.0 < inn.nis.mean() < 4.0
    assert np.mean(~inn.accepted) < 0.05
    e_n, P_n = _horizontal_errors(res, d, d.t0_s + 5.0, d.t0_s + 1e9)
    e_h = np.hypot(e_n[:, 0], e_n[:, 1])
    print(f"aided horizontal error against the RTK track: median {np.median(e_h) * 100:.1f} cm, "
          f"99 % {np.percentile(e_h, 99) * 100:.1f} cm, max {e_h.max() * 100:.1f} cm")
    assert np.median(e_h) < 0.02 and np.percentile(e_h, 99) < 0.10  # 1 cm fixes at 4 Hz
    # Oracle 1: the static window says the z accelerometer reads |f| - g too much at 1 g; the
    # filter's bias and scale states (y = (1 + s) y_true + b) estimate b_z - s_z g in motion
    from aidnav.gravity import NormalField, gravity

    g = float(np.linalg.norm(gravity(NormalField(), d.initial.r_e)[0]))
    static_error = -(np.linalg.norm(d.alignment.f_static_mean_b_mps2) - g)  # f_z < 0: reading too large in magnitude
    est = dict(zip(res.labels, res.estimate[-1]))
    filter_error = est["accel_bias.z"] - est["accel_scale.z"] * g
    print(f"z accelerometer error at 1 g: static window {static_error:.4f}, filter {filter_error:.4f} m/s^2")
    assert filter_error == pytest.approx(static_error, abs=0.02)  # 2 mg of a 14 mg error
    # Oracle 2: a car does not slide, so the filter's yaw follows the GNSS course (sideslip plus
    # mounting yaw within the 0.5 deg the alignment assumes)
    tr, v = res.trajectory, d.velocity
    k = np.minimum(np.searchsorted(tr.t_s, v.t_s), len(tr.t_s) - 1)
    fast = (v.speed_mps > 5.0) & (np.abs(tr.t_s[k] - v.t_s) < 0.006)
    lat, lon, _ = frames.ecef_to_geodetic(tr.r_e[k[fast]])
    yaw = frames.euler_from_C_nb(np.swapaxes(frames.C_en(lat, lon), 1, 2) @ tr.C_eb[k[fast]])[2]
    slip = np.angle(np.exp(1j * (yaw - np.arctan2(v.v_n_mps[fast, 1], v.v_n_mps[fast, 0])))) / DEG
    print(f"yaw minus course above 5 m/s: mean {slip.mean():.2f} deg, sd {slip.std():.2f} deg ({fast.sum()} epochs)")
    assert fast.sum() > 100 and abs(slip.mean()) < cfg.data.alignment.sideslip_deg and slip.std() < cfg.data.alignment.sideslip_deg


@pytest.mark.parametrize(
    "start_s, length_s",
    [
        (120.0, 30.0),
        (350.0, 30.0),
        (250.0, 15.0),
        (60.0, 60.0),
        (400.0, 15.0),  # opens at a hard stop
    ],
)
def test_ekf_coasting_through_a_gnss_gap_stays_inside_three_sigma(drive, start_s, length_s):
    cfg, d = drive
    f = d.fixes
    gap = (f.t_s >= d.t0_s + start_s) & (f.t_s < d.t0_s + start_s + length_s)
    res = _run(cfg, d, PositionFixes(f.t_s[~gap], f.r_e[~gap], f.sigma_n_m[~gap]))
    e_n, P_n = _horizontal_errors(res, d, d.t0_s + start_s, d.t0_s + start_s + length_s)
    z = np.abs(e_n[:, :2]) / np.sqrt(np.stack([P_n[:, 0, 0], P_n[:, 1, 1]], axis=1))
    eh = np.hypot(e_n[:, 0], e_n[:, 1])
    print(f"gap {length_s:.0f} s at {start_s:.0f} s: max horizontal error {eh.max():.1f} m, "
          f"final sigma_h {np.sqrt(P_n[-1, 0, 0] + P_n[-1, 1, 1]):.1f} m, max |e|/sigma {z.max():.2f}")
    assert len(eh) > 0.9 * length_s / 0.1  # a node every covariance step
    assert z.max() < 3.0
    assert eh[-1] > 1.0  # the gap is real: the error grows without the fixes


def test_a_window_after_the_first_stop_aligns_at_the_next_one():
    """``start_s`` cuts the first static window away: the alignment takes the next stop
    (README: 200-206 s), and the record starts there."""
    cfg = load_scenario(SCENARIO, ["data.imu.start_s=100.0", "scenario.duration_s=60.0"])
    d = load_recorded(cfg, SCENARIO.parent)
    t_first_imu = 1752003261.9871 + cfg.data.imu.time_offset_s
    t_a, t_b = d.alignment.static_window_s
    assert 195.0 < t_a - t_first_imu < t_b - t_first_imu < 212.0
    assert d.imu.t_s[0] == pytest.approx(t_b, abs=0.01)
    assert d.imu.t_s[-1] - d.imu.t_s[0] == pytest.approx(60.0, abs=0.011)


def test_a_recorded_run_without_reference_reports_sigmas_and_innovations_only(tmp_path):
    """No [data.reference]: the run estimates without truth; the summary says so, carries the
    sigmas and the NIS but no errors, and the report still renders."""
    from aidnav.io.results import validate_summary
    from aidnav.io.scenario import scenario_from_dict, scenario_to_dict
    from aidnav.pipeline import run_scenario

    raw = scenario_to_dict(load_scenario(SCENARIO, ["scenario.duration_s=120"]))
    raw["data"].pop("reference")
    raw["estimators"] = {"ekf": raw["estimators"]["ekf"]}
    summary = run_scenario(scenario_from_dict(raw), tmp_path)
    validate_summary(summary)
    run = summary["runs"]["ekf"]
    assert summary["reference"] == "none"
    assert "pos_rms_m" not in run and "nees_mean" not in run
    assert 0.0 < run["sigma_hpos_max_m"] < 1.0 and 0.5 < run["nis_mean"] < 5.0
    assert (tmp_path / "report.html").exists() and not (tmp_path / "figures" / "errors-ekf.png").exists()


def test_fix_sigmas_by_quality_with_a_floor_and_a_fix_time_offset():
    """sigma = max(floor, sigma_file * sigma_scale * quality_sigma_scale[Q]); t = t_tag + time_offset_s."""
    from aidnav.io.readers import read_rtklib_pos

    over = ["data.fixes.quality=[1, 2]", "data.fixes.quality_sigma_scale={float = 10.0}", "data.fixes.sigma_floor_m=0.02",
            "data.fixes.sigma_scale=1.5", "data.fixes.time_offset_s=-0.12"]  # fmt: skip
    d = load_recorded(load_scenario(SCENARIO, over))
    file_fixes, info = read_rtklib_pos(DRIVE / "gnss_1934_sf.pos.gz", quality=(1, 2))
    np.testing.assert_allclose(d.fixes.t_s, file_fixes.t_s - 0.12, rtol=0, atol=1e-9)
    factor = np.where(info.quality == 2, 15.0, 1.5)[:, None]
    np.testing.assert_allclose(d.fixes.sigma_n_m, np.maximum(file_fixes.sigma_n_m * factor, 0.02), rtol=1e-12)
    assert (info.quality == 2).sum() == 8 and (d.fixes.sigma_n_m[info.quality == 2] > 0.1).all()
    with pytest.raises(ConfigError, match=r"quality_sigma_scale\.floaty"):
        load_scenario(SCENARIO, ["data.fixes.quality_sigma_scale={floaty = 2.0}"])
    with pytest.raises(ConfigError, match=r"fixes\.sigma_m: expected the fixes' sigma"):
        load_scenario(SCENARIO, ['data.fixes.format="nmea"'])


def test_the_time_offset_command_gives_the_offset_left_and_the_value_to_set(tmp_path, capsys):
    """Run on the drive with no offset configured, the command finds the scenario's value; run
    with that value it finds nothing left (within its sigma)."""
    import json

    from aidnav.cli import main

    assert main(["time-offset", str(SCENARIO), "--out", str(tmp_path / "a"), "--set", "data.imu.time_offset_s=0.0"]) == 0
    raw = json.loads((tmp_path / "a" / "time_offset.json").read_text())
    assert abs(raw["residual_s"] - (-0.255)) < 3 * raw["sigma_s"] + 0.003 and raw["time_offset_s"] == raw["residual_s"]
    assert "set data.imu.time_offset_s = " in capsys.readouterr().out
    assert main(["time-offset", str(SCENARIO), "--out", str(tmp_path / "b")]) == 0
    left = json.loads((tmp_path / "b" / "time_offset.json").read_text())
    assert abs(left["residual_s"]) < 3 * left["sigma_s"] + 0.003
    assert left["time_offset_s"] == pytest.approx(raw["time_offset_s"], abs=2 * raw["sigma_s"])


def test_the_time_offset_of_a_straight_road_is_refused():
    """Constant heading: the course carries no timing; the estimator refuses instead of returning noise."""
    from aidnav.ins.alignment import estimate_time_offset
    from aidnav.records import GnssVelocity
    from aidnav.records import ImuSamples

    rng = np.random.default_rng(4)
    t = 1.7e9 + np.arange(0.0, 300.0, 0.01)
    f_b = np.tile([0.0, 0.0, -9.8], (len(t), 1)) + 0.05 * rng.standard_normal((len(t), 3))
    w = 0.002 * rng.standard_normal((len(t), 3))
    tv = t[::25]
    v = np.column_stack([np.full(len(tv), 12.0), np.full(len(tv), 5.0), np.zeros(len(tv))]) + 0.02 * rng.standard_normal((len(tv), 3))
    with pytest.raises(DataError, match=r"time offset: expected a sigma <= 0\.02 s|search_s: expected an interval with the misfit minimum inside"):
        estimate_time_offset(ImuSamples(t, f_b, w), GnssVelocity(tv, v, np.full((len(tv), 3), 0.02)))


def test_a_drifting_clock_is_refused_by_the_uniform_clock_with_its_rates():
    """A sampling rate drifting from 150.6 to 156.6 Hz, tags quantised to 1 ms: the uniform clock
    refuses and says how the rate drifts; every 9 ms step is counted as one sample (mean step
    6.5 ms), not two (the median step of 6 or 7 ms would count 9/6 = 1.5 as 2)."""
    rate = np.linspace(150.6, 156.6, 30000)
    t = 1.75e9 + np.concatenate([[0.0], np.cumsum(1.0 / rate[1:])])
    tags = np.floor(t * 1000.0) / 1000.0
    with pytest.raises(DataError, match=r"the rate drifts between 15\d\.\d+ and 15\d\.\d+ Hz") as exc:
        uniform_clock(tags)
    lo, hi = map(float, re.search(r"between ([\d.]+) and ([\d.]+) Hz", str(exc.value)).groups())
    assert 150.0 < lo < 151.5 and 155.7 < hi < 157.0
    mean_rate = (len(tags) - 1) / (tags[-1] - tags[0])
    assert mean_rate == pytest.approx(153.6, abs=0.1) and round(float(np.median(np.diff(tags))) * 1000.0) in (6, 7)


def test_the_default_gate_recovers_from_a_burst_of_bad_fixes():
    """Ten seconds of fixes displaced 4 m (3 m north, 3 m east) on the drive: with re-opening off
    the EKF rejects the burst and every good fix after it (locked out, tens of metres off); with
    the default it follows the burst and is back at the RTK track within seconds."""
    def run(over):
        cfg = load_scenario(SCENARIO, ["scenario.duration_s=160", *over])
        d = load_recorded(cfg)
        t = d.fixes.t_s - d.imu.t_s[0]
        sel = (t >= 100.0) & (t < 110.0)
        r = np.array(d.fixes.r_e)
        r[sel] += np.einsum("nij,j->ni", frames.C_en_at(r[sel]), [3.0, 3.0, 0.0])
        res = _run(cfg, d, PositionFixes(d.fixes.t_s, r, d.fixes.sigma_n_m))
        e_n, _ = _horizontal_errors(res, d, d.imu.t_s[0] + 120.0, d.imu.t_s[0] + 160.0)
        return float(np.hypot(e_n[:, 0], e_n[:, 1]).max()), res

    err_default, res = run([])
    err_off, _ = run(["estimators.ekf.gate_reopen_after=0"])
    assert err_off > 10.0  # locked out
    assert err_default < 0.2 and res.innovations.reopened.sum() >= 1
