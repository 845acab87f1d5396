"""Closed-loop EKF: identity on perfect data, gating of outliers, bad input, vertical channel with
and without baro, bias estimation against the realised sensor errors, and a few-seed NEES check.

The scenario is the first minutes of ``scenarios/cruise-fixes.toml`` (250 m/s over the
anomalous field). Statistical assertions use bounds derived from the chi-square law of a
consistent filter, not values read off the implementation.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from aidnav import frames
from aidnav.analysis.consistency import chi2_band, monte_carlo_consistency
from aidnav.errors import ConfigError, DataError
from aidnav.estimation.ekf import run_ekf, settings_from_config
from aidnav.estimation.measurements import up_direction
from aidnav.estimation.states import MISALIGNMENT_PAIRS
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, gravity_source, initial_state, rngs, run_ekf_estimator, run_scenario, simulate_sensors
from aidnav.records import ImuSamples, PositionFixes
from aidnav.sensors.imu import nonorthogonality_matrix

SCENARIO = "scenarios/cruise-fixes.toml"


def setup(*overrides: str, estimator: str = "ekf-gradiometer"):
    cfg = load_scenario(SCENARIO, overrides)
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    return cfg, truth, data, cfg.estimators[estimator]


def run(cfg, truth, data, est, *, fixes="data", baro="data", imu=None, initial=None):
    settings = settings_from_config(est, cfg.sensors, baro=baro is not None)
    return run_ekf(
        data.imu if imu is None else imu,
        initial_state(data.truth_at_imu) if initial is None else initial,
        gravity_source(est, truth, data),
        settings,
        fixes=data.fixes if fixes == "data" else fixes,
        baro=data.baro if baro == "data" else baro,
        gradiometer=data.gradiometer,
    )


def errors(res, data):
    ref = data.truth_at_imu
    return res.trajectory.r_e - ref.r_e[res.k], ref.r_e[res.k]


def ned(dr_e, r_e):
    lat, lon, _ = frames.ecef_to_geodetic(r_e)
    return np.einsum("nji,nj->ni", frames.C_en(lat, lon), dr_e)


def test_perfect_data_from_the_true_state_stays_on_the_truth():
    """Error-free sensors, true gravity: the closed loop must not inject errors (mm over 5 min)."""
    cfg, truth, data, est = setup(
        "scenario.duration_s=300", "sensors.imu.preset=perfect", "sensors.gradiometer.preset=perfect",
        "sensors.baro.preset=perfect", "sensors.fixes.sigma_m=0.0", "sensors.fixes.interval_s=10",
        "estimators.ekf-gradiometer.gravity=truth",
        'estimators.ekf-gradiometer.states=["pos", "vel", "att", "accel_bias", "gyro_bias", "baro_bias"]',
    )  # fmt: skip
    res = run(cfg, truth, data, est)
    dr, _ = errors(res, data)
    assert np.abs(dr).max() < 0.01
    assert res.innovations.accepted.all()
    assert np.isfinite(res.sigma).all()


def test_a_fix_1_km_off_is_rejected_reported_and_changes_nothing():
    cfg, truth, data, est = setup("scenario.duration_s=300", "sensors.fixes.interval_s=30")
    clean = run(cfg, truth, data, est, fixes=None)
    j = 4
    r = np.array(data.fixes.r_e[j : j + 1])
    lat, lon, _ = frames.ecef_to_geodetic(r)
    r_bad = r + frames.C_en(lat, lon)[0] @ np.array([600.0, 800.0, 0.0])  # 1 km horizontally
    single = PositionFixes(data.fixes.t_s[j : j + 1], r_bad, data.fixes.sigma_n_m[j : j + 1])
    gated = run(cfg, truth, data, est, fixes=single)
    fix = gated.innovations.aid == 0
    assert fix.sum() == 1 and not gated.innovations.accepted[fix][0]
    assert gated.innovations.nis[fix][0] > 100 * gated.innovations.threshold[fix][0]
    assert gated.innovations.threshold[fix][0] == pytest.approx(chi2.ppf(0.999, 3))
    np.testing.assert_array_equal(gated.trajectory.r_e, clean.trajectory.r_e)
    np.testing.assert_array_equal(gated.sigma, clean.sigma)


def test_outlier_fixes_are_listed_in_the_results(tmp_path):
    """Every 1 km outlier is rejected and listed; a consistent filter rejects at most one good fix
    of 30 (gate 99.9 %: P(>= 2 false rejections) < 5e-4)."""
    cfg = load_scenario(
        SCENARIO,
        ["scenario.duration_s=300", "sensors.fixes.interval_s=10", "sensors.fixes.outlier_probability=0.2", "sensors.fixes.outlier_m=1000.0"],
    )
    summary = run_scenario(cfg, tmp_path)
    data = simulate_sensors(cfg, build_truth(cfg))
    outliers = data.fixes.t_s[data.errors["fix_outliers"]]
    assert len(outliers) >= 2
    for name, run_ in summary["runs"].items():
        listed = [r["t_s"] for r in run_["rejected_list"] if r["aid"] == "fixes"]
        assert set(outliers) <= set(listed), name
        assert run_["rejected"]["fixes"] == len(listed) <= len(outliers) + 1
        arrays = np.load(tmp_path / "arrays" / f"{name}.npz")
        assert (~arrays["accepted"]).sum() == run_["rejected"]["fixes"] + run_["rejected"]["baro"]
        assert np.isfinite(arrays["nees"]).all() and run_["nees_mean"] > 0 and run_["nis_mean"] > 0


def test_bad_imu_input_gives_a_clear_error():
    cfg, truth, data, est = setup("scenario.duration_s=60")
    imu = data.imu
    f = np.array(imu.f_b)
    f[100, 2] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        ImuSamples(imu.t_s, f, imu.omega_ib_b)
    t = np.array(imu.t_s)
    t[200] = t[198]
    with pytest.raises(DataError, match="strictly increasing"):
        ImuSamples(t, imu.f_b, imu.omega_ib_b)
    keep = np.r_[0:300, 303 : len(imu)]  # a gap of three samples
    gap = ImuSamples(imu.t_s[keep], imu.f_b[keep], imu.omega_ib_b[keep])
    with pytest.raises(DataError, match="gap"):
        run(cfg, truth, data, est, imu=gap)


def test_baro_holds_the_vertical_channel():
    """Without baro the vertical error grows (instability, sqrt(R/2g) = 9.5 min), with it it stays at metres."""
    cfg, truth, data, est = setup("scenario.duration_s=600", "sensors.fixes.interval_s=0")
    with_baro = run(cfg, truth, data, est)
    without = run(cfg, truth, data, est, baro=None)
    h = {}
    for name, res in (("baro", with_baro), ("none", without)):
        dr, r = errors(res, data)
        h[name] = -ned(dr, r)[:, 2]
    assert np.sqrt(np.mean(h["baro"] ** 2)) < 3.0
    assert np.abs(h["none"][-1]) > 5.0 * np.abs(h["baro"][-1]) + 5.0
    # the unaided filter knows it: its final vertical sigma covers the error (4 sigma)
    _, r = errors(without, data)
    up = up_direction(r[-1])
    sigma_up = np.sqrt(up @ without.P_nav[-1, :3, :3] @ up)
    assert np.abs(h["none"][-1]) < 4.0 * sigma_up


def test_fixes_and_baro_estimate_the_accelerometer_bias_of_a_tactical_imu():
    """The vertical accelerometer bias (1 mg turn-on) is observed by fixes and baro within minutes."""
    cfg, truth, data, est = setup("scenario.duration_s=600", "sensors.fixes.interval_s=1", "sensors.imu.preset=tactical-grade")
    res = run(cfg, truth, data, est)
    labels = list(res.labels)
    true_bias = data.errors["imu"].accel.bias[res.k[-1]]
    est_bias = res.estimate[-1, labels.index("accel_bias.x") : labels.index("accel_bias.x") + 3]
    est_bias = est_bias + res.estimate[-1, labels.index("accel_bias_instability.x") : labels.index("accel_bias_instability.x") + 3]
    sig = np.hypot(
        res.sigma[-1, labels.index("accel_bias.x") : labels.index("accel_bias.x") + 3],
        res.sigma[-1, labels.index("accel_bias_instability.x") : labels.index("accel_bias_instability.x") + 3],
    )  # an upper bound of the sigma of the sum (the two are negatively correlated)
    # body z is nearly vertical in level flight: strongly observed
    assert sig[2] < 0.3 * res.sigma[0, labels.index("accel_bias.z")]
    assert abs(est_bias[2] - true_bias[2]) < 4.0 * sig[2]


def test_few_seed_nees_is_inside_the_chi_square_band():
    """4 seeds of 10 min: the mean NEES of the 9 navigation states inside the 4-run 99 % band."""
    values, truth = [], None
    for seed in (101, 102, 103, 104):
        cfg = load_scenario(SCENARIO, ["scenario.duration_s=600", f"scenario.seed={seed}"])
        truth = build_truth(cfg) if truth is None else truth  # the seed changes only the sensor errors
        data = simulate_sensors(cfg, truth)
        arrays, _, _ = run_ekf_estimator(cfg.estimators["ekf-gradiometer"], cfg, truth, data, rngs(seed)["init"].standard_normal(9))
        values.append(arrays["nees"])
    lo, hi = chi2_band(9, 4, 0.99)
    assert lo <= np.mean(values) <= hi


def test_gradiometer_gravity_starts_at_the_true_start_point():
    """The pipeline's EKF starts metres off the true start: its integrated gravitation starts at
    the gravitation of the true start point, so the gravity state's initial error is independent
    of the position error, as the error model's prior says (known at the INS's initial position
    instead, it would start at ``Gamma dr_0``: about 1 mGal for 3 m, against the block's 0.1 mGal)."""
    cfg, truth, data, est = setup("scenario.duration_s=20")
    arrays, _, run = run_ekf_estimator(est, cfg, truth, data, np.r_[3.0, -3.0, 3.0, np.zeros(6)])
    res = run.result
    assert "gravity" in run.settings.layout
    r0 = data.truth_at_imu.r_e[:1]
    Gamma_dr0 = truth.field.gradient(r0)[0] @ (run.initial.r_e[0] - r0[0])
    x_g = res.estimate[0, run.settings.layout.slice("gravity")]
    error = res.gamma_e[0] - x_g - truth.field.gravitation(r0)[0]  # the gravitation estimate at the true start, less the truth
    sigma = np.sqrt(np.diag(res.P_gravity[0])[3:])
    assert np.linalg.norm(Gamma_dr0) > 5.0 * np.linalg.norm(sigma)
    assert np.all(np.abs(error) < 3.0 * sigma)


