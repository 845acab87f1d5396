r"""Strapdown IMU error model: ideal samples in, corrupted samples and their realised errors out.

The model is the report's section 7.1 (Grafarend 1979) written for a strapdown triad, plus
the stochastic bias terms of current practice (IEEE Std 952 / 1293).

### Report equations

Accelerometer non-orthogonality, eq. (7.1.4): the quasi-orthogonal accelerometer frame a is
linked to the (actual) platform frame by six small, unequal angles

$$
C_a^{p} = \begin{bmatrix} 1 & -\varepsilon_{XZ} & \varepsilon_{XY} \\
\varepsilon_{YZ} & 1 & -\varepsilon_{YX} \\ -\varepsilon_{ZY} & \varepsilon_{ZX} & 1
\end{bmatrix} = I + N_a .
$$

Initial (mounting) misalignment, eq. (7.1.6): ``R = I + [m×]`` with ``m = (m_X, m_Y, m_Z)``.
Gyro non-orthogonality, eq. (7.1.8), and scale factor, eq. (7.1.9):

$$
N_g = \begin{bmatrix} 0 & -\phi_{YZ} & \phi_{ZY} \\ \phi_{XZ} & 0 & -\phi_{ZX} \\
-\phi_{XY} & \phi_{YX} & 0 \end{bmatrix}, \qquad U = \operatorname{diag}(U_X, U_Y, U_Z),
$$

whose effect on a commanded rate ω is the error rate ``(U + N_g) ω`` of eq. (7.1.10)-(7.1.11).
The accelerometer error model, eq. (7.1.13), is the affine map
``A^a = (I + diag(a)) A^in + b + u``, and eq. (7.1.12)/(7.3.2)-(7.3.3) combine it, to first
order, with the misalignment and non-orthogonality matrices.

### Implemented model

For each sample k, with ``C_cb = exp([m×])`` the exact rotation whose first-order form is
eq. (7.1.6) (body b to IMU case c, shared by both triads):

$$
\tilde f_b[k] = M_a f_b[k] + b_a[k] + w_a[k], \qquad M_a = (I + S_a + N_a)\, C_{cb}
$$

$$
\tilde\omega_{ib,b}[k] = M_g \omega_{ib,b}[k] + b_g[k] + w_g[k], \qquad M_g = (I + S_g + N_g)\, C_{cb}
$$

$$
b[k] = b_0 + b_{GM}[k] + b_{RW}[k]
$$

followed by quantisation with remainder carry (``processes.quantize``). As in the report's
eq. (7.3.2)-(7.3.3), the sensing (true-to-output) map carries the matrices of eq. (7.1.4),
(7.1.6) and (7.1.8) with their printed signs; the angles are zero-mean draws, so the sign
convention only fixes the meaning of each angle. The platform drift of eq. (7.1.10)-(7.1.11),
the time integral of the gyro errors, is not a sensor output: it arises in the strapdown
mechanisation that integrates ``omega_ib_b``. Symbols and keys of
``aidnav.io.schema_imu.ImuConfig`` (each error drawn from a zero-mean normal law of the
configured 1-sigma, constants once per run):

* ``S = diag(a_i)`` / ``U``: ``accel_scale_factor_ppm`` / ``gyro_scale_factor_ppm``
* ``N_a`` (``ε_ij``) / ``N_g`` (``φ_ij``): ``accel_nonorthogonality_arcsec`` /
    ``gyro_nonorthogonality_arcsec``
* ``m_i`` (both triads): ``mounting_misalignment_arcsec``
* ``b_0`` (turn-on): ``accel_bias_ug`` / ``gyro_bias_deg_per_h``
* ``b_GM`` (σ, τ): ``accel_bias_instability_ug``, ``accel_bias_instability_tau_s`` /
    ``gyro_bias_instability_deg_per_h``, ``gyro_bias_instability_tau_s``
* ``b_RW`` (density): ``accel_bias_random_walk_ug_per_sqrt_h`` / ``gyro_rrw_deg_per_h_per_sqrt_h``
* ``w`` = the report's ``u_i`` (density): ``accel_vrw_ug_per_sqrt_hz`` / ``gyro_arw_deg_per_sqrt_h``
* output LSB: ``accel_quantization_mps2`` / ``gyro_quantization_radps``

``b_GM`` is the stationary first-order Gauss-Markov process, ``b_RW`` a random walk starting
at 0, ``w`` white noise averaged over the sample interval (standard deviation
``density / sqrt(dt)``); see ``aidnav.sensors.processes``. The samples are instantaneous
rates (not increments), so the white noise is the band-limited rate noise of an IMU whose
output is the increment divided by ``dt``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from aidnav import units
from aidnav.errors import DataError
from aidnav.records import FrozenArrays, ImuSamples
from aidnav.sensors.processes import gauss_markov, quantize, random_walk, white_noise

if TYPE_CHECKING:  # annotations only: the spec reads the section's fields
    from aidnav.io.schema_imu import ImuConfig


def _readonly(value, n: int) -> np.ndarray:
    a = np.array(np.broadcast_to(np.asarray(value, dtype=float), (n,)), dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class TriadSpec:
    """1-sigma error figures of one sensor triad in SI; ``u`` is m/s² (accelerometer) or rad/s (gyro).

    Attributes
    ----------
    bias : (3,) turn-on bias sigma [u]
    bias_instability : (3,) Gauss-Markov bias sigma [u]
    bias_instability_tau_s : (3,) Gauss-Markov correlation time [s]
    bias_random_walk : (3,) bias random-walk density [u/sqrt(s)]
    white_noise : (3,) white-noise density (VRW [m/s/sqrt(s)], ARW [rad/sqrt(s)]) [u*sqrt(s)]
    scale_factor : (3,) scale-factor sigma [-]
    nonorthogonality_rad : (6,) non-orthogonality angle sigmas, order of ``ImuConfig`` [rad]
    quantization : (3,) output LSB, 0 = off [u]
    """

    bias: np.ndarray
    bias_instability: np.ndarray
    bias_instability_tau_s: np.ndarray
    bias_random_walk: np.ndarray
    white_noise: np.ndarray
    scale_factor: np.ndarray
    nonorthogonality_rad: np.ndarray
    quantization: np.ndarray

    def __post_init__(self):
        for name in self.__dataclass_fields__:
            object.__setattr__(self, name, _readonly(getattr(self, name), 6 if name == "nonorthogonality_rad" else 3))


@dataclass(frozen=True, eq=False)
class ImuSpec:
    """SI error figures of a strapdown IMU, built once from its ``[sensors.imu]`` section (:meth:`from_config`).

    Attributes
    ----------
    rate_hz : sample rate [Hz]
    accel : accelerometer triad, units m/s²
    gyro : gyro triad, units rad/s
    mounting_misalignment_rad : (3,) sigma of the case-to-body misalignment ``m`` [rad]
    """

    rate_hz: float
    accel: TriadSpec
    gyro: TriadSpec
    mounting_misalignment_rad: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "mounting_misalignment_rad", _readonly(self.mounting_misalignment_rad, 3))

    @property
    def dt_s(self) -> float:
        """Sample interval [s]."""
        return 1.0 / self.rate_hz

    @classmethod
    def from_config(cls, config: ImuConfig) -> ImuSpec:
        """The SI spec of a ``[sensors.imu]`` section (datasheet units); read it as ``config.spec``."""
        c = config
        accel = TriadSpec(
            bias=np.asarray(c.accel_bias_ug) * units.MICRO_G,
            bias_instability=np.asarray(c.accel_bias_instability_ug) * units.MICRO_G,
            bias_instability_tau_s=c.accel_bias_instability_tau_s,
            bias_random_walk=np.asarray(c.accel_bias_random_walk_ug_per_sqrt_h) * (units.MICRO_G / math.sqrt(units.HOUR)),
            white_noise=np.asarray(c.accel_vrw_ug_per_sqrt_hz) * units.MICRO_G_PER_SQRT_HZ,
            scale_factor=np.asarray(c.accel_scale_factor_ppm) * units.PPM,
            nonorthogonality_rad=np.asarray(c.accel_nonorthogonality_arcsec) * units.ARCSEC,
            quantization=c.accel_quantization_mps2,
        )
        gyro = TriadSpec(
            bias=np.asarray(c.gyro_bias_deg_per_h) * units.DEG_PER_H,
            bias_instability=np.asarray(c.gyro_bias_instability_deg_per_h) * units.DEG_PER_H,
            bias_instability_tau_s=c.gyro_bias_instability_tau_s,
            bias_random_walk=np.asarray(c.gyro_rrw_deg_per_h_per_sqrt_h) * units.DEG_PER_H_PER_SQRT_H,
            white_noise=np.asarray(c.gyro_arw_deg_per_sqrt_h) * units.DEG_PER_SQRT_H,
            scale_factor=np.asarray(c.gyro_scale_factor_ppm) * units.PPM,
            nonorthogonality_rad=np.asarray(c.gyro_nonorthogonality_arcsec) * units.ARCSEC,
            quantization=c.gyro_quantization_radps,
        )
        return cls(
            rate_hz=c.rate_hz,
            accel=accel,
            gyro=gyro,
            mounting_misalignment_rad=np.asarray(c.mounting_misalignment_arcsec) * units.ARCSEC,
        )


def nonorthogonality_matrix(angles_rad) -> np.ndarray:
    """Off-diagonal matrix ``N`` of eq. (7.1.4) / (7.1.8) from its six angles [rad].

    ``angles_rad = (a0..a5)`` fill the entries (1,2), (1,3), (2,1), (2,3), (3,1), (3,2) with the
    signs of the report, ``[[0, -a0, a1], [a2, 0, -a3], [-a4, a5, 0]]``: for the accelerometer
    ``(ε_XZ, ε_XY, ε_YZ, ε_YX, ε_ZY, ε_ZX)``, for the gyro ``(φ_YZ, φ_ZY, φ_XZ, φ_ZX, φ_XY, φ_YX)``.
    """
    a0, a1, a2, a3, a4, a5 = np.asarray(angles_rad, dtype=float)
    return np.array([[0.0, -a0, a1], [a2, 0.0, -a3], [-a4, a5, 0.0]])


@dataclass(frozen=True, eq=False)
class TriadErrors(FrozenArrays):
    """Realised errors of one triad in one run; ``u`` is m/s² or rad/s.

    Attributes
    ----------
    bias : (n, 3) total bias ``b_0 + b_GM[k] + b_RW[k]`` at each sample [u]
    turn_on_bias : (3,) constant part ``b_0`` [u]
    scale_factor : (3,) diagonal of ``S`` [-]
    nonorthogonality_rad : (6,) the six angles of ``N`` [rad]
    M : (3, 3) the linear map ``(I + S + N) C_cb`` applied to the true vector [-]
    """

    bias: np.ndarray
    turn_on_bias: np.ndarray
    scale_factor: np.ndarray
    nonorthogonality_rad: np.ndarray
    M: np.ndarray


@dataclass(frozen=True, eq=False)
class ImuErrors:
    """Realised IMU errors of one run, for tests and consistency (NEES) checks.

    Attributes
    ----------
    t_s : (n,) sample times [s]
    accel : accelerometer errors [m/s²]
    gyro : gyro errors [rad/s]
    mounting_misalignment_rad : (3,) realised ``m`` [rad]
    C_cb : (3, 3) body-to-case rotation ``exp([m×])``
    """

    t_s: np.ndarray
    accel: TriadErrors
    gyro: TriadErrors
    mounting_misalignment_rad: np.ndarray
    C_cb: np.ndarray


def _skipped(rng: np.random.Generator, n: int) -> np.random.Generator:
    """A copy of ``rng`` at its present state; ``rng`` itself is moved on by ``n`` standard normals
    (drawn and dropped in blocks, so that memory does not grow with ``n``)."""
    here = copy.deepcopy(rng)
    for a in range(0, n, _SKIP_BLOCK):
        rng.standard_normal(min(_SKIP_BLOCK, n - a))
    return here


_SKIP_BLOCK = 1 << 20


class _TriadStream:
    """One triad's error model applied chunk by chunk; the draw order is fixed (part of the seed contract).

    The constants ``b_0``, ``S``, ``N`` are drawn at once; then, for ``n`` samples, the
    Gauss-Markov bias, the random-walk bias and the white noise each take their ``3 n``
    standard normals from the stream in that order. Each process draws from a copy of the
    generator set at its place in the stream, so chunks taken one after the other give the
    record drawn whole bit for bit; the processes carry their last values (and the quantiser
    its remainder) from chunk to chunk.
    """

    def __init__(self, rng: np.random.Generator, p: TriadSpec, C_cb: np.ndarray, dt_s: float, n: int):
        self.p, self.dt_s = p, dt_s
        b0 = rng.standard_normal(3) * p.bias
        s = rng.standard_normal(3) * p.scale_factor
        eps = rng.standard_normal(6) * p.nonorthogonality_rad
        self.M = (np.eye(3) + np.diag(s) + nonorthogonality_matrix(eps)) @ C_cb
        self.rng_gm, self.rng_rw, self.rng_w = (_skipped(rng, 3 * n) for _ in range(3))
        self.gm = self.rw = None
        self.carry = np.zeros(3)
        self.bias = np.empty((n, 3))
        self.k = 0
        self.constants = dict(turn_on_bias=b0, scale_factor=s, nonorthogonality_rad=eps)

    def corrupt(self, x_b: np.ndarray) -> np.ndarray:
        """The next ``len(x_b)`` corrupted samples of the true vectors ``x_b`` (m, 3)."""
        p, m = self.p, x_b.shape[0]
        gm = gauss_markov(self.rng_gm, m, p.bias_instability, p.bias_instability_tau_s, self.dt_s, x_prev=self.gm)
        rw = random_walk(self.rng_rw, m, p.bias_random_walk, self.dt_s, x_prev=self.rw)
        if m:
            self.gm, self.rw = gm[-1], rw[-1]
        bias = self.constants["turn_on_bias"] + gm + rw
        noise = white_noise(self.rng_w, m, p.white_noise, self.dt_s)
        self.bias[self.k : self.k + m] = bias
        self.k += m
        return quantize(x_b @ self.M.T + bias + noise, p.quantization, self.carry)

    def errors(self) -> TriadErrors:
        """The realised errors (after the last chunk); the stream lets go of its bias series
        (the errors hold a read-only copy), so that a long record is not held twice."""
        bias, self.bias = self.bias, None
        return TriadErrors(bias=bias, M=self.M, **self.constants)


class ImuErrorStream:
    """The IMU error model over a record of ``n`` samples, applied chunk by chunk.

    :func:`corrupt_imu` is one chunk of the whole record; a long run feeds the ideal
    samples in chunks (:meth:`corrupt`) and gets the same numbers bit for bit.

    Parameters
    ----------
    params : ImuSpec
    rng : numpy.random.Generator
        The IMU stage's generator (its draws: the mounting misalignment, then each triad's,
        :class:`_TriadStream`).
    n : int
        Samples of the whole record.
    """

    def __init__(self, params: ImuSpec, rng: np.random.Generator, n: int):
        self.m = rng.standard_normal(3) * params.mounting_misalignment_rad
        self.C_cb = Rotation.from_rotvec(self.m).as_matrix()
        self.accel = _TriadStream(rng, params.accel, self.C_cb, params.dt_s, n)
        self.gyro = _TriadStream(rng, params.gyro, self.C_cb, params.dt_s, n)

    def corrupt(self, f_b: np.ndarray, omega_ib_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Corrupted specific force and rate of the next chunk of ideal samples (m, 3) each."""
        return self.accel.corrupt(f_b), self.gyro.corrupt(omega_ib_b)

    def errors(self, t_s: np.ndarray) -> ImuErrors:
        """The realised errors of the record (after its last chunk)."""
        for a in (self.C_cb, self.m):
            a.setflags(write=False)
        accel = self.accel.errors()
        gyro = self.gyro.errors()
        return ImuErrors(t_s=t_s, accel=accel, gyro=gyro, mounting_misalignment_rad=self.m, C_cb=self.C_cb)


