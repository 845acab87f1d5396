"""Truth profiles beyond rhumb-line flight: geodesic legs across the pole, ground-vehicle segments.

Oracles: finite differences of the exact kinematics (position -> velocity -> acceleration,
attitude -> angular rate -> angular acceleration), Vincenty's direct geodesic problem, the
meridian arc over the pole, and the ground vehicle's own constraints (no sideslip, rest).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymap3d.vincenty import vreckon
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

from aidnav import earth, frames, units
from aidnav.errors import ConfigError
from aidnav.truth import Accelerate, Climb, Grade, Level, RoadTurn, Start, Static, TabulatedMotion, Turn, build_profile
from aidnav.truth.tabulated import integrate_rates, read_motion_file

D = units.DEG
FD1 = np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0.0, 4 / 5, -1 / 5, 4 / 105, -1 / 280])


def fd_derivative(fun, t: np.ndarray, h: float) -> np.ndarray:
    """First derivative of ``fun(times)`` by the 8th-order central stencil."""
    return sum(w * fun(t + k * h) for w, k in zip(FD1, range(-4, 5)) if w) / h


def vex(S: np.ndarray) -> np.ndarray:
    return 0.5 * np.stack([S[:, 2, 1] - S[:, 1, 2], S[:, 0, 2] - S[:, 2, 0], S[:, 1, 0] - S[:, 0, 1]], axis=1)


POLAR = (  # across the north pole (about 185 s in), climbing there, then turning and accelerating
    Start(89.6 * D, 20.0 * D, 9000.0, 0.0, 240.0),
    [Level(150.0), Climb(60.0, 5.0, 10.0), Turn(60.0 * D, 25.0 * D), Accelerate(30.0, 20.0), Level(30.0)],
    "geodesic",
)
GROUND = (  # a drive with stops, hills and tight corners
    Start(48.1 * D, 11.6 * D, 520.0, 45.0 * D, 0.0),
    [
        Static(30.0), Accelerate(10.0, 15.0), Level(20.0), RoadTurn(90.0 * D, 30.0), Grade(40.0, 0.06),
        RoadTurn(-45.0 * D, 50.0, 3.0), Grade(30.0, -0.04), Accelerate(8.0, -15.0), Static(20.0),
        Accelerate(5.0, 5.0), RoadTurn(20.0 * D, 10.0, 1.0), Level(5.0),
    ],
    "rhumb",
)  # fmt: skip
CASES = {"polar": POLAR, "ground": GROUND, "ground-geodesic": (GROUND[0], GROUND[1], "geodesic")}


@pytest.fixture(scope="module", params=list(CASES))
def profile(request):
    start, segments, path = CASES[request.param]
    return build_profile(start, segments, path=path)


def interior_times(profile, margin_s: float) -> np.ndarray:
    """Times inside every piece, ``margin_s`` from its ends (the stencils need smooth ground: short, sharp
    ramps of a ground vehicle take a small step)."""
    edges = np.concatenate([[0.0], profile.breakpoints_s, [profile.duration_s + 100.0]])
    t = [np.linspace(a + margin_s, b - margin_s, 5) for a, b in zip(edges[:-1], edges[1:]) if b - a > 2 * margin_s]
    return np.unique(np.concatenate(t))


def test_position_derivative_is_velocity(profile):
    t = interior_times(profile, 0.5)
    v_fd = fd_derivative(lambda s: profile.motion(s).r_e, t, h=0.05)
    assert np.abs(v_fd - profile.motion(t).v_e).max() < 2e-7  # m/s (rounding of 6.4e6 m positions)


def test_velocity_derivative_is_acceleration(profile):
    t = interior_times(profile, 0.5)
    m = profile.motion(t)
    a_fd = fd_derivative(lambda s: profile.motion(s).v_e, t, h=0.02)
    assert np.abs(a_fd - m.a_e).max() < 1e-10  # m/s^2
    assert np.abs(m.a_e).max() > 1.0


def test_attitude_derivative_is_angular_rate(profile):
    t = interior_times(profile, 0.5)
    m = profile.motion(t)
    C_dot = fd_derivative(lambda s: profile.motion(s).C_eb, t, h=0.02)
    assert np.abs(vex(np.swapaxes(m.C_eb, 1, 2) @ C_dot) - m.omega_eb_b).max() < 1e-11  # rad/s
    assert np.abs(m.omega_eb_b).max() > 0.05


def test_angular_rate_derivative_is_angular_acceleration(profile):
    t = interior_times(profile, 0.5)
    m = profile.motion(t)
    w_dot_fd = fd_derivative(lambda s: profile.motion(s).omega_eb_b, t, h=0.02)
    assert np.abs(w_dot_fd - m.omega_dot_eb_b).max() < 2e-12  # rad/s^2
    assert np.abs(m.omega_dot_eb_b).max() > 0.01


def test_transitions_are_smooth(profile):
    tb, delta = profile.breakpoints_s, 1e-6
    lo, hi = profile.motion(tb - delta), profile.motion(tb + delta)
    assert np.abs(hi.a_e - lo.a_e).max() < 2 * delta * 5.0  # bounded jerk
    assert np.abs(hi.omega_dot_eb_b - lo.omega_dot_eb_b).max() < 2 * delta * 1.0  # bounded angular jerk


def test_attitude_is_a_rotation_with_body_x_along_the_velocity(profile):
    t = np.linspace(0.0, profile.duration_s + 20.0, 1501)
    m = profile.motion(t)
    assert np.abs(np.swapaxes(m.C_eb, 1, 2) @ m.C_eb - np.eye(3)).max() < 1e-14
    moving = np.linalg.norm(m.v_e, axis=1) > 1e-3
    u = m.v_e[moving] / np.linalg.norm(m.v_e[moving], axis=1, keepdims=True)
    assert np.abs(u - m.C_eb[moving, :, 0]).max() < 1e-12


def test_geodetic_agrees_with_position(profile):
    t = np.linspace(0.0, profile.duration_s, 301)
    lat, lon, h = profile.geodetic(t)
    assert np.abs(frames.geodetic_to_ecef(lat, lon, h) - profile.motion(t).r_e).max() < 1e-6


# ------------------------------------------------------------------ geodesic legs and the pole


def test_polar_leg_crosses_the_pole_along_the_meridian():
    """Flying north along a meridian at height h covers int (M + h) dlat = V T up to the pole and
    down the opposite meridian beyond it."""
    h, V, T = 9000.0, 240.0, 400.0
    p = build_profile(Start(89.6 * D, 20.0 * D, h, 0.0, V), [Level(T)], path="geodesic")
    lat, lon, _ = p.geodetic(np.array([T]))
    arc = lambda a, b: quad(lambda x: earth.radii_of_curvature(x)[0] + h, a, b, epsabs=1e-9, epsrel=1e-14)[0]  # noqa: E731
    assert abs(arc(89.6 * D, math.pi / 2) + arc(lat[0], math.pi / 2) - V * T) < 1e-6  # m over 96 km
    assert abs(lon[0] - (20.0 - 180.0) * D) < 1e-9
    assert lat[0] < 89.8 * D  # well past the pole


def test_geodesic_leg_is_vincentys_geodesic_on_the_ellipsoid():
    """At h = 0 a straight leg at constant wander heading is the ellipsoid's geodesic."""
    V, T, az = 250.0, 2000.0, 60.0
    p = build_profile(Start(40.0 * D, -3.0 * D, 0.0, az * D, V), [Level(T)], path="geodesic")
    lat, lon, _ = p.geodetic(np.array([T]))
    lat_v, lon_v = vreckon(40.0, -3.0, V * T, az)
    r_v = frames.geodetic_to_ecef(np.radians(lat_v), np.radians(lon_v), 0.0)
    assert np.linalg.norm(frames.geodetic_to_ecef(lat, lon, 0.0) - r_v) < 1e-3  # m after 500 km


