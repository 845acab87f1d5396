"""Closed-loop error-state EKF on the ECEF strapdown mechanization.

The INS (``aidnav.ins.Strapdown``) runs at the IMU rate on compensated samples
``(I + K_hat)^-1 (y_tilde - b_hat)``; the error state of ``aidnav.estimation.states``
is propagated with the model of ``aidnav.estimation.error_model``, discretised (Taylor
series summed to convergence, Van Loan where it does not converge) at the covariance step,
and corrected by
the aids of ``aidnav.estimation.aids`` (position fixes, barometric heights, gradient-map
matching, ...) through the gated Joseph-form update of ``aidnav.estimation.kalman``.

### Cycle

1. *Nodes.* The covariance epochs are every ``round(covariance_step_s / dt_imu)`` IMU
    samples, plus the sample nearest to each measurement (a measurement is processed at the
    IMU sample closest to its time, see ``measurements``).
2. *Propagation.* The INS runs from one measurement node to the next in one call (with a
    body-fixed gradiometer the tensors it uses there first get ``Omega_ib_b^2`` from the
    compensated rates, ``aidnav.ins.gravity_source.BoundGravity.restore_rotation``). Each
    covariance step between nodes uses ``F, G, Qc`` at its middle IMU sample (nominal
    ``v_e, C_eb``, compensated ``f_b, omega_ib_b``, the WGS84 normal gravitation tensor at
    the nominal position: the anomalous gradients, some hundred E against the normal 3000 E,
    change the ``Gamma dr`` coupling by a few per cent), ``Phi`` and ``Qd`` by
    ``discretize``; then ``x = Phi x``,
    ``P = Phi P Phi^T + Qd``.
3. *Update.* Each measurement is gated (chi-square, ``gate``) and, if accepted, applied;
    innovation, ``S``, NIS and the decision are kept for every measurement. With
    ``gate_reopen_after = N > 0`` the measurement of an aid that follows ``N`` consecutive
    rejections of that aid is *re-opened*: accepted whatever its NIS, after the least
    inflation of the navigation covariance that brings it to the gate (see
    ``EkfSettings``); not an aid whose rejections mean that it does not hold
    (``Aid.reopens``: the ZUPT and ZARU at a detected stop that is a drive).
4. *Closed-loop reset.* The correction of every block the INS can absorb is fed back and
    zeroed (signs of ``aidnav.estimation.states``): ``r_hat -= dr``, ``v_hat -= dv``,
    ``C_hat = Exp(psi) C_hat``; the IMU compensation takes the bias, scale and misalignment
    corrections; the aid blocks of ``AID_FEEDBACK_BLOCKS`` (the baro biases, the NHC
    mounting, the odometer scale factor) are added to the aids' nominal values. With gradiometer gravity the integrated gravitation
    takes its error state, ``gamma_hat -= d gamma`` (the whole error ``gamma_hat - gamma(r)``,
    which the position reset leaves alone; without a ``gravity`` block ``gamma_hat -= Gamma dr``); a field source is re-evaluated at the corrected position. The compensated samples ``k - 1`` and ``k`` the next INS step
    starts from are recompensated.

    Two blocks have no nominal quantity in the INS to absorb them and are kept in the
    error state (open loop) instead: ``gravity`` with normal gravity (the anomaly along
    the track; the normal-field mechanization cannot add it) and the gradiometer biases
    (``gradiometer_bias``, ``gradiometer_bias_instability``: the gravity source integrates
    the recorded tensors). Their estimates stay in ``x``, are
    propagated with ``Phi`` and feed the navigation part of ``x`` through ``F``; the
    reported estimate is the nominal state corrected by the navigation part of ``x``.

The nominal compensation of a Gauss-Markov sensor block decays as
``exp(-(t - t_c) / tau)`` from its last correction ``t_c`` (see
``aidnav.estimation.states``); random-walk and constant compensations are held.

The estimator never sees the truth: it gets the sensor records, the initial nominal state
(with its covariance) and the error-model parameters derived from the sensor datasheets
(``settings_from_config``). Scoring (NEES) is done by the caller with
``aidnav.analysis.consistency``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numba
import numpy as np
from threadpoolctl import threadpool_limits

from aidnav import frames, units
from aidnav.errors import DataError, EstimationError, field_error
from aidnav.estimation.aids import Aid, BaroAid, Event, GradientMapAid, Nominal, PositionFixAid, schedule
from aidnav.estimation.error_model import (
    TAYLOR_MAX_ORDER,
    ErrorModel,
    ErrorModelParams,
    taylor_steps,
    model_at,
    sampled_rate_noise_density,
    van_loan_where,
)
from aidnav.estimation.kalman import ChiSquareGate, gate_inflation, gated_update, propagate_into
from aidnav.estimation.measurements import GRADIENT_MAP_WINDOW_S, Measurement
from aidnav.estimation.smoothing_record import SmoothingLog, SmoothingRecord
from aidnav.estimation.states import BARO_BIAS_BLOCKS, MISALIGNMENT_PAIRS, BlockSpec, StateLayout
from aidnav.gravity import NormalField
from aidnav.gravity.gradiometer_floats import GRADIENT_REBUILD
from aidnav.gravity.packed import gradient_at
from aidnav.ins import GradiometerGravity, Strapdown, check_imu_steps
from aidnav.ins._kernel import _rotvec_delta_into
from aidnav.records import BaroSamples, GradiometerSamples, ImuSamples, PositionFixes, Trajectory, nearest_sample

MAX_CHUNK_STEPS = 100
"""Most covariance steps propagated per INS call between measurement nodes."""
DISCRETIZE_TOL = 1e-7
"""Convergence tolerance of the Taylor discretisation (:func:`aidnav.estimation.error_model.discretize`'s ``tol``)."""
TIMING_PARTS = ("mechanization", "phi_qd", "covariance", "updates")
"""The parts of a run :attr:`EkfResult.timing_s` times: the INS (compensation included), ``F, G,
Qc`` and their discretisation, the covariance propagation and the nodes' records, the
measurements (gate, update, closed-loop reset)."""

NODES_PER_PART = 10_000
"""Nodes the filter records before it hands them on as one part of its result (:func:`run_ekf`)."""

DEFAULT_NAV_SIGMA0 = {"pos": 1.0, "vel": 0.01, "att": 1.0e-5}
"""Default initial sigmas of the navigation blocks: 1 m, 0.01 m/s, 10 urad (2 arcsec) per ECEF axis."""

DEFAULT_NORMAL_GRAVITY_SIGMA = 30.0 * units.MGAL
"""Default sigma of the gravity anomaly seen by a normal-gravity INS, per ECEF axis [m/s^2]."""
DEFAULT_NORMAL_GRAVITY_LENGTH_M = 20.0e3
"""Default correlation length of that anomaly along the track [m]."""
DEFAULT_GRADIOMETER_GAMMA0_SIGMA = 0.1 * units.MGAL
"""Default error of the known initial gravitation of gradiometer-derived gravity [m/s^2]."""
TYPICAL_GRADIENT_PER_S2 = 3000.0 * units.EOTVOS
"""Gradient magnitude that scale-factor and angle errors of a gradiometer act on [1/s^2]."""
DEFAULT_MAP_SIGMA = 1.0 * units.EOTVOS
"""Default error of a gradient map per independent component [1/s^2]."""

_IMU_BLOCKS = {  # block -> (triad, role)
    "accel_bias": ("accel", "bias"),
    "accel_bias_instability": ("accel", "bias"),
    "gyro_bias": ("gyro", "bias"),
    "gyro_bias_instability": ("gyro", "bias"),
    "accel_scale": ("accel", "scale"),
    "gyro_scale": ("gyro", "scale"),
    "accel_misalignment": ("accel", "misalignment"),
    "gyro_misalignment": ("gyro", "misalignment"),
}

_DIAG_FLAT, _MIS_FLAT = np.array([0, 4, 8]), np.array([3 * i + j for i, j in MISALIGNMENT_PAIRS])
"""The entries of ``K`` (row-major) the scale factors and the misalignment components fill."""

DEFAULT_AID_BLOCKS = {"nhc_mounting": 1.0 * units.DEG, "odometer_scale": 0.02}
"""Default initial sigmas of the land-vehicle aid blocks (random constants): 1 deg of mounting
pitch and yaw, 2 % of odometer scale factor."""
AID_FEEDBACK_BLOCKS = ("baro_bias", "baro_bias_instability", "nhc_mounting", "odometer_scale")
"""Aid blocks fed back into the aids' nominal compensation (closed loop), as the IMU blocks are."""


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True, eq=False)
class EkfSettings:
    """Everything the filter needs besides the data.

    Parameters
    ----------
    layout : StateLayout
    model : ErrorModelParams
        White noises and gravity source of the error model.
    initial_covariance : (n, n) array_like
        ``P0`` (symmetric positive semi-definite) [block units squared].
    covariance_step_s : float
        Covariance step [s], > 0; rounded to a whole number of IMU samples.
    gate : ChiSquareGate
        Innovation gate of every measurement.
    baro_sigma_m : float
        White-noise sigma of one baro sample [m].
    fix_lever_arm_b_m : (3,) array_like
        Position-fix antenna relative to the navigation point [m], body axes (zero: none).
    map_window_s : float
        Averaging window of the gradient-map measurement [s], > 0.
    map_sigma : float
        Gradient-map error per independent component [1/s^2], >= 0.
    map_noise_density : (5, k) array_like, optional
        Gradiometer white noise of the map measurement [1/s^2 sqrt(s)] (as
        ``ErrorModelParams.gradiometer_noise_density``); ``None`` takes ``model``'s.
    gate_reopen_after : int
        After this many consecutive rejections of one aid (counted per aid name), its next
        measurement is re-opened; 0: never.

    Notes
    -----
    A run of rejections says that the filter, not the aid, has lost its way: its navigation
    error has outgrown its covariance (an outage longer than the error model covers, a
    covariance that became too small, a jump of the fixes' datum), and gated updates alone
    never bring it back. A measurement due for re-opening is judged at the prior of its node,
    before any update there; if it fails the gate, the covariance of each navigation block
    (``pos``, ``vel``, ``att``) is scaled by one common factor ``1 + beta``, their
    cross-covariances and the sensor blocks left alone, with the least ``beta`` that puts the
    measurement on the gate's edge (:func:`aidnav.estimation.kalman.gate_inflation`), and it is
    applied by the usual Joseph update without a gate. This is the least the innovation
    demands of a filter that under-rates its navigation error, without inventing a
    correlation: the update moves the position to the aid, velocity and attitude only through
    their prior correlation with the position (``P_vr S^-1 y``, small as ``S`` has grown with
    the innovation), and the next measurements re-estimate them within their enlarged sigmas.
    Scaling the whole navigation covariance, correlations included, would move the velocity
    by ``P_vr P_rr^-1`` times the whole jump; accepting with the prior covariance does that
    too and, where the aid's noise exceeds the position sigma, leaves most of the jump out;
    inflating only the position keeps an over-confident velocity and attitude that lose the
    aid again. The inflation is process noise added at the node before its updates, so it
    enters the stored prior and the RTS pass stays exact.
    """

    layout: StateLayout
    model: ErrorModelParams
    initial_covariance: np.ndarray
    covariance_step_s: float = 0.1
    gate: ChiSquareGate = ChiSquareGate()
    baro_sigma_m: float = 0.1
    fix_lever_arm_b_m: np.ndarray = (0.0, 0.0, 0.0)
    map_window_s: float = GRADIENT_MAP_WINDOW_S
    map_sigma: float = DEFAULT_MAP_SIGMA
    map_noise_density: np.ndarray | None = None
    gate_reopen_after: int = 0

    def __post_init__(self):
        P0 = np.array(self.initial_covariance, dtype=float)
        n = self.layout.size
        if P0.shape != (n, n) or not np.isfinite(P0).all() or not np.allclose(P0, P0.T, rtol=0, atol=1e-30 + 1e-12 * np.abs(P0).max()):
            raise field_error("initial_covariance", f"a finite symmetric ({n}, {n}) matrix", P0.shape)
        if np.linalg.eigvalsh(P0).min() < -1e-9 * max(np.abs(P0).max(), 1e-300):
            raise field_error("initial_covariance", "a positive semi-definite matrix", "a negative eigenvalue")
        P0.setflags(write=False)
        object.__setattr__(self, "initial_covariance", P0)
        if not (np.isfinite(self.covariance_step_s) and self.covariance_step_s > 0):
            raise field_error("covariance_step_s", "> 0 [s]", self.covariance_step_s)
        if not (np.isfinite(self.baro_sigma_m) and self.baro_sigma_m >= 0):
            raise field_error("baro_sigma_m", ">= 0 [m]", self.baro_sigma_m)
        lever = np.array(self.fix_lever_arm_b_m, dtype=float)
        if lever.shape != (3,) or not np.isfinite(lever).all():
            raise field_error("fix_lever_arm_b_m", "a finite (3,) vector [m]", self.fix_lever_arm_b_m)
        lever.setflags(write=False)
        object.__setattr__(self, "fix_lever_arm_b_m", lever)
        if not (np.isfinite(self.map_window_s) and self.map_window_s > 0):
            raise field_error("map_window_s", "> 0 [s]", self.map_window_s)
        if not (np.isfinite(self.map_sigma) and self.map_sigma >= 0):
            raise field_error("map_sigma", ">= 0 [1/s^2]", self.map_sigma)
        if isinstance(self.gate_reopen_after, bool) or not isinstance(self.gate_reopen_after, (int, np.integer)) or self.gate_reopen_after < 0:
            raise field_error("gate_reopen_after", "an integer >= 0", self.gate_reopen_after)
        S = self.model.gradiometer_noise_density if self.map_noise_density is None else self.map_noise_density
        S = ErrorModelParams(gradiometer_noise_density=S).gradiometer_noise_density  # validated (5, k)
        object.__setattr__(self, "map_noise_density", S)


