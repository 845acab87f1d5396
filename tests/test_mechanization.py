"""Strapdown mechanization: noise-free INS against exact truth, and the INS error dynamics.

Oracles: the exact kinematics of :mod:`aidnav.truth` (the INS must reproduce them from ideal
IMU data); the closed-form free-inertial error modes (Schuler period ``2 pi sqrt(R/g)``,
vertical e-folding time ``sqrt(R/2g)``); and the true field along the INS path for the
gradiometer-integrated gravitation.
"""

from __future__ import annotations

import numpy as np
import pytest

from aidnav import earth, frames
from aidnav.errors import ConfigError, DataError
from aidnav.gravity import NormalField, PointMasses
from aidnav.ins import _kernel
from aidnav.ins import FieldGravity, GradiometerGravity, Strapdown, make_gravity_source, mechanize
from aidnav.records import GradiometerSamples, ImuSamples, Trajectory
from aidnav.sensors.ideal import ideal_gradients, ideal_imu
from aidnav.truth import Climb, Level, Start, Turn, build_profile
from aidnav.units import DEG, MGAL

NORMAL = NormalField()
OMEGA = earth.OMEGA_IE_E


def first_record(tr: Trajectory, k: int = 0) -> Trajectory:
    return Trajectory(tr.t_s[k : k + 1], tr.r_e[k : k + 1], tr.v_e[k : k + 1], tr.C_eb[k : k + 1])


def stationary(lat_rad, lon_rad, h_m, duration_s, rate_hz, field=NORMAL):
    """Ideal IMU and truth of a vehicle at rest on the rotating Earth (body = NED axes).

    ``f_b = C_be (Omega Omega r - gamma(r))``, ``omega_ib_b = C_be omega_ie_e``.
    """
    r_e = frames.geodetic_to_ecef(lat_rad, lon_rad, h_m)[0]
    C_eb = frames.C_en(lat_rad, lon_rad)[0]
    t = np.arange(int(round(duration_s * rate_hz)) + 1) / rate_hz
    f_b = C_eb.T @ (np.cross(OMEGA, np.cross(OMEGA, r_e)) - field.gravitation(r_e[None])[0])
    imu = ImuSamples(t, np.tile(f_b, (len(t), 1)), np.tile(C_eb.T @ OMEGA, (len(t), 1)))
    initial = Trajectory(t[:1], r_e[None], np.zeros((1, 3)), C_eb[None])
    return imu, initial


def ned_error(nav: Trajectory, r_true_e: np.ndarray) -> np.ndarray:
    """Position error in the local NED axes of the true position [m], (n, 3)."""
    lat, lon, _ = frames.ecef_to_geodetic(r_true_e)
    return np.einsum("nji,nj->ni", frames.C_en(lat, lon), nav.r_e - r_true_e)


# ------------------------------------------------------------------ kernel pieces


@pytest.mark.parametrize("angle", [1e-9, 1e-5, 9e-5, 2e-4, 0.5, 3.0])
def test_rodrigues_increment_matches_scipy_on_both_branches(angle):
    phi = angle * np.array([0.48, -0.6, 0.64])
    D = np.empty((3, 3))
    _kernel._rotvec_delta_into(phi, D)
    np.testing.assert_allclose(np.eye(3) + D, frames.rotvec_to_dcm(phi)[0], rtol=0, atol=1e-15)


def test_rotation_vector_of_a_quadratic_rate_matches_the_attitude_ode():
    # dC/dt = C [omega(tau) x] for omega = a + b tau + c tau^2, integrated by 20000 midpoint
    # exponentials (error ~1e-17 rad); the closed-form coning integral leaves only third-order terms.
    a, b, c = np.array([0.5, -0.3, 0.2]), np.array([-1.0, 2.0, 0.5]), np.array([3.0, -2.0, 4.0])
    T = 0.02
    tau = (np.arange(20000) + 0.5) * T / 20000
    C = np.eye(3)
    for R in frames.rotvec_to_dcm((a + np.outer(tau, b) + np.outer(tau**2, c)) * T / 20000):
        C = C @ R
    phi, tmp, tmp2 = np.empty(3), np.empty(3), np.empty(3)
    _kernel._rotvec_into(a, b, c, T, tmp, tmp2, phi)
    err = np.linalg.norm(frames.dcm_to_rotvec(frames.rotvec_to_dcm(phi)[0].T @ C))
    alpha = T * (a + T * b / 2 + T**2 * c / 3)
    err_without_coning = np.linalg.norm(frames.dcm_to_rotvec(frames.rotvec_to_dcm(alpha)[0].T @ C))
    assert err_without_coning > 1e-7  # |a x b| T^3 / 12
    assert err < 1e-10  # ~ |omega|^2 |d omega/dt| T^4 / 12


