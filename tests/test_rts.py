"""RTS smoother: the backward pass against the batch least-squares solution of a random
linear-Gaussian system (open and closed loop, sequential updates, semi-definite priors), and on
the closed-loop EKF with sparse fixes: smoothed sigmas below the filter's and equal at the end,
largest inside the gaps, the errors consistent with them (NEES band over seeds) and much smaller
than the filter's, random constants estimated once for the whole run through all the closed-loop
resets; storing the record does not change the filter.

The EKF scenario is the first 10 min of ``scenarios/cruise-fixes.toml`` (ekf-gradiometer, baro)
with 0.1 m fixes every 200 s, started from the perturbed initial state as the pipeline does.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats
from scipy.linalg import expm

from aidnav import frames
from aidnav.analysis.consistency import chi2_band, nees
from aidnav.errors import DataError, EstimationError
from aidnav.estimation.ekf import run_ekf, settings_from_config
from aidnav.estimation.gravity_products import filter_gravity_products
from aidnav.estimation.rts import rts_backward, rts_smooth
from aidnav.estimation.smoothing_record import _StepLog
from aidnav.io.scenario import load_scenario
from aidnav.gravity import NormalField, disturbance, gravity
from aidnav.pipeline import build_truth, gravity_source, perturbed_initial, rngs, simulate_sensors
from aidnav.units import MGAL

SCENARIO = "scenarios/cruise-fixes.toml"
GAPS = ["scenario.duration_s=600", "sensors.fixes.interval_s=200", "sensors.fixes.sigma_m=0.1"]
SEEDS = (11, 12, 13, 14)


# --------------------------------------------------------------------------- linear-Gaussian oracle


def random_system(rng, n=4, N=40):
    """A random stable-ish linear system with inputs, process noise and 0-2 measurements per node."""
    Phi = np.array([expm(0.15 * rng.standard_normal((n, n))) for _ in range(N - 1)])
    Q = []
    for _ in range(N - 1):
        L = 0.1 * rng.standard_normal((n, n))
        Q.append(L @ L.T + 1e-3 * np.eye(n))
    L0 = rng.standard_normal((n, n))
    P0 = L0 @ L0.T + 0.1 * np.eye(n)
    m0 = rng.standard_normal(n)
    s = [m0 + np.linalg.cholesky(P0) @ rng.standard_normal(n)]
    for k in range(N - 1):
        s.append(Phi[k] @ s[-1] + np.linalg.cholesky(Q[k]) @ rng.standard_normal(n))
    meas = []  # (node, H, R, y)
    for k in range(N):
        for _ in range(rng.choice(3, p=[0.4, 0.4, 0.2])):
            m = int(rng.integers(1, 3))
            H = rng.standard_normal((m, n))
            Lr = 0.3 * rng.standard_normal((m, m))
            R = Lr @ Lr.T + 0.05 * np.eye(m)
            meas.append((k, H, R, H @ s[k] + np.linalg.cholesky(R) @ rng.standard_normal(m)))
    return Phi, np.array(Q), m0, P0, meas


def closed_loop_filter(Phi, Q, m0, P0, meas, reset, all_nodes):
    """Kalman filter of the error ``e = nominal - s`` with the closed-loop reset of the components
    ``reset`` after every update (as the EKF does); returns the nominal and what rts_backward needs."""
    N, n = len(Phi) + 1, len(m0)
    nominal, x, P = m0.copy(), np.zeros(n), P0.copy()
    out = {"nom": [], "x": [], "P": [], "nodes": [], "x_pred": [], "P_pred": []}
    for k in range(N):
        if k > 0:
            nominal, x, P = Phi[k - 1] @ nominal, Phi[k - 1] @ x, Phi[k - 1] @ P @ Phi[k - 1].T + Q[k - 1]
        here = [mm for mm in meas if mm[0] == k]
        x_prior, P_prior, c_total = x.copy(), P.copy(), np.zeros(n)
        for _, H, R, y in here:
            z = H @ nominal - y  # predicted minus measured = H e - v
            S = H @ P @ H.T + R
            K = np.linalg.solve(S, H @ P).T
            x = x + K @ (z - H @ x)
            IKH = np.eye(n) - K @ H
            P = IKH @ P @ IKH.T + K @ R @ K.T
            c = np.zeros(n)
            c[list(reset)] = x[list(reset)]
            nominal, x = nominal - c, x - c  # the next measurement of the node sees the reset nominal
            c_total += c
        if k > 0 and (here or all_nodes):
            out["nodes"].append(k)
            out["x_pred"].append(x_prior - c_total)
            out["P_pred"].append(P_prior)
        out["nom"].append(nominal)
        out["x"].append(x)
        out["P"].append(P)
    return {key: np.array(v) for key, v in out.items()}


def batch_solution(Phi, Q, m0, P0, meas):
    """Mean and covariance of all states given all measurements: the normal equations of the
    full least-squares problem (prior, dynamics, measurements), solved densely."""
    N, n = len(Phi) + 1, len(m0)
    J = np.zeros((N * n, N * n))
    h = np.zeros(N * n)

    def blk(k):
        return slice(k * n, (k + 1) * n)

    P0i = np.linalg.inv(P0)
    J[blk(0), blk(0)] += P0i
    h[blk(0)] += P0i @ m0
    for k in range(N - 1):
        Qi = np.linalg.inv(Q[k])
        A = Phi[k]
        J[blk(k), blk(k)] += A.T @ Qi @ A
        J[blk(k + 1), blk(k + 1)] += Qi
        J[blk(k), blk(k + 1)] -= A.T @ Qi
        J[blk(k + 1), blk(k)] -= Qi @ A
    for k, H, R, y in meas:
        Ri = np.linalg.inv(R)
        J[blk(k), blk(k)] += H.T @ Ri @ H
        h[blk(k)] += H.T @ Ri @ y
    cov = np.linalg.inv(J)
    mean = cov @ h
    return mean.reshape(N, n), np.array([cov[blk(k), blk(k)] for k in range(N)])


@pytest.mark.parametrize("reset, all_nodes", [((), True), ((), False), ((0, 2), False), ((0, 1, 2, 3), False)])
@pytest.mark.parametrize("seed", [1, 2])
def test_backward_pass_equals_the_batch_least_squares_solution(seed, reset, all_nodes):
    """Open loop and closed loop (some or all components reset after every update, several
    updates at one node): nominal minus smoothed error is the batch mean, the smoothed covariance
    the batch covariance, to 1e-9 relative."""
    rng = np.random.default_rng(seed)
    Phi, Q, m0, P0, meas = random_system(rng)
    f = closed_loop_filter(Phi, Q, m0, P0, meas, reset, all_nodes)
    nodes = None if all_nodes else f["nodes"]
    x_s, P_s, var_s = rts_backward(f["x"], f["P"], Phi, f["x_pred"], f["P_pred"], nodes)
    mean, cov = batch_solution(Phi, Q, m0, P0, meas)
    est = f["nom"] - x_s
    np.testing.assert_allclose(est, mean, rtol=0, atol=1e-9 * np.abs(mean).max())
    np.testing.assert_allclose(P_s, cov, rtol=0, atol=1e-9 * np.abs(cov).max())
    np.testing.assert_allclose(var_s, np.einsum("kii->ki", cov), rtol=1e-9)
    # the filter itself is the batch solution at the last node only
    np.testing.assert_allclose(f["nom"][-1] - f["x"][-1], mean[-1], rtol=0, atol=1e-9 * np.abs(mean).max())
    assert np.abs(f["nom"][0] - f["x"][0] - mean[0]).max() > 1e-6


def test_block_of_the_smoothed_covariance_is_the_block_of_the_full_one():
    rng = np.random.default_rng(3)
    Phi, Q, m0, P0, meas = random_system(rng)
    f = closed_loop_filter(Phi, Q, m0, P0, meas, (1,), False)
    args = (f["x"], f["P"], Phi, f["x_pred"], f["P_pred"], f["nodes"])
    _, P_full, _ = rts_backward(*args)
    _, P_blk, _ = rts_backward(*args, cov_block=slice(1, 3))
    np.testing.assert_array_equal(P_blk, P_full[:, 1:3, 1:3])


@pytest.mark.parametrize("kind", ["zero", "duplicate"])
def test_semi_definite_priors_give_the_smoother_of_the_reduced_system(kind):
    """A fifth component with zero variance (a known constant) or an exact copy of the first
    (a singular prior): the other four are smoothed exactly as without it, the fifth stays known
    or stays the copy."""
    rng = np.random.default_rng(4)
    Phi, Q, m0, P0, meas = random_system(rng)
    f = closed_loop_filter(Phi, Q, m0, P0, meas, (), False)
    ref_x, ref_P, _ = rts_backward(f["x"], f["P"], Phi, f["x_pred"], f["P_pred"], f["nodes"])
    T = np.vstack([np.eye(4), np.zeros((1, 4)) if kind == "zero" else np.eye(4)[:1]])  # augmented = T @ reduced
    aug = lambda a: np.einsum("ij,kj->ki", T, a)  # noqa: E731
    aug_P = lambda a: T @ a @ T.T  # noqa: E731
    Phi5 = np.zeros((len(Phi), 5, 5))
    Phi5[:, :4, :4] = Phi
    if kind == "zero":
        Phi5[:, 4, 4] = 1.0
    else:
        Phi5[:, 4, :4] = Phi[:, 0, :]
    x_s, P_s, _ = rts_backward(aug(f["x"]), aug_P(f["P"]), Phi5, aug(f["x_pred"]), aug_P(f["P_pred"]), f["nodes"])
    np.testing.assert_allclose(x_s, aug(ref_x), rtol=0, atol=1e-9 * np.abs(ref_x).max())
    np.testing.assert_allclose(P_s, aug_P(ref_P), rtol=0, atol=1e-9 * np.abs(ref_P).max())


def test_bad_input_gives_a_clear_error():
    rng = np.random.default_rng(5)
    Phi, Q, m0, P0, meas = random_system(rng, N=6)
    f = closed_loop_filter(Phi, Q, m0, P0, meas, (), True)
    with pytest.raises(DataError, match="rts.Phi"):
        rts_backward(f["x"], f["P"], Phi[1:], f["x_pred"], f["P_pred"])
    with pytest.raises(DataError, match="pred_nodes"):
        rts_backward(f["x"], f["P"], Phi, f["x_pred"], f["P_pred"], np.arange(5, 0, -1))


# --------------------------------------------------------------------------- on the closed-loop EKF


@functools.cache
def truth_of_the_gaps_scenario():
    return build_truth(load_scenario(SCENARIO, GAPS))  # the seed changes only the sensor errors


def ekf_run(seed: int, *, store_smoothing: bool = True):
    cfg = load_scenario(SCENARIO, [*GAPS, f"scenario.seed={seed}"])
    truth = truth_of_the_gaps_scenario()
    data = simulate_sensors(cfg, truth)
    est = cfg.estimators["ekf-gradiometer"]
    settings = settings_from_config(est, cfg.sensors)
    ref = data.truth_at_imu
    initial = perturbed_initial(ref, settings.initial_covariance[:9, :9], est.initial_error_scale * rngs(seed)["init"].standard_normal(9))
    res = run_ekf(
        data.imu, initial, gravity_source(est, truth, data), settings,
        fixes=data.fixes, baro=data.baro, gradiometer=data.gradiometer, store_smoothing=store_smoothing,
    )  # fmt: skip
    return res, data


def nav_errors(res, data):
    ref = data.truth_at_imu
    k = res.k
    psi = -frames.dcm_to_rotvec(res.trajectory.C_eb @ np.swapaxes(ref.C_eb[k], 1, 2))
    return np.hstack([res.trajectory.r_e - ref.r_e[k], res.trajectory.v_e - ref.v_e[k], psi])


@pytest.fixture(scope="module")
def runs():
    out = []
    for seed in SEEDS:
        filt, data = ekf_run(seed)
        out.append((filt, rts_smooth(filt), data))
    return out


def test_storing_the_record_leaves_the_filter_bit_identical(runs):
    with_record, _, _ = runs[0]
    plain, _ = ekf_run(SEEDS[0], store_smoothing=False)
    assert plain.smoothing is None and with_record.smoothing is not None
    for name in ("r_e", "v_e", "C_eb", "t_s"):
        np.testing.assert_array_equal(getattr(plain.trajectory, name), getattr(with_record.trajectory, name))
    for name in ("k", "P_nav", "sigma", "estimate"):
        np.testing.assert_array_equal(getattr(plain, name), getattr(with_record, name))
    for name in ("t_s", "innovation", "nis", "accepted"):
        np.testing.assert_array_equal(getattr(plain.innovations, name), getattr(with_record.innovations, name))


def test_smoothed_sigmas_are_below_the_filter_sigmas_and_equal_at_the_end(runs):
    for filt, smooth, _ in runs:
        assert (smooth.sigma <= filt.sigma * (1.0 + 1e-9) + 1e-300).all()
        np.testing.assert_array_equal(smooth.sigma[-1], filt.sigma[-1])
        np.testing.assert_array_equal(smooth.P_nav[-1], filt.P_nav[-1])
        np.testing.assert_array_equal(smooth.k, filt.k)
        assert smooth.innovations is filt.innovations
        # the fixes improve the filter only forward: early in each gap the smoother is far better
        assert np.median(smooth.sigma[:, 0] / filt.sigma[:, 0]) < 0.5


def test_smoothed_position_sigma_peaks_inside_the_gaps(runs):
    """0.1 m fixes every 200 s: the filter's position sigma is largest just before each fix,
    the smoother's in the inner 60 % of the gap and clearly above its values at the fixes."""
    filt, smooth, data = runs[0]
    t = smooth.trajectory.t_s
    sig_s = np.sqrt(np.einsum("kii->k", smooth.P_nav[:, :3, :3]))
    sig_f = np.sqrt(np.einsum("kii->k", filt.P_nav[:, :3, :3]))
    fix_t = data.fixes.t_s
    assert len(fix_t) == 4
    for t0, t1 in zip(fix_t[:-1], fix_t[1:]):
        gap = np.flatnonzero((t >= t0) & (t <= t1))
        i = gap[np.argmax(sig_s[gap])]
        assert t0 + 0.2 * (t1 - t0) < t[i] < t1 - 0.2 * (t1 - t0)
        assert sig_s[i] > 1.3 * max(sig_s[gap[0]], sig_s[gap[-1]])
        assert t[gap[np.argmax(sig_f[gap])]] > t1 - 1.0


