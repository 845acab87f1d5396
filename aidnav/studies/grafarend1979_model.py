"""Simulations I and II of the 1979 report: the simulated navigation equation and its error propagation.

The report (sections 5 and 7) replaces the inertial acceleration by Stirling's three-point
formula (5.2.3) and gravity by its first-order expansion (5.2.4),

.. math::

    P_{i+1} = \\Delta t^2 \\bigl(A_i + G_i + \\Gamma_{i}(P_i - P_{i-1})\\bigr) + 2P_i - P_{i-1}
    \\qquad (5.2.6)

with :math:`P = (X, Y, Z)` inertial coordinates [m], :math:`A` the apparent acceleration and
:math:`G` gravity [m s^-2], :math:`\\Gamma` the gravity-gradient tensor [s^-2] and
:math:`\\Delta t` the sampling interval [s]. The variances of the coordinates follow from the law
of propagation of errors :math:`\\Sigma_Y = J \\Sigma_X J^T` (5.2.12) with the derivatives
(5.2.14). Simulation II (eq. 7.3.6) adds the accelerometer error model (7.1.13) and the
first-order platform transformation (7.3.2); the report's investigations (section 7.4) vary
:math:`\\Delta t`, keep the covariances between points (eq. 7.3.7) and use the four-point rule
(7.3.8).

Two modes are offered throughout:

``report``
    the report's own procedure, mistakes included: the variance-only recursion
    ``var_i = 4 var_{i-1} + var_{i-2} + q`` (section 5.4 c) that drops every covariance between
    successive points; "1 E^2" entered as 1e-9 s^-4; the Laplace condition used only to give
    G_ZZ the variance sigma_XX^2 + sigma_YY^2 (5.2.10c), covariances dropped; the 36-parameter
    count of Simulation II, which uses eps_XZ twice and never eps_XY (7.3.2, 7.3.6); the
    covariance study with the printed index swap of eq. 7.3.7 (``2 X_{i-2} - X_{i-1}``).
``correct``
    exact linear propagation of the same equations with all covariances (the state carries the
    last points and the constant instrument errors), 1 E^2 = 1e-18 s^-4, G_ZZ = -G_XX - G_YY as a
    constraint, 37 parameters in Simulation II.

All quantities are SI inside; gradients are given in Eötvös (1 E = 1e-9 s^-2) at the edges.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from aidnav.errors import ConfigError

__all__ = [
    "CORRECT_E2_S4",
    "E_S2",
    "REPORT_E2_S4",
    "Recursion",
    "THREE_POINT",
    "THREE_POINT_AS_PRINTED_7_3_7",
    "FOUR_POINT_7_3_8",
    "GroundValues",
    "Inputs",
    "inputs_sim1",
    "inputs_sim2",
    "nominal_track",
    "step_jacobian",
    "point3_covariance",
    "traverse_variance_only",
    "traverse_exact",
    "report_print_round",
    "PRINT_CHAIN_MIN_M2",
    "check_mode",
]

E_S2 = 1e-9
"""One Eötvös [s^-2]."""
CORRECT_E2_S4 = E_S2**2
"""1 E^2 in s^-4 (1e-18)."""
REPORT_E2_S4 = 1e-9
"""What the report's traverses used for "1 E^2" [s^-4] (DESIGN.md, "The 1979 studies")."""

_AXES = "XYZ"
GRADIENT_NAMES = ("XX", "XY", "XZ", "YY", "YZ", "ZZ")
_GRAD_INDEX = {"XX": (0, 0), "XY": (0, 1), "XZ": (0, 2), "YY": (1, 1), "YZ": (1, 2), "ZZ": (2, 2)}


