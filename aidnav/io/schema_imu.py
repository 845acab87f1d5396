"""The ``[sensors.imu]`` section: strapdown IMU error model in datasheet units.

Every error value is a 1-sigma figure of the distribution the simulation draws from
(``aidnav.sensors.imu``), in the datasheet unit named by the key. A value is a scalar (the
same for the three axes) or a per-axis list ``[x, y, z]`` in body axes; the two
non-orthogonality keys take a scalar or a list of six angles (order below). The
conversion to SI happens once, in :meth:`aidnav.sensors.imu.ImuSpec.from_config`
(``ImuConfig.spec``), not here.

Keys and the symbols of the 1979 report (section 7.1)
-----------------------------------------------------
* ``accel_bias_ug``: turn-on bias ``b_i`` (eq. 7.1.13) [µg]
* ``accel_bias_instability_ug``, ``accel_bias_instability_tau_s``: first-order Gauss-Markov
  bias, sigma [µg] and correlation time [s]
* ``accel_bias_random_walk_ug_per_sqrt_h``: bias random walk [µg/√h]
* ``accel_vrw_ug_per_sqrt_hz``: random uncertainty ``u_i`` (eq. 7.1.13), white-noise density
  = velocity random walk [µg/√Hz]
* ``accel_scale_factor_ppm``: scale factor uncertainty ``a_i`` (eq. 7.1.13) [ppm]
* ``accel_nonorthogonality_arcsec``: ``[ε_XZ, ε_XY, ε_YZ, ε_YX, ε_ZY, ε_ZX]`` (eq. 7.1.4) [″]
* ``mounting_misalignment_arcsec``: ``[m_X, m_Y, m_Z]`` (eq. 7.1.6), IMU case to body, both
  triads [″]
* ``accel_quantization_mps2``: output LSB [m/s²], 0 = off
* ``gyro_bias_deg_per_h``: turn-on drift [°/h]
* ``gyro_bias_instability_deg_per_h``, ``gyro_bias_instability_tau_s``: Gauss-Markov drift,
  sigma [°/h] and correlation time [s]
* ``gyro_rrw_deg_per_h_per_sqrt_h``: rate random walk [°/h/√h]
* ``gyro_arw_deg_per_sqrt_h``: angle random walk [°/√h]
* ``gyro_scale_factor_ppm``: scale factor uncertainty ``U_i`` (eq. 7.1.9) [ppm]
* ``gyro_nonorthogonality_arcsec``: ``[φ_YZ, φ_ZY, φ_XZ, φ_ZX, φ_XY, φ_YX]`` (eq. 7.1.8) [″]
* ``gyro_quantization_radps``: output LSB [rad/s], 0 = off

The six angles are listed in the row-major order of the off-diagonal entries
(1,2), (1,3), (2,1), (2,3), (3,1), (3,2) of the report's matrices.

White-noise densities follow IEEE Std 952: the Allan deviation at τ = 1 s equals the
density, and the one-sided power spectral density is ``2 density²``.
"""

from __future__ import annotations

from typing import Union

from pydantic import ConfigDict, Field, field_validator

from aidnav.errors import field_error
from aidnav.io.base import StrictModel
from aidnav.sensors.imu import ImuSpec

Axes = Union[float, tuple[float, float, float]]
"""A scalar (all axes) or ``[x, y, z]``."""
SixAngles = Union[float, tuple[float, float, float, float, float, float]]
"""A scalar (all six angles) or the six angles in the order of the module docstring."""
MAX_ANGLE_ARCSEC = 3600.0
"""Largest accepted small angle [arcsec]: the model is first order in these angles."""

_SIGMA_KEYS = (
    "accel_bias_ug",
    "accel_bias_instability_ug",
    "accel_bias_random_walk_ug_per_sqrt_h",
    "accel_vrw_ug_per_sqrt_hz",
    "accel_scale_factor_ppm",
    "accel_quantization_mps2",
    "gyro_bias_deg_per_h",
    "gyro_bias_instability_deg_per_h",
    "gyro_rrw_deg_per_h_per_sqrt_h",
    "gyro_arw_deg_per_sqrt_h",
    "gyro_scale_factor_ppm",
    "gyro_quantization_radps",
)
_ANGLE_KEYS = ("accel_nonorthogonality_arcsec", "gyro_nonorthogonality_arcsec", "mounting_misalignment_arcsec")
_TAU_KEYS = ("accel_bias_instability_tau_s", "gyro_bias_instability_tau_s")


def _values(v) -> tuple[float, ...]:
    return (v,) if isinstance(v, (int, float)) else tuple(v)


class ImuConfig(StrictModel):
    """Strapdown IMU: sample rate and the 1-sigma error figures of both triads.

    All error keys default to 0 (the ``perfect`` IMU). See the module docstring for the
    meaning of each key and its symbol in the 1979 report.
    """

    model_config = ConfigDict(allow_inf_nan=False)

    preset: str = "perfect"
    rate_hz: float = Field(100.0, gt=0.0, description="sample rate of the IMU [Hz]")

    accel_bias_ug: Axes = 0.0
    accel_bias_instability_ug: Axes = 0.0
    accel_bias_instability_tau_s: Axes = 3600.0
    accel_bias_random_walk_ug_per_sqrt_h: Axes = 0.0
    accel_vrw_ug_per_sqrt_hz: Axes = 0.0
    accel_scale_factor_ppm: Axes = 0.0
    accel_nonorthogonality_arcsec: SixAngles = 0.0
    mounting_misalignment_arcsec: Axes = 0.0
    accel_quantization_mps2: Axes = 0.0

    gyro_bias_deg_per_h: Axes = 0.0
    gyro_bias_instability_deg_per_h: Axes = 0.0
    gyro_bias_instability_tau_s: Axes = 3600.0
    gyro_rrw_deg_per_h_per_sqrt_h: Axes = 0.0
    gyro_arw_deg_per_sqrt_h: Axes = 0.0
    gyro_scale_factor_ppm: Axes = 0.0
    gyro_nonorthogonality_arcsec: SixAngles = 0.0
    gyro_quantization_radps: Axes = 0.0

    @property
    def spec(self) -> ImuSpec:
        """The section in SI (:meth:`aidnav.sensors.imu.ImuSpec.from_config`)."""
        return ImuSpec.from_config(self)

    @field_validator(*_SIGMA_KEYS)
    @classmethod
    def _non_negative(cls, v, info):
        if any(x < 0.0 for x in _values(v)):
            raise field_error(f"sensors.imu.{info.field_name}", "1-sigma values >= 0", v)
        return v

    @field_validator(*_TAU_KEYS)
    @classmethod
    def _positive(cls, v, info):
        if any(x <= 0.0 for x in _values(v)):
            raise field_error(f"sensors.imu.{info.field_name}", "correlation times > 0", v)
        return v

    @field_validator(*_ANGLE_KEYS)
    @classmethod
    def _small_angle(cls, v, info):
        if any(not 0.0 <= x <= MAX_ANGLE_ARCSEC for x in _values(v)):
            raise field_error(f"sensors.imu.{info.field_name}", f"1-sigma angles in [0, {MAX_ANGLE_ARCSEC:g}] arcsec", v)
        return v
