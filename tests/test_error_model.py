"""Error model F, G, Qc against numerical Jacobians of the full nonlinear ECEF error dynamics,
and the discretisation (Van Loan, Taylor series) against independent oracles."""

from __future__ import annotations

import functools
import zlib

import numpy as np
import pytest
import scipy.linalg
from scipy.spatial.transform import Rotation

from aidnav import earth, frames, units
from aidnav.errors import ConfigError, DataError
from aidnav.estimation.error_model import TAYLOR_MAX_ORDER, ErrorModel, ErrorModelParams, _taylor, continuous_model, discretize
from aidnav.estimation.states import BlockSpec, StateLayout
from aidnav.io.schema import EkfEstimator

OMEGA = frames.skew(earth.OMEGA_IE_E)

# ---------------------------------------------------------------- reference field: monopole + point mass
GM = earth.GM_M3_PER_S2
LAT, LON, H = np.radians(48.1), np.radians(11.6), 3000.0
R0 = frames.geodetic_to_ecef(LAT, LON, H)[0]
C_EN = frames.C_en(LAT, LON)[0]
# 5e14 kg at 8 km depth, 3 km north and 2 km east of the aircraft: about 25 E and 20 mGal
R_MASS = frames.geodetic_to_ecef(LAT, LON, 0.0)[0] + C_EN @ np.array([3000.0, 2000.0, 8000.0])
GM_MASS = earth.G_NEWTON * 5e14


def gamma(r):
    """Gravitation [m/s^2] of the Earth's monopole plus the buried point mass."""
    d = r - R_MASS
    return -GM * r / np.linalg.norm(r) ** 3 - GM_MASS * d / np.linalg.norm(d) ** 3


def Gamma(r):
    """Its gradient tensor [1/s^2] (closed form)."""
    out = np.zeros((3, 3))
    for mu, d in ((GM, r), (GM_MASS, r - R_MASS)):
        n = np.linalg.norm(d)
        out += mu / n**3 * (3.0 * np.outer(d, d) / n**2 - np.eye(3))
    return out


# ---------------------------------------------------------------- a banked aircraft at 250 m/s
SPEED, HEADING, BANK, PITCH = 250.0, np.radians(60.0), np.radians(25.0), np.radians(2.0)
V0 = C_EN @ (SPEED * np.array([np.cos(HEADING) * np.cos(PITCH), np.sin(HEADING) * np.cos(PITCH), -np.sin(PITCH)]))
C0 = C_EN @ frames.C_nb_from_euler(BANK, PITCH, HEADING)[0]
TURN_RATE = 9.81 * np.tan(BANK) / SPEED  # coordinated turn about the local down axis
A0 = np.cross(C_EN @ np.array([0.0, 0.0, TURN_RATE]), V0)  # d v_e / dt of the turn
F_B = C0.T @ (A0 - gamma(R0) + 2.0 * OMEGA @ V0 + OMEGA @ OMEGA @ R0)
W_B = C0.T @ (earth.OMEGA_IE_E + C_EN @ np.array([0.0, 0.0, TURN_RATE])) + np.array([0.002, -0.001, 0.0])
C_EM = Rotation.from_euler("xyz", [0.3, -0.7, 1.9]).as_matrix()  # gradiometer instrument axes


def misalignment(m):
    """Off-diagonal matrix from the components xy, xz, yx, yz, zx, zy (built independently)."""
    return np.array([[0.0, m[0], m[1]], [m[2], 0.0, m[3]], [m[4], m[5], 0.0]])


def trace_free(b):
    """Symmetric trace-free tensor from xx, xy, xz, yy, yz."""
    return np.array([[b[0], b[1], b[2]], [b[1], b[3], b[4]], [b[2], b[4], -b[0] - b[3]]])


def all_blocks(gravity_source):
    """Every block with realistic sigmas and a mix of process models."""
    blocks = [
        BlockSpec("pos", 5.0),
        BlockSpec("vel", 0.05),
        BlockSpec("att", 2e-4),
        BlockSpec("accel_bias", 25 * units.MICRO_G, "random_walk", density=1e-7),
        BlockSpec("gyro_bias", 0.0035 * units.DEG_PER_H, "random_walk", density=1e-11),
        BlockSpec("accel_bias_instability", 5 * units.MICRO_G, "gauss_markov", sigma=5 * units.MICRO_G, tau_s=3600.0),
        BlockSpec("gyro_bias_instability", 0.002 * units.DEG_PER_H, "gauss_markov", sigma=0.002 * units.DEG_PER_H, tau_s=1800.0),
        BlockSpec("accel_scale", 100 * units.PPM),
        BlockSpec("gyro_scale", 10 * units.PPM, "random_walk", density=1e-9),
        BlockSpec("accel_misalignment", 20 * units.ARCSEC),
        BlockSpec("gyro_misalignment", 5 * units.ARCSEC),
    ]
    if gravity_source == "normal":
        blocks.append(BlockSpec("gravity", 20 * units.MGAL, "gauss_markov", sigma=20 * units.MGAL, correlation_length_m=20e3))
    else:
        blocks += [BlockSpec("gravity", 0.1 * units.MGAL), BlockSpec("gradiometer_bias", 1 * units.EOTVOS)]
    blocks.append(BlockSpec("baro_bias", 2.0, "gauss_markov", sigma=2.0, tau_s=3600.0))
    return StateLayout(blocks)