def _mis_axis(i: int, j: int) -> tuple[int, float]:
    """Axis ``k`` and sign of the entry ``(i, j)`` of ``[m x]`` (``[m x]_ij = sign * m_k``)."""
    k = 3 - i - j
    sign = 1.0 if (i, j) in ((1, 0), (0, 2), (2, 1)) else -1.0
    return k, sign


def mounting_cross_covariance(layout: StateLayout, mounting_sigma_rad) -> np.ndarray:
    """Initial covariance terms of a misalignment shared by both triads.

    The IMU case is misaligned from the body by one small rotation ``m`` for both triads,
    ``K = S + N + [m x]`` to first order, so each off-diagonal entry ``(i, j)`` of either
    triad carries ``[m x]_ij = +-m_k``: the entries ``(i, j)`` of the two triads are
    correlated with covariance ``sigma_mk^2``, and ``(i, j)`` with ``(j, i)`` (within and
    across the triads) with ``-sigma_mk^2``. The diagonal terms (``sigma_mk^2``, added to
    the non-orthogonality variance) are included.

    Parameters
    ----------
    layout : StateLayout
    mounting_sigma_rad : (3,) array_like
        Sigma of ``m`` per body axis [rad].

    Returns
    -------
    (n, n) ndarray
        To be added to ``layout.initial_covariance()`` built without the mounting part.
    """
    m2 = np.broadcast_to(np.asarray(mounting_sigma_rad, dtype=float), (3,)) ** 2
    n = layout.size
    out = np.zeros((n, n))
    blocks = [b for b in ("accel_misalignment", "gyro_misalignment") if b in layout]
    entries = []  # (state index, axis, sign)
    for b in blocks:
        start = layout.slice(b).start
        for c, (i, j) in enumerate(MISALIGNMENT_PAIRS):
            k, sign = _mis_axis(i, j)
            entries.append((start + c, k, sign))
    for p, kp, sp in entries:
        for q, kq, sq in entries:
            if kp == kq:
                out[p, q] += sp * sq * m2[kp]
    return out


