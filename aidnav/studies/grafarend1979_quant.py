"""Quantization error analysis of the 1979 report (section 6, Appendix A programmes TWINS1/TWINS3).

With the first two points error-free, eq. 6.1.11 gives the position error of point n from the
accelerometer and gradiometer quantization errors,

.. math::

    \\delta P_n = \\Delta t^2 \\sum_{m=2}^{n-1} (n-m)\\, q^a_m
               + \\Delta t^2 \\sum_{m=2}^{n-1} (n-m) \\sum_{k=2}^{m} q^g_{k-1}          (6.1.11)

and with the exponential correlation :math:`D(q_i, q_j) = \\sigma^2 e^{-|t_i-t_j|/\\tau}` (6.1.14)

.. math::

    \\mathrm{cov}(\\delta P_n, \\delta P_s) = \\Delta t^4 \\sigma_a^2 \\sum_{m=2}^{n-1}\\sum_{r=2}^{s-1}
        (n-m)(s-r) e^{-|t_m-t_r|/\\tau_a}
      + \\Delta t^4 \\sigma_g^2 \\sum_{m=2}^{n-1}\\sum_{r=2}^{s-1} (n-m)(s-r)
        \\sum_{k=2}^{m}\\sum_{p=2}^{r} e^{-|t_{k-1}-t_{p-1}|/\\tau_g}                  (6.1.15)

with :math:`t_i = i \\Delta t`; the variance is the case ``s = n``.

``correct`` evaluates (6.1.15) exactly. Collecting the weights of each reading, both parts are
quadratic forms ``w^T R w`` with ``R_ij = phi^|i-j|``, ``phi = exp(-dt/tau)``, evaluated in O(n)
by the AR(1) recursion; the accelerometer weights are ``n - m`` (m = 2..n-1) and the gradiometer
weights ``(n-j-1)(n-j)/2`` on ``q^g_j`` (j = 1..n-2). The gradiometer quantization error is an
error of the gradient [s^-2]; it enters the gravity increment multiplied by the displacement
between the points, so its variance is ``sigma_g^2 |P_k - P_{k-1}|^2`` [m^2 s^-4].

``report`` is what the programmes compute (Appendix A):

* TWINS1 (variance case) never assigns ``INM = IN - 1``; a FORTRAN-66 ``DO`` loop runs at least
  once, so each of its loops runs once with ``IM = IR = IK = IP = 2`` and the double sums
  collapse to ``(n-2)^2``;
* both programmes square their input ``SA``, which is the *variance* 0.01 m^2 s^-4, so
  sigma_a^4 enters where sigma_a^2 belongs; ``SG`` is read with F15.10 as 1e-9 (the report's
  "1 E"), squared to 1e-18, added to an acceleration variance without the displacement factor.

Hence report variance ``= dt^4 (sigma_a^4 + sg^2) (n-2)^2`` and report covariance (TWINS3 assigns
its loop bounds) ``= dt^4 (sigma_a^4 X_ns + sg^2 Y_ns)`` with the full double sums X, Y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from aidnav.errors import ConfigError

__all__ = [
    "QuantGround",
    "DT_GRID_S",
    "VAR_A_GRID_M2S4",
    "TIME_GRID_S",
    "variance",
    "covariance",
    "covariance_matrix",
    "point_of_time",
    "grid_rows",
    "insensitivity_rows",
]


@dataclass(frozen=True)
class QuantGround:
    """Ground values of section 6.2: dt 0.1 s, sigma_a^2 0.01 m^2 s^-4, sigma_g^2 1 E^2, tau 0.001 s.

    ``speed_mps`` is the speed along each axis (Table 2 remark b: 30 m per 0.1 s).
    """

    dt_s: float = 0.1
    var_a_m2s4: float = 0.01
    var_g_E2: float = 1.0
    tau_a_s: float = 1e-3
    tau_g_s: float = 1e-3
    speed_mps: float = 300.0


DT_GRID_S = (0.01, 0.1, 0.5, 1.0)
"""Sampling intervals of the report's quantization study [s]."""
VAR_A_GRID_M2S4 = (0.001, 0.01, 0.1, 1.0)
"""Accelerometer quantization variances [m^2 s^-4] (decades around the ground value)."""
TIME_GRID_S = tuple(float(t) for t in range(1, 61)) + (120.0, 300.0, 600.0, 1200.0, 1800.0, 3600.0)
"""Times since the first point [s]: 1-60 s, then 2, 5, 10, 20, 30 and 60 min."""


@numba.njit(cache=True)
def _ar1_form(w: np.ndarray, v: np.ndarray, phi: float) -> float:
    """``w^T R v`` with ``R_ij = phi^|i-j|`` in O(n)."""
    n = w.size
    total = 0.0
    sw = 0.0  # sum_{j<i} phi^(i-j) w_j
    sv = 0.0
    for i in range(n):
        total += w[i] * v[i] + w[i] * sv + v[i] * sw
        sw = phi * (sw + w[i])
        sv = phi * (sv + v[i])
    return total


