"""The ride of a ground vehicle (aidnav.truth.ride): exact kinematics (each quantity the
derivative of the one before, an ideal IMU on it reproduced by the INS), the white statistics
at its knots that the NHC and the ZUPT assume, seeding, and its configuration."""

from __future__ import annotations

import numpy as np
import pytest

from aidnav.errors import ConfigError
from aidnav.gravity import NormalField
from aidnav.ins import FieldGravity, mechanize
from aidnav.io.scenario import load_scenario
from aidnav.records import Trajectory
from aidnav.sensors.ideal import ideal_imu
from aidnav.truth import Accelerate, Grade, Level, RoadTurn, Start, Static, build_profile
from aidnav.truth.ride import Ride, RiddenProfile

DRIVE = build_profile(
    Start(0.84, 0.2, 520.0, 1.57, 0.0),
    [Static(30.0), Accelerate(10.0, 13.9), Level(40.0), RoadTurn(1.57, 20.0), Grade(60.0, 0.05), Accelerate(8.0, -13.9), Static(30.0)],
)
MOVING, AT_REST = (45.0, 78.0), (1.0, 29.0)  # on the straight road at 13.9 m/s; parked


def ridden(seed: int = 3, ride: Ride = Ride()) -> RiddenProfile:
    return RiddenProfile(DRIVE, ride, np.random.default_rng(seed))


def body_velocity(m) -> np.ndarray:
    return np.einsum("nji,nj->ni", m.C_eb, m.v_e)


def test_the_ride_is_exact_kinematics_of_the_profile_it_moves():
    """Against the profile alone: the added displacement's central differences are the added
    velocity (h = 1e-4 s: to the rounding of ECEF positions, 1e-9 m / h), the added velocity's
    the added acceleration (to 0.2 % of its peak, the truncation); attitude and rates stay the
    profile's."""
    h = 1e-4
    t = 50.0 + np.arange(2001) * h  # a few knots on the move
    m, m0 = ridden().motion(t), DRIVE.motion(t)
    dr, dv, da = m.r_e - m0.r_e, m.v_e - m0.v_e, m.a_e - m0.a_e
    assert np.abs(dv).max() > 0.05  # the ride is there
    np.testing.assert_allclose(np.gradient(dr, h, axis=0)[1:-1], dv[1:-1], rtol=0, atol=5e-5)
    np.testing.assert_allclose(np.gradient(dv, h, axis=0)[1:-1], da[1:-1], rtol=0, atol=2e-3 * np.abs(da).max() + 1e-6)
    np.testing.assert_array_equal(m.C_eb, m0.C_eb)
    np.testing.assert_array_equal(m.omega_eb_b, m0.omega_eb_b)


def test_noise_free_ins_reproduces_the_ridden_drive():
    """An ideal IMU on the ridden drive: the INS (a quadratic signal model between samples)
    follows the ride's 10 Hz knots to 1.1 mm/s over 3 min at 100 Hz; its error falls about
    tenfold with each doubling of the rate (the mechanization's sampling error, not the truth's)."""
    field, truth = NormalField(), ridden()
    err = []
    for rate in (100.0, 200.0):
        t = np.arange(int(DRIVE.duration_s * rate) + 1) / rate
        m = truth.motion(t)
        nav = mechanize(ideal_imu(m, field), Trajectory(t[:1], m.r_e[:1], m.v_e[:1], m.C_eb[:1]), FieldGravity(field))
        err.append((np.linalg.norm(nav.r_e - m.r_e, axis=1).max(), np.linalg.norm(nav.v_e - m.v_e, axis=1).max()))
    (r100, v100), (r200, v200) = err
    assert r100 < 5e-3 and v100 < 5e-3  # m, m/s
    assert r200 < r100 / 5 and v200 < v100 / 5


