r"""Allan-variance characterisation of a static IMU log (IEEE Std 952 reading rules).

The overlapping Allan deviation of each channel is computed with :mod:`allantools`
(``oadev``, the rate samples as "frequency" data), with the equivalent degrees of freedom of
every point (``edf_greenhall``, the noise type of its local slope). Each figure is read only
over the region of its slope:

* white noise (ARW for a gyro, VRW for an accelerometer) on the −½ slope, as
  ``σ(τ) sqrt(τ)`` (the −½ line at τ = 1 s);
* bias instability at the minimum of the curve, ``σ_min / 0.664`` (the flicker-floor
  convention), where the curve flattens (slope 0) before it rises;
* rate random walk (accelerometer bias random walk) on the +½ slope, as ``σ(τ) sqrt(3 / τ)``
  (the +½ line at τ = 3 s).

A slope region is the longest run of points whose local slope (over ±0.2 decade) lies within
:data:`SLOPE_TOLERANCE` of the slope. A reading over a region is a weighted least-squares fit
of its line together with the leading term of the neighbouring noise (so that the tail of the
bias terms does not lift the white noise read near τ = 1 s); its 95 % confidence interval is the χ² interval of a single
Allan variance with the effective degrees of freedom ``(Σ edf / Σ sqrt(edf))²`` (a bound
that holds whatever the correlation of the points). Each reading carries a quality flag:
``ok`` (a region of at least :data:`MIN_REGION_DECADES` and a confidence interval within
±:data:`MAX_RELATIVE_CI`), ``weak`` (a region, but shorter or less certain) and ``bound``
(no region in the log: the value is an upper bound, the line that touches the upper edge of
the curve's 95 % band from below, and the interval runs from 0).

The Gauss-Markov keys of the sensor snippet come from a weighted least-squares fit of the
Allan variance of the model that :mod:`aidnav.sensors.imu` simulates,

.. math:: \sigma^2(\tau) = \frac{N^2}{\tau} + \sigma^2_{GM}(\tau; \sigma, T) + \frac{K^2 \tau}{3},
   \qquad \sigma^2_{GM} = \frac{\sigma^2}{x^2}\left(2x - 3 + 4e^{-x} - e^{-2x}\right),\ x = \tau/T,

the sum of white noise ``N``, a first-order Gauss-Markov bias (``σ``, ``T``) and a random walk
``K``. The flicker figure ``σ_min / 0.664`` is not the σ of a Gauss-Markov process (a
Gauss-Markov Allan curve peaks at ``0.6174 σ`` at ``τ = 1.893 T``), so both are reported.

A log that moves (block means of the rates or specific forces that wander by more than
:data:`MOVING_RATE_RADPS` or :data:`MOVING_FORCE_MPS2`) is rejected: its Allan curve is
the motion's. Input: the IMU files of ``aidnav simulate`` or any IMU log, read through a
``[data.imu]`` table (:class:`aidnav.io.schema_data.ImuDataConfig`: columns, units, axes,
window). The Allan variance needs uniform sampling, so a gap (a step larger than
``MAX_STEP_FACTOR`` median steps) is rejected here, naming the data row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import allantools
import numpy as np
from scipy.optimize import least_squares
from scipy.stats import chi2

from aidnav import units
from aidnav.errors import DataError
from aidnav.io.results import write_atomic, write_text_atomic
from aidnav.records import ImuSamples

FLICKER_FACTOR = 0.664
"""Allan-deviation floor of flicker noise per unit bias instability, ``sqrt(2 ln 2 / π)``."""
MAX_STEP_FACTOR = 2.0
"""A time step larger than this multiple of the median step is a gap and rejected."""
MIN_DURATION_S = 10.0
"""Shortest log analysed [s]."""
LONG_LOG_S = 3600.0
"""Logs shorter than this are analysed with a warning: bias instability and random walk need hours [s]."""
NOISELESS = 1e-12
"""A channel whose Allan deviation stays below this fraction of its largest sample is noiseless."""
SLOPE_TOLERANCE = 0.1
"""Largest distance of the local log-log slope from a reading's slope inside its region."""
MIN_REGION_DECADES = 0.3
"""Shortest slope region of an ``ok`` reading [decades of τ]."""
MAX_RELATIVE_CI = 0.25
"""Largest relative half-width of the 95 % interval of an ``ok`` reading."""
CONFIDENCE = 0.95
"""Probability of the confidence intervals."""
MOVING_BLOCKS = 10
"""Blocks whose means the motion check compares."""
MOVING_RATE_RADPS = math.radians(0.2)
"""Spread of the block means of a gyro beyond which the log is moving [rad/s] (a MEMS bias drifts < 0.05 °/s)."""
MOVING_FORCE_MPS2 = 0.1
"""Spread of the block means of an accelerometer beyond which the log is moving [m/s²] (10 mg)."""
SLOPES = {"white": -0.5, "bias_instability": 0.0, "rrw": 0.5}
"""Log-log slope of the Allan deviation where each reading is made."""
_ALPHA = {-0.5: 0, 0.0: -1, 0.5: -2}
"""Power-law noise type (frequency data) of each slope, for the EDF."""