def _block(name: str, sigma0, **process) -> BlockSpec:
    return BlockSpec(name, sigma0, **process)


def _rebuilt_sigma(output_sigma) -> np.ndarray:
    """Sigma of the trace-free components (5,) of independent errors of the six float outputs (sigmas, scalar or (6,))."""
    return np.sqrt(GRADIENT_REBUILD**2 @ np.broadcast_to(np.square(output_sigma), (6,)))


def default_block(name: str, gravity: str, sensors, *, calibrated: bool = False) -> BlockSpec:
    """The default process model of block ``name`` for a gravity source and the sensor sections.

    IMU blocks take the 1-sigma datasheet values of ``sensors.imu`` (turn-on bias with its
    random walk, Gauss-Markov instability, scale factors, non-orthogonality plus mounting
    misalignment); ``baro_bias`` the constant bias of ``sensors.baro`` (its configured value
    taken as a sigma) and ``baro_bias_instability`` its Gauss-Markov bias; ``gravity`` a
    Gauss-Markov anomaly of
    :data:`DEFAULT_NORMAL_GRAVITY_SIGMA` over :data:`DEFAULT_NORMAL_GRAVITY_LENGTH_M`
    (normal gravity) or the error of the initial gravitation (gradiometer gravity, whose
    growth comes from the gradiometer noise and bias); ``gradiometer_bias`` the constant
    output biases of ``sensors.gradiometer`` (their configured values taken as sigmas), with
    scale-factor and angle errors acting on :data:`TYPICAL_GRADIENT_PER_S2`, and
    ``gradiometer_bias_instability`` their Gauss-Markov biases, both mapped to the
    trace-free components; with ``calibrated`` (a layout with ``gradiometer_calibration``,
    whose default takes the scale factors and the angles common to the floats, ``xi`` and
    ``psi`` as one rotation ``rho`` of sigma ``hypot(xi, psi)``) the bias is the output bias
    alone.
    """
    if name in DEFAULT_NAV_SIGMA0:
        return _block(name, DEFAULT_NAV_SIGMA0[name])
    p = sensors.imu.spec
    triad = p.accel if name.startswith("acc") else p.gyro
    if name in ("accel_bias", "gyro_bias"):
        return _block(name, triad.bias, process="random_walk", density=triad.bias_random_walk)
    if name in ("accel_bias_instability", "gyro_bias_instability"):
        return _block(name, triad.bias_instability, process="gauss_markov", sigma=triad.bias_instability, tau_s=triad.bias_instability_tau_s)
    if name in ("accel_scale", "gyro_scale"):
        return _block(name, triad.scale_factor)
    if name in ("accel_misalignment", "gyro_misalignment"):
        return _block(name, triad.nonorthogonality_rad)  # the shared mounting part: mounting_cross_covariance
    if name == "baro_bias":
        return _block(name, abs(sensors.baro.spec.bias_m))
    if name == "baro_bias_instability":
        b = sensors.baro.spec
        return _block(name, b.bias_sigma_m, process="gauss_markov", sigma=b.bias_sigma_m, tau_s=b.bias_tau_s)
    if name == "gravity":
        if gravity == "normal":
            s = DEFAULT_NORMAL_GRAVITY_SIGMA
            return _block(name, s, process="gauss_markov", sigma=s, correlation_length_m=DEFAULT_NORMAL_GRAVITY_LENGTH_M)
        return _block(name, DEFAULT_GRADIOMETER_GAMMA0_SIGMA)
    if name == "gradiometer_bias":
        g = sensors.gradiometer.spec
        const = np.square(g.bias)
        if not calibrated:
            angles = np.concatenate([g.theta_rad.ravel(), g.psi_rad.ravel(), g.xi_rad])
            const = const + np.square(g.scale_factor * TYPICAL_GRADIENT_PER_S2) + np.sum(angles**2) * TYPICAL_GRADIENT_PER_S2**2
        return _block(name, _rebuilt_sigma(np.sqrt(const)))
    if name == "gradiometer_calibration":
        g = sensors.gradiometer.spec
        for key, rows in (("theta_arcsec", g.theta_rad), ("psi_arcsec", g.psi_rad)):
            if not (rows == rows[0]).all():
                raise field_error(f"sensors.gradiometer.{key}", "the same angles for every float (the gradiometer_calibration block)", getattr(sensors.gradiometer, key))
        rho = np.hypot(g.xi_rad, g.psi_rad[0])
        return _block(name, np.abs(np.concatenate([g.scale_factor, g.theta_rad[0], rho])))
    if name == "gradiometer_bias_instability":
        g = sensors.gradiometer.spec
        sigma = _rebuilt_sigma(g.gm_sigma)
        return _block(name, sigma, process="gauss_markov", sigma=sigma, tau_s=g.gm_tau_s)
    if name in DEFAULT_AID_BLOCKS:
        return _block(name, DEFAULT_AID_BLOCKS[name])
    raise field_error("states", "a known block", name)


def settings_from_config(est_cfg, sensors, *, baro: bool = True) -> EkfSettings:
    """:class:`EkfSettings` of an ``[estimators.<name>]`` table of kind ``"ekf"``.

    Parameters
    ----------
    est_cfg : aidnav.io.schema.EkfEstimator
    sensors : aidnav.io.sensor_schema.SensorsConfig
        The datasheets the defaults are derived from (:func:`default_block`).
    baro : bool
        Whether baro data will be used; without it the baro bias blocks are dropped.

    With the ``"gradient_map"`` aid the map measurement takes its window and map error
    from ``est_cfg.gradient_map`` and its noise from ``sensors.gradiometer`` (whatever
    the gravity source).
    """
    blocks = []
    calibrated = any((e if isinstance(e, str) else e.name) == "gradiometer_calibration" for e in est_cfg.states)
    for entry in est_cfg.states:
        name = entry if isinstance(entry, str) else entry.name
        if name in BARO_BIAS_BLOCKS and not baro:
            continue
        spec = default_block(name, est_cfg.gravity, sensors, calibrated=calibrated)
        if not isinstance(entry, str):
            given = {k: v for k, v in entry.model_dump().items() if k != "name" and v is not None}
            if "process" in given and given["process"] != spec.process:  # a new process starts from no parameters
                keep = {"sigma0": spec.sigma0}
            else:
                keep = {k: getattr(spec, k) for k in ("sigma0", "process", "density", "sigma", "tau_s", "correlation_length_m") if getattr(spec, k) is not None}
                if "tau_s" in given:
                    keep.pop("correlation_length_m", None)
                if "correlation_length_m" in given:
                    keep.pop("tau_s", None)
            spec = BlockSpec(name, **{**keep, **given})
        blocks.append(spec)
    layout = StateLayout(tuple(blocks))
    p = sensors.imu.spec
    P0 = layout.initial_covariance() + mounting_cross_covariance(layout, p.mounting_misalignment_rad)
    grad_noise = sampling = 0.0
    if est_cfg.gravity == "gradiometer":
        grad_noise = GRADIENT_REBUILD * sensors.gradiometer.spec.noise_density
        if sensors.gradiometer.mounting == "body":
            sampling = sampled_rate_noise_density(p.gyro.white_noise, sensors.imu.rate_hz, sensors.gradiometer.rate_hz)
    map_cfg = est_cfg.gradient_map if "gradient_map" in est_cfg.aids else None
    map_settings = {}
    if map_cfg is not None:
        map_settings = dict(
            map_window_s=map_cfg.window_s,
            map_sigma=map_cfg.error_E * units.EOTVOS,
            map_noise_density=GRADIENT_REBUILD * sensors.gradiometer.spec.noise_density,
        )
    model = ErrorModelParams(
        gravity=est_cfg.gravity,
        accel_noise_density=p.accel.white_noise,
        gyro_noise_density=p.gyro.white_noise,
        gradiometer_noise_density=grad_noise,
        gradiometer_mounting=sensors.gradiometer.mounting,
        gyro_sampling_noise_density=sampling,
    )
    return EkfSettings(
        layout=layout,
        model=model,
        initial_covariance=P0,
        covariance_step_s=est_cfg.covariance_step_s,
        gate=ChiSquareGate(probability=est_cfg.gate_probability),
        gate_reopen_after=est_cfg.gate_reopen_after,
        baro_sigma_m=sensors.baro.spec.noise_m,
        **map_settings,
    )


