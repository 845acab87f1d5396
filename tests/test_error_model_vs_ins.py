"""The linear error model against the real (nonlinear) strapdown mechanization, one case per block.

For each block an initial-state or sensor error ``x0`` is injected into a second
mechanization of the same ideal IMU record (the first one is the reference); the difference
of the two solutions after 120 s of a manoeuvring flight (a 25 deg banked turn and a
climb) must equal ``Phi(120 s) x0``, the chained discretised transition of
:class:`aidnav.estimation.ErrorModel` evaluated along the reference. The perturbations are
small enough that second-order terms stay below 1 % of the response, so the tolerance is
2 % of the response (plus millimetre-level floors): a wrong sign, a missing coupling or a
transposed matrix fails by 100 % or more.

``baro_bias`` has no INS dynamics (it is a measurement block: tests/test_measurements.py);
the ``gravity`` block of a normal-gravity INS is the anomaly process itself, so ``gravity``
is checked with gradiometer-derived gravity (an error of the known initial gravitation).

The second half repeats every case over one hour of free-inertial flight with gradiometer
gravity (a perfect IMU and gradiometer, one fix: the initial state), where the gravitation
error integrated from the tensor measured on the true path must be the whole error
``gamma_hat - gamma(r)`` (a model that keeps ``Gamma dr`` and integrates only the tensor
error misses the turn of the tensor along the track: 1-2 % here); the perturbations are
small enough that the response is linear to 1e-4, and the tolerance is 1e-3 of it.
"""

from __future__ import annotations

import numpy as np
import pytest

from aidnav import frames
from aidnav.estimation import BlockSpec, ErrorModel, ErrorModelParams, StateLayout, discretize
from aidnav.estimation.states import GRADIENT_COMPONENTS, MISALIGNMENT_PAIRS
from aidnav.gravity import NormalField
from aidnav.ins import FieldGravity, GradiometerGravity, mechanize
from aidnav.records import GradiometerSamples, ImuSamples, Trajectory
from aidnav.sensors.ideal import ideal_gradients, ideal_imu
from aidnav.truth import Climb, Level, Start, Turn, build_profile
from aidnav.units import DEG, EOTVOS

NORMAL = NormalField()
RATE_HZ = 100.0
DURATION_S = 120.0
STEP = 10  # covariance step: 0.1 s


@pytest.fixture(scope="module")
def flight():
    start = Start(48.1 * DEG, 11.6 * DEG, 3000.0, 60.0 * DEG, 250.0)
    profile = build_profile(start, [Level(10.0), Turn(-90.0 * DEG, 25.0 * DEG), Climb(40.0, 5.0, 10.0), Level(60.0)])
    t = np.arange(int(DURATION_S * RATE_HZ) + 1) / RATE_HZ
    motion = profile.motion(t)
    imu = ideal_imu(motion, NORMAL)
    t_g = np.arange(int(DURATION_S * 10) + 1) / 10.0
    grad = ideal_gradients(profile.motion(t_g), NORMAL, "stabilised")
    initial = Trajectory(t[:1], motion.r_e[:1], motion.v_e[:1], motion.C_eb[:1])
    return imu, grad, initial


def _error(a: Trajectory, b: Trajectory) -> np.ndarray:
    """``(dr, dv, psi)`` of ``b`` relative to ``a`` at the last sample, ``C_b = (I - [psi x]) C_a``."""
    psi = -frames.dcm_to_rotvec(b.C_eb[-1] @ a.C_eb[-1].T)[0]
    return np.concatenate([b.r_e[-1] - a.r_e[-1], b.v_e[-1] - a.v_e[-1], psi])


def _transition(layout, params, imu, ref: Trajectory, grad=None, step: int = STEP) -> np.ndarray:
    """``Phi`` chained over steps of ``step`` IMU samples, ``F`` at each step's midpoint sample of the reference."""
    model = ErrorModel(layout, params)
    k = np.arange(0, len(imu) - 1, step) + step // 2
    C_em = None
    if model.needs_C_em:
        C_em = np.swapaxes(frames.C_ie(imu.t_s[k]), 1, 2) @ grad.C_im
    F, G, Qc = model.continuous(ref.v_e[k], ref.C_eb[k], imu.f_b[k], imu.omega_ib_b[k], NORMAL.gradient(ref.r_e[k]), C_em)
    Phi, _ = discretize(F, G, Qc, float(imu.t_s[step] - imu.t_s[0]), method="taylor")
    out = np.eye(layout.size)
    for P in Phi:
        out = P @ out
    return out