def test_smoothed_errors_are_consistent_and_much_smaller_than_the_filter_errors(runs):
    """Mean NEES over nodes and 4 seeds inside the 4-run 99 % chi-square band (9 navigation states
    and the 3 position states; averaging over correlated nodes only narrows the spread), and the
    3-D position RMS at most half the filter's."""
    nees9, nees3 = [], []
    for filt, smooth, data in runs:
        e = nav_errors(smooth, data)
        nees9.append(nees(e, smooth.P_nav))
        nees3.append(nees(e[:, :3], smooth.P_nav[:, :3, :3]))
        rms = {name: np.sqrt(np.mean(np.sum(nav_errors(r, data)[:, :3] ** 2, axis=1))) for name, r in (("f", filt), ("s", smooth))}
        assert rms["s"] < 0.5 * rms["f"]
        # and the smoothed RMS is what its covariance says (3 sigma of the time-averaged trace)
        assert rms["s"] < 3.0 * np.sqrt(np.mean(np.einsum("kii->k", smooth.P_nav[:, :3, :3])))
    lo, hi = chi2_band(9, len(runs), 0.99)
    assert lo <= np.mean(nees9) <= hi
    lo, hi = chi2_band(3, len(runs), 0.99)
    assert lo <= np.mean(nees3) <= hi