@pytest.mark.slow
def test_fifty_seed_monte_carlo_is_consistent():
    """The issue's criterion on cruise-fixes (1 h, 50 seeds, ekf-gradiometer): mean NEES inside the
    95 % band and at least 90 % of the epochs inside the per-epoch band (about 15 min on one core;
    ``bench/ekf_consistency.py`` runs it on all cores and for every estimator)."""
    spec = importlib.util.spec_from_file_location("ekf_consistency", Path(__file__).parents[1] / "bench" / "ekf_consistency.py")
    mc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mc)
    runs = [mc.one_seed(SCENARIO, (), seed) for seed in range(1, 51)]
    rep = monte_carlo_consistency(np.array([r["ekf-gradiometer"]["nees"] for r in runs]), 9)
    assert rep.mean_inside and rep.fraction_inside >= 0.9


def test_initial_misalignment_covariance_matches_the_imu_error_model():
    """P0 of the two misalignment blocks against the sample covariance of the off-diagonal terms of
    ``M - I`` drawn from the IMU model itself (shared mounting rotation, per-triad non-orthogonality)."""
    cfg = load_scenario(SCENARIO, ["sensors.imu.preset=tactical-grade", "sensors.imu.mounting_misalignment_arcsec=[60.0, 90.0, 120.0]"])
    est = cfg.estimators["ekf-normal-gravity"]
    settings = settings_from_config(est, cfg.sensors)
    layout = settings.layout
    idx = np.r_[np.arange(layout.slice("accel_misalignment").start, layout.slice("accel_misalignment").stop),
                np.arange(layout.slice("gyro_misalignment").start, layout.slice("gyro_misalignment").stop)]  # fmt: skip
    P0 = settings.initial_covariance[np.ix_(idx, idx)]
    p = cfg.sensors.imu.spec
    rng = np.random.default_rng(9)
    n = 8000
    samples = np.empty((n, 12))
    for k in range(n):
        C_cb = Rotation.from_rotvec(rng.standard_normal(3) * p.mounting_misalignment_rad).as_matrix()
        for t, triad in enumerate((p.accel, p.gyro)):
            K = (np.eye(3) + nonorthogonality_matrix(rng.standard_normal(6) * triad.nonorthogonality_rad)) @ C_cb - np.eye(3)
            samples[k, 6 * t : 6 * t + 6] = [K[i, j] for i, j in MISALIGNMENT_PAIRS]
    S = np.cov(samples.T)
    s = np.sqrt(np.diag(P0))
    # sample covariance of n normal draws: standard error sqrt((s_i^2 s_j^2 + P_ij^2) / n)
    tol = 5.0 * np.sqrt((np.outer(s, s) ** 2 + P0**2) / n)
    assert (np.abs(S - P0) <= tol).all()
    assert np.count_nonzero(np.abs(P0 - np.diag(np.diag(P0))) > 0) == 36  # three correlated entries per component


