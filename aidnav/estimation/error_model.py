"""Continuous-time error model of the ECEF strapdown INS and its discretisation.

### Mechanization (the nominal, "hat" quantities are what the INS integrates)

```text
r_e'  = v_e
v_e'  = C_eb f_b + gamma(r_e) - 2 Omega v_e - Omega Omega r_e
C_eb' = C_eb [omega_ib_b x] - Omega C_eb
```

with ``Omega = [omega_ie_e x]`` (constant Earth rate), ``gamma`` the gravitation the INS
uses and ``f_b``, ``omega_ib_b`` the compensated IMU outputs.

### Error conventions

``dr = r_hat - r``, ``dv = v_hat - v``, and the attitude error ``psi`` (ECEF axes) with
``C_hat_eb = (I - [psi x]) C_eb``. The IMU measures ``y_tilde = (I + K) y + b + w``
(``aidnav.estimation.states``); the INS compensates
``y_hat = (I + K_hat)^-1 (y_tilde - b_hat)``, so to first order in the residuals
``x_b = b - b_hat``, ``x_K = K - K_hat`` (and in ``K_hat``):

```text
df_b = f_hat_b - f_b         = x_ba + diag(f_b) x_sa + M(x_ma) f_b + w_a
dw_b = w_hat_ib_b - w_ib_b   = x_bg + diag(w_ib_b) x_sg + M(x_mg) w_ib_b + w_g
```

(``x_b`` is the sum of the ``*_bias`` and ``*_bias_instability`` blocks present.)

### Derivation

*Position.* ``dr' = dv`` exactly.

*Velocity.* ``C_hat f_hat = (I - [psi x]) C (f + df) = C f + [f_e x] psi + C df`` to first
order, because ``-[psi x] f_e = f_e x psi``. The Coriolis and centrifugal terms are linear:
``-2 Omega dv - Omega Omega dr``. With ``dgamma = gamma_hat(r_hat) - gamma(r)``:

```text
dv' = [f_e x] psi + C_eb df_b + dgamma - Omega Omega dr - 2 Omega dv,   f_e = C_eb f_b
```

*Attitude.* Differentiate ``C_hat = (I - Psi) C``, ``Psi = [psi x]``, and equate it with the
mechanization of ``C_hat`` driven by ``w_hat = w + dw``:

```text
-Psi' C + (I - Psi)(C [w x] - Omega C) = (I - Psi) C [w_hat x] - Omega (I - Psi) C
-Psi' = C [dw x] C^T + Omega Psi - Psi Omega = [(C dw) x] + [(omega_ie x psi) x]
```

so ``psi' = -Omega psi - C_eb dw_b``. (With the opposite convention
``C_hat = (I + [psi x]) C`` both signs flip: ``dv' = -[f_e x] psi``, ``psi' = -Omega psi + C dw``.)

*Gravity.* With ``Gamma = d gamma / d r`` the gravitation tensor passed as ``Gamma_e``,
the meaning of the ``gravity`` state ``x_g`` depends on the INS gravity source:

``truth``
:   The INS evaluates the true field at ``r_hat``: ``dgamma = Gamma dr`` exactly to first
    order, so ``dv'`` gets ``(Gamma - Omega Omega) dr``; a ``gravity`` block is refused.

``normal``
:   ``gamma_hat = gamma_normal(r_hat)`` while the truth has the anomaly ``dg(r)``:
    ``dgamma = Gamma_normal dr - dg(r) = Gamma dr + x_g``. The unmodelled anomaly seen along
    the track is a Gauss-Markov ``x_g`` (sigma tens of mGal, ``tau = correlation length / speed``; give the block ``correlation_length_m`` to have ``tau`` follow the speed).

``gradiometer``
:   ``gamma_hat`` is integrated along the INS path from the tensor measured on the true
    path, ``Gamma_tilde = Gamma(r) + dGamma`` (noise ``n`` and bias ``B``):
    ``gamma_hat' = Gamma_tilde v_hat``, while ``gamma(r)' = Gamma(r) v``. The state is the
    whole gravitation error ``x_g = dgamma = gamma_hat - gamma(r)``::

    dgamma' = Gamma dv + dGamma v_hat,     dv' = ... + dgamma - Omega Omega dr

    exact to first order: ``dv'`` has no ``Gamma dr`` (the INS never evaluates a field at
    ``r_hat``); the position error feeds back only through the velocity, so integrated
    gravity does not stabilise the vertical channel (the report's ``dG = Gamma dR`` for a
    constant tensor). (Writing instead ``dgamma = Gamma dr + eps`` with ``eps = gamma_hat - gamma(r_hat)`` needs ``eps' = dGamma v_hat - ((d Gamma / d r) dr) v_hat``: the tensor
    turns at ``v / R`` in ECEF and the anomalies change along the track, a first-order term
    that over an hour of free-inertial flight changes the position error by per cents to tens
    of per cent.) Without a ``gravity`` block the model takes ``dgamma = Gamma dr``, as for
    the true field. The growth of ``x_g`` is
    ``dGamma v_hat = C_em (B_m + N x_c G_m + n_m) C_me v_hat``; ``B_m`` is the sum of the
    ``gradiometer_bias`` and ``gradiometer_bias_instability`` blocks present, ``N x_c G_m``
    the ``gradiometer_calibration`` errors ``x_c`` acting on the sensed tensor ``G_m``
    (:func:`aidnav.gravity.gradiometer_floats.common_calibration_sensitivity`; on a body-fixed unit its
    rotation terms, some 1e5 E in a turn, dwarf the gradients) and ``n_m = S w`` the white
    noise of the independent trace-free components ``xx, xy, xz, yy, yz``
    (``zz = -xx - yy``), instrument axes m, with ``w`` unit white noise and ``S`` from
    ``gradiometer_noise_density``.
    ``sigma0`` of ``gravity`` is the error of the initial gravity vector (known at the true
    start, so independent of the initial position error). With normal
    gravity the gradiometer bias blocks have no coupling here: it follows its own process
    model and enters only the gradient-map measurement
    (``aidnav.estimation.measurements.gradient_map_match``).

    *Body-fixed gradiometer* (``gradiometer_mounting="body"``). The INS restores the
    rotation terms with its own rates and attitude (``aidnav.ins.GradiometerGravity``):
    ``Gamma_hat_e = C_hat_eb (D_b + dev(W_hat W_hat)) C_hat_be`` with the sensed trace-free
    tensor ``D_b = dev(Gamma_b - W W)``, ``W = [omega_ib_b x]``, ``dev`` the trace-free
    part (the trace is the free-air zero). With ``W_hat = W + [dw_b x]`` (``dw_b`` as above)
    and ``C_hat = (I - Psi) C`` to first order::

    dev(W_hat W_hat) - dev(W W) = dev(W dW + dW W) = dw w^T + w dw^T - 2/3 (w . dw) I
    C_hat Gamma_b C_hat^T - C Gamma_b C^T = Gamma_e Psi - Psi Gamma_e

    so that ``dgamma'`` gains, with ``v_b = C_be v_hat`` and ``w = omega_ib_b``::

    dgamma' += C_eb M dw_b + ([(Gamma_e v) x] - Gamma_e [v x]) psi
    M = (w . v_b) I + w v_b^T - 2/3 v_b w^T

    The gyro blocks (bias, instability, scale, misalignment) enter ``dgamma`` through the
    same ``dw_b`` as ``psi``, and so does the gyro white noise: the columns ``gyro.x..z``
    drive both, which correlates them. The restoration takes point samples of the rate
    at the gradiometer instants; their noise is that white noise plus an independent
    part, the columns ``gyro_sampling.x..z`` of density
    ``sampled_rate_noise_density``. (``psi`` also turns the gradiometer's own errors,
    a second-order term.)

*Sensor blocks* follow their own process models (constant, random walk, Gauss-Markov).

The model neglects products of residuals with each other, with ``K_hat`` and with
``psi`` (first-order EKF); for normal gravity (and for gradiometer gravity without a
``gravity`` block) also the change of ``Gamma`` along the track within ``Gamma dr``.

### Discretisation

``discretize`` computes ``Phi = exp(F dt)`` and
``Qd = integral_0^dt Phi(s) G Qc G^T Phi(s)^T ds`` either exactly by Van Loan's
method (``scipy.linalg.expm`` of the block matrix ``[[-F, G Qc G^T], [0, F^T]] dt``)
or by its Taylor series summed to convergence (Van Loan where it does not converge),
which is several times faster; see ``discretize``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np
import scipy.linalg

from aidnav.earth import OMEGA_IE_E
from aidnav.errors import DataError, field_error
from aidnav.estimation.states import GRADIENT_COMPONENTS, GRADIOMETER_BLOCKS, MISALIGNMENT_PAIRS, StateLayout, per_component
from aidnav.frames import skew
from aidnav.gravity.gradiometer_floats import common_calibration_sensitivity
from aidnav.ins.gravity_source import GRAVITY_KINDS, GravityKind

Mounting = Literal["stabilised", "body"]
_MOUNTINGS = ("stabilised", "body")

_OMEGA = skew(OMEGA_IE_E)
_OMEGA2 = _OMEGA @ _OMEGA
_MIS_ROWS = np.array([i for i, _ in MISALIGNMENT_PAIRS])
_MIS_COLS = np.array([j for _, j in MISALIGNMENT_PAIRS])
_GRAD_ROWS = np.array([i for i, _ in GRADIENT_COMPONENTS])
_GRAD_COLS = np.array([j for _, j in GRADIENT_COMPONENTS])
_CALIBRATION = common_calibration_sensitivity()


@dataclass(frozen=True, eq=False)
class ErrorModelParams:
    """Sensor white noises and the INS gravity source of the error model.

    Parameters
    ----------
    gravity : {"truth", "normal", "gradiometer"}
        Gravity source of the INS; fixes the meaning of the ``gravity`` block.
    accel_noise_density : float or (3,) array_like
        Accelerometer white noise (velocity random walk) [m/s/sqrt(s)], body axes.
    gyro_noise_density : float or (3,) array_like
        Gyro white noise (angle random walk) [rad/sqrt(s)], body axes.
    gradiometer_noise_density : float, (5,) or (5, k) array_like
        Gradiometer white noise of the independent trace-free components
        ``n = (xx, xy, xz, yy, yz)`` [1/s^2 * sqrt(s)] (1 E/sqrt(Hz) = 1e-9), instrument
        axes: a density per component (independent components), or a matrix ``S`` with
        ``n = S w`` for ``k`` independent unit-density inputs ``w``. For an instrument
        that rebuilds the tensor from ``k`` outputs of density ``q`` each with the linear
        map ``A`` (5 x k), ``S = q A``: correlated components in one matrix. Stored as
        the ``(5, k)`` matrix.
    gradiometer_mounting : {"stabilised", "body"}
        Mounting of the gradiometer; ``"body"`` adds the gyro and attitude couplings of
        the rotation restoration to a ``gravity`` block of gradiometer gravity.
    gyro_sampling_noise_density : float or (3,) array_like
        Independent white noise of the point-sampled gyro rates in that restoration
        [rad/sqrt(s)], body axes (:func:`sampled_rate_noise_density`).
    """

    gravity: GravityKind = "normal"
    accel_noise_density: np.ndarray = 0.0
    gyro_noise_density: np.ndarray = 0.0
    gradiometer_noise_density: np.ndarray = 0.0
    gradiometer_mounting: Mounting = "stabilised"
    gyro_sampling_noise_density: np.ndarray = 0.0

    def __post_init__(self):
        if self.gravity not in GRAVITY_KINDS:
            raise field_error("ErrorModelParams.gravity", f"one of {list(GRAVITY_KINDS)}", self.gravity)
        if self.gradiometer_mounting not in _MOUNTINGS:
            raise field_error("ErrorModelParams.gradiometer_mounting", f"one of {list(_MOUNTINGS)}", self.gradiometer_mounting)
        for name in ("accel_noise_density", "gyro_noise_density", "gyro_sampling_noise_density"):
            object.__setattr__(self, name, per_component(f"ErrorModelParams.{name}", getattr(self, name), 3))
        S = np.asarray(self.gradiometer_noise_density, dtype=float)
        if S.ndim == 2:
            if S.shape[0] != 5 or S.shape[1] < 1 or not np.isfinite(S).all():
                raise field_error("ErrorModelParams.gradiometer_noise_density", "a finite (5, k) matrix", S.shape)
            S = S.copy()
        else:
            S = np.diag(per_component("ErrorModelParams.gradiometer_noise_density", S, 5))
        S.setflags(write=False)
        object.__setattr__(self, "gradiometer_noise_density", S)


def sampled_rate_noise_density(gyro_noise_density, imu_rate_hz: float, gradiometer_rate_hz: float) -> np.ndarray:
    """Independent white noise of gyro rates point-sampled at the gradiometer instants [rad/sqrt(s)].

    The restoration of a body-fixed gradiometer takes one IMU sample (noise variance
    ``N^2 f_imu``) per gradiometer interval ``h = 1 / f_g`` and holds it over the interval:
    its integral has variance ``N^2 f_imu h^2``, the gyro noise the attitude integrates
    over that interval ``N^2 h``, and their covariance is ``N^2 h``. The sampled noise is
    therefore the gyro white noise itself plus an independent white noise of density
    ``N sqrt(f_imu / f_g - 1)`` (zero for a gradiometer sampling at the IMU rate or faster).

    Parameters
    ----------
    gyro_noise_density : float or (3,) array_like
        Gyro white noise ``N`` [rad/sqrt(s)], body axes.
    imu_rate_hz, gradiometer_rate_hz : float
        Sample rates [Hz], > 0.

    Returns
    -------
    (3,) ndarray
    """
    for name, rate in (("imu_rate_hz", imu_rate_hz), ("gradiometer_rate_hz", gradiometer_rate_hz)):
        if not (np.isfinite(rate) and rate > 0):
            raise field_error(f"sampled_rate_noise_density.{name}", "a finite rate > 0 [Hz]", rate)
    N = per_component("sampled_rate_noise_density.gyro_noise_density", gyro_noise_density, 3)
    return N * math.sqrt(max(imu_rate_hz / gradiometer_rate_hz - 1.0, 0.0))


class ErrorModel:
    """The error model of one layout and parameter set; evaluate it with :meth:`continuous`.

    Construction validates the combination and precomputes the constant parts of
    ``F``, ``G`` and ``Qc``, so that :meth:`continuous` only fills in what depends on
    the nominal state.

    Parameters
    ----------
    layout : StateLayout
    params : ErrorModelParams

    Attributes
    ----------
    noise_labels : tuple of str
        Names of the white-noise inputs ``w`` (columns of ``G``): ``acc.x..z``,
        ``gyro.x..z``, then ``gradiometer.w0..`` (the unit inputs ``w`` of
        ``n = S w``, for gradiometer gravity with a ``gravity`` block), then
        ``gyro_sampling.x..z`` (a body-fixed gradiometer's point-sampled rates, same
        condition), then ``<block>.<component>`` of every driven block.

    Raises
    ------
    ConfigError
        A ``gravity`` block with ``gravity="truth"``.
    """

    def __init__(self, layout: StateLayout, params: ErrorModelParams):
        if "gravity" in layout and params.gravity == "truth":
            raise field_error("states.gravity", "gravity source 'normal' or 'gradiometer' (the true field has no error)", params.gravity)
        self.layout = layout
        self.params = params
        s = layout.slice
        self._p, self._v, self._a = s("pos"), s("vel"), s("att")
        self._gradiometer = "gravity" in layout and params.gravity == "gradiometer"
        body = self._gradiometer and params.gradiometer_mounting == "body"

        labels = [f"acc.{c}" for c in "xyz"] + [f"gyro.{c}" for c in "xyz"]
        qc = [params.accel_noise_density**2, params.gyro_noise_density**2]
        if self._gradiometer:
            k = params.gradiometer_noise_density.shape[1]
            labels += [f"gradiometer.w{j}" for j in range(k)]
            qc.append(np.ones(k))
        sampling = len(labels) if body else -1
        if body:
            labels += [f"gyro_sampling.{c}" for c in "xyz"]
            qc.append(params.gyro_sampling_noise_density**2)
        drives: list[tuple[slice, slice]] = []  # (state slice, noise slice) per driven block
        spatial: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []  # state, noise, sigma, length
        for b in layout.blocks:
            if not b.driven:
                continue
            w = slice(len(labels), len(labels) + b.size)
            labels += list(layout.labels[s(b.name)])
            drives.append((s(b.name), w))
            if b.process == "random_walk":
                qc.append(b.density**2)
            elif b.tau_s is not None:
                qc.append(2.0 * b.sigma**2 / b.tau_s)
            else:
                qc.append(np.zeros(b.size))
                rows = s(b.name)
                spatial.append((np.arange(rows.start, rows.stop), np.arange(w.start, w.stop), b.sigma, b.correlation_length_m))
        self.noise_labels = tuple(labels)
        self._spatial = tuple(
            np.concatenate([sp[i] for sp in spatial]) if spatial else np.zeros(0, dtype=np.int64 if i < 2 else float)
            for i in range(4)
        )
        names = ("accel_bias", "gyro_bias", "accel_scale", "gyro_scale", "accel_misalignment", "gyro_misalignment")
        self._offsets = np.array(
            [self._p.start, self._v.start, self._a.start]
            + [s(b).start if b in layout else -1 for b in names]
            + [s("gravity").start if self.needs_C_em else -1]
            + [s("gradiometer_bias").start if "gradiometer_bias" in layout else -1]
            + [s(b).start if b in layout else -1 for b in ("accel_bias_instability", "gyro_bias_instability")]
            + [s("gravity").start if body else -1, sampling]
            + [s("gravity").start if self._gradiometer else -1]
            + [s("gradiometer_bias_instability").start if "gradiometer_bias_instability" in layout else -1]
            + [s("gradiometer_calibration").start if "gradiometer_calibration" in layout else -1],
            dtype=np.int64,
        )
        self._qc = np.concatenate(qc)

        n, m = layout.size, len(labels)
        F0 = np.zeros((n, n))
        F0[self._p, self._v] = np.eye(3)
        F0[self._v, self._p] = -_OMEGA2
        F0[self._v, self._v] = -2.0 * _OMEGA
        F0[self._a, self._a] = -_OMEGA
        if "gravity" in layout:
            F0[self._v, s("gravity")] = np.eye(3)
        for b in layout.blocks:
            if b.process == "gauss_markov" and b.tau_s is not None:
                i = np.arange(s(b.name).start, s(b.name).stop)
                F0[i, i] = -1.0 / b.tau_s
        G0 = np.zeros((n, m))
        for rows, cols in drives:
            G0[rows, cols] = np.eye(rows.stop - rows.start)
        self._F0, self._G0 = F0, G0

    @property
    def needs_C_em(self) -> bool:
        """Whether :meth:`continuous` needs the instrument attitude ``C_em``."""
        return self._gradiometer and (
            any(b in self.layout for b in GRADIOMETER_BLOCKS) or bool((self.params.gradiometer_noise_density != 0).any())
        )

    @property
    def needs_G_m(self) -> bool:
        """Whether :meth:`continuous` needs the sensed tensor ``G_m`` (a ``gradiometer_calibration`` block)."""
        return self._gradiometer and "gradiometer_calibration" in self.layout

    def continuous(self, v_e, C_eb, f_b, omega_ib_b, Gamma_e, C_em=None, G_m=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``x' = F x + G w`` with ``E[w(t) w(s)^T] = Qc delta(t - s)`` at a nominal state.

        Every input may carry leading (time) axes, which broadcast; a single state
        gives ``(n, n)`` matrices, ``k`` states ``(k, n, n)``.

        Parameters
        ----------
        v_e : (..., 3) array_like
            Nominal velocity relative to the Earth [m/s], ECEF.
        C_eb : (..., 3, 3) array_like
            Nominal body-to-ECEF rotation.
        f_b : (..., 3) array_like
            Compensated specific force [m/s^2], body axes.
        omega_ib_b : (..., 3) array_like
            Compensated inertial angular rate [rad/s], body axes.
        Gamma_e : (..., 3, 3) array_like
            Gravitation tensor ``d gamma / d r`` the INS gravity follows [1/s^2], ECEF
            (normal tensor, field tensor, or the measured tensor in ECEF). The position
            enters the model only through it (and, for a body-fixed gradiometer, the
            attitude error's turn of the tensor).
        C_em : (..., 3, 3) array_like, optional
            Gradiometer instrument-to-ECEF rotation; required when :attr:`needs_C_em`.
        G_m : (..., 3, 3) array_like, optional
            Tensor the gradiometer senses [1/s^2], instrument axes (rotation terms of a
            body-fixed unit included); required when :attr:`needs_G_m`.

        Returns
        -------
        F : (..., n, n) ndarray
        G : (..., n, m) ndarray
        Qc : (..., m, m) ndarray
            Diagonal white-noise densities squared, in the order of :attr:`noise_labels`.

        Raises
        ------
        DataError
            Non-finite or wrongly shaped input, or ``C_em`` or ``G_m`` missing when needed.
        """
        v_e, f_b, w_b = (np.asarray(a, dtype=float) for a in (v_e, f_b, omega_ib_b))
        C_eb, Gamma_e = np.asarray(C_eb, dtype=float), np.asarray(Gamma_e, dtype=float)
        arrays = {"v_e": (v_e, 1), "C_eb": (C_eb, 2), "f_b": (f_b, 1), "omega_ib_b": (w_b, 1), "Gamma_e": (Gamma_e, 2)}
        if self.needs_C_em:
            if C_em is None:
                raise DataError("continuous.C_em: expected the gradiometer attitude (3, 3), got None")
            arrays["C_em"] = (np.asarray(C_em, dtype=float), 2)
        if self.needs_G_m:
            if G_m is None:
                raise DataError("continuous.G_m: expected the sensed gradiometer tensor (3, 3), got None")
            arrays["G_m"] = (np.asarray(G_m, dtype=float), 2)
        batch = self._batch_shape(arrays)
        k = math.prod(batch)
        flat = [_flat(arr, batch, k, core) for arr, core in arrays.values()]
        C_em_flat = flat[5] if self.needs_C_em else np.zeros((k, 3, 3))
        G_m_flat = flat[6].reshape(k, 9) if self.needs_G_m else np.zeros((k, 9))
        F, G, Qc, finite = model_at(*flat[:5], C_em_flat, G_m_flat, *self.kernel_args)
        if not finite:
            bad = next(name for name, (arr, _) in arrays.items() if not np.isfinite(arr).all())
            raise DataError(f"continuous.{bad}: expected finite values, got a non-finite entry")
        n, m = G.shape[-2:]
        return F.reshape(batch + (n, n)), G.reshape(batch + (n, m)), Qc.reshape(batch + (m, m))

    @property
    def kernel_args(self) -> tuple:
        """The constant arguments of :func:`model_at` after the nominal states (compiled callers)."""
        return (self._F0, self._G0, self._qc, self.params.gradiometer_noise_density, _CALIBRATION, self._offsets, *self._spatial)

    @staticmethod
    def _batch_shape(arrays: dict) -> tuple[int, ...]:
        shapes = []
        for name, (arr, core) in arrays.items():
            if arr.ndim < core or arr.shape[-core:] != (3,) * core:
                raise DataError(f"continuous.{name}: expected shape (..., {', '.join(['3'] * core)}), got {arr.shape}")
            shapes.append(arr.shape[:-core])
        try:
            return np.broadcast_shapes(*shapes)
        except ValueError:
            raise DataError(f"continuous: expected broadcastable leading axes, got {dict(zip(arrays, shapes))}") from None


