"""Land-vehicle aids: every Jacobian against central differences of the measurement model
over the nominal state, and the GLRT standstill detector on samples of a known stop."""

from __future__ import annotations

import numpy as np
import pytest

from aidnav import frames
from aidnav.earth import OMEGA_IE_E
from aidnav.estimation import StateLayout
from aidnav.estimation.aids import Nominal
from aidnav.estimation.standstill import StandstillDetector, confirmed, epochs_in
from aidnav.estimation.vehicle_aids import GnssVelocityAid, NhcAid, OdometerAid, ZaruAid, ZuptAid, vehicle_rotation
from aidnav.records import GnssVelocity
from aidnav.ins.mechanization import StrapdownState

LAYOUT = StateLayout(
    [
        {"name": n, "sigma0": 1.0}
        for n in ("pos", "vel", "att", "gyro_bias", "gyro_bias_instability", "accel_bias", "nhc_mounting", "odometer_scale")
    ]
)
R_E = frames.geodetic_to_ecef(np.radians(40.0), np.radians(-105.0), 1600.0).reshape(3)
C_EN = frames.C_en_at(R_E[None])[0]
C_EB = C_EN @ frames.C_nb_from_euler(0.05, -0.03, 1.2)[0]
V_E = C_EN @ np.array([12.0, 8.0, 0.3])
OMEGA_EB_B = np.array([0.02, -0.05, 0.3])
LEVER = np.array([-1.2, 0.3, 0.8])
MOUNT = np.array([0.01, -0.02, 0.03])
TRUE = {"gyro": np.zeros(3), "nhc_mounting": np.array([0.004, -0.006]), "odometer_scale": np.array([0.02])}


def nominal(x: np.ndarray, t_s: float = 5.0) -> Nominal:
    """The nominal state whose error state relative to the fixed truth is ``x``."""
    L = LAYOUT
    r = R_E + x[L.slice("pos")]
    v = V_E + x[L.slice("vel")]
    C = frames.rotvec_to_dcm(-x[L.slice("att")])[0] @ C_EB  # (I - [psi x]) C to first order
    omega_ib = OMEGA_EB_B + C_EB.T @ OMEGA_IE_E  # true inertial rate
    w_hat = omega_ib + x[L.slice("gyro_bias")] + x[L.slice("gyro_bias_instability")]
    gamma = -9.8 * r / np.linalg.norm(r)
    s = StrapdownState(0, t_s, r, v, C, np.array([0.1, 0.2, -9.8]), w_hat, np.zeros(3), np.zeros(3), 0.0, gamma, np.zeros((3, 3)))
    comp = {k: TRUE[k] - x[L.slice(k)] for k in ("nhc_mounting", "odometer_scale")}
    return Nominal(L, s, lambda name, t: comp[name])


V_OVER_R = 3.0 * 15.0 / 6.37e6
"""Bound of the neglected position terms [1/s]: the local axes turn with the position (|v| / R)."""
EARTH_RATE_LEVER = 2.0 * 7.3e-5 * np.linalg.norm(LEVER)
"""Bound of the neglected attitude terms [m/s/rad]: the Earth rate in omega_eb x l."""


def check_jacobian(aid, neglected=(), rtol=1e-5, atol=1e-9):
    """``H`` against central differences of ``z``; ``neglected`` blocks are checked against a bound
    (the models leave out terms below it, see :mod:`aidnav.estimation.vehicle_aids`)."""
    bounds = dict(neglected)
    x0 = np.zeros(LAYOUT.size)
    m0 = aid.measure(0, nominal(x0))
    assert m0.H.shape == (aid.dim, LAYOUT.size) and m0.R.shape == (aid.dim, aid.dim)
    eps = 1e-4
    num = np.zeros_like(m0.H)
    for j in range(LAYOUT.size):
        e = np.zeros(LAYOUT.size)
        e[j] = eps
        num[:, j] = (aid.measure(0, nominal(e)).z - aid.measure(0, nominal(-e)).z) / (2 * eps)
    for b in LAYOUT.names:
        s = LAYOUT.slice(b)
        np.testing.assert_allclose(m0.H[:, s], num[:, s], rtol=rtol, atol=bounds.get(b, atol), err_msg=b)
    return m0