@pytest.mark.parametrize("block", ["accel_scale", "gyro_scale", "accel_misalignment", "gyro_misalignment"])
def test_the_smoothed_estimate_of_a_random_constant_is_the_final_filter_estimate(runs, block):
    """A constant sensor error (no process noise) is one unknown for the whole run: its smoothed
    estimate (compensation plus smoothed error) and sigma are the filter's last ones at every node,
    through all the closed-loop resets; the filter's own estimate moves over the run."""
    filt, smooth, _ = runs[0]
    idx = [i for i, label in enumerate(filt.labels) if label.startswith(block + ".")]
    sig = filt.sigma[-1, idx]
    assert (np.abs(smooth.estimate[:, idx] - filt.estimate[-1, idx]) <= 1e-8 * sig).all()
    assert (np.abs(smooth.sigma[:, idx] - sig) <= 1e-8 * sig).all()
    assert (np.abs(filt.estimate[:, idx] - filt.estimate[-1, idx]) > 0.03 * sig).any()


def test_the_record_recomputes_the_filter_covariances_bit_for_bit_and_smooths_as_the_dense_pass(runs):
    """The compact record (covariances only at kept nodes, sparse transitions) rebuilds the
    filter's covariance of every node exactly (its navigation block and sigmas are in the result),
    and the stretch-wise smoother equals the dense backward pass over the rebuilt arrays to 1e-9,
    in a quarter of the dense record's memory."""
    filt, smooth, _ = runs[0]
    rec = filt.smoothing
    N, n = rec.x.shape
    P, Phi = np.empty((N, n, n)), np.empty((N - 1, n, n))
    kept = rec.kept_nodes.tolist()
    assert len(kept) < N
    for a, b in zip(kept[:-1], kept[1:]):
        P[a : b + 1], Phi[a:b] = rec.stretch(a, b)
    np.testing.assert_array_equal(P[:, :9, :9], filt.P_nav)
    np.testing.assert_array_equal(np.sqrt(np.maximum(np.einsum("kii->ki", P), 0.0)), filt.sigma)
    P_prior = np.array([rec.prior(m) for m in range(len(rec.update_nodes))])
    x_s, P_s, var = rts_backward(rec.x, P, Phi, rec.x_prior - rec.reset, P_prior, rec.update_nodes, cov_block=slice(0, 9))
    np.testing.assert_allclose(smooth.P_nav, P_s, rtol=0, atol=1e-9 * np.abs(P_s).max())
    np.testing.assert_allclose(smooth.sigma, np.sqrt(var), rtol=1e-9)
    assert (np.abs((smooth.estimate - filt.estimate) - (x_s - rec.x)) <= 1e-9 * smooth.sigma.max(axis=0)).all()
    assert rec.nbytes < 0.25 * (2 * N * n * n * 8)


