"""Gradient map and gradient-map matching: interpolation against the analytic field (with the
fourth-order convergence of a cubic spline), derivative against finite differences, Laplace and
the symmetry of dGamma/dr, files, Jacobians of the map and lever-arm fix measurements against
numerical derivatives, and an end-to-end EKF over the field of ``scenarios/cruise-gradiometer.toml``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import aidnav
from aidnav import frames
from aidnav.errors import ConfigError, DataError
from aidnav.estimation import BlockSpec, StateLayout
from aidnav.estimation.ekf import run_ekf, settings_from_config
from aidnav.estimation.aids import AID_CODES
from aidnav.estimation.measurements import (
    MIN_SIGMA_GRADIENT,
    GyroAttitude,
    component_map,
    gradient_map_match,
    gradient_windows,
    position_fix,
    trace_free_components,
)
from aidnav.gravity import FieldSum, NormalField, PointMasses
from aidnav.gravity.gradient_map import GradientMap
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import build_truth, gravity_source, initial_state, simulate_sensors
from aidnav.records import GradiometerSamples
from aidnav.units import DEG, EOTVOS

DEPTH_M = 6000.0
H0_M = 3000.0
MASSES = PointMasses(
    np.array([48.10, 48.06]) * DEG, np.array([11.70, 11.64]) * DEG, np.array([-DEPTH_M, -DEPTH_M]), np.array([1.2e15, -6.0e14])
)
FIELD = FieldSum(NormalField(), MASSES)
DISTANCE_M = DEPTH_M + H0_M - 1000.0  # nearest approach of a query below (h >= 2000 m) to a mass


def grid(spacing_m: float) -> GradientMap:
    lat = np.arange(47.98, 48.20, spacing_m / 111.2e3) * DEG
    lon = np.arange(11.50, 11.86, spacing_m / 74.4e3) * DEG
    h = np.arange(1000.0, 5000.1, spacing_m)
    return GradientMap.from_field(FIELD, lat, lon, h)


MAP = grid(500.0)


def queries(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return frames.geodetic_to_ecef(rng.uniform(48.01, 48.16, n) * DEG, rng.uniform(11.55, 11.80, n) * DEG, rng.uniform(2000.0, 4000.0, n))


def field_derivative(field, r_e, step_m: float = 1.0) -> np.ndarray:
    out = np.empty((len(r_e), 3, 3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = step_m
        out[..., k] = (field.gradient(r_e + d) - field.gradient(r_e - d)) / (2 * step_m)
    return out


# --------------------------------------------------------------------------- the map


def test_interpolation_matches_the_field_with_fourth_order_convergence():
    """Cubic splines: error ~ (spacing / distance)^4 times the anomaly; halving the spacing gains ~16."""
    r = queries(300)
    anomaly = np.abs(MASSES.gradient(r)).max()
    errs = {}
    for spacing in (1000.0, 500.0):
        m = MAP if spacing == 500.0 else grid(spacing)
        errs[spacing] = np.abs(m.gradient(r) - FIELD.gradient(r)).max()
        assert errs[spacing] < 10.0 * (spacing / DISTANCE_M) ** 4 * anomaly
    assert errs[1000.0] / errs[500.0] > 8.0  # at least third order (16 asymptotically)
    assert errs[500.0] < 0.05 * EOTVOS


def test_derivative_matches_finite_differences_of_the_map_and_of_the_field():
    r = queries(50, seed=2)
    Gamma, D = MAP.gradient_and_derivative(r)
    np.testing.assert_allclose(Gamma, MAP.gradient(r), rtol=0, atol=1e-20)
    # the map's own central differences (1 m): the chain rule through lat, lon, h and C_en
    D_fd = field_derivative(MAP, r)
    scale = np.abs(D).max()
    assert np.abs(D - D_fd).max() < 1e-6 * scale
    # the analytic field: the derivative converges one order slower than the tensor, (h/d)^3
    D_true = field_derivative(FIELD, r)
    assert np.abs(D - D_true).max() < 10.0 * (500.0 / DISTANCE_M) ** 3 * np.abs(field_derivative(MASSES, r)).max()


def test_laplace_and_curl_free_derivative_of_the_map():
    """tr Gamma = 0 in free air; dGamma_ij/dr_k is a third derivative of V, symmetric in all indices.

    The trace holds to round-off (the spline is linear in the node values, whose trace is zero,
    and the normal part is closed-form); the symmetry in (j, k) is not built in and holds to the
    interpolation error of the derivative.
    """
    r = queries(100, seed=3)
    Gamma, D = MAP.gradient_and_derivative(r)
    assert np.abs(np.trace(Gamma, axis1=1, axis2=2)).max() < 1e-6 * EOTVOS
    assert np.abs(np.einsum("niik->nk", D)).max() < 1e-9 * np.abs(D).max()
    assert np.abs(D - np.swapaxes(D, 2, 3)).max() < 10.0 * (500.0 / DISTANCE_M) ** 3 * np.abs(field_derivative(MASSES, r)).max()


def test_outside_query_names_the_point_and_the_extent():
    with pytest.raises(DataError, match=r"lat 48\.500000 deg.*") as err:
        MAP.gradient(frames.geodetic_to_ecef(48.5 * DEG, 11.7 * DEG, 3000.0))
    assert "lat [47.980000" in str(err.value) and "h [1000.0, 5000.0] m" in str(err.value)
    with pytest.raises(DataError, match="h 9000.0 m"):
        MAP.gradient_and_derivative(frames.geodetic_to_ecef(48.1 * DEG, 11.7 * DEG, 9000.0))
    assert MAP.contains(queries(10)).all()


def test_save_load_round_trip_and_bad_files(tmp_path):
    path = tmp_path / "map.npz"
    MAP.save(path)
    with np.load(path) as z:
        assert sorted(z.files) == ["anomaly_ned_E", "h_m", "lat_deg", "lon_deg"]
        assert np.abs(z["anomaly_ned_E"]).max() > 10.0  # stored in eotvos
    back = GradientMap.load(path)
    r = queries(20)
    np.testing.assert_allclose(back.gradient(r), MAP.gradient(r), rtol=0, atol=1e-20)  # 1e-11 E: unit round trip
    np.savez(tmp_path / "bad.npz", lat_deg=[1.0, 2.0, 3.0, 4.0], lon_deg=[1.0, 2.0, 3.0, 4.0], h_m=[0.0, 1.0, 2.0, 3.0])
    with pytest.raises(DataError, match="missing \\['anomaly_ned_E'\\]"):
        GradientMap.load(tmp_path / "bad.npz")
    with pytest.raises(DataError, match="bad2.npz"):
        np.savez(tmp_path / "bad2.npz", lat_deg=[1.0, 2.0, 3.0], lon_deg=[1.0, 2.0, 3.0, 4.0], h_m=[0.0, 1.0, 2.0, 3.0], anomaly_ned_E=np.zeros((3, 4, 4, 3, 3)))
        GradientMap.load(tmp_path / "bad2.npz")
    with pytest.raises(DataError, match="readable"):
        (tmp_path / "text.npz").write_text("not a map")
        GradientMap.load(tmp_path / "text.npz")
    with pytest.raises(DataError, match="symmetric"):
        A = np.zeros((4, 4, 4, 3, 3))
        A[..., 0, 1] = 1e-7
        GradientMap(np.arange(4) * 0.01, np.arange(4) * 0.01, np.arange(4.0), A)


def test_map_around_a_track_covers_it_and_draws_a_trace_free_node_error():
    track = frames.geodetic_to_ecef(np.linspace(48.05, 48.12, 50) * DEG, np.linspace(11.6, 11.75, 50) * DEG, np.full(50, 3000.0))
    clean = GradientMap.around_track(FIELD, track, 1000.0, 2000.0)
    assert clean.contains(track).all()
    sigma = 2.0 * EOTVOS
    noisy = GradientMap.around_track(FIELD, track, 1000.0, 2000.0, error_sigma=sigma, rng=np.random.default_rng(5))
    e = noisy.anomaly_n - clean.anomaly_n
    comps = np.stack([e[..., i, j] for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2))], axis=-1).ravel()
    n = comps.size
    # sample variance of n standard normals: relative sigma sqrt(2 / n); 5 sigma bound
    assert abs(np.mean(comps**2) / sigma**2 - 1.0) < 5.0 * np.sqrt(2.0 / n)
    assert np.abs(np.trace(e, axis1=-2, axis2=-1)).max() < 1e-12 * sigma
    with pytest.raises(ConfigError, match="rng"):
        GradientMap.around_track(FIELD, track, 1000.0, 2000.0, error_sigma=sigma)


# --------------------------------------------------------------------------- measurements

LAYOUT = StateLayout(
    (BlockSpec("pos", 1.0), BlockSpec("vel", 1.0), BlockSpec("att", 1.0), BlockSpec("gravity", 1.0), BlockSpec("gradiometer_bias", 1.0))
)
R_E = frames.geodetic_to_ecef(48.09 * DEG, 11.68 * DEG, 3200.0)[0]
V_E = np.array([120.0, -200.0, 15.0])
C_EB = frames.rotvec_to_dcm(np.array([0.3, -0.2, 1.1]))[0]
C_BM = frames.rotvec_to_dcm(np.array([0.05, 0.1, -0.02]))[0]
S_NOISE = np.diag(np.full(5, 1.0 * EOTVOS))


def unit_tensor(B5):
    T = np.zeros((3, 3))
    for c, (i, j) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2))):
        T[i, j] = T[j, i] = B5[c]
    T[2, 2] = -B5[0] - B5[3]
    return T


def test_component_map_is_the_rotation_of_trace_free_tensors():
    C = frames.rotvec_to_dcm(np.array([0.4, -1.0, 0.7]))[0]
    X = unit_tensor(np.array([1.0, -2.0, 0.5, 3.0, 0.7]))
    np.testing.assert_allclose(trace_free_components(C @ X @ C.T), component_map(C) @ trace_free_components(X), atol=1e-14)
    np.testing.assert_allclose(trace_free_components(np.eye(3) * 7.0 + X), trace_free_components(X), atol=1e-14)


@pytest.mark.parametrize("mounting", ["body", "stabilised"])
def test_map_measurement_jacobian_against_numerical_derivatives(mounting):
    """Central differences ``(z(+d) - z(-d)) / 2 = H d`` (to third order) for d = dr, psi, B; z = 0 at the truth."""
    t_s = 1234.5
    if mounting == "body":
        grad = GradiometerSamples(np.array([0.0, 1.0]), np.zeros((2, 3, 3)), "body", C_bm=C_BM)
        C_ec = C_EB
    else:
        grad = GradiometerSamples(np.array([0.0, 1.0]), np.zeros((2, 3, 3)), "stabilised", C_im=C_BM)
        C_ec = frames.C_ie(t_s)[0].T
    C_em = C_ec @ (grad.C_bm if mounting == "body" else grad.C_im)
    T_true = C_ec.T @ MAP.gradient(R_E)[0] @ C_ec  # rotation-free tensor in carrier axes

    def z(dr=np.zeros(3), psi=np.zeros(3), B=np.zeros(5)):
        T = T_true + C_ec.T @ C_em @ unit_tensor(B) @ C_em.T @ C_ec
        C_hat = frames.rotvec_to_dcm(-psi)[0] @ C_EB
        m = gradient_map_match(LAYOUT, t_s, R_E + dr, V_E, C_hat, np.zeros(3), 0.0, T, 1.0, grad, MAP, S_NOISE, 0.5 * EOTVOS)
        return m

    m0 = z()
    assert np.abs(m0.z).max() < 1e-9 * EOTVOS
    sp, sa, sb = (LAYOUT.slice(b) for b in ("pos", "att", "gradiometer_bias"))
    dr = np.array([40.0, -25.0, 15.0])
    dz = 0.5 * (z(dr=dr).z - z(dr=-dr).z)
    np.testing.assert_allclose(dz, m0.H[:, sp] @ dr, rtol=0, atol=1e-3 * np.abs(dz).max())
    B = np.array([0.5, -0.3, 0.2, 0.4, -0.6]) * EOTVOS
    np.testing.assert_allclose(z(B=B).z, m0.H[:, sb] @ B, rtol=0, atol=1e-12 * EOTVOS)
    psi = np.array([2e-4, -3e-4, 1e-4])
    if mounting == "body":
        dz = 0.5 * (z(psi=psi).z - z(psi=-psi).z)
        np.testing.assert_allclose(dz, m0.H[:, sa] @ psi, rtol=0, atol=1e-6 * np.abs(dz).max())
        assert np.abs(dz).max() > 0.1 * EOTVOS  # 0.3 mrad on the 3000 E normal tensor
    else:
        assert not m0.H[:, sa].any() and np.abs(z(psi=psi).z).max() < 1e-9 * EOTVOS
    assert not m0.H[:, LAYOUT.slice("vel")].any() and not m0.H[:, LAYOUT.slice("gravity")].any()
    # R: the window-mean noise rotated to ECEF plus the map error, counted once per window
    # that shares it (k windows of |v| T_w metres in one node spacing); positive definite
    assert MAP.spacing_m == pytest.approx(500.0, rel=0.01)
    k = MAP.spacing_m / (np.linalg.norm(V_E) * 1.0)
    L = component_map(C_em)
    L_en = component_map(frames.C_en(*frames.ecef_to_geodetic(R_E[None])[:2])[0])
    R = L @ S_NOISE @ S_NOISE.T @ L.T + k * (0.5 * EOTVOS) ** 2 * L_en @ L_en.T + MIN_SIGMA_GRADIENT**2 * np.eye(5)
    np.testing.assert_allclose(m0.R, R, rtol=1e-12, atol=1e-12 * np.abs(R).max())
    assert np.linalg.eigvalsh(m0.R).min() > 0


def test_map_measurement_carries_the_attitude_over_the_time_offset():
    """A body-fixed unit turning at omega: the tensor at t_k + dt needs C_eb(t_k) Exp(omega dt)."""
    grad = GradiometerSamples(np.array([0.0, 1.0]), np.zeros((2, 3, 3)), "body", C_bm=C_BM)
    omega = np.array([0.02, -0.01, 0.05])
    dt = 0.004
    C_t = C_EB @ frames.rotvec_to_dcm(omega * dt)[0]
    r_t = R_E + V_E * dt
    T = C_t.T @ MAP.gradient(r_t)[0] @ C_t
    m = gradient_map_match(LAYOUT, 10.0, R_E, V_E, C_EB, omega, dt, T, 1.0, grad, MAP, S_NOISE, 0.0)
    assert np.abs(m.z).max() < 1e-9 * EOTVOS


def test_fix_lever_arm_jacobian_and_zero_lever_arm_is_bit_identical():
    layout = StateLayout((BlockSpec("pos", 1.0), BlockSpec("vel", 1.0), BlockSpec("att", 1.0)))
    lever = np.array([1.5, -0.4, -2.0])
    r_fix = R_E + C_EB @ lever
    sig = np.array([1.0, 1.0, 2.0])

    def z(dr=np.zeros(3), psi=np.zeros(3)):
        return position_fix(layout, 3.0, R_E + dr, V_E, 0.0, r_fix, sig, frames.rotvec_to_dcm(-psi)[0] @ C_EB, lever)

    m0 = z()
    assert np.abs(m0.z).max() < 1e-9
    psi = np.array([1e-3, -2e-3, 3e-3])
    dz = 0.5 * (z(psi=psi).z - z(psi=-psi).z)  # central: the |psi|^2 |l| term cancels
    np.testing.assert_allclose(dz, m0.H[:, 6:9] @ psi, rtol=0, atol=1e-5 * np.abs(dz).max())
    np.testing.assert_allclose(z(dr=np.array([3.0, -1.0, 2.0])).z, [3.0, -1.0, 2.0], atol=1e-9)
    plain = position_fix(layout, 3.0, R_E, V_E, 0.01, r_fix, sig)
    zero = position_fix(layout, 3.0, R_E, V_E, 0.01, r_fix, sig, C_EB, np.zeros(3))
    assert np.array_equal(plain.z, zero.z) and np.array_equal(plain.H, zero.H) and np.array_equal(plain.R, zero.R)
    with pytest.raises(DataError, match="C_hat_eb"):
        position_fix(layout, 3.0, R_E, V_E, 0.0, r_fix, sig, None, lever)


def test_windows_average_the_samples_and_drop_partial_windows():
    t = np.arange(0.0, 5.05, 0.1)
    T = np.arange(len(t))[:, None, None] * np.ones((1, 3, 3))
    w = gradient_windows(t, T, 1.0, 0.0, 4.75)
    assert len(w.t_s) == 4  # [4, 4.7] holds 8 of 10 samples
    np.testing.assert_allclose(w.t_s, [0.45, 1.45, 2.45, 3.45], atol=1e-12)
    np.testing.assert_allclose(w.T_c[:, 0, 0], [4.5, 14.5, 24.5, 34.5])
    np.testing.assert_allclose(w.duration_s, 1.0)
    with pytest.raises(ConfigError, match="window_s"):
        gradient_windows(t, T, 0.15, 0.0, 5.0)


# --------------------------------------------------------------------------- end to end

SCENARIO = str(Path(__file__).resolve().parents[1] / "scenarios" / "cruise-gradiometer.toml")
DURATION_S = 900.0


def horizontal(res, ref):
    r = ref.r_e[res.k]
    C = frames.C_en(*frames.ecef_to_geodetic(r)[:2])
    dn = np.einsum("nji,nj->ni", C, res.trajectory.r_e - r)[:, :2]
    sig = np.sqrt(np.einsum("nii->ni", np.swapaxes(C, 1, 2) @ res.P_nav[:, :3, :3] @ C))[:, :2]
    return res.trajectory.t_s, dn, sig


@pytest.fixture(scope="module")
def cruise():
    est = "ekf-gradiometer"
    overrides = [
        f"scenario.duration_s={DURATION_S}",
        f'estimators.{est}.aids=["baro", "fixes", "gradient_map"]',
        f"estimators.{est}.gradient_map={{from_truth = true, spacing_m = 1000.0, margin_m = 3000.0, error_E = 0.3}}",
    ]
    cfg = load_scenario(SCENARIO, overrides)
    truth = build_truth(cfg)
    data = simulate_sensors(cfg, truth)
    m = cfg.estimators[est].gradient_map
    gmap = GradientMap.around_track(truth.field, data.truth_at_imu.r_e, m.spacing_m, m.margin_m, error_sigma=m.error_E * EOTVOS, rng=np.random.default_rng(11))
    settings = settings_from_config(cfg.estimators[est], cfg.sensors)
    out = {}
    for name, gradient_map in (("free", None), ("map", gmap)):
        res = run_ekf(
            data.imu, initial_state(data.truth_at_imu), gravity_source(cfg.estimators[est], truth, data), settings,
            fixes=data.fixes, baro=data.baro, gradiometer=data.gradiometer, gradient_map=gradient_map,
        )  # fmt: skip
        out[name] = res
    return out, data.truth_at_imu


def test_map_matching_bounds_the_horizontal_error_inside_its_sigma(cruise):
    """Navigation-grade IMU, airborne gradiometer (gravity and bias states), 15 min over the crust.

    Without the map the horizontal error grows (Schuler-bounded gyro drift plus the integrated
    gradiometer noise); with it, every 1 s window pins the position through dGamma/dr, so the
    error stays bounded and consistent with the filter's sigma.
    """
    res, ref = cruise
    t, dn_free, _ = horizontal(res["free"], ref)
    t, dn, sig = horizontal(res["map"], ref)
    inn = res["map"].innovations
    sel = inn.aid == AID_CODES["gradient_map"]
    assert sel.sum() >= DURATION_S - 2 and inn.accepted[sel].mean() > 0.99
    assert (inn.dim[sel] == 5).all() and inn.innovation.shape[1] == 5
    late = t > DURATION_S / 2
    h_free, h_map = np.hypot(*dn_free.T), np.hypot(*dn.T)
    assert h_map[late].max() < 0.25 * h_free[-1]
    # bounded: the second half is no worse than the first half's worst
    assert h_map[late].max() < max(h_map[~late & (t > 60.0)].max(), 3.0 * np.hypot(*sig[-1]))
    # consistent: the NED errors inside 3 sigma (a correlated process: allow 1 % of the nodes out)
    assert np.mean(np.abs(dn) > 3.0 * sig) < 0.01
    # the pooled NIS of the 5-component measurements: mean 5 for a consistent filter; the map
    # error is spatially correlated, so allow a wide band
    assert 2.5 < inn.nis[sel].mean() < 10.0


def test_scenario_gradient_map_table_is_validated_and_reaches_the_settings():
    est = "ekf-gradiometer"
    base = [f'estimators.{est}.aids=["baro", "gradient_map"]']
    cfg = load_scenario(SCENARIO, [*base, f"estimators.{est}.gradient_map={{from_truth = true, error_E = 0.5, window_s = 2.0}}"])
    m = cfg.estimators[est].gradient_map
    assert (m.spacing_m, m.margin_m) == (1000.0, 5000.0)
    settings = settings_from_config(cfg.estimators[est], cfg.sensors)
    assert settings.map_window_s == 2.0 and settings.map_sigma == pytest.approx(0.5 * EOTVOS)
    assert np.abs(settings.map_noise_density).max() > 0.0
    for extra, match in [
        ([], "gradient_map: expected a gradient_map table exactly when aids has 'gradient_map'"),
        ([f'estimators.{est}.gradient_map={{file = "m.npz", from_truth = true}}'], "exactly one of file"),
        ([f'estimators.{est}.gradient_map={{file = "m.npz", spacing_m = 500.0}}'], "spacing_m"),
        ([f"estimators.{est}.gradient_map={{from_truth = true, error_E = -1.0}}"], "error_E"),
    ]:
        with pytest.raises(ConfigError, match=match):
            load_scenario(SCENARIO, base + extra)


def test_a_relative_map_file_is_taken_from_the_scenario_folder(tmp_path, monkeypatch):
    """Wherever the command runs, ``gradient_map.file = "m.npz"`` names the file beside the scenario."""
    scenario = tmp_path / "case" / "s.toml"
    scenario.parent.mkdir()
    scenario.write_text(Path(SCENARIO).read_text())
    monkeypatch.chdir(tmp_path)
    est = "ekf-gradiometer"
    cfg = load_scenario(scenario, [f'estimators.{est}.aids=["baro", "gradient_map"]', f'estimators.{est}.gradient_map={{file = "m.npz"}}'])
    assert cfg.estimators[est].gradient_map.file == str(scenario.parent / "m.npz")


def test_windows_of_a_rolling_body_are_averaged_in_one_inertial_frame():
    """A body rolling in with angular acceleration (0 -> 0.1 rad/s in 1 s) over a fixed tensor:
    averaged in the turning body axes the mean is off by E; rotated to the body axes at
    the mean time with the gyro-integrated attitude it equals the tensor seen there."""
    alpha = 0.1  # rad/s^2 about a fixed axis
    axis = np.array([0.8, 0.0, 0.6])
    t_imu = np.arange(0.0, 3.0001, 0.01)
    gyro = alpha * t_imu[:, None] * axis
    attitude = lambda t: frames.rotvec_to_dcm(0.5 * alpha * np.asarray(t)[:, None] ** 2 * axis)  # C_{i b}(t), exact
    Gamma = MAP.gradient(R_E)[0]
    t_g = np.arange(0.0, 3.0001, 0.1)
    C = attitude(t_g)
    T_b = np.swapaxes(C, 1, 2) @ Gamma @ C
    w = gradient_windows(t_g, T_b, 1.0, 0.0, 3.0, GyroAttitude(t_imu, gyro))
    C_c = attitude(w.t_s)
    expected = np.swapaxes(C_c, 1, 2) @ Gamma @ C_c
    assert np.abs(w.T_c - expected).max() < 1e-3 * EOTVOS
    naive = gradient_windows(t_g, T_b, 1.0, 0.0, 3.0)
    assert np.abs(naive.T_c - expected).max() > 1.0 * EOTVOS
    # the chain against the exact rotation: exact at the samples for a linear rate (trapezoid),
    # within alpha dt^2 / 8 between them (the step's mean rate carries the attitude)
    chain = GyroAttitude(t_imu, gyro)
    np.testing.assert_allclose(chain(t_imu[::37]), attitude(t_imu[::37]), rtol=0, atol=1e-12)
    q = np.array([0.013, 1.2345, 2.9])
    np.testing.assert_allclose(chain(q), attitude(q), rtol=0, atol=alpha * 0.01**2 / 8)


def test_body_windows_restore_the_rotation_terms_from_the_compensated_rates():
    """A body-fixed unit in a 0.1 rad/s turn with a gyro bias of 2-3e-5 rad/s: the raw rates
    put 2 |omega| |b| (thousands of E) into the restored Omega^2; the aid rebuilds each window
    from the filter's compensated rates, so an exactly compensated bias gives the perfect
    gyro's measurement, and the residual gyro bias enters through H (central differences)."""
    from aidnav.estimation.aids import GradientMapAid, Nominal
    from aidnav.ins.mechanization import StrapdownState
    from aidnav.records import ImuSamples

    layout = StateLayout(tuple(BlockSpec(b, 1.0) for b in ("pos", "vel", "att", "gyro_bias", "gravity", "gradiometer_bias")))
    w = np.array([0.02, -0.01, 0.1])  # inertial body rate [rad/s], constant: a steady turn
    bias = np.array([2e-5, -1e-5, 3e-5])
    t_imu = np.arange(0.0, 4.0001, 0.01)
    t_g = np.arange(0.0, 4.0001, 0.1)
    C_ib = frames.rotvec_to_dcm(w * t_g[:, None])  # body attitude in an inertial frame (Earth's turn neglected over 4 s)
    Gamma_b = np.swapaxes(C_ib, 1, 2) @ MAP.gradient(R_E)[0] @ C_ib
    W = frames.skew(w)
    G_m = C_BM.T @ (Gamma_b - W @ W) @ C_BM  # the sensed tensor, instrument axes
    grad = GradiometerSamples(t_g, G_m, "body", C_bm=C_BM)

    def measurement(raw_bias, compensate, i=1):
        imu = ImuSamples(t_imu, np.zeros((len(t_imu), 3)), np.broadcast_to(w + raw_bias, (len(t_imu), 3)).copy())
        aid = GradientMapAid(imu, grad, MAP, 1.0, S_NOISE, 0.5 * EOTVOS)
        k = int(np.argmin(np.abs(t_imu - aid.t_s[i])))
        z3 = np.zeros(3)
        ins = StrapdownState(k, float(t_imu[k]), R_E, V_E, C_EB, z3, w, z3, w, 0.01, z3, np.zeros((3, 3)))
        return aid.measure(i, Nominal(layout, ins, lambda name, t: np.zeros(3), compensate))

    perfect = measurement(np.zeros(3), lambda triad, raw, t: raw)
    exact = measurement(bias, lambda triad, raw, t: raw - bias)
    raw = measurement(bias, None)  # the record's rates, uncompensated
    np.testing.assert_allclose(exact.z, perfect.z, rtol=0, atol=1e-6 * EOTVOS)
    assert np.abs(raw.z - perfect.z).max() > 1e3 * EOTVOS
    d = np.array([1e-6, -2e-6, 1.5e-6])  # residual gyro bias x_bg: compensated rate = true rate + d
    dz = 0.5 * (measurement(bias, lambda triad, r, t: r - bias + d).z - measurement(bias, lambda triad, r, t: r - bias - d).z)
    H = exact.H[:, layout.slice("gyro_bias")]
    np.testing.assert_allclose(dz, H @ d, rtol=0, atol=1e-6 * np.abs(dz).max())
    assert np.abs(dz).max() > 10 * EOTVOS


