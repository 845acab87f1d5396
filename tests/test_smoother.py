"""Physics tests of the GTSAM factor-graph smoother (boundary-value problem in ECEF)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from aidnav import frames
from aidnav.analysis.consistency import monte_carlo_consistency
from aidnav.analysis.metrics import nav_errors
from aidnav.errors import DataError, EstimationError
from aidnav.errors import ConfigError
from aidnav.estimation.smoother import (
    LinkTensors,
    gravity_products,
    ImuNoise,
    KnownGravity,
    SmootherParams,
    StatePrior,
    estimated_disturbance,
    smooth,
    trace_free_jacobian,
    trace_free_tensor,
    window_weights,
)
from aidnav.estimation.ekf import default_block
from aidnav.estimation.states import GRADIENT_COMPONENTS
from aidnav.gravity import FieldSum, NormalField, disturbance
from aidnav.ins import make_gravity_source, mechanize
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, initial_state, simulate_sensors
from aidnav.records import ImuSamples, PositionFixes, Trajectory
from aidnav.gravity.gradiometer_floats import tensor_from_float_outputs
from aidnav.sensors.gradiometer import corrupt_gradients
from aidnav.units import ARCSEC, DEG, EOTVOS, MGAL, PPM

SCENARIO = "scenarios/free-inertial.toml"
# the smoother's stochastic model: biases (turn-on, Gauss-Markov, random walk) and white noise;
# the error terms it does not estimate are switched off so that its covariance can be checked
MODELLED_ONLY = [
    "sensors.imu.preset=navigation-grade",
    "sensors.imu.accel_scale_factor_ppm=0",
    "sensors.imu.gyro_scale_factor_ppm=0",
    "sensors.imu.accel_nonorthogonality_arcsec=0",
    "sensors.imu.gyro_nonorthogonality_arcsec=0",
    "sensors.imu.mounting_misalignment_arcsec=0",
    "sensors.baro.enabled=true",
    "sensors.baro.bias_sigma_m=2.0",
    "sensors.baro.bias_tau_s=3600",
    "sensors.baro.noise_m=0.1",
]
SIGMA_FIX_M, SIGMA_V_MPS, SIGMA_PSI_RAD = 0.5, 0.01, 20e-6


def _at_nodes(traj: Trajectory, t_s: np.ndarray) -> Trajectory:
    idx = np.searchsorted(traj.t_s, t_s)
    assert np.allclose(traj.t_s[idx], t_s)
    return Trajectory(traj.t_s[idx], traj.r_e[idx], traj.v_e[idx], traj.C_eb[idx])


def _mission(duration_s: float, seed: int, extra: tuple[str, ...] = ()):
    """Noisy navigation-grade data, fixes at the start and the end only, a perturbed start state."""
    cfg = load_scenario(SCENARIO, [f"scenario.duration_s={duration_s}", f"scenario.seed={seed}", *MODELLED_ONLY, *extra])
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    ref = data.truth_at_imu
    rng = np.random.default_rng(seed + 7919)
    lat, lon, _ = frames.ecef_to_geodetic(ref.r_e[[0, -1]])
    C_en = frames.C_en(lat, lon)
    r_fix = ref.r_e[[0, -1]] + np.einsum("nij,nj->ni", C_en, rng.normal(0.0, SIGMA_FIX_M, (2, 3)))
    fixes = PositionFixes(ref.t_s[[0, -1]], r_fix, np.full((2, 3), SIGMA_FIX_M))
    v0 = ref.v_e[0] + C_en[0] @ rng.normal(0.0, SIGMA_V_MPS, 3)
    C0 = frames.rotvec_to_dcm(C_en[0] @ rng.normal(0.0, SIGMA_PSI_RAD, 3))[0] @ ref.C_eb[0]
    r0 = ref.r_e[0] + C_en[0] @ rng.normal(0.0, SIGMA_FIX_M, 3)  # the start state's own error, not the first fix's again
    start = StatePrior(float(ref.t_s[0]), r0, np.full(3, SIGMA_FIX_M), v0, np.full(3, SIGMA_V_MPS), C0, np.full(3, SIGMA_PSI_RAD))
    ins = mechanize(data.imu, Trajectory(ref.t_s[:1], r0[None], v0[None], C0[None]), make_gravity_source("normal"))
    noise = ImuNoise.from_imu_params(cfg.sensors.imu.spec)
    return cfg, truth, data, fixes, start, ins, noise


def _nees(result, ref: Trajectory) -> np.ndarray:
    e = nav_errors(result.trajectory, _at_nodes(ref, result.trajectory.t_s)).dr_n_m
    return np.einsum("ni,nij,nj->n", e, np.linalg.inv(result.P_r_n_m2), e)


@pytest.fixture(scope="module")
def mission():
    return _mission(1200.0, 3)


@pytest.fixture(scope="module")
def field_runs(mission):
    cfg, truth, data, fixes, start, ins, noise = mission
    prm = SmootherParams(noise, [start], gravity_field=truth.field, baro_noise_m=0.1, baro_bias_sigma_m=2.0)
    return smooth(data.imu, ins, fixes, data.baro, params=prm), smooth(data.imu, ins, fixes, None, params=prm)


@pytest.fixture(scope="module")
def gradiometer_plain(mission):
    """Gradiometer mode with the ideal gradiometer of the mission, no bias variable."""
    return _gradiometer_run(mission)


def _gradiometer_run(mission, **kw):
    """Gradiometer-mode smoother run, gravitation known to 0.1 mGal at both ends."""
    cfg, truth, data, fixes, start, ins, noise = mission
    ref = data.truth_at_imu
    known = KnownGravity(ref.t_s[[0, -1]], truth.field.gravitation(ref.r_e[[0, -1]]), np.full(2, 0.1 * MGAL))
    noise_density = float(np.max(cfg.sensors.gradiometer.noise_E_per_sqrt_hz)) * EOTVOS
    prm = SmootherParams(noise, [start], baro_noise_m=0.1, baro_bias_sigma_m=2.0, gradient_noise_density=max(noise_density, 1e-12), **kw)
    return smooth(data.imu, ins, fixes, data.baro, data.gradiometer, prm, known)


@pytest.mark.parametrize("node_interval_s, tol_m", [(1.0, 0.01), (2.0, 0.05)])
def test_noise_free_smoother_equals_truth(node_interval_s, tol_m):
    """Perfect IMU, exact field, state known at both ends: the smoother recovers the truth to
    the discretization error of the preintegration (5 mm over 10 min with 1 s nodes, 25 mm
    with 2 s), even from a free INS in the normal field that is metres off."""
    cfg = load_scenario(SCENARIO, ["scenario.duration_s=600"])
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    ref = data.truth_at_imu
    ins = mechanize(data.imu, initial_state(ref), make_gravity_source("normal"))
    noise = ImuNoise(5e-5, 6e-7, 2.5e-4, 2e-8, 1e-6, 2e-10)
    priors = [
        StatePrior(float(ref.t_s[0]), ref.r_e[0], np.full(3, 0.01), ref.v_e[0], np.full(3, 1e-3), ref.C_eb[0], np.full(3, 1e-6)),
        StatePrior(float(ref.t_s[-1]), ref.r_e[-1], np.full(3, 0.01)),
    ]
    res = smooth(data.imu, ins, None, params=SmootherParams(noise, priors, node_interval_s=node_interval_s, gravity_field=truth.field))
    assert np.allclose(np.diff(res.trajectory.t_s), node_interval_s)
    err = nav_errors(res.trajectory, _at_nodes(ref, res.trajectory.t_s))
    err_ins = nav_errors(_at_nodes(ins, res.trajectory.t_s), _at_nodes(ref, res.trajectory.t_s))
    assert np.abs(err_ins.dr_n_m).max() > 5.0  # the initial guess is far off
    assert np.abs(err.dr_n_m).max() < tol_m
    assert np.abs(err.dv_n_mps).max() < 1e-3
    assert np.abs(err.psi_n_rad).max() < 0.5 * ARCSEC
    assert np.abs(res.accel_bias_b).max() < 1e-6 and np.abs(res.gyro_bias_b).max() < 1e-10
    # the known gravitation along the track is the field's at the estimated midpoints
    assert np.abs(res.gamma_e - truth.field.gravitation(res.r_gravity_e)).max() < 1e-9
    assert 0.0 <= res.chi2 < 1e-2 and res.dof == 3


def test_boundary_value_smoother_beats_free_ins(mission, field_runs):
    """Fixes at the start and end only: RMS position error below the free INS's, sigma peaks
    inside the mission and collapses to the fix sigma at both ends, NEES plausible."""
    cfg, truth, data, fixes, start, ins, noise = mission
    res, _ = field_runs
    ref = _at_nodes(data.truth_at_imu, res.trajectory.t_s)
    e_sm = nav_errors(res.trajectory, ref).dr_n_m
    e_ins = nav_errors(_at_nodes(ins, res.trajectory.t_s), ref).dr_n_m
    rms_sm, rms_ins = np.sqrt(np.mean(np.sum(e_sm**2, 1))), np.sqrt(np.mean(np.sum(e_ins**2, 1)))
    assert rms_sm < 0.5 * rms_ins
    s_h = np.hypot(res.sigma_r_n_m[:, 0], res.sigma_r_n_m[:, 1])
    k_peak = int(np.argmax(s_h))
    assert 0.25 < k_peak / len(s_h) < 0.75
    assert s_h[k_peak] > 10 * s_h[0] and s_h[k_peak] > 10 * s_h[-1]
    assert np.all(res.sigma_r_n_m[[0, -1]] < SIGMA_FIX_M)
    # the errors of one run are strongly correlated in time: a loose bound on the mean NEES
    assert 0.3 < _nees(res, data.truth_at_imu).mean() < 9.0
    # whitened residuals: chi2 ~ dof (a chi-square with dof ~ 1200 has a sd of about 50)
    assert abs(res.chi2 - res.dof) < 6 * np.sqrt(2 * res.dof)


def test_baro_constrains_only_up(mission, field_runs):
    """The baro factor informs only the local up direction.

    On a short level leg (60 s, where the couplings of the vertical channel into the
    horizontal -- Coriolis, the body-z accelerometer bias in banked turns -- are negligible) the
    horizontal sigma is the same with and without baro while the vertical one shrinks. Over the
    20 min mission those couplings make the baro help the horizontal too, a little."""
    cfg, truth, data, fixes, start, ins, noise = mission
    n = int(np.searchsorted(data.imu.t_s, 60.0)) + 1
    imu = ImuSamples(data.imu.t_s[:n], data.imu.f_b[:n], data.imu.omega_ib_b[:n])
    baro = type(data.baro)(data.baro.t_s[data.baro.t_s <= imu.t_s[-1]], data.baro.h_m[data.baro.t_s <= imu.t_s[-1]])
    first = PositionFixes(fixes.t_s[:1], fixes.r_e[:1], fixes.sigma_n_m[:1])
    prm = SmootherParams(noise, [start], gravity_field=truth.field, baro_noise_m=0.1, baro_bias_sigma_m=2.0)
    s1 = smooth(imu, ins, first, baro, params=prm).sigma_r_n_m
    s0 = smooth(imu, ins, first, None, params=prm).sigma_r_n_m
    np.testing.assert_allclose(s1[:, :2], s0[:, :2], rtol=1e-3)
    assert s1[-1, 2] < 0.8 * s0[-1, 2]
    with_baro, without = field_runs
    k = len(with_baro.sigma_r_n_m) // 2
    assert with_baro.sigma_r_n_m[k, 2] < 0.5 * without.sigma_r_n_m[k, 2]
    assert with_baro.sigma_r_n_m[k, 2] < 2.0 * 1.1  # about the baro bias sigma
    assert np.all(with_baro.sigma_r_n_m[:, :2] <= without.sigma_r_n_m[:, :2] * (1 + 1e-6))
    assert with_baro.baro_bias_m is not None and without.baro_bias_m is None


def test_gradiometer_mode_recovers_gravity_along_track(mission, gradiometer_plain):
    """Gravity variables linked by the measured gradients, known at both ends: the gravity
    disturbance and the deflections of the vertical along the track are recovered."""
    cfg, truth, data, fixes, start, ins, noise = mission
    res = gradiometer_plain
    anomaly = FieldSum(*truth.field.fields[1:])
    xi, eta, dg = disturbance(anomaly, res.r_gravity_e)
    xi_est, eta_est, dg_est = estimated_disturbance(res)
    assert np.ptp(dg) > 20 * MGAL  # the track crosses real anomalies
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    dg_rms, xi_rms, eta_rms = rms(dg_est - dg), rms(xi_est - xi), rms(eta_est - eta)
    print(f"gradiometer mode: disturbance RMS error {dg_rms / MGAL:.3f} mGal, deflections {xi_rms / ARCSEC:.3f}'' / {eta_rms / ARCSEC:.3f}''")
    assert dg_rms < 1.0 * MGAL
    assert xi_rms < 0.5 * ARCSEC and eta_rms < 0.5 * ARCSEC
    assert res.sigma_gamma_n_mps2 is not None and np.all(res.sigma_gamma_n_mps2 > 0)


def test_fix_inside_imu_gap_is_an_error(mission):
    cfg, truth, data, fixes, start, ins, noise = mission
    keep = (data.imu.t_s < 300.0) | (data.imu.t_s > 310.0)
    imu = ImuSamples(data.imu.t_s[keep], data.imu.f_b[keep], data.imu.omega_ib_b[keep])
    bad = PositionFixes(np.array([0.0, 305.0]), fixes.r_e, fixes.sigma_n_m)
    prm = SmootherParams(noise, [start], gravity_field=truth.field)
    with pytest.raises(DataError, match="inside the IMU gap"):
        smooth(imu, ins, bad, params=prm)
    with pytest.raises(DataError, match="gap"):
        smooth(imu, ins, None, params=prm)


def test_contradictory_priors_raise(mission):
    cfg, truth, data, fixes, start, ins, noise = mission
    far = PositionFixes(fixes.t_s, fixes.r_e + np.array([[50.0, 0, 0], [0, 0, 0]]), fixes.sigma_n_m)
    with pytest.raises(EstimationError, match="agree"):
        smooth(data.imu, ins, far, params=SmootherParams(noise, [start], gravity_field=truth.field))


def test_non_convergence_is_reported(mission):
    cfg, truth, data, fixes, start, ins, noise = mission
    prm = SmootherParams(noise, [start], gravity_field=truth.field, max_iterations=1, tolerance_m=1e-9)
    with pytest.raises(EstimationError, match="convergence"):
        smooth(data.imu, ins, fixes, params=prm)


# a gradiometer whose only errors are white noise and constant output biases: the airborne
# preset's residual biases times 4 (an instrument before calibration, 1-2 E)
BIAS_E = (2.0, -1.2, 1.6, -0.8, 1.2, -1.6)
BIASED_GRADIOMETER = ("sensors.gradiometer.preset=perfect", "sensors.gradiometer.noise_E_per_sqrt_hz=1.0", f"sensors.gradiometer.bias_E={list(BIAS_E)}")
RMS = lambda x: float(np.sqrt(np.mean(np.square(x))))  # noqa: E731


def test_trace_free_tensor_and_its_jacobian():
    """The bias tensor of five components is symmetric and trace-free with those components at
    GRADIENT_COMPONENTS, ``E(u) b == B(b) u``, and biased float outputs rebuild to such a tensor."""
    rng = np.random.default_rng(11)
    b, u = rng.normal(size=(7, 5)), rng.normal(size=(7, 3))
    B = trace_free_tensor(b)
    np.testing.assert_allclose(B, np.swapaxes(B, 1, 2), atol=0)
    np.testing.assert_allclose(np.trace(B, axis1=1, axis2=2), 0.0, atol=1e-15)
    np.testing.assert_array_equal(np.stack([B[:, i, j] for i, j in GRADIENT_COMPONENTS], axis=1), b)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", trace_free_jacobian(u), b), np.einsum("nij,nj->ni", B, u), rtol=1e-14, atol=1e-14)
    # the sensor's rebuild (eq. 7.2.15-7.2.17) turns output biases into a trace-free tensor of that form
    y, bias = rng.normal(size=(1, 6)) * 1e-6, np.array([BIAS_E]) * EOTVOS
    dG = tensor_from_float_outputs(y + bias, np.zeros(1)) - tensor_from_float_outputs(y, np.zeros(1))
    b_m = np.array([[dG[0, i, j] for i, j in GRADIENT_COMPONENTS]])
    np.testing.assert_allclose(trace_free_tensor(b_m), dG, atol=1e-22)


def test_gradiometer_bias_variables_are_exact_reparametrisation(mission, gradiometer_plain):
    """With the bias pinned to zero by its prior, the graph with the split links (increments U_k)
    and bias variables has the solution, covariances and chi-square of the bias-free graph."""
    plain = gradiometer_plain
    pinned = _gradiometer_run(mission, gradiometer_bias_sigma=1e-6 * EOTVOS)
    assert plain.gradiometer_bias_m is None and plain.sigma_gradiometer_bias_m is None
    assert np.abs(pinned.trajectory.r_e - plain.trajectory.r_e).max() < 1e-4
    assert np.abs(pinned.gamma_e - plain.gamma_e).max() < 1e-11
    np.testing.assert_allclose(pinned.sigma_r_n_m, plain.sigma_r_n_m, rtol=1e-6)
    np.testing.assert_allclose(pinned.sigma_gamma_n_mps2, plain.sigma_gamma_n_mps2, rtol=1e-6)
    assert pinned.dof == plain.dof and abs(pinned.chi2 - plain.chi2) < 1e-6 * plain.chi2
    assert np.all(pinned.sigma_gradiometer_bias_m < 1.01e-6 * EOTVOS)


@pytest.fixture(scope="module")
def biased_mission():
    return _mission(1200.0, 3, BIASED_GRADIOMETER)


@pytest.fixture(scope="module")
def biased_plain(biased_mission):
    """The biased gradiometer's data through the bias-free model."""
    return _gradiometer_run(biased_mission)


