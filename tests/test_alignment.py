"""Coarse alignment and IMU-GNSS time offset on synthetic land-vehicle data with known answers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aidnav import earth, frames
from aidnav.errors import ConfigError, DataError
from aidnav.ins.alignment import (
    coarse_alignment,
    detect_static_window,
    estimate_time_offset,
    gnss_velocity,
    level,
)
from aidnav.records import GnssVelocity, ImuSamples, PositionFixes
from aidnav.units import DEG

DRIVE_SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "real-drive.toml"

LAT, LON, H = 40.1 * DEG, -105.15 * DEG, 1600.0
G = 9.7990  # plumb-line gravity magnitude at the site (only its size enters the levelling check)


def _car(roll, pitch, heading0, *, t_static=20.0, t_move=20.0, yaw_rate=3.0 * DEG, accel=0.8, sigma_f=0.02, sigma_w=0.002,
         gyro_bias=(0.001, -0.002, 0.003), sigma_v=0.02, rng):
    """Static, then accelerating from rest in a constant-rate turn; the body forward axis along the velocity.

    Returns IMU samples (100 Hz), fixes and velocities (4 Hz) and the true heading at the end of the static span.
    """
    t = np.arange(0.0, t_static + t_move, 0.01)
    tm = np.clip(t - t_static, 0.0, None)
    psi = heading0 + yaw_rate * tm
    speed = accel * tm
    n = len(t)
    C_lev = frames.C_nb_from_euler(roll, pitch, 0.0)[0]
    C_nb = frames.C_nb_from_euler(np.zeros(n), np.zeros(n), psi) @ C_lev
    moving = tm > 0
    a_n = np.zeros((n, 3))
    a_n[:, 0] = accel * np.cos(psi) * moving - speed * yaw_rate * np.sin(psi)
    a_n[:, 1] = accel * np.sin(psi) * moving + speed * yaw_rate * np.cos(psi)
    g_n = np.array([0.0, 0.0, G])
    w_ie_n = earth.OMEGA_IE_RAD_PER_S * np.array([np.cos(LAT), 0.0, -np.sin(LAT)])
    w_nb_n = np.column_stack([np.zeros(n), np.zeros(n), yaw_rate * moving])
    f_b = np.einsum("nji,nj->ni", C_nb, a_n - g_n) + sigma_f * rng.standard_normal((n, 3))
    w_b = np.einsum("nji,nj->ni", C_nb, w_nb_n + w_ie_n) + np.asarray(gyro_bias) + sigma_w * rng.standard_normal((n, 3))
    imu = ImuSamples(t, f_b, w_b)
    # position by integrating the velocity (exact for this motion to the step's second order), 4 Hz
    v_n = np.column_stack([speed * np.cos(psi), speed * np.sin(psi), np.zeros(n)])
    p_n = np.vstack([np.zeros((1, 3)), np.cumsum(0.5 * (v_n[1:] + v_n[:-1]) * 0.01, axis=0)])
    k = np.arange(0, n, 25)
    C_en = frames.C_en(LAT, LON)[0]
    r_e = frames.geodetic_to_ecef(LAT, LON, H)[0] + p_n[k] @ C_en.T
    fixes = PositionFixes(t[k], r_e, np.full((len(k), 3), 0.01))
    vel = GnssVelocity(t[k], v_n[k] + sigma_v * rng.standard_normal((len(k), 3)), np.full((len(k), 3), sigma_v))
    return imu, fixes, vel, float(heading0), C_nb


def test_level_inverts_the_specific_force_of_a_body_at_rest():
    for roll, pitch in [(0.0, 0.0), (10 * DEG, -5 * DEG), (-30 * DEG, 20 * DEG), (170 * DEG, 3 * DEG)]:
        C_nb = frames.C_nb_from_euler(roll, pitch, 1.234)[0]
        f_b = C_nb.T @ np.array([0.0, 0.0, -G])
        r, p = level(f_b)
        assert r == pytest.approx(roll, abs=1e-12) and p == pytest.approx(pitch, abs=1e-12)


def test_static_window_is_the_first_long_enough_still_span():
    t = np.arange(0.0, 100.0, 0.25)
    speed = np.where((t > 10) & (t < 13), 0.0, 5.0)  # too short
    speed = np.where((t >= 40) & (t <= 60), 0.01, speed)
    assert detect_static_window(t, speed, min_duration_s=5.0) == (40.0, 60.0)
    with pytest.raises(DataError, match="static window"):
        detect_static_window(t, np.full_like(t, 1.0))


def test_alignment_recovers_roll_pitch_to_the_noise_level_and_heading_from_the_course():
    rng = np.random.default_rng(7)
    roll, pitch, heading0 = 2.0 * DEG, -3.0 * DEG, 40.0 * DEG
    sigma_f = 0.02
    imu, fixes, vel, psi0, C_nb = _car(roll, pitch, heading0, sigma_f=sigma_f, rng=rng)
    al = coarse_alignment(imu, fixes, vel, max_static_speed_mps=0.05, min_static_s=5.0, min_course_speed_mps=3.0, sideslip_sigma_rad=0.0)
    n_static = int(np.sum((imu.t_s >= al.static_window_s[0]) & (imu.t_s <= al.static_window_s[1])))
    sigma_tilt = sigma_f / (G * np.sqrt(n_static))  # white accelerometer noise of the mean, over g
    assert abs(al.roll_rad - roll) < 4 * sigma_tilt
    assert abs(al.pitch_rad - pitch) < 4 * sigma_tilt
    # the reported tilt sigma is the noise of the mean (block estimate: within a factor 2)
    assert 0.5 * sigma_tilt < al.sigma_att_n_rad[0] < 2 * sigma_tilt
    # heading at the start instant against the truth; the course noise is 0.02/(>3 m/s) per epoch
    k0 = int(np.searchsorted(imu.t_s, al.t_start_s))
    r, p, y = frames.euler_from_C_nb(C_nb[k0][None])
    assert abs(np.angle(np.exp(1j * (al.heading_rad - y[0])))) < max(3 * al.sigma_att_n_rad[2], 0.05 * DEG)
    assert al.sigma_att_n_rad[2] < 0.3 * DEG
    # the initial attitude matrix carries those angles, the position is the fix at the start
    lat, lon, _ = frames.ecef_to_geodetic(al.initial.r_e)
    C_nb_hat = frames.C_en(lat, lon)[0].T @ al.initial.C_eb[0]
    assert np.allclose(np.array(frames.euler_from_C_nb(C_nb_hat[None])).ravel(), [al.roll_rad, al.pitch_rad, al.heading_rad], atol=1e-9)
    assert np.linalg.norm(al.initial.r_e[0] - fixes.r_e[0]) < 0.01
    # the static gyro mean is bias plus Earth rate
    w_ie_b = C_nb[0].T @ (earth.OMEGA_IE_RAD_PER_S * np.array([np.cos(LAT), 0.0, -np.sin(LAT)]))
    assert np.allclose(al.gyro_static_mean_b_radps, np.array([0.001, -0.002, 0.003]) + w_ie_b, atol=4 * 0.002 / np.sqrt(n_static))
    # P_nav is the NED sigmas rotated to ECEF: its trace is rotation invariant
    assert np.trace(al.P_nav[6:9, 6:9]) == pytest.approx(np.sum(al.sigma_att_n_rad**2), rel=1e-12)


def test_alignment_lever_arm_moves_the_start_position_from_the_antenna():
    rng = np.random.default_rng(8)
    imu, fixes, vel, _, _ = _car(0.0, 0.0, 90.0 * DEG, rng=rng)
    lever = np.array([0.5, -0.2, -1.0])
    a0 = coarse_alignment(imu, fixes, vel)
    a1 = coarse_alignment(imu, fixes, vel, lever_arm_b_m=lever)
    assert np.allclose(a0.initial.r_e[0] - a1.initial.r_e[0], a0.initial.C_eb[0] @ lever, atol=1e-9)


def test_alignment_without_motion_after_the_static_window_is_an_error():
    rng = np.random.default_rng(9)
    imu, fixes, vel, _, _ = _car(0.0, 0.0, 0.0, t_move=1.0, rng=rng)
    with pytest.raises(DataError, match="epochs above"):
        coarse_alignment(imu, fixes, vel)


def test_gnss_velocity_by_differencing_positions():
    rng = np.random.default_rng(10)
    _, fixes, vel, _, _ = _car(0.0, 0.0, 30.0 * DEG, sigma_v=0.0, rng=rng)
    v = gnss_velocity(fixes)
    # away from the start of the motion (a kink in the velocity) and the ends, the central
    # difference of this smooth turn at 4 Hz errs by (d^2 v / dt^2) dt^2 / 6, a few mm/s
    smooth = (fixes.t_s > 20.5) & (fixes.t_s < fixes.t_s[-1] - 0.1)
    assert np.abs(v.v_n_mps[smooth] - vel.v_n_mps[smooth]).max() < 0.005
    assert np.all(v.sigma_v_n_mps[smooth] == pytest.approx(np.sqrt(2) * 0.01 / 0.5))


def _turning_drive(offset_s, rng, duration=300.0):
    """A car at 10 m/s weaving with a known heading; IMU tagged ``t_true - offset_s``."""
    t = np.arange(0.0, duration, 0.01)
    amp = np.array([0.6, 0.3, 0.2])
    freq = 2 * np.pi * np.array([1 / 23.0, 1 / 7.3, 1 / 3.1])
    psi = (amp[:, None] * np.sin(freq[:, None] * t)).sum(axis=0)
    psi_dot = (amp[:, None] * freq[:, None] * np.cos(freq[:, None] * t)).sum(axis=0)
    n = len(t)
    w_b = np.column_stack([0.002 * rng.standard_normal(n), 0.002 * rng.standard_normal(n), psi_dot + 0.003 + 0.01 * rng.standard_normal(n)])
    f_b = np.column_stack([0.05 * rng.standard_normal(n), 0.05 * rng.standard_normal(n), -G + 0.05 * rng.standard_normal(n)])
    imu = ImuSamples(t - offset_s, f_b, w_b)
    k = np.arange(100, n - 100, 25)
    v = np.column_stack([10 * np.cos(psi[k]), 10 * np.sin(psi[k]), np.zeros(len(k))]) + 0.03 * rng.standard_normal((len(k), 3))
    return imu, GnssVelocity(t[k], v, np.full((len(k), 3), 0.03))


@pytest.mark.parametrize("offset", [-0.137, 0.0, 0.081])
def test_time_offset_recovers_a_known_offset(offset):
    rng = np.random.default_rng(11)
    imu, vel = _turning_drive(offset, rng)
    est = estimate_time_offset(imu, vel)
    assert est.sigma_s < 0.01
    assert abs(est.offset_s - offset) < 4 * est.sigma_s + 1e-3
    assert est.scale == pytest.approx(1.0, abs=0.02)
    assert est.rate_bias_radps == pytest.approx(-0.003, abs=5e-4)  # course rate minus gyro rate: minus the gyro bias


def test_time_offset_sigma_is_calibrated():
    """Over independent noise draws the reported sigma is not optimistic and not grossly pessimistic."""
    z = []
    for seed in range(12):
        imu, vel = _turning_drive(-0.05, np.random.default_rng(100 + seed), duration=120.0)
        est = estimate_time_offset(imu, vel)
        z.append((est.offset_s + 0.05) / est.sigma_s)
    rms = float(np.sqrt(np.mean(np.square(z))))
    # 12 draws of unit normals give an rms in [0.6, 1.4] with > 99 % probability; the sandwich
    # sigma is somewhat conservative (rms about 0.6), never optimistic
    assert 0.4 < rms < 1.4


def test_time_offset_outside_the_search_interval_is_an_error():
    imu, vel = _turning_drive(0.4, np.random.default_rng(12))
    with pytest.raises(DataError, match="edge"):
        estimate_time_offset(imu, vel, search_s=(-0.2, 0.2))


# ----------------------------------------------------------------------------- in motion, given attitude, reference


@pytest.fixture(scope="module")
def drive_ekf_attitude():
    """Roll, pitch, heading of the EKF started from the static alignment of the real drive (the comparison for motion alignments)."""
    import dataclasses

    from aidnav.estimation.ekf import run_ekf, settings_from_config
    from aidnav.ins import make_gravity_source
    from aidnav.io.recorded import initial_covariance
    from aidnav.pipeline import load_recorded
    from aidnav.io.scenario import load_scenario

    cfg = load_scenario(DRIVE_SCENARIO, ["scenario.duration_s=80"])
    d = load_recorded(cfg)
    s = settings_from_config(cfg.estimators["ekf"], cfg.sensors, baro=False)
    s = dataclasses.replace(s, initial_covariance=initial_covariance(s.initial_covariance, d.P_nav), fix_lever_arm_b_m=d.fix_lever_arm_b_m)
    tr = run_ekf(d.imu, d.initial, make_gravity_source("normal"), s, fixes=d.fixes).trajectory

    def at(t):
        k = int(np.argmin(np.abs(tr.t_s - t)))
        lat, lon, _ = frames.ecef_to_geodetic(tr.r_e[k : k + 1])
        C_nb = frames.C_en(lat, lon)[0].T @ tr.C_eb[k]
        return np.array([np.arctan2(C_nb[2, 1], C_nb[2, 2]), -np.arcsin(C_nb[2, 0]), np.arctan2(C_nb[1, 0], C_nb[0, 0])])

    return at


@pytest.mark.parametrize("start_s, speed", [(45.0, None), (45.0, 1.0), (60.0, None)])
def test_a_record_that_never_stops_aligns_in_motion(drive_ekf_attitude, start_s, speed):
    """Cut before the car's next stop, the drive has no static window: the alignment in motion
    (GNSS velocity increments against the integrated specific force, forward axis along the
    velocity) agrees with the EKF's attitude there within its sigmas."""
    from aidnav.pipeline import load_recorded
    from aidnav.io.scenario import load_scenario

    over = [f"data.imu.start_s={start_s}", "data.imu.end_s=140"] + ([f"data.alignment.min_course_speed_mps={speed}"] if speed else [])
    a = load_recorded(load_scenario(DRIVE_SCENARIO, over)).alignment
    assert a.static_window_s is None
    est = np.array([a.roll_rad, a.pitch_rad, a.heading_rad])
    diff = np.angle(np.exp(1j * (est - drive_ekf_attitude(a.t_start_s))))
    # the tilt sigma is the accelerometer bias over g (20 mg: 1.15 deg); the EKF's own is below 0.3 deg there
    assert np.all(np.abs(diff) < 3.0 * np.hypot(a.sigma_att_n_rad, 0.3 * DEG)), (np.degrees(diff), np.degrees(a.sigma_att_n_rad))