def truth_velocity_n(lever):
    v_ant = V_E + C_EB @ np.cross(OMEGA_EB_B, lever)
    return C_EN.T @ v_ant


def test_gnss_velocity_jacobian_and_lever_arm_term():
    """``z`` vanishes at the truth with the omega x l term (0.6 m/s here) and only with it;
    ``H`` is the derivative of ``z`` over every state."""
    vel = GnssVelocity(np.array([5.0]), truth_velocity_n(LEVER)[None], np.full((1, 3), 0.05))
    aid = GnssVelocityAid(vel, LEVER)
    m = check_jacobian(aid, {"pos": V_OVER_R, "att": EARTH_RATE_LEVER})
    assert np.abs(m.z).max() < 1e-9
    assert np.linalg.norm(C_EB @ np.cross(OMEGA_EB_B, LEVER)) > 0.3
    m_no_lever = GnssVelocityAid(vel).measure(0, nominal(np.zeros(LAYOUT.size)))
    assert np.linalg.norm(m_no_lever.z) > 0.3
    np.testing.assert_allclose(np.diag(C_EN.T @ m.R @ C_EN), 0.05**2, rtol=1e-12)


def test_gnss_velocity_latency_moves_the_epoch():
    vel = GnssVelocity(np.array([5.14]), truth_velocity_n(LEVER)[None], np.full((1, 3), 0.05))
    assert GnssVelocityAid(vel, LEVER, latency_s=0.14).t_s[0] == pytest.approx(5.0)


def test_zupt_and_zaru_jacobians():
    m = check_jacobian(ZuptAid([5.0], 0.01))
    np.testing.assert_allclose(m.z, V_E)
    m = check_jacobian(ZaruAid([5.0], 1e-3), atol=1e-12)
    np.testing.assert_allclose(m.z, OMEGA_EB_B, atol=1e-12)  # the body rate relative to the Earth
    assert np.abs(m.H[:, LAYOUT.slice("att")]).max() > 1e-5  # the Earth-rate term is there and checked


def test_nhc_jacobian_and_zero_at_a_constrained_truth():
    aid = NhcAid([5.0], [0.1, 0.1], LEVER, MOUNT)
    check_jacobian(aid, {"att": EARTH_RATE_LEVER})
    # a truth that obeys the constraint: the point's vehicle velocity purely forward
    C_vb = vehicle_rotation(MOUNT, TRUE["nhc_mounting"])
    v_b_point = C_vb.T @ np.array([15.0, 0.0, 0.0])
    global V_E
    saved = V_E
    try:
        V_E = C_EB @ (v_b_point - np.cross(OMEGA_EB_B, LEVER))
        m = aid.measure(0, nominal(np.zeros(LAYOUT.size)))
        assert np.abs(m.z).max() < 1e-9
        check_jacobian(aid, {"att": EARTH_RATE_LEVER})
    finally:
        V_E = saved


def test_odometer_jacobian_with_scale_factor():
    C_vb = vehicle_rotation(MOUNT, TRUE["nhc_mounting"])
    v_b_point = C_EB.T @ V_E + np.cross(OMEGA_EB_B, LEVER)
    speed = (1.0 + TRUE["odometer_scale"][0]) * (C_vb @ v_b_point)[0]
    aid = OdometerAid([5.0], [speed], 0.05, LEVER, MOUNT)
    m = check_jacobian(aid, {"att": EARTH_RATE_LEVER})
    assert abs(m.z[0]) < 1e-9
    assert m.H[0, LAYOUT.slice("odometer_scale")][0] == pytest.approx(-(C_vb @ v_b_point)[0], rel=1e-12)