def test_pipeline_map_matching_from_the_scenario_keys():
    """The "gradient_map" aid set from the command line (`--set`) on cruise-gradiometer, 10 min:
    the map is built from the true field around the track, the matches are counted in the
    summary, and the gradiometer EKF's horizontal error is well below the unaided one's."""
    base = ["scenario.duration_s=600"]
    with_map = base + [
        'estimators.ekf-gradiometer.aids=["baro", "fixes", "gradient_map"]',
        "estimators.ekf-gradiometer.gradient_map={from_truth = true, spacing_m = 1000.0, margin_m = 3000.0}",
    ]
    runs = {}
    for name, overrides in (("plain", base), ("map", with_map)):
        cfg = load_scenario("scenarios/cruise-gradiometer.toml", overrides)
        cfg = cfg.model_copy(update={"estimators": {"ekf-gradiometer": cfg.estimators["ekf-gradiometer"]}})
        runs[name] = aidnav.run(cfg).summary["runs"]["ekf-gradiometer"]
    assert runs["map"]["measurements"]["gradient_map"] >= 590 and "gradient_map" not in runs["plain"]["measurements"]  # the summary counts the aids of the run
    assert runs["map"]["hpos_max_m"] < 0.5 * runs["plain"]["hpos_max_m"]
    assert runs["map"]["nees_mean"] < 3.0 * 9