# --------------------------------------------------------------------------- result


@dataclass(frozen=True, eq=False)
class Innovations:
    """Every measurement the filter processed, in processing order.

    Attributes
    ----------
    t_s : (m,) measurement times [s]
    aid : (m,) int, :data:`aidnav.estimation.aids.AID_CODES`
    dim : (m,) int, measurement dimension
    innovation : (m, w) innovation ``z - H x``, zero-padded beyond ``dim`` [m; 1/s^2 for
        gradient-map measurements]; ``w = 3``, or 5 when gradient-map measurements were scheduled
    sigma : (m, w) sqrt of the diagonal of ``S``, zero-padded [as ``innovation``]
    nis : (m,) normalised innovation squared
    threshold : (m,) gate threshold on the NIS
    accepted : (m,) bool
    reopened : (m,) bool, accepted only by the re-open rule (``EkfSettings.gate_reopen_after``);
        their ``sigma`` and ``nis`` are those of the update, with the inflated covariance
    """

    t_s: np.ndarray
    aid: np.ndarray
    dim: np.ndarray
    innovation: np.ndarray
    sigma: np.ndarray
    nis: np.ndarray
    threshold: np.ndarray
    accepted: np.ndarray
    reopened: np.ndarray


@dataclass(frozen=True, eq=False)
class EkfResult:
    """Filter output at the covariance nodes.

    Attributes
    ----------
    trajectory : Trajectory
        Best estimate at the nodes: the nominal state corrected by the navigation part
        of the error state (``r_hat - dr``, ``v_hat - dv``, ``Exp(psi) C_hat``).
    k : (N,) int
        IMU sample index of each node.
    P_nav : (N, 9, 9) covariance of ``(dr, dv, psi)`` [m, m/s, rad], ECEF
    sigma : (N, n) sqrt of the diagonal of ``P`` [block units]
    estimate : (N, n) estimate of every state [block units]: for the sensor blocks the
        accumulated compensation plus the error state (the estimated sensor error), for the
        open-loop blocks the error state; the navigation part is the error state left after
        the last reset (zero unless an open-loop block drives it), already applied in
        ``trajectory``.
    labels : tuple of str
        State labels (columns of ``sigma``).
    innovations : Innovations
    smoothing : SmoothingRecord or None
        What a fixed-interval smoother needs (:func:`aidnav.estimation.rts.rts_smooth`);
        only with ``run_ekf(..., store_smoothing=True)``.
    aids : tuple of str
        Names of the run's aids.
    timing_s : dict
        Wall time of each of :data:`TIMING_PARTS` [s].
    gamma_e : (N, 3) or None
        Gradiometer gravity: the gravitation ``gamma_hat`` the INS integrates, at each node
        after its resets [m/s^2], ECEF; ``gamma_hat - x_g`` (``x_g`` the ``gravity`` column of
        ``estimate``) estimates the gravitation at the true position.
    P_gravity : (N, 6, 6) or None
        With a ``gravity`` block: covariance of ``(dr, x_g)`` [m, m/s^2], ECEF (the products
        of :mod:`aidnav.estimation.gravity_products`).
    """

    trajectory: Trajectory
    k: np.ndarray
    P_nav: np.ndarray
    sigma: np.ndarray
    estimate: np.ndarray
    labels: tuple[str, ...]
    innovations: Innovations
    smoothing: SmoothingRecord | None = None
    aids: tuple[str, ...] = ()
    timing_s: dict = field(default_factory=dict)
    gamma_e: np.ndarray | None = None
    P_gravity: np.ndarray | None = None

    @classmethod
    def joined(cls, parts: list[EkfResult]) -> EkfResult:
        """The result of a run from its consecutive parts (:func:`run_ekf`'s ``sink``)."""
        if len(parts) == 1:
            return parts[0]
        cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
        tr = [p.trajectory for p in parts]
        trajectory = Trajectory(*(np.concatenate([getattr(t, f) for t in tr]) for f in ("t_s", "r_e", "v_e", "C_eb")))
        inn = cls.joined_innovations([p.innovations for p in parts])
        last = parts[-1]
        gamma, P_gravity = (None if getattr(last, name) is None else cat(name) for name in ("gamma_e", "P_gravity"))
        return cls(
            trajectory, cat("k"), cat("P_nav"), cat("sigma"), cat("estimate"), last.labels, inn, last.smoothing, last.aids, last.timing_s,
            gamma, P_gravity,
        )  # fmt: skip

    @staticmethod
    def joined_innovations(parts: list[Innovations]) -> Innovations:
        """The innovations of consecutive parts of a run, in processing order."""
        if len(parts) == 1:
            return parts[0]
        return Innovations(*(np.concatenate([getattr(p, f) for p in parts]) for f in Innovations.__dataclass_fields__))


# --------------------------------------------------------------------------- compensation