# ------------------------------------------------------------------ stationary and error modes


def test_stationary_vehicle_stays_put():
    imu, initial = stationary(48.08 * DEG, 11.64 * DEG, 3000.0, 1800.0, 100.0)
    nav = mechanize(imu, initial, FieldGravity(NORMAL))
    assert np.abs(nav.r_e - initial.r_e).max() < 1e-4  # m, after 30 min at 100 Hz
    assert np.abs(nav.v_e).max() < 1e-6  # m/s
    assert np.abs(nav.C_eb - initial.C_eb).max() < 1e-12


def zero_crossings(t, x):
    """Times where ``x`` changes sign, by linear interpolation."""
    k = np.nonzero(np.sign(x[1:]) != np.sign(x[:-1]))[0]
    return t[k] - x[k] * (t[k + 1] - t[k]) / (x[k + 1] - x[k])


def test_initial_velocity_error_oscillates_with_the_schuler_period():
    # At the equator the Earth rate is along north: a north velocity error excites the pure
    # Schuler mode (no Foucault coupling), dN = dv / w_s sin(w_s t), w_s^2 = g / R.
    lat, lon, h = 0.0, 0.3, 0.0
    imu, initial = stationary(lat, lon, h, 8000.0, 10.0)
    dv_n = np.array([0.1, 0.0, 0.0])
    C_en = frames.C_en(lat, lon)[0]
    start = Trajectory(initial.t_s, initial.r_e, (C_en @ dv_n)[None], initial.C_eb)
    nav = mechanize(imu, start, FieldGravity(NORMAL))
    north = ned_error(nav, np.broadcast_to(initial.r_e, nav.r_e.shape))[:, 0]
    crossings = zero_crossings(imu.t_s[1:], north[1:])
    assert len(crossings) >= 3
    period_s = 2.0 * np.mean(np.diff(crossings))
    R = np.linalg.norm(initial.r_e[0])
    g = np.linalg.norm(frames.C_en(lat, lon)[0].T @ (NORMAL.gravitation(initial.r_e)[0] - np.cross(OMEGA, np.cross(OMEGA, initial.r_e[0]))))
    expected_s = 2.0 * np.pi * np.sqrt(R / g)
    assert abs(period_s / expected_s - 1.0) < 0.01
    assert abs(period_s / (84.4 * 60.0) - 1.0) < 0.01
    amplitude = np.abs(north).max()
    assert abs(amplitude / (0.1 * expected_s / (2 * np.pi)) - 1.0) < 0.02


def test_initial_height_error_grows_with_the_vertical_time_constant():
    # dh'' = (2 g / R) dh: dh(t) = dh0 cosh(t / tau), tau = sqrt(R / 2 g) about 570 s.
    lat, lon, h = 45.0 * DEG, 7.0 * DEG, 1000.0
    imu, initial = stationary(lat, lon, h, 1800.0, 10.0)
    up = -frames.C_en(lat, lon)[0][:, 2]
    start = Trajectory(initial.t_s, initial.r_e + 1.0 * up, initial.v_e, initial.C_eb)
    nav = mechanize(imu, start, FieldGravity(NORMAL))
    dh = (nav.r_e - initial.r_e) @ up
    growth = np.arccosh(np.maximum(dh, 1.0))
    tau_s = 1.0 / np.linalg.lstsq(imu.t_s[:, None], growth, rcond=None)[0][0]
    M, N = earth.radii_of_curvature(lat)
    R = np.sqrt(M * N) + h
    g = np.linalg.norm(NORMAL.gravitation(initial.r_e)[0] - np.cross(OMEGA, np.cross(OMEGA, initial.r_e[0])))
    expected_s = np.sqrt(R / (2.0 * g))
    assert abs(tau_s / expected_s - 1.0) < 0.02
    assert 560.0 < tau_s < 580.0


