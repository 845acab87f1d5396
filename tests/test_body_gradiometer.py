"""A body-fixed gradiometer in the error model and the EKF.

The INS restores the rotation terms of a body-fixed unit's tensors with its own gyro rates and
attitude (:class:`aidnav.ins.GradiometerGravity`), so gyro and attitude errors enter the
integrated gravitation: ``dgamma' += C_eb M dw_b + ([(Gamma v) x] - Gamma [v x]) psi``
(:mod:`aidnav.estimation.error_model`). Oracles: the nonlinear mechanization of a perturbed
record through a coordinated turn (the linear model's ``Phi`` must predict it, the model of a
stabilised unit must not); the moments of point-sampled white noise; the chi-square band of
the NEES of a consistent filter.
"""

from __future__ import annotations

import numpy as np
import pytest

from aidnav import frames
from aidnav.analysis.consistency import chi2_band, monte_carlo_consistency
from aidnav.errors import ConfigError, DataError
from aidnav.estimation import BlockSpec, ErrorModel, ErrorModelParams, StateLayout, discretize
from aidnav.estimation.ekf import run_ekf, settings_from_config
from aidnav.estimation.error_model import sampled_rate_noise_density
from aidnav.estimation.states import MISALIGNMENT_PAIRS
from aidnav.gravity import NormalField
from aidnav.ins import GradiometerGravity, Strapdown
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, gravity_source, initial_state, rngs, run_ekf_estimator, simulate_sensors
from aidnav.records import GradiometerSamples, ImuSamples, Trajectory
from aidnav.sensors.ideal import ideal_gradients, ideal_imu
from aidnav.truth import Level, Start, Turn, build_profile
from aidnav.units import DEG

NORMAL = NormalField()
RATE_HZ = 100.0
DURATION_S = 120.0
STEP = 10  # covariance step: 0.1 s
C_BM = frames.rotvec_to_dcm([0.1, -0.2, 0.3])[0]


@pytest.fixture(scope="module")
def turn():
    """Ideal IMU and 10 Hz body-fixed gradiometer through a 25 deg banked 90 deg turn."""
    start = Start(48.1 * DEG, 11.6 * DEG, 3000.0, 60.0 * DEG, 250.0)
    profile = build_profile(start, [Level(10.0), Turn(-90.0 * DEG, 25.0 * DEG), Level(60.0)])
    t = np.arange(int(DURATION_S * RATE_HZ) + 1) / RATE_HZ
    motion = profile.motion(t)
    imu = ideal_imu(motion, NORMAL)
    t_g = np.arange(int(DURATION_S * 10) + 1) / 10.0
    grad = ideal_gradients(profile.motion(t_g), NORMAL, "body", C_BM)
    initial = Trajectory(t[:1], motion.r_e[:1], motion.v_e[:1], motion.C_eb[:1])
    return imu, grad, initial


def _run(imu, grad, initial):
    """The trajectory of the INS with gradiometer gravity and its final integrated gravitation ``gamma_hat``."""
    p = Strapdown(imu, GradiometerGravity(grad, NORMAL.gravitation(initial.r_e)[0])).run(initial)
    return p.trajectory, p.gamma_e[-1]


def _error(ref, eps_ref, out, eps_out) -> np.ndarray:
    """``(dr, dv, psi, dgamma)`` of ``out`` relative to ``ref`` at the last sample, ``C_out = (I - [psi x]) C_ref``."""
    psi = -frames.dcm_to_rotvec(out.C_eb[-1] @ ref.C_eb[-1].T)[0]
    return np.concatenate([out.r_e[-1] - ref.r_e[-1], out.v_e[-1] - ref.v_e[-1], psi, eps_out - eps_ref])