def test_bad_aid_parameters_name_the_field():
    with pytest.raises(Exception, match="nhc.sigma_mps"):
        NhcAid([1.0], [0.1, -1.0])
    with pytest.raises(Exception, match="odometer.speed_mps"):
        OdometerAid([1.0, 2.0], [1.0], 0.1)
    with pytest.raises(Exception, match="zupt.sigma_mps"):
        ZuptAid([1.0], 0.0)


def test_glrt_finds_a_stop_between_two_drives():
    """10 s driving (0.3 m/s^2 swings, 0.1 rad/s turns), 20 s at rest, 10 s driving; noise at
    the detector's sigmas. The stop found is the true one less the margins, within one window."""
    rng = np.random.default_rng(3)
    dt = 0.01
    t = np.arange(0.0, 40.0, dt)
    moving = (t < 10.0) | (t >= 30.0)
    sf, sw = 0.02, 0.002
    f = np.array([0.0, 0.0, -9.80665]) + sf * rng.standard_normal((len(t), 3))
    w = sw * rng.standard_normal((len(t), 3))
    f[moving, 0] += 0.3 * np.sin(2 * np.pi * 0.5 * t[moving]) + 0.5
    w[moving, 2] += 0.1 * np.sin(2 * np.pi * 0.2 * t[moving]) + 0.05
    det = StandstillDetector(sf, sw, window_s=0.5, min_duration_s=2.0, margin_s=0.5, gravity_mps2=9.80665)
    stops = det.stops(t, f, w)
    assert stops.shape == (1, 2)
    np.testing.assert_allclose(stops[0], [10.5, 29.5], atol=0.51)
    e = epochs_in(stops, t, 1.0)
    assert len(e) >= 18 and (e >= stops[0, 0]).all() and (e <= stops[0, 1]).all()
    np.testing.assert_array_equal(e, np.round(e))  # on the multiples of the interval (the knots of a simulated creep)
    np.testing.assert_allclose(StandstillDetector(sf, sw).stops(t, 1.013 * f, w), stops, atol=0.51)  # a 1.3 % scale error
    _, T = det.statistic(t, f, w)
    assert np.mean(T[(np.arange(len(T)) * 0.5 > 11) & (np.arange(len(T)) * 0.5 < 29)]) == pytest.approx(6.0, rel=0.05)


def gnss_velocity_nees(seeds, duration_s: float) -> list[float]:
    """Mean NEES of the 9 navigation states of the EKF with fixes every 10 s and receiver
    velocities (0.05 m/s) at every fix, on cruise-fixes, one value per seed."""
    from aidnav.io.scenario import load_scenario
    from aidnav.pipeline import build_truth, rngs, run_ekf_estimator, simulate_sensors

    out, truth = [], None
    for seed in seeds:
        cfg = load_scenario(
            "scenarios/cruise-fixes.toml",
            [f"scenario.duration_s={duration_s}", f"scenario.seed={seed}", "sensors.fixes.interval_s=10", "sensors.fixes.velocity_sigma_mps=0.05",
             'estimators.ekf-gradiometer.aids=["baro", "fixes", "gnss_velocity"]'],
        )  # fmt: skip
        truth = build_truth(cfg) if truth is None else truth  # the seed changes only the sensor errors
        data = simulate_sensors(cfg, truth)
        arrays, figures, _ = run_ekf_estimator(cfg.estimators["ekf-gradiometer"], cfg, truth, data, rngs(seed)["init"].standard_normal(9))
        assert figures["measurements"]["gnss_velocity"] == figures["measurements"]["fixes"] > 0
        out.append(float(np.mean(arrays["nees"])))
    return out


