"""The [trajectory] table: ground-vehicle segments, geodesic paths, and their one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import aidnav
from aidnav import frames
from aidnav.errors import ConfigError
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_profile_from_config

REPO = Path(__file__).resolve().parents[1]
GROUND = REPO / "scenarios" / "ground-vehicle.toml"

CAR = """\
[scenario]
name = "car"
duration_s = 60.0
seed = 1

[trajectory]
start = { lat_deg = 45.0, lon_deg = 10.0, h_m = 200.0, heading_deg = 0.0, speed_mps = 0.0 }
segments = [
  { kind = "static", duration_s = 10.0 },
  { kind = "accelerate", duration_s = 5.0, speed_change_mps = 10.0 },
  { kind = "road_turn", heading_change_deg = 90.0, radius_m = 25.0 },
  { kind = "grade", duration_s = 20.0, grade_pct = 8.0 },
  { kind = "accelerate", duration_s = 5.0, speed_change_mps = -10.0 },
  { kind = "static", duration_s = 10.0 },
]

[sensors.imu]
preset = "perfect"

[estimators.ins]
kind = "ins"
gravity = "normal"
"""


def load_error(tmp_path: Path, text: str) -> str:
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def test_ground_segments_build_the_profile_they_describe(tmp_path):
    (tmp_path / "s.toml").write_text(CAR)
    p = build_profile_from_config(load_scenario(tmp_path / "s.toml").trajectory)
    b = p.segment_bounds_s
    np.testing.assert_allclose(p.stops_s, [[0.0, 10.0], [b[5], np.inf]])
    m = p.motion(np.array([0.5 * (b[3] + b[4])]))
    C_nb = np.swapaxes(frames.C_en_at(m.r_e), 1, 2) @ m.C_eb
    assert abs(frames.euler_from_C_nb(C_nb)[1][0] - np.arctan(0.08)) < 1e-12  # pitch = the grade angle


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('{ kind = "static", duration_s = 10.0 },\n  { kind = "accelerate"', '{ kind = "accelerate", duration_s = 1.0, speed_change_mps = 1.0 },\n  { kind = "static", duration_s = 10.0 },\n  { kind = "accelerate"',
         "trajectory.segments[1]: expected a speed of 0 m/s for a static period (an accelerate to rest before it), got 1.0"),
        ("radius_m = 25.0", "radius_m = 0.0", "trajectory.segments[2].radius_m: expected > 0.0, got 0.0"),
        ("grade_pct = 8.0", "grade_pct = 120.0", "trajectory.segments[3].grade_pct: expected < 100.0, got 120.0"),
        ('{ kind = "static", duration_s = 10.0 },\n  { kind = "accelerate"', '{ kind = "road_turn", heading_change_deg = 10.0, radius_m = 5.0 },\n  { kind = "accelerate"',
         "trajectory.segments[0]: expected a speed > 0 m/s for a road_turn, got 0.0"),
        ('segments = [', 'path = "great-circle"\nsegments = [', "trajectory.path: expected one of 'rhumb'"),
    ],
)  # fmt: skip
def test_bad_ground_segments_are_one_line_naming_the_field(tmp_path, old, new, message):
    assert old in CAR
    assert message in load_error(tmp_path, CAR.replace(old, new, 1))


def test_the_ground_vehicle_scenario_runs_its_estimators():
    cfg = load_scenario(GROUND, ["scenario.duration_s=90", "output.decimate_hz=1"])
    p = build_profile_from_config(cfg.trajectory)
    assert p.stops_s[0].tolist() == [0.0, 60.0] and len(p.stops_s) == 3
    summary = aidnav.run(cfg).summary
    assert summary["runs"]["ekf"]["hpos_max_m"] < 10.0  # 1 Hz fixes throughout the first 90 s


WAYPOINTS = CAR.replace(
    CAR[CAR.index("start = {"): CAR.index("[sensors.imu]")],
    "waypoints = [\n" + "".join(
        f"  {{ t_s = {t:.1f}, lat_deg = {45.0 + 1e-4 * t:.6f}, lon_deg = {10.0 + 2e-5 * t * t / 60:.6f}, h_m = {200 + 0.1 * t:.1f} }},\n"
        for t in range(0, 70, 10)
    ) + "]\n\n",
)  # fmt: skip


def test_waypoints_are_passed_at_their_times(tmp_path):
    (tmp_path / "s.toml").write_text(WAYPOINTS)
    cfg = load_scenario(tmp_path / "s.toml")
    traj = build_profile_from_config(cfg.trajectory)
    assert traj.duration_s == 60.0
    lat, lon, h = traj.geodetic(np.array([0.0, 30.0, 60.0]))
    np.testing.assert_allclose(np.degrees(lat), [45.0, 45.003, 45.006], atol=1e-12)
    np.testing.assert_allclose(h, [200.0, 203.0, 206.0], atol=1e-6)
    m = traj.motion(np.linspace(0.0, 60.0, 61))
    v_b = np.einsum("nji,nj->ni", m.C_eb, m.v_e)
    assert np.abs(v_b[:, 1:]).max() < 0.05 * np.abs(v_b[:, 0]).min()  # the attitude follows the path


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("t_s = 20.0", "t_s = 5.0", "trajectory.waypoints[2].t_s: expected > waypoints[1].t_s = 10.0, got 5.0"),
        ("waypoints = [", 'file = "x.csv"\nwaypoints = [', "trajectory: expected exactly one of start + segments, waypoints, file, got ['waypoints', 'file']"),
        ("lat_deg = 45.002000", "lat_deg = 95.0", "trajectory.waypoints[2].lat_deg: expected <= 90"),
        ("duration_s = 60.0", "duration_s = 61.0", "scenario.duration_s: expected <= the span of trajectory.waypoints, 60.0 s, got 61.0"),
    ],
)
def test_bad_waypoints_are_one_line_naming_the_field(tmp_path, old, new, message):
    assert old in WAYPOINTS
    path = tmp_path / "s.toml"
    path.write_text(WAYPOINTS.replace(old, new, 1))
    with pytest.raises(ConfigError) as info:
        from aidnav.pipeline import build_truth

        build_truth(load_scenario(path))
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_simulated_truth_csv_is_a_motion_file(tmp_path):
    """``aidnav simulate`` writes truth.csv; a scenario flying that file reproduces the drive, and
    a noise-free INS on its ideal IMU reproduces the file's interpolant."""
    from aidnav.cli import main
    from aidnav.gravity import NormalField
    from aidnav.ins import FieldGravity, mechanize
    from aidnav.records import Trajectory
    from aidnav.sensors.ideal import ideal_imu

    car = tmp_path / "car.toml"
    car.write_text(CAR.replace('[sensors.imu]\npreset = "perfect"', '[sensors.imu]\npreset = "perfect"\nrate_hz = 10.0'))
    assert main(["simulate", str(car), "--out", str(tmp_path / "sim")]) == 0
    flown = tmp_path / "flown.toml"
    flown.write_text(CAR.replace(CAR[CAR.index("start = {"): CAR.index("[sensors.imu]")], 'file = "sim/truth.csv"\n\n'))
    cfg = load_scenario(flown, ["scenario.duration_s=59.9"])
    tab = build_profile_from_config(cfg.trajectory)
    ref = build_profile_from_config(load_scenario(car).trajectory)
    t = np.linspace(0.0, 59.9, 600)
    assert np.abs(tab.motion(t).r_e - ref.motion(t).r_e).max() < 2e-3  # m: 10 Hz samples of a 25 m corner
    m = tab.motion(np.arange(5991) / 100.0)
    nav = mechanize(ideal_imu(m, NormalField()), Trajectory(m.t_s[:1], m.r_e[:1], m.v_e[:1], m.C_eb[:1]), FieldGravity(NormalField()))
    assert np.linalg.norm(nav.r_e - m.r_e, axis=1).max() < 1e-3  # m


