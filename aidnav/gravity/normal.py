r"""WGS84 normal gravitation: the level ellipsoid's potential as a closed-form zonal series.

The normal gravitational potential (no centrifugal term) of the WGS84 level ellipsoid is

$$
V(r, z) = \frac{GM}{r}\Big[1 - \sum_{n=1}^{N} J_{2n}\Big(\frac{a}{r}\Big)^{2n}
          P_{2n}\Big(\frac{z}{r}\Big)\Big],
$$

with the even zonal coefficients of the level ellipsoid in closed form from its four
defining constants ``a, f, GM, omega`` (Heiskanen & Moritz 1967, eq. 2-92; Moritz 1980,
*Geodetic Reference System 1980*):

$$
J_2 = \frac{e^2}{3}\Big(1 - \frac{2}{15}\frac{m e'}{q_0}\Big),\qquad
J_{2n} = (-1)^{n+1}\frac{3 e^{2n}}{(2n+1)(2n+3)}\Big(1 - n + 5n\frac{J_2}{e^2}\Big),
$$

``m = omega^2 a^2 b / GM`` and ``q_0`` the Legendre function of the second kind on the
ellipsoid. The series converges outside the focal disk; with ``N = 5`` (J2...J10) its
truncation is below 1e-13 m/s^2 from the Earth's surface up, far under 1 uGal.

Writing ``V`` as a sum of monomials ``c z^p r^{-q}`` (``r = |r_e|``) gives the gradient
and the Hessian analytically:

$$
\gamma_i = V_r \hat r_i + V_z \delta_{i3},\qquad
\Gamma_{ij} = V_{rr}\hat r_i \hat r_j + \frac{V_r}{r}(\delta_{ij} - \hat r_i \hat r_j)
             + V_{rz}(\hat r_i\delta_{j3} + \hat r_j\delta_{i3}) + V_{zz}\delta_{i3}\delta_{j3},
$$

the partial derivatives being taken with ``r`` and ``z`` as independent variables.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.polynomial import legendre

from aidnav import earth
from aidnav.gravity.field import PackedField, PackedSourceField, as_points, make_packed

N_ZONAL = 5
"""Number of even zonal terms beyond the central term (J2 ... J10)."""


def level_ellipsoid_zonals(
    a_m: float, flattening: float, gm_m3_per_s2: float, omega_rad_per_s: float, n_zonal: int
) -> np.ndarray:
    """Even zonal coefficients J2, J4, ..., J2N of a level ellipsoid, in closed form.

    Parameters
    ----------
    a_m : float
        Semi-major axis [m].
    flattening : float
        Flattening [-].
    gm_m3_per_s2 : float
        Geocentric gravitational constant [m^3/s^2].
    omega_rad_per_s : float
        Rotation rate [rad/s].
    n_zonal : int
        Number of coefficients N.

    Returns
    -------
    (N,) ndarray
        ``[J2, J4, ..., J2N]`` [-] (unnormalised, ``J_n = -C_n0``).
    """
    b_m = a_m * (1.0 - flattening)
    e2 = flattening * (2.0 - flattening)
    e_prime = math.sqrt(a_m**2 - b_m**2) / b_m
    # q0 = 1/2 [(1 + 3/e'^2) atan e' - 3/e'] summed as its series (HM 2-113 expansion), which
    # avoids the cancellation of the closed form; 30 terms are exact to double precision.
    q0 = 2.0 * sum(
        (-1.0) ** (n + 1) * n * e_prime ** (2 * n + 1) / ((2 * n + 1) * (2 * n + 3)) for n in range(1, 31)
    )
    m = omega_rad_per_s**2 * a_m**2 * b_m / gm_m3_per_s2
    j2 = e2 / 3.0 * (1.0 - 2.0 / 15.0 * m * e_prime / q0)
    n = np.arange(1, n_zonal + 1)
    return (-1.0) ** (n + 1) * 3.0 * e2**n / ((2 * n + 1) * (2 * n + 3)) * (1.0 - n + 5.0 * n * j2 / e2)


J2N = level_ellipsoid_zonals(earth.A_M, earth.F, earth.GM_M3_PER_S2, earth.OMEGA_IE_RAD_PER_S, N_ZONAL)
"""WGS84 even zonal coefficients ``[J2, J4, ..., J10]`` [-]."""


def _monomial_coefficients(j2n: np.ndarray) -> np.ndarray:
    """``COEF[n, k]``: weight of ``(GM/r) (a/r)^(2n) t^(2k)`` in V, ``t = z/r``."""
    n_zonal = j2n.size
    coef = np.zeros((n_zonal + 1, n_zonal + 1))
    coef[0, 0] = 1.0
    for n in range(1, n_zonal + 1):
        unit = np.zeros(2 * n + 1)
        unit[2 * n] = 1.0
        power_coefficients = legendre.leg2poly(unit)  # P_2n(t) in powers of t
        coef[n, : n + 1] = -j2n[n - 1] * power_coefficients[0::2]
    return coef


_COEF = _monomial_coefficients(J2N)
_GM = earth.GM_M3_PER_S2
_A = earth.A_M


@njit(cache=True)
def _zonal_partials(x: float, y: float, z: float):
    """V and its partials in (r, z): ``V, V_r, V_z, V_rr, V_rz, V_zz`` (SI)."""
    r2 = x * x + y * y + z * z
    r = math.sqrt(r2)
    t = z / r
    t2 = t * t
    u2 = (_A / r) ** 2
    v = v_r = v_z = v_rr = v_rz = v_zz = 0.0
    w = _GM / r  # (GM/r) (a/r)^(2n)
    for n in range(_COEF.shape[0]):
        t_prev = 0.0  # t^(2k-2)
        t_pow = 1.0  # t^(2k)
        for k in range(n + 1):
            if k > 0:
                t_pow = t_prev * t2
            c = w * _COEF[n, k]
            p = 2 * k
            q = 2 * n + 1 + p
            mono = c * t_pow  # c' z^p r^-q
            v += mono
            v_r -= q * mono / r
            v_rr += q * (q + 1) * mono / r2
            if k > 0:
                mono_z = p * c * t_prev * t / r  # d/dz
                v_z += mono_z
                v_rz -= q * mono_z / r
                v_zz += p * (p - 1) * c * t_prev / r2
            t_prev = t_pow
        w *= u2
    return v, v_r, v_z, v_rr, v_rz, v_zz


@njit(cache=True)
def normal_potential_at(r_e) -> float:
    """WGS84 normal gravitational potential V [m^2/s^2] at one ECEF point ``r_e`` (3,) [m]."""
    return _zonal_partials(r_e[0], r_e[1], r_e[2])[0]


@njit(cache=True)
def add_normal_gravitation(r_e, weight: float, out) -> None:
    """Add ``weight`` times the normal gravitation [m/s^2] at ``r_e`` (3,) [m] to ``out`` (3,)."""
    _, v_r, v_z, _, _, _ = _zonal_partials(r_e[0], r_e[1], r_e[2])
    r = math.sqrt(r_e[0] ** 2 + r_e[1] ** 2 + r_e[2] ** 2)
    for i in range(3):
        out[i] += weight * v_r * r_e[i] / r
    out[2] += weight * v_z


@njit(cache=True)
def add_normal_gradient(r_e, weight: float, out) -> None:
    """Add ``weight`` times the normal gravitation tensor [1/s^2] at ``r_e`` (3,) [m] to ``out`` (3, 3)."""
    _, v_r, _, v_rr, v_rz, v_zz = _zonal_partials(r_e[0], r_e[1], r_e[2])
    r = math.sqrt(r_e[0] ** 2 + r_e[1] ** 2 + r_e[2] ** 2)
    e0, e1, e2 = r_e[0] / r, r_e[1] / r, r_e[2] / r
    unit = (e0, e1, e2)
    v_r_over_r = v_r / r
    for i in range(3):
        for j in range(3):
            g = (v_rr - v_r_over_r) * unit[i] * unit[j]
            if i == j:
                g += v_r_over_r
            if j == 2:
                g += v_rz * unit[i]
            if i == 2:
                g += v_rz * unit[j]
            if i == 2 and j == 2:
                g += v_zz
            out[i, j] += weight * g


@njit(cache=True)
def _potential_many(r_e):
    out = np.empty(r_e.shape[0])
    for i in range(r_e.shape[0]):
        out[i] = normal_potential_at(r_e[i])
    return out


class NormalField(PackedSourceField):
    """Gravitation of the WGS84 normal potential (mass attraction, no centrifugal term).

    The vector and tensor are analytic derivatives of the closed-form zonal series
    J2...J10 (see the module docstring). Plumb-line normal gravity is
    ``aidnav.gravity.gravity(NormalField(), r_e)``.
    """

    def packed(self) -> PackedField:
        """Normal weight 1, no anomalous sources."""
        return make_packed(normal=1.0)

    def potential(self, r_e) -> np.ndarray:
        """Normal gravitational potential V [m^2/s^2], ``(n,)``, at ECEF points ``r_e`` ``(n, 3)`` [m].

        Add ``0.5 omega^2 (x^2 + y^2)`` for the normal gravity potential U.
        """
        return _potential_many(as_points(r_e))

    def __repr__(self) -> str:
        return "NormalField()"
