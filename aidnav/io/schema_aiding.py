"""Sections of the aiding sensors: gradiometer, barometer, position fixes, clock.

Keys carry their unit at the edge (``noise_E_per_sqrt_hz``, ``psi_arcsec``); the sensor
modules convert them once with :mod:`aidnav.units`. Every bound is checked here, so a
validated section is usable: a bad value raises :class:`aidnav.errors.ConfigError`
naming the key, the expected and the actual value.

Sections and their models
-------------------------
``[sensors.gradiometer]`` -> :class:`GradiometerConfig` (:mod:`aidnav.sensors.gradiometer`)
``[sensors.baro]`` -> :class:`BaroConfig` (:mod:`aidnav.sensors.baro`)
``[sensors.fixes]`` -> :class:`FixesConfig` (:mod:`aidnav.sensors.fixes`)
``[sensors.clock]`` -> :class:`ClockConfig` (:mod:`aidnav.sensors.clock`)
``[sensors.odometer]`` -> :class:`OdometerConfig` (:mod:`aidnav.sensors.odometer`)
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from aidnav.errors import ConfigError
from aidnav.io.base import StrictModel, renamed_key
from aidnav.sensors.baro import BaroSpec
from aidnav.sensors.gradiometer import GradiometerSpec

MAX_ANGLE_ARCSEC = 3600.0
"""Largest accepted small angle (1 degree): the error models are small-angle models."""

N_FLOATS = 3
"""Floats of the spherical gradiometer: XY, YZ and ZX (the report's section 7.2)."""
N_OUTPUTS = 6
"""Float outputs used for the tensor: two per float (the report's eq. 7.2.14a,c,d,e,g,h)."""


def _per_channel(name: str, value, n: int, *, signed: bool, max_abs: float | None = None, shown=None) -> tuple[float, ...]:
    """Broadcast a scalar or an ``n``-list to ``n`` finite floats and check its bounds.

    ``shown`` is the value quoted in an error message (default ``value``).
    """
    shown = value if shown is None else shown
    values = [value] * n if isinstance(value, (int, float)) else list(value)
    if len(values) != n or not all(isinstance(v, (int, float)) for v in values):
        raise ConfigError(f"{name}: expected a number or a list of {n} numbers, got {shown!r}")
    out = tuple(float(v) for v in values)
    for v in out:
        if not math.isfinite(v) or (not signed and v < 0.0):
            raise ConfigError(f"{name}: expected finite values{'' if signed else ' >= 0'}, got {shown!r}")
        if max_abs is not None and abs(v) > max_abs:
            raise ConfigError(f"{name}: expected |value| <= {max_abs:g}, got {shown!r}")
    return out


def _per_float(name: str, value, n_angles: int) -> tuple[tuple[float, ...], ...]:
    """Angles of the three floats: one list of ``n_angles`` for all, or one list per float."""
    if isinstance(value, (int, float)):
        value = [value] * n_angles
    rows = list(value)
    if rows and all(isinstance(r, (int, float)) for r in rows):
        rows = [rows] * N_FLOATS
    if len(rows) != N_FLOATS:
        raise ConfigError(f"{name}: expected a list of {n_angles} angles or {N_FLOATS} such lists (XY, YZ, ZX float), got {value!r}")
    return tuple(_per_channel(name, r, n_angles, signed=True, max_abs=MAX_ANGLE_ARCSEC, shown=value) for r in rows)


class _SensorSection(StrictModel):
    """Common keys of an aiding sensor section."""

    @classmethod
    def from_table(cls, table: dict, section: str):
        """Validate a raw ``[sensors.<section>]`` table; raise a one-line :class:`ConfigError`.

        Parameters
        ----------
        table : dict
            The section's keys (presets already expanded).
        section : str
            Section name used in the message, e.g. ``"baro"``.
        """
        try:
            return cls.model_validate(table)
        except ValidationError as exc:
            err = exc.errors()[0]
            if isinstance(err.get("ctx", {}).get("error"), ConfigError):
                raise ConfigError(f"sensors.{err['ctx']['error']}") from None
            key = ".".join(str(p) for p in err["loc"])
            raise ConfigError(f"sensors.{section}.{key}: expected {_expected(cls, err)}, got {err.get('input')!r}") from None


def _expected(cls, err: dict) -> str:
    """Short 'expected' phrase of a pydantic error."""
    ctx = err.get("ctx", {})
    bounds = {"greater_than": "> {gt}", "greater_than_equal": ">= {ge}", "less_than": "< {lt}", "less_than_equal": "<= {le}"}
    if err["type"] in bounds:
        return bounds[err["type"]].format(**ctx)
    if err["type"] == "extra_forbidden":
        return f"one of the keys {sorted(cls.model_fields)}{renamed_key(err['loc'][-1])}"
    if err["type"] == "finite_number":
        return "a finite number"
    return err["msg"].lower()


class GradiometerConfig(_SensorSection):
    """Gravity gradiometer: the report's MIT spherical instrument (section 7.2).

    Symbols (report) -> keys
    ------------------------
    ``theta_ij`` electronic non-orthogonality of each float, eq. (7.2.8) -> ``theta_arcsec``,
    six angles ordered ``[XY, XZ, YX, YZ, ZX, ZY]``; one list for every float or one per float
    (rows XY, YZ, ZX float).
    ``psi_1..3`` float misalignment about the unit axes, eq. (7.2.11) -> ``psi_arcsec``,
    ``[psi_1, psi_2, psi_3]``, one list or one per float.
    ``xi_X, xi_Y, xi_Z`` unit misalignment, eq. (7.2.21) -> ``xi_arcsec``.
    ``rho`` density of the medium in the Laplace condition, eq. (7.2.15) ->
    ``medium_density_kg_per_m3`` (0: free air, as the harmonic truth fields).
    Per float output (six, ordered as :data:`aidnav.gravity.gradiometer_floats.OUTPUT_NAMES`, or one
    value for all): white noise density ``noise_E_per_sqrt_hz``, constant bias ``bias_E``,
    first-order Gauss-Markov bias ``gm_sigma_E`` / ``gm_tau_s``, scale factor
    ``scale_factor_ppm`` (error of the float's ``Delta I``).
    """

    enabled: bool = Field(True, description="simulate the gradiometer (needed by gradiometer gravity)")
    preset: str = "perfect"
    rate_hz: float = Field(10.0, gt=0.0, allow_inf_nan=False, description="output rate [Hz]")
    mounting: Literal["body", "stabilised"] = Field(
        "stabilised", description="body-fixed, or on an inertially stabilised platform (section 4 of the report)"
    )
    noise_E_per_sqrt_hz: tuple[float, ...] = 0.0
    bias_E: tuple[float, ...] = 0.0
    gm_sigma_E: tuple[float, ...] = 0.0
    gm_tau_s: float = Field(3600.0, gt=0.0, allow_inf_nan=False)
    scale_factor_ppm: tuple[float, ...] = 0.0
    theta_arcsec: tuple[tuple[float, ...], ...] = 0.0
    psi_arcsec: tuple[tuple[float, ...], ...] = 0.0
    xi_arcsec: tuple[float, ...] = 0.0
    medium_density_kg_per_m3: float = Field(0.0, ge=0.0, le=2.0e4, allow_inf_nan=False)

    @field_validator("noise_E_per_sqrt_hz", "gm_sigma_E", mode="before")
    @classmethod
    def _non_negative_outputs(cls, v, info):
        return _per_channel(f"gradiometer.{info.field_name}", v, N_OUTPUTS, signed=False)

    @field_validator("bias_E", "scale_factor_ppm", mode="before")
    @classmethod
    def _signed_outputs(cls, v, info):
        return _per_channel(f"gradiometer.{info.field_name}", v, N_OUTPUTS, signed=True)

    @field_validator("theta_arcsec", mode="before")
    @classmethod
    def _theta(cls, v):
        return _per_float("gradiometer.theta_arcsec", v, 6)

    @field_validator("psi_arcsec", mode="before")
    @classmethod
    def _psi(cls, v):
        return _per_float("gradiometer.psi_arcsec", v, 3)

    @field_validator("xi_arcsec", mode="before")
    @classmethod
    def _xi(cls, v):
        return _per_channel("gradiometer.xi_arcsec", v, 3, signed=True, max_abs=MAX_ANGLE_ARCSEC)

    @property
    def spec(self) -> GradiometerSpec:
        """The section in SI (:meth:`aidnav.sensors.gradiometer.GradiometerSpec.from_config`)."""
        return GradiometerSpec.from_config(self)


class BaroConfig(_SensorSection):
    """Barometric altimeter: ``h_baro = (1 + s) h + b(t) + w``.

    ``b`` first-order Gauss-Markov bias (``bias_sigma_m``, ``bias_tau_s``) plus a constant
    ``bias_m``; ``w`` white noise of standard deviation ``noise_m`` per sample; ``s`` scale
    factor ``scale_factor_ppm``.
    """

    enabled: bool = Field(False, description="simulate the barometer")
    preset: str = "perfect"
    rate_hz: float = Field(1.0, gt=0.0, allow_inf_nan=False, description="sample rate [Hz]")
    bias_m: float = Field(0.0, allow_inf_nan=False)
    bias_sigma_m: float = Field(0.0, ge=0.0, allow_inf_nan=False)
    bias_tau_s: float = Field(3600.0, gt=0.0, allow_inf_nan=False)
    noise_m: float = Field(0.0, ge=0.0, allow_inf_nan=False)
    scale_factor_ppm: float = Field(0.0, allow_inf_nan=False)

    @property
    def spec(self) -> BaroSpec:
        """The section in SI (:meth:`aidnav.sensors.baro.BaroSpec.from_config`)."""
        return BaroSpec.from_config(self)


class FixesConfig(_SensorSection):
    """Position fixes (GNSS or surveyed points) with noise, outages and outliers.

    ``interval_s = 0`` gives one fix at the start only. ``sigma_m`` is one value for all
    axes or ``[north, east, down]``. ``outages_s`` lists ``[start_s, end_s]`` windows (scenario
    time, end excluded) without fixes. Each fix is an outlier with probability
    ``outlier_probability``: it is displaced by ``outlier_m`` in a uniformly random direction.
    ``velocity_sigma_mps`` > 0 adds the receiver's velocity at every fix (the ``gnss_velocity``
    aid), the truth plus white noise of that sigma (one value or ``[north, east, down]``).
    """

    enabled: bool = Field(False, description="simulate position fixes")
    preset: str | None = None
    interval_s: float = Field(1.0, ge=0.0, allow_inf_nan=False)
    sigma_m: tuple[float, ...] = 0.0
    outages_s: tuple[tuple[float, float], ...] = ()
    outlier_probability: float = Field(0.0, ge=0.0, le=1.0, allow_inf_nan=False)
    outlier_m: float = Field(0.0, ge=0.0, allow_inf_nan=False)
    velocity_sigma_mps: tuple[float, ...] = 0.0

    @field_validator("sigma_m", mode="before")
    @classmethod
    def _sigma(cls, v):
        return _per_channel("fixes.sigma_m", v, 3, signed=False)

    @field_validator("velocity_sigma_mps", mode="before")
    @classmethod
    def _velocity_sigma(cls, v):
        return _per_channel("fixes.velocity_sigma_mps", v, 3, signed=False)

    @field_validator("outages_s", mode="before")
    @classmethod
    def _outages(cls, v):
        out = []
        for w in v if isinstance(v, (list, tuple)) else [v]:
            try:
                start, end = (float(x) for x in w)
            except (TypeError, ValueError):
                start, end = math.nan, math.nan
            if not (math.isfinite(start) and math.isfinite(end) and end > start):
                raise ConfigError(f"fixes.outages_s: expected [start_s, end_s] windows with end_s > start_s, got {w!r}")
            out.append((start, end))
        return tuple(out)

    @model_validator(mode="after")
    def _outliers_need_size(self):
        if self.outlier_probability > 0.0 and self.outlier_m == 0.0:
            raise ConfigError(f"fixes.outlier_m: expected > 0 when outlier_probability > 0, got {self.outlier_m!r}")
        return self


class ClockConfig(_SensorSection):
    """Sampling clock of the sensors (the report's Simulation I treats the interval as uncertain).

    The ``k``-th sample is tagged ``t_tag = t0 + k / rate_hz`` but taken at the true instant
    ``t_true[k] = t_true[k-1] + 1/rate_hz + interval_bias_s + interval_jitter_s * w_k``
    with ``t_true[0] = t0 + offset_s`` and ``w_k`` standard normal.
    """

    enabled: bool = Field(False, description="sample on the modelled clock instead of the ideal one")
    preset: str | None = None
    offset_s: float = Field(0.0, allow_inf_nan=False)
    interval_bias_s: float = Field(0.0, allow_inf_nan=False)
    interval_jitter_s: float = Field(0.0, ge=0.0, allow_inf_nan=False)


class OdometerConfig(_SensorSection):
    """Odometer or wheel speed: ``s = (1 + k) e_x^T (C_be v_e + omega_eb x l_b) + w``.

    The speed along the forward body axis of the point ``lever_arm_b_m`` (the rear axle's
    centre, body axes [m]), ``k`` the scale factor ``scale_factor_ppm``, ``w`` white noise of
    ``noise_mps`` per sample, at ``rate_hz`` (on the IMU's sample instants).
    """

    enabled: bool = Field(False, description="simulate the odometer")
    preset: str | None = None
    rate_hz: float = Field(10.0, gt=0.0, allow_inf_nan=False, description="sample rate [Hz]")
    noise_mps: float = Field(0.02, ge=0.0, allow_inf_nan=False)
    scale_factor_ppm: float = Field(0.0, allow_inf_nan=False)
    lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
