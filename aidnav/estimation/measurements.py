"""Measurement models of the error-state EKF: position fixes, barometric height, gradient-map matching.

Each model turns one measurement and the nominal (INS) state into the linear error
measurement of ``aidnav.estimation.kalman``: ``z = predicted - measured = H x + v``,
``v ~ N(0, R)``, with the error state ``x`` of ``aidnav.estimation.states``
(``dr = r_hat - r`` in ECEF; a sensor block is the error *not yet compensated*).

### Time alignment

A measurement taken at ``t`` is processed at the IMU sample ``t_k`` nearest to it; the
nominal position is carried to the measurement time with the nominal velocity,
``r_hat(t) = r_hat_k + v_hat_k (t - t_k)``. The error of that extrapolation is second order
(``a dt^2 / 2``: 1 mm for 0.01 s at 20 m/s^2), and ``dr(t) = dr_k + dv_k dt`` is
approximated by ``dr_k`` (``dv dt``, sub-millimetre), so ``H`` keeps only the position block.

### Position fix

The fix is of the antenna at the lever arm ``l_b`` (body axes) from the navigation point:
``r_fix = r + C_eb l_b + C_en n_n`` with ``n_n ~ N(0, diag(sigma_n^2))`` in the local
north-east-down frame of the fix. The prediction is ``r_hat(t) + C_hat_eb l_b``, and with
``C_hat = (I - [psi x]) C`` (``aidnav.estimation.error_model``)
``C_hat l - C l = -psi x (C l) = [(C l) x] psi``, so ``z = r_hat(t) + C_hat l - r_fix``,
``H = [I 0 [l_e x] ...]`` (``l_e = C_hat_eb l_b``) and
``R = C_en diag(sigma_n^2) C_ne`` (the NED variances rotated to ECEF). A zero lever arm
(the default) gives ``H = [I 0 0 ...]``.

### Barometric height

``h_baro = h(r) + b + w``. The nominal prediction is ``h(r_hat(t)) + b_hat``, so
``z = h(r_hat) + b_hat - h_baro = u^T dr - x_b - w`` to first order, where
``u = d h / d r_e`` is the unit ellipsoid normal (local up) at ``r_hat`` (the gradient of the
geodetic height is exactly the normal through the point) and ``x_b = b - b_hat`` the sum of
the ``baro_bias`` and ``baro_bias_instability`` states present (each with ``-1``). Without
them the row has only the position part.

### Gradient-map matching

The gradiometer's tensors, freed of the rotation terms exactly as the gradiometer gravity
source does it (``aidnav.ins.GradiometerGravity``: symmetric part, plus ``Omega_ib^2``
from the gyros for a body-fixed unit), are averaged over windows of ``window_s``
(``gradient_windows``) in their carrier frame c (ECI for a stabilised unit; for a
body-fixed unit the body axes at the window's mean time ``t``, each sample rotated there
with the gyro-integrated attitude change, ``GyroAttitude``); the window's mean tensor
``T_c`` is time-tagged with ``t``. It is compared with the map (``aidnav.gravity.gradient_map.GradientMap``)
at the nominal position:

```text
z = P(Gamma_map(r_hat(t))) - P(C_hat_ec T_c C_hat_ce)
  = P(dGamma/dr . dr) + P([psi x] Gamma - Gamma [psi x]) - P(C_em B_m C_me) + v
```

``P`` takes the five independent components ``xx, xy, xz, yy, yz`` (ECEF axes) of the
trace-free part (the tensor is symmetric and, in free air, trace-free: the sixth
component and the trace carry no information). The attitude term exists only for a
body-fixed unit (``C_hat_ec = C_hat_eb(t)``; ``C_ec = C_ei(t)`` of a stabilised unit does
not depend on the INS), and the columns ``-P(C_em E_c C_me)`` of each gradiometer bias
block the layout has (``gradiometer_bias``, ``gradiometer_bias_instability``; ``E_c`` the
unit trace-free tensors of the components).
``R = L_em (S S^T / T_w) L_em^T + k sigma_map^2 L_en L_en^T``: the gradiometer white noise
(``n = S w`` per unit time, ``aidnav.estimation.error_model.ErrorModelParams``)
averaged over the window's ``T_w = n_samples / rate`` seconds, and the map error,
``sigma_map`` per independent NED component, each mapped to the ECEF components by the
linear maps ``L`` of ``component_map``. The map error is not white along the track:
interpolated node errors are correlated over about one node spacing ``D``
(``GradientMap.spacing_m``), which ``k = max(1, D / (|v| T_w))`` windows share, so its
variance is counted ``k`` times in each of them (a correlated error averaged over ``k``
measurements carries the information of one). Without this the filter is overconfident
(1 E map error, 1 km nodes, 250 m/s: 7 % of the horizontal errors beyond 3 sigma instead of
under 1 %).

Approximations. (1) The samples of a window are averaged in one frame fixed to the
inertial space (the rotation of the Earth over half a window, 4e-5 rad, is first order
and cancels over the window), so a body-fixed unit's roll-in of a turn does not bias the
mean (averaging in the turning body axes would: 20 E for a 25 deg roll in 5 s); the
position moves linearly over the window, so the map at the mean position is the window
mean to second order. (2) Neglected correlation: with
gradiometer gravity the same samples drive the ``gravity`` error state (its process
noise is the gradiometer white noise over the same interval), so the measurement noise
is correlated with the process noise of the preceding propagation, ``E[v w^T] != 0``;
the filter treats them as independent. (3) Map errors are spatially correlated (over
about one grid spacing, a few seconds of flight); the variance inflation ``k`` above stands
in for a map-error state. (4) An uncompensated gradiometer bias without a ``gradiometer_bias``
block is not in ``R``: give the block, or raise the map sigma to cover it.
"""