@numba.njit(cache=True)
def model_at(v_e, C_eb, f_b, w_b, Gamma_e, C_em, G_m, F0, G0, qc0, S_grad, N_cal, off, sp_state, sp_noise, sp_sigma, sp_length):
    """``F, G, Qc`` (k, ...) of :meth:`ErrorModel.continuous` at ``k`` nominal states (flat, C-contiguous, all
    given), from the constant parts :attr:`ErrorModel.kernel_args`; and whether every input was finite."""
    k = v_e.shape[0]
    F = np.empty((k,) + F0.shape)
    G = np.empty((k,) + G0.shape)
    qc = np.empty((k,) + qc0.shape)
    for s in range(k):
        F[s] = F0
        G[s] = G0
        qc[s] = qc0
    finite = _fill_model(F, G, qc, v_e, C_eb, f_b, w_b, Gamma_e, C_em, G_m, S_grad, N_cal, off, sp_state, sp_noise, sp_sigma, sp_length)
    m = qc0.shape[0]
    Qc = np.zeros((k, m, m))
    for s in range(k):
        for c in range(m):
            Qc[s, c, c] = qc[s, c]
    return F, G, Qc, finite


@numba.njit(cache=True)
def _fill_model(F, G, qc, v_e, C_eb, f_b, w_b, Gamma_e, C_em, G_m, S_grad, N_cal, off, sp_state, sp_noise, sp_sigma, sp_length):
    """Fill the state-dependent entries of ``F``, ``G`` and ``qc`` (diagonal of ``Qc``) in place.

    ``off`` holds the first index of pos, vel, att, accel_bias, gyro_bias, accel_scale,
    gyro_scale, accel_misalignment, gyro_misalignment, gravity (when driven by the
    gradiometer), gradiometer_bias, accel_bias_instability, gyro_bias_instability and
    gravity (body-fixed gradiometer), then the first ``gyro_sampling`` noise column, then
    gravity (gradiometer gravity: the whole gravitation error), gradiometer_bias_instability,
    gradiometer_calibration; -1 for an absent block. ``G_m`` (k, 9) are the sensed tensors
    (row-major, instrument axes) the calibration errors act on through ``N_cal``.
    Noise columns: 0-2
    accelerometer, 3-5 gyro, then the ``S_grad.shape[1]`` gradiometer inputs (whose
    components are ``S_grad w``). Returns False (and stops) at a non-finite input.
    """
    p, v, a = off[0], off[1], off[2]
    for k in range(F.shape[0]):
        if not (
            np.isfinite(v_e[k]).all()
            and np.isfinite(C_eb[k]).all()
            and np.isfinite(f_b[k]).all()
            and np.isfinite(w_b[k]).all()
            and np.isfinite(Gamma_e[k]).all()
            and np.isfinite(C_em[k]).all()
            and np.isfinite(G_m[k]).all()
        ):
            return False
        C = C_eb[k]
        f_e = C @ f_b[k]
        gt = off[15]
        for i in range(3):
            for j in range(3):
                if gt >= 0:  # dgamma' = Gamma dv + ...
                    F[k, gt + i, v + j] = Gamma_e[k, i, j]
                else:  # dgamma = Gamma dr + ...
                    F[k, v + i, p + j] += Gamma_e[k, i, j]
                G[k, v + i, j] = C[i, j]
                G[k, a + i, 3 + j] = -C[i, j]
        F[k, v + 0, a + 1] = -f_e[2]
        F[k, v + 0, a + 2] = f_e[1]
        F[k, v + 1, a + 0] = f_e[2]
        F[k, v + 1, a + 2] = -f_e[0]
        F[k, v + 2, a + 0] = -f_e[1]
        F[k, v + 2, a + 1] = f_e[0]
        _triad_columns(F[k], v, C, f_b[k], off[3], off[11], off[5], off[7])
        _triad_columns(F[k], a, -C, w_b[k], off[4], off[12], off[6], off[8])
        gr = off[13]
        if gr >= 0:  # body-fixed gradiometer: the restoration's rates and the attitude of its rotation
            w = w_b[k]
            v_b = C.T @ v_e[k]
            M = np.outer(w, v_b) - (2.0 / 3.0) * np.outer(v_b, w)
            wv = w @ v_b
            for i in range(3):
                M[i, i] += wv
            A = C @ M
            _triad_columns(F[k], gr, A, w, off[4], off[12], off[6], off[8])
            Gv = Gamma_e[k] @ v_e[k]
            X = _skew(Gv) - Gamma_e[k] @ _skew(v_e[k])
            for i in range(3):
                for j in range(3):
                    F[k, gr + i, a + j] = X[i, j]
                    G[k, gr + i, 3 + j] = A[i, j]
                    G[k, gr + i, off[14] + j] = A[i, j]
        g, gb, gb2, gc = off[9], off[10], off[16], off[17]
        if g >= 0:
            R = C_em[k]
            u = R.T @ v_e[k]
            E = np.zeros((3, 5))
            for c in range(5):
                r, col = _GRAD_ROWS[c], _GRAD_COLS[c]
                if r == col:
                    E[r, c] = u[r]
                    E[2, c] = -u[2]
                else:
                    E[r, c] = u[col]
                    E[col, c] = u[r]
            T = R @ E
            TS = T @ S_grad
            for i in range(3):
                for c in range(S_grad.shape[1]):
                    G[k, g + i, 6 + c] = TS[i, c]
                for c in range(5):
                    if gb >= 0:
                        F[k, g + i, gb + c] = T[i, c]
                    if gb2 >= 0:
                        F[k, g + i, gb2 + c] = T[i, c]
            if gc >= 0:  # calibration errors: dD = N_cal x G_m, entering as the bias does
                TN = T @ (N_cal.reshape(-1, 9) @ G_m[k]).reshape(5, -1)
                for i in range(3):
                    for c in range(TN.shape[1]):
                        F[k, g + i, gc + c] = TN[i, c]
        if sp_state.shape[0] > 0:
            speed = np.sqrt(v_e[k, 0] ** 2 + v_e[k, 1] ** 2 + v_e[k, 2] ** 2)
            for c in range(sp_state.shape[0]):
                rate = speed / sp_length[c]
                F[k, sp_state[c], sp_state[c]] = -rate
                qc[k, sp_noise[c]] = 2.0 * sp_sigma[c] ** 2 * rate
    return True