@pytest.fixture(scope="module")
def biased_const(biased_mission):
    """The biased gradiometer's data with a constant bias of prior sigma 3 E."""
    return _gradiometer_run(biased_mission, gradiometer_bias_sigma=3.0 * EOTVOS)


@pytest.mark.parametrize("gm_sigma_E", [0.0, 0.5])
def test_gradiometer_bias_is_estimated(biased_mission, biased_plain, biased_const, gm_sigma_E):
    """Constant output biases of 1-2 E: the bias-free model is inconsistent (chi-square, NEES);
    with the bias variable (constant, or constant plus a Gauss-Markov part) the bias is recovered
    within 3 sigma, the gravity disturbance error drops to about half and the position error is
    inside its sigma."""
    cfg, truth, data, fixes, start, ins, noise = biased_mission
    ref = data.truth_at_imu
    dG = tensor_from_float_outputs(np.array([BIAS_E]) * EOTVOS, np.zeros(1))[0]  # the sensor's rebuild of the output biases
    b_true = np.array([dG[i, j] for i, j in GRADIENT_COMPONENTS])
    anomaly = FieldSum(*truth.field.fields[1:])
    plain = biased_plain
    if gm_sigma_E == 0.0:
        res = biased_const
    else:
        res = _gradiometer_run(biased_mission, gradiometer_bias_sigma=3.0 * EOTVOS, gradiometer_bias_gm_sigma=gm_sigma_E * EOTVOS, gradiometer_bias_tau_s=1800.0)
    z = (res.gradiometer_bias_m - b_true) / res.sigma_gradiometer_bias_m
    dg_err = {}
    for name, r in (("bias-free", plain), ("bias", res)):
        _, _, dg = disturbance(anomaly, r.r_gravity_e)
        dg_err[name] = estimated_disturbance(r)[2] - dg
    print(f"gradiometer bias [E]: {np.round(res.gradiometer_bias_m[-1] / EOTVOS, 3)} +- {np.round(res.sigma_gradiometer_bias_m[-1] / EOTVOS, 3)}, true {np.round(b_true / EOTVOS, 3)}; "
          f"disturbance RMS error {RMS(dg_err['bias'] / MGAL):.2f} mGal (bias-free {RMS(dg_err['bias-free'] / MGAL):.2f}); "
          f"chi2/dof {res.chi2 / res.dof:.3f} ({plain.chi2 / plain.dof:.3f}); NEES {_nees(res, ref).mean():.2f} ({_nees(plain, ref).mean():.2f})")
    assert res.gradiometer_bias_m.shape == (len(res.trajectory.t_s), 5)
    assert np.all(np.abs(z) < 3.0), z
    assert np.all(res.sigma_gradiometer_bias_m < 3.0 * EOTVOS)  # the data inform the bias
    assert plain.chi2 - plain.dof > 10 * np.sqrt(2 * plain.dof)  # the bias-free model does not fit
    assert abs(res.chi2 - res.dof) < 6 * np.sqrt(2 * res.dof)
    assert RMS(dg_err["bias"]) < 0.6 * RMS(dg_err["bias-free"])
    assert RMS(dg_err["bias"] / res.sigma_gamma_n_mps2[:, 2]) < 2.0
    e = nav_errors(res.trajectory, _at_nodes(ref, res.trajectory.t_s)).dr_n_m
    assert np.abs(e / res.sigma_r_n_m).max() < 4.0
    assert 0.3 < _nees(res, ref).mean() < 6.0 < _nees(plain, ref).mean()


