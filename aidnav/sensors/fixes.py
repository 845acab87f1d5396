"""Position fixes: the truth position sampled at fix times, with NED noise, outages and outliers.

Model
-----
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

import numpy as np

from aidnav.errors import DataError
from aidnav.frames import C_en, ecef_to_geodetic
from aidnav.io.schema_aiding import FixesConfig
from aidnav.records import PositionFixes, Trajectory


def hermite_position(truth: Trajectory, t_s) -> np.ndarray:
    """Truth position at ``t_s`` [s] by cubic Hermite interpolation of ``r_e`` and ``v_e`` [m], ECEF.

    Exact at the truth samples; ``O(dt^4)`` between them. Times outside the truth span raise.
    """
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    t0, t1 = float(truth.t_s[0]), float(truth.t_s[-1])
    if ((t < t0) | (t > t1)).any():
        raise DataError(f"t_s: expected times inside the truth span [{t0!r}, {t1!r}] s, got {float(t[(t < t0) | (t > t1)][0])!r}")
    if len(truth) == 1:
        return np.repeat(truth.r_e, len(t), axis=0)
    k = np.clip(np.searchsorted(truth.t_s, t, side="right") - 1, 0, len(truth) - 2)
    h = truth.t_s[k + 1] - truth.t_s[k]
    s = ((t - truth.t_s[k]) / h)[:, None]
    h = h[:, None]
    h00 = (1 + 2 * s) * (1 - s) ** 2
    h10 = s * (1 - s) ** 2
    h01 = s**2 * (3 - 2 * s)
    h11 = s**2 * (s - 1)
    r = h00 * truth.r_e[k] + h10 * h * truth.v_e[k] + h01 * truth.r_e[k + 1] + h11 * h * truth.v_e[k + 1]
    exact = s[:, 0] == 0.0
    r[exact] = truth.r_e[k[exact]]
    return r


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


def simulate_fixes(truth: Trajectory, params: FixesConfig, rng: np.random.Generator) -> tuple[PositionFixes, np.ndarray]:
    """Simulated position fixes along the truth (module notes give the model).

    Parameters
    ----------
    truth : Trajectory
        True trajectory (only ``t_s``, ``r_e``, ``v_e`` are used).
    params : FixesConfig
    rng : numpy.random.Generator
        The stage's generator; draws are noise (m, 3), outlier flags (m,), outlier directions (m, 3).

    Returns
    -------
    fixes : PositionFixes
        Fix times, measured ECEF positions and the nominal sigma per NED axis.
    outlier_mask : (m,) bool ndarray
        Which fixes are outliers.
    """
    t = fix_times(float(truth.t_s[0]), float(truth.t_s[-1]), params)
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
