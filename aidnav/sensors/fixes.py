"""Position fixes: the truth position sampled at fix times, with NED noise, outages and outliers.

### Model

Fix times ``t_k = t_0 + k * interval_s`` inside the truth span (``interval_s = 0``: the
single fix ``t_0``), minus those inside an outage window ``start_s <= t < end_s`` (scenario
time, the time scale of the truth). At each fix

``r_fix_e = r_e(t_k) + C_en(lat, lon) (n_n + o_n)``

with ``n_n ~ N(0, diag(sigma_n^2, sigma_e^2, sigma_d^2))`` and, with probability
``outlier_probability``, ``o_n`` of length ``outlier_m`` in a uniformly random direction
(else 0). ``r_e(t_k)`` is interpolated from the truth by the cubic Hermite polynomial of
position and velocity when ``t_k`` is not a truth sample. The reported ``sigma_n_m`` is the
nominal sigma: outliers are what a receiver does not announce.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from aidnav.errors import DataError
from aidnav.frames import C_en, ecef_to_geodetic
from aidnav.records import GnssVelocity, PositionFixes, Trajectory

if TYPE_CHECKING:  # annotations only: the model reads the section's fields
    from aidnav.io.schema_aiding import FixesConfig


def hermite_position(truth: Trajectory, t_s) -> np.ndarray:
    """Truth position at ``t_s`` [s] by cubic Hermite interpolation of ``r_e`` and ``v_e`` [m], ECEF.

    Exact at the truth samples; ``O(dt^4)`` between them. Times outside the truth span raise.
    """
    return _hermite(truth, t_s, derivative=False)


def hermite_velocity(truth: Trajectory, t_s) -> np.ndarray:
    """Truth velocity at ``t_s`` [s], the derivative of :func:`hermite_position` [m/s], ECEF (``O(dt^3)``)."""
    return _hermite(truth, t_s, derivative=True)


def _hermite(truth: Trajectory, t_s, derivative: bool) -> np.ndarray:
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    t0, t1 = float(truth.t_s[0]), float(truth.t_s[-1])
    if ((t < t0) | (t > t1)).any():
        raise DataError(f"t_s: expected times inside the truth span [{t0!r}, {t1!r}] s, got {float(t[(t < t0) | (t > t1)][0])!r}")
    if len(truth) == 1:
        return np.repeat(truth.v_e if derivative else truth.r_e, len(t), axis=0)
    k = np.clip(np.searchsorted(truth.t_s, t, side="right") - 1, 0, len(truth) - 2)
    h = truth.t_s[k + 1] - truth.t_s[k]
    s = ((t - truth.t_s[k]) / h)[:, None]
    h = h[:, None]
    if derivative:  # d/dt of the basis below, times h
        h00, h10, h01, h11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, 6 * s - 6 * s**2, 3 * s**2 - 2 * s
    else:
        h00, h10, h01, h11 = (1 + 2 * s) * (1 - s) ** 2, s * (1 - s) ** 2, s**2 * (3 - 2 * s), s**2 * (s - 1)
    out = h00 * truth.r_e[k] + h10 * h * truth.v_e[k] + h01 * truth.r_e[k + 1] + h11 * h * truth.v_e[k + 1]
    if derivative:
        out = out / h
    exact = s[:, 0] == 0.0
    out[exact] = (truth.v_e if derivative else truth.r_e)[k[exact]]
    return out


def simulate_gnss_velocity(truth: Trajectory, t_s: np.ndarray, sigma_mps, rng: np.random.Generator):
    """Simulated receiver velocities at the fix epochs ``t_s``: the truth velocity plus NED white noise.

    Parameters
    ----------
    truth : Trajectory
    t_s : (m,) ndarray
        Epochs [s] (those of the fixes).
    sigma_mps : float or (3,) array_like
        One-sigma per north, east, down axis [m/s].
    rng : numpy.random.Generator

    Returns
    -------
    aidnav.records.GnssVelocity
    """
    v_e = hermite_velocity(truth, t_s)
    lat, lon, _ = ecef_to_geodetic(hermite_position(truth, t_s))
    sigma = np.broadcast_to(np.asarray(sigma_mps, dtype=float), (len(t_s), 3))
    v_n = np.einsum("nji,nj->ni", C_en(lat, lon), v_e) + rng.standard_normal((len(t_s), 3)) * sigma
    return GnssVelocity(np.asarray(t_s, dtype=float), v_n, np.array(sigma))


def fix_times(t0_s: float, t1_s: float, params: FixesConfig) -> np.ndarray:
    """Fix instants in ``[t0_s, t1_s]`` [s] after removing the outage windows."""
    if params.interval_s == 0.0:
        t = np.array([t0_s])
    else:
        t = t0_s + params.interval_s * np.arange(int(np.floor((t1_s - t0_s) / params.interval_s + 1e-9)) + 1)
    keep = np.ones(len(t), dtype=bool)
    for start, end in params.outages_s:
        keep &= ~((t >= start) & (t < end))
    return t[keep]


def simulate_fixes(truth: Trajectory, params: FixesConfig, rng: np.random.Generator, span_s: tuple[float, float] | None = None) -> tuple[PositionFixes, np.ndarray]:
    """Simulated position fixes along the truth (module notes give the model).

    Parameters
    ----------
    truth : Trajectory
        True trajectory (only ``t_s``, ``r_e``, ``v_e`` are used).
    params : FixesConfig
    rng : numpy.random.Generator
        The stage's generator; draws are noise (m, 3), outlier flags (m,), outlier directions (m, 3).
    span_s : (float, float), optional
        Start and end [s] of the record the fixes fall in, by default the span of ``truth``;
        with it ``truth`` need only hold the samples around the fix times.

    Returns
    -------
    fixes : PositionFixes
        Fix times, measured ECEF positions and the nominal sigma per NED axis.
    outlier_mask : (m,) bool ndarray
        Which fixes are outliers.
    """
    t0_s, t1_s = (float(truth.t_s[0]), float(truth.t_s[-1])) if span_s is None else span_s
    t = fix_times(t0_s, t1_s, params)
    m = len(t)
    r_true = hermite_position(truth, t)
    sigma = np.broadcast_to(np.asarray(params.sigma_m, dtype=float), (m, 3))
    noise_n = rng.standard_normal((m, 3)) * sigma
    outlier = rng.random(m) < params.outlier_probability
    direction = rng.standard_normal((m, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    noise_n += np.where(outlier[:, None], params.outlier_m * direction, 0.0)
    lat, lon, _ = ecef_to_geodetic(r_true)
    r_e = r_true + np.einsum("nij,nj->ni", C_en(lat, lon), noise_n)
    return PositionFixes(t_s=t, r_e=r_e, sigma_n_m=np.array(sigma)), outlier