PARAMS = {
    source: ErrorModelParams(
        gravity=source,
        accel_noise_density=30 * units.MICRO_G_PER_SQRT_HZ,
        gyro_noise_density=0.002 * units.DEG_PER_SQRT_H,
        gradiometer_noise_density=1 * units.EOTVOS,
    )
    for source in ("normal", "gradiometer")
}

# perturbation sizes per block for the central differences (realistic error magnitudes)
STEP = {
    "pos": 10.0, "vel": 0.1, "att": 1e-4, "accel_bias": 1e-3, "gyro_bias": 1e-6, "accel_bias_instability": 1e-4,
    "gyro_bias_instability": 1e-7, "accel_scale": 1e-4,
    "gyro_scale": 1e-4, "accel_misalignment": 1e-4, "gyro_misalignment": 1e-4, "gravity": 1e-4,
    "gradiometer_bias": 1e-8, "baro_bias": 1.0,
}
NOISE_STEP = {"acc": 1e-3, "gyro": 1e-6, "gradiometer": 1.0}  # gradiometer inputs are unit noise


def nonlinear_error_rate(layout, source, x, w, params=None):
    """d/dt of the error state from the full nonlinear ECEF equations of truth and INS.

    The truth is the banked aircraft (R0, V0, C0, F_B, W_B); the INS state is built from
    the error ``x`` with the conventions dr = r_hat - r, dv = v_hat - v,
    C_hat = Exp(-psi) C (whose linearisation is (I - [psi x]) C), sensor blocks = errors
    not compensated. ``w`` is the white noise, routed by the model's noise labels.
    """
    blk = {name: x[layout.slice(name)] for name in layout.names}
    zero3 = np.zeros(3)
    params = PARAMS[source] if params is None else params
    noise = {lab: w[i] for i, lab in enumerate(ErrorModel(layout, params).noise_labels)}
    w_acc = np.array([noise[f"acc.{c}"] for c in "xyz"])
    w_gyro = np.array([noise[f"gyro.{c}"] for c in "xyz"])

    r_hat, v_hat = R0 + blk["pos"], V0 + blk["vel"]
    C_hat = Rotation.from_rotvec(-blk["att"]).as_matrix() @ C0
    K_a = np.diag(blk.get("accel_scale", zero3)) + misalignment(blk.get("accel_misalignment", np.zeros(6)))
    K_g = np.diag(blk.get("gyro_scale", zero3)) + misalignment(blk.get("gyro_misalignment", np.zeros(6)))
    f_hat = (np.eye(3) + K_a) @ F_B + blk.get("accel_bias", zero3) + blk.get("accel_bias_instability", zero3) + w_acc
    w_hat = (np.eye(3) + K_g) @ W_B + blk.get("gyro_bias", zero3) + blk.get("gyro_bias_instability", zero3) + w_gyro
    x_g = blk.get("gravity", zero3)
    # normal gravity: the field at r_hat plus the anomaly state; gradiometer gravity: the
    # integrated gravitation gamma(r) + x_g, whatever r_hat
    gamma_hat = gamma(R0) + x_g if source == "gradiometer" else gamma(r_hat) + x_g

    out = np.zeros_like(x)
    out[layout.slice("pos")] = v_hat - V0
    acc_true = C0 @ F_B + gamma(R0) - 2 * OMEGA @ V0 - OMEGA @ OMEGA @ R0
    acc_ins = C_hat @ f_hat + gamma_hat - 2 * OMEGA @ v_hat - OMEGA @ OMEGA @ r_hat
    out[layout.slice("vel")] = acc_ins - acc_true

    # attitude: E = C_hat C^T = Exp(-psi); psi(t + h) along E(t + h) = E Exp(h W), W = E^T dE/dt
    Cdot = C0 @ frames.skew(W_B) - OMEGA @ C0
    Chatdot = C_hat @ frames.skew(w_hat) - OMEGA @ C_hat
    E = C_hat @ C0.T
    W = E.T @ (Chatdot @ C0.T + C_hat @ Cdot.T)
    omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
    h = 0.5

    def psi_at(t):
        return -Rotation.from_matrix(E @ Rotation.from_rotvec(t * omega).as_matrix()).as_rotvec()

    out[layout.slice("att")] = (psi_at(h) - psi_at(-h)) / (2 * h)

    for b in layout.blocks[3:]:
        xb = blk[b.name]
        if b.process == "gauss_markov":
            tau = b.tau_s if b.tau_s is not None else b.correlation_length_m / np.linalg.norm(v_hat)
            out[layout.slice(b.name)] = -xb / tau
        if b.driven:
            out[layout.slice(b.name)] += np.array([noise[lab] for lab in layout.labels[layout.slice(b.name)]])
    if source == "gradiometer":
        S = params.gradiometer_noise_density  # components n_m = S w
        n_m = S @ np.array([noise[f"gradiometer.w{j}"] for j in range(S.shape[1])])
        dGamma_m = trace_free(blk["gradiometer_bias"] + n_m)
        # gamma_hat' = (Gamma(r) + dGamma) v_hat against gamma(r)' = Gamma(r) v
        out[layout.slice("gravity")] += Gamma(R0) @ (v_hat - V0) + C_EM @ dGamma_m @ C_EM.T @ v_hat
    return out