@pytest.mark.parametrize("symmetric", [False, True])
def test_sparse_steps_give_back_the_stored_matrices(symmetric):
    """Chunks of sparse stacks (one pattern per chunk, shared when equal), read across chunk borders."""
    rng = np.random.default_rng(6)
    n, chunks = 5, []
    for L in (3, 1, 4):
        A = rng.standard_normal((L, n, n)) * (rng.random((n, n)) < 0.4)
        chunks.append(A + np.swapaxes(A, 1, 2) if symmetric else A)
    log = _StepLog(n)
    j = 0
    for A in chunks:
        log.add(j, A)
        j += len(A)
    steps = log.freeze()
    full = np.concatenate(chunks)
    np.testing.assert_array_equal(steps.take(0, len(full)), full)
    np.testing.assert_array_equal(steps.take(2, 6), full[2:6])
    assert all(steps.symmetric) == symmetric
    assert sum(v.size for v in steps.values) < full.size


def test_a_result_without_the_record_is_refused(runs):
    filt, _, _ = runs[0]
    with pytest.raises(EstimationError, match="store_smoothing=True"):
        rts_smooth(replace(filt, smoothing=None))


# --------------------------------------------------------------------------- gravity products


def product_errors(res) -> np.ndarray:
    """Normalised errors (3, N) of the gravity disturbance, xi and eta of a run of the gaps
    scenario against the true anomaly at the estimated points."""
    gp = filter_gravity_products(res)
    xi, eta, dg = disturbance(truth_of_the_gaps_scenario().anomaly, gp.r_e)
    return np.stack([(gp.dg_mps2 - dg) / gp.sigma_dg_mps2, (gp.xi_rad - xi) / gp.sigma_xi_rad, (gp.eta_rad - eta) / gp.sigma_eta_rad])