@dataclass(frozen=True)
class GroundValues:
    """Ground values and variances of the simulations (Table 2; Simulation II additions).

    Attributes
    ----------
    dt_s, var_dt_s2 : float
        Sampling interval [s] and its variance [s^2] (0.1 s, 0.001 s^2).
    A_ms2, var_A_m2s4 : tuple of 3 float
        Apparent acceleration [m s^-2] and variances [m^2 s^-4] (0.1, 0.01 each).
    G_ms2, var_G_m2s4 : tuple of 3 float
        Gravity of the first point [m s^-2] (0.5, 0.5, 9.0) and variances (0.01 each).
    gradient_E : tuple of 6 float
        XX, XY, XZ, YY, YZ, ZZ [E] (-1500, -0.2, -15, -1500, 0.05, 3000; trace zero).
    var_gradient_E2 : tuple of 5 float
        Variances of the observed XX, XY, XZ, YY, YZ [E^2] (1 each); ZZ follows from Laplace.
    P1_m, P2_m : tuple of 3 float
        Inertial coordinates of the first two points [m] (30 m apart on each axis).
    var_P1_m2, var_P2_m2 : tuple of 3 float
        Their variances [m^2] (1 each in the point-3 study, 0 in the traverses).
    var_scale, var_bias_m2s4, var_noise_m2s4, var_nonorth_rad2, var_misalign_rad2 : float
        Simulation II accelerometer errors (7.1.13, 7.3.2): scale factor [-], bias, random
        uncertainty [m^2 s^-4], non-orthogonality and initial misalignment [rad^2]; ground
        values zero. The report's values are in a withheld table; these are aidnav's choice
        (10 ug, 1e-4, 0.1 mrad class instruments, all 1e-8 in their units).
    """

    dt_s: float = 0.1
    var_dt_s2: float = 1e-3
    A_ms2: tuple[float, float, float] = (0.1, 0.1, 0.1)
    var_A_m2s4: tuple[float, float, float] = (0.01, 0.01, 0.01)
    G_ms2: tuple[float, float, float] = (0.5, 0.5, 9.0)
    var_G_m2s4: tuple[float, float, float] = (0.01, 0.01, 0.01)
    gradient_E: tuple[float, ...] = (-1500.0, -0.2, -15.0, -1500.0, 0.05, 3000.0)
    var_gradient_E2: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0)
    P1_m: tuple[float, float, float] = (6200000.0, 6000000.0, 6500000.0)
    P2_m: tuple[float, float, float] = (6200030.0, 6000030.0, 6500030.0)
    var_P1_m2: tuple[float, float, float] = (1.0, 1.0, 1.0)
    var_P2_m2: tuple[float, float, float] = (1.0, 1.0, 1.0)
    var_scale: float = 1e-8
    var_bias_m2s4: float = 1e-8
    var_noise_m2s4: float = 1e-8
    var_nonorth_rad2: float = 1e-8
    var_misalign_rad2: float = 1e-8

    def __post_init__(self):
        if not self.dt_s > 0.0:
            raise ConfigError(f"dt_s: expected > 0, got {self.dt_s!r}")
        if len(self.gradient_E) != 6 or len(self.var_gradient_E2) != 5:
            raise ConfigError(
                f"gradient_E/var_gradient_E2: expected 6 and 5 values, got {len(self.gradient_E)} and {len(self.var_gradient_E2)}"
            )

    def with_dt(self, dt_s: float) -> "GroundValues":
        """Same flight at another sampling interval: the points stay 300 m/s apart in time."""
        step = np.asarray(self.P2_m) - np.asarray(self.P1_m)
        P2 = tuple(float(v) for v in np.asarray(self.P1_m) + step * (dt_s / self.dt_s))
        return replace(self, dt_s=dt_s, P2_m=P2)

    def Gamma_s2(self) -> np.ndarray:
        """The gradient tensor [s^-2], 3x3 symmetric."""
        g = np.asarray(self.gradient_E, dtype=float) * E_S2
        out = np.empty((3, 3))
        for k, name in enumerate(GRADIENT_NAMES):
            i, j = _GRAD_INDEX[name]
            out[i, j] = out[j, i] = g[k]
        return out


@dataclass(frozen=True)
class Inputs:
    """The random inputs of one step of the simulated navigation equation.

    ``names`` label the entries; ``cov`` is their covariance for one step (SI); ``persistent``
    flags the constants of the instruments (the same value at every step: scale factors,
    biases, non-orthogonalities, misalignments); the others are drawn afresh at every reading.
    """

    names: tuple[str, ...]
    cov: np.ndarray
    persistent: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


