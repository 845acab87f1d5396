"""The smoother's covariances: marginals read from one Bayes tree equal gtsam's Marginals."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from aidnav.estimation.smoother import (
    ImuNoise,
    KnownGravity,
    SmootherParams,
    StatePrior,
    TreeMarginals,
    _linearized,
    _setup,
    smooth,
)
from aidnav.ins import make_gravity_source, mechanize
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, initial_state, simulate_sensors
from aidnav.records import PositionFixes
from aidnav.sensors.imu import imu_params
from aidnav.units import EOTVOS, MGAL


@pytest.fixture(scope="module")
def gradiometer_problem():
    """A 1 min gradiometer-mode record: navigation-grade IMU, baro, fixes at both ends, biased gradiometer."""
    cfg = load_scenario("scenarios/free-inertial.toml", ["scenario.duration_s=60", "sensors.imu.preset=navigation-grade",
                                                       "sensors.baro.enabled=true", "sensors.gradiometer.noise_E_per_sqrt_Hz=3.0"])  # fmt: skip
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    ref = data.truth_at_imu
    fixes = PositionFixes(ref.t_s[[0, -1]], ref.r_e[[0, -1]], np.full((2, 3), 0.5))
    start = StatePrior(float(ref.t_s[0]), ref.r_e[0], np.full(3, 0.5), ref.v_e[0], np.full(3, 0.01), ref.C_eb[0], np.full(3, 2e-5))
    known = KnownGravity(ref.t_s[[0, -1]], truth.field.gravitation(ref.r_e[[0, -1]]), np.full(2, 0.1 * MGAL))
    prm = SmootherParams(ImuNoise.from_imu_params(imu_params(cfg.sensors.imu)), [start], gradient_noise_density=3.0 * EOTVOS,
                         gradiometer_bias_sigma=1.0 * EOTVOS, gradiometer_bias_gm_sigma=0.5 * EOTVOS)  # fmt: skip
    ins = mechanize(data.imu, initial_state(ref), make_gravity_source("normal"))
    return data, ins, fixes, prm, known


def test_tree_marginals_equal_gtsam_marginals(gradiometer_problem):
    """On the smoother's own graph (IMU factors, baro, gradient links split through increments,
    a Gauss-Markov gradiometer bias), linearized at the initial trajectory: every variable's
    marginal and the joint of each interval's first pose with its gravitation equal the dense
    QR inverse (``R^-1 R^-T`` of the whole whitened Jacobian) to 1e-9 of the blocks' sigmas,
    and gtsam's ISAM2 marginals (QR; gtsam's ``Marginals`` factorizes by Cholesky and declares
    this navigation-grade system indeterminate) to their precision."""
    data, ins, fixes, prm, known = gradiometer_problem
    problem, graph, state, _ = _setup(data.imu, ins, fixes, data.baro, data.gradiometer, prm, known, ())
    values = problem.values(state)
    linear = problem.linear(state)
    gfg = _linearized(graph, linear, values)
    tree = gfg.eliminateMultifrontal(gtsam.Ordering.ColamdGaussianFactorGraph(gfg), gtsam.EliminateQR)
    pairs = list(zip(problem.kX[:-1], problem.kG))
    ours = TreeMarginals(tree, values.dims(), pairs)
    # dense reference: columns of gtsam's Jacobian in ascending key order
    A, _ = gfg.jacobian()
    dims = values.dims()
    keys = sorted(dims)
    start = dict(zip(keys, np.cumsum([0] + [dims[k] for k in keys]).tolist()))
    R = np.linalg.qr(A, mode="r")
    R_inv = np.linalg.inv(R)
    P = R_inv @ R_inv.T
    block = lambda a, b: P[start[a] : start[a] + dims[a], start[b] : start[b] + dims[b]]  # noqa: E731
    prm_isam = gtsam.ISAM2Params()
    prm_isam.setFactorization("QR")
    isam = gtsam.ISAM2(prm_isam)
    full = gtsam.NonlinearFactorGraph(graph)
    frozen = gtsam.GaussianFactorGraph()
    for x in linear:
        x.add_to(frozen)
    for i in range(frozen.size()):
        full.add(gtsam.LinearContainerFactor(frozen.at(i), values))
    isam.update(full, values)

    def rel(a, b, ref):  # largest error in units of the blocks' sigmas
        return np.max(np.abs(a - ref) / np.sqrt(np.outer(np.diag(block(b[0], b[0])), np.diag(block(b[1], b[1])))))

    assert len(keys) > 350  # 61 nodes
    worst = max(rel(ours.marginalCovariance(k), (k, k), block(k, k)) for k in keys)
    worst_isam = max(rel(isam.marginalCovariance(k), (k, k), block(k, k)) for k in keys)
    worst_ours_isam = max(rel(ours.marginalCovariance(k), (k, k), isam.marginalCovariance(k)) for k in keys)
    for kx, kg in pairs:
        kx, kg = int(kx), int(kg)
        worst = max(worst, rel(ours.cross(kx, kg), (kx, kg), block(kx, kg)), rel(ours.cross(kg, kx), (kg, kx), block(kg, kx)))
    print(f"largest error in sigmas: ours {worst:.2g}, ISAM2 {worst_isam:.2g}, ours against ISAM2 {worst_ours_isam:.2g}")
    assert worst < 1e-9
    assert worst_ours_isam < max(10 * worst_isam, 1e-9)
