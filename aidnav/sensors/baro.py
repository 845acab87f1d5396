"""Barometric altimeter: error model and the ISA pressure-height relation.

### Error model

``h_baro(t) = (1 + s) h(t) + b_0 + b(t) + w(t)``

``h`` true height (what ``aidnav.records.BaroSamples`` carries from the truth), ``s``
scale factor (``scale_factor_ppm``), ``b_0`` constant bias (``bias_m``), ``b`` first-order
Gauss-Markov bias of standard deviation ``bias_sigma_m`` and correlation time ``bias_tau_s``
(weather and the unknown reference pressure: about 2 m, 1 h), stationary from the first
sample, ``w`` white noise of standard deviation ``noise_m`` per sample (about 0.1 m).

### ISA troposphere (ICAO standard atmosphere, 0-11 km geopotential height)

``T(h) = T0 - L h``, ``p(h) = p0 (1 - L h / T0) ** (g0 M / (R L))``, inverted
``h(p) = (T0 / L) (1 - (p / p0) ** (R L / (g0 M)))``, with ``L = 0.0065 K/m``,
``g0 = 9.80665 m/s^2``, ``M = 0.0289644 kg/mol``, ``R = 8.31432 J/(mol K)`` (the standard's own constant). ``h`` is the
geopotential height above the level where ``p = p0`` (within 0.2 % of the geometric height
below 11 km). Used only at the boundary, for users with pressure logs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from aidnav import units
from aidnav.errors import DataError
from aidnav.records import BaroSamples, FrozenArrays
from aidnav.sensors.processes import gauss_markov, sample_interval_s, white_noise

if TYPE_CHECKING:  # annotations only: the model reads the section's fields
    from aidnav.io.schema_aiding import BaroConfig

ISA_P0_PA = 101325.0
"""Sea-level standard pressure [Pa]."""
ISA_T0_K = 288.15
"""Sea-level standard temperature [K]."""
ISA_LAPSE_K_PER_M = 0.0065
"""Temperature lapse rate of the troposphere [K/m]."""
ISA_M_KG_PER_MOL = 0.0289644
"""Molar mass of dry air [kg/mol]."""
ISA_R_J_PER_MOL_K = 8.31432
"""Universal gas constant as defined for the ICAO/US-1976 standard atmosphere [J/(mol K)] (not CODATA)."""
ISA_TROPOPAUSE_M = 11000.0
"""Top of the ISA troposphere (geopotential height) [m]."""
_EXPONENT = units.G0 * ISA_M_KG_PER_MOL / (ISA_R_J_PER_MOL_K * ISA_LAPSE_K_PER_M)
"""``g0 M / (R L)`` = 5.255877 [-]."""


@dataclass(frozen=True)
class BaroSpec:
    """The barometer's error model in SI, built once from its ``[sensors.baro]`` section (``BaroConfig.spec``).

    Attributes
    ----------
    rate_hz : sample rate [Hz]
    bias_m : constant bias ``b_0`` [m] (a filter takes its magnitude as the sigma of a constant)
    bias_sigma_m : sigma of the Gauss-Markov bias ``b`` [m]
    bias_tau_s : its correlation time [s]
    noise_m : white noise ``w`` per sample [m]
    scale_factor : scale-factor error ``s`` [-]
    """

    rate_hz: float
    bias_m: float
    bias_sigma_m: float
    bias_tau_s: float
    noise_m: float
    scale_factor: float

    @classmethod
    def from_config(cls, config: BaroConfig) -> BaroSpec:
        """The SI spec of a ``[sensors.baro]`` section; read it as ``config.spec``."""
        c = config
        return cls(float(c.rate_hz), float(c.bias_m), float(c.bias_sigma_m), float(c.bias_tau_s), float(c.noise_m), c.scale_factor_ppm * units.PPM)

    @property
    def bias_prior_sigma_m(self) -> float:
        """Sigma of the whole bias ``b_0 + b`` as one Gauss-Markov state [m]: ``hypot(b_0, sigma)``
        (an estimator that does not split the constant from the Gauss-Markov part)."""
        return math.hypot(self.bias_sigma_m, self.bias_m)


@dataclass(frozen=True, eq=False)
class BaroErrors(FrozenArrays):
    """Realised barometer errors of one run.

    Attributes
    ----------
    t_s : (n,) sample times [s]
    bias_m : (n,) constant plus Gauss-Markov bias [m] (what a baro-bias state estimates)
    white_m : (n,) white noise [m]
    scale_m : (n,) scale-factor error ``s h`` [m]
    """

    t_s: np.ndarray
    bias_m: np.ndarray
    white_m: np.ndarray
    scale_m: np.ndarray


def corrupt_baro(ideal: BaroSamples, params: BaroSpec, rng: np.random.Generator) -> tuple[BaroSamples, BaroErrors]:
    """Measured barometric heights from the true ones (module notes give the model).

    Parameters
    ----------
    ideal : BaroSamples
        True heights at the sample instants [m].
    params : BaroSpec
        Error model (``BaroConfig.spec``); the processes use the interval ``1 / rate_hz``, which must match the
        median interval of ``ideal`` within 1 %.
    rng : numpy.random.Generator
        The stage's generator; draws are white noise (n,) then Gauss-Markov (n,).

    Returns
    -------
    samples : BaroSamples
    errors : BaroErrors
    """
    n = len(ideal)
    dt_s = sample_interval_s(ideal.t_s, params.rate_hz, "BaroSamples")
    white = white_noise(rng, n, params.noise_m * np.sqrt(dt_s), dt_s, shape=())
    bias = params.bias_m + gauss_markov(rng, n, params.bias_sigma_m, params.bias_tau_s, dt_s, shape=())
    scale = params.scale_factor * ideal.h_m
    samples = BaroSamples(t_s=ideal.t_s, h_m=ideal.h_m + scale + bias + white)
    return samples, BaroErrors(ideal.t_s, bias, white, scale)


def _check_reference(p0_pa: float, T0_K: float) -> None:
    for name, v in (("p0_pa", p0_pa), ("T0_K", T0_K)):
        if not np.isfinite(v) or v <= 0.0:
            raise DataError(f"{name}: expected a finite value > 0, got {v!r}")


def height_to_pressure_pa(h_m, p0_pa: float = ISA_P0_PA, T0_K: float = ISA_T0_K) -> np.ndarray:
    """ISA troposphere pressure [Pa] at geopotential height ``h_m`` [m] above the ``p0`` level.

    Raises
    ------
    DataError
        A non-finite height or one outside ``[-0.1 T0/L, 11000]`` m (about -4.4 km to the
        tropopause); the first offender is named.
    """
    _check_reference(p0_pa, T0_K)
    h = np.asarray(h_m, dtype=float)
    bad = ~np.isfinite(h) | (h > ISA_TROPOPAUSE_M) | (h < -0.1 * T0_K / ISA_LAPSE_K_PER_M)
    if bad.any():
        raise DataError(f"h_m: expected finite heights in the ISA troposphere (<= {ISA_TROPOPAUSE_M} m), got {float(h[bad].flat[0])!r}")
    return p0_pa * (1.0 - ISA_LAPSE_K_PER_M * h / T0_K) ** _EXPONENT


def pressure_to_height_m(p_pa, p0_pa: float = ISA_P0_PA, T0_K: float = ISA_T0_K) -> np.ndarray:
    """ISA troposphere geopotential height [m] above the ``p0`` level from static pressure ``p_pa`` [Pa].

    ``h = (T0 / L) (1 - (p / p0) ** (R L / (g0 M)))``; the inverse of :func:`height_to_pressure_pa`.

    Parameters
    ----------
    p_pa : array_like
        Static pressure [Pa].
    p0_pa : float
        Pressure at the reference level (QNH for heights above mean sea level) [Pa].
    T0_K : float
        Temperature at the reference level [K].

    Raises
    ------
    DataError
        A pressure that is non-finite, <= 0, or below the tropopause pressure (the first offender is named).
    """
    _check_reference(p0_pa, T0_K)
    p = np.asarray(p_pa, dtype=float)
    p_top = p0_pa * (1.0 - ISA_LAPSE_K_PER_M * ISA_TROPOPAUSE_M / T0_K) ** _EXPONENT
    bad = ~np.isfinite(p) | (p < p_top * (1.0 - 1e-12))
    if bad.any():
        raise DataError(f"p_pa: expected finite pressures >= {float(p_top)!r} Pa (ISA troposphere), got {float(p[bad].flat[0])!r}")
    return (T0_K / ISA_LAPSE_K_PER_M) * (1.0 - (p / p0_pa) ** (1.0 / _EXPONENT))
