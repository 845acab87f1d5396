"""Measurement models of the error-state EKF: position fixes and barometric height.

Each model turns one measurement and the nominal (INS) state into the linear error
measurement of :mod:`aidnav.estimation.kalman`: ``z = predicted - measured = H x + v``,
``v ~ N(0, R)``, with the error state ``x`` of :mod:`aidnav.estimation.states`
(``dr = r_hat - r`` in ECEF; a sensor block is the error *not yet compensated*).

Time alignment
--------------
A measurement taken at ``t`` is processed at the IMU sample ``t_k`` nearest to it; the
nominal position is carried to the measurement time with the nominal velocity,
``r_hat(t) = r_hat_k + v_hat_k (t - t_k)``. The error of that extrapolation is second order
(``a dt^2 / 2``: 1 mm for 0.01 s at 20 m/s^2), and ``dr(t) = dr_k + dv_k dt`` is
approximated by ``dr_k`` (``dv dt``, sub-millimetre), so ``H`` keeps only the position block.

Position fix
------------
``r_fix = r + C_en n_n`` with ``n_n ~ N(0, diag(sigma_n^2))`` in the local north-east-down
frame of the fix, so ``z = r_hat(t) - r_fix``, ``H = [I 0 ...]`` and
``R = C_en diag(sigma_n^2) C_ne`` (the NED variances rotated to ECEF).

Barometric height
-----------------
``h_baro = h(r) + b + w``. The nominal prediction is ``h(r_hat(t)) + b_hat``, so
``z = h(r_hat) + b_hat - h_baro = u^T dr - x_b - w`` to first order, where
``u = d h / d r_e`` is the unit ellipsoid normal (local up) at ``r_hat`` (the gradient of the
geodetic height is exactly the normal through the point) and ``x_b = b - b_hat`` the
``baro_bias`` state. Without a ``baro_bias`` block the row has only the position part.

Gradient-map matching is not modelled here (no scenario supplies a gradient map yet).
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

from aidnav import earth
from aidnav.errors import DataError, field_error
from aidnav.estimation.states import StateLayout

MIN_SIGMA_M = 1e-3
"""Smallest measurement standard deviation used [m]: an error-free simulated sensor still
gets a positive-definite ``R`` (1 mm, far below any modelled error)."""

AID_CODES = {"fix": 0, "baro": 1}
"""Integer code of each measurement kind in the results arrays."""


@dataclass(frozen=True, eq=False)
class Measurement:
    """One linearised measurement ``z = H x + v``, ``v ~ N(0, R)``.

    Attributes
    ----------
    kind : {"fix", "baro"}
    t_s : float
        Measurement time [s].
    z : (m,) ndarray
        Error measurement, predicted minus measured [m].
    H : (m, n) ndarray
    R : (m, m) ndarray
    """

    kind: str
    t_s: float
    z: np.ndarray
    H: np.ndarray
    R: np.ndarray


_E2 = earth.F * (2.0 - earth.F)


def geodetic(r_e) -> tuple[float, float, float]:
    """WGS84 latitude, longitude [rad] and ellipsoidal height [m] of one ECEF point [m].

    Fixed-point iteration ``lat = atan2(z, p (1 - e^2 N / (N + h)))``, whose error shrinks
    by about ``e^2`` per pass: six passes reach 1e-13 rad from the geocentric start for any
    height from -10 to 100 km. A scalar version of :func:`aidnav.frames.ecef_to_geodetic`
    (pymap3d) without its per-call overhead (this is called for every measurement).
    """
    x, y, z = (float(c) for c in r_e)
    p = math.hypot(x, y)
    lon = math.atan2(y, x)
    lat = math.atan2(z, p * (1.0 - _E2))
    h = 0.0
    for _ in range(6):
        s = math.sin(lat)
        N = earth.A_M / math.sqrt(1.0 - _E2 * s * s)
        h = p / math.cos(lat) - N if abs(lat) < 0.78 else z / s - N * (1.0 - _E2)
        lat = math.atan2(z, p * (1.0 - _E2 * N / (N + h)))
    s = math.sin(lat)
    N = earth.A_M / math.sqrt(1.0 - _E2 * s * s)
    h = p / math.cos(lat) - N if abs(lat) < 0.78 else z / s - N * (1.0 - _E2)
    return lat, lon, h


def _C_en(r_e) -> np.ndarray:
    lat, lon, _ = geodetic(r_e)
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    return np.array([[-sl * co, -so, -cl * co], [-sl * so, co, -cl * so], [cl, 0.0, -sl]])


def _at_time(r_hat_e, v_hat_e, dt_s: float) -> np.ndarray:
    r, v = np.asarray(r_hat_e, dtype=float), np.asarray(v_hat_e, dtype=float)
    if r.shape != (3,) or v.shape != (3,) or not (np.isfinite(r).all() and np.isfinite(v).all() and np.isfinite(dt_s)):
        raise DataError(f"measurement: expected a finite nominal r_e, v_e (3,) and dt_s, got {r!r}, {v!r}, {dt_s!r}")
    return r + v * dt_s


def position_fix(layout: StateLayout, t_s: float, r_hat_e, v_hat_e, dt_s: float, r_fix_e, sigma_n_m) -> Measurement:
    """Linearised position fix.

    Parameters
    ----------
    layout : StateLayout
    t_s : float
        Fix time [s].
    r_hat_e, v_hat_e : (3,) array_like
        Nominal position [m] and velocity [m/s] at the IMU sample processing the fix, ECEF.
    dt_s : float
        Fix time minus that sample's time [s].
    r_fix_e : (3,) array_like
        Measured position [m], ECEF.
    sigma_n_m : (3,) array_like
        One-sigma error per local north, east, down axis [m] (floored at :data:`MIN_SIGMA_M`).

    Returns
    -------
    Measurement
        ``z = r_hat(t) - r_fix`` (3,), ``H`` on the ``pos`` block, ``R`` in ECEF.
    """
    r_fix = np.asarray(r_fix_e, dtype=float)
    sigma = np.asarray(sigma_n_m, dtype=float)
    if r_fix.shape != (3,) or not np.isfinite(r_fix).all():
        raise field_error("fix.r_e", "a finite (3,) position [m]", r_fix_e, DataError)
    if sigma.shape != (3,) or not np.isfinite(sigma).all() or (sigma < 0).any():
        raise field_error("fix.sigma_n_m", "three finite sigmas >= 0 [m]", sigma_n_m, DataError)
    r_hat = _at_time(r_hat_e, v_hat_e, dt_s)
    C = _C_en(r_fix)
    R = C @ np.diag(np.maximum(sigma, MIN_SIGMA_M) ** 2) @ C.T
    H = np.zeros((3, layout.size))
    H[:, layout.slice("pos")] = np.eye(3)
    return Measurement("fix", float(t_s), r_hat - r_fix, H, 0.5 * (R + R.T))


def up_direction(r_e) -> np.ndarray:
    """Unit ellipsoid normal (local up) at ``r_e`` [m], ECEF: the gradient ``d h / d r_e``."""
    return -_C_en(np.asarray(r_e, dtype=float))[:, 2]


def baro_height(
    layout: StateLayout, t_s: float, r_hat_e, v_hat_e, dt_s: float, h_baro_m: float, sigma_m: float, bias_hat_m: float = 0.0
) -> Measurement:
    """Linearised barometric height.

    Parameters
    ----------
    layout : StateLayout
    t_s : float
        Sample time [s].
    r_hat_e, v_hat_e : (3,) array_like
        Nominal position [m] and velocity [m/s] at the processing IMU sample, ECEF.
    dt_s : float
        Sample time minus the processing sample's time [s].
    h_baro_m : float
        Measured height above the ellipsoid [m].
    sigma_m : float
        White-noise standard deviation of one sample [m] (floored at :data:`MIN_SIGMA_M`).
    bias_hat_m : float
        Bias compensation the filter has accumulated [m] (fed back from ``baro_bias``).

    Returns
    -------
    Measurement
        ``z = h(r_hat) + b_hat - h_baro`` (1,), ``H = [u^T ... -1]``, ``R = sigma^2``.
    """
    if not (np.isfinite(h_baro_m) and np.isfinite(sigma_m) and sigma_m >= 0 and np.isfinite(bias_hat_m)):
        raise field_error("baro", "a finite height, bias and sigma >= 0 [m]", (h_baro_m, sigma_m, bias_hat_m), DataError)
    r_hat = _at_time(r_hat_e, v_hat_e, dt_s)
    h_hat = geodetic(r_hat)[2]
    H = np.zeros((1, layout.size))
    H[0, layout.slice("pos")] = up_direction(r_hat)
    if "baro_bias" in layout:
        H[0, layout.slice("baro_bias")] = -1.0
    z = np.array([h_hat + bias_hat_m - h_baro_m])
    return Measurement("baro", float(t_s), z, H, np.array([[max(sigma_m, MIN_SIGMA_M) ** 2]]))