def test_gauss_markov_bias_of_long_correlation_time_is_a_constant(biased_mission, biased_const):
    """Constant ``c`` plus a Gauss-Markov part of correlation time 1e11 s: over 20 min that part
    is a constant too, so the bias is one of prior sigma ``sqrt(sigma_c^2 + sigma_gm^2)``, which
    the constant model with the same total sigma is (an oracle for the chain's priors)."""
    gm = _gradiometer_run(biased_mission, gradiometer_bias_sigma=3.0 * EOTVOS, gradiometer_bias_gm_sigma=2.0 * EOTVOS, gradiometer_bias_tau_s=1e11)
    np.testing.assert_allclose(gm.gradiometer_bias_m, biased_const.gradiometer_bias_m, rtol=0, atol=1e-4 * EOTVOS)
    np.testing.assert_allclose(gm.sigma_gradiometer_bias_m, biased_const.sigma_gradiometer_bias_m, rtol=1e-4)
    np.testing.assert_allclose(gm.sigma_r_n_m, biased_const.sigma_r_n_m, rtol=1e-4)
    assert np.abs(gm.trajectory.r_e - biased_const.trajectory.r_e).max() < 1e-3


def test_gradiometer_bias_settings_are_checked(mission):
    cfg, truth, data, fixes, start, ins, noise = mission
    with pytest.raises(ConfigError, match="gradiometer_bias_gm_sigma"):
        SmootherParams(noise, [start], gradiometer_bias_sigma=1e-9, gradiometer_bias_gm_sigma=2e-9)
    for bad in ([1e-9, 1e-9], 0.0, -1e-9):
        with pytest.raises(ConfigError, match="gradiometer_bias_sigma"):
            SmootherParams(noise, [start], gradiometer_bias_sigma=bad)
    with pytest.raises(ConfigError, match="without a gradiometer"):
        smooth(data.imu, ins, fixes, params=SmootherParams(noise, [start], gravity_field=truth.field, gradiometer_bias_sigma=1e-9))


