"""Land-vehicle aids in the factor-graph smoother: each factor's Jacobian against central
differences over gtsam's own retraction of the node variables, the error of an aid the
smoother cannot take, and a ground-vehicle run whose aids beat the run without them."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from aidnav import frames
from aidnav.errors import ConfigError
from aidnav.estimation.aids import PositionFixAid
from aidnav.estimation.smoother import _State
from aidnav.estimation.smoother_aids import NodeAids, _M, _O
from aidnav.estimation.vehicle_aids import GnssVelocityAid, NhcAid, OdometerAid, ZaruAid, ZuptAid
from aidnav.records import GnssVelocity
from aidnav.records import ImuSamples

X, V, B = gtsam.symbol_shorthand.X, gtsam.symbol_shorthand.V, gtsam.symbol_shorthand.B
N = 4
T_NODE = np.arange(N) * 1.0
RNG = np.random.default_rng(5)
R_E = frames.geodetic_to_ecef(np.radians(40.0), np.radians(-105.0), 1600.0).reshape(3)
C_EN = frames.C_en_at(R_E[None])[0]
LEVER = np.array([-1.2, 0.3, 0.8])
MOUNT = np.array([0.01, -0.02, 0.03])


def _state() -> _State:
    C = np.array([C_EN @ frames.C_nb_from_euler(0.05, -0.03, 1.2 + 0.1 * k)[0] for k in range(N)])
    v = np.array([C_EN @ np.array([12.0, 8.0, 0.3]) + RNG.normal(0, 0.5, 3) for _ in range(N)])
    r = R_E + np.cumsum(v, axis=0)
    bias = RNG.normal(0.0, [0.05] * 3 + [0.002] * 3, (N, 6))
    s = _State(r, v, C, bias, np.zeros((N - 1, 3)), None)
    s.odometer_scale = 0.015
    s.nhc_mounting = np.array([0.004, -0.007])
    return s


def _imu() -> ImuSamples:
    t = np.arange(0.0, T_NODE[-1] + 1e-9, 0.01)
    return ImuSamples(t, np.zeros((len(t), 3)), RNG.normal(0.0, 0.3, (len(t), 3)))


def _aids():
    t = np.array([0.03, 0.98, 1.6, 2.2, 2.9])
    vel = GnssVelocity(t, RNG.normal(0.0, 10.0, (len(t), 3)), np.tile([0.05, 0.06, 0.1], (len(t), 1)))
    t_odo = np.arange(0.0, 3.0, 0.1)
    return [
        GnssVelocityAid(vel, LEVER, latency_s=0.14),
        ZuptAid(t[:3], 0.01),
        ZaruAid(t[1:], 0.01),
        NhcAid(t_odo, [0.1, 0.2], LEVER, MOUNT),
        OdometerAid(t_odo, 14.0 + RNG.normal(0.0, 0.1, len(t_odo)), 0.05, LEVER, MOUNT),
    ]


def _values(s: _State) -> gtsam.Values:
    vals = gtsam.Values()
    for k in range(N):
        vals.insert(X(k), gtsam.Pose3(gtsam.Rot3(s.C[k]), s.r[k]))
        vals.insert(V(k), s.v[k])
        vals.insert(B(k), gtsam.imuBias.ConstantBias(s.bias[k, :3], s.bias[k, 3:]))
    vals.insert(_O(0), np.array([s.odometer_scale]))
    vals.insert(_M(0), s.nhc_mounting)
    return vals


def _from(vals: gtsam.Values) -> _State:
    poses = [vals.atPose3(X(k)) for k in range(N)]
    s = _State(np.array([p.translation() for p in poses]), np.array([vals.atVector(V(k)) for k in range(N)]),
               np.array([p.rotation().matrix() for p in poses]), np.array([vals.atConstantBias(B(k)).vector() for k in range(N)]),
               np.zeros((N - 1, 3)), None)  # fmt: skip
    s.odometer_scale = float(vals.atVector(_O(0))[0])
    s.nhc_mounting = vals.atVector(_M(0))
    return s


def _perturbed(vals: gtsam.Values, key: int, j: int, eps: float) -> gtsam.Values:
    delta = vals.zeroVectors()
    d = np.zeros(delta.at(key).size)
    d[j] = eps
    one = gtsam.VectorValues()
    one.insert(key, d)
    delta.update(one)
    return vals.retract(delta)


# the neglected derivatives: the gnss_velocity's C_en(r) (|v| / R per metre), the odometer's gyro-bias column
NEGLECTED = {"gnss_velocity": 1e-4, "odometer": 0.0}


@pytest.mark.parametrize("name, mounting, lever", [("gnss_velocity", None, LEVER), ("zaru", None, LEVER), ("nhc", None, LEVER),
                                                   ("odometer", None, LEVER), ("nhc", 0.01, LEVER), ("nhc", 0.01, 0.0 * LEVER)])  # fmt: skip
def test_linear_factor_jacobians_equal_central_differences(name, mounting, lever):
    """Every column of every linear factor; the NHC also with the mounting variable, with a lever
    arm (four keys) and without one (the gyro-bias key left out)."""
    aids = [a for a in _aids() if a.name == name]
    for a in aids:
        if hasattr(a, "mounting_rpy_rad"):
            a.lever_arm_b_m = lever
    imu, s0 = _imu(), _state()
    keys = {"X": np.array([X(k) for k in range(N)]), "V": np.array([V(k) for k in range(N)]), "B": np.array([B(k) for k in range(N)])}
    node_aids = NodeAids(aids, imu, T_NODE, keys, 0.02, mounting_sigma=mounting)
    if mounting is not None:
        assert node_aids.has_mounting and [gtsam.Symbol(int(k[0])).chr() for k in node_aids.linear(s0, np.zeros((N, 3)))[0].keys][-1] == ord("m")
        assert (len(node_aids.linear(s0, np.zeros((N, 3)))[0].keys) == 4) == bool(lever.any())
    accel = RNG.normal(0.0, 1.0, (N, 3))
    vals = _values(s0)
    (fac, *prior) = node_aids.linear(s0, accel)
    assert len(fac.b) > 0
    eps = 1e-6
    for t, (key_col, A) in enumerate(zip(fac.keys, fac.A)):
        for m in range(len(fac.b)):
            key = int(key_col[m])
            num = np.zeros_like(A[m])
            for j in range(A.shape[2]):
                up = node_aids.linear(_from(_perturbed(vals, key, j, eps)), accel)[0].b[m]
                down = node_aids.linear(_from(_perturbed(vals, key, j, -eps)), accel)[0].b[m]
                num[:, j] = -(up - down) / (2 * eps)
            sym = gtsam.Symbol(key).chr()
            atol = 1e-6 * np.abs(A[m]).max()
            if name == "gnss_velocity" and sym == ord("x"):  # the position columns: C_en(r) held fixed
                np.testing.assert_allclose(num[:, 3:], A[m][:, 3:], atol=NEGLECTED[name] * np.abs(A[m]).max())
                np.testing.assert_allclose(num[:, :3], A[m][:, :3], rtol=1e-5, atol=atol)
            else:
                np.testing.assert_allclose(num, A[m], rtol=1e-5, atol=atol, err_msg=f"{name} term {t}")
    if mounting is not None:  # the mounting prior
        np.testing.assert_allclose(prior[0].A[0][0], np.eye(2) / mounting)
        np.testing.assert_allclose(prior[0].b[0], -s0.nhc_mounting / mounting)
    if name == "odometer":  # the scale prior, and the bias the factor leaves out: below its noise
        assert len(prior) == 1 and prior[0].A[0][0, 0, 0] == pytest.approx(1 / 0.02)
        up = node_aids.linear(_from(_perturbed(vals, B(1), 5, 1.7e-4)), accel)[0].b
        assert np.abs(up - fac.b).max() < 0.1  # 0.01 deg/s of gyro bias: a tenth of a sigma or less


def test_zupt_is_gtsams_velocity_prior_with_a_tukey_gate():
    """A ZUPT is a ``PriorFactorVector`` at zero: at a stop its linearisation is ``I / sigma``
    times the square root of Tukey's weight of the whitened velocity; at 14 m/s (a stretch the
    detector takes for a stop) it weighs nothing."""
    from scipy.stats import chi2

    imu, s0 = _imu(), _state()
    keys = {"X": np.array([X(k) for k in range(N)]), "V": np.array([V(k) for k in range(N)]), "B": np.array([B(k) for k in range(N)])}
    zupt = [a for a in _aids() if a.name == "zupt"]
    factors = NodeAids(zupt, imu, T_NODE, keys, 0.02).nonlinear()
    assert len(factors) == 3 and all(isinstance(f, gtsam.PriorFactorVector) for f in factors)
    c = np.sqrt(chi2.ppf(0.999, 3))
    at_rest = gtsam.Values(_values(s0))
    for k in range(N):
        at_rest.update(V(k), np.array([0.005, -0.003, 0.002 * k]))
    for f in factors:
        (key,) = f.keys()
        v = at_rest.atVector(key)
        w = (1.0 - (np.linalg.norm(v / 0.01) / c) ** 2) ** 2
        A, b = f.linearize(at_rest).jacobian()
        np.testing.assert_allclose(A, np.sqrt(w) * np.eye(3) / 0.01, rtol=1e-9)
        np.testing.assert_allclose(-b, np.sqrt(w) * v / 0.01, rtol=1e-9)
        A, b = f.linearize(_values(s0)).jacobian()
        assert not A.any() and not b.any()


def test_an_aid_the_smoother_cannot_take_names_it_and_the_smoother():
    imu = _imu()
    keys = {"X": np.zeros(N, np.int64), "V": np.zeros(N, np.int64), "B": np.zeros(N, np.int64)}
    from aidnav.records import PositionFixes

    fixes = PositionFixes(np.array([1.0]), R_E[None], np.ones((1, 3)))
    with pytest.raises(ConfigError, match=r"^aids: expected aids the factor-graph smoother takes.*got 'fixes'$"):
        NodeAids([PositionFixAid(fixes)], imu, T_NODE, keys, 0.02)


# ---------------------------------------------------------------------------- ground vehicle

GROUND = "scenarios/ground-vehicle.toml"
# the smoother's stochastic model: the MEMS biases and noise; the error terms it does not
# estimate (scale factors, misalignments) switched off
GROUND_MODELLED = [
    "sensors.imu.accel_scale_factor_ppm=0",
    "sensors.imu.gyro_scale_factor_ppm=0",
    "sensors.imu.accel_nonorthogonality_arcsec=0",
    "sensors.imu.gyro_nonorthogonality_arcsec=0",
    "sensors.imu.mounting_misalignment_arcsec=0",
]
VEHICLE_AIDS = '["baro", "fixes", "zupt", "zaru", "nhc"]'
GAPS_S = ((120.0, 135.0), (280.0, 310.0), (345.0, 405.0))  # the scenario's fix outages


def ground_runs(seed: int, aid_lists, extra=(), modelled: bool = True, mounting_sigma=None):
    """Smoother runs on the ground-vehicle drive, one per ``aids`` list, from a start prior drawn
    about the truth and an initial trajectory metres off; the truth at the IMU samples. ``modelled``:
    the IMU errors the smoother does not estimate switched off; ``mounting_sigma`` [rad]: a
    mounting variable."""
    from aidnav.estimation.smoother import ImuNoise, SmootherParams, StatePrior, smooth
    from aidnav.gravity import NormalField
    from aidnav.io.scenario import load_scenario
    from aidnav.pipeline import build_truth, simulate_sensors, vehicle_aids
    from aidnav.records import Trajectory

    tables = [f'estimators.s{i}={{kind="smoother", init="ekf", gravity="normal", aids={a}}}' for i, a in enumerate(aid_lists)]
    cfg = load_scenario(GROUND, [f"scenario.seed={seed}", *(GROUND_MODELLED if modelled else ()), *tables, *extra])
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    ref = data.truth_at_imu
    rng = np.random.default_rng(seed + 31)
    C_en0 = frames.C_en_at(ref.r_e[:1])[0]
    sig_r, sig_v, sig_psi = np.array([1.0, 1.0, 2.0]), np.full(3, 0.05), np.radians([0.1, 0.1, 1.0])
    r0 = ref.r_e[0] + C_en0 @ rng.normal(0.0, sig_r)
    v0 = ref.v_e[0] + C_en0 @ rng.normal(0.0, sig_v)
    C0 = frames.rotvec_to_dcm(C_en0 @ rng.normal(0.0, sig_psi))[0] @ ref.C_eb[0]
    prior = StatePrior(float(ref.t_s[0]), r0, sig_r, v0, sig_v, C0, sig_psi)
    init = Trajectory(ref.t_s, ref.r_e + (r0 - ref.r_e[0]), ref.v_e, ref.C_eb)
    noise = ImuNoise.from_imu_params(cfg.sensors.imu.spec)
    params = SmootherParams(noise, [prior], gravity_field=NormalField(), gravity_sigma_mps2=1e-6, baro_noise_m=cfg.sensors.baro.noise_m,
                            baro_bias_sigma_m=max(cfg.sensors.baro.bias_sigma_m, abs(cfg.sensors.baro.bias_m)), baro_bias_tau_s=cfg.sensors.baro.bias_tau_s,
                            nhc_mounting_sigma=mounting_sigma)  # fmt: skip
    out = []
    for i in range(len(aid_lists)):
        est = cfg.estimators[f"s{i}"]
        aids, _ = vehicle_aids(est, data)
        out.append(smooth(data.imu, init, data.fixes if "fixes" in est.aids else None, data.baro, params=params, aids=aids))
    return out, ref if mounting_sigma is None else (ref, data.errors)


def horizontal_errors(res, ref) -> np.ndarray:
    """Horizontal position error [m] at the smoother's nodes."""
    k = np.searchsorted(ref.t_s, res.trajectory.t_s - 1e-9)
    d_n = np.einsum("nji,nj->ni", frames.C_en_at(ref.r_e[k]), res.trajectory.r_e - ref.r_e[k])
    return np.hypot(d_n[:, 0], d_n[:, 1])


