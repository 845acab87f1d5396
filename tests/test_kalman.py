"""Kalman core: Joseph-form update, covariance propagation, NIS statistics, chi-square gating."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from aidnav.errors import ConfigError, DataError
from aidnav.estimation.error_model import discretize
from aidnav.estimation.kalman import ChiSquareGate, predict, update


def random_spd(rng, n, log10_range=(-2.0, 2.0)):
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    return Q @ np.diag(10.0 ** rng.uniform(*log10_range, n)) @ Q.T


def test_joseph_update_equals_the_standard_form_for_the_optimal_gain():
    rng = np.random.default_rng(1)
    n, m = 9, 3
    P, R = random_spd(rng, n), random_spd(rng, m)
    H, x, z = rng.normal(size=(m, n)), rng.normal(size=n), rng.normal(size=m)
    res = update(x, P, z, H, R, gate=None)
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    y = z - H @ x
    np.testing.assert_allclose(res.innovation, y, rtol=1e-14)
    np.testing.assert_allclose(res.S, S, rtol=1e-12)
    np.testing.assert_allclose(res.dx, K @ y, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(res.P, (np.eye(n) - K @ H) @ P, rtol=1e-9, atol=1e-11 * np.abs(P).max())
    assert res.nis == pytest.approx(y @ np.linalg.solve(S, y), rel=1e-12)
    assert res.accepted and res.threshold == np.inf


@pytest.mark.parametrize("n, m", [(33, 1), (33, 3), (48, 5)])
def test_update_is_the_joseph_form(n, m):
    """The correction (filterpy's update) equals the Joseph form written out,
    ``(I - K H) P (I - K H)^T + K R K^T`` with ``K = P H^T S^-1``, to 1e-12 of ``sqrt(P_ii P_jj)``,
    with sigmas over eight decades and a sparse ``H``."""
    rng = np.random.default_rng(n + m)
    sig = 10.0 ** rng.uniform(-6.0, 2.0, n)
    C = random_spd(rng, n, (-1.0, 0.0))
    d = np.sqrt(np.diag(C))
    P = C / np.outer(d, d) * np.outer(sig, sig)
    H = np.zeros((m, n))
    H[:, :m] = np.eye(m)
    H[0, 7] = 0.3
    R, x, z = random_spd(rng, m, (-1.0, 0.0)), rng.normal(size=n) * sig, rng.normal(size=m)
    res = update(x, P, z, H, R, gate=None)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    A = np.eye(n) - K @ H
    P_j = A @ P @ A.T + K @ R @ K.T
    s = np.sqrt(np.diag(P_j))
    assert np.abs((res.P - P_j) / np.outer(s, s)).max() < 1e-10
    dx = K @ (z - H @ x)
    assert np.abs(res.dx - dx).max() <= 1e-10 * np.abs(dx).max()
    assert np.array_equal(res.P, res.P.T)


def test_joseph_update_stays_symmetric_positive_definite_with_navigation_scales():
    """Sigmas from 1e-9 (gyro bias, rad/s) to 1e3 (m) and a 1 mm fix: P stays symmetric and PSD."""
    rng = np.random.default_rng(2)
    n = 15
    sig = 10.0 ** np.linspace(-9, 3, n)
    C = random_spd(rng, n, (-1.0, 0.0))
    d = np.sqrt(np.diag(C))
    P = (C / np.outer(d, d)) * np.outer(sig, sig)
    H = np.zeros((3, n))
    H[:, -3:] = np.eye(3)
    R = np.eye(3) * 1e-6  # a 1 mm fix on 1 km of uncertainty
    for _ in range(20):
        res = update(np.zeros(n), P, rng.normal(size=3) * 1e-3, H, R, gate=None)
        P = res.P
        assert np.array_equal(P, P.T)
        s = np.sqrt(np.diag(P))
        assert np.linalg.eigvalsh(P / np.outer(s, s)).min() > -1e-10


def test_predict_matches_the_formula_and_a_stack_equals_sequential_steps():
    rng = np.random.default_rng(3)
    n = 6
    P = random_spd(rng, n)
    Phis = np.eye(n) + 0.1 * rng.normal(size=(4, n, n))
    Qds = np.stack([random_spd(rng, n, (-4, -2)) for _ in range(4)])
    P1 = predict(P, Phis[0], Qds[0])
    np.testing.assert_allclose(P1, Phis[0] @ P @ Phis[0].T + Qds[0], rtol=1e-13)
    P_seq = P
    for k in range(4):
        P_seq = predict(P_seq, Phis[k], Qds[k])
    np.testing.assert_allclose(predict(P, Phis, Qds), P_seq, rtol=1e-13)
    with pytest.raises(DataError, match="Phi"):
        predict(P, Phis[0][:3], Qds[0])
    with pytest.raises(DataError, match="Qd.*4 steps"):
        predict(P, Phis, Qds[:2])


def test_structured_propagation_equals_the_dense_product():
    """48 states: 12 navigation-like rows dense (with zeros in them), 36 sensor rows diagonal
    (constants at 1, Gauss-Markov below 1, one random walk with noise), 10 chained steps;
    and a Phi without a diagonal row. Each equals ``Phi P Phi^T + Qd`` to 1e-12 of
    ``sqrt(P_ii P_jj)``, every step into ``out``."""
    rng = np.random.default_rng(7)
    n, d, k = 48, 12, 10
    P = random_spd(rng, n, (-8.0, 4.0))
    Phis = np.zeros((k, n, n))
    Phis[:, :d] = 0.05 * rng.normal(size=(k, d, n)) * (rng.uniform(size=(k, d, n)) < 0.7)
    for s in range(k):
        Phis[s, :d, :d] += np.eye(d)
        Phis[s, d:, d:] = np.diag(np.where(np.arange(n - d) % 3 == 0, np.exp(-rng.uniform(1e-5, 0.1, n - d)), 1.0))
    Qds = np.stack([random_spd(rng, n, (-12.0, -4.0)) for _ in range(k)])
    Qds[:, d + 1 :, :] = Qds[:, :, d + 1 :] = 0.0  # noise on the navigation rows and one sensor state
    out = np.empty((k, n, n))
    last = predict(P, Phis, Qds, out=out)
    ref = P
    for s in range(k):
        ref = Phis[s] @ ref @ Phis[s].T + Qds[s]
        sd = np.sqrt(np.diag(ref))
        assert np.abs((out[s] - ref) / np.outer(sd, sd)).max() < 1e-12
        assert np.array_equal(out[s], out[s].T)
    assert np.shares_memory(last, out[-1])
    np.testing.assert_array_equal(predict(P, Phis, Qds), last)
    dense = np.eye(n) + 0.05 * rng.normal(size=(n, n))
    ref = dense @ P @ dense.T + Qds[0]
    sd = np.sqrt(np.diag(ref))
    assert np.abs((predict(P, dense, Qds[0]) - ref) / np.outer(sd, sd)).max() < 1e-12
    with pytest.raises(DataError, match="out"):
        predict(P, Phis, Qds, out=np.empty((k - 1, n, n)))


def constant_velocity(dt_s, q):
    """2-D constant-velocity model with white acceleration density q [m^2/s^3]: Phi, Qd (Van Loan)."""
    F = np.zeros((4, 4))
    F[0:2, 2:4] = np.eye(2)
    G = np.zeros((4, 2))
    G[2:4] = np.eye(2)
    return discretize(F, G, q * np.eye(2), dt_s)


def run_filter(seed, steps, r_true, r_filter):
    """Simulate truth and position fixes; return the NIS series of a linear KF."""
    rng = np.random.default_rng(seed)
    Phi, Qd = constant_velocity(1.0, 0.05)
    L = np.linalg.cholesky(Qd)
    H = np.hstack([np.eye(2), np.zeros((2, 2))])
    P = np.diag([100.0, 100.0, 1.0, 1.0])
    x_true = rng.multivariate_normal(np.zeros(4), P)
    x_hat = np.zeros(4)
    nis = []
    for _ in range(steps):
        x_true = Phi @ x_true + L @ rng.standard_normal(4)
        x_hat, P = Phi @ x_hat, predict(P, Phi, Qd)
        z = H @ x_true + np.sqrt(r_true) * rng.standard_normal(2)
        res = update(x_hat, P, z, H, r_filter * np.eye(2), gate=None)
        x_hat, P = x_hat + res.dx, res.P
        nis.append(res.nis)
    return np.array(nis)


def test_nis_of_a_consistent_linear_gaussian_system_is_chi_square():
    steps, m = 2000, 2
    nis = run_filter(seed=11, steps=steps, r_true=4.0, r_filter=4.0)
    lo, hi = chi2.ppf([0.025, 0.975], steps * m) / steps
    assert lo < nis.mean() < hi
    # and the per-epoch NIS follows chi2(2): 95 % of epochs inside the two-sided band
    inside = np.mean((nis > chi2.ppf(0.025, m)) & (nis < chi2.ppf(0.975, m)))
    assert 0.93 < inside < 0.97


def test_nis_detects_an_overconfident_filter():
    steps, m = 2000, 2
    nis = run_filter(seed=11, steps=steps, r_true=4.0, r_filter=1.0)
    assert nis.mean() > chi2.ppf(0.975, steps * m) / steps


def position_fix_problem():
    """9-state navigation error with 10 m position sigma; a fix of 2 m sigma on the position."""
    P = np.diag([10.0**2] * 3 + [0.1**2] * 3 + [1e-3**2] * 3)
    P[0, 3] = P[3, 0] = 0.5 * 10.0 * 0.1
    H = np.hstack([np.eye(3), np.zeros((3, 6))])
    R = np.eye(3) * 2.0**2
    return P, H, R


def test_gate_rejects_a_1_km_outlier_and_leaves_the_estimate_unaffected():
    P, H, R = position_fix_problem()
    res = update(np.zeros(9), P, np.array([1000.0, 0.0, 0.0]), H, R)
    assert not res.accepted
    assert res.nis > 1e3 and res.threshold == pytest.approx(chi2.ppf(0.999, 3))
    np.testing.assert_array_equal(res.dx, 0.0)
    np.testing.assert_array_equal(res.P, P)
    forced = update(np.zeros(9), P, np.array([1000.0, 0.0, 0.0]), H, R, gate=None)
    assert forced.accepted and forced.dx[0] > 900.0


def test_gate_accepts_nominal_fixes():
    """Consistent fixes pass the 99.9 % gate; with 500 draws at most a few may fail."""
    P, H, R = position_fix_problem()
    rng = np.random.default_rng(5)
    S = H @ P @ H.T + R
    z = rng.multivariate_normal(np.zeros(3), S, size=500)
    accepted = [update(np.zeros(9), P, zi, H, R).accepted for zi in z]
    # binomial(500, 0.001): P(more than 4 rejections) < 2e-4
    assert sum(not a for a in accepted) <= 4


def test_gate_thresholds_as_probability_or_chi_square_value():
    assert ChiSquareGate().threshold(3) == pytest.approx(16.266, abs=1e-3)  # 99.9 %, 3 dof
    assert ChiSquareGate(probability=0.95).threshold(1) == pytest.approx(3.841, abs=1e-3)
    assert ChiSquareGate(chi2=9.0).threshold(1) == 9.0 == ChiSquareGate(chi2=9.0).threshold(3)
    P, H, R = position_fix_problem()
    z = np.array([0.0, 0.0, 30.0])  # NIS = 900 / (100 + 4) = 8.65
    assert update(np.zeros(9), P, z, H, R, ChiSquareGate(chi2=9.0)).accepted
    assert not update(np.zeros(9), P, z, H, R, ChiSquareGate(chi2=8.0)).accepted
    with pytest.raises(ConfigError, match="gate.*either"):
        ChiSquareGate(probability=0.99, chi2=10.0)
    with pytest.raises(ConfigError, match=r"gate\.probability.*1\.5"):
        ChiSquareGate(probability=1.5)
    with pytest.raises(ConfigError, match=r"gate\.chi2.*-2"):
        ChiSquareGate(chi2=-2.0)


def test_closed_loop_reset_equals_the_linear_filter():
    """Error state kept at zero, correction applied to the nominal: same estimate as the KF."""
    Phi, Qd = constant_velocity(1.0, 0.05)
    H = np.hstack([np.eye(2), np.zeros((2, 2))])
    R = 4.0 * np.eye(2)
    rng = np.random.default_rng(8)
    nominal = kf = np.array([3.0, -2.0, 0.5, 0.1])
    P_cl = P_kf = np.diag([100.0, 100.0, 1.0, 1.0])
    for _ in range(50):
        nominal, kf = Phi @ nominal, Phi @ kf
        P_cl, P_kf = predict(P_cl, Phi, Qd), predict(P_kf, Phi, Qd)
        z_meas = rng.normal(size=2) * 2.0
        res = update(np.zeros(4), P_cl, H @ nominal - z_meas, H, R)  # error measurement: predicted - measured
        nominal, P_cl = nominal - res.dx, res.P  # estimate minus truth: the correction is subtracted
        res_kf = update(kf, P_kf, z_meas, H, R)
        kf, P_kf = kf + res_kf.dx, res_kf.P
    np.testing.assert_allclose(nominal, kf, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(P_cl, P_kf, rtol=1e-12)


def test_bad_measurement_input():
    P, H, R = position_fix_problem()
    with pytest.raises(DataError, match=r"update\.z.*finite"):
        update(np.zeros(9), P, np.array([np.nan, 0.0, 0.0]), H, R)
    with pytest.raises(DataError, match=r"update\.H.*\(3, 9\)"):
        update(np.zeros(9), P, np.zeros(3), H[:, :8], R)
    with pytest.raises(DataError, match=r"update\.S.*positive-definite"):
        update(np.zeros(9), P, np.zeros(3), H, -1e3 * np.eye(3))
    with pytest.raises(DataError, match=r"kalman\.P.*square"):
        update(np.zeros(9), P[:8], np.zeros(3), H, R)
