"""Sampling clock: the instants at which a sensor really samples, against the times it tags.

### True and tagged times

A sensor of nominal rate ``f`` tags its ``k``-th sample ``t_tag[k] = t0 + k / f`` (the time
written into its record and used by every estimator). Its clock is imperfect, so the sample
is really taken at ``t_true[k]``:

```text
t_true[0] = t0 + offset_s
t_true[k] = t_true[k-1] + 1/f + interval_bias_s + interval_jitter_s * w_k,  w_k ~ N(0, 1)
```

``interval_bias_s`` is a constant error of each interval (a rate error: the time error grows
linearly), ``interval_jitter_s`` the standard deviation of each interval's random error (the
report's Simulation I gives the interval a variance; here it is white per interval, so the
time error ``t_true - t_tag`` is a random walk of ``interval_jitter_s * sqrt(k)``), and
``offset_s`` a constant latency. (The report's Simulation I, Table 2, gives ``Delta t = 0.1 s``
a variance of ``0.001 s^2``: an uncertainty of the one interval used in a single-step
covariance propagation, a third of the interval itself. As a physical per-sample jitter it
would reverse the order of samples, so it belongs to the covariance study, not here.) The pipeline evaluates the truth at ``t_true`` and stores the
samples under ``t_tag``: the time tags carry the clock error.

### Monotonicity

Every true interval must stay positive: the mean interval ``1/f + interval_bias_s`` must exceed
six jitter sigmas (else ``aidnav.errors.ConfigError``), and the rare draw below a
thousandth of the mean interval (probability below 1e-9 per sample) is clipped to it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from aidnav.errors import ConfigError, DataError
from aidnav.records import FrozenArrays

if TYPE_CHECKING:  # annotations only: the model reads the section's fields
    from aidnav.io.schema_aiding import ClockConfig

_MIN_SIGMAS = 6.0
_FLOOR = 1e-3


@dataclass(frozen=True, eq=False)
class SampleTimes(FrozenArrays):
    """Sample instants of one sensor.

    Attributes
    ----------
    t_tag_s : (n,) times the sensor writes into its record [s] (a regular grid)
    t_true_s : (n,) instants at which the sensor really sampled [s] (strictly increasing)
    """

    t_tag_s: np.ndarray
    t_true_s: np.ndarray

    @property
    def error_s(self) -> np.ndarray:
        """Clock error ``t_true - t_tag`` [s]."""
        return self.t_true_s - self.t_tag_s


def sample_times(t0_s: float, t1_s: float, rate_hz: float, params: ClockConfig, rng: np.random.Generator) -> SampleTimes:
    """Tagged and true sample instants of a sensor over ``[t0_s, t1_s]`` (module notes give the model).

    Samples whose true instant falls outside ``[t0_s, t1_s]`` (where the truth is defined)
    are dropped, together with their tags.

    Parameters
    ----------
    t0_s, t1_s : float
        Span of the truth [s], ``t1_s >= t0_s``.
    rate_hz : float
        Nominal sample rate [Hz], > 0.
    params : ClockConfig
        Clock errors; ``params.enabled = False`` gives ``t_true == t_tag``.
    rng : numpy.random.Generator
        The stage's generator; one draw of (n,) standard normals when enabled.

    Returns
    -------
    SampleTimes
    """
    t0_s, t1_s, rate_hz = float(t0_s), float(t1_s), float(rate_hz)
    for name, v in (("t0_s", t0_s), ("t1_s", t1_s), ("rate_hz", rate_hz)):
        if not np.isfinite(v):
            raise DataError(f"{name}: expected a finite value, got {v!r}")
    if not rate_hz > 0.0:
        raise ConfigError(f"rate_hz: expected > 0, got {rate_hz!r}")
    if t1_s < t0_s:
        raise DataError(f"t1_s: expected >= t0_s = {t0_s!r}, got {t1_s!r}")
    dt_s = 1.0 / rate_hz
    n = int(np.floor((t1_s - t0_s) * rate_hz + 1e-9)) + 1
    t_tag = t0_s + np.arange(n) * dt_s
    if not params.enabled:
        return SampleTimes(t_tag, t_tag)
    mean_interval = dt_s + params.interval_bias_s
    if not mean_interval > _MIN_SIGMAS * params.interval_jitter_s:
        raise ConfigError(
            f"clock.interval_jitter_s: expected < (1/rate_hz + interval_bias_s) / {_MIN_SIGMAS:g} = "
            f"{mean_interval / _MIN_SIGMAS!r} s at {rate_hz!r} Hz, got {params.interval_jitter_s!r}"
        )
    intervals = np.maximum(mean_interval + params.interval_jitter_s * rng.standard_normal(n), _FLOOR * mean_interval)
    intervals[0] = 0.0
    t_true = t0_s + params.offset_s + np.cumsum(intervals)
    keep = (t_true >= t0_s) & (t_true <= t1_s)
    return SampleTimes(t_tag[keep], t_true[keep])