def test_motion_file_errors_name_the_field(tmp_path):
    bad = tmp_path / "m.csv"
    bad.write_text("t_s,x_m,y_m\n0,1,2\n")
    text = CAR.replace(CAR[CAR.index("start = {"): CAR.index("[sensors.imu]")], 'file = "m.csv"\n\n')
    path = tmp_path / "s.toml"
    path.write_text(text)
    cfg = load_scenario(path)
    assert cfg.trajectory.file == str(tmp_path / "m.csv")  # taken from the scenario's folder
    with pytest.raises(ConfigError, match=r"^trajectory.file columns: expected t_s and x_e_m, y_e_m, z_e_m or lat_deg, lon_deg, h_m, got \['t_s', 'x_m', 'y_m'\]$"):
        build_profile_from_config(cfg.trajectory)
    bad.write_text("t_s,lat_deg,lon_deg,h_m\n0,45,10,0\n1,45,10,x\n")
    with pytest.raises(ConfigError, match=r"^trajectory.file row 2 column h_m: expected a number, got 'x'$"):
        build_profile_from_config(cfg.trajectory)
    bad.unlink()
    with pytest.raises(ConfigError, match=r"^trajectory.file: expected an existing file, got .*no such file"):
        build_profile_from_config(cfg.trajectory)


def test_a_run_longer_than_the_segments_says_what_happens(tmp_path, capsys):
    from aidnav.cli import main

    path = tmp_path / "s.toml"
    path.write_text(CAR.replace("duration_s = 60.0", "duration_s = 100.0").replace('[sensors.imu]\npreset = "perfect"', '[sensors.imu]\npreset = "perfect"\nrate_hz = 10.0'))
    assert main(["run", str(path), "--out", str(tmp_path / "run")]) == 0
    import json

    notes = json.loads((tmp_path / "run" / "summary.json").read_text())["notes"]
    assert len(notes) == 1 and "the segments end at" in notes[0] and "for the last" in notes[0]
    assert f"note: {notes[0]}" in capsys.readouterr().out


def test_simulate_does_not_read_the_estimators(tmp_path):
    from aidnav.cli import main

    path = tmp_path / "s.toml"
    path.write_text(CAR.replace('gravity = "normal"', 'gravity = "moon"\nunknown_key = 1').replace('[sensors.imu]\npreset = "perfect"', '[sensors.imu]\npreset = "perfect"\nrate_hz = 10.0'))
    with pytest.raises(ConfigError, match="estimators.ins"):
        load_scenario(path)
    assert main(["simulate", str(path), "--out", str(tmp_path / "sim")]) == 0
    no_estimators = tmp_path / "n.toml"
    no_estimators.write_text(CAR[: CAR.index("[estimators.ins]")])
    assert main(["simulate", str(no_estimators), "--out", str(tmp_path / "sim2")]) == 0
