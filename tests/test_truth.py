"""Physics tests of the truth profiles: derivatives, manoeuvre geometry, geodesy, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from aidnav import earth, frames, units
from aidnav.errors import ConfigError, DataError
from aidnav.truth import MAX_BANK_RAD, Accelerate, Climb, Level, Start, Turn, build_profile

D = units.DEG

# 8th-order central finite differences, offsets -4..4
FD1 = np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0.0, 4 / 5, -1 / 5, 4 / 105, -1 / 280])
OFFSETS = np.arange(-4, 5)


def fd_derivative(fun, t: np.ndarray, h: float) -> np.ndarray:
    """First derivative of ``fun(times) -> (n, ...)`` at each t by the 8th-order central stencil."""
    out = 0.0
    for w, k in zip(FD1, OFFSETS):
        if w:
            out = out + w * fun(t + k * h)
    return out / h


def vex(S: np.ndarray) -> np.ndarray:
    return 0.5 * np.stack([S[:, 2, 1] - S[:, 1, 2], S[:, 0, 2] - S[:, 2, 0], S[:, 1, 0] - S[:, 0, 1]], axis=1)


START = Start(lat_rad=48.0 * D, lon_rad=11.0 * D, h_m=3000.0, heading_rad=30.0 * D, speed_mps=200.0)
SEGMENTS = [
    Level(20.0),
    Turn(heading_change_rad=120.0 * D, bank_rad=30.0 * D, transition_s=5.0),
    Level(10.0),
    Climb(duration_s=60.0, rate_mps=8.0, transition_s=10.0),
    Level(5.0),
    Accelerate(duration_s=30.0, speed_change_mps=30.0),
    Turn(heading_change_rad=-60.0 * D, bank_rad=20.0 * D, transition_s=4.0),
    Climb(duration_s=40.0, rate_mps=-6.0, transition_s=8.0),
    Level(10.0),
]


@pytest.fixture(scope="module")
def profile():
    return build_profile(START, SEGMENTS)


def interior_times(profile, margin_s: float, per_piece: int = 5) -> np.ndarray:
    """Times strictly inside every piece (and in the tail), ``margin_s`` away from breakpoints."""
    edges = np.concatenate([[0.0], profile.breakpoints_s, [profile.duration_s + 100.0]])
    t = [np.linspace(a + margin_s, b - margin_s, per_piece) for a, b in zip(edges[:-1], edges[1:]) if b - a > 2 * margin_s]
    return np.unique(np.concatenate(t))


def euler(profile, t):
    """Roll, pitch, yaw [rad] of the truth attitude at times t (any order)."""
    order = np.argsort(t)
    m = profile.motion(t[order])
    lat, lon, _ = profile.geodetic(t[order])
    C_nb = np.swapaxes(frames.C_en(lat, lon), 1, 2) @ m.C_eb
    back = np.argsort(order)
    return tuple(x[back] for x in frames.euler_from_C_nb(C_nb))


def test_position_derivative_is_velocity(profile):
    t = interior_times(profile, margin_s=0.5)
    m = profile.motion(t)
    v_fd = fd_derivative(lambda s: profile.motion(s).r_e, t, h=0.1)
    assert np.abs(v_fd - m.v_e).max() < 2e-7  # m/s; the rounding of 6.4e6 m positions gives ~2e-8


def test_velocity_derivative_is_acceleration(profile):
    t = interior_times(profile, margin_s=0.5)
    m = profile.motion(t)
    a_fd = fd_derivative(lambda s: profile.motion(s).v_e, t, h=0.05)
    assert np.abs(a_fd - m.a_e).max() < 1e-10  # m/s^2 (1e-11 g)
    assert np.abs(m.a_e).max() > 1.0  # the profile does manoeuvre


def test_attitude_derivative_is_angular_rate(profile):
    t = interior_times(profile, margin_s=0.5)
    m = profile.motion(t)
    C_dot = fd_derivative(lambda s: profile.motion(s).C_eb, t, h=0.05)
    omega_fd = vex(np.swapaxes(m.C_eb, 1, 2) @ C_dot)
    assert np.abs(omega_fd - m.omega_eb_b).max() < 1e-11  # rad/s
    assert np.abs(m.omega_eb_b).max() > 0.05


def test_angular_rate_derivative_is_angular_acceleration(profile):
    t = interior_times(profile, margin_s=0.5)
    m = profile.motion(t)
    w_dot_fd = fd_derivative(lambda s: profile.motion(s).omega_eb_b, t, h=0.05)
    assert np.abs(w_dot_fd - m.omega_dot_eb_b).max() < 2e-12  # rad/s^2 (the ellipsoid-curvature rate terms are ~1e-11)
    assert np.abs(m.omega_dot_eb_b).max() > 0.01


def test_transitions_are_smooth(profile):
    """Position, velocity, acceleration, attitude, rate and angular acceleration are continuous
    at every breakpoint: the jump over 2 us is what the bounded next derivative allows."""
    tb = profile.breakpoints_s
    delta = 1e-6
    lo, hi = profile.motion(tb - delta), profile.motion(tb + delta)
    assert np.abs(hi.v_e - lo.v_e).max() < 2 * delta * 20.0  # |a| < 20 m/s^2
    assert np.abs(hi.a_e - lo.a_e).max() < 2 * delta * 5.0  # |jerk| < 5 m/s^3
    assert np.abs(hi.omega_eb_b - lo.omega_eb_b).max() < 2 * delta * 1.0
    # angular jerk < 0.1 rad/s^3; a C^1 bank step (cubic) would jump by ~0.1 rad/s^2 here
    assert np.abs(hi.omega_dot_eb_b - lo.omega_dot_eb_b).max() < 2 * delta * 0.1


def test_attitude_is_a_rotation_and_matches_euler_convention(profile):
    t = np.linspace(0.0, profile.duration_s + 50.0, 2001)
    m = profile.motion(t)
    assert np.abs(np.swapaxes(m.C_eb, 1, 2) @ m.C_eb - np.eye(3)).max() < 1e-14
    assert np.abs(np.linalg.det(m.C_eb) - 1.0).max() < 1e-14
    roll, pitch, yaw = euler(profile, t)
    lat, lon, _ = profile.geodetic(t)
    C_eb = frames.C_en(lat, lon) @ frames.C_nb_from_euler(roll, pitch, yaw)
    assert np.abs(C_eb - m.C_eb).max() < 1e-14


def test_body_x_axis_is_along_velocity(profile):
    t = np.linspace(0.0, profile.duration_s, 997)
    m = profile.motion(t)
    u = m.v_e / np.linalg.norm(m.v_e, axis=1, keepdims=True)
    assert np.abs(u - m.C_eb[:, :, 0]).max() < 1e-14


def test_turn_heading_change_and_bank(profile):
    b = profile.segment_bounds_s
    _, _, yaw = euler(profile, np.array([b[1], b[2], b[6], b[7]]))
    assert abs((yaw[1] - yaw[0]) % (2 * np.pi) - 120.0 * D) < 1e-12
    assert abs((yaw[3] - yaw[2] + np.pi) % (2 * np.pi) - np.pi - (-60.0 * D)) < 1e-12
    roll, _, _ = euler(profile, np.array([0.5 * (b[1] + b[2]), 0.5 * (b[6] + b[7]), b[2], b[7]]))
    assert abs(roll[0] - 30.0 * D) < 1e-14
    assert abs(roll[1] + 20.0 * D) < 1e-14
    assert np.abs(roll[2:]).max() < 1e-15


def test_turn_duration_follows_the_coordinated_turn_law():
    """Independent heading integral: the duration solves int g0 tan(bank(t)) / V dt = heading change."""
    V, bank, tr = 120.0, 35.0 * D, 6.0
    p = build_profile(Start(10 * D, 0.0, 500.0, 0.0, V), [Turn(270 * D, bank, tr)])
    T = p.duration_s
    s = lambda x: 35 * x**4 - 84 * x**5 + 70 * x**6 - 20 * x**7  # noqa: E731
    ramp = quad(lambda x: math.tan(bank * s(x)), 0.0, 1.0, epsabs=1e-14, epsrel=1e-14, limit=200)[0] * tr
    psi = units.G0 / V * (2 * ramp + math.tan(bank) * (T - 2 * tr))
    assert abs(psi - 270 * D) < 1e-12


def test_small_turn_lowers_the_peak_bank():
    p = build_profile(Start(0.3, 0.1, 1000.0, 0.5, 250.0), [Turn(2.0 * D, 30.0 * D, 5.0)])
    assert p.duration_s == pytest.approx(10.0)
    t = np.array([0.0, 5.0, 10.0])
    roll, _, yaw = euler(p, t)
    assert 0.0 < roll[1] < 30.0 * D
    assert abs(yaw[2] - yaw[0] - 2.0 * D) < 1e-12


def test_climb_height_gain_and_flight_path_angle(profile):
    b = profile.segment_bounds_s
    _, _, h = profile.geodetic(np.array([b[3], b[4], b[7], b[8]]))
    assert abs(h[1] - h[0] - 8.0 * (60.0 - 10.0)) < 1e-9
    assert abs(h[3] - h[2] - (-6.0) * (40.0 - 8.0)) < 1e-9
    tm = 0.5 * (b[3] + b[4])
    m = profile.motion(np.array([tm]))
    _, pitch, _ = euler(profile, np.array([tm]))
    assert abs(pitch[0] - math.asin(8.0 / 200.0)) < 1e-14
    up_e = -frames.C_en(*profile.geodetic(np.array([tm]))[:2])[:, :, 2]
    assert abs(np.sum(m.v_e * up_e) - 8.0) < 1e-10
    assert abs(np.linalg.norm(m.v_e) - 200.0) < 1e-10  # speed along the path is kept


def test_speed_change(profile):
    b = profile.segment_bounds_s
    m = profile.motion(np.array([b[5], 0.5 * (b[5] + b[6]), b[6], profile.duration_s + 500.0]))
    speed = np.linalg.norm(m.v_e, axis=1)
    assert np.abs(speed - [200.0, 215.0, 230.0, 230.0]).max() < 1e-10


def test_tail_is_straight_and_level_and_independent_of_query_history():
    segs = [Turn(90 * D, 25 * D)]
    a, b = build_profile(START, segs), build_profile(START, segs)
    t_far = a.duration_s + np.array([10.0, 1234.5, 7200.0])
    b.motion(np.array([a.duration_s + 9000.0]))  # b integrates its tail further first
    ma, mb = a.motion(t_far), b.motion(t_far)
    assert np.array_equal(ma.r_e, mb.r_e)
    roll, pitch, yaw = euler(a, t_far)
    assert np.abs(roll).max() < 1e-15 and np.abs(pitch).max() < 1e-15
    assert np.abs(yaw - (30 + 90) * D).max() < 1e-12
    assert np.abs(a.geodetic(t_far)[2] - START.h_m).max() < 1e-9


def test_meridian_flight_covers_the_meridian_arc():
    """Independent oracle: flying north at height h for T seconds covers int (M + h) dlat = V T."""
    h, V, T = 2000.0, 250.0, 1800.0
    p = build_profile(Start(20 * D, 5 * D, h, 0.0, V), [Level(T)])
    lat, lon, _ = p.geodetic(np.array([0.0, T]))
    arc = quad(lambda x: earth.radii_of_curvature(x)[0] + h, lat[0], lat[1], epsabs=1e-8, epsrel=1e-14)[0]
    assert abs(arc - V * T) < 1e-7  # m over 450 km (measured 2e-9)
    assert abs(lon[1] - lon[0]) < 1e-15


def test_east_flight_follows_the_parallel():
    h, V, T = 500.0, 180.0, 2400.0
    lat0 = -35 * D
    p = build_profile(Start(lat0, 179.5 * D, h, 90 * D, V), [Level(T)])
    lat, lon, _ = p.geodetic(np.array([T]))
    n = earth.radii_of_curvature(lat0)[1]
    dlon = V * T / ((n + h) * math.cos(lat0))
    assert abs(lat[0] - lat0) < 1e-15
    assert abs((lon[0] - 179.5 * D) % (2 * np.pi) - dlon) < 1e-14  # wrapped across the antimeridian


def test_geodetic_agrees_with_position(profile):
    t = np.linspace(0.0, profile.duration_s, 301)
    lat, lon, h = profile.geodetic(t)
    m = profile.motion(t)
    assert np.abs(frames.geodetic_to_ecef(lat, lon, h) - m.r_e).max() < 1e-9


def test_stationary_profile():
    p = build_profile(Start(45 * D, 7 * D, 100.0, 0.3, 0.0), [Level(100.0)])
    m = p.motion(np.linspace(0.0, 200.0, 11))
    assert np.abs(m.r_e - m.r_e[0]).max() == 0.0
    for x in (m.v_e, m.a_e, m.omega_eb_b, m.omega_dot_eb_b):
        assert np.abs(x).max() == 0.0


def test_accelerate_from_rest_then_turn():
    p = build_profile(Start(45 * D, 7 * D, 100.0, 0.0, 0.0), [Accelerate(20.0, 30.0), Turn(45 * D, 20 * D)])
    m = p.motion(np.linspace(0.0, p.duration_s, 50))
    assert abs(np.linalg.norm(m.v_e[-1]) - 30.0) < 1e-10


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: Start(math.pi / 2, 0, 0, 0, 1), "Start.lat_rad"),
        (lambda: Start(0, 0, 0, 0, -1), "Start.speed_mps"),
        (lambda: Start(0, 0, float("nan"), 0, 1), "Start.h_m"),
        (lambda: Level(0.0), "Level.duration_s"),
        (lambda: Level("long"), "Level.duration_s"),
        (lambda: Turn(0.0, 0.3), "Turn.heading_change_rad"),
        (lambda: Turn(1.0, -0.3), "Turn.bank_rad"),
        (lambda: Turn(1.0, MAX_BANK_RAD + 1e-6), "Turn.bank_rad"),
        (lambda: Turn(1.0, 0.3, 0.0), "Turn.transition_s"),
        (lambda: Climb(15.0, 5.0, 10.0), "Climb.duration_s"),
        (lambda: Climb(30.0, float("inf")), "Climb.rate_mps"),
        (lambda: Accelerate(-1.0, 5.0), "Accelerate.duration_s"),
    ],
)
def test_segment_validation_names_the_field(make, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.") + ": expected"):
        make()


@pytest.mark.parametrize(
    ("start", "segments", "field"),
    [
        (Start(0.1, 0, 0, 0, 0.0), [Turn(1.0, 0.3)], r"segments\[0\]\.heading_change_rad"),
        (Start(0.1, 0, 0, 0, 50.0), [Level(1.0), Climb(30.0, 50.0)], r"segments\[1\]\.rate_mps"),
        (Start(0.1, 0, 0, 0, 50.0), [Accelerate(10.0, -60.0)], r"segments\[0\]\.speed_change_mps"),
        (Start(0.1, 0, 0, 0, 50.0), [Level(1.0), "level"], r"segments\[1\]: expected"),
        (Start(89.5 * D, 0, 0, 0, 250.0), [Level(1000.0)], r"trajectory\.segments: expected a path"),
    ],
)
def test_profile_validation_names_the_field(start, segments, field):
    with pytest.raises(ConfigError, match=field):
        build_profile(start, segments)


def test_bad_times_raise(profile):
    with pytest.raises(DataError, match="t_s"):
        profile.motion(np.array([-1.0, 0.0]))
    with pytest.raises(DataError, match="t_s"):
        profile.motion(np.array([0.0, np.nan]))
    with pytest.raises(DataError, match="t_s"):
        profile.motion(np.array([2.0, 1.0]))