def test_vehicle_aids_beat_the_fixes_alone_in_the_outages():
    """The drive of scenarios/ground-vehicle.toml to the end of its last outage, fixes of 0.1 m
    (so that the gaps show the inertial drift rather than the fixes' noise at their ends): with
    the ZUPT, ZARU and NHC factors the largest horizontal error in each fix outage is smaller
    than with the fixes and baro alone."""
    over = ["scenario.duration_s=420", "sensors.fixes.sigma_m=[0.1, 0.1, 0.2]"]
    odometer = VEHICLE_AIDS.replace(']', ', "odometer"]')
    (plain, aided, odo), ref = ground_runs(11, ['["baro", "fixes"]', VEHICLE_AIDS, odometer], over)
    e0, e1, e2 = horizontal_errors(plain, ref), horizontal_errors(aided, ref), horizontal_errors(odo, ref)
    t = plain.trajectory.t_s
    for a, b in GAPS_S:
        k = (t >= a) & (t < b)
        print(f"gap {a:g}-{b:g} s: largest horizontal error {e0[k].max():.3g} m (fixes, baro), {e1[k].max():.3g} m (+ zupt, zaru, nhc), "
              f"{e2[k].max():.3g} m (+ odometer)")  # fmt: skip
        assert e1[k].max() < e0[k].max() and e2[k].max() < e0[k].max()
    k, sigma = odo.aid_states["odometer_scale"], odo.aid_states["sigma_odometer_scale"]
    print(f"odometer scale factor {k:.5f} +- {sigma:.5f} (true 0.005)")
    assert abs(k - 0.005) < 3 * sigma < 0.002