def test_sigmas_do_not_depend_on_the_covariance_step_or_on_off_grid_measurements():
    """0.1 s and 0.05 s steps, fixes every 0.55 s (off the 0.1 s grid: steps of unequal length):
    the position sigmas agree to 1 % (the discretisation converges) and the estimates to centimetres."""
    cfg, truth, data, est = setup("scenario.duration_s=120", "sensors.fixes.interval_s=0.55")
    a = run(cfg, truth, data, est)
    fine = est.model_copy(update={"covariance_step_s": 0.05})
    b = run(cfg, truth, data, fine)
    assert (np.round(data.fixes.t_s * 100.0) % 10 != 0).any()  # fixes off the 0.1 s grid
    common, ia, ib = np.intersect1d(a.k, b.k, return_indices=True)
    assert len(common) > 1000
    np.testing.assert_allclose(a.sigma[ia, :3], b.sigma[ib, :3], rtol=0.01)
    assert np.abs(a.trajectory.r_e[ia] - b.trajectory.r_e[ib]).max() < 0.05


def test_state_overrides_replace_the_datasheet_defaults():
    states = '["pos", "vel", "att", {name = "accel_bias", sigma0 = 1e-3}, {name = "gravity", process = "random_walk", density = 1e-6}]'
    cfg = load_scenario(SCENARIO, [f"estimators.ekf-gradiometer.states={states}"])
    settings = settings_from_config(cfg.estimators["ekf-gradiometer"], cfg.sensors)
    acc, grav = settings.layout["accel_bias"], settings.layout["gravity"]
    np.testing.assert_array_equal(acc.sigma0, 1e-3)
    assert acc.process == "random_walk"  # the datasheet's bias random walk is kept
    assert grav.process == "random_walk" and grav.density[0] == 1e-6
    bad = load_scenario(SCENARIO, ['estimators.ekf-gradiometer.states=["pos", "vel", "att", {name = "accel_bias", tau_s = 5.0}]'])
    with pytest.raises(ConfigError, match="tau_s"):
        settings_from_config(bad.estimators["ekf-gradiometer"], bad.sensors)


