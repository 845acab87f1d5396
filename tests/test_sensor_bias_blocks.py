"""The EKF's baro and gradiometer bias blocks keep the constant part of the simulated biases.

The simulation draws each bias as a constant plus a stationary Gauss-Markov drift
(:mod:`aidnav.sensors.baro`, :mod:`aidnav.sensors.gradiometer`), so its variance is the same
at every time. The filter's prior of the bias it sees (the baro row, the gradiometer's
coupling into the gravity error) must stay so over many correlation times, not decay to the
drift alone.
"""

from __future__ import annotations

import numpy as np
import pytest

from aidnav.estimation.ekf import settings_from_config
from aidnav.estimation.error_model import ErrorModel, discretize
from aidnav.estimation.measurements import baro_height
from aidnav.estimation.states import BARO_BIAS_BLOCKS, GRADIOMETER_BIAS_BLOCKS
from aidnav.io.scenario import load_scenario

SCENARIO = "scenarios/cruise-gradiometer.toml"
R0 = np.array([4.2e6, 0.8e6, 4.7e6])
V0 = np.array([-120.0, 200.0, 60.0])


def bias_prior(settings, rows: np.ndarray, tau_s: float):
    """Covariance of ``rows @ x`` at 0 and after 10 correlation times without measurements."""
    layout = settings.layout
    F, G, Qc = ErrorModel(layout, settings.model).continuous(V0, np.eye(3), [0.0, 0.0, 9.8], np.zeros(3), np.zeros((3, 3)), np.eye(3))
    idx = np.flatnonzero(np.abs(rows).sum(axis=0))
    assert (F[np.ix_(idx, np.setdiff1d(np.arange(layout.size), idx))] == 0).all()  # the bias blocks evolve on their own
    Phi, Qd = discretize(F[np.ix_(idx, idx)], G[idx], Qc, 10.0 * tau_s)
    P0 = settings.initial_covariance[np.ix_(idx, idx)]
    M = rows[:, idx]
    return M @ P0 @ M.T, M @ (Phi @ P0 @ Phi.T + Qd) @ M.T


def test_baro_bias_prior_keeps_its_constant_part():
    cfg = load_scenario(SCENARIO, ["sensors.baro.bias_m=-5.0"])
    b = cfg.sensors.baro
    settings = settings_from_config(cfg.estimators["ekf-gradiometer"], cfg.sensors)
    assert all(name in settings.layout for name in BARO_BIAS_BLOCKS)
    H = baro_height(settings.layout, 0.0, R0, V0, 0.0, 1000.0, 0.1, 0.0).H
    H[0, settings.layout.slice("pos")] = 0.0  # the bias part of the row
    var0, var = bias_prior(settings, H, b.bias_tau_s)
    assert np.sqrt(var0[0, 0]) == pytest.approx(np.hypot(b.bias_m, b.bias_sigma_m), rel=1e-12)
    assert var[0, 0] == pytest.approx(var0[0, 0], rel=1e-9)  # today's single Gauss-Markov block: 2 m of 5.4 m left


def test_gradiometer_bias_prior_keeps_its_constant_part():
    cfg = load_scenario(SCENARIO)
    settings = settings_from_config(cfg.estimators["ekf-gradiometer"], cfg.sensors)
    layout = settings.layout
    assert all(name in layout for name in GRADIOMETER_BIAS_BLOCKS)
    F, _, _ = ErrorModel(layout, settings.model).continuous(V0, np.eye(3), [0.0, 0.0, 9.8], np.zeros(3), np.zeros((3, 3)), np.eye(3))
    rows = np.zeros((3, layout.size))
    g = layout.slice("gravity")
    for name in GRADIOMETER_BIAS_BLOCKS:  # the gravity error grows with their sum, dGamma v
        rows[:, layout.slice(name)] = F[g, layout.slice(name)]
    np.testing.assert_array_equal(*(F[g, layout.slice(name)] for name in GRADIOMETER_BIAS_BLOCKS))
    var0, var = bias_prior(settings, rows, cfg.sensors.gradiometer.gm_tau_s)
    np.testing.assert_allclose(var, var0, rtol=1e-9)  # today's single Gauss-Markov block: only the drift is left