def _gradient_cov(g: GroundValues, mode: str, gradient_unit_s4: float) -> np.ndarray:
    """Covariance of the six gradients XX..ZZ [s^-4].

    ``correct``: ZZ = -XX - YY exactly (Laplace), so ZZ is correlated with XX and YY.
    ``report``: ZZ an independent parameter with variance sigma_XX^2 + sigma_YY^2 (5.2.10c).
    """
    v = np.asarray(g.var_gradient_E2, dtype=float) * gradient_unit_s4
    if mode == "report":
        return np.diag([v[0], v[1], v[2], v[3], v[4], v[0] + v[3]])
    L = np.zeros((6, 5))
    L[:5, :5] = np.eye(5)
    L[5, 0] = L[5, 3] = -1.0
    return L @ np.diag(v) @ L.T


def inputs_sim1(g: GroundValues, mode: str, *, only: str | None = None, gradient_unit_s4: float | None = None) -> Inputs:
    """The 13 per-step inputs of Simulation I: dt, A (3), G (3), gradients (6).

    Parameters
    ----------
    g : GroundValues
    mode : {"report", "correct"}
    only : {None, "acc", "grad"}
        Zero every variance except the accelerometers' or the gradiometers' (section 5.4 d).
    gradient_unit_s4 : float, optional
        Value of "1 E^2" [s^-4]; default the mode's (1e-9 report, 1e-18 correct).
    """
    check_mode(mode)
    if gradient_unit_s4 is None:
        gradient_unit_s4 = REPORT_E2_S4 if mode == "report" else CORRECT_E2_S4
    names = ("dt", "AX", "AY", "AZ", "GX", "GY", "GZ") + tuple("G" + n for n in GRADIENT_NAMES)
    cov = np.zeros((13, 13))
    cov[0, 0] = g.var_dt_s2
    cov[1:4, 1:4] = np.diag(g.var_A_m2s4)
    cov[4:7, 4:7] = np.diag(g.var_G_m2s4)
    cov[7:, 7:] = _gradient_cov(g, mode, gradient_unit_s4)
    if only == "acc":
        keep = np.zeros(13, dtype=bool)
        keep[1:4] = True
    elif only == "grad":
        keep = np.zeros(13, dtype=bool)
        keep[7:] = True
    elif only is None:
        keep = np.ones(13, dtype=bool)
    else:
        raise ConfigError(f"only: expected None, 'acc' or 'grad', got {only!r}")
    cov = cov * np.outer(keep, keep)
    return Inputs(names, cov, np.zeros(13, dtype=bool))


_SIM2_EXTRA_CORRECT = (
    "aX", "aY", "aZ", "bX", "bY", "bZ", "uX", "uY", "uZ",
    "eXY", "eXZ", "eYX", "eYZ", "eZX", "eZY", "mX", "mY", "mZ",
)  # fmt: skip


def inputs_sim2(g: GroundValues, mode: str) -> Inputs:
    """The per-step inputs of Simulation II (eq. 7.3.6).

    ``report``: 13 + 17 = 30 per-step inputs plus the 6 coordinates = the report's 36
    parameters; eps_XY is absent (eq. 7.3.6 writes eps_XZ in both off-diagonal places of the
    X row). ``correct``: all 18 accelerometer errors (37 parameters), of which scale factors,
    biases, non-orthogonalities and misalignments are constants of the flight (persistent).
    """
    base = inputs_sim1(g, mode)
    extra = [n for n in _SIM2_EXTRA_CORRECT if not (mode == "report" and n == "eXY")]
    var = {"a": g.var_scale, "b": g.var_bias_m2s4, "u": g.var_noise_m2s4, "e": g.var_nonorth_rad2, "m": g.var_misalign_rad2}
    n0 = len(base.names)
    cov = np.zeros((n0 + len(extra),) * 2)
    cov[:n0, :n0] = base.cov
    for k, name in enumerate(extra):
        cov[n0 + k, n0 + k] = var[name[0]]
    persistent = np.zeros(n0 + len(extra), dtype=bool)
    if mode == "correct":
        for k, name in enumerate(extra):
            persistent[n0 + k] = name[0] != "u"
    return Inputs(base.names + tuple(extra), cov, persistent)


