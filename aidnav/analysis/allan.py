r"""Allan-variance characterisation of a static IMU log (IEEE Std 952 reading rules).

The overlapping Allan deviation of each channel is computed with :mod:`allantools`
(``oadev``, the rate samples as "frequency" data). Three readings follow the datasheet rules
of IEEE Std 952 / DESIGN.md:

* white noise (ARW for a gyro, VRW for an accelerometer): the Allan deviation at τ = 1 s;
* bias instability: ``σ_min / 0.664``, the flicker-floor convention, with the τ of the minimum;
* rate random walk (RRW, accelerometer bias random walk): the +½-slope asymptote read at τ = 3 s.

The +½ asymptote is taken from a weighted least-squares fit of the Allan variance of the
model that :mod:`aidnav.sensors.imu` simulates,

.. math:: \sigma^2(\tau) = \frac{N^2}{\tau} + \sigma^2_{GM}(\tau; \sigma, T) + \frac{K^2 \tau}{3},
   \qquad \sigma^2_{GM} = \frac{\sigma^2}{x^2}\left(2x - 3 + 4e^{-x} - e^{-2x}\right),\ x = \tau/T,

the sum of white noise ``N``, a first-order Gauss-Markov bias (``σ``, ``T``) and a random walk
``K`` (the +½ line ``K sqrt(τ/3)`` passes through ``K`` at τ = 3 s). The fitted ``σ`` and ``T``
are what the sensor snippet writes for the Gauss-Markov keys: the flicker figure
``σ_min / 0.664`` is not the σ of a Gauss-Markov process (a Gauss-Markov Allan curve peaks at
``0.6174 σ`` at ``τ = 1.893 T``), so it is reported but not written as one.

Input: the IMU CSV of ``aidnav simulate`` (:mod:`aidnav.io.export`: comment lines, then the
header ``t_s,f_x_mps2,f_y_mps2,f_z_mps2,omega_x_radps,omega_y_radps,omega_z_radps``), read with
:func:`aidnav.io.export.read_sensor_csv`, whose errors name the file line of a non-finite value or a
time step that goes backwards. The Allan variance needs uniform sampling, so a gap (a step
larger than ``MAX_STEP_FACTOR`` median steps) is rejected here, naming the data row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import allantools
import numpy as np
from scipy.optimize import least_squares

from aidnav import units
from aidnav.errors import DataError
from aidnav.io.export import read_sensor_csv
from aidnav.records import ImuSamples

FLICKER_FACTOR = 0.664
"""Allan-deviation floor of flicker noise per unit bias instability, ``sqrt(2 ln 2 / π)``."""
MAX_STEP_FACTOR = 2.0
"""A time step larger than this multiple of the median step is a gap and rejected."""
MIN_DURATION_S = 10.0
"""Shortest log that yields the τ = 1 s and τ = 3 s readings [s]."""
NOISELESS = 1e-12
"""A channel whose Allan deviation stays below this fraction of its largest sample is noiseless."""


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
class AxisNoise:
    """Allan readings of one channel in SI (``unit`` = m/s² or rad/s).

    Attributes
    ----------
    tau_s, adev : the overlapping Allan deviation curve [s], [unit]
    white : Allan deviation at τ = 1 s: VRW [m/s/√s] or ARW [rad/√s] [unit·√s]
    bias_instability : ``σ_min / 0.664`` [unit]
    tau_min_s : τ of the minimum [s]
    rrw : +½ asymptote at τ = 3 s (fit) [unit/√s]
    gm_sigma, gm_tau_s : fitted Gauss-Markov bias σ [unit] and correlation time [s]
    fit_white : fitted white-noise density [unit·√s]
    """

    tau_s: np.ndarray
    adev: np.ndarray
    white: float
    bias_instability: float
    tau_min_s: float
    rrw: float
    gm_sigma: float
    gm_tau_s: float
    fit_white: float


def allan_deviation(x, rate_hz: float, per_decade: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan deviation of rate samples ``x`` at log-spaced τ up to a fifth of the log.

    Returns ``(tau_s, adev)``.
    """
    n = len(x)
    m_max = max(1, n // 5)
    m = np.unique(np.round(np.logspace(0, math.log10(m_max), int(per_decade * math.log10(m_max)) + 1)).astype(int))
    tau, adev, _, _ = allantools.oadev(np.asarray(x, dtype=float), rate=rate_hz, data_type="freq", taus=m / rate_hz)
    return np.asarray(tau), np.asarray(adev)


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
        raise DataError(f"IMU log: expected a sample rate >= 1 Hz for the tau = 1 s reading, got {rate_hz!r} Hz")
    duration = len(x) / rate_hz
    if duration < MIN_DURATION_S:
        raise DataError(f"IMU log: expected at least {MIN_DURATION_S:g} s of samples, got {duration!r} s")
    tau, adev = allan_deviation(x, rate_hz)
    if not adev.max() > NOISELESS * float(np.abs(x).max()):
        return AxisNoise(tau, np.zeros_like(adev), 0.0, 0.0, float(tau[-1]), 0.0, 0.0, float(tau[-1]), 0.0)
    keep = adev > 0.0  # an exactly periodic signal can average to zero at some tau
    tau, adev = tau[keep], adev[keep]
    k = int(np.argmin(adev))
    white = float(np.exp(np.interp(0.0, np.log(tau), np.log(adev))))
    fit_white, gm_sigma, gm_tau, rrw = _fit(tau, adev**2, duration)
    return AxisNoise(
        tau_s=tau,
        adev=adev,
        white=white,
        bias_instability=float(adev[k]) / FLICKER_FACTOR,
        tau_min_s=float(tau[k]),
        rrw=rrw,
        gm_sigma=gm_sigma,
        gm_tau_s=gm_tau,
        fit_white=fit_white,
    )


@dataclass(frozen=True)
class ImuAllan:
    """Allan readings of a static IMU log: one :class:`AxisNoise` per channel."""

    rate_hz: float
    duration_s: float
    accel: tuple[AxisNoise, AxisNoise, AxisNoise]
    gyro: tuple[AxisNoise, AxisNoise, AxisNoise]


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
        Fewer than 2 samples, a gap in the time tags (data row named), a log shorter than
        ``MIN_DURATION_S`` or sampled below 1 Hz.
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
    rate = (n - 1) / float(samples.t_s[-1] - samples.t_s[0])
    return ImuAllan(
        rate_hz=rate,
        duration_s=n / rate,
        accel=tuple(analyse_axis(samples.f_b[:, j], rate) for j in range(3)),
        gyro=tuple(analyse_axis(samples.omega_ib_b[:, j], rate) for j in range(3)),
    )


_UG_PER_SQRT_H = units.MICRO_G / math.sqrt(units.HOUR)
_READINGS = {
    # triad: {AxisNoise attribute: (ImuConfig key or None, datasheet factor, printed unit)}
    "accel": {
        "white": ("accel_vrw_ug_per_sqrt_hz", units.MICRO_G_PER_SQRT_HZ, "ug/sqrt(Hz)"),
        "bias_instability": (None, units.MICRO_G, "ug"),
        "tau_min_s": (None, 1.0, "s"),
        "rrw": ("accel_bias_random_walk_ug_per_sqrt_h", _UG_PER_SQRT_H, "ug/sqrt(h)"),
        "gm_sigma": ("accel_bias_instability_ug", units.MICRO_G, "ug"),
        "gm_tau_s": ("accel_bias_instability_tau_s", 1.0, "s"),
    },
    "gyro": {
        "white": ("gyro_arw_deg_per_sqrt_h", units.DEG_PER_SQRT_H, "deg/sqrt(h)"),
        "bias_instability": (None, units.DEG_PER_H, "deg/h"),
        "tau_min_s": (None, 1.0, "s"),
        "rrw": ("gyro_rrw_deg_per_h_per_sqrt_h", units.DEG_PER_H_PER_SQRT_H, "deg/h/sqrt(h)"),
        "gm_sigma": ("gyro_bias_instability_deg_per_h", units.DEG_PER_H, "deg/h"),
        "gm_tau_s": ("gyro_bias_instability_tau_s", 1.0, "s"),
    },
}


def readings(result: ImuAllan) -> dict:
    """The readings of each triad in datasheet units: ``{triad: {attribute: [x, y, z]}}``."""
    return {
        triad: {attr: [float(getattr(a, attr)) / factor for a in getattr(result, triad)] for attr, (_, factor, _) in table.items()}
        for triad, table in _READINGS.items()
    }


def sensor_keys(result: ImuAllan) -> dict:
    """The readings as ``ImuConfig`` keys in datasheet units (per-axis lists, 4 digits)."""
    keys: dict = {"rate_hz": round(result.rate_hz, 6)}
    values = readings(result)
    for triad, table in _READINGS.items():
        for attr, (key, _, _) in table.items():
            if key is not None:
                keys[key] = [float(f"{v:.4g}") for v in values[triad][attr]]
    return keys


def _toml_snippet(result: ImuAllan, source: str) -> str:
    keys = sensor_keys(result)
    bi = {triad: ", ".join(f"{v:.4g}" for v in table["bias_instability"]) for triad, table in readings(result).items()}
    lines = [
        f"# [sensors.imu] keys from the Allan analysis of {source} ({result.duration_s / 3600.0:.3g} h).",
        "# White noise read at tau = 1 s, random walk on the +1/2 slope at tau = 3 s, Gauss-Markov",
        "# sigma and tau fitted to the Allan curve. Turn-on biases, scale factors and axis angles are",
        "# not observable in a static Allan analysis and are left to the preset.",
        f"# Datasheet bias instability sigma_min/0.664: accelerometer [{bi['accel']}] ug, gyro [{bi['gyro']}] deg/h.",
    ]
    for key, value in keys.items():
        text = f"[{', '.join(repr(v) for v in value)}]" if isinstance(value, list) else repr(value)
        lines.append(f"{key} = {text}")
    return "\n".join(lines) + "\n"


def plot_allan(result: ImuAllan, path) -> None:
    """Draw the accelerometer (µg) and gyro (°/h) Allan deviations with their fits to a PNG file."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, panels = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    groups = ((panels[0], result.accel, units.MICRO_G, "accelerometer [µg]"), (panels[1], result.gyro, units.DEG_PER_H, "gyro [°/h]"))
    for ax, axes, factor, label in groups:
        for name, color, a in zip("xyz", ("C0", "C1", "C2"), axes):
            if not a.adev.any():  # noiseless channel: nothing to draw on a log scale
                continue
            ax.loglog(a.tau_s, a.adev / factor, color=color, label=f"{name}")
            fit = np.sqrt(model_avar(a.tau_s, a.fit_white, a.gm_sigma, a.gm_tau_s, a.rrw))
            ax.loglog(a.tau_s, fit / factor, color=color, ls="--", lw=0.8)
            ax.plot([a.tau_min_s], [a.bias_instability * FLICKER_FACTOR / factor], "o", color=color, ms=4)
        ax.axvline(1.0, color="0.6", lw=0.6)
        ax.axvline(3.0, color="0.6", lw=0.6, ls=":")
        ax.set_xlabel("averaging time τ [s]")
        ax.set_ylabel(f"Allan deviation, {label}")
        ax.grid(True, which="both", lw=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(title="axis (dashed: model fit)")
        else:
            ax.text(0.5, 0.5, "noiseless channels", transform=ax.transAxes, ha="center")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def allan_command(csv_path, out_dir) -> dict:
    """``aidnav allan IMU.csv --out DIR``: analyse a static IMU log, write a plot and a sensor snippet.

    Writes ``DIR/allan.png`` and ``DIR/imu_allan.toml`` (``ImuConfig`` keys) and prints the
    ARW/VRW, bias instability and RRW of each axis.

    Raises
    ------
    DataError
        Unreadable CSV (see :func:`aidnav.io.export.read_sensor_csv`) or unusable log (see
        :func:`analyse_imu`).

    Returns
    -------
    dict
        ``rate_hz``, ``duration_s``; ``accel`` and ``gyro``, each a dict of per-axis lists in
        datasheet units (see :func:`readings`: ``white``, ``bias_instability``, ``tau_min_s``,
        ``rrw``, ``gm_sigma``, ``gm_tau_s``); ``keys`` (the snippet's keys); the paths ``plot``
        and ``toml``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result = analyse_imu(read_sensor_csv(csv_path, kind="imu"), source=str(csv_path))
    plot_path, toml_path = out / "allan.png", out / "imu_allan.toml"
    plot_allan(result, plot_path)
    toml_path.write_text(_toml_snippet(result, Path(csv_path).name))

    values = readings(result)
    print(f"{csv_path}: {result.duration_s:.1f} s at {result.rate_hz:.6g} Hz")
    for triad, white in (("accel", "VRW"), ("gyro", "ARW")):
        v, u = values[triad], {attr: unit for attr, (_, _, unit) in _READINGS[triad].items()}
        for j, axis in enumerate("xyz"):
            print(
                f"  {triad} {axis}: {white} {v['white'][j]:.4g} {u['white']}, bias instability "
                f"{v['bias_instability'][j]:.4g} {u['bias_instability']} (tau {v['tau_min_s'][j]:.3g} s), "
                f"RRW {v['rrw'][j]:.4g} {u['rrw']}"
            )
    print(f"  plot: {plot_path}\n  sensor keys: {toml_path}")
    return {
        "rate_hz": result.rate_hz,
        "duration_s": result.duration_s,
        **values,
        "keys": sensor_keys(result),
        "plot": str(plot_path),
        "toml": str(toml_path),
    }