def test_the_course_speed_threshold_follows_the_velocity_sigma():
    from aidnav.ins.alignment import AUTO_COURSE_SIGMA_RAD, course_speed_threshold
    from aidnav.records import GnssVelocity

    sig = np.full((50, 3), 0.02)
    v = GnssVelocity(np.arange(50.0), np.zeros((50, 3)), sig)
    assert course_speed_threshold(v) == pytest.approx(np.hypot(0.02, 0.02) / AUTO_COURSE_SIGMA_RAD)  # 0.57 m/s: walking
    assert course_speed_threshold(GnssVelocity(v.t_s, v.v_n_mps, sig / 100), 0.05) == 0.1  # floor: twice the static speed


def test_a_given_attitude_starts_at_the_first_sample_inside_the_fixes():
    from aidnav.pipeline import load_recorded
    from aidnav.io.scenario import load_scenario

    d = load_recorded(load_scenario(DRIVE_SCENARIO, ['data.initial.source="attitude"', "data.initial.rpy_deg=[1.0, -2.0, 30.0]"]))
    assert d.initial.t_s[0] == d.imu.t_s[0] >= d.fixes.t_s[0]
    lat, lon, _ = frames.ecef_to_geodetic(d.initial.r_e)
    C_nb = frames.C_en(lat, lon)[0].T @ d.initial.C_eb[0]
    np.testing.assert_allclose(C_nb, frames.C_nb_from_euler(1.0 * DEG, -2.0 * DEG, 30.0 * DEG)[0], atol=1e-7)  # NED at the antenna, 5 cm away
    np.testing.assert_allclose(d.alignment.sigma_att_n_rad, np.array([1.0, 1.0, 5.0]) * DEG)
    with pytest.raises(ConfigError, match="initial.rpy_deg"):
        load_scenario(DRIVE_SCENARIO, ['data.initial.source="attitude"'])