def test_simulated_gnss_velocity_equals_the_truth_at_its_samples_and_has_its_sigma():
    from aidnav.io.scenario import load_scenario
    from aidnav.pipeline import build_truth, simulate_sensors

    cfg = load_scenario("scenarios/cruise-fixes.toml", ["scenario.duration_s=600", "sensors.fixes.interval_s=0.5", "sensors.fixes.velocity_sigma_mps=[0.02, 0.03, 0.05]"])
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    ref = data.truth_at_imu
    v = data.gnss_velocity
    k = np.searchsorted(ref.t_s, v.t_s)
    assert np.abs(ref.t_s[k] - v.t_s).max() < 1e-9  # the fixes fall on IMU samples here
    v_n = np.einsum("nji,nj->ni", frames.C_en_at(ref.r_e[k]), ref.v_e[k])
    std = (v.v_n_mps - v_n).std(axis=0)
    np.testing.assert_allclose(std, [0.02, 0.03, 0.05], rtol=0.15)  # 1200 draws: 2 % sampling error


def test_few_seed_nees_with_gnss_velocity_is_inside_the_chi_square_band():
    from aidnav.analysis.consistency import chi2_band

    values = gnss_velocity_nees((201, 202, 203), 300.0)
    lo, hi = chi2_band(9, 3, 0.99)
    assert lo <= np.mean(values) <= hi


@pytest.mark.slow
def test_twenty_seed_nees_with_gnss_velocity_is_inside_the_chi_square_band():
    from aidnav.analysis.consistency import chi2_band

    values = gnss_velocity_nees(range(301, 321), 1200.0)
    lo, hi = chi2_band(9, 20, 0.95)
    assert lo <= np.mean(values) <= hi


RIDE = "trajectory.ride={}"
"""The ride of a real car at the aids' defaults (:mod:`aidnav.truth.ride`): sideslip and
suspension of 0.1 m/s on the move, creep of 0.01 m/s at rest, white at the NHC's and the
ZUPT's epochs, as their default R assumes."""


def vehicle_nees(seeds, duration_s: float, speed_mps: float, aids: str, *extra, rts: bool = False) -> tuple[list[float], dict]:
    """Mean NEES of the 9 navigation states of ekf-normal-gravity over every node on a straight level
    track of cruise-fixes at ``speed_mps`` (0: standing still) with the ride of a car, one value per
    seed, and the last summary with ``nees_pos_att``, ``nees_vel`` and ``nees_vel_lateral``: the
    NEES of position and attitude (6 dof), of velocity (3) and of the lateral and vertical velocity
    (2, body axes), one per seed. The aids take their default R: the ride's sideslip and suspension are the NHC's
    noise, its creep at rest the ZUPT's. With ``rts`` also ``nees_rts``: the nine states' NEES of
    the RTS pass over the filter, one per seed."""
    from aidnav.io.scenario import load_scenario
    from aidnav.analysis.scoring import score
    from aidnav.pipeline import build_truth, rngs, run_ekf_estimator, run_rts_estimator, simulate_sensors

    out, figures, blocks = [], {}, {"nees_pos_att": [], "nees_vel": [], "nees_vel_lateral": [], "nees_rts": []}
    for seed in seeds:
        cfg = load_scenario(
            "scenarios/cruise-fixes.toml",
            [f"scenario.duration_s={duration_s}", f"scenario.seed={seed}", "sensors.imu.preset=tactical-grade",
             f"trajectory.start={{lat_deg=48.08, lon_deg=11.64, h_m=3000.0, heading_deg=90.0, speed_mps={speed_mps}}}",
             f"trajectory.segments=[{{kind=\"level\", duration_s={duration_s}}}]", RIDE, f"estimators.ekf-normal-gravity.aids={aids}", *extra],
        )  # fmt: skip
        truth = build_truth(cfg)  # the ride is drawn from the seed
        data = simulate_sensors(cfg, truth)
        z_init = rngs(seed)["init"].standard_normal(9)
        arrays, figures, run = run_ekf_estimator(cfg.estimators["ekf-normal-gravity"], cfg, truth, data, z_init, store_smoothing=rts)
        out.append(float(figures["nees_mean"]))  # every node (the 1 Hz arrays fall on update instants)
        if rts:
            blocks["nees_rts"].append(float(run_rts_estimator(cfg, truth, data, run)[1]["nees_mean"]))
        sc = score(data, run.result.trajectory, run.result.k)
        e, P = sc.e_nav, run.result.P_nav[sc.sel]
        T = np.tile(np.eye(9), (len(e), 1, 1))  # the velocity in body axes: forward, lateral, vertical
        T[:, 3:6, 3:6] = np.swapaxes(data.truth_at_imu.C_eb[run.result.k[sc.sel]], 1, 2)
        e, P = np.einsum("nij,nj->ni", T, e), T @ P @ np.swapaxes(T, 1, 2)
        for key, idx in (("nees_pos_att", np.r_[0:3, 6:9]), ("nees_vel", np.arange(3, 6)), ("nees_vel_lateral", np.arange(4, 6))):
            blocks[key].append(float(np.mean(np.einsum("ni,nij,nj->n", e[:, idx], np.linalg.inv(P[:, idx][:, :, idx]), e[:, idx]))))
        figures = {**figures, "x_hat_end": arrays["x_hat"][-1].tolist(), "sigma_x_end": arrays["sigma_x"][-1].tolist(), "config": cfg}
    return out, figures | blocks


