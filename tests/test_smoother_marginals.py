"""The smoother's covariances: the marginals read from one Bayes tree equal a dense inverse of
the same linearized system, on the graphs of a gradiometer record and of the ground-vehicle drive."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from aidnav import frames
from aidnav.estimation.smoother import ImuNoise, KnownGravity, SmootherParams, StatePrior, TreeMarginals, _linearized, _setup
from aidnav.estimation.smoother_aids import _M, _O
from aidnav.gravity import NormalField
from aidnav.ins import make_gravity_source, mechanize
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, initial_state, simulate_sensors, vehicle_aids
from aidnav.records import PositionFixes, Trajectory
from aidnav.units import EOTVOS, MGAL


def _linear_system(imu, init, fixes, baro, gradiometer, params, known=None, aids=()):
    """The smoother's graph linearized at the initial trajectory, its Bayes tree (multifrontal QR in
    the COLAMD ordering of the Gauss-Newton loop) and the variables' dimensions."""
    problem, graph, state, _ = _setup(imu, init, fixes, baro, gradiometer, params, known, aids)
    values = problem.values(state)
    gfg = _linearized(graph, problem.linear(state), values)
    tree = gfg.eliminateMultifrontal(gtsam.Ordering.ColamdGaussianFactorGraph(gfg), gtsam.EliminateQR)
    return problem, gfg, tree, values.dims()


def _dense_blocks(gfg, dims: dict):
    """Covariance blocks ``(a, b) -> P_ab`` of the dense inverse ``R^-1 R^-T`` of the whole whitened
    Jacobian (gtsam's ``jacobian()``: columns in ascending key order)."""
    A, _ = gfg.jacobian()
    keys = sorted(dims)
    start = dict(zip(keys, np.cumsum([0] + [dims[k] for k in keys]).tolist()))
    R_inv = np.linalg.inv(np.linalg.qr(A, mode="r"))
    P = R_inv @ R_inv.T
    return lambda a, b: P[start[a] : start[a] + dims[a], start[b] : start[b] + dims[b]]


def _worst_error(marg: TreeMarginals, block, keys, pairs=()) -> tuple[float, int]:
    """Largest error of the marginals (and of the pairs' cross-covariances) in units of the
    blocks' sigmas, and the key where it occurs."""
    sigma = lambda k: np.sqrt(np.diag(block(k, k)))  # noqa: E731
    errors = [(float(np.max(np.abs(marg.marginalCovariance(k) - block(k, k)) / np.outer(sigma(k), sigma(k)))), k) for k in keys]
    for a, b in pairs:
        a, b = int(a), int(b)
        errors.append((float(np.max(np.abs(marg.cross(a, b) - block(a, b)) / np.outer(sigma(a), sigma(b)))), a))
        errors.append((float(np.max(np.abs(marg.cross(b, a) - block(b, a)) / np.outer(sigma(b), sigma(a)))), b))
    return max(errors)


def test_tree_marginals_equal_the_dense_inverse_on_a_gradiometer_graph():
    """A 2 min gradiometer-mode record (navigation-grade IMU, baro, fixes at both ends, gradient
    links split through increments, a constant plus Gauss-Markov gradiometer bias): every
    variable's marginal, and the joint of each interval's first pose with its gravitation,
    equal the dense inverse to 1e-9 of the blocks' sigmas."""
    cfg = load_scenario("scenarios/free-inertial.toml", ["scenario.duration_s=120", "sensors.imu.preset=navigation-grade",
                                                       "sensors.baro.enabled=true", "sensors.gradiometer.noise_E_per_sqrt_hz=3.0"])  # fmt: skip
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    ref = data.truth_at_imu
    fixes = PositionFixes(ref.t_s[[0, -1]], ref.r_e[[0, -1]], np.full((2, 3), 0.5))
    start = StatePrior(float(ref.t_s[0]), ref.r_e[0], np.full(3, 0.5), ref.v_e[0], np.full(3, 0.01), ref.C_eb[0], np.full(3, 2e-5))
    known = KnownGravity(ref.t_s[[0, -1]], truth.field.gravitation(ref.r_e[[0, -1]]), np.full(2, 0.1 * MGAL))
    prm = SmootherParams(ImuNoise.from_imu_params(cfg.sensors.imu.spec), [start], gradient_noise_density=3.0 * EOTVOS,
                         gradiometer_bias_sigma=1.0 * EOTVOS, gradiometer_bias_gm_sigma=0.5 * EOTVOS)  # fmt: skip
    ins = mechanize(data.imu, initial_state(ref), make_gravity_source("normal"))
    problem, gfg, tree, dims = _linear_system(data.imu, ins, fixes, data.baro, data.gradiometer, prm, known)
    pairs = list(zip(problem.kX[:-1], problem.kG))
    worst, key = _worst_error(TreeMarginals(tree, dims, pairs), _dense_blocks(gfg, dims), sorted(dims), pairs)
    print(f"largest error {worst:.2g} sigma (at {gtsam.DefaultKeyFormatter(key)}) over {len(dims)} variables")
    assert len(dims) > 700  # 121 nodes
    assert worst < 1e-9