from __future__ import annotations

from dataclasses import dataclass

import math
from collections.abc import Callable

import numba
import numpy as np

from aidnav import earth, frames
from aidnav.errors import DataError, field_error
from aidnav.estimation.states import BARO_BIAS_BLOCKS, GRADIENT_COMPONENTS, GRADIOMETER_BIAS_BLOCKS, GYRO_BIAS_BLOCKS, StateLayout
from aidnav.gravity.gradiometer_floats import common_calibration_sensitivity
from aidnav.units import EOTVOS

_CALIBRATION = common_calibration_sensitivity()

MIN_SIGMA_M = 1e-3
"""Smallest measurement standard deviation used [m]: an error-free simulated sensor still
gets a positive-definite ``R`` (1 mm, far below any modelled error)."""

MIN_SIGMA_GRADIENT = 1e-3 * EOTVOS
"""Smallest gradient-component standard deviation used [1/s^2] (1 mE), for a positive-definite ``R``."""

@dataclass(frozen=True, eq=False)
class Measurement:
    """One linearised measurement ``z = H x + v``, ``v ~ N(0, R)``.

    Attributes
    ----------
    kind : str
        Name of the aid (:data:`aidnav.estimation.aids.AID_CODES`).
    t_s : float
        Measurement time [s].
    z : (m,) ndarray
        Error measurement, predicted minus measured [m] ([1/s^2] for ``gradient_map``).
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


def position_fix(
    layout: StateLayout, t_s: float, r_hat_e, v_hat_e, dt_s: float, r_fix_e, sigma_n_m, C_hat_eb=None, lever_arm_b_m=None
) -> Measurement:
    """Linearised position fix of an antenna at a lever arm from the navigation point.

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
        Measured antenna position [m], ECEF.
    sigma_n_m : (3,) array_like
        One-sigma error per local north, east, down axis [m] (floored at :data:`MIN_SIGMA_M`).
    C_hat_eb : (3, 3) array_like, optional
        Nominal attitude at the processing sample; required with a non-zero lever arm.
    lever_arm_b_m : (3,) array_like, optional
        Antenna position relative to the navigation point [m], body axes (zero by default).

    Returns
    -------
    Measurement
        ``z = r_hat(t) + C_hat_eb l_b - r_fix`` (3,), ``H`` on the ``pos`` block (and on
        ``att``, ``[l_e x]``, with a lever arm), ``R`` in ECEF.
    """
    r_fix = np.asarray(r_fix_e, dtype=float)
    sigma = np.asarray(sigma_n_m, dtype=float)
    if r_fix.shape != (3,) or not np.isfinite(r_fix).all():
        raise field_error("fixes.r_e", "a finite (3,) position [m]", r_fix_e, DataError)
    if sigma.shape != (3,) or not np.isfinite(sigma).all() or (sigma < 0).any():
        raise field_error("fixes.sigma_n_m", "three finite sigmas >= 0 [m]", sigma_n_m, DataError)
    lever = np.zeros(3) if lever_arm_b_m is None else np.asarray(lever_arm_b_m, dtype=float)
    if lever.shape != (3,) or not np.isfinite(lever).all():
        raise field_error("fixes.lever_arm_b_m", "a finite (3,) lever arm [m]", lever_arm_b_m, DataError)
    C_eb = None
    if lever.any():
        C_eb = np.asarray(C_hat_eb, dtype=float) if C_hat_eb is not None else None
        if C_eb is None or C_eb.shape != (3, 3) or not np.isfinite(C_eb).all():
            raise field_error("fixes.C_hat_eb", "the nominal (3, 3) attitude with a non-zero lever arm", C_hat_eb, DataError)
    R = fix_covariance_e(r_fix[None], sigma[None])[0]
    return fix_measurement(layout, t_s, _at_time(r_hat_e, v_hat_e, dt_s), r_fix, R, C_eb, lever)


def fix_covariance_e(r_fix_e: np.ndarray, sigma_n_m: np.ndarray) -> np.ndarray:
    """ECEF covariance ``R`` (n, 3, 3) [m^2] of fixes at ``r_fix_e`` (n, 3) [m] with sigmas ``sigma_n_m`` (n, 3) [m]
    per local north, east, down axis (floored at :data:`MIN_SIGMA_M`), symmetric; checked inputs."""
    C = frames.C_en_at(r_fix_e)
    R = (C * np.maximum(sigma_n_m, MIN_SIGMA_M)[:, None, :] ** 2) @ np.swapaxes(C, 1, 2)
    return 0.5 * (R + np.swapaxes(R, 1, 2))


def fix_measurement(layout: StateLayout, t_s: float, r_hat_e: np.ndarray, r_fix_e: np.ndarray, R_e: np.ndarray, C_hat_eb, lever_arm_b_m) -> Measurement:
    """:func:`position_fix` of checked inputs: the nominal position ``r_hat_e`` at the fix time, the fix ``r_fix_e``
    and its covariance ``R_e`` (:func:`fix_covariance_e`), and with a non-zero lever arm the nominal attitude."""
    H = np.zeros((3, layout.size))
    H[:, layout.slice("pos")] = np.eye(3)
    r_hat = r_hat_e
    if lever_arm_b_m.any():
        lever_e = C_hat_eb @ lever_arm_b_m
        r_hat = r_hat + lever_e
        H[:, layout.slice("att")] = frames.skew(lever_e)
    return Measurement("fixes", float(t_s), r_hat - r_fix_e, H, R_e)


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
        Bias compensation the filter has accumulated [m] (fed back from the baro bias blocks).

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
    for name in BARO_BIAS_BLOCKS:
        if name in layout:
            H[0, layout.slice(name)] = -1.0
    z = np.array([h_hat + bias_hat_m - h_baro_m])
    return Measurement("baro", float(t_s), z, H, np.array([[max(sigma_m, MIN_SIGMA_M) ** 2]]))


# --------------------------------------------------------------------------- gradient-map matching

GRADIENT_MAP_WINDOW_S = 1.0
"""Default averaging window of the gradient-map measurement [s]."""

_UNIT_TRACE_FREE = np.zeros((5, 3, 3))
for _c, (_i, _j) in enumerate(GRADIENT_COMPONENTS):
    _UNIT_TRACE_FREE[_c, _i, _j] = _UNIT_TRACE_FREE[_c, _j, _i] = 1.0
    if _i == _j:
        _UNIT_TRACE_FREE[_c, 2, 2] = -1.0
_UNIT_TRACE_FREE.setflags(write=False)
_ROWS = np.array([i for i, _ in GRADIENT_COMPONENTS])
_COLS = np.array([j for _, j in GRADIENT_COMPONENTS])


def trace_free_components(T) -> np.ndarray:
    """Independent components ``xx, xy, xz, yy, yz`` of the trace-free part of ``T`` (..., 3, 3) -> (..., 5).

    ``T`` is taken symmetric (its upper triangle is read); the trace-free part is
    ``T - tr(T) / 3 I``.
    """
    T = np.asarray(T, dtype=float)
    tr = np.trace(T, axis1=-2, axis2=-1)[..., None] / 3.0
    return T[..., _ROWS, _COLS] - tr * (_ROWS == _COLS)


def component_map(C_ab) -> np.ndarray:
    """Linear map (5, 5) of the independent trace-free components from b to a axes.

    ``trace_free_components(C_ab X C_ab^T) = component_map(C_ab) @ trace_free_components(X)``
    for every symmetric trace-free ``X``; column ``c`` is the image of the unit tensor of
    component ``c`` (``zz = -xx - yy``).
    """
    C = np.asarray(C_ab, dtype=float)
    return trace_free_components(C @ _UNIT_TRACE_FREE @ C.T).T


@numba.njit(cache=True)
def _chain(steps):
    """``Q_0 = I``, ``Q_{k+1} = Q_k steps_k`` for ``steps`` (n - 1, 3, 3)."""
    n = steps.shape[0] + 1
    Q = np.empty((n, 3, 3))
    Q[0] = np.eye(3)
    for k in range(n - 1):
        Q[k + 1] = Q[k] @ steps[k]
    return Q


class GyroAttitude:
    """Body attitude relative to the body axes at the first gyro sample, from the gyros alone.

    ``C_{b0 b}(t)`` integrated with ``C_{k+1} = C_k Exp(phi_k)``, ``phi_k`` the trapezoid
    increment ``(omega_k + omega_{k+1}) dt / 2`` of the inertial rates (coning neglected:
    second order in the step's rotation); between samples ``C(t) = C_k Exp(phi_k (t - t_k) / dt)``.
    Only attitude *changes* over a few seconds are used (a gyro bias of 1 deg/h turns the
    body axes by 2e-6 rad in 1 s).

    Parameters
    ----------
    t_s : (n,) array_like
        Gyro sample times [s], strictly increasing.
    omega_ib_b : (n, 3) array_like
        Inertial angular rate [rad/s], body axes.
    """

    def __init__(self, t_s, omega_ib_b):
        self.t_s = np.asarray(t_s, dtype=float)
        w = np.asarray(omega_ib_b, dtype=float)
        if self.t_s.ndim != 1 or len(self.t_s) < 2 or w.shape != (len(self.t_s), 3):
            raise field_error("GyroAttitude", "times (n >= 2,) and rates (n, 3)", (self.t_s.shape, w.shape), DataError)
        self._rate = 0.5 * (w[1:] + w[:-1])
        self._Q = _chain(frames.rotvec_to_dcm(self._rate * np.diff(self.t_s)[:, None]))

    def __call__(self, t_s) -> np.ndarray:
        """``C_{b0 b}`` at times ``t_s`` (m,) inside the gyro record -> (m, 3, 3)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        k = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 2)
        return self._Q[k] @ frames.rotvec_to_dcm(self._rate[k] * (t - self.t_s[k])[:, None])


