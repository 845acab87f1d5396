"""Tests of the report's linear boundary-value smoother (section 5.2 a, Stirling discretization)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from aidnav import frames
from aidnav.errors import ConfigError, DataError
from aidnav.estimation.bvp import inertial_inputs, solve_bvp
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth
from aidnav.sensors.ideal import ideal_imu
from aidnav.units import MGAL


@pytest.fixture(scope="module")
def truth():
    return build_truth(load_scenario("scenarios/free-inertial.toml", ["scenario.duration_s=600"]))


def _inputs(truth, h: float, duration_s: float = 600.0):
    t = np.arange(0.0, duration_s + 1e-9, h)
    m = truth.profile.motion(t)
    A, Gam = inertial_inputs(t, m.C_eb, ideal_imu(m, truth.field).f_b, truth.field.gradient(m.r_e))
    C_ie = frames.C_ie(t)
    R = np.einsum("nij,nj->ni", C_ie, m.r_e)
    G = np.einsum("nij,nj->ni", C_ie, truth.field.gravitation(m.r_e))
    return t, A, Gam, R, G


def _ends(R, sigma=1e-3):
    return {0: (R[0], np.full(3, sigma)), len(R) - 1: (R[-1], np.full(3, sigma))}


def test_noise_free_truth_to_second_order(truth):
    """Ideal accelerations and gradients of a manoeuvring 250 m/s flight, positions known at the
    ends: the error is Stirling's (order h^2), so halving the step quarters it."""
    errs = []
    for h in (1.0, 0.5):
        t, A, Gam, R, G = _inputs(truth, h)
        res = solve_bvp(t, A, Gam, 1e-5, 0.0, _ends(R), {0: (G[0], 1e-9)}, covariance=False)
        errs.append((np.abs(res.R_i - R).max(), np.abs(res.G_i - G).max()))
    (e1, g1), (e2, g2) = errs
    assert e1 < 1.0 and g1 < 0.1 * MGAL
    assert 3.0 < e1 / e2 < 5.0 and 3.0 < g1 / g2 < 5.0


def test_exact_on_consistent_data(truth):
    """Accelerations built from the truth's own second differences and gravity: the solution is
    the truth to rounding (both rules, the Earth's rotation of the field included)."""
    t, _, Gam, R, _ = _inputs(truth, 1.0, 300.0)
    P = frames.rotvec_to_dcm(np.array([0, 0, 7.292115e-5]))[0]
    for rule in ("trapezoid", "first-order"):
        Gp = P @ Gam[:-1] @ P.T
        Gb = 0.5 * (Gp + Gam[1:]) if rule == "trapezoid" else Gp
        G = np.empty_like(R)
        G[0] = np.array([1.0, -2.0, -9.8])
        for i in range(1, len(t)):
            G[i] = P @ G[i - 1] + Gb[i - 1] @ (R[i] - P @ R[i - 1])
        A = np.zeros_like(R)
        A[1:-1] = R[2:] - 2 * R[1:-1] + R[:-2] - G[1:-1]
        res = solve_bvp(t, A, Gam, 1e-6, 0.0, _ends(R), {0: (G[0], 1e-9)}, rule=rule, covariance=False)
        assert np.abs(res.R_i - R).max() < 1e-4
        assert np.abs(res.G_i - G).max() < 1e-10


def test_covariance_matches_monte_carlo(truth):
    """Noisy accelerations and end positions: the sample covariance of the solution over 400
    seeded runs matches the least-squares covariance (variance ratio inside chi-square bounds)."""
    t, A, Gam, R, G = _inputs(truth, 1.0, 120.0)
    sig_a, sig_r = 5e-3, 0.5
    res0 = solve_bvp(t, A, Gam, sig_a, 0.0, _ends(R, sig_r), {0: (G[0], 1e-9)})
    rng = np.random.default_rng(11)
    n_mc = 400
    k = len(t) // 2
    errs = []
    for _ in range(n_mc):
        An = A + rng.normal(0.0, sig_a, A.shape)
        known = {0: (R[0] + rng.normal(0, sig_r, 3), np.full(3, sig_r)), len(t) - 1: (R[-1] + rng.normal(0, sig_r, 3), np.full(3, sig_r))}
        errs.append(solve_bvp(t, An, Gam, sig_a, 0.0, known, {0: (G[0], 1e-9)}, covariance=False).R_i[k] - res0.R_i[k])
    errs = np.array(errs)
    var_mc = errs.var(axis=0, ddof=0) + 0.0
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], n_mc) / n_mc
    ratio = var_mc / np.diag(res0.P_R[k])
    assert np.all((ratio > lo) & (ratio < hi)), ratio
    # sigma peaks between the known ends
    s = np.linalg.norm(res0.sigma_R_m, axis=1)
    assert 0.3 < np.argmax(s) / len(s) < 0.7 and s.max() > 1.5 * s[0]


def test_bad_input(truth):
    t, A, Gam, R, G = _inputs(truth, 1.0, 20.0)
    with pytest.raises(DataError, match="equally spaced"):
        solve_bvp(np.r_[t[:-1], t[-1] + 0.5], A, Gam, 1e-5, 0.0, _ends(R), {0: (G[0], 1e-9)})
    with pytest.raises(DataError, match="known"):
        solve_bvp(t, A, Gam, 1e-5, 0.0, {0: (R[0], np.ones(3))}, {0: (G[0], 1e-9)})
    with pytest.raises(ConfigError, match="rule"):
        solve_bvp(t, A, Gam, 1e-5, 0.0, _ends(R), {0: (G[0], 1e-9)}, rule="simpson")