def report(values, figures) -> str:
    return (f"nine states {np.mean(values):.3g}, position and attitude {np.mean(figures['nees_pos_att']):.3g}, "
            f"velocity {np.mean(figures['nees_vel']):.3g}, lateral and vertical velocity {np.mean(figures['nees_vel_lateral']):.3g}"
            + (f"; RTS nine states {np.mean(figures['nees_rts']):.3g}" if figures["nees_rts"] else ""))  # fmt: skip


def test_zupt_and_zaru_standing_still_are_consistent_and_find_the_whole_stop():
    from aidnav.analysis.consistency import chi2_band

    values, figures = vehicle_nees((401, 402, 403), 120.0, 0.0, '["zupt", "zaru"]', "sensors.fixes.enabled=false", "sensors.baro.enabled=false")
    assert figures["measurements"]["zupt"] > 200 and figures["rejected"]["zupt"] == 0
    (t0, t1), = figures["stops_s"]
    assert t0 <= 1.0 and t1 >= 119.0 - 1.0  # the whole record, less the margins: the creep does not hide the stop
    lo, hi = chi2_band(9, 3, 0.99)
    assert lo <= np.mean(values) <= hi


def test_nhc_on_a_straight_track_is_consistent():
    from aidnav.analysis.consistency import chi2_band

    values, figures = vehicle_nees((501, 502, 503), 180.0, 15.0, '["fixes", "nhc"]', "sensors.fixes.interval_s=30", "sensors.baro.enabled=false")
    assert figures["measurements"]["nhc"] > 1500
    lo, hi = chi2_band(9, 3, 0.99)
    assert lo <= np.mean(values) <= hi


def assert_twenty_seed_nees(values, figures, velocity_block: str, velocity_dof: int) -> None:
    """The nine navigation states and the velocity the aid constrains, each in its 95 % band over
    20 seeds, and the RTS pass's nine states where it ran."""
    from aidnav.analysis.consistency import chi2_band

    print("NEES over 20 seeds:", report(values, figures))
    lo, hi = chi2_band(9, 20, 0.95)
    assert lo <= np.mean(values) <= hi
    if figures["nees_rts"]:
        assert lo <= np.mean(figures["nees_rts"]) <= hi
    lo, hi = chi2_band(velocity_dof, 20, 0.95)
    assert lo <= np.mean(figures[velocity_block]) <= hi


@pytest.mark.slow
def test_twenty_seed_nees_with_nhc():
    values, figures = vehicle_nees(range(601, 621), 300.0, 15.0, '["fixes", "nhc"]', "sensors.fixes.interval_s=30", "sensors.baro.enabled=false")
    assert_twenty_seed_nees(values, figures, "nees_vel_lateral", 2)


