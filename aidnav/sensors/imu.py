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

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from aidnav import units
from aidnav.errors import DataError
from aidnav.io.schema_imu import ImuConfig
from aidnav.records import FrozenArrays, ImuSamples
from aidnav.sensors.processes import gauss_markov, quantize, random_walk, white_noise


def _readonly(value, n: int) -> np.ndarray:
    a = np.array(np.broadcast_to(np.asarray(value, dtype=float), (n,)), dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class TriadParams:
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
class ImuParams:
    """SI error parameters of a strapdown IMU (the output of :func:`imu_params`).

    Attributes
    ----------
    rate_hz : sample rate [Hz]
    accel : accelerometer triad, units m/s²
    gyro : gyro triad, units rad/s
    mounting_misalignment_rad : (3,) sigma of the case-to-body misalignment ``m`` [rad]
    """

    rate_hz: float
    accel: TriadParams
    gyro: TriadParams
    mounting_misalignment_rad: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "mounting_misalignment_rad", _readonly(self.mounting_misalignment_rad, 3))

    @property
    def dt_s(self) -> float:
        """Sample interval [s]."""
        return 1.0 / self.rate_hz


def imu_params(config: ImuConfig) -> ImuParams:
    """Convert the datasheet-unit ``[sensors.imu]`` section to SI parameters."""
    c = config
    accel = TriadParams(
        bias=np.asarray(c.accel_bias_ug) * units.MICRO_G,
        bias_instability=np.asarray(c.accel_bias_instability_ug) * units.MICRO_G,
        bias_instability_tau_s=c.accel_bias_instability_tau_s,
        bias_random_walk=np.asarray(c.accel_bias_random_walk_ug_per_sqrt_h) * (units.MICRO_G / math.sqrt(units.HOUR)),
        white_noise=np.asarray(c.accel_vrw_ug_per_sqrt_hz) * units.MICRO_G_PER_SQRT_HZ,
        scale_factor=np.asarray(c.accel_scale_factor_ppm) * units.PPM,
        nonorthogonality_rad=np.asarray(c.accel_nonorthogonality_arcsec) * units.ARCSEC,
        quantization=c.accel_quantization_mps2,
    )
    gyro = TriadParams(
        bias=np.asarray(c.gyro_bias_deg_per_h) * units.DEG_PER_H,
        bias_instability=np.asarray(c.gyro_bias_instability_deg_per_h) * units.DEG_PER_H,
        bias_instability_tau_s=c.gyro_bias_instability_tau_s,
        bias_random_walk=np.asarray(c.gyro_rrw_deg_per_h_per_sqrt_h) * units.DEG_PER_H_PER_SQRT_H,
        white_noise=np.asarray(c.gyro_arw_deg_per_sqrt_h) * units.DEG_PER_SQRT_H,
        scale_factor=np.asarray(c.gyro_scale_factor_ppm) * units.PPM,
        nonorthogonality_rad=np.asarray(c.gyro_nonorthogonality_arcsec) * units.ARCSEC,
        quantization=c.gyro_quantization_radps,
    )
    return ImuParams(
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


def _triad(rng: np.random.Generator, p: TriadParams, x_b: np.ndarray, C_cb: np.ndarray, dt_s: float):
    """Corrupt one triad; the draw order is fixed (part of the seed contract)."""
    n = x_b.shape[0]
    b0 = rng.standard_normal(3) * p.bias
    s = rng.standard_normal(3) * p.scale_factor
    eps = rng.standard_normal(6) * p.nonorthogonality_rad
    bias = (
        b0
        + gauss_markov(rng, n, p.bias_instability, p.bias_instability_tau_s, dt_s)
        + random_walk(rng, n, p.bias_random_walk, dt_s)
    )
    noise = white_noise(rng, n, p.white_noise, dt_s)
    M = (np.eye(3) + np.diag(s) + nonorthogonality_matrix(eps)) @ C_cb
    out = quantize(x_b @ M.T + bias + noise, p.quantization)
    return out, TriadErrors(bias=bias, turn_on_bias=b0, scale_factor=s, nonorthogonality_rad=eps, M=M)


def corrupt_imu(ideal: ImuSamples, params: ImuParams, rng: np.random.Generator) -> tuple[ImuSamples, ImuErrors]:
    """Apply the IMU error model to ideal samples.

    Parameters
    ----------
    ideal : ImuSamples
        Error-free specific force ``f_b`` [m/s²] and rate ``omega_ib_b`` [rad/s], body axes,
        sampled uniformly at ``params.rate_hz``.
    params : ImuParams
        SI error parameters (:func:`imu_params`).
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
    if len(t) >= 2:
        dt = np.diff(t)
        k = int(np.argmax(np.abs(dt - params.dt_s)))
        if abs(dt[k] - params.dt_s) > 1e-6 * params.dt_s:
            raise DataError(
                f"ImuSamples.t_s: expected a uniform step of 1/rate_hz = {params.dt_s!r} s, "
                f"got t[{k + 1}] - t[{k}] = {float(dt[k])!r} s"
            )
    m = rng.standard_normal(3) * params.mounting_misalignment_rad
    C_cb = Rotation.from_rotvec(m).as_matrix()
    f_b, accel = _triad(rng, params.accel, ideal.f_b, C_cb, params.dt_s)
    omega_ib_b, gyro = _triad(rng, params.gyro, ideal.omega_ib_b, C_cb, params.dt_s)
    C_cb.setflags(write=False)
    m.setflags(write=False)
    errors = ImuErrors(t_s=t, accel=accel, gyro=gyro, mounting_misalignment_rad=m, C_cb=C_cb)
    return ImuSamples(t_s=t, f_b=f_b, omega_ib_b=omega_ib_b), errors
