"""Navigation across the north pole: exact truth, free inertial, the EKF, and the pole-safe error frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from aidnav import frames
from aidnav.analysis.consistency import chi2_band, monte_carlo_consistency
from aidnav.analysis.metrics import nav_errors, wander_frames
from aidnav.gravity import NormalField
from aidnav.ins import FieldGravity, mechanize
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_profile_from_config, build_truth, rngs, run_ekf_estimator, simulate_sensors
from aidnav.records import Trajectory
from aidnav.sensors.ideal import ideal_imu

POLAR = Path(__file__).resolve().parents[1] / "scenarios" / "polar.toml"
NORMAL = NormalField()


@pytest.fixture(scope="module")
def polar_motion():
    profile = build_profile_from_config(load_scenario(POLAR).trajectory)
    return profile.motion(np.arange(60001) / 100.0)


def test_the_polar_flight_passes_over_the_pole(polar_motion):
    lat, _, _ = frames.ecef_to_geodetic(polar_motion.r_e)
    assert np.degrees(lat.max()) > 89.9999  # within 12 m of the pole


def test_noise_free_ins_over_the_pole_equals_the_truth(polar_motion):
    m = polar_motion
    nav = mechanize(ideal_imu(m, NORMAL), Trajectory(m.t_s[:1], m.r_e[:1], m.v_e[:1], m.C_eb[:1]), FieldGravity(NORMAL))
    assert np.linalg.norm(nav.r_e - m.r_e, axis=1).max() < 0.1  # m over 10 min (measured 2e-5)
    assert np.linalg.norm(nav.v_e - m.v_e, axis=1).max() < 1e-3  # m/s
    dC = np.einsum("nji,njk->nik", m.C_eb, nav.C_eb)
    assert np.abs(frames.dcm_to_rotvec(dC)).max() < 1e-7  # rad


def test_wander_frame_is_smooth_over_the_pole_and_ned_rotated_elsewhere(polar_motion):
    m = polar_motion.take(np.arange(0, 60001, 10))  # 10 Hz
    C_ew, wander = wander_frames(m.r_e)
    assert np.abs(np.swapaxes(C_ew, 1, 2) @ C_ew - np.eye(3)).max() < 1e-14
    assert np.abs(C_ew[0] - frames.C_en_at(m.r_e[:1])[0]).max() < 1e-14  # north at the start
    # no rotation about the vertical: the frame turns only at the transport rate (~4e-5 rad/s)
    step = frames.dcm_to_rotvec(np.einsum("nji,njk->nik", C_ew[:-1], C_ew[1:]))
    assert np.abs(step).max() < 1e-5  # rad per 0.1 s, across the pole too
    assert np.abs(step[:, 2]).max() < 1e-15  # none about the vertical
    # away from the pole the NED axes are the wander axes turned by the wander angle
    lat, _, _ = frames.ecef_to_geodetic(m.r_e)
    far = np.degrees(lat) < 89.99
    C_en = frames.C_en_at(m.r_e[far])
    C_nw = np.swapaxes(C_en, 1, 2) @ C_ew[far]
    np.testing.assert_allclose(C_nw, frames.C_nb_from_euler(0.0, 0.0, wander[far]), rtol=0, atol=1e-9)


def test_nav_errors_in_the_wander_frame_are_those_in_ned_turned(polar_motion):
    ref = polar_motion.take(np.arange(0, 60001, 100))
    rng = np.random.default_rng(3)
    est = Trajectory(ref.t_s, ref.r_e + rng.normal(0, 5, ref.r_e.shape), ref.v_e + rng.normal(0, 0.1, ref.v_e.shape),
                     frames.rotvec_to_dcm(rng.normal(0, 1e-4, ref.r_e.shape)) @ ref.C_eb)  # fmt: skip
    err = nav_errors(est, ref)
    np.testing.assert_allclose(np.linalg.norm(err.dr_w_m, axis=1), np.linalg.norm(err.dr_n_m, axis=1), rtol=1e-12)
    np.testing.assert_allclose(err.dr_w_m[:, 2], err.dr_n_m[:, 2], atol=1e-9)
    R = frames.C_nb_from_euler(0.0, 0.0, err.wander_rad)
    for n, w in ((err.dr_n_m, err.dr_w_m), (err.dv_n_mps, err.dv_w_mps), (err.psi_n_rad, err.psi_w_rad)):
        np.testing.assert_allclose(n, np.einsum("nij,nj->ni", R, w), rtol=0, atol=1e-9 * np.abs(n).max())


def _polar_ekf(seed: int, start_lat_deg: float, duration_s: float) -> dict:
    cfg = load_scenario(POLAR, [f"scenario.duration_s={duration_s}", f"scenario.seed={seed}", f"trajectory.start.lat_deg={start_lat_deg}"])
    truth = build_truth(cfg)
    arrays, _, _ = run_ekf_estimator(cfg.estimators["ekf"], cfg, truth, simulate_sensors(cfg, truth), rngs(seed)["init"].standard_normal(9))
    return arrays


def test_ekf_across_the_pole_is_consistent_over_four_seeds():
    """From 89.87 deg the flight passes the pole 60 s into a 120 s run (fixes at 0 and 60 s):
    the mean NEES of the 9 navigation states of 4 seeds inside their 99 % band."""
    runs = [_polar_ekf(seed, 89.87, 120.0) for seed in (1, 2, 3, 4)]
    lat, _, _ = frames.ecef_to_geodetic(runs[0]["r_e"])
    assert np.degrees(lat.max()) > 89.999
    lo, hi = chi2_band(9, 4, 0.99)
    assert lo <= np.mean([r["nees"] for r in runs]) <= hi
    assert max(np.linalg.norm(r["dr_w_m"][:, :2], axis=1).max() for r in runs) < 20.0  # m


@pytest.mark.slow
def test_twenty_seed_ekf_nees_across_the_pole_is_in_band():
    """20 seeds of 300 s from 89.5 deg (the pole at about 230 s): the mean NEES of the 9
    navigation states inside the 20-run 95 % band (measured 9.53 in [7.24, 10.95]; 80 % of the
    epochs inside the per-epoch band)."""
    rep = monte_carlo_consistency(np.array([_polar_ekf(seed, 89.5, 300.0)["nees"] for seed in range(1, 21)]), 9)
    assert rep.mean_inside