def central_jacobian(fun, n, steps):
    J = np.empty((len(fun(np.zeros(n))), n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = steps[j]
        J[:, j] = (fun(e) - fun(-e)) / (2 * steps[j])
    return J


@functools.cache
def jacobians(source):
    """Analytic F and its numerical counterpart for the all-blocks layout of ``source``."""
    layout = all_blocks(source)
    model = ErrorModel(layout, PARAMS[source])
    F, G, Qc = model.continuous(V0, C0, F_B, W_B, Gamma(R0), C_em=C_EM)
    m = len(model.noise_labels)
    x_steps = np.concatenate([np.full(b.size, STEP[b.name]) for b in layout.blocks])
    F_num = central_jacobian(lambda x: nonlinear_error_rate(layout, source, x, np.zeros(m)), layout.size, x_steps)
    return layout, F, F_num, x_steps


SOURCE_BLOCKS = [(source, b.name) for source in ("normal", "gradiometer") for b in all_blocks(source).blocks]


def _check_columns(name, layout, A, A_num, steps):
    """Compare the response of every state rate to a realistic perturbation of one block.

    Each state row is scaled by the largest response it shows to any realistic
    perturbation, so the tolerance is relative to what that row actually sees.
    """
    dA = (A_num - A) * steps  # change of the rates per realistic perturbation
    scale = np.abs(A_num * steps).max(axis=1, keepdims=True)
    scale[scale == 0] = 1.0
    rel = np.abs(dA) / scale
    worst = rel[:, layout.slice(name)].max()
    assert worst < 1e-6, f"{name}: worst relative Jacobian error {worst:.2e}"


@pytest.mark.parametrize(("source", "name"), SOURCE_BLOCKS)
def test_F_equals_numerical_jacobian_of_nonlinear_error_dynamics(source, name):
    layout, F, F_num, steps = jacobians(source)
    _check_columns(name, layout, F, F_num, steps)
    # and the rows of the block (its own dynamics and what drives it)
    rows = layout.slice(name)
    row_scale = np.abs(F_num[rows] * steps).max(axis=1, keepdims=True)
    row_scale[row_scale == 0] = 1.0
    assert (np.abs((F_num[rows] - F[rows]) * steps) / row_scale).max() < 1e-6


# rebuild of the trace-free components (xx, xy, xz, yy, yz) from the six float outputs of
# aidnav.sensors.gradiometer: white output noise gives correlated component noise
REBUILD = np.array([
    [0.0, -1 / 3, 0.0, 0.0, 0.0, 1 / 3],
    [-0.5, 0.0, 0.0, 0.5, -0.5, 0.0],
    [0.5, 0.0, 0.0, 0.5, 0.5, 0.0],
    [0.0, 1 / 3, -1 / 3, 0.0, 0.0, 0.0],
    [0.5, 0.0, 0.0, -0.5, -0.5, 0.0],
])


def test_rebuild_matrix_matches_the_figures_of_the_gradiometer_module():
    """sigma sqrt(2)/3 on a diagonal, sigma sqrt(3)/2 off the diagonal, zz = -xx - yy."""
    expected = [2**0.5 / 3, 3**0.5 / 2, 3**0.5 / 2, 2**0.5 / 3, 3**0.5 / 2]
    np.testing.assert_allclose(np.sqrt(np.diag(REBUILD @ REBUILD.T)), expected, rtol=1e-15)


@pytest.mark.parametrize("source", ["normal", "gradiometer", "gradiometer-six-outputs"])
def test_G_equals_numerical_jacobian_wrt_white_noise(source):
    if source == "gradiometer-six-outputs":
        source, params = "gradiometer", ErrorModelParams(
            gravity="gradiometer", accel_noise_density=1e-4, gyro_noise_density=1e-6,
            gradiometer_noise_density=2 * units.EOTVOS * REBUILD,
        )
    else:
        params = PARAMS[source]
    layout = all_blocks(source)
    model = ErrorModel(layout, params)
    _, G, _ = model.continuous(V0, C0, F_B, W_B, Gamma(R0), C_em=C_EM)
    w_steps = np.array([NOISE_STEP.get(lab.split(".")[0], 1.0) for lab in model.noise_labels])
    G_num = central_jacobian(
        lambda w: nonlinear_error_rate(layout, source, np.zeros(layout.size), w, params), len(w_steps), w_steps
    )
    scale = np.abs(G_num * w_steps).max(axis=1, keepdims=True)
    scale[scale == 0] = 1.0
    assert (np.abs((G_num - G) * w_steps) / scale).max() < 1e-6
    assert np.abs(G_num).max(axis=0).min() > 0  # every noise input drives some state


def test_key_signs_of_the_psi_convention():
    """With C_hat = (I - [psi x]) C: dv' = +[f_e x] psi and psi' = -C dw (not the opposite)."""
    layout = all_blocks("normal")
    F, _, _ = ErrorModel(layout, PARAMS["normal"]).continuous(V0, C0, F_B, W_B, Gamma(R0))
    v, a, bg = layout.slice("vel"), layout.slice("att"), layout.slice("gyro_bias")
    np.testing.assert_allclose(F[v, a], frames.skew(C0 @ F_B), atol=1e-12)
    np.testing.assert_allclose(F[a, bg], -C0, atol=1e-15)
    # vertical gravity gradient in the velocity error: (Gamma - Omega^2) has about +2 x 1543 E up-up
    up = C_EN @ np.array([0.0, 0.0, -1.0])
    assert up @ F[v, layout.slice("pos")] @ up == pytest.approx(2 * 9.8 / 6.37e6, rel=0.02)


def test_Qc_holds_the_densities_and_gauss_markov_drive():
    layout = all_blocks("normal")
    model = ErrorModel(layout, PARAMS["normal"])
    _, _, Qc = model.continuous(V0, C0, F_B, W_B, Gamma(R0))
    q = dict(zip(model.noise_labels, np.diag(Qc)))
    assert q["acc.y"] == pytest.approx((30 * units.MICRO_G) ** 2)
    assert q["gyro.z"] == pytest.approx((0.002 * units.DEG_PER_SQRT_H) ** 2)
    assert q["gyro_scale.x"] == pytest.approx(1e-18)
    sigma, tau = 2.0, 3600.0
    assert q["baro_bias.h"] == pytest.approx(2 * sigma**2 / tau)
    assert q["gravity.z"] == pytest.approx(2 * (20 * units.MGAL) ** 2 * np.linalg.norm(V0) / 20e3)
    assert np.count_nonzero(Qc - np.diag(np.diag(Qc))) == 0


def test_gauss_markov_blocks_reach_their_stationary_variance():
    """Qd over many correlation times equals sigma^2 (time-based and distance-based tau)."""
    layout = all_blocks("normal")
    F, G, Qc = ErrorModel(layout, PARAMS["normal"]).continuous(V0, C0, F_B, W_B, Gamma(R0))
    for name, sigma, tau in (
        ("baro_bias", 2.0, 3600.0),
        ("gyro_bias_instability", 0.002 * units.DEG_PER_H, 1800.0),
        ("gravity", 20 * units.MGAL, 20e3 / SPEED),
    ):
        s = layout.slice(name)
        _, Qd = discretize(F[s, s], G[s], Qc, 20 * tau)
        np.testing.assert_allclose(np.diag(Qd), sigma**2, rtol=1e-6)
        _, Qd = discretize(F[s, s], G[s], Qc, 0.3 * tau)  # and the transient, closed form
        np.testing.assert_allclose(np.diag(Qd), sigma**2 * (1 - np.exp(-0.6)), rtol=1e-9)


def test_spatial_gauss_markov_is_constant_at_rest():
    layout = all_blocks("normal")
    F, G, Qc = ErrorModel(layout, PARAMS["normal"]).continuous(np.zeros(3), C0, F_B, W_B, Gamma(R0))
    s = layout.slice("gravity")
    assert np.all(np.diag(F)[s] == 0.0)
    assert np.all(np.diag(G @ Qc @ G.T)[s] == 0.0)


def test_truth_gravity_model_has_no_gravity_block_and_gradient_coupling():
    layout = StateLayout([BlockSpec("pos", 1.0), BlockSpec("vel", 0.1), BlockSpec("att", 1e-3)])
    F, G, Qc = continuous_model(layout, V0, C0, F_B, W_B, Gamma(R0), ErrorModelParams(gravity="truth"))
    np.testing.assert_allclose(F[3:6, 0:3], Gamma(R0) - OMEGA @ OMEGA, atol=1e-20)
    assert F.shape == (9, 9) and G.shape == (9, 6) and Qc.shape == (6, 6)


def test_vectorised_over_time_equals_one_call_per_epoch():
    layout = all_blocks("gradiometer")
    model = ErrorModel(layout, PARAMS["gradiometer"])
    rng = np.random.default_rng(7)
    k = 4
    v = V0 + rng.normal(size=(k, 3))
    C = Rotation.from_rotvec(rng.normal(scale=0.1, size=(k, 3))).as_matrix() @ C0
    f = F_B + rng.normal(size=(k, 3))
    w = W_B + rng.normal(scale=0.01, size=(k, 3))
    Gam = np.stack([Gamma(R0 + 100.0 * rng.normal(size=3)) for _ in range(k)])
    F, G, Qc = model.continuous(v, C, f, w, Gam, C_em=C_EM)  # C_em broadcasts
    assert F.shape == (k, layout.size, layout.size)
    for i in range(k):
        Fi, Gi, Qi = model.continuous(v[i], C[i], f[i], w[i], Gam[i], C_em=C_EM)
        np.testing.assert_array_equal(F[i], Fi)
        np.testing.assert_array_equal(G[i], Gi)
        np.testing.assert_array_equal(Qc[i], Qi)


def test_bad_model_input_is_refused():
    gravity_layout = all_blocks("normal")
    with pytest.raises(ConfigError, match="states.gravity"):
        ErrorModel(gravity_layout, ErrorModelParams(gravity="truth"))
    with pytest.raises(ConfigError, match="ErrorModelParams.gravity.*'ellipsoid'"):
        ErrorModelParams(gravity="ellipsoid")
    with pytest.raises(ConfigError, match="accel_noise_density.*-1"):
        ErrorModelParams(accel_noise_density=-1.0)
    model = ErrorModel(all_blocks("gradiometer"), PARAMS["gradiometer"])
    with pytest.raises(DataError, match="C_em"):
        model.continuous(V0, C0, F_B, W_B, Gamma(R0))
    with pytest.raises(DataError, match="f_b.*non-finite"):
        model.continuous(V0, C0, np.array([0.0, np.nan, 9.8]), W_B, Gamma(R0), C_em=C_EM)
    with pytest.raises(DataError, match="C_eb.*shape"):
        model.continuous(V0, C0[:2], F_B, W_B, Gamma(R0), C_em=C_EM)


# ---------------------------------------------------------------- discretisation


@pytest.fixture(scope="module")
def full_model():
    layout = all_blocks("gradiometer")
    F, G, Qc = ErrorModel(layout, PARAMS["gradiometer"]).continuous(V0, C0, F_B, W_B, Gamma(R0), C_em=C_EM)
    return layout, F, G, Qc


def scaled_phi(dPhi, layout):
    """Entry (i, j) times sigma0_j / sigma0_i: the error in state i per typical error of state j."""
    sig = np.sqrt(np.diag(layout.initial_covariance()))
    return dPhi * sig[None, :] / sig[:, None]


def simpson(fun, t, nodes=201):
    s = np.linspace(0.0, t, nodes)
    w = np.full(nodes, 2.0)
    w[1::2] = 4.0
    w[0] = w[-1] = 1.0
    return sum(wi * fun(si) for wi, si in zip(w, s)) * (s[1] - s[0]) / 3.0


@pytest.mark.parametrize("dt_s", [0.1, 10.0])
def test_van_loan_against_expm_and_quadrature(full_model, dt_s):
    layout, F, G, Qc = full_model
    Phi, Qd = discretize(F, G, Qc, dt_s)
    # both are expm evaluations, each rounding to ~1e-16 of max|Phi| (1.5e4 m per rad at 10 s)
    assert np.abs(scaled_phi(Phi - scipy.linalg.expm(F * dt_s), layout)).max() < 1e-9
    Q = G @ Qc @ G.T
    def integrand(s):
        E = scipy.linalg.expm(F * s)
        return E @ Q @ E.T

    Qd_ref = simpson(integrand, dt_s)
    driven = ~((F == 0).all(axis=1) & (G == 0).all(axis=1))  # constant, undriven states get no noise
    d = np.sqrt(np.diag(Qd_ref)[driven])
    np.testing.assert_allclose(
        Qd[np.ix_(driven, driven)] / np.outer(d, d), Qd_ref[np.ix_(driven, driven)] / np.outer(d, d), atol=1e-9
    )
    assert np.abs(Qd[~driven]).max() <= 1e-12 * np.abs(Qd).max()


def test_van_loan_closed_forms():
    """White acceleration on a double integrator, and a scalar Gauss-Markov process."""
    q, dt = 0.3, 2.0
    Phi, Qd = discretize(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), np.array([[q]]), dt)
    np.testing.assert_allclose(Phi, [[1.0, dt], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(Qd, q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]), rtol=1e-12)
    sigma, tau = 1.5, 7.0
    Phi, Qd = discretize(np.array([[-1 / tau]]), np.eye(1), np.array([[2 * sigma**2 / tau]]), dt)
    assert Phi[0, 0] == pytest.approx(np.exp(-dt / tau), rel=1e-14)
    assert Qd[0, 0] == pytest.approx(sigma**2 * (1 - np.exp(-2 * dt / tau)), rel=1e-12)


def test_Qd_symmetric_positive_semidefinite(full_model):
    layout, F, G, Qc = full_model
    for method in ("van-loan", "taylor"):
        _, Qd = discretize(F, G, Qc, 0.1, method)
        assert np.array_equal(Qd, Qd.T)
        d = np.sqrt(np.diag(Qd))
        d[d == 0] = 1.0
        assert np.linalg.eigvalsh(Qd / np.outer(d, d)).min() > -1e-9, method


def test_taylor_series_matches_van_loan_per_step_and_over_an_hour(full_model):
    """At 0.1 s: each step and 36 000 chained steps agree with Van Loan."""
    layout, F, G, Qc = full_model
    dt = 0.1
    Phi_vl, Qd_vl = discretize(F, G, Qc, dt)
    Phi_ts, Qd_ts = discretize(F, G, Qc, dt, "taylor", scale=np.sqrt(np.diag(layout.initial_covariance())))
    d = np.sqrt(np.diag(Qd_vl))
    d[d == 0] = 1.0
    assert np.abs((Qd_ts - Qd_vl) / np.outer(d, d)).max() < 1e-5
    assert np.abs(scaled_phi(Phi_ts - Phi_vl, layout)).max() < 1e-6
    # chained over 1 h of 0.1 s steps (36 000 = 2**5 * 1125): sigmas agree
    P_vl, P_ts = layout.initial_covariance(), layout.initial_covariance()
    A_vl, B_vl, A_ts, B_ts = Phi_vl, Qd_vl, Phi_ts, Qd_ts

    def doubled(A, B):
        return A @ A, A @ B @ A.T + B

    for _ in range(5):
        A_vl, B_vl = doubled(A_vl, B_vl)
        A_ts, B_ts = doubled(A_ts, B_ts)
    for _ in range(1125):
        P_vl = A_vl @ P_vl @ A_vl.T + B_vl
        P_ts = A_ts @ P_ts @ A_ts.T + B_ts
    np.testing.assert_allclose(np.sqrt(np.diag(P_ts)), np.sqrt(np.diag(P_vl)), rtol=1e-9)


def _substeps(F, G, Qc, dt_s, k=100):
    """``Phi`` and ``Qd`` of ``k`` chained Van Loan sub-steps of ``dt_s / k``."""
    Ps, Qs = discretize(F, G, Qc, dt_s / k)
    Phi, Qd = np.eye(len(F)), np.zeros_like(Ps)
    for _ in range(k):
        Phi, Qd = Ps @ Phi, Ps @ Qd @ Ps.T + Qs
    return Phi, Qd


@pytest.mark.parametrize("mounting", ["stabilised", "body"])
def test_every_method_holds_at_the_largest_allowed_step(mounting):
    """At the schema's largest covariance step, 10 s, both methods equal 100 chained sub-steps to
    1e-3 (correlation-scaled ``Qd``, sigma-scaled ``Phi``), with and without a scale; a fixed
    third-order series would not (it drops the dt^5 chain gyro noise -> psi -> dv -> dr:
    0.6 % or more of the position ``Qd`` there). The body-fixed gradiometer has the longest chains."""
    layout = all_blocks("gradiometer")
    params = ErrorModelParams(
        gravity="gradiometer", accel_noise_density=30 * units.MICRO_G_PER_SQRT_HZ, gyro_noise_density=0.002 * units.DEG_PER_SQRT_H,
        gradiometer_noise_density=1 * units.EOTVOS, gradiometer_mounting=mounting, gyro_sampling_noise_density=3e-6 if mounting == "body" else 0.0,
    )  # fmt: skip
    F, G, Qc = ErrorModel(layout, params).continuous(V0, C0, F_B, W_B, Gamma(R0), C_em=C_EM)
    dt = EkfEstimator.model_fields["covariance_step_s"].metadata[-1].le
    assert dt == 10.0
    Phi_ref, Qd_ref = _substeps(F, G, Qc, dt)
    d = np.sqrt(np.diag(Qd_ref))
    d[d == 0] = 1.0

    def errors(Phi, Qd):
        return np.abs((Qd - Qd_ref) / np.outer(d, d)).max(), np.abs(scaled_phi(Phi - Phi_ref, layout)).max()

    sigma0 = np.sqrt(np.diag(layout.initial_covariance()))
    for result in (discretize(F, G, Qc, dt), discretize(F, G, Qc, dt, "taylor"), discretize(F, G, Qc, dt, "taylor", scale=sigma0)):
        assert max(errors(*result)) < 1e-3
    third = _taylor(F[None], G[None], Qc[None], dt, 1e-300, 3, sigma0)  # three terms, no convergence test
    assert errors(third[0][0], third[1][0])[0] > 1e-3


def test_taylor_falls_back_on_van_loan_where_it_does_not_converge():
    """A Gauss-Markov state with ``dt / tau = 20``: the series would need some 60 terms."""
    F, G, Qc = np.array([[-2.0]]), np.eye(1), np.array([[4.0]])
    Phi, Qd = discretize(F, G, Qc, 10.0, "taylor")
    assert not _taylor(F[None], G[None], Qc[None], 10.0, 1e-10, TAYLOR_MAX_ORDER, np.zeros(1))[2][0]
    assert Phi[0, 0] == pytest.approx(np.exp(-20.0), rel=1e-9)
    assert Qd[0, 0] == pytest.approx(1.0 - np.exp(-40.0), rel=1e-12)


def test_discretize_vectorised_and_bad_input(full_model):
    layout, F, G, Qc = full_model
    F2 = np.stack([F, 1.1 * F])
    for method in ("van-loan", "taylor"):
        Phi, Qd = discretize(F2, G, Qc, 0.1, method)
        for i in range(2):
            Pi, Qi = discretize(F2[i], G, Qc, 0.1, method)
            np.testing.assert_allclose(Phi[i], Pi, rtol=1e-13, atol=1e-18)
            np.testing.assert_allclose(Qd[i], Qi, rtol=1e-13, atol=1e-30)
    with pytest.raises(ConfigError, match="dt_s.*-0.1"):
        discretize(F, G, Qc, -0.1)
    with pytest.raises(ConfigError, match="method.*'pade'"):
        discretize(F, G, Qc, 0.1, "pade")
    with pytest.raises(ConfigError, match="tol"):
        discretize(F, G, Qc, 0.1, "taylor", 0.0)
    with pytest.raises(ConfigError, match=r"discretize\.scale"):
        discretize(F, G, Qc, 0.1, "taylor", scale=np.ones(3))
    with pytest.raises(DataError, match="discretize"):
        discretize(F, G[:, :3], Qc, 0.1)


# ---------------------------------------------------------------- state layout


def test_layout_slices_sizes_labels_and_initial_covariance():
    layout = all_blocks("gradiometer")
    assert layout.size == 9 + 6 * 3 + 2 * 6 + 3 + 5 + 1
    assert layout.names[:3] == ("pos", "vel", "att")
    assert layout.slice("att") == slice(6, 9)
    assert layout.slice("accel_misalignment") == slice(9 + 6 * 3, 9 + 6 * 3 + 6)  # after 6 triads
    assert layout.slice("gradiometer_bias") == slice(27 + 12 + 3, 27 + 12 + 8)
    assert layout.slice("baro_bias") == slice(47, 48)
    assert layout.labels[layout.slice("accel_misalignment")] == ("accel_misalignment.xy", "accel_misalignment.xz",
        "accel_misalignment.yx", "accel_misalignment.yz", "accel_misalignment.zx", "accel_misalignment.zy")
    assert layout.labels[layout.slice("gradiometer_bias")][-1] == "gradiometer_bias.yz"
    assert len(set(layout.labels)) == layout.size
    P0 = layout.initial_covariance()
    assert P0[layout.slice("vel"), layout.slice("vel")].diagonal() == pytest.approx([0.05**2] * 3)
    assert P0[47, 47] == 4.0 and np.count_nonzero(P0 - np.diag(np.diag(P0))) == 0
    assert "gravity" in layout and "baro" not in layout
    assert layout["gyro_bias_instability"].tau_s[0] == 1800.0


def test_the_33_state_pyins_layout():
    """9 navigation + gyro and accelerometer bias + full 3x3 scale/misalignment matrix each."""
    names = ["pos", "vel", "att", "gyro_bias", "accel_bias", "gyro_scale", "gyro_misalignment",
             "accel_scale", "accel_misalignment"]
    layout = StateLayout([{"name": n, "sigma0": 1e-3} for n in names])
    assert layout.size == 33
    # the full 3x3 matrix of a triad is scale (diagonal) + misalignment (off-diagonal)
    K = np.zeros((3, 3))
    K[np.diag_indices(3)] = 1.0
    for label in layout.labels[layout.slice("gyro_misalignment")]:
        i, j = ("xyz".index(c) for c in label.split(".")[1])
        K[i, j] += 1.0
    np.testing.assert_array_equal(K, np.ones((3, 3)))
    model = ErrorModel(layout, ErrorModelParams(gravity="normal"))
    F, _, _ = model.continuous(V0, C0, F_B, W_B, Gamma(R0))
    assert F.shape == (33, 33)


@pytest.mark.parametrize(
    ("blocks", "match"),
    [
        ([("pos", {}), ("vel", {}), ("att", {}), ("acc_bais", {})], "acc_bais"),
        ([("vel", {}), ("pos", {}), ("att", {})], r"\['pos', 'vel', 'att'\] first"),
        ([("pos", {}), ("vel", {}), ("att", {}), ("baro_bias", {}), ("baro_bias", {})], "each block once.*baro_bias"),
        ([("pos", {"sigma0": -1.0}), ("vel", {}), ("att", {})], r"states\.pos\.sigma0.*-1\.0"),
        ([("pos", {"sigma0": [1.0, 2.0]}), ("vel", {}), ("att", {})], r"states\.pos\.sigma0.*3 numbers"),
        ([("pos", {}), ("vel", {"process": "random_walk", "density": 1.0}), ("att", {})], r"states\.vel\.process.*random_walk"),
        ([("pos", {}), ("vel", {}), ("att", {}), ("accel_bias", {"process": "random_walk"})], r"states\.accel_bias\.density.*None"),
        ([("pos", {}), ("vel", {}), ("att", {}), ("accel_bias", {"process": "brownian"})], r"accel_bias\.process.*'brownian'"),
        ([("pos", {}), ("vel", {}), ("att", {}), ("accel_bias", {"tau_s": 10.0})], r"states\.accel_bias\.tau_s.*10\.0"),
        ([("pos", {}), ("vel", {}), ("att", {}), ("baro_bias", {"process": "gauss_markov", "sigma": 2.0})], r"baro_bias\.tau_s.*exactly one"),
        ([("pos", {}), ("vel", {}), ("att", {}), ("baro_bias", {"process": "gauss_markov", "sigma": 2.0, "tau_s": 0.0})], r"baro_bias\.tau_s.*> 0.*0\.0"),
        ([("pos", {}), ("vel", {}), ("att", {}), ("gradiometer_bias", {})], r"gradiometer_bias.*'gravity'"),
        ([("pos", {}), ("vel", {}), ("att", {}), ("baro_bias", {"sigma_0": 1.0})], r"states\.baro_bias.*'sigma_0'"),
    ],
)
def test_bad_layouts_name_the_block_and_the_value(blocks, match):
    tables = [{"name": name, "sigma0": 1.0, **extra} for name, extra in blocks]
    with pytest.raises(ConfigError, match=match):
        StateLayout(tables)


def test_layout_lookup_of_an_absent_block_is_an_error():
    layout = StateLayout([BlockSpec("pos", 1.0), BlockSpec("vel", 1.0), BlockSpec("att", 1.0)])
    with pytest.raises(ConfigError, match="baro_bias"):
        layout.slice("baro_bias")
    with pytest.raises(ConfigError, match="states.*sigma0.*a value"):
        StateLayout([{"name": "pos"}, {"name": "vel", "sigma0": 1.0}, {"name": "att", "sigma0": 1.0}])


# ---------------------------------------------------------------- perturbation test over 60 s


def rk4_path(y0, rate, dt, steps):
    out = [y0]
    y = y0
    for _ in range(steps):
        k1 = rate(y)
        k2 = rate(y + 0.5 * dt * k1)
        k3 = rate(y + 0.5 * dt * k2)
        k4 = rate(y + dt * k3)
        y = y + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(y)
    return np.array(out)


def joint_rate(layout, source):
    """Rates of the truth and the INS side by side, each (r, v, C, g, sensor errors): :func:`full_rate`
    with the truth's position as the gradiometer's."""
    rate = full_rate(layout, source)

    def joint(y):
        half = len(y) // 2
        return np.concatenate([rate(y[:half], y[:3]), rate(y[half:], y[:3])])

    return joint


def full_rate(layout, source):
    """Rates of (r, v, C, g, sensor errors) of the full nonlinear ECEF INS with constant body inputs.

    The sensor errors (every block after ``att`` except ``gravity``, in layout order)
    follow their deterministic process (constant, or -x/tau for a Gauss-Markov block)
    and corrupt the INS inputs as (I + K) y + b. Normal gravity: ``g = x_g`` is added to
    the field at ``r``. Gradiometer gravity: ``g`` is the gravitation itself, integrated
    from the tensor (with its bias) at the true position ``r_ref`` (the second argument).
    """
    sensors = [b for b in layout.blocks[3:] if b.name != "gravity"]
    start = dict(zip([b.name for b in sensors], 18 + np.cumsum([0] + [b.size for b in sensors[:-1]])))

    def rate(y, r_ref):
        r, v, C, x_g = y[0:3], y[3:6], y[6:15].reshape(3, 3), y[15:18]
        s = {b.name: y[start[b.name] : start[b.name] + b.size] for b in sensors}
        zero3 = np.zeros(3)
        K_a = np.diag(s.get("accel_scale", zero3)) + misalignment(s.get("accel_misalignment", np.zeros(6)))
        K_g = np.diag(s.get("gyro_scale", zero3)) + misalignment(s.get("gyro_misalignment", np.zeros(6)))
        f = (np.eye(3) + K_a) @ F_B + s.get("accel_bias", zero3) + s.get("accel_bias_instability", zero3)
        w = (np.eye(3) + K_g) @ W_B + s.get("gyro_bias", zero3) + s.get("gyro_bias_instability", zero3)
        out = np.zeros_like(y)
        out[0:3] = v
        g = x_g if source == "gradiometer" else gamma(r) + x_g
        out[3:6] = C @ f + g - 2 * OMEGA @ v - OMEGA @ OMEGA @ r
        out[6:15] = (C @ frames.skew(w) - OMEGA @ C).ravel()
        if source == "gradiometer":
            out[15:18] = (Gamma(r_ref) + C_EM @ trace_free(s["gradiometer_bias"]) @ C_EM.T) @ v
        for b in layout.blocks[3:]:
            if b.process == "gauss_markov":
                tau = b.tau_s if b.tau_s is not None else b.correlation_length_m / np.linalg.norm(v)
                i = 15 if b.name == "gravity" else start[b.name]
                out[i : i + b.size] = -y[i : i + b.size] / tau
        return out

    return rate


@pytest.mark.parametrize(("source", "name"), SOURCE_BLOCKS)
def test_linear_model_predicts_the_nonlinear_error_growth(source, name):
    """A realistic error in one block, 60 s of the full nonlinear INS: Phi x0 predicts dr, dv, psi."""
    layout = all_blocks(source)
    model = ErrorModel(layout, PARAMS[source])
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    x0 = np.zeros(layout.size)
    x0[layout.slice(name)] = STEP[name] * rng.choice([-1.0, 1.0], size=layout[name].size) * rng.uniform(0.5, 1, layout[name].size)
    sens = x0[9:].copy()
    sens_nl = np.delete(sens, np.s_[layout.slice("gravity").start - 9 : layout.slice("gravity").stop - 9])
    dt, steps = 0.1, 600  # 60 s; Phi over 0.2 s uses the truth at the midpoint
    g0 = gamma(R0) if source == "gradiometer" else np.zeros(3)
    y_true = np.concatenate([R0, V0, C0.ravel(), g0, np.zeros_like(sens_nl)])
    C_hat0 = Rotation.from_rotvec(-x0[6:9]).as_matrix() @ C0
    y_ins = np.concatenate([R0 + x0[0:3], V0 + x0[3:6], C_hat0.ravel(), g0 + x0[layout.slice("gravity")], sens_nl])
    both = rk4_path(np.concatenate([y_true, y_ins]), joint_rate(layout, source), dt, steps)
    truth, ins = both[:, : len(y_true)], both[:, len(y_true) :]
    mid = truth[1::2]
    F, G, Qc = model.continuous(mid[:, 3:6], mid[:, 6:15].reshape(-1, 3, 3), F_B, W_B,
                                np.stack([Gamma(r) for r in mid[:, 0:3]]), C_em=C_EM)
    Phi, _ = discretize(F, G, Qc, 2 * dt, "taylor")
    x = x0
    for P in Phi:
        x = P @ x
    C_T, C_hat_T = truth[-1, 6:15].reshape(3, 3), ins[-1, 6:15].reshape(3, 3)
    nl = np.concatenate([ins[-1, 0:6] - truth[-1, 0:6], -Rotation.from_matrix(C_hat_T @ C_T.T).as_rotvec()])
    lin = x[0:9]
    # 2e-4: the neglected second-order attitude terms (psi ~ 1e-4 rad) are up to 6e-5 of the first-order ones
    for part, sl in (("pos", slice(0, 3)), ("vel", slice(3, 6)), ("att", slice(6, 9))):
        err = np.linalg.norm(lin[sl] - nl[sl])
        assert err <= 2e-4 * np.linalg.norm(nl[sl]) + {"pos": 1e-6, "vel": 1e-8, "att": 1e-12}[part], (part, lin[sl], nl[sl])
    g = layout.slice("gravity")
    dg = ins[-1, 15:18] - truth[-1, 15:18]
    assert np.linalg.norm(x[g] - dg) <= 2e-4 * np.linalg.norm(dg) + 1e-12, (x[g], dg)


def test_with_normal_gravity_the_gradiometer_bias_is_uncoupled():
    """Normal gravity: the gradiometer's bias does not enter the INS (no row of F but its own
    process), so it can be carried for the gradient-map measurement alone."""
    layout = all_blocks("gradiometer")
    model = ErrorModel(layout, ErrorModelParams(gravity="normal"))
    assert not model.needs_C_em
    F, G, Qc = model.continuous(V0, C0, F_B, W_B, Gamma(R0))
    gb = layout.slice("gradiometer_bias")
    others = np.r_[0 : gb.start, gb.stop : layout.size]
    assert not F[others][:, gb].any()
    coupled = ErrorModel(layout, PARAMS["gradiometer"]).continuous(V0, C0, F_B, W_B, Gamma(R0), C_em=C_EM)[0]
    assert coupled[others][:, gb].any()  # with gradiometer gravity it drives the gravity error