@dataclass(frozen=True)
class Recursion:
    """A linear multistep rule ``P_new = sum_l K_l P_{new-l} + kappa dt^2 (A + G + Gamma (P_{new-1} - P_{new-2}))``.

    Attributes
    ----------
    name : str
    lag_coeffs : tuple of float
        ``K_1, K_2, ...`` on the previous points.
    kappa : float
        Multiplier of ``dt^2 (...)``.
    n_known : int
        Number of initial points taken as known (error-free).
    """

    name: str
    lag_coeffs: tuple[float, ...]
    kappa: float
    n_known: int


THREE_POINT = Recursion("three-point (5.2.6)", (2.0, -1.0), 1.0, 2)
"""Stirling's three-point rule, eqs. 5.2.6 and 7.3.6: ``2 P_i - P_{i-1}``."""
THREE_POINT_AS_PRINTED_7_3_7 = Recursion("three-point as printed in 7.3.7", (-1.0, 2.0), 1.0, 2)
"""Eq. 7.3.7 of the covariance study as printed: ``2 X_{i-2} - X_{i-1}`` (indices swapped)."""
FOUR_POINT_7_3_8 = Recursion("four-point (7.3.8)", (0.0, 4.0, -4.0, 1.0), 2.0, 4)
"""Eq. 7.3.8: ``2 dt^2 (...) + 4 X_{i-2} - 4 X_{i-3} + X_{i-4}``; the first four points known."""


def check_mode(mode: str) -> None:
    """Raise ConfigError unless ``mode`` is ``report`` or ``correct``."""
    if mode not in ("report", "correct"):
        raise ConfigError(f"mode: expected 'report' or 'correct', got {mode!r}")