def _predicted(layout, params, imu, ref: Trajectory, x0, grad=None) -> np.ndarray:
    """``Phi x0`` chained over 0.1 s steps."""
    return _transition(layout, params, imu, ref, grad) @ np.asarray(x0, dtype=float)


def _check(predicted, actual, floors, rtol=0.02):
    """Per navigation block: ``|pred - act| <= rtol |act| + floor``."""
    for i, (name, floor) in enumerate(zip(("dr", "dv", "psi"), floors)):
        p, a = predicted[3 * i : 3 * i + 3], actual[3 * i : 3 * i + 3]
        assert np.linalg.norm(p - a) <= rtol * np.linalg.norm(a) + floor, f"{name}: predicted {p}, mechanized {a}"


def _layout(*extra: BlockSpec) -> StateLayout:
    return StateLayout((BlockSpec("pos", 1.0), BlockSpec("vel", 1.0), BlockSpec("att", 1.0), *extra))


FLOORS = (1e-3, 1e-5, 1e-9)  # m, m/s, rad


@pytest.mark.parametrize(
    "block, x_nav0",
    [
        ("pos", np.r_[30.0, -20.0, 10.0, 0, 0, 0, 0, 0, 0]),
        ("vel", np.r_[0, 0, 0, 0.1, -0.05, 0.08, 0, 0, 0]),
        ("att", np.r_[0, 0, 0, 0, 0, 0, 2e-4, -1e-4, 3e-4]),
    ],
)
def test_navigation_blocks_follow_phi(flight, block, x_nav0):
    imu, _, initial = flight
    ref = mechanize(imu, initial, FieldGravity(NORMAL))
    C = frames.rotvec_to_dcm(-x_nav0[6:9])[0] @ initial.C_eb[0]
    pert = Trajectory(initial.t_s, initial.r_e + x_nav0[0:3], initial.v_e + x_nav0[3:6], C[None])
    out = mechanize(imu, pert, FieldGravity(NORMAL))
    pred = _predicted(_layout(), ErrorModelParams("normal"), imu, ref, x_nav0)
    actual = _error(ref, out)
    assert np.linalg.norm(actual[:3]) > 1.0  # the perturbation does propagate
    _check(pred, actual, FLOORS)


def _misalignment(values):
    M = np.zeros((3, 3))
    for c, (i, j) in enumerate(MISALIGNMENT_PAIRS):
        M[i, j] = values[c]
    return M


SENSOR_CASES = {
    # block: (spec, perturbation value, function (f, w, t, value) -> (f_tilde, w_tilde))
    "accel_bias": (BlockSpec("accel_bias", 1.0), np.r_[2e-4, -1e-4, 3e-4], lambda f, w, t, b: (f + b, w)),
    "gyro_bias": (BlockSpec("gyro_bias", 1.0), np.r_[1e-6, -2e-6, 1.5e-6], lambda f, w, t, b: (f, w + b)),
    "accel_bias_instability": (
        BlockSpec("accel_bias_instability", 1.0, process="gauss_markov", sigma=1.0, tau_s=40.0),
        np.r_[3e-4, 2e-4, -3e-4],
        lambda f, w, t, b: (f + b * np.exp(-t / 40.0)[:, None], w),
    ),
    "gyro_bias_instability": (
        BlockSpec("gyro_bias_instability", 1.0, process="gauss_markov", sigma=1.0, tau_s=40.0),
        np.r_[-2e-6, 1e-6, 2e-6],
        lambda f, w, t, b: (f, w + b * np.exp(-t / 40.0)[:, None]),
    ),
    "accel_scale": (BlockSpec("accel_scale", 1.0), np.r_[3e-4, -2e-4, 1e-4], lambda f, w, t, s: (f * (1 + s), w)),
    "gyro_scale": (BlockSpec("gyro_scale", 1.0), np.r_[2e-4, 3e-4, -4e-4], lambda f, w, t, s: (f, w * (1 + s))),
    "accel_misalignment": (
        BlockSpec("accel_misalignment", 1.0),
        np.r_[1e-4, -2e-4, 1.5e-4, -1e-4, 2e-4, 1e-4],
        lambda f, w, t, m: (f + f @ _misalignment(m).T, w),
    ),
    "gyro_misalignment": (
        BlockSpec("gyro_misalignment", 1.0),
        np.r_[2e-4, 1e-4, -2e-4, 1e-4, -1e-4, 2e-4],
        lambda f, w, t, m: (f, w + w @ _misalignment(m).T),
    ),
}