@pytest.mark.slow
def test_twenty_seed_nees_with_zupt_zaru_standing_still():
    """Standing still with the creep of a parked car: the ZUPT at its default sigma (0.01 m/s) is
    consistent in velocity (3 dof) and over the nine states, and so is the RTS pass over the
    filter. Every node counts: the 1 Hz arrays sample the instants just after an update."""
    values, figures = vehicle_nees(range(621, 641), 300.0, 0.0, '["zupt", "zaru"]', "sensors.fixes.enabled=false", "sensors.baro.enabled=false",
                                   rts=True)  # fmt: skip
    assert_twenty_seed_nees(values, figures, "nees_vel", 3)


def test_glrt_finds_the_stops_of_the_ground_vehicle_drive():
    """scenarios/ground-vehicle.toml (MEMS IMU, 0.1-0.17 deg/s gyro biases): each true stop, less the
    margins, lies inside one detected stop (its ends within one window). The simulated road is
    smooth, so a straight stretch at constant speed or constant acceleration reads as a stop too
    (to an IMU alone, with the window's own gravity magnitude, it is one: a fixed specific force
    and no rotation); the extra detections lie on such stretches, where the ZUPT gate has to
    reject them. With the odometer, or the receiver's velocities outside the fix outages, the
    stops confirmed (:func:`~aidnav.estimation.standstill.confirmed`) are the true ones only."""
    from scipy.stats import chi2

    from aidnav.io.scenario import load_scenario
    from aidnav.pipeline import build_truth, simulate_sensors

    cfg = load_scenario("scenarios/ground-vehicle.toml", ["sensors.fixes.velocity_sigma_mps=0.05"])
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    imu = data.imu
    est = cfg.estimators["ekf"].standstill  # the defaults
    det = StandstillDetector(est.sigma_f_mps2, np.radians(est.sigma_w_dps), est.window_s, est.threshold, est.min_duration_s, est.margin_s)
    found = det.stops(imu.t_s, imu.f_b, imu.omega_ib_b)
    true = np.asarray(truth.profile.stops_s) + np.array([est.margin_s, -est.margin_s])
    true[-1, 1] = min(true[-1, 1], imu.t_s[-1] - est.margin_s)
    w = est.window_s + 0.02
    for a, b in true:
        match = found[(found[:, 0] < b) & (found[:, 1] > a)]
        assert len(match) == 1 and match[0, 0] <= a + w and match[0, 1] >= b - w
    ref = data.truth_at_imu
    for a, b in found:
        k = (ref.t_s >= a + w) & (ref.t_s <= b - w)
        assert np.abs(np.diff(ref.v_e[k], n=2, axis=0)).max() < 1e-3  # constant velocity or acceleration
    assert len(found) > len(true)  # the stretches the IMU alone cannot tell from stops
    odometer = (data.odometer.t_s, data.odometer.speed_mps, cfg.estimators["ekf"].odometer.sigma_mps)
    velocity = (data.gnss_velocity.t_s, data.gnss_velocity.v_n_mps, data.gnss_velocity.sigma_v_n_mps)
    outages = np.asarray(cfg.sensors.fixes.outages_s)
    speed = np.linalg.norm(ref.v_e, axis=1)
    gate_odometer = np.sqrt(chi2.ppf(est.speed_gate_probability, 1)) * odometer[2] + 4.0 * cfg.sensors.odometer.noise_mps
    gate_velocity = (np.sqrt(chi2.ppf(est.speed_gate_probability, 3)) + 4.0) * 0.05
    cases = (([odometer], np.zeros((0, 2)), gate_odometer), ([velocity], outages, gate_velocity), ([odometer, velocity], np.zeros((0, 2)), gate_odometer))
    for speeds, blind, slowest in cases:
        kept = confirmed(found, speeds, est.speed_gate_probability, est.min_duration_s)
        print("confirmed stops [s]:", np.round(kept, 2).tolist())
        for a, b in true:  # every true stop kept (but for a stray cut of 0.1 s, at the 1e-4 false-alarm rate)
            covered = sum(max(0.0, min(b, k1) - max(a, k0)) for k0, k1 in kept)
            assert covered >= b - a - 0.11
        for a, b in kept:  # and nothing else (below the gate and 4 sigma of odometer noise), but in the outages of the velocities
            k = (ref.t_s >= a) & (ref.t_s <= b)
            blinded = ((blind[:, 0] - 1.0 <= a) & (b <= blind[:, 1] + 1.0)).any()
            assert blinded or speed[k].max() < slowest, (a, b, speed[k].max())