@pytest.mark.slow
def test_nees_consistent_over_monte_carlo():
    """20 seeds: at a mid-mission and a late epoch the summed position NEES is chi-square
    with 3 x 20 degrees of freedom (99.9 % two-sided bounds)."""
    seeds = range(100, 120)
    nees = []
    for seed in seeds:
        cfg, truth, data, fixes, start, ins, noise = _mission(1200.0, seed)
        res = smooth(data.imu, ins, fixes, data.baro, params=SmootherParams(noise, [start], gravity_field=truth.field, baro_bias_sigma_m=2.0))
        q = _nees(res, data.truth_at_imu)
        nees.append(q[[len(q) // 2, (3 * len(q)) // 4]])
    total = np.sum(nees, axis=0)
    dof = 3 * len(seeds)
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], dof)
    print(f"summed NEES over {len(seeds)} seeds at mid and 3/4 mission: {total}, 99.9 % bounds ({lo:.1f}, {hi:.1f})")
    assert np.all((total > lo) & (total < hi)), (total, lo, hi)


def test_window_weights_average_the_linear_interpolant():
    """Rows sum to one and return the exact mean of a piecewise-linear signal, windows of any
    placement between, on and beyond the samples."""
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.05, 0.15, 60))
    y = rng.normal(size=60)
    a = np.array([t[0] - 0.03, t[3], t[10] + 0.02, t[20] + 0.01, t[-5]])
    b = np.array([t[2] + 0.01, t[4], t[10] + 0.07, t[33], t[-1] + 0.05])
    c = window_weights(t, a, b)
    np.testing.assert_allclose(np.asarray(c.sum(axis=1)).ravel(), 1.0, rtol=1e-12)
    fine = lambda x: np.interp(x, t, y, left=np.nan, right=np.nan)  # noqa: E731
    for k in (1, 2, 3):
        x = np.linspace(a[k], b[k], 200001)
        np.testing.assert_allclose((c @ y)[k], np.trapezoid(fine(x), x) / (b[k] - a[k]), rtol=1e-8)
    lin = 2.0 + 3.0 * t  # beyond the samples: linear extrapolation
    np.testing.assert_allclose(c @ lin, 2.0 + 1.5 * (a + b), rtol=1e-12)