@pytest.mark.parametrize("block", list(SENSOR_CASES))
def test_sensor_blocks_follow_phi(flight, block):
    imu, _, initial = flight
    spec, value, corrupt = SENSOR_CASES[block]
    ref = mechanize(imu, initial, FieldGravity(NORMAL))
    f, w = corrupt(imu.f_b, imu.omega_ib_b, imu.t_s, value)
    out = mechanize(ImuSamples(imu.t_s, f, w), initial, FieldGravity(NORMAL))
    x0 = np.concatenate([np.zeros(9), value])
    pred = _predicted(_layout(spec), ErrorModelParams("normal"), imu, ref, x0)
    actual = _error(ref, out)
    assert np.linalg.norm(actual[:3]) > 1.0
    _check(pred, actual, FLOORS)


def test_gravity_block_with_gradiometer_gravity_follows_phi(flight):
    """An error of the known initial gravitation is carried by the integrator: ``x_g`` constant."""
    imu, grad, initial = flight
    gamma0 = NORMAL.gravitation(initial.r_e)[0]
    dg = np.r_[2e-4, -1e-4, 1.5e-4]
    ref = mechanize(imu, initial, GradiometerGravity(grad, gamma0))
    out = mechanize(imu, initial, GradiometerGravity(grad, gamma0 + dg))
    layout = _layout(BlockSpec("gravity", 1.0))
    pred = _predicted(layout, ErrorModelParams("gradiometer"), imu, ref, np.concatenate([np.zeros(9), dg]), grad)
    actual = _error(ref, out)
    assert np.linalg.norm(actual[:3]) > 1.0
    _check(pred, actual, FLOORS)


def test_gradiometer_bias_block_follows_phi(flight):
    """A constant trace-free tensor bias ``B`` integrates to ``eps' = C_em B C_me v``."""
    imu, grad, initial = flight
    b = np.r_[30.0, -20.0, 25.0, 15.0, -25.0] * EOTVOS  # xx, xy, xz, yy, yz
    B = np.zeros((3, 3))
    for c, (i, j) in enumerate(GRADIENT_COMPONENTS):
        B[i, j] = B[j, i] = b[c]
    B[2, 2] = -B[0, 0] - B[1, 1]
    biased = GradiometerSamples(grad.t_s, grad.G_m + B, grad.mounting, grad.C_bm, grad.C_im)
    gamma0 = NORMAL.gravitation(initial.r_e)[0]
    ref = mechanize(imu, initial, GradiometerGravity(grad, gamma0))
    out = mechanize(imu, initial, GradiometerGravity(biased, gamma0))
    layout = _layout(BlockSpec("gravity", 1.0), BlockSpec("gradiometer_bias", 1.0))
    x0 = np.concatenate([np.zeros(12), b])
    pred = _predicted(layout, ErrorModelParams("gradiometer"), imu, ref, x0, grad)
    actual = _error(ref, out)
    assert np.linalg.norm(actual[:3]) > 1.0
    _check(pred, actual, FLOORS)


# --------------------------------------------------------------------------- one hour, gradiometer gravity

HOUR_RATE_HZ = 20.0  # a perfect IMU: the mechanization's own sampling errors are common to both runs
HOUR_STEP = 2  # 0.1 s
HOUR_FLOORS = (1e-3, 1e-6, 1e-10)  # m, m/s, rad
HOUR_BLOCKS = [BlockSpec(name, 1.0) for name in ("accel_bias", "gyro_bias", "accel_scale", "gyro_scale", "accel_misalignment", "gyro_misalignment")]
HOUR_BLOCKS[2:2] = [SENSOR_CASES["accel_bias_instability"][0], SENSOR_CASES["gyro_bias_instability"][0]]
HOUR_LAYOUT = _layout(*HOUR_BLOCKS, BlockSpec("gravity", 1.0), BlockSpec("gradiometer_bias", 1.0))