@numba.njit(cache=True)
def _triad_columns(F, rows, A, y, bias, bias2, scale, mis):
    """Columns of an IMU triad's error blocks in the rows ``rows`` of ``F`` (n, n), in place.

    The triad error ``dy = x_b + diag(y) x_s + M(x_m) y`` enters those three rows as
    ``A dy`` (``A`` 3 x 3); ``bias``, ``bias2`` (instability), ``scale``, ``mis`` are the
    first indices of the triad's blocks, -1 if absent.
    """
    for i in range(3):
        for j in range(3):
            if bias >= 0:
                F[rows + i, bias + j] = A[i, j]
            if bias2 >= 0:
                F[rows + i, bias2 + j] = A[i, j]
            if scale >= 0:
                F[rows + i, scale + j] = A[i, j] * y[j]
        if mis >= 0:
            for c in range(6):
                r, col = _MIS_ROWS[c], _MIS_COLS[c]
                F[rows + i, mis + c] = A[i, r] * y[col]


@numba.njit(cache=True)
def _skew(u):
    """``[u x]`` (3, 3)."""
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2], out[1, 2] = -u[2], u[1], -u[0]
    out[1, 0], out[2, 0], out[2, 1] = u[2], -u[1], u[0]
    return out


@numba.njit(cache=True)
def _taylor(F, G, Qc, dt_s, tol, max_order, scale):
    """:func:`taylor_steps` with one step length ``dt_s`` [s] for the whole stack."""
    return taylor_steps(F, G, Qc, np.full(F.shape[0], dt_s), tol, max_order, scale)