# ------------------------------------------------------------------ cruise against truth

CRUISE_START = Start(lat_rad=48.08 * DEG, lon_rad=11.64 * DEG, h_m=3000.0, heading_rad=90.0 * DEG, speed_mps=250.0)
CRUISE_10MIN = (
    Level(60.0),
    Turn(heading_change_rad=120.0 * DEG, bank_rad=25.0 * DEG),
    Climb(duration_s=120.0, rate_mps=5.0),
    Turn(heading_change_rad=-90.0 * DEG, bank_rad=30.0 * DEG),
    Level(120.0),
)
CRUISE_1H = (
    Level(300.0),
    Turn(heading_change_rad=180.0 * DEG, bank_rad=25.0 * DEG),
    Climb(duration_s=300.0, rate_mps=5.0),
    Level(600.0),
    Turn(heading_change_rad=-90.0 * DEG, bank_rad=30.0 * DEG),
    Climb(duration_s=200.0, rate_mps=-5.0),
    Level(600.0),
    Turn(heading_change_rad=270.0 * DEG, bank_rad=20.0 * DEG),
    Level(3600.0),
)


def cruise(segments, duration_s, rate_hz, field):
    t = np.arange(int(round(duration_s * rate_hz)) + 1) / rate_hz
    motion = build_profile(CRUISE_START, segments).motion(t)
    return motion, ideal_imu(motion, field)


def test_noise_free_ins_reproduces_a_10_minute_manoeuvring_cruise():
    motion, imu = cruise(CRUISE_10MIN, 600.0, 100.0, NORMAL)
    result = Strapdown(imu, FieldGravity(NORMAL)).run(first_record(motion))
    err = np.linalg.norm(result.trajectory.r_e - motion.r_e, axis=1)
    assert err.max() < 0.1  # m
    assert np.linalg.norm(result.trajectory.v_e - motion.v_e, axis=1).max() < 1e-3  # m/s
    dC = np.einsum("nji,njk->nik", motion.C_eb, result.trajectory.C_eb)  # C_be^true C_eb^ins
    assert np.abs(frames.dcm_to_rotvec(dC)).max() < 1e-7  # rad
    # by-products: f_e = C_eb f_b and the gravitation at the INS position
    np.testing.assert_allclose(result.f_e, np.einsum("nij,nj->ni", result.trajectory.C_eb, imu.f_b), atol=1e-12)
    np.testing.assert_allclose(result.gamma_e, NORMAL.gravitation(result.trajectory.r_e), atol=1e-9)


def test_irregular_sample_times_keep_the_accuracy():
    # sampling-clock jitter of +-2 ms on a 10 ms step: the quadratic signal model uses the true instants
    t = np.arange(60001) / 100.0
    t[1:] += np.random.default_rng(7).uniform(-2e-3, 2e-3, len(t) - 1)
    motion = build_profile(CRUISE_START, CRUISE_10MIN).motion(t)
    nav = mechanize(ideal_imu(motion, NORMAL), first_record(motion), FieldGravity(NORMAL))
    assert np.linalg.norm(nav.r_e - motion.r_e, axis=1).max() < 0.01  # m


def test_noise_free_ins_reproduces_a_1_hour_cruise_horizontally():
    motion, imu = cruise(CRUISE_1H, 3600.0, 100.0, NORMAL)
    nav = mechanize(imu, first_record(motion), FieldGravity(NORMAL))
    ned = ned_error(nav, motion.r_e)
    assert np.linalg.norm(ned[:, :2], axis=1).max() < 0.5  # m


