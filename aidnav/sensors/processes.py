"""Seeded random error processes shared by every sensor model.

Every generator takes a :class:`numpy.random.Generator`, a sample count ``n`` and the
sample interval ``dt_s`` [s] and returns a time-first array of shape ``(n, *shape)``.
The discretisations are exact for the continuous-time models they name, so the
statistics do not depend on the sample rate.
"""

from __future__ import annotations

import numba
import numpy as np

from aidnav.errors import ConfigError, DataError


def _non_negative(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if not np.isfinite(a).all() or (a < 0).any():
        raise ConfigError(f"{name}: expected finite values >= 0, got {value!r}")
    return a


def _positive(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if not np.isfinite(a).all() or (a <= 0).any():
        raise ConfigError(f"{name}: expected finite values > 0, got {value!r}")
    return a


def sample_interval_s(t_s: np.ndarray, rate_hz: float, record: str) -> float:
    """The interval ``1 / rate_hz`` [s] the error processes use, checked against the samples.

    Raises
    ------
    DataError
        The median interval of ``t_s`` differs from ``1 / rate_hz`` by more than 1 %.
    """
    dt_s = 1.0 / rate_hz
    if len(t_s) >= 2:
        dt_median = float(np.median(np.diff(t_s)))
        if abs(dt_median / dt_s - 1.0) > 0.01:
            raise DataError(f"{record}.t_s: expected a sample interval of {dt_s!r} s (rate_hz), got {dt_median!r} s")
    return dt_s


def white_noise(rng: np.random.Generator, n: int, density, dt_s: float, shape=(3,)) -> np.ndarray:
    """White noise of density ``density`` [unit*sqrt(s)], averaged over each sample interval.

    A sample has standard deviation ``density / sqrt(dt_s)``; its integral is a random walk
    growing as ``density * sqrt(t)`` (angle/velocity random walk of an IMU).
    """
    d = _non_negative("white noise density", density)
    return rng.standard_normal((n, *shape)) * (d / np.sqrt(dt_s))


def random_walk(rng: np.random.Generator, n: int, density, dt_s: float, shape=(3,), x_prev=None) -> np.ndarray:
    """Random walk of white-noise driving density ``density`` [unit/sqrt(s)], starting at 0.

    ``x[k] = x[k-1] + density * sqrt(dt_s) * w[k]``, so ``var x(t) = density**2 * t``. With
    ``x_prev`` (the last value of the previous chunk) the walk goes on from it: chunks drawn
    one after the other from one generator equal the whole walk bit for bit.
    """
    d = _non_negative("random walk density", density)
    steps = rng.standard_normal((n, *shape)) * (d * np.sqrt(dt_s))
    if n:
        steps[0] = 0.0 if x_prev is None else steps[0] + x_prev
    return np.cumsum(steps, axis=0)


def gauss_markov(rng: np.random.Generator, n: int, sigma, tau_s, dt_s: float, shape=(3,), x_prev=None) -> np.ndarray:
    """Stationary first-order Gauss-Markov process of standard deviation ``sigma``.

    ``x[k] = phi x[k-1] + sigma sqrt(1 - phi**2) w[k]`` with ``phi = exp(-dt_s / tau_s)``:
    the exact discretisation of ``dx/dt = -x/tau + w`` with the stationary initial state,
    autocorrelation ``sigma**2 exp(-|lag|/tau)``. With ``x_prev`` (the last value of the
    previous chunk) the process goes on from it: chunks drawn one after the other from one
    generator equal the whole process bit for bit.
    """
    s = np.broadcast_to(_non_negative("Gauss-Markov sigma", sigma), shape)
    tau = np.broadcast_to(_positive("Gauss-Markov tau_s", tau_s), shape)
    phi = np.exp(-dt_s / tau)
    w = rng.standard_normal((n, *shape))
    drive = w * (s * np.sqrt(1.0 - phi**2))
    if n:
        drive[0] = w[0] * s if x_prev is None else drive[0] + phi * x_prev
    return _ar1(drive.reshape(n, -1), phi.reshape(-1)).reshape(n, *shape)


@numba.njit(cache=True)
def _ar1(drive: np.ndarray, phi: np.ndarray) -> np.ndarray:
    out = np.empty_like(drive)
    out[0] = drive[0]
    for k in range(1, drive.shape[0]):
        out[k] = phi * out[k - 1] + drive[k]
    return out


def quantize(x: np.ndarray, step, carry: np.ndarray | None = None) -> np.ndarray:
    """Quantise a time series with remainder carry (what an IMU's pulse output does).

    Each sample is rounded to a multiple of ``step``; the rounding remainder is carried into
    the next sample, so the running sum of the output never departs from the running sum
    of the input by more than ``step / 2``. ``step = 0`` returns ``x`` unchanged. ``carry``
    (shape ``x.shape[1:]``, zeros at the start of the series) is the remainder carried in
    from the previous chunk and is updated in place to the one carried out.
    """
    q = np.broadcast_to(_non_negative("quantization step", step), x.shape[1:]).astype(float)
    if not q.any():
        return np.array(x, dtype=float)
    flat = np.ascontiguousarray(x, dtype=float).reshape(x.shape[0], -1)
    c = np.zeros(flat.shape[1]) if carry is None else carry.reshape(-1)
    return _carry_quantize(flat, q.reshape(-1), c).reshape(x.shape)


@numba.njit(cache=True)
def _carry_quantize(x: np.ndarray, q: np.ndarray, carry: np.ndarray) -> np.ndarray:
    out = np.empty_like(x)
    for k in range(x.shape[0]):
        for j in range(x.shape[1]):
            if q[j] == 0.0:
                out[k, j] = x[k, j]
                continue
            v = x[k, j] + carry[j]
            out[k, j] = np.round(v / q[j]) * q[j]
            carry[j] = v - out[k, j]
    return out