@pytest.mark.parametrize("mounting, node_interval_s", [("stabilised", 1.0), ("stabilised", 2.0), ("body", 1.0)])
def test_gradient_link_noise_is_what_the_link_carries(mounting, node_interval_s):
    """Monte Carlo of the gradient links alone: the modelled covariance of ``mean tensor @ dr``
    over each link equals the realised one, for a single link and for sums of 30 links (what the
    gravitation integrates), within 10 %. White float-output noise of 1 E/sqrt(Hz) at 10 Hz; for a
    body-fixed unit also the gyro white noise in the restored rotation terms (in the turns it
    dominates). Point tensors with the noise of an interval mean give 18 (1 s nodes) and 36 (2 s)
    times the modelled variance on this track."""
    over = ["scenario.duration_s=240", "sensors.gradiometer.preset=perfect", f"sensors.gradiometer.mounting={mounting}"]
    cfg = load_scenario(SCENARIO, over)
    noisy_cfg = load_scenario(SCENARIO, [*over, "sensors.gradiometer.noise_E_per_sqrt_hz=1.0"]).sensors.gradiometer
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    ref, imu, ideal = data.truth_at_imu, data.imu, data.gradiometer
    t = ref.t_s[:: int(round(node_interval_s / 0.01))]
    t_mid = 0.5 * (t[1:] + t[:-1])
    a, b = t_mid[:-1], t_mid[1:]
    r_mid = np.stack([np.interp(t_mid, ref.t_s, ref.r_e[:, i]) for i in range(3)], axis=1)
    dr = np.diff(r_mid, axis=0)
    q, N = 1.0 * EOTVOS, 1e-6  # output noise [1/s^2 sqrt(s)], gyro white noise [rad/sqrt(s)] (in a turn ~300 E a sample)
    gyro = N if mounting == "body" else 0.0
    model = LinkTensors.build(imu, ideal, ref, a, b, q, gyro)
    cov = model.link_covariance(dr)
    clean = model.mean_e()
    rng = np.random.default_rng(17)
    err = []
    for _ in range(300):
        noisy, _ = corrupt_gradients(ideal, noisy_cfg.spec, rng)
        imu_k = imu if mounting == "stabilised" else ImuSamples(imu.t_s, imu.f_b, imu.omega_ib_b + rng.normal(0.0, N / np.sqrt(0.01), imu.omega_ib_b.shape))
        err.append(np.einsum("nij,nj->ni", LinkTensors.build(imu_k, noisy, ref, a, b, q, gyro).mean_e() - clean, dr))
    err = np.array(err)  # (runs, links, 3)
    realised = np.einsum("rni,rnj->nij", err, err) / len(err)
    ratio = np.trace(realised.sum(axis=0)) / np.trace(cov.sum(axis=0))
    m = 30 * (len(dr) // 30)
    sums = err[:, :m].reshape(len(err), -1, 30, 3).sum(axis=2)
    ratio_sum = np.mean(sums**2) * 3 / np.trace(cov[:m].reshape(-1, 30, 3, 3).sum(axis=1), axis1=1, axis2=2).mean()
    print(f"{mounting}, {node_interval_s:g} s: realised / modelled link variance {ratio:.3f}, of 30-link sums {ratio_sum:.3f}")
    assert 0.9 < ratio < 1.1 and 0.9 < ratio_sum < 1.1


# a gradiometer whose only error is white noise (3 E/sqrt(Hz), three times the airborne class): the
# gravitation's error is then the links' random walk (0.5 mGal in the middle of 5 min, against 0.1 mGal
# for an ideal gradiometer)
WHITE_GRADIOMETER = ("sensors.gradiometer.preset=perfect", "sensors.gradiometer.noise_E_per_sqrt_hz=3.0")


def _white_gradiometer_run(duration_s: float, seed: int):
    """Gradiometer-mode run on white-noise gradients, the known gravitation drawn with its sigma.

    Returns the position NEES at the nodes, the gravitation NEES at the midpoints (against the
    gravitation at the true midpoint, 3 dof) and the products' normalised errors (3, n - 1):
    disturbance, xi, eta at the estimated midpoints.
    """
    cfg, truth, data, fixes, start, ins, noise = _mission(duration_s, seed, WHITE_GRADIOMETER)
    ref = data.truth_at_imu
    sigma = 0.1 * MGAL
    gamma = truth.field.gravitation(ref.r_e[[0, -1]]) + np.random.default_rng(seed + 104729).normal(0.0, sigma, (2, 3))
    prm = SmootherParams(noise, [start], baro_noise_m=0.1, baro_bias_sigma_m=2.0, gradient_noise_density=3.0 * EOTVOS)
    res = smooth(data.imu, ins, fixes, data.baro, data.gradiometer, prm, KnownGravity(ref.t_s[[0, -1]], gamma, np.full(2, sigma)))
    node = _at_nodes(ref, res.trajectory.t_s)
    r_mid = 0.5 * (node.r_e[1:] + node.r_e[:-1])
    e_g = np.einsum("nji,nj->ni", frames.C_en_at(r_mid), res.gamma_e - truth.field.gravitation(r_mid))
    nees_g = np.einsum("ni,nij,nj->n", e_g, np.linalg.inv(res.P_gamma_n_mps2), e_g)
    gp = gravity_products(res)
    xi, eta, dg = disturbance(truth.anomaly, gp.r_e)
    z = np.stack([(gp.dg_mps2 - dg) / gp.sigma_dg_mps2, (gp.xi_rad - xi) / gp.sigma_xi_rad, (gp.eta_rad - eta) / gp.sigma_eta_rad])
    return _nees(res, ref), nees_g, z


def test_white_gradiometer_noise_is_consistent_fast():
    """Four seeds of 10 min with the gradiometer's white noise dominating the gravitation error:
    the position and gravitation NEES and the products' squared normalised errors average to
    their degrees of freedom, within the loose bounds of four records correlated over minutes
    (the 20-seed test below is the strict one; a point-tensor link model, 18x too confident,
    fails both)."""
    runs = [_white_gradiometer_run(600.0, seed) for seed in range(200, 204)]
    pos, grav = (np.mean([r[i].mean() for r in runs]) / 3.0 for i in (0, 1))
    z2 = np.mean([np.mean(r[2] ** 2, axis=1) for r in runs], axis=0)
    print(f"NEES / dof: position {pos:.2f}, gravitation {grav:.2f}; mean z^2 of disturbance, xi, eta {np.round(z2, 2)}")
    assert 0.4 < pos < 1.8 and 0.5 < grav < 1.6
    assert np.all((0.25 < z2) & (z2 < 2.5))


@pytest.mark.slow
def test_white_gradiometer_noise_is_consistent_over_20_seeds():
    """20 seeds of 20 min: at every epoch the NEES of the gravitation summed over the seeds
    (3 x 20 dof) and the summed squared normalised errors of each gravity product (20 dof) are
    inside their two-sided 95 % band at >= 90 % of the epochs; the position NEES averaged over
    the seeds and the epochs is inside the 95 % band of its mean.

    The position is held to its mean, not epoch by epoch: its error (mostly the IMU's, fixes at
    the ends only) is correlated over the whole mission, so a seed's epochs are nearly one draw
    (the NEES averaged over a seed's epochs scatters by 1.9 over seeds 300-399, one epoch's
    chi2(3) by 2.45). Over those 100 seeds every quantity is consistent (summed over all of them,
    inside its band at 97.8-100 % of the epochs, 0.94-1.04 per dof), yet 20-seed sets drawn from
    them leave fewer than 90 % of the epochs inside on 12 % of the draws for the position (10-19 %
    for the gravity quantities), and these seeds are one for the position: 68 % of the epochs
    inside, all the others below the band. The mean's band fails on 0.8 % of the draws."""
    runs = [_white_gradiometer_run(1200.0, seed) for seed in range(300, 320)]
    m = len(runs)
    checks = {"gravitation": (np.sum([r[1] for r in runs], axis=0), 3 * m)}
    for i, name in enumerate(("disturbance", "xi", "eta")):
        checks[name] = (np.sum([r[2][i] ** 2 for r in runs], axis=0), m)
    inside = {}
    for name, (total, dof) in checks.items():
        lo, hi = stats.chi2.ppf([0.025, 0.975], dof)
        inside[name] = float(np.mean((total > lo) & (total < hi)))
    position = monte_carlo_consistency(np.array([r[0] for r in runs]), 3)
    print(f"fraction of epochs inside the 95 % band over {m} seeds: {inside}; position NEES {position.mean:.2f} "
          f"(band {position.band[0]:.2f}..{position.band[1]:.2f}), epochs inside {position.fraction_inside:.3f}")  # fmt: skip
    assert all(f >= 0.9 for f in inside.values()), inside
    assert position.mean_inside, position


def test_correlated_anomaly_of_vanishing_length_is_the_white_tie(mission):
    """Field mode over the normal field: the anomaly as a Gauss-Markov chain in along-track
    distance with a correlation length far below the node spacing is white per interval, so the
    graph with the anomaly variables gives the white tie's solution and covariances; with 20 km
    the anomaly an interval shares with its neighbours widens the position sigma (the white tie
    averages 30 mGal of independent errors away and is overconfident)."""
    cfg, truth, data, fixes, start, ins, noise = mission
    kw = dict(gravity_field=NormalField(), gravity_sigma_mps2=30.0 * MGAL, baro_noise_m=0.1, baro_bias_sigma_m=2.0)
    white = smooth(data.imu, ins, fixes, data.baro, params=SmootherParams(noise, [start], **kw))
    short = smooth(data.imu, ins, fixes, data.baro, params=SmootherParams(noise, [start], gravity_correlation_length_m=1e-6, **kw))
    long = smooth(data.imu, ins, fixes, data.baro, params=SmootherParams(noise, [start], gravity_correlation_length_m=20e3, **kw))
    assert np.abs(short.trajectory.r_e - white.trajectory.r_e).max() < 1e-2  # the convergence tolerance
    np.testing.assert_allclose(short.sigma_r_n_m, white.sigma_r_n_m, rtol=1e-3)  # the tie's Jacobian through one node
    assert short.dof == white.dof and abs(short.chi2 - white.chi2) < 1e-6 * white.chi2 + 1e-6
    ratio = long.sigma_r_n_m[:, :2].max() / white.sigma_r_n_m[:, :2].max()
    print(f"horizontal sigma peak, 20 km correlated anomaly / white: {ratio:.2f}")
    assert ratio > 1.2  # 1.28 on this track
    with pytest.raises(ConfigError, match="gravity_correlation_length_m"):
        SmootherParams(noise, [start], gravity_correlation_length_m=0.0)


# a body-fixed unit through the first turn, the airborne preset's calibration errors only
BODY_CALIBRATION = ("trajectory.segments[0].duration_s=60", "sensors.gradiometer.mounting=body", "sensors.gradiometer.preset=airborne",
                    "sensors.gradiometer.bias_E=0", "sensors.gradiometer.gm_sigma_E=0")  # fmt: skip


def test_link_calibration_sensitivity_is_the_simulated_error():
    """Window-mean tensors of a body-fixed unit with the airborne scale factors and angles (tens of E
    in the turn) less the smoother's calibration term at the true errors equal those of an error-free
    unit on the same flight, within second order (1e-3 of the error)."""
    runs = {}
    for name, extra in (("calibrated", ("sensors.gradiometer.noise_E_per_sqrt_hz=0",)), ("ideal", ("sensors.gradiometer.preset=perfect",))):
        cfg, truth, data, *_ = _mission(240.0, 5, (*BODY_CALIBRATION, *extra))
        t = data.imu.t_s[::100]
        windows = LinkTensors.build(data.imu, data.gradiometer, data.truth_at_imu, t[:-1], t[1:], 0.0)
        runs[name] = (windows, data.gradiometer, cfg)
    windows, record, cfg = runs["calibrated"]
    error = windows.mean_e() - runs["ideal"][0].mean_e()
    c = cfg.sensors.gradiometer.spec.calibration
    active = np.flatnonzero(c != 0)
    predicted = np.einsum("npij,p->nij", windows.calibration_mean_e(record, active), c[active])
    assert np.abs(error).max() > 10.0 * EOTVOS
    assert np.abs(predicted - error).max() < 1e-3 * np.abs(error).max()


def test_link_gyro_bias_jacobian_is_the_numerical_derivative():
    """A body-fixed unit through a turn: the window-mean tensors' change with the gyro bias the
    rotation terms are restored with, times each link's lever, equals the links' Jacobian by
    central differences (exact for the quadratic ``dev(W W)``) within 1e-6; a navigation-grade
    turn-on bias along the body's x axis moves the gravitation integrated through the turn by
    0.76 mGal (the design notes' bound: ``v dtheta |b|``, 0.7 mGal per 90 deg)."""
    cfg, truth, data, *_ = _mission(240.0, 5, (*BODY_CALIBRATION, "sensors.gradiometer.preset=perfect"))
    t = data.imu.t_s[::100]
    windows = LinkTensors.build(data.imu, data.gradiometer, data.truth_at_imu, t[:-1], t[1:], 0.0)
    dr = data.truth_at_imu.v_e[::100][1:] * np.diff(t)[:, None]
    b = np.r_[1.0, 0.0, 0.0] * 0.0035 * DEG / 3600.0  # rad/s
    link = lambda bias: np.einsum("nij,nj->ni", windows.mean_e(t, np.broadcast_to(bias, (len(t), 3))), dr)  # noqa: E731
    numerical = 0.5 * (link(b) - link(-b))
    analytic = np.einsum("nij,j->ni", windows.gyro_bias_jacobian(dr), b)
    assert np.abs(analytic - numerical).max() < 1e-6 * np.abs(numerical).max()
    assert 0.5 * MGAL < np.linalg.norm(analytic.sum(axis=0)) < 1.0 * MGAL


def _body_airborne_run(duration_s: float, seed: int, mounting: str = "body") -> np.ndarray:
    """Gradiometer-mode run with the airborne preset (noise, constant plus Gauss-Markov biases,
    scale factors and angles): the position NEES at the nodes. A body-fixed unit's calibration
    errors are drawn per seed with the preset's values as sigmas (the prior the smoother's
    calibration variable is given) and its bias prior is the pipeline's of the biases alone; a
    stabilised unit keeps the preset's errors folded into the bias prior
    (:func:`aidnav.estimation.ekf.default_block`)."""
    sigma_c = np.abs(load_scenario(SCENARIO, ["sensors.gradiometer.preset=airborne"]).sensors.gradiometer.spec.calibration)
    c = np.random.default_rng(seed + 15485863).normal(0.0, sigma_c) / np.r_[np.full(6, PPM), np.full(30, ARCSEC)]
    rows = lambda a, k: "[" + ", ".join("[" + ", ".join(map(repr, r)) + "]" for r in a.reshape(-1, k).tolist()) + "]"  # noqa: E731
    drawn = (f"sensors.gradiometer.scale_factor_ppm={c[:6].tolist()!r}", f"sensors.gradiometer.theta_arcsec={rows(c[6:24], 6)}",
             f"sensors.gradiometer.psi_arcsec={rows(c[24:33], 3)}", f"sensors.gradiometer.xi_arcsec={c[33:].tolist()!r}")  # fmt: skip
    body = mounting == "body"
    cfg, truth, data, fixes, start, ins, noise = _mission(duration_s, seed, (f"sensors.gradiometer.mounting={mounting}", "sensors.gradiometer.preset=airborne", *(drawn if body else ())))
    g = cfg.sensors.gradiometer
    ref = data.truth_at_imu
    sigma = 0.1 * MGAL
    gamma = truth.field.gravitation(ref.r_e[[0, -1]]) + np.random.default_rng(seed + 104729).normal(0.0, sigma, (2, 3))
    biases_only = g.model_copy(update=dict(scale_factor_ppm=0.0, theta_arcsec=0.0, psi_arcsec=0.0, xi_arcsec=0.0)) if body else g
    sensors = cfg.sensors.model_copy(update=dict(gradiometer=biases_only))
    const, gm = (default_block(name, "gradiometer", sensors) for name in ("gradiometer_bias", "gradiometer_bias_instability"))
    prm = SmootherParams(
        noise, [start], baro_noise_m=0.1, baro_bias_sigma_m=2.0, gradient_noise_density=float(np.max(g.noise_E_per_sqrt_hz)) * EOTVOS,
        gradiometer_bias_sigma=np.hypot(const.sigma0, gm.sigma), gradiometer_bias_gm_sigma=gm.sigma, gradiometer_bias_tau_s=float(np.max(gm.tau_s)),
        gradiometer_calibration_sigma=sigma_c if body else None,
    )  # fmt: skip
    res = smooth(data.imu, ins, fixes, data.baro, data.gradiometer, prm, KnownGravity(ref.t_s[[0, -1]], gamma, np.full(2, sigma)))
    return _nees(res, ref)


@pytest.mark.slow
def test_body_fixed_airborne_gradiometer_is_consistent_over_20_seeds():
    """20 seeds of 25 min through three turns with the airborne preset: with its calibration
    variable a body-fixed unit's mean position NEES is inside the 95 % band and matches a
    stabilised unit's on the same seeds within 25 % (without the variable the scale factors and
    angles on the rotation terms leave the body-fixed smoother overconfident).

    The fraction of epochs inside the per-epoch band is printed, not held: the position error is
    correlated over the whole record (see the white-gradiometer test). Over the 62 seeds 400-461
    the body-fixed NEES summed over the seeds is inside its band at every epoch (0.89 per dof),
    yet 16 % of 20-seed sets drawn from them leave fewer than 90 % of the epochs inside (these
    seeds 89.7 %, all the others below the band; 440-459 83.4 %); the mean's band fails on 3 %."""
    seeds = range(400, 420)
    reports = {m: monte_carlo_consistency(np.array([_body_airborne_run(1500.0, s, m) for s in seeds]), 3) for m in ("body", "stabilised")}
    for m, rep in reports.items():
        print(f"{m}: mean NEES {rep.mean:.2f} (band {rep.band[0]:.2f}..{rep.band[1]:.2f}), epochs inside {rep.fraction_inside:.2f}")
    body = reports["body"]
    assert body.mean_inside
    assert 0.8 < body.mean / reports["stabilised"].mean < 1.25


def test_calibration_variable_explains_the_links_in_a_turn():
    """A body-fixed unit through a turn with the airborne preset's scale factors and angles and its
    1 E/sqrt(Hz) noise (biases off): without the calibration variable the links cannot be fitted
    (their residuals are tens of E against about 1 E of noise: chi2 above its 99.9 % quantile), with
    it chi2 is inside its two-sided 99.8 % band (one turn observes combinations of the 30 errors,
    none alone)."""
    cfg, truth, data, fixes, start, ins, noise = _mission(240.0, 6, BODY_CALIBRATION)
    g = cfg.sensors.gradiometer
    ref = data.truth_at_imu
    known = KnownGravity(ref.t_s[[0, -1]], truth.field.gravitation(ref.r_e[[0, -1]]), np.full(2, 0.1 * MGAL))
    fit = {}
    for name, sigma in (("without", None), ("with", np.abs(g.spec.calibration))):
        prm = SmootherParams(noise, [start], baro_noise_m=0.1, baro_bias_sigma_m=2.0, gradient_noise_density=EOTVOS, gradiometer_calibration_sigma=sigma)
        fit[name] = smooth(data.imu, ins, fixes, data.baro, data.gradiometer, prm, known)
    chi2 = {k: r.chi2 / r.dof for k, r in fit.items()}
    print(f"chi2 / dof {chi2}")
    assert fit["without"].chi2 > stats.chi2.ppf(0.999, fit["without"].dof)
    assert stats.chi2.ppf(0.001, fit["with"].dof) < fit["with"].chi2 < stats.chi2.ppf(0.999, fit["with"].dof)