def check_imu_rate(t_s: np.ndarray, params: ImuSpec) -> None:
    """Raise :class:`DataError` unless the sample times are uniform at ``params.rate_hz``."""
    if len(t_s) >= 2:
        dt = np.diff(t_s)
        k = int(np.argmax(np.abs(dt - params.dt_s)))
        if abs(dt[k] - params.dt_s) > 1e-6 * params.dt_s:
            raise DataError(
                f"ImuSamples.t_s: expected a uniform step of 1/rate_hz = {params.dt_s!r} s, "
                f"got t[{k + 1}] - t[{k}] = {float(dt[k])!r} s"
            )


def corrupt_imu(ideal: ImuSamples, params: ImuSpec, rng: np.random.Generator) -> tuple[ImuSamples, ImuErrors]:
    """Apply the IMU error model to ideal samples.

    Parameters
    ----------
    ideal : ImuSamples
        Error-free specific force ``f_b`` [m/s²] and rate ``omega_ib_b`` [rad/s], body axes,
        sampled uniformly at ``params.rate_hz``.
    params : ImuSpec
        SI error figures (``ImuConfig.spec``).
    rng : numpy.random.Generator
        The only source of randomness; the same generator state gives the same output bit
        for bit.

    Returns
    -------
    samples : ImuSamples
        Corrupted samples at the same instants.
    errors : ImuErrors
        The realised error states.

    Raises
    ------
    DataError
        The sample times are not uniform at ``params.rate_hz``.
    """
    t = ideal.t_s
    check_imu_rate(t, params)
    stream = ImuErrorStream(params, rng, len(t))
    f_b, omega_ib_b = stream.corrupt(ideal.f_b, ideal.omega_ib_b)
    return ImuSamples(t_s=t, f_b=f_b, omega_ib_b=omega_ib_b), stream.errors(t)