@numba.njit(cache=True)
def taylor_steps(F, G, Qc, dts, tol, max_order, scale):
    """Taylor series of ``Phi`` and ``Qd`` for each of the ``k`` steps ``(k, n, n)`` of lengths ``dts`` (k,) [s], to convergence.

    Each series stops at the first order that changes no entry by more than ``tol``: of
    ``|Phi_ij| + scale_i / scale_j`` for ``Phi`` (``scale`` all zero: of ``|Phi_ij|``), of
    ``sqrt(Qd_ii Qd_jj)`` for ``Qd``. Both use the structure of ``F``:

    * a state whose row of ``F`` holds its diagonal entry alone (a constant, random-walk or
      Gauss-Markov sensor state) has the row ``exp(F_ii dt)`` of ``Phi``; the other rows
      ``d`` are the series ``T_j = T_{j-1} (F dt) / j`` of those rows, ``T_0 = I_d``;
    * ``Qd`` is zero outside the states that the noise ``G Qc G^T`` reaches through ``F``
      (the constant states are not among them), and its series runs on those states;
    * each product runs over the non-zero entries of ``F`` only, the work arrays are
      allocated once for the stack, and ``Qd`` is built symmetric.

    Returns ``Phi``, ``Qd`` and per step whether both series stopped within ``max_order`` terms.
    """
    k, n, m = F.shape[0], F.shape[1], G.shape[2]
    floor = np.zeros((n, n))
    for a in range(n):
        for b in range(n):
            if scale[b] > 0:
                floor[a, b] = scale[a] / scale[b]
    Phi = np.zeros_like(F)
    Qd = np.zeros_like(F)
    done = np.zeros(k, dtype=np.bool_)
    rows = np.empty(n * n, dtype=np.int64)  # non-zero entries of F dt
    cols = np.empty(n * n, dtype=np.int64)
    vals = np.empty(n * n)
    dyn = np.empty(n, dtype=np.int64)  # rows with an off-diagonal entry, and each state's place among them
    dyn_at = np.empty(n, dtype=np.int64)
    reach = np.empty(n, dtype=np.int64)  # states the noise reaches, and each state's place among them
    reach_at = np.empty(n, dtype=np.int64)
    term_phi = np.empty((n, n))
    work_phi = np.empty((n, n))
    term_q = np.empty((n, n))
    work_q = np.empty((n, n))
    qd = np.empty((n, n))
    noisy = np.empty(m, dtype=np.bool_)  # noise inputs with a non-zero density, and the non-zero entries of Qc dt
    q_rows = np.empty(m * m, dtype=np.int64)
    q_cols = np.empty(m * m, dtype=np.int64)
    q_vals = np.empty(m * m)
    g_rows = np.empty((m, n), dtype=np.int64)  # the non-zero entries of G, by column
    g_nnz = np.empty(m, dtype=np.int64)
    for s in range(k):
        nnz = nd = 0
        for a in range(n):
            dyn_at[a] = -1
            for b in range(n):
                if F[s, a, b] != 0.0:
                    rows[nnz], cols[nnz], vals[nnz] = a, b, F[s, a, b] * dts[s]
                    nnz += 1
                    if b != a and dyn_at[a] < 0:
                        dyn_at[a] = nd
                        dyn[nd] = a
                        nd += 1
        phi = Phi[s]
        for a in range(n):
            if dyn_at[a] < 0:
                phi[a, a] = math.exp(F[s, a, a] * dts[s])
        # the noise's reach: rows of G Qc G^T, then the states F leads them to
        nq = 0
        for e in range(m):
            noisy[e] = False
            for c in range(m):
                if Qc[s, e, c] != 0.0:
                    q_rows[nq], q_cols[nq], q_vals[nq] = e, c, Qc[s, e, c] * dts[s]
                    nq += 1
                    noisy[e] = noisy[c] = True
        nz = 0
        for a in range(n):
            reach_at[a] = -1
        for e in range(m):
            g_nnz[e] = 0
            for a in range(n):
                if G[s, a, e] != 0.0:
                    g_rows[e, g_nnz[e]] = a
                    g_nnz[e] += 1
                    if noisy[e] and reach_at[a] < 0:
                        reach_at[a] = nz
                        reach[nz] = a
                        nz += 1
        grown = True
        while grown:
            grown = False
            for q in range(nnz):
                if reach_at[cols[q]] >= 0 and reach_at[rows[q]] < 0:
                    reach_at[rows[q]] = nz
                    reach[nz] = rows[q]
                    nz += 1
                    grown = True
        # Phi: the rows d
        for i in range(nd):  # term_phi, work_phi: transposed (n, nd), the products' inner loops contiguous
            for b in range(n):
                term_phi[b, i] = 0.0
                phi[dyn[i], b] = 0.0
            term_phi[dyn[i], i] = 1.0
            phi[dyn[i], dyn[i]] = 1.0
        # Qd on the reached states (compact indices): M_1 = G Qc G^T dt
        for i in range(nz):
            for j in range(nz):
                term_q[i, j] = 0.0
        for q in range(nq):  # over the non-zero entries of Qc and G
            e, c, v = q_rows[q], q_cols[q], q_vals[q]
            for u in range(g_nnz[e]):
                a = g_rows[e, u]
                ga = G[s, a, e] * v
                for w in range(g_nnz[c]):
                    b = g_rows[c, w]
                    term_q[reach_at[a], reach_at[b]] += ga * G[s, b, c]
        for i in range(nz):
            for j in range(i, nz):
                t = 0.5 * (term_q[i, j] + term_q[j, i])
                term_q[i, j] = term_q[j, i] = t
                qd[i, j] = qd[j, i] = t
        phi_done = nd == 0
        q_done = nz == 0
        for j in range(1, max_order + 1):
            if not phi_done:
                for b in range(n):
                    for i in range(nd):
                        work_phi[b, i] = 0.0
                for q in range(nnz):  # T A: column cols[q] gains column rows[q] of T times the entry
                    r, c, v = rows[q], cols[q], vals[q]
                    for i in range(nd):
                        work_phi[c, i] += term_phi[r, i] * v
                phi_done = True
                for i in range(nd):
                    a = dyn[i]
                    for b in range(n):
                        t = work_phi[b, i] / j
                        term_phi[b, i] = t
                        phi[a, b] += t
                        if phi_done and abs(t) > tol * (abs(phi[a, b]) + floor[a, b]):
                            phi_done = False
            if not q_done:
                for i in range(nz):
                    for b in range(nz):
                        work_q[i, b] = 0.0
                for q in range(nnz):  # A M over the reached states
                    ri, ci = reach_at[rows[q]], reach_at[cols[q]]
                    if ri >= 0 and ci >= 0:
                        v = vals[q]
                        for b in range(nz):
                            work_q[ri, b] += v * term_q[ci, b]
                for i in range(nz):
                    for b in range(i, nz):
                        t = (work_q[i, b] + work_q[b, i]) / (j + 1)
                        term_q[i, b] = term_q[b, i] = t
                        qd[i, b] += t
                        qd[b, i] = qd[i, b]
                q_done = True
                for i in range(nz):
                    for b in range(i, nz):
                        if term_q[i, b] ** 2 > tol**2 * abs(qd[i, i] * qd[b, b]):
                            q_done = False
                            break
                    if not q_done:
                        break
            if phi_done and q_done:
                done[s] = True
                break
        for i in range(nz):
            for j in range(nz):
                Qd[s, reach[i], reach[j]] = qd[i, j]
    return Phi, Qd, done