def gauss_markov_avar(tau_s, sigma, tau_c_s) -> np.ndarray:
    """Allan variance of a stationary first-order Gauss-Markov process [unit²].

    Parameters
    ----------
    tau_s : array_like
        Averaging times [s].
    sigma : float
        Process standard deviation [unit].
    tau_c_s : float
        Correlation time [s].
    """
    x = np.asarray(tau_s, dtype=float) / tau_c_s
    # 2x - 3 + 4 e^-x - e^-2x, written with expm1 to keep precision for x << 1
    return sigma**2 * (2.0 * x + 4.0 * np.expm1(-x) - np.expm1(-2.0 * x)) / x**2


def model_avar(tau_s, white: float, gm_sigma: float, gm_tau_s: float, rrw: float) -> np.ndarray:
    """Allan variance of white noise + Gauss-Markov bias + random-walk bias [unit²].

    ``white`` [unit·√s], ``gm_sigma`` [unit], ``gm_tau_s`` [s], ``rrw`` [unit/√s].
    """
    tau = np.asarray(tau_s, dtype=float)
    return white**2 / tau + gauss_markov_avar(tau, gm_sigma, gm_tau_s) + rrw**2 * tau / 3.0


@dataclass(frozen=True)
class Reading:
    """One Allan reading with its 95 % confidence interval, in SI (``unit`` of the channel).

    Attributes
    ----------
    value, low, high : float
        The reading and its interval (``low`` = 0 for a ``bound``).
    tau_lo_s, tau_hi_s : float
        The τ range it was read over [s] (the minimum's τ twice for the bias instability).
    quality : {"ok", "weak", "bound"}
        See the module notes.
    """

    value: float
    low: float
    high: float
    tau_lo_s: float
    tau_hi_s: float
    quality: str


_ZERO = Reading(0.0, 0.0, 0.0, 0.0, 0.0, "ok")


@dataclass(frozen=True)
class AxisNoise:
    """Allan readings of one channel in SI (``unit`` = m/s² or rad/s).

    Attributes
    ----------
    tau_s, adev, edf : the overlapping Allan deviation curve [s], [unit] and the EDF of each point
    white : ARW [rad/√s] or VRW [m/s/√s] on the −½ slope [unit·√s]
    bias_instability : ``σ_min / 0.664`` [unit]
    rrw : on the +½ slope [unit/√s]
    gm_sigma, gm_tau_s : fitted Gauss-Markov bias σ [unit] and correlation time [s]
    fit_white, fit_rrw : white noise and random walk of the same model fit
    """

    tau_s: np.ndarray
    adev: np.ndarray
    edf: np.ndarray
    white: Reading
    bias_instability: Reading
    rrw: Reading
    gm_sigma: float
    gm_tau_s: float
    fit_white: float
    fit_rrw: float


