"""The [trajectory] table: ground-vehicle segments, geodesic paths, and their one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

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


def test_the_ground_vehicle_scenario_runs_its_estimators(tmp_path):
    from aidnav.pipeline import run_scenario

    cfg = load_scenario(GROUND, ["scenario.duration_s=90", "output.decimate_hz=1"])
    p = build_profile_from_config(cfg.trajectory)
    assert p.stops_s[0].tolist() == [0.0, 60.0] and len(p.stops_s) == 3
    summary = run_scenario(cfg, tmp_path, report=False)
    assert summary["runs"]["ekf"]["hpos_max_m"] < 10.0  # 1 Hz fixes throughout the first 90 s