def continuous_model(layout, v_e, C_eb, f_b, omega_ib_b, Gamma_e, params, C_em=None):
    """One-shot :meth:`ErrorModel.continuous` (build an :class:`ErrorModel` to evaluate it often).

    Returns
    -------
    F, G, Qc : ndarray
    """
    return ErrorModel(layout, params).continuous(v_e, C_eb, f_b, omega_ib_b, Gamma_e, C_em)


TAYLOR_MAX_ORDER = 30
"""Most terms of the Taylor series before :func:`discretize` falls back on Van Loan."""


def discretize(F, G, Qc, dt_s: float, method: Literal["van-loan", "taylor"] = "van-loan", tol: float = 1e-7, scale=None):
    """Transition matrix and process-noise covariance of one step ``dt_s``.

    ``Phi = exp(F dt)`` and ``Qd = integral_0^dt exp(F s) G Qc G^T exp(F s)^T ds``
    for ``F`` held constant over the step. Leading (time) axes broadcast.

    Parameters
    ----------
    F : (..., n, n) array_like
    G : (..., n, m) array_like
    Qc : (..., m, m) array_like
    dt_s : float
        Step [s], > 0.
    method : {"van-loan", "taylor"}
        ``"van-loan"``: exact, ``scipy.linalg.expm`` of the ``2n x 2n`` block matrix
        ``[[-F, Q], [0, F^T]] dt`` with ``Q = G Qc G^T``: ``Phi = B22^T``,
        ``Qd = Phi B12`` (about 200 us for ``n = 33`` here, single-threaded BLAS).
        ``"taylor"``: ``Phi = sum_k (F dt)^k / k!`` and ``Qd = sum_k dt^k/k! M_k`` with
        ``M_1 = Q``, ``M_{k+1} = F M_k + M_k F^T`` (the Taylor series of the Lyapunov
        solution, one product with the non-zero entries of ``F`` a term each), each summed until a term changes no
        entry by more than ``tol``: for ``Qd`` relative to ``sqrt(Qd_ii Qd_jj)``, for
        ``Phi`` relative to ``|Phi_ij| + scale_i / scale_j`` (the entry, or the response of
        state ``i`` in its typical size to a typical error of state ``j``; without
        ``scale`` the entry alone, which takes more terms for the entries that long
        chains of small loop terms open). The navigation part of ``F`` is nearly
        nilpotent (sensor -> psi -> dv -> dr, longer through a body-fixed gradiometer's
        gravity), so the series stops once the longest chain that matters is in and the
        loop terms (``Gamma - Omega^2``, Coriolis, ``1/tau``) have decayed (at 1 s a fixed third order leaves out the ``dt^5``
        chain gyro noise -> psi -> dv -> dr, 5 % of the position's ``Qd``). A step whose
        series has not converged after :data:`TAYLOR_MAX_ORDER` terms (``dt / tau`` of a
        few, or more) is discretised by Van Loan instead. At the default ``tol`` and a
        0.1 s step of a navigation-grade model that is three to five terms, within 1e-14 of
        Van Loan. Compiled; a stack of steps costs one call.
    tol : float
        Convergence tolerance of ``"taylor"``, in (0, 1).
    scale : (n,) array_like, optional
        Typical size of each state (e.g. its initial sigma) [state units], >= 0, for the
        ``"taylor"`` convergence test of ``Phi``.

    Returns
    -------
    Phi : (..., n, n) ndarray
    Qd : (..., n, n) ndarray
        Symmetrised.

    Raises
    ------
    ConfigError
        Bad ``dt_s``, ``method`` or ``tol``.
    """
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise field_error("discretize.dt_s", "a finite step > 0 [s]", dt_s)
    F, G, Qc = (np.asarray(a, dtype=float) for a in (F, G, Qc))
    n, m = G.shape[-2:]
    if F.shape[-2:] != (n, n) or Qc.shape[-2:] != (m, m):
        raise DataError(f"discretize: expected F (..., n, n), G (..., n, m), Qc (..., m, m), got {F.shape}, {G.shape}, {Qc.shape}")
    batch = np.broadcast_shapes(F.shape[:-2], G.shape[:-2], Qc.shape[:-2])
    if method == "van-loan":
        return _van_loan(F, G, Qc, dt_s)
    if method == "taylor":
        if not (np.isfinite(tol) and 0 < tol < 1):
            raise field_error("discretize.tol", "a tolerance in (0, 1)", tol)
        sc = np.zeros(n) if scale is None else np.asarray(scale, dtype=float)
        if sc.shape != (n,) or not np.isfinite(sc).all() or (sc < 0).any():
            raise field_error("discretize.scale", f"({n},) finite values >= 0", getattr(scale, "shape", scale))
        k = math.prod(batch)
        F, G, Qc = (_flat(a, batch, k) for a in (F, G, Qc))
        Phi, Qd, done = _taylor(F, G, Qc, float(dt_s), float(tol), TAYLOR_MAX_ORDER, sc)
        van_loan_where(F, G, Qc, np.full(k, float(dt_s)), done, Phi, Qd)
        return Phi.reshape(batch + (n, n)), Qd.reshape(batch + (n, n))
    raise field_error("discretize.method", "'van-loan' or 'taylor'", method)