def test_rhumb_path_still_refuses_the_pole_and_names_the_way_out():
    with pytest.raises(ConfigError, match="trajectory.path = 'geodesic'"):
        build_profile(POLAR[0], POLAR[1])


# ------------------------------------------------------------------ ground vehicle


@pytest.fixture(scope="module")
def ground():
    return build_profile(GROUND[0], GROUND[1])


def test_ground_vehicle_has_no_sideslip_and_no_vertical_body_velocity(ground):
    m = ground.motion(np.linspace(0.0, ground.duration_s, 2001))
    v_b = np.einsum("nji,nj->ni", m.C_eb, m.v_e)
    assert np.abs(v_b[:, 1:]).max() < 1e-12  # m/s
    assert v_b[:, 0].min() >= 0.0
    roll = frames.euler_from_C_nb(np.swapaxes(frames.C_en_at(m.r_e), 1, 2) @ m.C_eb)[0]
    assert np.abs(roll).max() < 1e-12  # flat turns


def test_stops_are_reported_and_at_rest(ground):
    b = ground.segment_bounds_s
    np.testing.assert_array_equal(ground.stops_s, [[0.0, 30.0], [b[8], b[9]]])
    t = np.concatenate([np.linspace(0.0, 30.0, 7), np.linspace(b[8], b[9], 7)])
    m = ground.motion(t)
    for x in (m.v_e, m.a_e, m.omega_eb_b, m.omega_dot_eb_b):
        assert np.abs(x).max() == 0.0
    assert np.abs(m.r_e[:7] - m.r_e[0]).max() == 0.0
    stopped = build_profile(GROUND[0], [Accelerate(5.0, 10.0), Accelerate(5.0, -10.0)])
    np.testing.assert_array_equal(stopped.stops_s, [[10.0, np.inf]])


