"""Physics tests of the ideal sensor outputs against independent oracles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aidnav import earth, frames, units
from aidnav.errors import ConfigError, DataError
from aidnav.sensors.ideal import ideal_baro, ideal_gradients, ideal_imu
from aidnav.truth import Accelerate, Climb, Level, Start, Turn, build_profile

D = units.DEG
W_IE = earth.OMEGA_IE_RAD_PER_S

FD1 = np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0.0, 4 / 5, -1 / 5, 4 / 105, -1 / 280])
FD2 = np.array([-1 / 560, 8 / 315, -1 / 5, 8 / 5, -205 / 72, 8 / 5, -1 / 5, 8 / 315, -1 / 560])
OFFSETS = np.arange(-4, 5)


def fd(fun, t, h, weights, power):
    """Derivative of ``fun(times)`` at t by an 8th-order central stencil (``power`` = order)."""
    return sum(w * fun(t + k * h) for w, k in zip(weights, OFFSETS) if w) / h**power


def vex(S):
    return 0.5 * np.stack([S[:, 2, 1] - S[:, 1, 2], S[:, 0, 2] - S[:, 2, 0], S[:, 1, 0] - S[:, 0, 1]], axis=1)


class PointMassField:
    """Gravitation of point masses (independent of aidnav.gravity): gamma = -sum GM d / |d|^3."""

    def __init__(self, gm_m3_per_s2, positions_e):
        self.gm = np.asarray(gm_m3_per_s2, dtype=float)
        self.pos = np.asarray(positions_e, dtype=float).reshape(-1, 3)

    def gravitation(self, r_e):
        d = r_e[:, None, :] - self.pos[None]
        r = np.linalg.norm(d, axis=2, keepdims=True)
        return -(self.gm[None, :, None] * d / r**3).sum(axis=1)

    def gradient(self, r_e):
        d = r_e[:, None, :] - self.pos[None]
        r = np.linalg.norm(d, axis=2)[..., None, None]
        outer = d[..., :, None] * d[..., None, :]
        return (self.gm[None, :, None, None] * (3.0 * outer - r**2 * np.eye(3)) / r**5).sum(axis=1)


class PlumbField:
    """Gravitation whose plumb-line gravity is exactly G0 along the local ellipsoidal normal."""

    def gravitation(self, r_e):
        lat, lon, _ = frames.ecef_to_geodetic(r_e)
        down_e = frames.C_en(lat, lon)[:, :, 2]
        return units.G0 * down_e - W_IE**2 * r_e * np.array([1.0, 1.0, 0.0])

    def gradient(self, r_e):
        raise NotImplementedError


START = Start(lat_rad=47.0 * D, lon_rad=8.0 * D, h_m=3000.0, heading_rad=-20.0 * D, speed_mps=220.0)
SEGMENTS = [
    Level(15.0),
    Turn(heading_change_rad=-100.0 * D, bank_rad=35.0 * D, transition_s=4.0),
    Climb(duration_s=40.0, rate_mps=10.0, transition_s=8.0),
    Accelerate(duration_s=25.0, speed_change_mps=-40.0),
    Turn(heading_change_rad=70.0 * D, bank_rad=25.0 * D, transition_s=5.0),
    Level(10.0),
]
C_BM = frames.C_nb_from_euler(0.3, -0.2, 1.1)[0]
C_IM = frames.C_nb_from_euler(-0.7, 0.4, 2.0)[0]


@pytest.fixture(scope="module")
def profile():
    return build_profile(START, SEGMENTS)


@pytest.fixture(scope="module")
def field():
    """Spherical Earth plus a buried 5e14 kg mass 8 km below a point near the track."""
    r_anomaly = frames.geodetic_to_ecef(47.0 * D, 8.02 * D, -8000.0)
    return PointMassField([earth.GM_M3_PER_S2, earth.G_NEWTON * 5e14], np.vstack([np.zeros(3), r_anomaly]))


def interior_times(profile, margin_s):
    edges = np.concatenate([[0.0], profile.breakpoints_s, [profile.duration_s + 50.0]])
    t = [np.linspace(a + margin_s, b - margin_s, 4) for a, b in zip(edges[:-1], edges[1:]) if b - a > 2 * margin_s]
    return np.unique(np.concatenate(t))


def test_specific_force_equals_inertial_acceleration_minus_gravitation(profile, field):
    """Oracle in ECI: f_i = d^2/dt^2 (C_ie(t) r_e(t)) - gamma_i, second derivative by finite differences."""
    t = interior_times(profile, margin_s=1.0)
    m = profile.motion(t)
    imu = ideal_imu(m, field)

    def r_i(s):
        return np.einsum("nij,nj->ni", frames.C_ie(s), profile.motion(s).r_e)

    C_ie = frames.C_ie(t)
    f_i = fd(r_i, t, 0.2, FD2, 2) - np.einsum("nij,nj->ni", C_ie, field.gravitation(m.r_e))
    f_i_imu = np.einsum("nij,nj->ni", C_ie @ m.C_eb, imu.f_b)
    # 1e-6 m/s^2 = 0.1 mGal: the stencil's rounding on 6.4e6 m positions (~2e-7) and its
    # truncation inside the 4 s roll transitions (~1e-6); a Coriolis or centrifugal slip would be 3e-2
    assert np.abs(f_i_imu - f_i).max() < 1e-6
    assert np.abs(imu.f_b).max() > 10.0  # the load factor of the turns shows


def test_gyro_rate_equals_inertial_attitude_rate(profile, field):
    """Oracle: Omega_ib_b = C_bi dC_ib/dt with C_ib(t) = C_ie(t) C_eb(t) by finite differences."""
    t = interior_times(profile, margin_s=0.5)
    m = profile.motion(t)
    C_ib = frames.C_ie(t) @ m.C_eb
    C_dot = fd(lambda s: frames.C_ie(s) @ profile.motion(s).C_eb, t, 0.05, FD1, 1)
    omega = vex(np.swapaxes(C_ib, 1, 2) @ C_dot)
    assert np.abs(ideal_imu(m, field).omega_ib_b - omega).max() < 1e-11  # rad/s (2e-6 deg/h)


@pytest.mark.parametrize("heading_deg", [0.0, 63.0])
def test_stationary_imu_reads_minus_g_up_and_earth_rate(heading_deg):
    lat = 52.0 * D
    p = build_profile(Start(lat, -3.0 * D, 250.0, heading_deg * D, 0.0), [Level(60.0)])
    imu = ideal_imu(p.motion(np.array([0.0, 30.0, 60.0])), PlumbField())
    assert np.abs(imu.f_b - [0.0, 0.0, -units.G0]).max() < 1e-12
    psi = heading_deg * D
    w_n = W_IE * np.array([math.cos(lat), 0.0, -math.sin(lat)])
    w_b = frames.C_nb_from_euler(0.0, 0.0, psi)[0].T @ w_n
    assert np.abs(imu.omega_ib_b - w_b).max() < 1e-19


def test_stationary_imu_on_the_normal_field_reads_somigliana_gravity():
    """On the ellipsoid the normal plumb line is the ellipsoidal normal, of Somigliana magnitude."""
    gravity = pytest.importorskip("aidnav.gravity")
    lat = np.array([-60.0, 0.0, 30.0, 75.0]) * D
    f_b = np.vstack(
        [ideal_imu(build_profile(Start(x, 1.0, 0.0, 0.0, 0.0), []).motion(np.array([0.0])), gravity.NormalField()).f_b for x in lat]
    )
    s2 = np.sin(lat) ** 2
    g_somigliana = 9.7803253359 * (1.0 + 0.00193185265241 * s2) / np.sqrt(1.0 - earth.E2 * s2)
    assert np.abs(f_b[:, :2]).max() < 1e-8  # m/s^2: no deflection of the normal vertical
    assert np.abs(f_b[:, 2] + g_somigliana).max() < 1e-7  # 10 uGal


def test_coordinated_turn_has_no_lateral_specific_force_but_earth_terms():
    """In a coordinated turn f_b,y = 0 but for the Coriolis and transport terms of the rotating,
    curved Earth: f_n = v_n_dot + (2 omega_ie_n + omega_en_n) x v_n - g_n in NED."""
    V = 250.0
    p = build_profile(Start(40.0 * D, 0.0, 2000.0, 10.0 * D, V), [Level(5.0), Turn(180.0 * D, 30.0 * D, 5.0), Level(5.0)])
    t = np.linspace(0.0, p.duration_s, 400)
    m = p.motion(t)
    f_b = ideal_imu(m, PlumbField()).f_b
    lat, lon, h = p.geodetic(t)
    C_ne = np.swapaxes(frames.C_en(lat, lon), 1, 2)
    v_n = np.einsum("nij,nj->ni", C_ne, m.v_e)
    r_m, r_n = earth.radii_of_curvature(lat)
    omega_en_n = np.column_stack([v_n[:, 1] / (r_n + h), -v_n[:, 0] / (r_m + h), -v_n[:, 1] * np.tan(lat) / (r_n + h)])
    omega_ie_n = np.einsum("nij,j->ni", C_ne, earth.OMEGA_IE_E)
    earth_terms_b = np.einsum("nji,nj->ni", C_ne @ m.C_eb, np.cross(2.0 * omega_ie_n + omega_en_n, v_n))
    assert np.abs(f_b[:, 1] - earth_terms_b[:, 1]).max() < 1e-10  # m/s^2
    bound = (2.0 * W_IE + np.linalg.norm(omega_en_n, axis=1)) * V
    assert (np.abs(f_b[:, 1]) <= bound).all()
    assert np.abs(f_b[:, 1]).max() < 0.05  # m/s^2 (5 mg) while the centripetal acceleration is 5.7 m/s^2
    assert np.abs(f_b[:, 2]).max() == pytest.approx(units.G0 / math.cos(30 * D), rel=5e-3)  # load factor 1/cos(bank)


def test_stabilised_gradiometer_senses_the_rotated_gravitation_tensor(profile, field):
    """Oracle: Gamma_m d = C_me (gamma(r + C_em d) - gamma(r - C_em d)) / 2, central differences of the vector."""
    t = np.concatenate([interior_times(profile, 1.0), [3000.0, 7000.0]])
    m = profile.motion(t)
    G_m = ideal_gradients(m, field, mounting="stabilised", C_im=C_IM).G_m
    C_em = np.swapaxes(frames.C_ie(t), 1, 2) @ C_IM
    eps = 1.0  # m
    for j in range(3):
        d_e = eps * C_em[:, :, j]
        diff_e = 0.5 * (field.gravitation(m.r_e + d_e) - field.gravitation(m.r_e - d_e)) / eps
        col_m = np.einsum("nji,nj->ni", C_em, diff_e)
        assert np.abs(G_m[:, :, j] - col_m).max() < 1e-4 * units.EOTVOS
    assert np.abs(np.trace(G_m, axis1=1, axis2=2)).max() < 1e-3 * units.EOTVOS  # Laplace, free air


def test_body_gradiometer_rotation_terms_are_the_rigid_body_relative_acceleration(profile, field):
    """Oracle: a point at d (m axes) accelerates relative to the origin by d^2/dt^2 (C_im(t)) d in ECI;
    the rotation terms are -(Omega_dot + Omega Omega) = -C_mi d^2 C_im / dt^2."""
    t = interior_times(profile, margin_s=0.5)
    m = profile.motion(t)
    G_m = ideal_gradients(m, field, mounting="body", C_bm=C_BM).G_m
    C_em = m.C_eb @ C_BM
    Gamma_m = np.swapaxes(C_em, 1, 2) @ field.gradient(m.r_e) @ C_em

    def C_im(s):
        return frames.C_ie(s) @ profile.motion(s).C_eb @ C_BM

    C_ddot = fd(C_im, t, 0.05, FD2, 2)
    rotation_m = -np.swapaxes(C_im(t), 1, 2) @ C_ddot
    # 0.05 E against rotation terms up to 2e8 E in the roll transitions (the stencil's rounding limit)
    assert np.abs(G_m - Gamma_m - rotation_m).max() < 0.05 * units.EOTVOS
    assert np.abs(rotation_m).max() > 1e8 * units.EOTVOS


def test_stationary_body_gradiometer_senses_the_gravity_tensor(field):
    """At rest the body unit senses Gamma - Omega_ie^2: trace 2 omega^2 = 10.6 E in free air."""
    p = build_profile(Start(45.0 * D, 8.0 * D, 1000.0, 0.4, 0.0), [Level(10.0)])
    m = p.motion(np.array([0.0, 10.0]))
    G_m = ideal_gradients(m, field, mounting="body", C_bm=C_BM).G_m
    assert np.abs(np.trace(G_m, axis1=1, axis2=2) - 2.0 * W_IE**2).max() < 1e-4 * units.EOTVOS
    W2 = frames.skew(earth.OMEGA_IE_E) @ frames.skew(earth.OMEGA_IE_E)
    C_em = m.C_eb @ C_BM
    expected = np.swapaxes(C_em, 1, 2) @ (field.gradient(m.r_e) - W2) @ C_em
    assert np.abs(G_m - expected).max() < 1e-6 * units.EOTVOS
    assert np.abs(G_m - np.swapaxes(G_m, 1, 2)).max() < 1e-6 * units.EOTVOS  # no Omega_dot at rest


def test_ideal_baro_is_the_geodetic_height(profile):
    t = np.linspace(0.0, profile.duration_s + 20.0, 500)
    baro = ideal_baro(profile.motion(t))
    h = profile.geodetic(t)[2]
    assert np.abs(baro.h_m - h).max() < 1e-7  # m
    assert np.ptp(h) > 300.0  # the climb shows


def test_gradiometer_and_imu_validation(profile, field):
    m = profile.motion(np.array([0.0, 1.0]))
    with pytest.raises(ConfigError, match="mounting: expected"):
        ideal_gradients(m, field, mounting="gimballed")
    with pytest.raises(ConfigError, match="C_bm: expected"):
        ideal_gradients(m, field, C_bm=2.0 * np.eye(3))
    with pytest.raises(ConfigError, match="C_im: expected"):
        ideal_gradients(m, field, mounting="stabilised", C_im=np.diag([1.0, 1.0, -1.0]))

    class Broken:
        def gravitation(self, r_e):
            return np.zeros((r_e.shape[0] + 1, 3))

        def gradient(self, r_e):
            return np.full((r_e.shape[0], 3, 3), np.nan)

    with pytest.raises(DataError, match="field.gravitation: expected shape"):
        ideal_imu(m, Broken())
    with pytest.raises(DataError, match="field.gradient: expected finite"):
        ideal_gradients(m, Broken())