def test_at_its_knots_the_ride_is_the_white_noise_the_nhc_and_the_zupt_assume():
    """On the move the lateral and vertical body velocity at the 0.1 s knots are independent with
    sigma 0.1 m/s (the NHC's default R), the forward velocity is the profile's; parked, the
    velocity at the 0.5 s knots has 0.01 m/s per axis (the ZUPT's default R)."""
    n_seeds, move, rest = 30, [], []
    t_move = np.arange(MOVING[0], MOVING[1], 0.1)
    t_rest = np.arange(AT_REST[0], AT_REST[1], 0.5)
    for seed in range(n_seeds):
        truth = ridden(seed)
        m = truth.motion(t_move)
        v_b = body_velocity(m)
        np.testing.assert_allclose(v_b[:, 0], np.linalg.norm(DRIVE.motion(t_move).v_e, axis=1), rtol=0, atol=1e-5)
        move.append(v_b[:, 1:])
        rest.append(truth.motion(t_rest).v_e)
    move, rest = np.concatenate(move), np.stack(rest)
    n = len(move)
    np.testing.assert_allclose(move.std(axis=0), 0.1, rtol=4 / np.sqrt(2 * n))
    assert np.abs(move.mean(axis=0)).max() < 4 * 0.1 / np.sqrt(n)
    lag1 = np.mean(move[1:] * move[:-1], axis=0) / np.mean(move**2, axis=0)  # across seed joins too: independent either way
    assert np.abs(lag1).max() < 4 / np.sqrt(n)
    np.testing.assert_allclose(rest.reshape(-1, 3).std(axis=0), 0.01, rtol=4 / np.sqrt(2 * rest[:, :, 0].size))
    assert np.abs(np.mean(rest[:, 1:] * rest[:, :-1]) / np.mean(rest**2)) < 4 / np.sqrt(rest.size)


def test_the_ride_is_seeded_and_does_not_depend_on_what_was_asked_before():
    t = np.array([12.3, 47.77, 91.0, 170.0])
    late_first = ridden(5)
    late_first.motion(np.array([170.5]))
    a, b = ridden(5).motion(t), late_first.motion(t)
    np.testing.assert_array_equal(a.r_e, b.r_e)
    np.testing.assert_array_equal(a.a_e, b.a_e)
    assert np.abs(ridden(6).motion(t).v_e - a.v_e).max() > 1e-3
    still = RiddenProfile(DRIVE, Ride(lateral_sigma_mps=0.0, vertical_sigma_mps=0.0, creep_sigma_mps=0.0), np.random.default_rng(5))
    np.testing.assert_array_equal(still.motion(t).r_e, DRIVE.motion(t).r_e)


def test_a_scenario_rides_its_segments_with_the_aids_defaults(tmp_path):
    from aidnav.pipeline import build_truth

    cfg = load_scenario("scenarios/ground-vehicle.toml", ["trajectory.ride={}"])
    ests = cfg.estimators["ekf"]
    assert (cfg.trajectory.ride.lateral_sigma_mps, cfg.trajectory.ride.interval_s) == (ests.nhc.sigma_mps, ests.nhc.interval_s)
    assert (cfg.trajectory.ride.creep_sigma_mps, cfg.trajectory.ride.creep_interval_s) == (ests.zupt.sigma_mps, ests.standstill.interval_s)
    truth = build_truth(cfg)
    assert isinstance(truth.profile, RiddenProfile)
    np.testing.assert_array_equal(truth.profile.stops_s, truth.profile.profile.stops_s)
    again = build_truth(load_scenario("scenarios/ground-vehicle.toml", ["trajectory.ride={}"])).profile.motion(np.array([100.0]))
    np.testing.assert_array_equal(truth.profile.motion(np.array([100.0])).r_e, again.r_e)


@pytest.mark.parametrize(
    "override, message",
    [
        ("trajectory.ride={lateral_sigma_mps=-0.1}", "lateral_sigma_mps"),
        ("trajectory.ride={interval_s=0.0}", "interval_s"),
        ("trajectory.ride={sideslip=0.1}", "sideslip"),
    ],
)
def test_bad_ride_is_one_line_naming_the_field(override, message):
    with pytest.raises(ConfigError) as info:
        load_scenario("scenarios/ground-vehicle.toml", [override])
    assert message in str(info.value) and "\n" not in str(info.value)


WAYPOINTS = """\
[scenario]
name = "w"
duration_s = 50.0
seed = 1

[trajectory]
ride = {}
waypoints = [
""" + "".join(f"  {{ t_s = {10.0 * i}, lat_deg = {45.0 + 1e-4 * i}, lon_deg = 10.0, h_m = 200.0 }},\n" for i in range(6)) + """]

[sensors.imu]
preset = "perfect"

[estimators.ins]
kind = "ins"
gravity = "normal"
"""


def test_a_ride_needs_segments(tmp_path):
    (tmp_path / "w.toml").write_text(WAYPOINTS)
    with pytest.raises(ConfigError, match="^trajectory.ride: expected a trajectory of start and segments, got 'waypoints'$"):
        load_scenario(tmp_path / "w.toml")
    with pytest.raises(ConfigError, match="^trajectory.ride: expected a trajectory of start and segments, got 'object'$"):
        RiddenProfile(object(), Ride(), np.random.default_rng(0))
    with pytest.raises(ConfigError, match="^Ride.creep_interval_s: expected > 0 s, got -1.0$"):
        Ride(creep_interval_s=-1.0)