def van_loan_where(F, G, Qc, dts, done, Phi, Qd) -> None:
    """Van Loan, in place, on the steps of a Taylor stack whose series did not converge (``done`` false).

    ``F, G, Qc`` (k, ...) and ``dts`` (k,) [s] as given to :func:`taylor_steps`, ``Phi, Qd``
    (k, n, n) its output.
    """
    if done.all():
        return
    slow = np.flatnonzero(~done)
    for dt in np.unique(dts[slow]):
        sel = slow[dts[slow] == dt]
        Phi[sel], Qd[sel] = _van_loan(F[sel], G[sel], Qc[sel], float(dt))


def _van_loan(F, G, Qc, dt_s):
    """Exact ``Phi`` and ``Qd`` by the matrix exponential of the ``2n x 2n`` block matrix (leading axes broadcast)."""
    n = F.shape[-1]
    batch = np.broadcast_shapes(F.shape[:-2], G.shape[:-2], Qc.shape[:-2])
    Q = G @ Qc @ np.swapaxes(G, -1, -2)
    A = np.zeros(batch + (2 * n, 2 * n))
    A[..., :n, :n] = -F * dt_s
    A[..., :n, n:] = Q * dt_s
    A[..., n:, n:] = np.swapaxes(F, -1, -2) * dt_s
    B = scipy.linalg.expm(A)
    Phi = np.swapaxes(B[..., n:, n:], -1, -2)
    Qd = Phi @ B[..., :n, n:]
    return Phi, 0.5 * (Qd + np.swapaxes(Qd, -1, -2))


def _flat(a: np.ndarray, batch: tuple[int, ...], k: int, core: int = 2) -> np.ndarray:
    """``a`` broadcast to ``batch + core shape`` and reshaped to ``(k, *core shape)``, C-contiguous."""
    shape = batch + a.shape[a.ndim - core :]
    if a.shape != shape:
        a = np.broadcast_to(a, shape)
    return np.ascontiguousarray(a).reshape((k,) + shape[len(batch) :])

