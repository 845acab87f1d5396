"""Gravity-gradiometer error model: the MIT spherical gradiometer of the 1979 report (section 7.2).

The floats, their six outputs and the tensor rebuilt from them are the instrument's geometry
(:mod:`aidnav.gravity.gradiometer_floats`); this module corrupts them.

### Error chain (exact rotations; the report's equations are their first-order form)

1. Unit misalignment ``xi`` (eq. 7.2.19-7.2.22): the measurement-unit frame G is
    misaligned from the instrument frame m of the ideal samples. With the report's small-angle
    matrix ``a = C_mG = I - [xi x]`` (eq. 7.2.21), ``Gamma_m = a Gamma_G a^T`` (eq. 7.2.19),
    so the unit senses ``Gamma_G = a^T Gamma_m a``. Here ``a = exp(-[xi x])``.
2. Float misalignment ``psi`` (eq. 7.2.11): float ``k`` is turned from G by ``psi_k``
    (``psi_1, psi_2, psi_3`` about ``G_X, G_Y, G_Z``): ``Gamma_F = C_GF^T Gamma_G C_GF`` with
    ``C_GF = exp([psi x]) = I + [psi x] + ...``, which gives the report's first-order
    ``G^F_zx = G_zx - G_yx psi_1 + (G_xx - G_zz) psi_2 + G_zy psi_3`` (eq. 7.2.12-7.2.13).
3. Electronic non-orthogonality ``theta`` (eq. 7.2.8-7.2.9): the electronic torques follow
    from the float torques by ``M_E = T^-1 M_F`` with

    ``T = [[1, -theta_YZ, theta_ZY], [theta_XZ, 1, -theta_ZX], [-theta_XY, theta_YX, 1]]``,

    the accelerometer-like matrix of eq. 7.1.4 (solved exactly, not to first order).
4. Per output ``j``: ``y_j = (1 + s_j) y_j^E + b_j + x_j(t) + w_j(t)``, scale factor ``s``
    (error of the float's ``Delta I``), constant bias ``b``, first-order Gauss-Markov bias
    ``x`` (``sigma``, ``tau``), white noise ``w`` of density ``q``: a sample has standard
    deviation ``q sqrt(rate)`` (two-sided PSD ``q**2``, the convention of
    ``aidnav.sensors.processes.white_noise``).

Trace (eq. 7.2.15, written for the sensed tensor of ``aidnav.records.GradiometerSamples``)
:   ``tr G_m = tr Gamma - tr(dOmega/dt + Omega Omega) = -4 pi G rho + 2 |omega_im|^2``.
    A stabilised unit (``Omega_im = 0``) uses ``T = -4 pi G rho`` (``rho`` =
    ``medium_density_kg_per_m3``, 0 in free air). A body-fixed unit uses
    ``T = -4 pi G rho + 2 |omega_im|^2`` with the rate supplied by the caller (e.g. the gyro
    output, so that gyro errors enter the diagonal), or, without it, the exact trace of the
    ideal samples (an error-free rate). The report's ``2 omega^2`` with the Earth rate belongs to
    its Earth-fixed gravity tensor; a stabilised unit does not see it.

Antisymmetric part
:   The floats respond to the symmetric part of ``G_m`` only, so the measured record is the
    symmetric rebuilt tensor: the antisymmetric part ``-dOmega_im/dt`` of a body-fixed unit
    (eq. 4.8) is not sensed (the gravitation tensor, being symmetric, does not need it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from aidnav import units
from aidnav.earth import G_NEWTON
from aidnav.errors import DataError
from aidnav.gravity.gradiometer_floats import closure, float_outputs, tensor_from_float_outputs
from aidnav.records import FrozenArrays, GradiometerSamples
from aidnav.sensors.processes import gauss_markov, sample_interval_s, white_noise

if TYPE_CHECKING:  # annotations only: the model reads the section's fields
    from aidnav.io.schema_aiding import GradiometerConfig


def _si(value, factor: float, shape: tuple[int, ...]) -> np.ndarray:
    a = np.array(np.broadcast_to(np.asarray(value, dtype=float) * factor, shape))
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class GradiometerSpec:
    """The gradiometer's error model in SI, built once from its ``[sensors.gradiometer]`` section
    (``GradiometerConfig.spec``); per float output in the order of
    :data:`aidnav.gravity.gradiometer_floats.OUTPUT_NAMES`.

    Attributes
    ----------
    rate_hz : output rate [Hz]
    mounting : ``"stabilised"`` or ``"body"``
    noise_density : (6,) white-noise density ``q`` [1/s^2 sqrt(s)]
    bias : (6,) constant bias ``b`` [1/s^2]
    gm_sigma : (6,) Gauss-Markov bias sigma [1/s^2]
    gm_tau_s : its correlation time [s]
    scale_factor : (6,) scale-factor error ``s`` [-]
    theta_rad : (3, 6) electronic non-orthogonality of each float (rows XY, YZ, ZX) [rad]
    psi_rad : (3, 3) float misalignment of each float [rad]
    xi_rad : (3,) unit misalignment [rad]
    medium_density_kg_per_m3 : density of the medium in the Laplace condition [kg/m^3]
    """

    rate_hz: float
    mounting: str
    noise_density: np.ndarray
    bias: np.ndarray
    gm_sigma: np.ndarray
    gm_tau_s: float
    scale_factor: np.ndarray
    theta_rad: np.ndarray
    psi_rad: np.ndarray
    xi_rad: np.ndarray
    medium_density_kg_per_m3: float

    @classmethod
    def from_config(cls, config: GradiometerConfig) -> GradiometerSpec:
        """The SI spec of a ``[sensors.gradiometer]`` section; read it as ``config.spec``."""
        c = config
        return cls(
            rate_hz=float(c.rate_hz),
            mounting=c.mounting,
            noise_density=_si(c.noise_E_per_sqrt_hz, units.EOTVOS, (6,)),
            bias=_si(c.bias_E, units.EOTVOS, (6,)),
            gm_sigma=_si(c.gm_sigma_E, units.EOTVOS, (6,)),
            gm_tau_s=float(c.gm_tau_s),
            scale_factor=_si(c.scale_factor_ppm, units.PPM, (6,)),
            theta_rad=_si(c.theta_arcsec, units.ARCSEC, (3, 6)),
            psi_rad=_si(c.psi_arcsec, units.ARCSEC, (3, 3)),
            xi_rad=_si(c.xi_arcsec, units.ARCSEC, (3,)),
            medium_density_kg_per_m3=float(c.medium_density_kg_per_m3),
        )

    @property
    def calibration(self) -> np.ndarray:
        """The calibration errors (36,) in the order of :data:`aidnav.gravity.gradiometer_floats.CALIBRATION_NAMES` [-, rad]."""
        return np.concatenate([self.scale_factor, self.theta_rad.ravel(), self.psi_rad.ravel(), self.xi_rad])


@dataclass(frozen=True, eq=False)
class GradiometerErrors(FrozenArrays):
    """Realised gradiometer errors of one run (for error budgets and filter evaluation).

    Attributes
    ----------
    t_s : (n,) sample times [s]
    y_ideal_per_s2 : (n, 6) error-free float outputs [1/s^2]
    y_per_s2 : (n, 6) measured float outputs [1/s^2]
    bias_per_s2 : (n, 6) constant plus Gauss-Markov bias of each output [1/s^2]
    white_per_s2 : (n, 6) white noise of each output [1/s^2]
    trace_per_s2 : (n,) Laplace trace used to rebuild the tensor [1/s^2]
    closure_per_s2 : (n,) sum of the three measured diagonal differences (0 if error-free) [1/s^2]
    """

    t_s: np.ndarray
    y_ideal_per_s2: np.ndarray
    y_per_s2: np.ndarray
    bias_per_s2: np.ndarray
    white_per_s2: np.ndarray
    trace_per_s2: np.ndarray
    closure_per_s2: np.ndarray



def laplace_trace(ideal: GradiometerSamples, medium_density_kg_per_m3: float = 0.0, omega_im_m=None) -> np.ndarray:
    """Trace the rebuild imposes (eq. 7.2.15 for the sensed tensor), see the module notes.

    Parameters
    ----------
    ideal : GradiometerSamples
        Error-free samples (their trace is used for a body-fixed unit without ``omega_im_m``).
    medium_density_kg_per_m3 : float
        Density ``rho`` of the medium at the sensor [kg/m^3].
    omega_im_m : (n, 3) array_like, optional
        Inertial angular rate of the instrument frame, instrument axes [rad/s] (body mounting only).

    Returns
    -------
    (n,) ndarray [1/s^2]
    """
    rho_term = -4.0 * np.pi * G_NEWTON * medium_density_kg_per_m3
    n = len(ideal)
    if ideal.mounting == "stabilised":
        if omega_im_m is not None:
            raise DataError("omega_im_m: expected None for a stabilised unit (Omega_im = 0), got an array")
        return np.full(n, rho_term)
    if omega_im_m is None:
        return np.trace(ideal.G_m, axis1=1, axis2=2).copy()
    w = np.asarray(omega_im_m, dtype=float)
    if w.shape != (n, 3) or not np.isfinite(w).all():
        raise DataError(f"omega_im_m: expected finite values of shape ({n}, 3), got shape {w.shape}")
    return rho_term + 2.0 * np.einsum("ni,ni->n", w, w)


def corrupt_gradients(
    ideal: GradiometerSamples, params: GradiometerSpec, rng: np.random.Generator, omega_im_m=None
) -> tuple[GradiometerSamples, GradiometerErrors]:
    """Measured gradiometer samples from the ideal ones (module notes give the model).

    Parameters
    ----------
    ideal : GradiometerSamples
        Error-free sensed tensor at the sample instants, mounting and rotations set.
    params : GradiometerSpec
        Error model (``GradiometerConfig.spec``); ``params.mounting`` must equal ``ideal.mounting`` and ``params.rate_hz``
        the sample rate of ``ideal`` (within 1 %); the random processes use ``1 / rate_hz``.
    rng : numpy.random.Generator
        The stage's generator; draws are white noise (n, 6) then Gauss-Markov (n, 6).
    omega_im_m : (n, 3) array_like, optional
        Rate used in the Laplace condition of a body-fixed unit, see :func:`laplace_trace`.

    Returns
    -------
    samples : GradiometerSamples
        Rebuilt symmetric tensor, same times and mounting.
    errors : GradiometerErrors
    """
    if params.mounting != ideal.mounting:
        raise DataError(f"GradiometerSamples.mounting: expected {params.mounting!r} (sensors.gradiometer.mounting), got {ideal.mounting!r}")
    n = len(ideal)
    dt_s = sample_interval_s(ideal.t_s, params.rate_hz, "GradiometerSamples")
    y_ideal = float_outputs(ideal.G_m)
    y_e = float_outputs(ideal.G_m, theta_rad=params.theta_rad, psi_rad=params.psi_rad, xi_rad=params.xi_rad)
    white = white_noise(rng, n, params.noise_density, dt_s, shape=(6,))
    gm = gauss_markov(rng, n, params.gm_sigma, params.gm_tau_s, dt_s, shape=(6,))
    bias = params.bias + gm
    y = (1.0 + params.scale_factor) * y_e + bias + white
    trace = laplace_trace(ideal, params.medium_density_kg_per_m3, omega_im_m)
    samples = GradiometerSamples(
        t_s=ideal.t_s,
        G_m=tensor_from_float_outputs(y, trace),
        mounting=ideal.mounting,
        C_bm=ideal.C_bm,
        C_im=ideal.C_im,
    )
    errors = GradiometerErrors(ideal.t_s, y_ideal, y, bias, white, trace, closure(y))
    return samples, errors