def test_smoothed_gravity_products_are_recovered_within_their_sigma(runs):
    """Gradiometer gravity: the filter records the integrated gravitation after each reset and the
    covariance of (dr, dgamma), the RTS smooths both; its disturbance and deflections along the
    track have errors far below the signal and squared normalised errors averaging about one
    over four seeds (loose bounds: four records correlated over minutes; the 20-seed test below
    is the strict one)."""
    truth = truth_of_the_gaps_scenario()
    z2 = []
    for filt, smooth, data in runs:
        assert filt.gamma_e.shape == (len(filt.k), 3) and filt.P_gravity.shape == (len(filt.k), 6, 6)
        assert smooth.gamma_e is filt.gamma_e
        np.testing.assert_array_equal(smooth.P_gravity[-1], filt.P_gravity[-1])
        assert (np.einsum("kii->ki", smooth.P_gravity) <= np.einsum("kii->ki", filt.P_gravity) * (1 + 1e-9) + 1e-300).all()
        gp = filter_gravity_products(smooth)
        _, _, dg = disturbance(truth.anomaly, gp.r_e)
        assert gp.spacing_m == pytest.approx(0.1 * 250.0, rel=0.05)  # the filter's 0.1 s nodes at 250 m/s
        assert np.sqrt(np.mean((gp.dg_mps2 - dg) ** 2)) < 0.25 * np.sqrt(np.mean(dg**2))
        z2.append(np.mean(product_errors(smooth) ** 2, axis=1))
    z2 = np.mean(z2, axis=0)
    print(f"RTS gravity products, mean z^2 of disturbance, xi, eta over {len(runs)} seeds: {np.round(z2, 2)}")
    assert np.all((0.25 < z2) & (z2 < 2.5)), z2