def test_the_smoother_estimates_the_nhc_mounting():
    """The first 200 s of the ground-vehicle drive (a stop, two corners, a hill and a 15 s outage),
    the IMU 0.5 deg off the vehicle axes (the MEMS preset's mounting misalignment): the mounting
    variable's pitch and yaw are the misalignment's ``(m_Y, m_Z)`` within 3 sigma (the sensor
    axes are ``C_cb = Exp(m)`` from the body's, so the vehicle sees them through
    ``Exp(-m) = Exp(-(0, x_m))`` to first order in the roll), a sigma well below the prior's 1 deg."""
    sigma = np.radians(1.0)
    (res,), (ref, errors) = ground_runs(13, [VEHICLE_AIDS], ["scenario.duration_s=200", "sensors.imu.mounting_misalignment_arcsec=1800"],
                                        mounting_sigma=sigma)  # fmt: skip
    true = np.asarray(errors["imu"].mounting_misalignment_rad)[1:]
    est, sig = np.array(res.aid_states["nhc_mounting"]), np.array(res.aid_states["sigma_nhc_mounting"])
    print(f"mounting pitch, yaw {np.degrees(est).round(3)} +- {np.degrees(sig).round(3)} deg, true {np.degrees(true).round(3)} deg")
    assert (np.abs(est - true) < 3 * sig).all() and (sig < 0.2 * sigma).all()
    assert np.abs(true).max() > 5 * sig.max()  # a misalignment the estimate resolves