class _Compensation:
    """The nominal sensor-error estimates the INS applies (closed-loop corrections)."""

    def __init__(self, layout: StateLayout):
        self.layout = layout
        self.value = {b.name: np.zeros(b.size) for b in layout.blocks if b.name in _IMU_BLOCKS or b.name in AID_FEEDBACK_BLOCKS}
        self.t_ref = {name: 0.0 for name in self.value}
        self.tau = {
            name: (layout[name].tau_s if layout[name].process == "gauss_markov" and layout[name].tau_s is not None else None)
            for name in self.value
        }
        # the blocks' values side by side in one vector: their places in it and in the state, their time constants
        sizes = np.cumsum([0] + [layout[name].size for name in self.value])
        self._at = {name: slice(int(a), int(b)) for name, a, b in zip(self.value, sizes[:-1], sizes[1:])}
        self._states = np.concatenate([np.arange(layout.slice(name).start, layout.slice(name).stop) for name in self.value] or [np.zeros(0, int)])
        self._tau = np.concatenate([np.broadcast_to(np.inf if tau is None else tau, (layout[name].size,)) for name, tau in self.tau.items()] or [np.zeros(0)])
        self._flat, self._t_ref = np.zeros(len(self._states)), 0.0
        self._inverse = {"accel": None, "gyro": None}  # (I + K_hat)^-1 of each triad (None: the identity)
        self._K_entries = {}  # per triad: the entries of K_hat (row-major) and the places in the vector that fill them
        for triad in ("accel", "gyro"):
            blocks = [(name, idx) for name, idx in ((f"{triad}_scale", _DIAG_FLAT), (f"{triad}_misalignment", _MIS_FLAT)) if name in self.value]
            if blocks:
                self._K_entries[triad] = (
                    np.concatenate([idx for _, idx in blocks]),
                    np.concatenate([np.arange(self._at[name].start, self._at[name].stop) for name, _ in blocks]),
                )
        self._biases = {triad: [name for name in (f"{triad}_bias", f"{triad}_bias_instability") if name in self.value] for triad in ("accel", "gyro")}
        self.history = [(dict(self.value), dict(self.t_ref))]  # one entry per correction since the first kept
        self.first = 0  # the version of history[0]

    @property
    def version(self) -> int:
        """The number of corrections so far (the version of the current compensation)."""
        return self.first + len(self.history) - 1

    def forget(self) -> None:
        """Keep of the history only the current compensation (the nodes of earlier versions have been handed on)."""
        self.first = self.version
        self.history = self.history[-1:]

    def estimates(self, version: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        """The compensation of every block at times ``t_s`` (N,), each under its ``version`` (not forgotten), as (N, n)."""
        out = np.zeros((len(t_s), self.layout.size))
        version = np.asarray(version) - self.first
        for name, tau in self.tau.items():
            v = np.array([value[name] for value, _ in self.history])[version]
            if tau is None:
                out[:, self.layout.slice(name)] = v
            else:
                t_ref = np.array([t_ref[name] for _, t_ref in self.history])[version]
                out[:, self.layout.slice(name)] = v * np.exp(-(t_s[:, None] - t_ref[:, None]) / tau)
        return out

    def current(self, name: str, t_s) -> np.ndarray:
        """Compensation of block ``name`` at times ``t_s`` (m,) -> (m, size)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        v = self.value[name]
        if self.tau[name] is None:
            return np.broadcast_to(v, (len(t), v.size))
        return v * np.exp(-(t[:, None] - self.t_ref[name]) / self.tau[name])

    def apply(self, triad: str, raw: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        """``(I + K_hat)^-1 (y_tilde - b_hat)`` for samples ``raw`` (m, 3) at ``t_s`` (m,)."""
        y = np.asarray(raw, dtype=float)
        for name in self._biases[triad]:
            y = y - (self.value[name] if self.tau[name] is None else self.current(name, t_s))
        inverse = self._inverse[triad]
        if inverse is not None:
            return y @ inverse.T
        return y.copy() if y is raw else y

    def absorb(self, x: np.ndarray, t_s: float) -> None:
        """Add the corrections of the compensation blocks in ``x`` and zero them in ``x``."""
        flat = self._flat * np.exp(-(t_s - self._t_ref) / self._tau) + x[self._states]  # a held block decays by exp(0) = 1
        x[self._states] = 0.0
        self._flat, self._t_ref = flat, t_s
        self.value = {name: flat[at] for name, at in self._at.items()}
        self.t_ref = dict.fromkeys(self.value, t_s)
        for triad, (entries, at) in self._K_entries.items():
            K = np.zeros(9)
            K[entries] = flat[at]
            self._inverse[triad] = _inverse_of_identity_plus(K.reshape(3, 3)) if K.any() else None
        self.history.append((self.value, self.t_ref))


# --------------------------------------------------------------------------- the filter


@numba.njit(cache=True)
def _inverse_of_identity_plus(K):
    """``(I + K)^-1`` of a (3, 3) ``K`` (the adjugate over the determinant)."""
    A = K + np.eye(3)
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):  # cofactor of (j, i)
            a, b = (j + 1) % 3, (j + 2) % 3
            c, d = (i + 1) % 3, (i + 2) % 3
            out[i, j] = A[a, c] * A[b, d] - A[a, d] * A[b, c]
    det = A[0, 0] * out[0, 0] + A[0, 1] * out[1, 0] + A[0, 2] * out[2, 0]
    return out / det


@numba.njit(cache=True)
def _rotated(psi, C):
    """``Exp(psi) C`` (the attitude reset), formed as ``C + (Exp(psi) - I) C``."""
    D = np.empty((3, 3))
    _rotvec_delta_into(psi, D)
    out = C.copy()
    for i in range(3):
        for j in range(3):
            out[i, j] += D[i, 0] * C[0, j] + D[i, 1] * C[1, j] + D[i, 2] * C[2, j]
    return out


def discretize_steps(F: np.ndarray, G: np.ndarray, Qc: np.ndarray, dts: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Phi, Qd`` of a stack of covariance steps (k, n, n) of lengths ``dts`` (k,) [s].

    :func:`~aidnav.estimation.error_model.discretize` (Taylor series to convergence, for
    typical state sizes ``scale`` (n,); Van Loan where it does not converge), each step with its own length.
    """
    F, G, Qc, dts = (np.ascontiguousarray(a, dtype=float) for a in (F, G, Qc, dts))
    Phi, Qd, done = taylor_steps(F, G, Qc, dts, DISCRETIZE_TOL, TAYLOR_MAX_ORDER, np.asarray(scale, dtype=float))
    van_loan_where(F, G, Qc, dts, done, Phi, Qd)
    return Phi, Qd


@numba.njit(cache=True)
def _chunk_model(r_e, v_e, C_eb, f_b, w_b, mid, C_em, G_m, normal, dts, scale, *model):
    """``F, G, Qc`` and ``Phi, Qd`` of a chunk's covariance steps in one call.

    The model at the steps' middle samples ``mid`` of the nominal states ``r_e, v_e, C_eb`` and
    compensated ``f_b, w_b`` (the chunk's samples from its start), ``Gamma`` the gradient of the
    packed field ``normal``, ``C_em`` (k, 3, 3) and ``G_m`` (k, 9) as
    :func:`~aidnav.estimation.error_model.model_at` takes them (``model`` its constant arguments);
    the steps ``dts`` (k,) [s] discretised as :func:`discretize_steps` does before its Van Loan
    fallback. Returns ``F, G, Qc, Phi, Qd``, which steps' series converged, and whether every
    input was finite (if not, the rest is undefined).
    """
    k = mid.shape[0]
    Gamma, v, C, f, w = np.empty((k, 3, 3)), np.empty((k, 3)), np.empty((k, 3, 3)), np.empty((k, 3)), np.empty((k, 3))
    for s in range(k):
        q = mid[s]
        Gamma[s] = gradient_at(r_e[q], normal)
        v[s], C[s], f[s], w[s] = v_e[q], C_eb[q], f_b[q], w_b[q]
    F, G, Qc, finite = model_at(v, C, f, w, Gamma, C_em, G_m, *model)
    if not finite:
        return F, G, Qc, F, F, np.zeros(k, dtype=np.bool_), False
    Phi, Qd, done = taylor_steps(F, G, Qc, dts, DISCRETIZE_TOL, TAYLOR_MAX_ORDER, scale)
    return F, G, Qc, Phi, Qd, done, True


def standard_aids(settings: EkfSettings, imu: ImuSamples, *, fixes=None, baro=None, gradiometer=None, gradient_map=None) -> list[Aid]:
    """The aids of the given records with the parameters of ``settings``.

    Position fixes with ``settings.fix_lever_arm_b_m``, baro samples with
    ``settings.baro_sigma_m``, and with ``gradient_map`` the gradiometer record averaged over
    windows of ``settings.map_window_s`` (rotation-free tensors, as the gradiometer gravity
    source has them; a body-fixed unit's rotation terms restored from the compensated rates,
    :class:`~aidnav.estimation.aids.GradientMapAid`).

    Raises
    ------
    DataError
        A map without a gradiometer record.
    """
    aids: list[Aid] = []
    if fixes is not None:
        aids.append(PositionFixAid(fixes, settings.fix_lever_arm_b_m))
    if baro is not None:
        aids.append(BaroAid(baro, settings.baro_sigma_m))
    if gradient_map is not None:
        if gradiometer is None:
            raise DataError("gradiometer: expected the GradiometerSamples to match against gradient_map, got None")
        aids.append(GradientMapAid(imu, gradiometer, gradient_map, settings.map_window_s, settings.map_noise_density, settings.map_sigma))
    return aids


class CovarianceObserver:
    """What follows the filter's covariance step by step (the error budget, :mod:`aidnav.studies.budget`).

    The filter calls :meth:`start` once, then in the order of the run :meth:`prepare` for
    each chunk of covariance steps and :meth:`step` for each of its steps, :meth:`inflate` and
    :meth:`update` at a node's measurements, and :meth:`node` whenever it records a node.
    Every call sees the filter's own matrices, so an observer that applies the same linear
    maps to covariances of its own reproduces the filter's.
    """

    def start(self, model: ErrorModel, P0: np.ndarray, aids) -> None:
        """Before the first node: the error model, ``P0`` and the aids of the run."""

    def prepare(self, Phi: np.ndarray, F: np.ndarray, G: np.ndarray, Qc: np.ndarray, dts: np.ndarray, scale: np.ndarray) -> None:
        """A chunk of steps ``P = Phi P Phi^T + Qd(F, G, Qc, dt)`` to come (stacks over the steps; ``scale`` of :func:`discretize_steps`)."""

    def step(self, s: int) -> None:
        """Step ``s`` of the chunk."""

    def inflate(self, beta: float, blocks: tuple[slice, ...]) -> None:
        """``P_bb += beta P_bb`` for each block ``b`` (the gate re-open rule)."""

    def update(self, aid: str, H: np.ndarray, R: np.ndarray, P_prior: np.ndarray) -> None:
        """An accepted measurement of ``aid`` with the filter's prior ``P_prior``."""

    def node(self, P: np.ndarray) -> None:
        """The filter records a node; ``P`` is its covariance there."""


class _Filter:
    """The state of one EKF run: nominal INS state, compensation, error state ``x``, ``P``, schedule and records."""

    def __init__(self, imu, initial, gravity, settings: EkfSettings, aids, gradiometer, store_smoothing: bool, observer, sink):
        self.layout = layout = settings.layout
        self.settings = settings
        self.model = ErrorModel(layout, settings.model)
        is_grad = isinstance(gravity, GradiometerGravity)
        if is_grad != (settings.model.gravity == "gradiometer"):
            raise field_error("gravity", f"a source matching settings.model.gravity={settings.model.gravity!r}", type(gravity).__name__, DataError)
        if is_grad and gradiometer is None:
            raise DataError("gradiometer: expected the GradiometerSamples of the gradiometer gravity source, got None")
        if is_grad and gradiometer.mounting != settings.model.gradiometer_mounting:
            expected = f"{gradiometer.mounting!r} (the gradiometer record's)"
            raise field_error("settings.model.gradiometer_mounting", expected, settings.model.gradiometer_mounting, DataError)
        dt_imu = check_imu_steps(imu)
        self.is_grad, self.imu, self.gradiometer, self.aids, self.observer = is_grad, imu, gradiometer, list(aids), observer
        self.strap = Strapdown(imu, gravity)
        # a body-fixed gradiometer's Omega^2 is restored from the compensated rates (the model carries the
        # residual gyro errors): in place, in the kernel arguments Strapdown has bound
        self.restored = self.strap.bound if is_grad and gradiometer.mounting == "body" else None
        self.normal_field = NormalField()
        self.normal = self.normal_field.packed()
        self.t = t = imu.t_s
        step = max(1, int(round(settings.covariance_step_s / dt_imu)))
        self.events = schedule(t, self.aids)
        self.width = max([3] + [self.aids[e.aid].dim for e in self.events])  # columns of the padded innovation arrays
        self.event_k = event_k = np.array(sorted({e.k for e in self.events}), dtype=np.int64)
        self.nodes = np.union1d(np.append(np.arange(0, len(imu), step), len(imu) - 1), event_k)
        self.by_k: dict[int, list[Event]] = {}
        for e in self.events:
            self.by_k.setdefault(e.k, []).append(e)
        self.comp = _Compensation(layout)
        self.state = self.strap.initial_state(initial)  # updated in place for the whole run
        self.at_state = Nominal(layout, self.state, self.compensation, self.comp.apply)
        self.nav = tuple(layout.slice(b) for b in ("pos", "vel", "att"))
        self.x = np.zeros(layout.size)
        self.P = np.array(settings.initial_covariance)
        self.scale = np.sqrt(np.diag(settings.initial_covariance))  # typical state sizes, for the series' convergence
        self.sink, self.recorded, self.in_part = sink, 0, 0  # nodes recorded, and in the part not yet handed on
        self.rec = {"k": [], "r": [], "v": [], "C": [], "x": [], "P_nav": [], "var": [], "version": [], "gamma": []}  # stacks of nodes
        self.pos_gravity = np.r_[layout.slice("pos"), layout.slice("gravity")] if "gravity" in layout else None
        if self.pos_gravity is not None:
            self.rec["P_gravity"] = []
        self.P_steps = np.empty((MAX_CHUNK_STEPS, layout.size, layout.size))  # the covariances of a chunk's steps
        self.C_em0, self.G_m0 = np.zeros((MAX_CHUNK_STEPS, 3, 3)), np.zeros((MAX_CHUNK_STEPS, 9))  # unused by the model
        self.timing = dict.fromkeys(TIMING_PARTS, 0.0)
        self.inn = {"t": [], "aid": [], "dim": [], "y": [], "s": [], "nis": [], "thr": [], "acc": [], "reo": []}
        self.rejections = {a.name: 0 for a in self.aids}  # consecutive rejections per aid
        self.log = SmoothingLog(len(self.nodes), np.searchsorted(self.nodes, event_k), layout.size) if store_smoothing else None
        if observer is not None:
            observer.start(self.model, self.P.copy(), self.aids)
        self.recompensate(0)

    # ---------------------------------------------------------------- records

    def record(self, k, r, v, C, x, P, gamma) -> None:
        """Record the nodes ``k`` (m,): nominal ``r, v, C`` (m, ...), error states ``x`` (m, n), covariances ``P`` (m, n, n)
        and the INS's gravitation ``gamma`` (m, 3)."""
        rec = self.rec
        if self.log is not None:
            for q in range(len(k)):
                self.log.keep(self.recorded + q, P[q])
        self.recorded += len(k)
        self.in_part += len(k)
        rec["k"].append(k)
        rec["r"].append(r)
        rec["v"].append(v)
        rec["C"].append(C)
        rec["x"].append(x)
        rec["P_nav"].append(P[:, :9, :9].copy())
        rec["var"].append(np.diagonal(P, axis1=1, axis2=2).copy())
        rec["version"] += [self.comp.version] * len(k)
        rec["gamma"].append(gamma)
        if self.pos_gravity is not None:
            rec["P_gravity"].append(P[:, self.pos_gravity][:, :, self.pos_gravity])
        if self.in_part >= NODES_PER_PART and self.log is None:  # a smoothing record keeps the run in one part
            self.hand_on()

    def record_state(self, k: int) -> None:
        """Record node ``k`` at the nominal state after its measurements."""
        self.record([k], self.state.r_e[None], self.state.v_e[None], self.state.C_eb[None], self.x[None].copy(), self.P[None], self.state.gamma_e[None].copy())
        if self.observer is not None:
            self.observer.node(self.P)

    # ---------------------------------------------------------------- closed loop

    def recompensate(self, k: int) -> None:
        imu, t, comp, state = self.imu, self.t, self.comp, self.state
        k_1 = max(k - 1, 0)
        for attr, triad, raw in (("f_b", "accel", imu.f_b), ("omega_ib_b", "gyro", imu.omega_ib_b)):
            y = comp.apply(triad, raw[k_1 : k + 1], t[k_1 : k + 1])
            setattr(state, attr, y[-1])
            if k > 0:
                setattr(state, attr + "_km1", y[0])

    def feed_back(self, k: int) -> None:
        """Closed-loop reset; the open-loop blocks (normal-gravity ``gravity``, the gradiometer biases) stay in ``x``."""
        layout, x, state = self.layout, self.x, self.state
        sp, sv, sa = self.nav
        x_before = x.copy() if self.log is not None else None
        dr = x[sp].copy()
        state.r_e = state.r_e - dr
        state.v_e = state.v_e - x[sv]
        state.C_eb = _rotated(x[sa], state.C_eb)
        if self.is_grad:
            if "gravity" in layout:  # the whole gravitation error
                state.gamma_e = state.gamma_e - x[layout.slice("gravity")]
                x[layout.slice("gravity")] = 0.0
            else:  # dgamma = Gamma dr moves with r_hat
                state.gamma_e = state.gamma_e - state.Gamma_e @ dr
        else:
            self.strap.refresh_gravity(state)
        x[sp], x[sv], x[sa] = 0.0, 0.0, 0.0
        self.comp.absorb(x, float(self.t[k]))
        if self.log is not None:
            self.log.add_reset(x_before - x)
        self.recompensate(k)

    # ---------------------------------------------------------------- measurements

    def compensation(self, name: str, t_s: float) -> np.ndarray:
        """The nominal compensation of block ``name`` at ``t_s`` (zeros for a block without one), :class:`Nominal`'s."""
        comp = self.comp
        if name not in comp.value:
            return np.zeros(self.layout[name].size)
        tau = comp.tau[name]
        return comp.value[name].copy() if tau is None else comp.value[name] * np.exp(-(t_s - comp.t_ref[name]) / tau)

    def nominal(self, k: int) -> Nominal:
        if self.state.k != k:
            raise DataError(f"ekf: expected the INS at sample {k} to measure there, got sample {self.state.k}")
        return self.at_state

    def measure(self, e: Event) -> Measurement:
        return self.aids[e.aid].measure(e.i, self.nominal(e.k))

    def gate(self, e: Event) -> ChiSquareGate:
        g = self.aids[e.aid].gate
        return self.settings.gate if g is None else g

    def reopen(self, events) -> set:
        """Inflate ``P`` for the measurements due for re-opening (judged at the node's prior); returns those."""
        out = set()
        after = self.settings.gate_reopen_after
        nav = self.nav
        for e in events:
            if after and self.aids[e.aid].reopens and self.rejections[self.aids[e.aid].name] >= after:
                m = self.measure(e)
                D = np.zeros_like(self.P)
                for b in nav:
                    D[b, b] = self.P[b, b]
                beta = gate_inflation(self.x, self.P, m.z, m.H, m.R, self.gate(e), D)
                if beta is not None:
                    self.P = self.P + beta * D
                    if self.observer is not None:
                        self.observer.inflate(beta, nav)
                    out.add(e)
        return out

    def process(self, k: int, node: int) -> None:
        """The measurements processed at IMU sample ``k`` (node index ``node``)."""
        events = self.by_k.get(k, ())
        if not events and self.log is None:
            return
        t0 = time.perf_counter()
        forced = self.reopen(events)
        if self.log is not None:
            self.log.before_updates(node, self.x, self.P)
        inn = self.inn
        for e in events:
            m = self.measure(e)
            P_prior = self.P
            dim = len(m.z)
            threshold = self.gate(e).threshold(dim)
            res = gated_update(self.x, P_prior, m.z, m.H, m.R, np.inf if e in forced else threshold)
            self.rejections[m.kind] = 0 if res.accepted else self.rejections[m.kind] + 1
            inn["t"].append(m.t_s)
            inn["aid"].append(e.code)
            inn["dim"].append(dim)
            padded = np.zeros((2, self.width))
            padded[0, :dim], padded[1, :dim] = res.innovation, np.sqrt(res.S.diagonal())
            inn["y"].append(padded[0])
            inn["s"].append(padded[1])
            inn["nis"].append(res.nis)
            inn["thr"].append(threshold)
            inn["acc"].append(res.accepted)
            inn["reo"].append(e in forced)
            if res.accepted:
                if self.observer is not None:
                    self.observer.update(m.kind, m.H, m.R, P_prior)
                self.x = self.x + res.dx
                self.P = res.P
                self.feed_back(k)
        self.timing["updates"] += time.perf_counter() - t0

    # ---------------------------------------------------------------- propagation

    def chunks(self):
        """The propagations ``(i, j)`` of the run in order: from node ``i`` to the next node with a measurement, or
        :data:`MAX_CHUNK_STEPS` nodes on, or the last node."""
        nodes = self.nodes
        stops = np.append(np.flatnonzero(np.isin(nodes[1:-1], self.event_k)) + 1, len(nodes) - 1)
        i = 0
        for stop in stops.tolist():
            while i < stop:
                j = min(i + MAX_CHUNK_STEPS, stop)
                yield i, j
                i = j

    def propagate(self, i: int, j: int) -> None:
        """INS and covariance from node ``i`` to node ``j``, recording the nodes between."""
        t0 = time.perf_counter()
        imu, t, comp, state, nodes, layout = self.imu, self.t, self.comp, self.state, self.nodes, self.layout
        k0, k1 = int(nodes[i]), int(nodes[j])
        ts = t[k0 + 1 : k1 + 1]
        f_c = comp.apply("accel", imu.f_b[k0 + 1 : k1 + 1], ts)
        w_c = comp.apply("gyro", imu.omega_ib_b[k0 + 1 : k1 + 1], ts)
        if self.restored is not None:
            self.restored.restore_rotation(float(t[k0]), float(t[k1]), lambda w, tt: comp.apply("gyro", w, tt))
        m = k1 - k0  # the nominal states at samples k0 .. k1
        r_all, v_all, f_e, gamma = np.empty((m + 1, 3)), np.empty((m + 1, 3)), np.empty((m, 3)), np.empty((m, 3))
        C_all = np.empty((m + 1, 3, 3))
        r_all[0], v_all[0], C_all[0] = state.r_e, state.v_e, state.C_eb
        f_all, w_all = np.empty((m + 1, 3)), np.empty((m + 1, 3))
        f_all[0], f_all[1:], w_all[0], w_all[1:] = state.f_b, f_c, state.omega_ib_b, w_c
        self.strap.advance(state, k1, f_c, w_c, (r_all[1:], v_all[1:], C_all[1:], f_e, gamma))
        t1 = time.perf_counter()
        ka, kb = nodes[i:j], nodes[i + 1 : j + 1]
        L = len(ka)
        mid = (ka + kb) // 2 - k0
        C_em, G_m = self.C_em0[:L], self.G_m0[:L]
        if self.model.needs_C_em:
            C_em = np.ascontiguousarray(self.gradiometer.C_em_at(t[mid + k0], C_all[mid]))
        if self.model.needs_G_m:
            G_m = np.ascontiguousarray(self.gradiometer.G_m[nearest_sample(self.gradiometer.t_s, t[mid + k0])].reshape(L, 9))
        dts = t[kb] - t[ka]
        F, G, Qc, Phi, Qd, done, finite = _chunk_model(r_all, v_all, C_all, f_all, w_all, mid, C_em, G_m, self.normal, dts, self.scale, *self.model.kernel_args)
        if not finite:  # the named error of the input that is not finite
            Gamma = self.normal_field.gradient(r_all[mid])
            self.model.continuous(v_all[mid], C_all[mid], f_all[mid], w_all[mid], Gamma, C_em, G_m.reshape(L, 3, 3))
        van_loan_where(F, G, Qc, dts, done, Phi, Qd)
        t2 = time.perf_counter()
        if self.observer is not None:
            self.observer.prepare(Phi, F, G, Qc, dts, self.scale)
        P_steps = self.P_steps[:L]
        propagate_into(self.P, Phi, Qd, P_steps, False)
        X = np.zeros((L, layout.size))
        if self.x.any():  # open-loop blocks
            for s in range(L):
                X[s] = self.x = Phi[s] @ self.x
        self.P = P_steps[-1].copy()
        if not np.isfinite(self.P).all():
            raise EstimationError(f"ekf.P: expected a finite covariance, got non-finite values at t = {float(t[k1])!r} s")
        kk = kb[:-1] - k0
        self.record(kb[:-1], r_all[kk], v_all[kk], C_all[kk], X[:-1], P_steps[:-1], gamma[kk - 1])
        if self.observer is not None:
            for s in range(L):
                self.observer.step(s)
                if s < L - 1:
                    self.observer.node(P_steps[s])
        if self.log is not None:
            self.log.steps(i, Phi, Qd)
        t3 = time.perf_counter()
        timing = self.timing
        timing["mechanization"] += t1 - t0
        timing["phi_qd"] += t2 - t1
        timing["covariance"] += t3 - t2

    # ---------------------------------------------------------------- output

    def hand_on(self) -> None:
        """Hand the nodes and measurements recorded since the last part to the sink, as one part."""
        if self.rec["k"]:
            self.sink(self.part())
            self.comp.forget()
            self.rec = {name: [] for name in self.rec}
            self.inn = {name: [] for name in self.inn}
            self.in_part = 0

    def part(self) -> EkfResult:
        """The nodes and measurements recorded since the last part (with the run's timing so far)."""
        layout, inn, t, w = self.layout, self.inn, self.t, self.width
        rec = {key: np.concatenate(value) if key != "version" else np.array(value, dtype=np.int64) for key, value in self.rec.items()}
        sp, sv, sa = layout.slice("pos"), layout.slice("vel"), layout.slice("att")
        k_nodes = rec["k"].astype(np.int64)
        x_nodes = rec["x"]
        C_nodes = rec["C"]
        psi = x_nodes[:, sa]
        moved = np.flatnonzero(np.abs(psi).max(axis=1) > 0.0)
        if len(moved):
            C_nodes[moved] = frames.rotvec_to_dcm(psi[moved]) @ C_nodes[moved]
        trajectory = Trajectory(t[k_nodes], rec["r"] - x_nodes[:, sp], rec["v"] - x_nodes[:, sv], C_nodes)
        estimate = x_nodes + self.comp.estimates(rec["version"], t[k_nodes])
        innovations = Innovations(
            np.array(inn["t"], dtype=float),
            np.array(inn["aid"], dtype=np.int64),
            np.array(inn["dim"], dtype=np.int64),
            np.array(inn["y"], dtype=float).reshape(-1, w),
            np.array(inn["s"], dtype=float).reshape(-1, w),
            np.array(inn["nis"], dtype=float),
            np.array(inn["thr"], dtype=float),
            np.array(inn["acc"], dtype=bool),
            np.array(inn["reo"], dtype=bool),
        )
        sigma = np.sqrt(np.maximum(rec["var"], 0.0))
        smoothing = None if self.log is None else self.log.freeze(x_nodes)
        aids = tuple(a.name for a in self.aids)
        timing = {key: float(value) for key, value in self.timing.items()}
        gamma = rec["gamma"] if self.is_grad else None
        return EkfResult(trajectory, k_nodes, rec["P_nav"], sigma, estimate, layout.labels, innovations, smoothing, aids, timing, gamma, rec.get("P_gravity"))


def run_ekf(
    imu: ImuSamples,
    initial: Trajectory,
    gravity,
    settings: EkfSettings,
    *,
    fixes: PositionFixes | None = None,
    baro: BaroSamples | None = None,
    gradiometer: GradiometerSamples | None = None,
    store_smoothing: bool = False,
    gradient_map=None,
    aids=(),
    observer: CovarianceObserver | None = None,
    sink=None,
) -> EkfResult | None:
    """Run the closed-loop EKF over the IMU record.

    Parameters
    ----------
    imu : ImuSamples
        Raw (uncompensated) IMU samples; finite and strictly increasing (the record checks
        that), no step above 1.5 times the nominal one (:func:`aidnav.ins.check_imu_steps`).
    initial : Trajectory
        One record at ``imu.t_s[0]``: the initial nominal state, whose error has the
        covariance ``settings.initial_covariance``.
    gravity : FieldGravity or GradiometerGravity
        Gravity source of the mechanization; must match ``settings.model.gravity``.
    settings : EkfSettings
    fixes, baro : optional
        Aiding records (:func:`standard_aids`); measurements outside the IMU span are not used.
    gradiometer : GradiometerSamples, optional
        The gradiometer record (its mounting gives ``C_em``); required with gradiometer
        gravity and with ``gradient_map``.
    store_smoothing : bool
        Keep the :class:`SmoothingRecord` for :func:`aidnav.estimation.rts.rts_smooth`
        (:mod:`aidnav.estimation.smoothing_record`: 0.25 GB for 1 h of 0.1 s nodes, 48 states and
        1 Hz measurements).
    gradient_map : aidnav.gravity.gradient_map.GradientMap, optional
        Map of the gravitation tensor: the gradiometer record is averaged over windows of
        ``settings.map_window_s`` and each window matched against the map
        (:class:`aidnav.estimation.aids.GradientMapAid`).
    aids : sequence of aidnav.estimation.aids.Aid
        Further aids (each name once, none of those the records above give).
    observer : CovarianceObserver, optional
        Follows the covariance (the error budget).
    sink : callable, optional
        Takes the result in consecutive parts as the filter goes (an :class:`EkfResult` of
        :data:`NODES_PER_PART` nodes and the measurements processed with them, each handed on
        as soon as it is recorded; ``EkfResult.joined`` of the parts is the whole result), so
        that a long run keeps of them only what it needs. With ``store_smoothing`` the run is
        one part.

    Returns
    -------
    EkfResult or None
        The whole result; None with a ``sink`` (the parts went to it).

    Raises
    ------
    DataError
        A gap in the IMU record, a mismatch between gravity source and settings, a map
        without a gradiometer record, a nominal position outside the map, an aid given twice,
        or a covariance that stops being finite.
    """
    std = standard_aids(settings, imu, fixes=fixes, baro=baro, gradiometer=gradiometer, gradient_map=gradient_map)
    parts = []
    f = _Filter(imu, initial, gravity, settings, std + list(aids), gradiometer, store_smoothing, observer, sink or parts.append)
    with threadpool_limits(1):
        f.process(0, 0)
        f.record_state(0)
        for i, j in f.chunks():
            f.propagate(i, j)
            f.process(int(f.nodes[j]), j)
            f.record_state(int(f.nodes[j]))
    f.hand_on()
    return None if sink is not None else EkfResult.joined(parts)