def _apparent_acceleration(A: np.ndarray, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Derivatives of the sensed acceleration (7.3.3) w.r.t. the accelerometer errors, at zero error.

    Correct first-order platform matrix (7.3.2 with 7.1.4):
    ``T = [[1, -(eXZ+mZ), eXY+mY], [mZ+eYZ, 1, -(eYX+mX)], [-(mY+eZY), mX+eZX, 1]]``.
    In the report's 36-parameter set ``eXY`` is absent and ``eXZ`` stands in its place (7.3.6).
    """
    AX, AY, AZ = A
    d = {
        "aX": np.array([AX, 0, 0]), "aY": np.array([0, AY, 0]), "aZ": np.array([0, 0, AZ]),
        "bX": np.array([1.0, 0, 0]), "bY": np.array([0, 1.0, 0]), "bZ": np.array([0, 0, 1.0]),
        "uX": np.array([1.0, 0, 0]), "uY": np.array([0, 1.0, 0]), "uZ": np.array([0, 0, 1.0]),
        "eXY": np.array([AZ, 0, 0]), "eXZ": np.array([-AY, 0, 0]),
        "eYX": np.array([0, -AZ, 0]), "eYZ": np.array([0, AX, 0]),
        "eZX": np.array([0, 0, AY]), "eZY": np.array([0, 0, -AX]),
        "mX": np.array([0, -AZ, AY]), "mY": np.array([AZ, 0, -AX]), "mZ": np.array([-AY, AX, 0]),
    }  # fmt: skip
    if "eXY" not in names:  # the report's 7.3.6: eps_XZ multiplies -A_Y and +A_Z in the X row
        d["eXZ"] = np.array([AZ - AY, 0, 0])
    return d


def step_jacobian(g: GroundValues, inputs: Inputs, rule: Recursion, dP_m: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Derivatives of one step of ``rule`` at the ground values (5.2.14 and its Simulation II analogue).

    Parameters
    ----------
    g : GroundValues
    inputs : Inputs
    rule : Recursion
    dP_m : ndarray (3,)
        ``P_{new-1} - P_{new-2}`` on the nominal track [m].

    Returns
    -------
    J_in : ndarray (3, n_inputs)
        d P_new / d inputs:  d/d dt = 2 kappa dt (A + G + Gamma dP);  d/dA = d/dG = kappa dt^2;
        d/dGamma_jk = kappa dt^2 dP_k on row j (and dP_j on row k);  Simulation II terms
        kappa dt^2 d(A^a)/d(error).
    J_lag : list of ndarray (3, 3)
        d P_new / d P_{new-l}, ``K_l I`` plus ``+-kappa dt^2 Gamma`` on lags 1 and 2.
    """
    dt = g.dt_s
    k = rule.kappa
    A = np.asarray(g.A_ms2, dtype=float)
    G = np.asarray(g.G_ms2, dtype=float)
    Gam = g.Gamma_s2()
    f = A + G + Gam @ dP_m
    acc = _apparent_acceleration(A, inputs.names)
    J = np.zeros((3, len(inputs.names)))
    for c, name in enumerate(inputs.names):
        if name == "dt":
            J[:, c] = 2.0 * k * dt * f
        elif name in ("AX", "AY", "AZ", "GX", "GY", "GZ"):
            J[_AXES.index(name[1]), c] = k * dt**2
        elif name.startswith("G") and name[1:] in _GRAD_INDEX:
            i, j = _GRAD_INDEX[name[1:]]
            J[i, c] += k * dt**2 * dP_m[j]
            if i != j:
                J[j, c] += k * dt**2 * dP_m[i]
        else:
            J[:, c] = k * dt**2 * acc[name]
    lags = []
    for lag, K in enumerate(rule.lag_coeffs, start=1):
        M = K * np.eye(3)
        if lag == 1:
            M = M + k * dt**2 * Gam
        elif lag == 2:
            M = M - k * dt**2 * Gam
        lags.append(M)
    return J, lags


def nominal_track(g: GroundValues, rule: Recursion, n_points: int) -> np.ndarray:
    """Error-free coordinates of points 1..n_points [m], (n_points, 3).

    The known points continue the first step ``P2 - P1`` (uniform motion) up to ``rule.n_known``.
    """
    P = np.zeros((n_points, 3))
    P1, P2 = np.asarray(g.P1_m, dtype=float), np.asarray(g.P2_m, dtype=float)
    A, G, Gam = np.asarray(g.A_ms2), np.asarray(g.G_ms2), g.Gamma_s2()
    for i in range(min(rule.n_known, n_points)):
        P[i] = P1 + i * (P2 - P1)
    L = len(rule.lag_coeffs)
    for i in range(rule.n_known, n_points):
        dP = P[i - 1] - P[i - 2]
        P[i] = rule.kappa * g.dt_s**2 * (A + G + Gam @ dP) + sum(rule.lag_coeffs[l] * P[i - 1 - l] for l in range(L))
    return P


def point3_covariance(g: GroundValues, mode: str) -> np.ndarray:
    """Covariance of point 3 from points 1, 2 and the 19 parameters (5.2.11-5.2.14), 3x3 [m^2].

    ``correct`` only; the report's own point-3 figures are reproduced by
    :func:`aidnav.studies.grafarend1979_sim1.report_point3_covariance`.
    """
    check_mode(mode)
    inputs = inputs_sim1(g, mode)
    dP = np.asarray(g.P2_m) - np.asarray(g.P1_m)
    J, (J1, J2) = step_jacobian(g, inputs, THREE_POINT, dP)
    return J @ inputs.cov @ J.T + J1 @ np.diag(g.var_P2_m2) @ J1.T + J2 @ np.diag(g.var_P1_m2) @ J2.T


PRINT_CHAIN_MIN_M2 = 1e-5
"""Smallest first-point variance whose printed value the report could chain [m^2]."""


def report_print_round(var_m2: np.ndarray) -> np.ndarray:
    """The report's printed precision, identified from Table 3: 6 decimals below 0.1 m^2, 4 above.

    The report computed each point with its point-3 programme, typing the previous points'
    *printed* variances as input; chaining the rounded values reproduces Table 3 digit by
    digit (points 3-11; 12 and 13 carry typing slips, see the study document).
    """
    v = np.asarray(var_m2, dtype=float)
    return np.where(np.abs(v) < 0.1, np.round(v, 6), np.round(v, 4))


def traverse_variance_only(
    g: GroundValues, inputs: Inputs, rule: Recursion, n_points: int, *, printed: bool = False
) -> np.ndarray:
    """The report's space traverse: variance-only recursion (section 5.4 b-c).

    ``var_new = sum_l K_l^2 var_{new-l} + q`` per axis, ``q = diag(J Sigma J^T)`` of one step at the
    ground values, every covariance between points (and between axes) dropped. For the
    three-point rule this is ``var_i = 4 var_{i-1} + var_{i-2} + q``.

    Parameters
    ----------
    printed : bool
        Feed the next point with the printed (rounded, :func:`report_print_round`) variances,
        as the report did by hand -- in each channel whose first variance the six-decimal
        print carries to two significant digits (>= 1e-5 m^2); smaller channels (the
        gradiometer-only traverse, dt = 0.01 s) the report must have printed otherwise, and
        they are chained unrounded.

    Returns
    -------
    ndarray (n_points, 3)
        Variances of points 1..n_points [m^2]; the known points are zero.
    """
    P = nominal_track(g, rule, n_points)
    var = np.zeros((n_points, 3))
    fed = np.zeros((n_points, 3))
    K2 = np.asarray(rule.lag_coeffs) ** 2
    rounded = np.zeros(3, dtype=bool)
    for i in range(rule.n_known, n_points):
        J, _ = step_jacobian(g, inputs, rule, P[i - 1] - P[i - 2])
        q = np.einsum("ij,jk,ik->i", J, inputs.cov, J)
        var[i] = q + sum(K2[l] * fed[i - 1 - l] for l in range(len(K2)))
        if i == rule.n_known:
            rounded = printed & (var[i] >= PRINT_CHAIN_MIN_M2)
        fed[i] = np.where(rounded, report_print_round(var[i]), var[i])
    return var


def traverse_exact(g: GroundValues, inputs: Inputs, rule: Recursion, n_points: int) -> np.ndarray:
    """Exact linear covariance propagation of the traverse, all covariances kept.

    State ``s_k = (P_k, P_{k-1}, ..., P_{k-L+1}, c)`` with ``c`` the persistent instrument errors;
    ``s_{k+1} = F_k s_k + B_k w_k``, ``Sigma_{k+1} = F_k Sigma_k F_k^T + B_k Sigma_w B_k^T``
    (eq. 7.3.7 is this propagation written block by block). The known points have zero variance.

    Returns
    -------
    ndarray (n_points, 3, 3)
        Covariance of each point [m^2].
    """
    L = len(rule.lag_coeffs)
    pers = inputs.persistent if inputs.persistent.size else np.zeros(len(inputs.names), dtype=bool)
    wi, ci = np.flatnonzero(~pers), np.flatnonzero(pers)
    nc = ci.size
    n = 3 * L + nc
    S = np.zeros((n, n))
    S[3 * L :, 3 * L :] = inputs.cov[np.ix_(ci, ci)]
    Sw = inputs.cov[np.ix_(wi, wi)]
    P = nominal_track(g, rule, n_points)
    out = np.zeros((n_points, 3, 3))
    for i in range(rule.n_known, n_points):
        J, lags = step_jacobian(g, inputs, rule, P[i - 1] - P[i - 2])
        F = np.zeros((n, n))
        for l, M in enumerate(lags):
            F[0:3, 3 * l : 3 * l + 3] = M
        F[0:3, 3 * L :] = J[:, ci]
        for l in range(1, L):  # shift the older points down
            F[3 * l : 3 * l + 3, 3 * (l - 1) : 3 * l] = np.eye(3)
        F[3 * L :, 3 * L :] = np.eye(nc)
        B = np.zeros((n, wi.size))
        B[0:3] = J[:, wi]
        S = F @ S @ F.T + B @ Sw @ B.T
        out[i] = S[0:3, 0:3]
    return out