def test_map_matching_with_normal_gravity_needs_the_gradiometer_bias_states():
    """Normal gravity aided by map matching against a biased (airborne) gradiometer, 20 min:
    without gradiometer-bias states the filter is overconfident (horizontal errors beyond
    3 sigma, NEES far above 9); with them (uncoupled from the INS, entering only the map
    measurement) its horizontal errors stay inside 3 sigma and its NEES is plausible."""
    over = [
        "scenario.duration_s=1200",
        'estimators.ekf-normal-gravity.aids=["baro", "fixes", "gradient_map"]',
        "estimators.ekf-normal-gravity.gradient_map={from_truth = true, spacing_m = 1000.0, margin_m = 3000.0}",
    ]
    out = {}
    for with_bias in (False, True):
        cfg = load_scenario("scenarios/cruise-gradiometer.toml", over)
        est = cfg.estimators["ekf-normal-gravity"]
        if with_bias:
            est = est.model_copy(update={"states": [*est.states, "gradiometer_bias"]})
        cfg = cfg.model_copy(update={"estimators": {"ekf": est}})
        run = aidnav.run(cfg)
        summary, z = run.summary["runs"]["ekf"], run.arrays["ekf"]
        e_h = np.hypot(z["dr_n_m"][:, 0], z["dr_n_m"][:, 1])
        s_h = np.hypot(z["sigma_r_n_m"][:, 0], z["sigma_r_n_m"][:, 1])
        out[with_bias] = (float(np.mean(e_h > 3.0 * s_h)), summary["nees_mean"], summary["hpos_rms_m"])
    assert out[False][0] > 0.03 and out[False][1] > 12.0
    assert out[True][0] < 0.01 and out[True][1] < 12.0
    assert out[True][2] < out[False][2]