def test_chunked_propagation_equals_the_whole_record_run():
    motion, imu = cruise(CRUISE_10MIN, 120.0, 100.0, NORMAL)
    sd = Strapdown(imu, FieldGravity(NORMAL))
    whole = sd.run(first_record(motion)).trajectory
    state = sd.initial_state(first_record(motion))
    parts = [sd.propagate(state, k).trajectory.r_e for k in (1, 2, 777, 5000, len(imu) - 1)]
    np.testing.assert_array_equal(np.concatenate(parts), whole.r_e[1:])
    assert state.k == len(imu) - 1 and state.t_s == imu.t_s[-1]


def test_compensated_samples_replace_the_record_between_chunks():
    # an estimator removes a known accelerometer bias chunk by chunk: the clean solution results
    motion, imu = cruise(CRUISE_10MIN, 60.0, 100.0, NORMAL)
    bias_b = np.array([1e-3, -2e-3, 5e-3])  # m/s^2
    biased = ImuSamples(imu.t_s, imu.f_b + bias_b, imu.omega_ib_b)
    clean = Strapdown(imu, FieldGravity(NORMAL)).run(first_record(motion)).trajectory
    sd = Strapdown(biased, FieldGravity(NORMAL))
    state = sd.initial_state(first_record(motion))
    state.f_b = state.f_b - bias_b
    state.f_b_km1 = state.f_b_km1 - bias_b
    ends = [*range(997, len(imu) - 1, 997), len(imu) - 1]
    r_e = []
    for k in ends:
        r_e.append(sd.propagate(state, k, f_b=biased.f_b[state.k + 1 : k + 1] - bias_b).trajectory.r_e)
    np.testing.assert_allclose(np.concatenate(r_e), clean.r_e[1:], rtol=0, atol=1e-6)
    uncorrected = Strapdown(biased, FieldGravity(NORMAL)).run(first_record(motion)).trajectory
    assert np.linalg.norm(uncorrected.r_e[-1] - clean.r_e[-1]) > 1.0  # ~ 0.5 b t^2 = 9.8 m


# ------------------------------------------------------------------ gradiometer gravity


def anomalous_field():
    """Normal field plus four point masses 5 km below the ellipsoid under the 10-minute track.

    3e14 kg at 8 km gives ``G m / d^2`` = 31 mGal.
    """
    lat, lon, _ = build_profile(CRUISE_START, CRUISE_10MIN).geodetic(np.array([40.0, 130.0, 250.0, 450.0]))
    return NORMAL + PointMasses(lat, lon, np.full(4, -5000.0), np.array([3e14, -2e14, 2.5e14, 3e14]))


@pytest.fixture(scope="module")
def anomaly_run():
    field = anomalous_field()
    motion, imu = cruise(CRUISE_10MIN, 600.0, 100.0, field)
    t_g = imu.t_s[::10]  # 10 Hz gradiometer
    m_g = build_profile(CRUISE_START, CRUISE_10MIN).motion(t_g)
    return field, motion, imu, m_g


def test_the_anomaly_is_tens_of_mgal_along_the_track(anomaly_run):
    field, motion, _, _ = anomaly_run
    dg = np.linalg.norm(field.gravitation(motion.r_e) - NORMAL.gravitation(motion.r_e), axis=1)
    assert 20 * MGAL < dg.max() < 100 * MGAL