def test_normal_gravity_products_are_minus_the_anomaly_block():
    """Normal gravity: the block is minus the anomaly (ECEF), so the products are its NED
    components with the opposite sign and their variances those of the block rotated to NED."""
    cfg = load_scenario(SCENARIO, [*GAPS, "scenario.duration_s=120", "scenario.seed=11"])
    truth = truth_of_the_gaps_scenario()
    data = simulate_sensors(cfg, truth)
    est = cfg.estimators["ekf-normal-gravity"]
    settings = settings_from_config(est, cfg.sensors)
    initial = perturbed_initial(data.truth_at_imu, settings.initial_covariance[:9, :9], np.zeros(9))
    res = rts_smooth(run_ekf(data.imu, initial, gravity_source(est, truth, data), settings, fixes=data.fixes, baro=data.baro, store_smoothing=True))
    assert res.gamma_e is None
    gp = filter_gravity_products(res)
    C_en = frames.C_en_at(res.trajectory.r_e)
    g = [res.labels.index(f"gravity.{c}") for c in "xyz"]
    x_n = np.einsum("nji,nj->ni", C_en, res.estimate[:, g])
    g_mps2 = np.linalg.norm(gravity(NormalField(), res.trajectory.r_e), axis=1)
    np.testing.assert_allclose(gp.dg_mps2, -x_n[:, 2], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(gp.xi_rad * g_mps2, x_n[:, 0], rtol=1e-9, atol=1e-15)  # xi = -dg_N / g
    np.testing.assert_allclose(gp.eta_rad * g_mps2, x_n[:, 1], rtol=1e-9, atol=1e-15)
    P_n = np.swapaxes(C_en, 1, 2) @ res.P_gravity[:, 3:, 3:] @ C_en
    np.testing.assert_allclose(gp.sigma_dg_mps2, np.sqrt(P_n[:, 2, 2]), rtol=1e-9)
    np.testing.assert_allclose(gp.sigma_xi_rad * g_mps2, np.sqrt(P_n[:, 0, 0]), rtol=1e-9)
    assert np.abs(gp.dg_mps2).max() > 0.1 * MGAL  # the fixes and the baro see some of the anomaly


@pytest.mark.slow
def test_smoothed_gravity_products_are_consistent_over_20_seeds():
    """20 seeds of the gaps scenario: at every node the squared normalised errors of each
    product summed over the seeds (20 dof) are inside their two-sided 95 % band at >= 90 % of
    the nodes."""
    totals = np.sum([product_errors(rts_smooth(ekf_run(seed)[0])) ** 2 for seed in range(100, 120)], axis=0)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 20)
    inside = {name: float(np.mean((t > lo) & (t < hi))) for name, t in zip(("disturbance", "xi", "eta"), totals)}
    print(f"RTS gravity products, fraction of nodes inside the 95 % band over 20 seeds: {inside}")
    assert all(f >= 0.9 for f in inside.values()), inside