def _weights(n: int, length: int) -> tuple[np.ndarray, np.ndarray]:
    """Accelerometer and gradiometer weights of point ``n`` on readings 1..length (zero padded)."""
    wa = np.zeros(length)
    wg = np.zeros(length)
    if n >= 3:
        m = np.arange(2, n)  # readings q^a_m, m = 2..n-1
        wa[m - 1] = n - m
        j = np.arange(1, n - 1)  # readings q^g_j, j = 1..n-2
        wg[j - 1] = (n - j - 1) * (n - j) / 2.0
    return wa, wg


def _check(dt_s: float, n: int) -> None:
    if not dt_s > 0.0:
        raise ConfigError(f"dt_s: expected > 0, got {dt_s!r}")
    if n < 1:
        raise ConfigError(f"point: expected >= 1, got {n!r}")


def variance(
    mode: str,
    n: int,
    dt_s: float,
    var_a_m2s4: float,
    var_g_E2: float = QuantGround.var_g_E2,
    tau_a_s: float = QuantGround.tau_a_s,
    tau_g_s: float = QuantGround.tau_g_s,
    speed_mps: float = QuantGround.speed_mps,
) -> float:
    """Quantization-induced position variance of point ``n`` per axis [m^2] (6.1.15, s = n).

    Points 1 and 2 are error-free (zero). ``speed_mps`` is the speed along each axis (Table 2:
    30 m per 0.1 s), which sets the displacement the gradient error multiplies (``correct`` only).
    """
    _check(dt_s, n)
    if n < 3:
        return 0.0
    if mode == "report":
        sg = np.sqrt(var_g_E2) * 1e-9  # SG, read with F15.10
        return dt_s**4 * (var_a_m2s4**2 + sg**2) * (n - 2) ** 2
    if mode != "correct":
        raise ConfigError(f"mode: expected 'report' or 'correct', got {mode!r}")
    return covariance(mode, n, n, dt_s, var_a_m2s4, var_g_E2, tau_a_s, tau_g_s, speed_mps)


def covariance(
    mode: str,
    n: int,
    s: int,
    dt_s: float,
    var_a_m2s4: float,
    var_g_E2: float = QuantGround.var_g_E2,
    tau_a_s: float = QuantGround.tau_a_s,
    tau_g_s: float = QuantGround.tau_g_s,
    speed_mps: float = QuantGround.speed_mps,
) -> float:
    """``cov(dP_n, dP_s)`` per axis [m^2] (6.1.15): ``correct``, or ``report`` as TWINS3 computes it."""
    _check(dt_s, min(n, s))
    length = max(n, s)
    wa_n, wg_n = _weights(n, length)
    wa_s, wg_s = _weights(s, length)
    Xa = _ar1_form(wa_n, wa_s, np.exp(-dt_s / tau_a_s))
    Xg = _ar1_form(wg_n, wg_s, np.exp(-dt_s / tau_g_s))
    if mode == "report":
        sg = np.sqrt(var_g_E2) * 1e-9
        return dt_s**4 * (var_a_m2s4**2 * Xa + sg**2 * Xg)
    if mode != "correct":
        raise ConfigError(f"mode: expected 'report' or 'correct', got {mode!r}")
    dP2 = 3.0 * (speed_mps * dt_s) ** 2  # |P_k - P_{k-1}|^2, equal steps on the three axes
    return dt_s**4 * (var_a_m2s4 * Xa + var_g_E2 * 1e-18 * dP2 * Xg)


def covariance_matrix(mode: str, last_point: int = 22, dt_s: float = QuantGround.dt_s, var_a_m2s4: float = QuantGround.var_a_m2s4) -> list[list[float]]:
    """TWINS3's matrix: ``cov(dP_n, dP_s)`` for n, s = 3..last_point [m^2] (its S(20,20) holds 20 points)."""
    pts = range(3, last_point + 1)
    return [[covariance(mode, n, s, dt_s, var_a_m2s4) for s in pts] for n in pts]


def point_of_time(t_s: float, dt_s: float) -> int:
    """Point number at time ``t`` with ``t_i = i dt`` (6.1.14)."""
    return int(round(t_s / dt_s))


def grid_rows(mode: str) -> list[list[float]]:
    """``[[dt_s, var_a, time_s, value_m2], ...]`` over the report's grids (sigma_g, tau at ground values)."""
    rows = []
    for dt in DT_GRID_S:
        for va in VAR_A_GRID_M2S4:
            for t in TIME_GRID_S:
                rows.append([dt, va, t, variance(mode, point_of_time(t, dt), dt, va)])
    return rows


def insensitivity_rows(mode: str, time_s: float = 60.0) -> dict[str, list[list[float]]]:
    """The sigma_g^2, tau_a and tau_g sweeps at ground values: ``{param: [[value, value_m2], ...]}``.

    Section 6.3 d): they leave the result unchanged (report) -- and nearly so when correct.
    """
    g = QuantGround
    n = point_of_time(time_s, g.dt_s)
    out = {
        "var_g_E2": [[v, variance(mode, n, g.dt_s, g.var_a_m2s4, var_g_E2=v)] for v in (0.1, 1.0, 10.0, 100.0)],
        "tau_a_s": [[v, variance(mode, n, g.dt_s, g.var_a_m2s4, tau_a_s=v)] for v in (1e-3, 1e-2, 1e-1, 1.0)],
        "tau_g_s": [[v, variance(mode, n, g.dt_s, g.var_a_m2s4, tau_g_s=v)] for v in (1e-3, 1e-2, 1e-1, 1.0)],
    }
    return out