def _predicted(layout, mounting, imu, ref, x0) -> np.ndarray:
    """``Phi x0`` chained over 0.1 s steps, ``F`` at each step's midpoint sample of the reference."""
    model = ErrorModel(layout, ErrorModelParams("gradiometer", gradiometer_mounting=mounting))
    k = np.arange(0, len(imu) - 1, STEP) + STEP // 2
    F, G, Qc = model.continuous(ref.v_e[k], ref.C_eb[k], imu.f_b[k], imu.omega_ib_b[k], NORMAL.gradient(ref.r_e[k]))
    Phi, _ = discretize(F, G, Qc, STEP / RATE_HZ, method="taylor")
    x = np.array(x0, dtype=float)
    for P in Phi:
        x = P @ x
    return x


FLOORS = (1e-3, 1e-5, 1e-9, 1e-8)  # m, m/s, rad, m/s^2


def _misalignment(values) -> np.ndarray:
    """``M`` with the off-diagonal entries of :data:`MISALIGNMENT_PAIRS` (``dw = M w``)."""
    M = np.zeros((3, 3))
    M[tuple(np.array(MISALIGNMENT_PAIRS).T)] = values
    return M


CASES = {
    # case: (extra block, perturbation of x0 after pos, vel, att, gravity, (imu, value, initial) -> (imu, initial))
    "gyro_bias": (
        BlockSpec("gyro_bias", 1.0),
        np.r_[1e-6, -2e-6, 1.5e-6],
        lambda imu, b, ini: (ImuSamples(imu.t_s, imu.f_b, imu.omega_ib_b + b), ini),
    ),
    "gyro_scale": (
        BlockSpec("gyro_scale", 1.0),
        np.r_[2e-4, 3e-4, -4e-4],
        lambda imu, s, ini: (ImuSamples(imu.t_s, imu.f_b, imu.omega_ib_b * (1.0 + s)), ini),
    ),
    "gyro_misalignment": (  # the shared mounting misalignment is the largest gyro term in a turn
        BlockSpec("gyro_misalignment", 1.0),
        np.r_[2e-4, 1e-4, -2e-4, 1e-4, -1e-4, 2e-4],
        lambda imu, m, ini: (ImuSamples(imu.t_s, imu.f_b, imu.omega_ib_b + imu.omega_ib_b @ _misalignment(m).T), ini),
    ),
    "att": (
        None,
        np.r_[2e-4, -1e-4, 3e-4],
        lambda imu, psi, ini: (imu, Trajectory(ini.t_s, ini.r_e, ini.v_e, (frames.rotvec_to_dcm(-psi)[0] @ ini.C_eb[0])[None])),
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_gyro_and_attitude_errors_enter_the_integrated_gravity_as_the_model_says(turn, case):
    """Each error alone through the turn: ``Phi x0`` of the body-mount model matches the nonlinear
    error growth of ``(dr, dv, psi, dgamma)`` to 2 % plus floors, with ``dgamma`` far above its floor;
    for the gyro errors a stabilised unit's model (no restoration coupling) misses the position
    error by more than 10 %."""
    imu, grad, initial = turn
    spec, value, perturb = CASES[case]
    ref, eps_ref = _run(imu, grad, initial)
    imu_p, initial_p = perturb(imu, value, initial)
    actual = _error(ref, eps_ref, *_run(imu_p, grad, initial_p))
    blocks = (BlockSpec("pos", 1.0), BlockSpec("vel", 1.0), BlockSpec("att", 1.0), BlockSpec("gravity", 1.0))
    if spec is None:
        layout, x0 = StateLayout(blocks), np.concatenate([np.zeros(6), value, np.zeros(3)])
    else:
        layout, x0 = StateLayout((*blocks, spec)), np.concatenate([np.zeros(12), value])
    pred = _predicted(layout, "body", imu, ref, x0)
    assert np.linalg.norm(actual[:3]) > 1.0  # the perturbation does propagate
    for i, (name, floor) in enumerate(zip(("dr", "dv", "psi", "dgamma"), FLOORS)):
        p, a = pred[3 * i : 3 * i + 3], actual[3 * i : 3 * i + 3]
        assert np.linalg.norm(p - a) <= 0.02 * np.linalg.norm(a) + floor, f"{name}: predicted {p}, mechanized {a}"
    assert np.linalg.norm(actual[9:12]) > 100.0 * FLOORS[3]
    if spec is not None:
        dr_stabilised = _predicted(layout, "stabilised", imu, ref, x0)[:3]
        assert np.linalg.norm(dr_stabilised - actual[:3]) > 0.1 * np.linalg.norm(actual[:3])


def test_restoring_from_compensated_rates_equals_binding_the_compensated_record(turn):
    """A gyro bias removed by :meth:`BoundGravity.restore_rotation` on a span gives there the tensors of the clean record."""
    imu, grad, _ = turn
    b = np.r_[3e-5, -2e-5, 4e-5]  # rad/s
    biased = ImuSamples(imu.t_s, imu.f_b, imu.omega_ib_b + b)
    source = GradiometerGravity(grad, np.zeros(3))
    clean, bound = source.bind(imu), source.bind(biased)
    j = (bound.grad_t_s >= 30.0) & (bound.grad_t_s <= 40.0)
    assert np.abs(bound.grad_T[j] - clean.grad_T[j]).max() > 1e-8  # 2 omega b: some 1000 E
    bound.restore_rotation(30.0, 40.0, lambda w, t: w - b)
    np.testing.assert_allclose(bound.grad_T[j], clean.grad_T[j], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(bound.grad_T[bound.grad_t_s > 40.2], source.bind(biased).grad_T[bound.grad_t_s > 40.2])
    stabilised = GradiometerGravity(GradiometerSamples(grad.t_s, grad.G_m, "stabilised"), np.zeros(3)).bind(imu)
    with pytest.raises(DataError, match=r"restore_rotation: expected the bound arrays of a body-fixed gradiometer"):
        stabilised.restore_rotation(30.0, 40.0, lambda w, t: w)


def test_point_samples_are_the_gyro_noise_plus_an_independent_part():
    """White noise at 100 Hz held at 10 Hz points: over ``T`` its integral has the attitude's random
    walk as covariance and the sampled density's variance beyond it."""
    rng = np.random.default_rng(3)
    N, f_imu, f_g, T, runs = 2e-6, 100.0, 10.0, 20.0, 4000
    n = rng.standard_normal((runs, int(T * f_imu))) * (N * np.sqrt(f_imu))
    attitude = n.sum(axis=1) / f_imu
    held = n[:, :: int(f_imu / f_g)].sum(axis=1) / f_g
    extra = sampled_rate_noise_density(N, f_imu, f_g)[0]
    assert extra == pytest.approx(3.0 * N)
    se = np.sqrt(2.0 / runs)  # relative standard error of a variance
    assert np.mean(held * attitude) / (N**2 * T) == pytest.approx(1.0, abs=5 * se)
    assert np.var(held - attitude) / (extra**2 * T) == pytest.approx(1.0, abs=5 * se)
    assert sampled_rate_noise_density(N, f_imu, f_imu)[0] == 0.0
    with pytest.raises(ConfigError, match=r"sampled_rate_noise_density\.gradiometer_rate_hz: expected a finite rate > 0"):
        sampled_rate_noise_density(N, f_imu, 0.0)


def test_the_body_terms_touch_only_the_gravity_rows_and_the_sampling_columns():
    layout = StateLayout(tuple(BlockSpec(b, 1.0) for b in ("pos", "vel", "att", "gyro_bias", "gyro_scale", "gravity")))
    rng = np.random.default_rng(5)
    v_e, C_eb, f_b, omega_ib_b = rng.normal(size=3) * 200, frames.rotvec_to_dcm(rng.normal(size=3))[0], rng.normal(size=3), rng.normal(size=3) * 0.1
    args = (v_e, C_eb, f_b, omega_ib_b, NORMAL.gradient(np.array([[4e6, 1e6, 4.8e6]]))[0])
    kw = dict(gyro_noise_density=1e-6, gyro_sampling_noise_density=3e-6)
    stab = ErrorModel(layout, ErrorModelParams("gradiometer", **kw)).continuous(*args)
    body_model = ErrorModel(layout, ErrorModelParams("gradiometer", gradiometer_mounting="body", **kw))
    body = body_model.continuous(*args)
    assert body_model.noise_labels[-3:] == ("gyro_sampling.x", "gyro_sampling.y", "gyro_sampling.z")
    g, m = layout.slice("gravity"), len(stab[2])
    rows = np.ones(layout.size, bool)
    rows[g] = False
    np.testing.assert_array_equal(body[0][rows], stab[0][rows])
    np.testing.assert_array_equal(body[1][rows, :m], stab[1][rows])
    assert not body[1][rows, m:].any() and body[1][g, m:].any()
    np.testing.assert_array_equal(stab[0][g][:, layout.slice("vel")], args[4])  # a stabilised unit: Gamma dv only
    assert not np.delete(stab[0][g], np.r_[layout.slice("vel")], axis=1).any()
    # the same gyro white noise drives psi and dgamma; the point-sampled part only dgamma
    np.testing.assert_array_equal(body[1][g, 3:6], body[1][g, m:])
    np.testing.assert_allclose(np.diag(body[2])[m:], 9e-12)


# ------------------------------------------------------------------ the EKF

SCENARIO = "scenarios/cruise-fixes.toml"
BODY = [
    "trajectory.segments[0].duration_s=60",  # level, then the 25 deg banked turn and the climb
    "sensors.gradiometer.mounting=body",
    # the unit's scale-factor and angle errors act on the rotation terms of its sensed tensor
    # (1e5 E in the turn), which the gradiometer_bias block (sized on 3000 E) does not carry
    "sensors.gradiometer.scale_factor_ppm=0",
    "sensors.gradiometer.theta_arcsec=0",
    "sensors.gradiometer.psi_arcsec=0",
    "sensors.gradiometer.xi_arcsec=0",
]


def _nees(seeds, duration_s: float, overrides=tuple(BODY)) -> np.ndarray:
    """NEES of ``ekf-gradiometer`` per seed (rows) and node on the scenario with ``overrides``."""
    values, truth = [], None
    for seed in seeds:
        cfg = load_scenario(SCENARIO, [*overrides, f"scenario.duration_s={duration_s}", f"scenario.seed={seed}"])
        truth = build_truth(cfg) if truth is None else truth  # the seed changes only the sensor errors
        data = simulate_sensors(cfg, truth)
        arrays, _, _ = run_ekf_estimator(cfg.estimators["ekf-gradiometer"], cfg, truth, data, rngs(seed)["init"].standard_normal(9))
        values.append(arrays["nees"])
    return np.array(values)


def test_few_seed_nees_with_a_body_fixed_gradiometer_is_inside_the_band():
    """4 seeds of 300 s through the turn: the mean NEES of the 9 navigation states inside the 4-run 99 % band."""
    lo, hi = chi2_band(9, 4, 0.99)
    assert lo <= _nees((201, 202, 203, 204), 300.0).mean() <= hi


@pytest.mark.slow
def test_sixteen_seed_monte_carlo_with_a_body_fixed_gradiometer_is_consistent():
    """16 seeds of 400 s: mean NEES inside the 95 % band, at least 90 % of the epochs inside theirs."""
    rep = monte_carlo_consistency(_nees(range(1, 17), 400.0), 9)
    assert rep.mean_inside and rep.fraction_inside >= 0.9


def test_a_mounting_that_differs_from_the_record_is_rejected():
    cfg = load_scenario(SCENARIO, [*BODY, "scenario.duration_s=5"])
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    est = cfg.estimators["ekf-gradiometer"]
    stabilised = load_scenario(SCENARIO, ["scenario.duration_s=5"])
    settings = settings_from_config(est, stabilised.sensors)
    with pytest.raises(DataError, match=r"settings\.model\.gradiometer_mounting: expected 'body' \(the gradiometer record's\), got 'stabilised'"):
        run_ekf(data.imu, initial_state(data.truth_at_imu), gravity_source(est, truth, data), settings, gradiometer=data.gradiometer)