@dataclass(frozen=True, eq=False)
class GradientWindows:
    """Window means of the rotation-free gradiometer tensors in their carrier frame.

    Attributes
    ----------
    t_s : (w,) ndarray
        Mean sample time of each window [s]: the measurement time.
    T_c : (w, 3, 3) ndarray
        Mean tensor [1/s^2], carrier axes: body axes at ``t_s`` for a body-fixed unit, ECI
        for a stabilised one.
    duration_s : (w,) ndarray
        Samples in the window divided by the sampling rate [s]: the averaging time of the noise.
    samples : (w, 2) int ndarray
        First and one-past-last index of each window's samples in the input arrays.
    """

    t_s: np.ndarray
    T_c: np.ndarray
    duration_s: np.ndarray
    samples: np.ndarray


def gradient_windows(
    t_g_s, T_c, window_s: float, t_min_s: float, t_max_s: float, carrier_attitude: Callable[[np.ndarray], np.ndarray] | None = None
) -> GradientWindows:
    """Average gradiometer tensors over consecutive windows of ``window_s``.

    Parameters
    ----------
    t_g_s : (n,) array_like
        Sample times [s], strictly increasing.
    T_c : (n, 3, 3) array_like
        Rotation-free tensors at those times [1/s^2], carrier axes (the ``grad_T`` of
        :meth:`aidnav.ins.GradiometerGravity.bind`).
    window_s : float
        Window length [s], at least two sample intervals.
    t_min_s, t_max_s : float
        Span a window must lie in (the IMU record) [s]; windows reaching outside, or with
        fewer than 90 % of the samples of a full one, are dropped.
    carrier_attitude : callable, optional
        ``t (m,) -> (m, 3, 3)``: the carrier axes relative to a frame fixed in inertial space
        (a :class:`GyroAttitude` for a body-fixed unit); each sample is rotated to the carrier
        axes at its window's mean time before it is averaged. ``None``: the carrier frame is
        inertial already (a stabilised unit).

    Returns
    -------
    GradientWindows
    """
    t = np.asarray(t_g_s, dtype=float)
    T = np.asarray(T_c, dtype=float)
    if t.ndim != 1 or len(t) < 2 or T.shape != (len(t), 3, 3):
        raise field_error("gradient_windows", "times (n >= 2,) and tensors (n, 3, 3)", (t.shape, T.shape), DataError)
    dt = float(np.median(np.diff(t)))
    if not (np.isfinite(window_s) and window_s >= 2.0 * dt):
        raise field_error("gradient_map.window_s", f">= two gradiometer sample intervals ({2.0 * dt:.6g} s)", window_s)
    inside = np.flatnonzero((t >= t_min_s) & (t <= t_max_s))
    t, T = t[inside], T[inside]
    if len(t) == 0:
        return GradientWindows(np.zeros(0), np.zeros((0, 3, 3)), np.zeros(0), np.zeros((0, 2), dtype=np.int64))
    w = np.floor((t - t[0]) / window_s + 1e-9).astype(np.int64)
    counts = np.bincount(w)
    full = int(round(window_s / dt))
    keep = np.flatnonzero(counts >= max(2, int(0.9 * full)))  # a dropped sample is tolerated, a cut window is not
    t_mean = np.bincount(w, weights=t) / np.maximum(counts, 1)
    samples = inside[0] + np.stack([np.searchsorted(w, keep), np.searchsorted(w, keep, side="right")], axis=1)
    if carrier_attitude is not None:
        used = np.isin(w, keep)
        D = np.swapaxes(carrier_attitude(t_mean[keep]), 1, 2)[np.searchsorted(keep, w[used])] @ carrier_attitude(t[used])
        w, T = w[used], D @ T[used] @ np.swapaxes(D, 1, 2)
    sums_T = np.stack([np.bincount(w, weights=T[:, i, j], minlength=len(counts))[keep] for i in range(3) for j in range(3)], axis=1).reshape(-1, 3, 3)
    n = counts[keep].astype(float)
    return GradientWindows(t_mean[keep], sums_T / n[:, None, None], n * dt, samples)