def ground_system(duration_s: float):
    """The graph of the aided smoother on the ground-vehicle drive (MEMS IMU, fixes, baro, ZUPT,
    ZARU, NHC, odometer, the odometer's scale and the NHC mounting as variables), linearized
    at an initial trajectory metres off the truth."""
    aids_list = '["baro", "fixes", "zupt", "zaru", "nhc", "odometer"]'
    cfg = load_scenario("scenarios/ground-vehicle.toml", [f"scenario.duration_s={duration_s}", "scenario.seed=11",
                                                          f'estimators.s={{kind="smoother", init="ekf", gravity="normal", aids={aids_list}}}'])  # fmt: skip
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    ref = data.truth_at_imu
    C_en0 = frames.C_en_at(ref.r_e[:1])[0]
    r0 = ref.r_e[0] + C_en0 @ np.array([0.7, -0.4, 1.5])
    prior = StatePrior(float(ref.t_s[0]), r0, np.array([1.0, 1.0, 2.0]), ref.v_e[0], np.full(3, 0.05), ref.C_eb[0], np.radians([0.1, 0.1, 1.0]))
    init = Trajectory(ref.t_s, ref.r_e + (r0 - ref.r_e[0]), ref.v_e, ref.C_eb)
    prm = SmootherParams(ImuNoise.from_imu_params(cfg.sensors.imu.spec), [prior], gravity_field=NormalField(), gravity_sigma_mps2=1e-6,
                         baro_noise_m=cfg.sensors.baro.noise_m, baro_bias_sigma_m=max(cfg.sensors.baro.bias_sigma_m, 1.0),
                         nhc_mounting_sigma=np.radians(1.0))  # fmt: skip
    aids, _ = vehicle_aids(cfg.estimators["s"], data)
    return _linear_system(data.imu, init, data.fixes, data.baro, None, prm, aids=aids)


def test_tree_marginals_equal_the_dense_inverse_on_the_ground_vehicle_graph():
    """The first 150 s of the ground-vehicle drive (a stop, corners, a fix outage), every
    variable (the nodes' and the aids' own: the odometer's scale, the NHC mounting): the
    marginals equal the dense inverse to 1e-9 of their sigmas."""
    problem, gfg, tree, dims = ground_system(150.0)
    worst, key = _worst_error(TreeMarginals(tree, dims), _dense_blocks(gfg, dims), sorted(dims))
    print(f"largest error {worst:.2g} sigma (at {gtsam.DefaultKeyFormatter(key)}) over {len(dims)} variables")
    assert problem.n > 150 and {_O(0), _M(0)} <= set(dims)
    assert worst < 1e-9


@pytest.mark.slow
def test_tree_marginals_equal_the_dense_inverse_over_the_whole_ground_vehicle_drive():
    """The ground-vehicle drive to the end of its last fix outage (421 nodes, about 8000
    unknowns; a recursion that hands covariances down the tree left this inverse by 4 % after
    300 nodes): the node marginals equal the dense inverse to 1e-9 of their sigmas."""
    problem, gfg, tree, dims = ground_system(420.0)
    worst, key = _worst_error(TreeMarginals(tree, dims), _dense_blocks(gfg, dims), sorted(dims))
    print(f"largest error {worst:.2g} sigma (at {gtsam.DefaultKeyFormatter(key)}) over {len(dims)} variables")
    assert problem.n > 400
    assert worst < 1e-9