@pytest.mark.parametrize("estimator", ["ekf-gradiometer", "ekf-normal-gravity"])
def test_the_compiled_chunk_equals_the_error_model_and_its_discretisation(estimator):
    """One chunk of steps of unequal length: ``F, G, Qc`` at the middle samples equal
    ``ErrorModel.continuous`` (normal gravitation tensor) and ``Phi, Qd`` equal ``discretize`` step by step,
    each with its own length: the filter's steps are those of the functions it is documented by."""
    from aidnav.estimation.ekf import _chunk_model
    from aidnav.estimation.error_model import ErrorModel, discretize
    from aidnav.gravity import NormalField

    cfg = load_scenario("scenarios/cruise-gradiometer.toml", ["scenario.duration_s=10"])
    settings = settings_from_config(cfg.estimators[estimator], cfg.sensors)
    model = ErrorModel(settings.layout, settings.model)
    rng = np.random.default_rng(7)
    m = 25  # samples of the chunk after its start
    r = np.array([4.0e6, 3.0e5, 4.9e6]) + np.cumsum(rng.normal(0.0, 2.0, (m + 1, 3)), axis=0)
    v = 250.0 * rng.normal(size=(m + 1, 3)) / np.sqrt(3.0)
    C = Rotation.random(m + 1, random_state=3).as_matrix()
    f = np.array([0.0, 0.0, -9.81]) + rng.normal(0.0, 0.5, (m + 1, 3))
    w = rng.normal(0.0, 0.01, (m + 1, 3))
    ka = np.array([0, 10, 20, 23])
    kb = np.array([10, 20, 23, 25])
    mid = (ka + kb) // 2
    dts = (kb - ka) * 0.01
    C_em = Rotation.random(4, random_state=5).as_matrix()
    scale = np.sqrt(np.diag(settings.initial_covariance))
    F, G, Qc, Phi, Qd, done, finite = _chunk_model(r, v, C, f, w, mid, C_em, np.zeros((4, 9)), NormalField().packed(), dts, scale, *model.kernel_args)
    assert finite and done.all()
    F_ref, G_ref, Qc_ref = model.continuous(v[mid], C[mid], f[mid], w[mid], NormalField().gradient(r[mid]), C_em if model.needs_C_em else None)
    np.testing.assert_array_equal(F, F_ref)
    np.testing.assert_array_equal(G, G_ref)
    np.testing.assert_array_equal(Qc, Qc_ref)
    for s in range(4):
        Phi_s, Qd_s = discretize(F[s], G[s], Qc[s], dts[s], method="taylor", scale=scale)
        np.testing.assert_allclose(Phi[s], Phi_s, rtol=1e-14, atol=1e-14 * np.abs(Phi_s).max())
        np.testing.assert_allclose(Qd[s], Qd_s, rtol=1e-14, atol=1e-14 * np.abs(Qd_s).max())