def gradient_map_match(
    layout: StateLayout,
    t_s: float,
    r_hat_e,
    v_hat_e,
    C_hat_eb,
    omega_eb_b,
    dt_s: float,
    T_c,
    duration_s: float,
    gradiometer,
    gradient_map,
    noise_density,
    map_sigma: float,
    G_m=None,
    dT_c_dw=None,
) -> Measurement:
    """Linearised gradient-map measurement of one window (see the module docstring).

    Parameters
    ----------
    layout : StateLayout
    t_s : float
        Mean time of the window's samples [s].
    r_hat_e, v_hat_e : (3,) array_like
        Nominal position [m] and velocity [m/s] at the processing IMU sample, ECEF.
    C_hat_eb : (3, 3) array_like
        Nominal attitude at that sample.
    omega_eb_b : (3,) array_like
        Body rate relative to ECEF [rad/s] there, to carry the attitude over ``dt_s``.
    dt_s : float
        ``t_s`` minus the processing sample's time [s].
    T_c : (3, 3) array_like
        Window mean of the rotation-free tensor [1/s^2], carrier axes (:class:`GradientWindows`).
    duration_s : float
        Averaging time of the window [s] (> 0).
    gradiometer : aidnav.records.GradiometerSamples
        The record the window came from (its ``mounting``, ``C_bm``, ``C_im``).
    gradient_map : aidnav.gravity.gradient_map.GradientMap
    noise_density : (5, k) array_like
        Gradiometer white noise ``n = S w`` of the components ``xx .. yz``, instrument axes
        [1/s^2 sqrt(s)] (:attr:`ErrorModelParams.gradiometer_noise_density`).
    map_sigma : float
        Map error per independent NED component [1/s^2], >= 0 (inflated by the windows sharing
        it, see the module docstring).
    G_m : (3, 3) array_like, optional
        Window mean of the sensed tensor [1/s^2], instrument axes: the calibration errors
        act on it (columns ``-P(C_em dD C_me)`` of a ``gradiometer_calibration`` block,
        ``dD`` of :func:`aidnav.gravity.gradiometer_floats.common_calibration_sensitivity`); required with
        that block.
    dT_c_dw : (3, 3, 3) array_like, optional
        Body-fixed unit: ``dT_c_dw[k]`` the change of ``T_c`` per unit residual error of the
        body rate about axis ``k`` that restored its rotation terms [1/s^2 per rad/s]
        (:class:`aidnav.estimation.aids.GradientMapAid`): the columns ``-P(C_ec dT_c_dw[k] C_ce)``
        of each gyro bias block the layout has.

    Returns
    -------
    Measurement
        ``z`` (5,) [1/s^2], ``H`` on ``pos`` (``dGamma/dr``), ``att`` (body-fixed unit only)
        and the gradiometer bias blocks (if present), ``R`` (5, 5) [1/s^4].

    Raises
    ------
    DataError
        Bad input, or a nominal position outside the map.
    """
    S = np.atleast_2d(np.asarray(noise_density, dtype=float))
    T = np.asarray(T_c, dtype=float)
    if T.shape != (3, 3) or not np.isfinite(T).all():
        raise field_error("gradient_map.T_c", "a finite (3, 3) tensor [1/s^2]", T.shape, DataError)
    if S.shape[0] != 5 or not np.isfinite(S).all():
        raise field_error("gradient_map.noise_density", "a finite (5, k) matrix", S.shape, DataError)
    if not (np.isfinite(duration_s) and duration_s > 0 and np.isfinite(map_sigma) and map_sigma >= 0):
        raise field_error("gradient_map", "duration_s > 0 [s] and map_sigma >= 0 [1/s^2]", (duration_s, map_sigma), DataError)
    r_hat = _at_time(r_hat_e, v_hat_e, dt_s)
    if gradiometer.mounting == "body":
        C_ec = np.asarray(C_hat_eb, dtype=float) @ frames.rotvec_to_dcm(np.asarray(omega_eb_b, dtype=float) * dt_s)[0]
        C_em = C_ec @ gradiometer.C_bm
    else:
        C_ec = frames.C_ie(t_s)[0].T
        C_em = C_ec @ gradiometer.C_im
    G_meas = C_ec @ T @ C_ec.T
    Gamma, dGamma = gradient_map.gradient_and_derivative(r_hat)
    H = np.zeros((5, layout.size))
    H[:, layout.slice("pos")] = trace_free_components(np.moveaxis(dGamma[0], -1, 0)).T
    if gradiometer.mounting == "body":
        E = frames.skew(np.eye(3))  # E[k] = [e_k x]
        H[:, layout.slice("att")] = trace_free_components(E @ G_meas - G_meas @ E).T
    if dT_c_dw is not None:
        rate = -trace_free_components(C_ec @ np.asarray(dT_c_dw, dtype=float) @ C_ec.T).T
        for name in GYRO_BIAS_BLOCKS:
            if name in layout:
                H[:, layout.slice(name)] = rate
    L_em = component_map(C_em)
    for name in GRADIOMETER_BIAS_BLOCKS:
        if name in layout:
            H[:, layout.slice(name)] = -L_em
    if "gradiometer_calibration" in layout:
        if G_m is None:
            raise DataError("gradient_map.G_m: expected the window's sensed tensor (3, 3) for the gradiometer_calibration block, got None")
        H[:, layout.slice("gradiometer_calibration")] = -L_em @ (_CALIBRATION.reshape(-1, 9) @ np.ravel(G_m)).reshape(5, -1)
    L_en = component_map(_C_en(r_hat))
    windows_per_length = max(1.0, gradient_map.spacing_m / max(float(np.linalg.norm(v_hat_e)) * duration_s, 1e-9))
    R_map = map_sigma**2 * windows_per_length * (L_en @ L_en.T)
    R = L_em @ (S @ S.T / duration_s) @ L_em.T + R_map + MIN_SIGMA_GRADIENT**2 * np.eye(5)
    z = trace_free_components(Gamma[0]) - trace_free_components(G_meas)
    return Measurement("gradient_map", float(t_s), z, H, 0.5 * (R + R.T))