def ground_nees(seeds, aids: str = VEHICLE_AIDS, extra=()) -> list[float]:
    """Mean position NEES (3 dof) over the nodes of the aided smoother on the ground-vehicle drive, one per seed."""
    out = []
    for seed in seeds:
        (res,), ref = ground_runs(seed, [aids], extra)
        k = np.searchsorted(ref.t_s, res.trajectory.t_s - 1e-9)
        d_e = res.trajectory.r_e - ref.r_e[k]
        d_n = np.einsum("nji,nj->ni", frames.C_en_at(ref.r_e[k]), d_e)
        out.append(float(np.mean(np.einsum("ni,nij,nj->n", d_n, np.linalg.inv(res.P_r_n_m2), d_n))))
    return out


@pytest.mark.slow
def test_twenty_seed_nees_of_the_aided_smoother_on_the_ground_vehicle_drive():
    """20 seeds of the ground-vehicle drive (the IMU errors the smoother models), fixes, baro,
    ZUPT, ZARU and NHC: the mean position NEES is inside the 95 % chi-square band."""
    from aidnav.analysis.consistency import chi2_band

    values = ground_nees(range(701, 721))
    lo, hi = chi2_band(3, 20, 0.95)
    print(f"mean position NEES over 20 seeds {np.mean(values):.3g}, band ({lo:.3g}, {hi:.3g}); per seed {np.round(values, 2).tolist()}")
    assert lo <= np.mean(values) <= hi