def test_road_turn_radius_heading_and_grade_angle(ground):
    b = ground.segment_bounds_s
    t_turn = 0.5 * (b[3] + b[4])  # plateau of the 90 deg corner at 15 m/s, radius 30 m
    t_hill = 0.5 * (b[4] + b[5])  # plateau of the 6 % grade
    m = ground.motion(np.array([b[3], t_turn, b[4], t_hill]))
    C_nb = np.swapaxes(frames.C_en_at(m.r_e), 1, 2) @ m.C_eb
    roll, pitch, yaw = frames.euler_from_C_nb(C_nb)
    assert abs((yaw[2] - yaw[0]) - 90.0 * D) < 1e-9
    a_lat = np.einsum("ji,j->i", m.C_eb[1], m.a_e[1])[1]
    assert abs(a_lat - 15.0**2 / 30.0) < 1e-3  # m/s^2 (the Earth's curvature adds ~V^2/R = 4e-5)
    assert abs(pitch[3] - math.atan(0.06)) < 1e-12
    lat, lon, h = ground.geodetic(np.array([b[4], b[5]]))
    assert abs(h[1] - h[0] - 15.0 * math.sin(math.atan(0.06)) * 35.0) < 1e-9  # rate x (duration - transition)


def test_small_road_turn_lowers_the_peak_rate():
    p = build_profile(Start(0.1, 0.0, 0.0, 0.0, 5.0), [RoadTurn(20.0 * D, 10.0, 1.0)])
    assert p.duration_s == 2.0  # ramp-in straight into ramp-out
    lat, lon, _ = p.geodetic(np.array([0.0, 2.0]))
    m = p.motion(np.array([0.0, 2.0]))
    yaw = frames.euler_from_C_nb(np.swapaxes(frames.C_en(lat, lon), 1, 2) @ m.C_eb)[2]
    assert abs(yaw[1] - yaw[0] - 20.0 * D) < 1e-9