def test_the_reference_state_is_interpolated_to_any_epoch(tmp_path):
    """A truth file whose epochs miss the first IMU sample (by 2e-7 s or by half a step) gives
    the state there: Hermite position and velocity, slerped attitude of a constant turn."""
    from types import SimpleNamespace

    from aidnav.io.export import write_sensor_csv
    from aidnav.io.recorded import _reference_state, _reference_track
    from aidnav.records import ImuSamples, Trajectory

    t = 1.7e9 + np.arange(0.0, 10.0, 0.1)
    w = 0.1  # rad/s about the ECEF z axis, 20 m/s along a circle
    r = np.column_stack([200.0 * np.cos(w * (t - t[0])) + 6.4e6, 200.0 * np.sin(w * (t - t[0])), np.zeros_like(t)])
    v = np.column_stack([-20.0 * np.sin(w * (t - t[0])), 20.0 * np.cos(w * (t - t[0])), np.zeros_like(t)])
    C = Rotation.from_rotvec(np.outer(w * (t - t[0]), [0.0, 0.0, 1.0])).as_matrix()
    path = write_sensor_csv(tmp_path / "truth.csv", Trajectory(t, r, v, C))
    for t0 in (t[10] + 2e-7, t[10] + 0.05):
        imu = ImuSamples(np.array([t0, t0 + 0.01]), np.zeros((2, 3)), np.zeros((2, 3)))
        s = _reference_state(_reference_track(SimpleNamespace(file=str(path), format="aidnav-csv"), tmp_path), imu)
        dt = t0 - t[0]
        np.testing.assert_allclose(s.r_e[0], [200.0 * np.cos(w * dt) + 6.4e6, 200.0 * np.sin(w * dt), 0.0], atol=2e-4)  # (w dt)^4 term
        np.testing.assert_allclose(s.C_eb[0], Rotation.from_rotvec([0.0, 0.0, w * dt]).as_matrix(), atol=1e-9)
    with pytest.raises(DataError, match=r"data\.reference: expected a track covering the first IMU sample"):
        _reference_state(_reference_track(SimpleNamespace(file=str(path), format="aidnav-csv"), tmp_path), ImuSamples(np.array([t[0] - 1, t[0]]), np.zeros((2, 3)), np.zeros((2, 3))))