@pytest.fixture(scope="module")
def hour():
    """Three legs and two turns at 250 m/s: the reference mechanization and ``Phi`` over the hour."""
    start = Start(48.1 * DEG, 11.6 * DEG, 3000.0, 60.0 * DEG, 250.0)
    profile = build_profile(start, [Level(1200.0), Turn(-90.0 * DEG, 25.0 * DEG), Level(1200.0), Turn(120.0 * DEG, 25.0 * DEG), Level(1200.0)])
    t = np.arange(int(3600.0 * HOUR_RATE_HZ) + 1) / HOUR_RATE_HZ
    motion = profile.motion(t)
    imu = ideal_imu(motion, NORMAL)
    sub = slice(None, None, HOUR_STEP)
    grad = ideal_gradients(profile.motion(t[sub]), NORMAL, "stabilised")
    initial = Trajectory(t[:1], motion.r_e[:1], motion.v_e[:1], motion.C_eb[:1])
    gamma0 = NORMAL.gravitation(initial.r_e)[0]
    ref = mechanize(imu, initial, GradiometerGravity(grad, gamma0))
    Phi = _transition(HOUR_LAYOUT, ErrorModelParams("gradiometer"), imu, ref, grad, HOUR_STEP)
    return imu, grad, initial, gamma0, ref, Phi


def _hour_check(hour, x0: dict, imu=None, initial=None, gamma0=None, grad=None):
    """Mechanize the perturbed case and compare with ``Phi x0`` (``x0`` by block name) to 1e-3."""
    imu0, grad0, initial0, gamma00, ref, Phi = hour
    x = np.zeros(HOUR_LAYOUT.size)
    for name, value in x0.items():
        x[HOUR_LAYOUT.slice(name)] = value
    source = GradiometerGravity(grad0 if grad is None else grad, gamma00 if gamma0 is None else gamma0)
    out = mechanize(imu0 if imu is None else imu, initial0 if initial is None else initial, source)
    actual = _error(ref, out)
    assert np.linalg.norm(actual[:3]) > 10.0  # the perturbation does propagate
    _check((Phi @ x)[:9], actual, HOUR_FLOORS, rtol=1e-3)


@pytest.mark.parametrize(
    "x_nav0",
    [np.r_[30.0, -20.0, 10.0, 0, 0, 0, 0, 0, 0], np.r_[0, 0, 0, 0.01, 0, 0, 0, 0, 0], np.r_[0, 0, 0, 0, 0, 0, 5e-6, 0, 0]],
    ids=["pos", "vel", "att"],
)
def test_navigation_blocks_follow_phi_for_an_hour_with_gradiometer_gravity(hour, x_nav0):
    """The quoted cases: 0.01 m/s and 5 urad, each growing to hundreds of metres."""
    _, _, initial, _, _, _ = hour
    C = frames.rotvec_to_dcm(-x_nav0[6:9])[0] @ initial.C_eb[0]
    pert = Trajectory(initial.t_s, initial.r_e + x_nav0[0:3], initial.v_e + x_nav0[3:6], C[None])
    _hour_check(hour, {"pos": x_nav0[0:3], "vel": x_nav0[3:6], "att": x_nav0[6:9]}, initial=pert)


def test_gravity_blocks_follow_phi_for_an_hour(hour):
    """An error of the initial gravitation and a constant tensor bias, each alone."""
    imu, grad, initial, gamma0, _, _ = hour
    dg = np.r_[2e-6, -1e-6, 1.5e-6]
    _hour_check(hour, {"gravity": dg}, gamma0=gamma0 + dg)
    b = np.r_[0.3, -0.2, 0.25, 0.15, -0.25] * EOTVOS
    B = np.zeros((3, 3))
    for c, (i, j) in enumerate(GRADIENT_COMPONENTS):
        B[i, j] = B[j, i] = b[c]
    B[2, 2] = -B[0, 0] - B[1, 1]
    biased = GradiometerSamples(grad.t_s, grad.G_m + B, grad.mounting, grad.C_bm, grad.C_im)
    _hour_check(hour, {"gradiometer_bias": b}, grad=biased)


HOUR_SCALE = {"gyro_bias": 3e-3, "gyro_bias_instability": 0.1}  # of the 120 s values; others 0.03


@pytest.mark.slow
@pytest.mark.parametrize("block", list(SENSOR_CASES))
def test_sensor_blocks_follow_phi_for_an_hour_with_gradiometer_gravity(hour, block):
    imu, _, _, _, _, _ = hour
    _, value, corrupt = SENSOR_CASES[block]
    value = value * HOUR_SCALE.get(block, 0.03)
    f, w = corrupt(imu.f_b, imu.omega_ib_b, imu.t_s, value)
    _hour_check(hour, {block: value}, imu=ImuSamples(imu.t_s, f, w))