@pytest.mark.parametrize("mounting", ["stabilised", "body"])
def test_gradiometer_gravity_tracks_the_true_field(anomaly_run, mounting):
    field, motion, imu, m_g = anomaly_run
    C_bm = frames.rotvec_to_dcm([0.1, -0.2, 0.3])[0]
    C_im = frames.rotvec_to_dcm([-0.3, 0.2, 0.7])[0]
    grads = ideal_gradients(m_g, field, mounting, C_bm, C_im)
    initial = first_record(motion)
    gamma0 = field.gravitation(initial.r_e)[0]
    runs = {
        "truth": Strapdown(imu, FieldGravity(field)).run(initial),
        "normal": Strapdown(imu, FieldGravity(NORMAL)).run(initial),
        "gradiometer": Strapdown(imu, GradiometerGravity(grads, gamma0)).run(initial),
        "first-order": Strapdown(imu, GradiometerGravity(grads, gamma0, rule="first-order")).run(initial),
    }
    err = {k: np.linalg.norm(p.trajectory.r_e - motion.r_e, axis=1).max() for k, p in runs.items()}
    dgamma = {  # gravitation used against the true field along the INS's own path
        k: np.linalg.norm(p.gamma_e - field.gravitation(p.trajectory.r_e), axis=1).max() for k, p in runs.items()
    }
    assert dgamma["normal"] > 20 * MGAL  # the anomaly, unmodelled
    assert dgamma["gradiometer"] < 0.01 * MGAL  # trapezoid rule on 10 Hz ideal gradients
    assert dgamma["first-order"] > 10.0 * dgamma["gradiometer"]  # the report's rule is biased
    # ~30 mGal over ~100 s leaves metres after 10 min; ideal gradients leave the truth run's error
    assert err["normal"] > 1.0
    assert err["truth"] < 0.01 and err["gradiometer"] < 0.01


# ------------------------------------------------------------------ bad input


def test_bad_input_is_rejected_naming_the_field():
    imu, initial = stationary(0.5, 0.5, 0.0, 1.0, 100.0)
    gap = np.delete(np.arange(len(imu)), 50)
    gappy = ImuSamples(imu.t_s[gap], imu.f_b[gap], imu.omega_ib_b[gap])
    with pytest.raises(DataError, match=r"imu\.t_s: expected steps <= 1\.5 x nominal 0\.01 s, got a 0\.02 s gap"):
        mechanize(gappy, initial, FieldGravity(NORMAL))
    late = Trajectory(initial.t_s + 0.01, initial.r_e, initial.v_e, initial.C_eb)
    with pytest.raises(DataError, match=r"initial\.t_s: expected \[0\.0\] \(imu\.t_s\[0\]\), got \[0\.01\]"):
        mechanize(imu, late, FieldGravity(NORMAL))
    two = Trajectory(imu.t_s[:2], np.repeat(initial.r_e, 2, 0), np.zeros((2, 3)), np.repeat(initial.C_eb, 2, 0))
    with pytest.raises(DataError, match=r"initial: expected 1 record, got 2"):
        mechanize(imu, two, FieldGravity(NORMAL))
    skewed = Trajectory(initial.t_s, initial.r_e, initial.v_e, 1.01 * initial.C_eb)
    with pytest.raises(DataError, match=r"initial\.C_eb: expected a rotation matrix"):
        mechanize(imu, skewed, FieldGravity(NORMAL))
    with pytest.raises(ConfigError, match=r"gravity\.kind: expected 'truth', 'normal' or 'gradiometer', got 'moon'"):
        make_gravity_source("moon")
    grads = GradiometerSamples(imu.t_s[:50], np.zeros((50, 3, 3)), mounting="stabilised")
    with pytest.raises(DataError, match=r"GradiometerGravity\.samples\.t_s: expected to span the IMU record \[0\.0, 1\.0\] s to within one sample interval \(0\.01 s\), got \[0\.0, 0\.49\] s"):
        mechanize(imu, initial, GradiometerGravity(grads, np.zeros(3)))
    # a record one sample short of the IMU's end (a sampling clock dropped it) is extrapolated
    short = GradiometerSamples(imu.t_s[:-1], np.zeros((len(imu) - 1, 3, 3)), mounting="stabilised")
    assert len(mechanize(imu, initial, GradiometerGravity(short, np.zeros(3)))) == len(imu)
    with pytest.raises(ConfigError, match=r"GradiometerGravity\.rule: expected one of \['first-order', 'trapezoid'\], got 'simpson'"):
        GradiometerGravity(grads, np.zeros(3), rule="simpson")
    with pytest.raises(DataError, match=r"GradiometerGravity\.gamma0_e: expected a finite \(3,\) vector"):
        GradiometerGravity(grads, np.zeros(2))
    sd = Strapdown(imu, FieldGravity(NORMAL))
    with pytest.raises(DataError, match=r"k_end: expected 0 < k_end < 101, got 101"):
        sd.propagate(sd.initial_state(initial), 101)