def test_calibrated_imu_inverts_the_ekf_s_calibration_of_the_samples():
    """``calibrated_imu`` takes the last estimate of an EKF's bias, scale-factor and misalignment
    blocks and returns ``(I + K)^-1 (y_tilde - b)``: the samples before those errors."""
    from types import SimpleNamespace

    from aidnav.estimation import StateLayout
    from aidnav.estimation.states import triad_matrix
    from aidnav.pipeline import calibrated_imu

    layout = StateLayout([{"name": n, "sigma0": 1.0} for n in ("pos", "vel", "att", "accel_bias", "gyro_bias", "accel_scale", "gyro_scale",
                                                                 "accel_misalignment", "nhc_mounting")])  # fmt: skip
    x = RNG.normal(0.0, 0.02, layout.size)
    t = np.arange(50) * 0.01
    f, w = RNG.normal(0.0, 5.0, (50, 3)), RNG.normal(0.0, 0.5, (50, 3))
    K_a = triad_matrix(x[layout.slice("accel_scale")], x[layout.slice("accel_misalignment")])
    K_g = triad_matrix(x[layout.slice("gyro_scale")])
    raw = ImuSamples(t, f @ (np.eye(3) + K_a).T + x[layout.slice("accel_bias")], w @ (np.eye(3) + K_g).T + x[layout.slice("gyro_bias")])
    result = SimpleNamespace(labels=layout.labels, estimate=np.vstack([np.zeros(layout.size), x]))  # the EKF's record: the last row counts
    out = calibrated_imu(raw, result)
    np.testing.assert_allclose(out.f_b, f, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.omega_ib_b, w, rtol=0, atol=1e-13)
