"""Re-opening the chi-square gate after a run of rejections (``gate_reopen_after``).

The inflation of :func:`aidnav.estimation.kalman.gate_inflation` against its definition (the
least one that puts the NIS of the part of the innovation it reaches on the gate's edge). On the
EKF: the default changes nothing, a single blunder stays rejected, a filter lost by 500 m (a
datum jump of the fixes, or a start far outside ``P0``) comes back to the fixes within a few of
them only with the rule, without pushing the jump into the velocity, and the RTS pass over such
a run is consistent with the inflation (stored priors above the posteriors, smoothed sigmas
below the filter's, the jump kept out of the track before it).

The scenario is the first 2 min of ``scenarios/cruise-fixes.toml`` (ekf-normal-gravity, baro)
with 1 m fixes every second.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

from aidnav import frames
from aidnav.errors import ConfigError
from aidnav.estimation.ekf import run_ekf, settings_from_config
from aidnav.estimation.kalman import ChiSquareGate, gate_inflation, update
from aidnav.estimation.rts import rts_smooth
from aidnav.io.scenario import load_scenario
from aidnav.analysis.scoring import score_filter
from aidnav.pipeline import build_truth, gravity_source, initial_state, simulate_sensors
from aidnav.records import PositionFixes, Trajectory

SCENARIO = "scenarios/cruise-fixes.toml"
EST = "ekf-normal-gravity"
SHORT = ["scenario.duration_s=120", "sensors.fixes.interval_s=1"]
SIGMA_FIX_M = 1.0  # sensors.fixes.sigma_m of the scenario, per axis
FIX_LEVEL_M = 3.0 * np.sqrt(3.0) * SIGMA_FIX_M  # 3 sigma of a 3-D fix error
JUMP_N_M = np.array([300.0, 400.0, 0.0])  # 500 m horizontally
T_JUMP_S = 40.0
N = 5


# --------------------------------------------------------------------------- the inflation


def random_problem(rng, n=7, m=3):
    A = rng.standard_normal((n, n))
    P = A @ A.T / n + 1e-3 * np.eye(n)
    H = rng.standard_normal((m, n))
    B = rng.standard_normal((m, m))
    R = 0.1 * (B @ B.T / m + np.eye(m))
    D = np.zeros((n, n))
    D[:3, :3] = P[:3, :3]
    return P, H, R, D


@pytest.mark.parametrize("seed", range(5))
def test_the_inflation_puts_a_rejected_measurement_on_the_gate_edge(seed):
    rng = np.random.default_rng(seed)
    P, H, R, D = random_problem(rng)
    gate = ChiSquareGate()
    z = 30.0 * rng.standard_normal(3)
    assert not update(np.zeros(7), P, z, H, R, gate).accepted
    beta = gate_inflation(np.zeros(7), P, z, H, R, gate, D)
    assert beta > 0.0
    assert update(np.zeros(7), P + beta * D, z, H, R, None).nis == pytest.approx(gate.threshold(3), rel=1e-9)
    assert update(np.zeros(7), P + 0.99 * beta * D, z, H, R, gate).nis > gate.threshold(3)  # the least such beta


def test_a_measurement_inside_the_gate_needs_no_inflation():
    rng = np.random.default_rng(7)
    P, H, R, D = random_problem(rng)
    S = H @ P @ H.T + R
    z = np.linalg.cholesky(S) @ np.array([0.5, -0.5, 0.5])  # NIS 0.75
    assert gate_inflation(np.zeros(7), P, z, H, R, ChiSquareGate(), D) is None


def test_only_the_part_of_the_innovation_the_inflation_reaches_is_brought_to_the_gate():
    """Two rows, the inflated block seen by the first only: that whitened direction is brought to
    the 1-dof threshold; a shape that reaches no row leaves the measurement as it is (beta 0)."""
    rng = np.random.default_rng(3)
    P, H, R, D = random_problem(rng, n=5, m=2)
    H[1, :3] = 0.0
    gate = ChiSquareGate()
    z = np.array([40.0, 0.3])
    beta = gate_inflation(np.zeros(5), P, z, H, R, gate, D)
    S = H @ (P + beta * D) @ H.T + R
    L = np.linalg.cholesky(S)
    w, V = np.linalg.eigh(np.linalg.solve(L, np.linalg.solve(L, H @ D @ H.T).T))
    u = V.T @ np.linalg.solve(L, z)
    assert u[np.argmax(w)] ** 2 == pytest.approx(gate.threshold(1), rel=1e-6)
    H[0, :3] = 0.0
    assert gate_inflation(np.zeros(5), P, z, H, R, gate, D) == 0.0


# --------------------------------------------------------------------------- the EKF


@pytest.fixture(scope="module")
def case():
    cfg = load_scenario(SCENARIO, SHORT)
    truth = build_truth(cfg)
    return cfg, truth, simulate_sensors(cfg, truth)


def run(case, n_reopen=0, *, fixes=None, initial=None, store_smoothing=False):
    cfg, truth, data = case
    est = cfg.estimators[EST]
    settings = dataclasses.replace(settings_from_config(est, cfg.sensors), gate_reopen_after=n_reopen)
    return run_ekf(
        data.imu, initial_state(data.truth_at_imu) if initial is None else initial, gravity_source(est, truth, data), settings,
        fixes=data.fixes if fixes is None else fixes, baro=data.baro, gradiometer=data.gradiometer, store_smoothing=store_smoothing,
    )  # fmt: skip


def shifted(r_e, t_s, offset_n_m, t_from_s):
    """``r_e`` moved by ``offset_n_m`` (north, east, down) from ``t_from_s`` on."""
    lat, lon, _ = frames.ecef_to_geodetic(r_e)
    moved = r_e + frames.C_en(lat, lon) @ offset_n_m
    return np.where((t_s >= t_from_s)[:, None], moved, r_e)


def jumped_fixes(data):
    f = data.fixes
    return PositionFixes(f.t_s, shifted(f.r_e, f.t_s, JUMP_N_M, T_JUMP_S), f.sigma_n_m)


def assert_same_run(a, b):
    np.testing.assert_array_equal(a.trajectory.r_e, b.trajectory.r_e)
    np.testing.assert_array_equal(a.trajectory.v_e, b.trajectory.v_e)
    np.testing.assert_array_equal(a.sigma, b.sigma)


def test_the_key_reaches_the_filter_and_bad_values_are_refused(case):
    cfg = case[0]
    assert settings_from_config(cfg.estimators[EST], cfg.sensors).gate_reopen_after == 10  # the schema default
    cfg5 = load_scenario(SCENARIO, [*SHORT, f"estimators.{EST}.gate_reopen_after=5"])
    settings = settings_from_config(cfg5.estimators[EST], cfg5.sensors)
    assert settings.gate_reopen_after == 5
    for bad in (-1, 2.5, True):
        with pytest.raises(ConfigError, match="gate_reopen_after"):
            dataclasses.replace(settings, gate_reopen_after=bad)
    with pytest.raises(ConfigError, match="gate_reopen_after"):
        load_scenario(SCENARIO, [*SHORT, f"estimators.{EST}.gate_reopen_after=-1"])


def test_without_the_rule_rejected_fixes_change_nothing_and_the_rule_is_idle_on_good_data(case):
    data = case[2]
    f = data.fixes
    before = f.t_s < T_JUMP_S
    lost = run(case, 0, fixes=jumped_fixes(data))
    fix = lost.innovations.aid == 0
    assert not lost.innovations.accepted[fix & (lost.innovations.t_s >= T_JUMP_S)].any()
    assert not lost.innovations.reopened.any()
    assert_same_run(lost, run(case, 0, fixes=PositionFixes(f.t_s[before], f.r_e[before], f.sigma_n_m[before])))
    good, good_reopen = run(case, 0), run(case, N)
    assert_same_run(good, good_reopen)
    assert not good_reopen.innovations.reopened.any()


@pytest.mark.parametrize("n_reopen", [1, N])
def test_a_single_fix_1_km_off_is_still_rejected_and_changes_nothing(case, n_reopen):
    """As if the fix were not there; even with N = 1 the blunder is only counted: the good fix after
    it passes the gate by itself."""
    data = case[2]
    f = data.fixes
    j = 60
    r_e = f.r_e.copy()
    r_e[j] = shifted(f.r_e[j : j + 1], f.t_s[j : j + 1], np.array([600.0, 800.0, 0.0]), -np.inf)[0]
    res = run(case, n_reopen, fixes=PositionFixes(f.t_s, r_e, f.sigma_n_m))
    inn = res.innovations
    at = np.flatnonzero((inn.aid == 0) & (inn.t_s == f.t_s[j]))
    assert len(at) == 1 and not inn.accepted[at[0]]
    assert not inn.reopened.any() and inn.accepted[(inn.aid == 0) & (inn.t_s > f.t_s[j])].all()
    keep = np.arange(len(f)) != j
    assert_same_run(res, run(case, 0, fixes=PositionFixes(f.t_s[keep], f.r_e[keep], f.sigma_n_m[keep])))


def fix_level_checks(res, ref_r_e, t_lost_s):
    """The errors against ``ref_r_e`` (the fixes' datum): lost before the re-opening, at the fix
    level three fixes after it; returns the re-opened times."""
    inn, t = res.innovations, res.trajectory.t_s
    err = np.linalg.norm(res.trajectory.r_e - ref_r_e[res.k], axis=1)
    t_open = inn.t_s[inn.reopened]
    assert len(t_open) == 1 and inn.aid[inn.reopened][0] == 0
    fix_t = inn.t_s[inn.aid == 0]
    assert t_open[0] == fix_t[np.searchsorted(fix_t, t_lost_s) + N]  # right after N rejections
    assert (~inn.accepted).sum() == N
    assert err[(t >= t_lost_s) & (t < t_open[0])].min() > 400.0
    assert err[t >= t_open[0] + 3.0].max() < FIX_LEVEL_M
    # the first measurement of its node: judged and updated at the same prior, so on the gate's edge
    assert inn.nis[inn.reopened][0] == pytest.approx(chi2.ppf(0.999, 3), rel=1e-9)
    return t_open


def test_a_datum_jump_of_the_fixes_is_followed_after_n_rejections_only_with_the_rule(case):
    cfg, _, data = case
    ref = data.truth_at_imu
    new_datum = shifted(ref.r_e, ref.t_s, JUMP_N_M, T_JUMP_S)
    stuck = run(case, 0, fixes=jumped_fixes(data))
    assert np.linalg.norm(stuck.trajectory.r_e[-1] - new_datum[stuck.k[-1]]) > 400.0
    res = run(case, N, fixes=jumped_fixes(data))
    t_open = fix_level_checks(res, new_datum, T_JUMP_S)
    # the re-opened update put the jump into the position, not the velocity (0.01 m/s against
    # 500 m per 1 s fix interval), and the velocity re-estimated from the next fixes returns to
    # the level of the undisturbed filter
    t = res.trajectory.t_s
    v_err = np.linalg.norm(res.trajectory.v_e - ref.v_e[res.k], axis=1)
    j = np.searchsorted(t, t_open[0])
    assert abs(v_err[j] - v_err[j - 1]) < 0.01
    good = run(case, 0)
    v_good = np.linalg.norm(good.trajectory.v_e - ref.v_e[good.k], axis=1)
    assert v_err[-1] < 3.0 * v_good.max()
    _, figures = score_filter(res, cfg, data, 0.0)
    assert figures["reopened"]["fixes"] == 1 and sum(figures["reopened"].values()) == 1
    assert figures["rejected"]["fixes"] == N


def test_a_start_500_m_outside_p0_is_recovered_only_with_the_rule(case):
    ref = case[2].truth_at_imu
    start = initial_state(ref)
    r0 = shifted(start.r_e, start.t_s, JUMP_N_M, -np.inf)
    off = Trajectory(start.t_s, r0, start.v_e, start.C_eb)
    stuck = run(case, 0, initial=off)
    assert not stuck.innovations.accepted[stuck.innovations.aid == 0].any()
    assert np.linalg.norm(stuck.trajectory.r_e[-1] - ref.r_e[stuck.k[-1]]) > 400.0
    fix_level_checks(run(case, N, initial=off), ref.r_e, 0.0)


def test_the_rts_pass_over_a_reopened_run_carries_the_inflation(case):
    ref = case[2].truth_at_imu
    res = run(case, N, fixes=jumped_fixes(case[2]), store_smoothing=True)
    rec = res.smoothing
    # the inflation is process noise of the node: every stored prior lies above its posterior
    for m, j in enumerate(rec.update_nodes):
        gap = rec.prior(m) - rec.posterior(j)
        assert np.linalg.eigvalsh(gap).min() >= -1e-9 * np.abs(rec.prior(m)).max()
    sm = rts_smooth(res)
    t = sm.trajectory.t_s
    assert np.isfinite(sm.trajectory.r_e).all() and np.isfinite(sm.sigma).all()
    assert (sm.sigma[:, :3] <= res.sigma[:, :3] * (1.0 + 1e-9)).all()
    t_open = res.innovations.t_s[res.innovations.reopened][0]
    new_datum = shifted(ref.r_e, ref.t_s, JUMP_N_M, T_JUMP_S)
    err_f = np.linalg.norm(res.trajectory.r_e - new_datum[res.k], axis=1)
    err_s = np.linalg.norm(sm.trajectory.r_e - new_datum[sm.k], axis=1)
    np.testing.assert_array_equal(sm.trajectory.r_e[-1], res.trajectory.r_e[-1])
    last = t >= t[-1] - 30.0
    assert np.sqrt(np.mean(err_s[last] ** 2)) <= np.sqrt(np.mean(err_f[last] ** 2))
    # the jump is not smoothed back into the track before the re-opening: it stays on the old datum
    before = t < t_open
    assert np.linalg.norm(sm.trajectory.r_e[before] - ref.r_e[sm.k[before]], axis=1).max() < FIX_LEVEL_M