@pytest.mark.parametrize(
    ("segments", "field"),
    [
        ([Static(5.0)], r"segments\[0\]: expected a standstill entered at speed 0"),
        ([Accelerate(2.0, -10.0), RoadTurn(1.0, 10.0)], r"segments\[1\]\.heading_change_rad: expected a turn driven"),
        ([Accelerate(2.0, -10.0), Grade(20.0, 0.05)], r"segments\[1\]\.grade: expected a grade driven"),
    ],
)
def test_ground_segment_validation_names_the_field(segments, field):
    with pytest.raises(ConfigError, match=field):
        build_profile(Start(0.1, 0.0, 0.0, 0.0, 10.0), segments)


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: RoadTurn(0.0, 10.0), "RoadTurn.heading_change_rad"),
        (lambda: RoadTurn(1.0, 0.0), "RoadTurn.radius_m"),
        (lambda: Grade(20.0, 1.5), "Grade.grade"),
        (lambda: Grade(5.0, 0.1, 5.0), "Grade.duration_s"),
        (lambda: Static(0.0), "Static.duration_s"),
    ],
)
def test_ground_segment_records_validate(make, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.") + ": expected"):
        make()


# ------------------------------------------------------------------ tabulated motion


@pytest.fixture(scope="module")
def tabulated():
    """The ground drive sampled at 10 Hz (positions and attitudes) and at 2 Hz (positions only)."""
    p = build_profile(GROUND[0], GROUND[1])
    t10, t2 = np.arange(0.0, 180.0, 0.1), np.arange(0.0, 180.0, 0.5)
    m10, m2 = p.motion(t10), p.motion(t2)
    return p, TabulatedMotion(t10, m10.r_e, m10.C_eb), TabulatedMotion(t2, m2.r_e)


def test_tabulated_derivatives_are_exact(tabulated):
    """Between the spline knots (every 0.1 s) the stencils see one polynomial piece each."""
    for tab in tabulated[1:]:
        t = np.arange(1.05, tab.duration_s - 1.0, 1.7)
        m = tab.motion(t)
        np.testing.assert_allclose(fd_derivative(lambda s: tab.motion(s).r_e, t, h=0.005), m.v_e, rtol=0, atol=5e-7)
        np.testing.assert_allclose(fd_derivative(lambda s: tab.motion(s).v_e, t, h=0.005), m.a_e, rtol=0, atol=1e-9)
        C_dot = fd_derivative(lambda s: tab.motion(s).C_eb, t, h=0.005)
        np.testing.assert_allclose(vex(np.swapaxes(m.C_eb, 1, 2) @ C_dot), m.omega_eb_b, rtol=0, atol=1e-11)
        w_dot = fd_derivative(lambda s: tab.motion(s).omega_eb_b, t, h=0.005)
        np.testing.assert_allclose(w_dot, m.omega_dot_eb_b, rtol=0, atol=1e-10)


def test_tabulated_motion_reproduces_the_sampled_truth(tabulated):
    """Splined 10 Hz samples of the drive stay within millimetres and milliradians of it; the
    2 Hz positions alone give the attitude from the path (no sideslip, no roll: this drive's)."""
    p, dense, sparse = tabulated
    t = np.linspace(0.0, sparse.duration_s, 1201)
    ref = p.motion(t)
    for tab, pos_m, att_rad in ((dense, 1e-3, 1e-3), (sparse, 0.05, 0.02)):
        m = tab.motion(t)
        assert np.abs(m.r_e - ref.r_e).max() < pos_m
        dC = np.einsum("nji,njk->nik", ref.C_eb, m.C_eb)
        assert np.abs(frames.dcm_to_rotvec(dC)).max() < att_rad


def test_tabulated_input_errors_name_the_field():
    t = np.arange(6.0)
    r = np.tile([6.4e6, 0.0, 0.0], (6, 1))
    with pytest.raises(ConfigError, match=r"^trajectory: expected at least 6 samples, got 5$"):
        TabulatedMotion(t[:5], r[:5])
    with pytest.raises(ConfigError, match=r"trajectory t_s\[3\]: expected a time after t_s\[2\] = 2.0, got 2.0"):
        TabulatedMotion(np.array([0, 1, 2, 2, 4, 5.0]), r)


# ------------------------------------------------------------------ motion files given as rates

RATES_HEADER = ("t_s", "lat_deg", "lon_deg", "h_m", "vn_mps", "ve_mps", "vd_mps", "roll_deg", "pitch_deg", "yaw_deg",
                "omega_x_dps", "omega_y_dps", "omega_z_dps", "a_x_mps2", "a_y_mps2", "a_z_mps2")  # fmt: skip


def ned_rates(m):
    """The test's own NED kinematics of a motion: ``v_n``, ``C_nb``, ``omega_nb_b`` (= omega_eb_b minus the
    transport rate) and ``a_b = C_bn dv_n/dt`` (dv_n/dt = C_ne a_e - omega_en_n x v_n)."""
    lat, lon, h = frames.ecef_to_geodetic(m.r_e)
    C_ne = np.swapaxes(frames.C_en(lat, lon), 1, 2)
    v_n = np.einsum("nij,nj->ni", C_ne, m.v_e)
    M, N = earth.radii_of_curvature(lat)
    w_en_n = np.column_stack([v_n[:, 1] / (N + h), -v_n[:, 0] / (M + h), -v_n[:, 1] * np.tan(lat) / (N + h)])
    C_nb = C_ne @ m.C_eb
    C_bn = np.swapaxes(C_nb, 1, 2)
    omega_nb_b = m.omega_eb_b - np.einsum("nij,nj->ni", C_bn, w_en_n)
    a_b = np.einsum("nij,nj->ni", C_bn, np.einsum("nij,nj->ni", C_ne, m.a_e) - np.cross(w_en_n, v_n))
    return (lat, lon, h), v_n, C_nb, omega_nb_b, a_b


def write_rates_file(path, m) -> None:
    (lat, lon, h), v_n, C_nb, omega, a = ned_rates(m)
    roll, pitch, yaw = frames.euler_from_C_nb(C_nb[:1])
    lines = [",".join(RATES_HEADER)]
    state = [lat[0] / D, lon[0] / D, h[0], *v_n[0], roll[0] / D, pitch[0] / D, yaw[0] / D]
    for k in range(len(m.t_s)):
        cells = state if k == 0 else [""] * len(state)
        lines.append(",".join(repr(float(x)) if x != "" else "" for x in [m.t_s[k], *cells, *(omega[k] / D), *a[k]]))
    path.write_text("\n".join(lines) + "\n")


def test_zero_rates_fly_the_rhumb_line():
    """No rates: constant NED velocity and attitude, the closed-form rhumb line of a level segment."""
    p = build_profile(Start(45.0 * D, 10.0 * D, 3000.0, 60.0 * D, 250.0), [Level(600.0)])
    t = np.arange(0.0, 600.0, 5.0)
    m0 = p.motion(np.array([0.0]))
    _, v_n, C_nb, _, _ = ned_rates(m0)
    tab = integrate_rates(t, m0.r_e[0], v_n[0], C_nb[0], np.zeros((t.size, 3)), np.zeros((t.size, 3)))
    s = np.linspace(0.0, t[-1], 301)
    ref, got = p.motion(s), tab.motion(s)
    assert np.abs(got.r_e - ref.r_e).max() < 1e-6  # m, 150 km
    assert np.abs(frames.dcm_to_rotvec(np.einsum("nji,njk->nik", ref.C_eb, got.C_eb))).max() < 1e-12


def test_a_rates_file_reproduces_the_positions_file(tmp_path):
    """The ground drive as rates (100 Hz rows) and as positions and attitudes (10 Hz) give the same
    trajectory. The rates are linear between rows, an error of order dt^2 omega'' in the corners:
    against the drive itself the 10 Hz rates are about 100 times further off than the 100 Hz ones.
    A noise-free INS on the ideal IMU of the rates trajectory reproduces it."""
    from aidnav.gravity import NormalField
    from aidnav.ins import FieldGravity, mechanize
    from aidnav.records import Trajectory
    from aidnav.sensors.ideal import ideal_imu

    p = build_profile(GROUND[0], GROUND[1])
    m10 = p.motion(np.arange(0.0, 180.0, 0.1))
    q = Rotation.from_matrix(m10.C_eb).as_quat()
    rows = [",".join(["t_s", "x_e_m", "y_e_m", "z_e_m", "qw_eb", "qx_eb", "qy_eb", "qz_eb"])]
    rows += [",".join(repr(float(x)) for x in (t, *r, q_[3], *q_[:3])) for t, r, q_ in zip(m10.t_s, m10.r_e, q)]
    (tmp_path / "positions.csv").write_text("\n".join(rows) + "\n")
    positions = read_motion_file(tmp_path / "positions.csv")
    s = np.linspace(0.0, positions.duration_s, 1801)
    drive = p.motion(s)
    off = {}
    for step in (0.01, 0.1):
        write_rates_file(tmp_path / f"rates-{step}.csv", p.motion(np.arange(0.0, 180.0, step)))
        rates = read_motion_file(tmp_path / f"rates-{step}.csv")
        off[step] = np.linalg.norm(rates.motion(s).r_e - drive.r_e, axis=1).max()
    assert 50.0 < off[0.1] / off[0.01] < 200.0
    rates = read_motion_file(tmp_path / "rates-0.01.csv")
    a, b = rates.motion(s), positions.motion(s)
    assert np.linalg.norm(a.r_e - b.r_e, axis=1).max() < 2e-3  # m over 180 s with 10-50 m corners
    assert np.abs(frames.dcm_to_rotvec(np.einsum("nji,njk->nik", a.C_eb, b.C_eb))).max() < 1e-3  # rad
    m = rates.motion(np.arange(0.0, 179.0, 0.01))
    nav = mechanize(ideal_imu(m, NormalField()), Trajectory(m.t_s[:1], m.r_e[:1], m.v_e[:1], m.C_eb[:1]), FieldGravity(NormalField()))
    assert np.linalg.norm(nav.r_e - m.r_e, axis=1).max() < 1e-3  # m


def test_rates_file_errors_name_the_column(tmp_path):
    p = build_profile(GROUND[0], GROUND[1])
    good = tmp_path / "good.csv"
    write_rates_file(good, p.motion(np.arange(0.0, 10.0, 0.5)))
    lines = good.read_text().splitlines()
    bad = tmp_path / "bad.csv"

    def error(text: str) -> str:
        bad.write_text(text)
        with pytest.raises(ConfigError) as info:
            read_motion_file(bad)
        assert "\n" not in str(info.value)
        return str(info.value)

    header = lines[0].split(",")
    drop = header.index("ve_mps")
    assert error("\n".join(",".join(c for k, c in enumerate(ln.split(",")) if k != drop) for ln in lines)).startswith(
        "trajectory.file columns: expected ve_mps in a file given as rates, got ["
    )
    row3 = lines[3].split(",")
    row3[header.index("a_x_mps2")] = "fast"
    assert error("\n".join([*lines[:3], ",".join(row3), *lines[4:]])) == "trajectory.file row 3 column a_x_mps2: expected a number, got 'fast'"
    row2 = lines[2].split(",")
    row2[header.index("lat_deg")] = "48.0"
    assert error("\n".join([*lines[:2], ",".join(row2), *lines[3:]])) == (
        "trajectory.file row 2 column lat_deg: expected empty (a file given as rates takes the state from its first row), got '48.0'"
    )
    assert error("\n".join(lines[:4])).startswith("trajectory.file: ")  # too few rows
    row3[header.index("a_x_mps2")] = "nan"
    assert "expected finite rates" in error("\n".join([*lines[:3], ",".join(row3), *lines[4:]]))