def allan_deviation(x, rate_hz: float, per_decade: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan deviation of rate samples ``x`` at log-spaced τ up to a fifth of the log.

    Returns ``(tau_s, adev)``.
    """
    n = len(x)
    m_max = max(1, n // 5)
    m = np.unique(np.round(np.logspace(0, math.log10(m_max), int(per_decade * math.log10(m_max)) + 1)).astype(int))
    tau, adev, _, _ = allantools.oadev(np.asarray(x, dtype=float), rate=rate_hz, data_type="freq", taus=m / rate_hz)
    return np.asarray(tau), np.asarray(adev)


def local_slope(tau: np.ndarray, adev: np.ndarray, half_width_decades: float = 0.2) -> np.ndarray:
    """Log-log slope of the Allan deviation at each point, over ±``half_width_decades``."""
    lt, la = np.log10(tau), np.log10(adev)
    out = np.empty(len(tau))
    for k in range(len(tau)):
        sel = np.abs(lt - lt[k]) <= half_width_decades
        out[k] = np.polyfit(lt[sel], la[sel], 1)[0] if sel.sum() >= 2 else 0.0
    return out


def edf(tau_s: np.ndarray, slope: np.ndarray, rate_hz: float, n: int) -> np.ndarray:
    """Equivalent degrees of freedom of each overlapping Allan variance (Greenhall), for the
    power-law noise nearest its local slope."""
    kinds = np.array(sorted(_ALPHA))
    out = np.empty(len(tau_s))
    for k, (t, s) in enumerate(zip(tau_s, slope)):
        alpha = _ALPHA[float(kinds[np.argmin(np.abs(kinds - s))])]
        out[k] = allantools.edf_greenhall(alpha=alpha, d=2, m=int(round(t * rate_hz)), N=n + 1, overlapping=True)
    return out


def _interval(value: float, dof: float) -> tuple[float, float]:
    """95 % interval of an Allan deviation ``value`` of ``dof`` degrees of freedom."""
    lo_q, hi_q = chi2.ppf([(1.0 - CONFIDENCE) / 2.0, (1.0 + CONFIDENCE) / 2.0], dof)
    return value * math.sqrt(dof / hi_q), value * math.sqrt(dof / lo_q)


def _longest_run(mask: np.ndarray, prefer_last: bool) -> slice | None:
    runs, k = [], 0
    while k < len(mask):
        if mask[k]:
            j = k
            while j < len(mask) and mask[j]:
                j += 1
            runs.append((k, j))
            k = j
        else:
            k += 1
    if not runs:
        return None
    a, b = max(runs, key=lambda r: (r[1] - r[0], r[0] if prefer_last else -r[0]))
    return slice(a, b)


def _quality(value: float, low: float, high: float, tau: np.ndarray) -> str:
    wide = (high - low) / 2.0 > MAX_RELATIVE_CI * value
    short = math.log10(tau[-1] / tau[0]) < MIN_REGION_DECADES
    return "weak" if wide or short else "ok"


def _region_fit(tau: np.ndarray, avar: np.ndarray, dof: np.ndarray, mu: float) -> float:
    """Coefficient of the slope-``mu`` term fitted over a region together with the leading
    term of its neighbour: ``N²/τ + c τ`` on the −½ slope, ``K² τ/3 + c/τ`` on the +½ slope
    (``c >= 0``), weighted by the variance of each Allan variance, ``2 avar² / edf``."""
    main, other = (1.0 / tau, tau) if mu < 0 else (tau / 3.0, 1.0 / tau)
    w = np.sqrt(dof / 2.0) / avar
    A = np.column_stack([main, other]) * w[:, None]
    coef, *_ = np.linalg.lstsq(A, avar * w, rcond=None)
    if coef[1] < 0.0 or coef[0] <= 0.0:
        coef = [float(np.sum(w * main * avar * w) / np.sum((w * main) ** 2))]
    return math.sqrt(max(float(coef[0]), 0.0))


def slope_reading(tau: np.ndarray, adev: np.ndarray, dof: np.ndarray, slope: np.ndarray, mu: float) -> Reading:
    """The coefficient of the slope-``mu`` line (``mu`` = ±½) fitted over its region
    (:func:`_region_fit`): ``N`` of ``N/sqrt(τ)``, or ``K`` of ``K sqrt(τ/3)``.

    Without a region the smallest ``σ_95(τ)/τ^mu`` (times ``sqrt(3)`` on the +½ slope) over
    the curve, with ``σ_95`` the upper end of each point's interval, is returned as a ``bound``:
    the line that touches the curve's upper band from below.
    """
    scale = math.sqrt(3.0) if mu > 0 else 1.0
    region = _longest_run(np.abs(slope - mu) <= SLOPE_TOLERANCE, prefer_last=mu > 0)
    if region is None or region.stop - region.start < 2:
        upper = np.array([_interval(a, d)[1] for a, d in zip(adev, dof)])
        coef = upper / tau**mu * scale
        k = int(np.argmin(coef))
        return Reading(float(coef[k]), 0.0, float(coef[k]), float(tau[k]), float(tau[k]), "bound")
    w = dof[region]
    value = _region_fit(tau[region], adev[region] ** 2, w, mu)
    dof_eff = float((w.sum() / np.sqrt(w).sum()) ** 2)
    low, high = _interval(value, dof_eff)
    t = tau[region]
    return Reading(value, low, high, float(t[0]), float(t[-1]), _quality(value, low, high, t))


def minimum_reading(tau: np.ndarray, adev: np.ndarray, dof: np.ndarray) -> Reading:
    """``σ_min / 0.664`` with the interval of that point; a ``bound`` if the curve is still
    falling at the end of the log (the floor lies beyond it, lower)."""
    k = int(np.argmin(adev))
    value = float(adev[k]) / FLICKER_FACTOR
    if k == len(adev) - 1:
        return Reading(value, 0.0, value, float(tau[k]), float(tau[k]), "bound")
    low, high = _interval(value, float(dof[k]))
    quality = "weak" if (high - low) / 2.0 > MAX_RELATIVE_CI * value or k == 0 else "ok"
    return Reading(value, low, high, float(tau[k]), float(tau[k]), quality)


def _fit(tau: np.ndarray, avar: np.ndarray, duration_s: float) -> tuple[float, float, float, float]:
    """Weighted log-space least-squares fit of :func:`model_avar`; returns (N, σ, T, K)."""
    s = float(avar.max())
    y = np.log(avar / s)
    w = np.sqrt(duration_s / tau)  # ~ sqrt(number of independent τ-intervals)

    def residual(p):
        n2, s2, tc, k2 = np.exp(p)
        return w * (np.log(n2 / tau + s2 * gauss_markov_avar(tau, 1.0, tc) + k2 * tau / 3.0) - y)

    n2_0 = avar[0] * tau[0] / s
    k2_0 = 3.0 * avar[-1] / tau[-1] / s
    lo = np.log([n2_0 * 1e-8, 1e-10, tau[0] / 2.0, k2_0 * 1e-8])
    hi = np.log([n2_0 * 1e2, 1e4, duration_s, k2_0 * 1e2])
    best = None
    for tc in np.geomspace(tau[0] * 2.0, duration_s / 3.0, 8):
        p0 = np.clip(np.log([n2_0 / 2.0, 1.0, tc, k2_0 / 2.0]), lo + 1e-9, hi - 1e-9)
        r = least_squares(residual, p0, bounds=(lo, hi), x_scale=1.0)
        if best is None or r.cost < best.cost:
            best = r
    n2, s2, tc, k2 = np.exp(best.x)
    return math.sqrt(n2 * s), math.sqrt(s2 * s), float(tc), math.sqrt(k2 * s)


def analyse_axis(x, rate_hz: float) -> AxisNoise:
    """Allan curve and readings of one rate channel ``x`` sampled at ``rate_hz``.

    A noiseless channel (Allan deviation below ``NOISELESS`` times the largest sample, i.e.
    rounding of a constant) reads 0 throughout, with a zero curve.

    Raises
    ------
    DataError
        The log is shorter than ``MIN_DURATION_S`` or sampled below 1 Hz.
    """
    if rate_hz < 1.0:
        raise DataError(f"IMU log: expected a sample rate >= 1 Hz, got {rate_hz!r} Hz")
    duration = len(x) / rate_hz
    if duration < MIN_DURATION_S:
        raise DataError(f"IMU log: expected at least {MIN_DURATION_S:g} s of samples, got {duration!r} s")
    tau, adev = allan_deviation(x, rate_hz)
    if not adev.max() > NOISELESS * float(np.abs(x).max()):
        z = np.zeros_like(adev)
        return AxisNoise(tau, z, z, _ZERO, _ZERO, _ZERO, 0.0, float(tau[-1]), 0.0, 0.0)
    keep = adev > 0.0  # an exactly periodic signal can average to zero at some tau
    tau, adev = tau[keep], adev[keep]
    slope = local_slope(tau, adev)
    dof = edf(tau, slope, rate_hz, len(x))
    fit_white, gm_sigma, gm_tau, fit_rrw = _fit(tau, adev**2, duration)
    return AxisNoise(
        tau_s=tau,
        adev=adev,
        edf=dof,
        white=slope_reading(tau, adev, dof, slope, SLOPES["white"]),
        bias_instability=minimum_reading(tau, adev, dof),
        rrw=slope_reading(tau, adev, dof, slope, SLOPES["rrw"]),
        gm_sigma=gm_sigma,
        gm_tau_s=gm_tau,
        fit_white=fit_white,
        fit_rrw=fit_rrw,
    )


@dataclass(frozen=True)
class ImuAllan:
    """Allan readings of a static IMU log: one :class:`AxisNoise` per channel, and warnings
    (one line each) about what the log cannot show."""

    rate_hz: float
    duration_s: float
    accel: tuple[AxisNoise, AxisNoise, AxisNoise]
    gyro: tuple[AxisNoise, AxisNoise, AxisNoise]
    warnings: tuple[str, ...] = field(default=())


def check_static(samples: ImuSamples, source: str = "IMU log") -> None:
    """Reject a log that moves: the means of :data:`MOVING_BLOCKS` equal blocks of any channel
    spread by more than :data:`MOVING_RATE_RADPS` (gyros) or :data:`MOVING_FORCE_MPS2`
    (accelerometers), or the mean specific force is not gravity's size.

    Raises
    ------
    DataError
        Naming the channel and the spread.
    """
    n = len(samples)
    blocks = max(1, min(MOVING_BLOCKS, n // 2))
    edges = np.linspace(0, n, blocks + 1).astype(int)
    for name, x, limit, unit, factor in (
        ("omega", samples.omega_ib_b, MOVING_RATE_RADPS, "deg/s", units.DEG),
        ("f", samples.f_b, MOVING_FORCE_MPS2, "m/s^2", 1.0),
    ):
        means = np.array([x[a:b].mean(axis=0) for a, b in zip(edges[:-1], edges[1:])])
        spread = np.ptp(means, axis=0)
        j = int(np.argmax(spread))
        if spread[j] > limit:
            raise DataError(
                f"{source}: expected a static log (block means of {name}_{'xyz'[j]} within {limit / factor:.3g} {unit}), "
                f"got a spread of {spread[j] / factor:.3g} {unit}: the log moves; choose a static window "
                "(--imu start_s=... --imu end_s=...)"
            )
    g = float(np.linalg.norm(samples.f_b.mean(axis=0)))
    if abs(g - units.G0) > 0.05 * units.G0:
        raise DataError(f"{source}: expected a static log (mean specific force near {units.G0:.4g} m/s^2), got {g:.4g} m/s^2")


def analyse_imu(samples: ImuSamples, source: str = "IMU log") -> ImuAllan:
    """Allan analysis of the six channels of a static, uniformly sampled IMU log.

    Parameters
    ----------
    samples : ImuSamples
        The static log; the rate is the mean sample rate.
    source : str
        Name used in error messages (e.g. the file).

    Raises
    ------
    DataError
        Fewer than 2 samples, a gap in the time tags (data row named), a moving log
        (:func:`check_static`), a log shorter than ``MIN_DURATION_S`` or sampled below 1 Hz.
    """
    n = len(samples)
    if n < 2:
        raise DataError(f"{source}: expected at least 2 samples, got {n}")
    dt = np.diff(samples.t_s)
    step = float(np.median(dt))
    if (dt > MAX_STEP_FACTOR * step).any():
        k = int(np.argmax(dt > MAX_STEP_FACTOR * step)) + 1
        raise DataError(
            f"{source}: data row {k + 1}, t_s: expected a step <= {MAX_STEP_FACTOR:g} x the median {step!r} s "
            f"after t_s = {float(samples.t_s[k - 1])!r}, got {float(samples.t_s[k])!r}"
        )
    check_static(samples, source)
    rate = (n - 1) / float(samples.t_s[-1] - samples.t_s[0])
    duration = n / rate
    accel = tuple(analyse_axis(samples.f_b[:, j], rate) for j in range(3))
    gyro = tuple(analyse_axis(samples.omega_ib_b[:, j], rate) for j in range(3))
    warnings = []
    if duration < LONG_LOG_S:
        warnings.append(f"a log of {duration:.0f} s: bias instability and rate random walk need hours; read them as flagged")
    for triad, axes in (("accel", accel), ("gyro", gyro)):
        for attr in SLOPES:
            flagged = [a for a, r in zip("xyz", (getattr(x, attr) for x in axes)) if r.quality != "ok"]
            if flagged:
                warnings.append(f"{triad} {attr}: {', '.join(flagged)} not read on a clear slope region (flagged)")
    return ImuAllan(rate_hz=rate, duration_s=duration, accel=accel, gyro=gyro, warnings=tuple(warnings))


_UG_PER_SQRT_H = units.MICRO_G / math.sqrt(units.HOUR)
_READINGS = {
    # triad: {reading: (ImuConfig key or None, datasheet factor, printed unit, printed name)}
    "accel": {
        "white": ("accel_vrw_ug_per_sqrt_hz", units.MICRO_G_PER_SQRT_HZ, "ug/sqrt(Hz)", "VRW"),
        "bias_instability": (None, units.MICRO_G, "ug", "bias instability"),
        "rrw": ("accel_bias_random_walk_ug_per_sqrt_h", _UG_PER_SQRT_H, "ug/sqrt(h)", "bias random walk"),
    },
    "gyro": {
        "white": ("gyro_arw_deg_per_sqrt_h", units.DEG_PER_SQRT_H, "deg/sqrt(h)", "ARW"),
        "bias_instability": (None, units.DEG_PER_H, "deg/h", "bias instability"),
        "rrw": ("gyro_rrw_deg_per_h_per_sqrt_h", units.DEG_PER_H_PER_SQRT_H, "deg/h/sqrt(h)", "RRW"),
    },
}
_GM_KEYS = {
    "accel": ("accel_bias_instability_ug", units.MICRO_G, "accel_bias_instability_tau_s"),
    "gyro": ("gyro_bias_instability_deg_per_h", units.DEG_PER_H, "gyro_bias_instability_tau_s"),
}


def readings(result: ImuAllan) -> dict:
    """The readings of each triad in datasheet units::

        {triad: {reading: {"value", "low", "high", "tau_lo_s", "tau_hi_s", "quality": [x, y, z]}},
         triad: {"gm_sigma", "gm_tau_s": [x, y, z]}}
    """
    out: dict = {}
    for triad, table in _READINGS.items():
        axes = getattr(result, triad)
        out[triad] = {}
        for attr, (_, factor, _, _) in table.items():
            rs = [getattr(a, attr) for a in axes]
            out[triad][attr] = {
                "value": [r.value / factor for r in rs], "low": [r.low / factor for r in rs], "high": [r.high / factor for r in rs],
                "tau_lo_s": [r.tau_lo_s for r in rs], "tau_hi_s": [r.tau_hi_s for r in rs], "quality": [r.quality for r in rs],
            }  # fmt: skip
        gm_key, gm_factor, _ = _GM_KEYS[triad]
        out[triad]["gm_sigma"] = [a.gm_sigma / gm_factor for a in axes]
        out[triad]["gm_tau_s"] = [a.gm_tau_s for a in axes]
    return out


def _g(x: float) -> float:
    """Four significant digits, as printed and written."""
    return float(f"{x:.4g}")


def sensor_keys(result: ImuAllan) -> dict:
    """The readings as ``ImuConfig`` keys in datasheet units (per-axis lists, 4 digits).

    A random walk not observed (``bound`` on an axis) is written as 0 on that axis: the log
    shows only an upper bound (:func:`reading_lines` prints it).
    """
    keys: dict = {"rate_hz": round(result.rate_hz, 6)}
    values = readings(result)
    for triad, table in _READINGS.items():
        for attr, (key, _, _, _) in table.items():
            if key is not None:
                v = values[triad][attr]
                keys[key] = [0.0 if q == "bound" else _g(x) for x, q in zip(v["value"], v["quality"])]
        gm_key, _, tau_key = _GM_KEYS[triad]
        keys[gm_key] = [_g(x) for x in values[triad]["gm_sigma"]]
        keys[tau_key] = [_g(x) for x in values[triad]["gm_tau_s"]]
    return keys


def reading_lines(result: ImuAllan) -> list[str]:
    """One line per triad, axis and reading, with its interval and flag: what the console
    prints and the sensor snippet carries as comments (the same text)."""
    values = readings(result)
    lines = []
    for triad, table in _READINGS.items():
        for j, axis in enumerate("xyz"):
            parts = []
            for attr, (_, _, unit, name) in table.items():
                v = {k: values[triad][attr][k][j] for k in values[triad][attr]}
                if v["quality"] == "bound":
                    parts.append(f"{name} <= {_g(v['value'])} {unit} [bound]")
                else:
                    where = f"tau {v['tau_lo_s']:.3g} s" if attr == "bias_instability" else f"tau {v['tau_lo_s']:.3g}-{v['tau_hi_s']:.3g} s"
                    parts.append(f"{name} {_g(v['value'])} ({_g(v['low'])}-{_g(v['high'])}) {unit} [{v['quality']}, {where}]")
            gm_key, _, _ = _GM_KEYS[triad]
            unit = table["bias_instability"][2]
            parts.append(f"Gauss-Markov fit {_g(values[triad]['gm_sigma'][j])} {unit}, {_g(values[triad]['gm_tau_s'][j])} s")
            lines.append(f"{triad} {axis}: " + "; ".join(parts))
    return lines


def _toml_snippet(result: ImuAllan, source: str) -> str:
    lines = [
        f"# [sensors.imu] keys from the Allan analysis of {source} ({result.duration_s / 3600.0:.3g} h at {result.rate_hz:.6g} Hz).",
        "# Readings with their 95 % intervals (allantools EDF) and flags: ok, weak (short or uncertain",
        "# slope region), bound (no region in this log: an upper bound, written as 0 below).",
        "# White noise on the -1/2 slope, random walk on the +1/2 slope, bias instability sigma_min/0.664;",
        "# the Gauss-Markov keys are a fit of the model's Allan curve. Turn-on biases, scale factors",
        "# and axis angles are not observable in a static Allan analysis and are left to the preset.",
        *(f"#   {line}" for line in reading_lines(result)),
        *(f"# warning: {w}" for w in result.warnings),
    ]
    for key, value in sensor_keys(result).items():
        text = f"[{', '.join(repr(v) for v in value)}]" if isinstance(value, list) else repr(value)
        lines.append(f"{key} = {text}")
    return "\n".join(lines) + "\n"


def plot_allan(result: ImuAllan, path) -> None:
    """Draw the accelerometer (µg) and gyro (°/h) Allan deviations to a PNG file: each curve
    with its 95 % band, the slope guides of its readings (−½, 0, +½ lines, solid over the
    region they were read on) and the model fit."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 5.5), layout="constrained")
    FigureCanvasAgg(fig)
    panels = fig.subplots(1, 2)
    groups = ((panels[0], result.accel, units.MICRO_G, "accelerometer [µg]"), (panels[1], result.gyro, units.DEG_PER_H, "gyro [°/h]"))
    for ax, axes, factor, label in groups:
        for name, color, a in zip("xyz", ("C0", "C1", "C2"), axes):
            if not a.adev.any():  # noiseless channel: nothing to draw on a log scale
                continue
            t = a.tau_s
            lo, hi = zip(*(_interval(v, d) for v, d in zip(a.adev, a.edf)))
            ax.fill_between(t, np.array(lo) / factor, np.array(hi) / factor, color=color, alpha=0.15, lw=0)
            ax.loglog(t, a.adev / factor, color=color, label=f"{name}")
            fit = np.sqrt(model_avar(t, a.fit_white, a.gm_sigma, a.gm_tau_s, a.fit_rrw))
            ax.loglog(t, fit / factor, color=color, ls=(0, (1, 1)), lw=0.7)
            for r, mu in ((a.white, -0.5), (a.rrw, 0.5)):
                line = r.value * (t ** mu if mu < 0 else np.sqrt(t / 3.0))
                ax.loglog(t, line / factor, color=color, ls="--", lw=0.6, alpha=0.7)
                if r.quality != "bound":
                    sel = (t >= r.tau_lo_s) & (t <= r.tau_hi_s)
                    ax.loglog(t[sel], line[sel] / factor, color=color, lw=2.5, alpha=0.5)
            b = a.bias_instability
            ax.axhline(b.value * FLICKER_FACTOR / factor, color=color, ls="--", lw=0.6, alpha=0.7)
            ax.plot([b.tau_lo_s], [b.value * FLICKER_FACTOR / factor], "o", color=color, ms=5)
        ax.set_xlabel("averaging time τ [s]")
        ax.set_ylabel(f"Allan deviation, {label}")
        ax.grid(True, which="both", lw=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(title="axis", loc="lower left", fontsize="small")
        else:
            ax.text(0.5, 0.5, "noiseless channels", transform=ax.transAxes, ha="center")
    fig.suptitle("Allan deviation with its 95 % band; dashed: the −½, 0, +½ slope guides of the readings "
                 "(thick over the region read), dotted: model fit")  # fmt: skip
    write_atomic(Path(path), lambda fh: fig.savefig(fh, format="png", dpi=120))


def allan_study(samples: ImuSamples, source: str, out_dir) -> dict:
    """``aidnav allan LOG --out DIR [--imu KEY=VALUE ...]``: analyse a static IMU log, write a
    plot and a sensor snippet.

    Writes ``DIR/allan.png`` and ``DIR/imu_allan.toml`` (``ImuConfig`` keys, the readings as
    comments), each atomically.

    Parameters
    ----------
    samples : ImuSamples
        The log (:func:`aidnav.io.recorded.read_imu_options` reads one).
    source : str
        Its file, for messages and the snippet.
    out_dir : path

    Raises
    ------
    DataError
        An unusable log (see :func:`analyse_imu`).

    Returns
    -------
    dict
        ``rate_hz``, ``duration_s``; ``accel`` and ``gyro`` (see :func:`readings`); ``keys``
        (the snippet's keys); ``lines`` (the readings with their intervals and flags, as text);
        ``warnings``; the paths ``plot`` and ``toml``.
    """
    out = Path(out_dir)
    result = analyse_imu(samples, source=source)
    out.mkdir(parents=True, exist_ok=True)
    plot_path, toml_path = out / "allan.png", out / "imu_allan.toml"
    plot_allan(result, plot_path)
    snippet = _toml_snippet(result, Path(source).name)
    write_text_atomic(toml_path, lambda fh: fh.write(snippet))
    return {
        "rate_hz": result.rate_hz,
        "duration_s": result.duration_s,
        **readings(result),
        "keys": sensor_keys(result),
        "lines": reading_lines(result),
        "warnings": list(result.warnings),
        "plot": str(plot_path),
        "toml": str(toml_path),
    }