ODOMETER_STATES = (
    'estimators.ekf-normal-gravity.states=[{name="pos", sigma0=1.0}, {name="vel", sigma0=0.01}, {name="att", sigma0=5.0e-6}, '
    '"accel_bias", "gyro_bias", "accel_bias_instability", "gyro_bias_instability", "accel_scale", "gyro_scale", "accel_misalignment", '
    '"gyro_misalignment", {name="gravity", sigma0=3.5e-4, sigma=3.5e-4, correlation_length_m=6.0e4}, "odometer_scale"]'
)
ODOMETER_SENSOR = ("sensors.odometer.enabled=true", "sensors.odometer.scale_factor_ppm=10000", "sensors.odometer.noise_mps=0.05",
                   "sensors.fixes.interval_s=30", "sensors.baro.enabled=false", ODOMETER_STATES)  # fmt: skip


def test_simulated_odometer_is_the_scaled_forward_speed_with_its_noise():
    from aidnav.io.scenario import load_scenario
    from aidnav.pipeline import build_truth, simulate_sensors

    cfg = load_scenario("scenarios/ground-vehicle.toml", ["sensors.odometer.lever_arm_b_m=[-1.5, 0.0, 0.3]"])
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    ref, w = data.truth_at_imu, data.odometer
    k = np.searchsorted(ref.t_s, w.t_s)
    assert np.abs(ref.t_s[k] - w.t_s).max() < 1e-9 and np.median(np.diff(w.t_s)) == pytest.approx(0.1)
    v_b = np.einsum("nji,nj->ni", ref.C_eb[k], ref.v_e[k]) + np.cross(ref.omega_eb_b[k], [-1.5, 0.0, 0.3])
    resid = w.speed_mps - 1.005 * v_b[:, 0]
    assert abs(resid.mean()) < 4 * 0.02 / np.sqrt(len(k))
    assert resid.std() == pytest.approx(0.02, rel=0.05)  # 6000 draws: 1 % sampling error


def test_odometer_from_a_scenario_estimates_its_scale_factor_consistently():
    """A straight track with the NHC and a 1 % odometer scale factor: the navigation NEES is in
    the band and the scale factor is estimated within 3 sigma of the truth."""
    from aidnav.analysis.consistency import chi2_band

    values, figures = vehicle_nees((801, 802, 803), 180.0, 15.0, '["fixes", "nhc", "odometer"]', *ODOMETER_SENSOR)
    assert figures["measurements"]["odometer"] > 1500 and figures["rejected"]["odometer"] <= 10  # 1.8 expected at the 0.999 gate
    lo, hi = chi2_band(9, 3, 0.99)
    assert lo <= np.mean(values) <= hi
    k = figures["states"].index("odometer_scale.s")
    assert abs(figures["x_hat_end"][k] - 0.01) < 3 * figures["sigma_x_end"][k]


@pytest.mark.slow
def test_twenty_seed_nees_with_the_odometer():
    """20 seeds of the straight track with a fix every 30 s, the NHC and a 1 % odometer scale
    factor: the nine navigation states and the lateral and vertical velocity (the NHC's, with the
    ride's sideslip and suspension) in their bands at the aids' default R, and the nine states of
    the RTS pass over the filter."""
    values, figures = vehicle_nees(range(821, 841), 300.0, 15.0, '["fixes", "nhc", "odometer"]', *ODOMETER_SENSOR, rts=True)
    assert_twenty_seed_nees(values, figures, "nees_vel_lateral", 2)
