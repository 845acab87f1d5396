r"""The report's boundary-value problem of inertial navigation (section 5.2 a) as linear least squares.

Grafarend (1979), eq. 5.2.3-5.2.6: on a non-rotating (inertial) platform the navigation
equation ``R'' = A + G`` is discretized with Stirling's central second difference over three
successive epochs, and gravity is carried along the path by the measured gradients:

```text
(R_{i+1} - 2 R_i + R_{i-1}) / dt^2 = A_i + G_i                      i = 1 .. N-1   (5.2.5)
G_i = P G_{i-1} + Gamma_bar_i (R_i - P R_{i-1})                      i = 1 .. N     (5.2.4)
```

where ``P = exp([omega_ie dt x])`` carries the Earth-fixed field over one step (the report
drops it: its platform frame is inertial but the Earth's field turns in it, about 7e-4 m/s^2
of gravitation change per second, and the gradient link holds only where the field is at
rest; without ``P`` a 10 min flight is off by 12 m and 128 mGal), and
``Gamma_bar_i = P Gamma_{i-1} P^T`` (the report's first-order rule) or
``(P Gamma_{i-1} P^T + Gamma_i)/2`` (trapezoid, the default). With ideal data on the
manoeuvring free-inertial track (10 min, ends known) the error is Stirling's, of order
``h^2/12`` times the fourth derivative of ``R``: 0.35 m and 0.05 mGal at ``h = 1 s``, a
quarter of that at 0.5 s. Given the positions at the two ends (or fixes anywhere) and the
gravitation at one or both ends, "application of eqs (5.2.6) simultaneously for all in-flight
points" is a *linear* system in the unknown positions ``R_0 .. R_N`` and gravitation values
``G_0 .. G_N``. Every equation is an observation with its own sigma (accelerations,
gradient links, known positions, known gravitation); the weighted least-squares solution and
its covariance follow from the sparse augmented system

$$
\begin{bmatrix} I & J \\ J^T & 0 \end{bmatrix}
\begin{bmatrix} r \\ x \end{bmatrix} = \begin{bmatrix} b \\ 0 \end{bmatrix},
$$

(``J`` the whitened design matrix), whose condition number is that of ``J`` and not its square
(the second-difference operator over ``N`` epochs has a condition number of order ``N^2``; the
normal equations would square it). The ``(2, 2)`` block of its inverse is ``-(J^T J)^{-1}``.

All vectors are in one inertial Cartesian frame (e.g. the ECI frame of
``aidnav.frames.C_ie``); ``inertial_inputs`` rotates an ECEF record into it. Positions
are solved as corrections to a reference path (the straight line between the first and the
last known position) so that no digits are lost to the 6e6 m coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from aidnav import frames
from aidnav.earth import OMEGA_IE_E
from aidnav.errors import ConfigError, DataError

RULES = ("trapezoid", "first-order")
"""Gradient rules: ``Gamma_bar_i = (Gamma_{i-1} + Gamma_i)/2`` or the report's ``Gamma_{i-1}``."""


@dataclass(frozen=True, eq=False)
class BvpResult:
    """Solution of :func:`solve_bvp`.

    Attributes
    ----------
    t_s : (N + 1,) epochs [s]
    R_i : (N + 1, 3) positions [m], inertial frame
    G_i : (N + 1, 3) gravitation [m/s^2], inertial frame
    P_R : (N + 1, 3, 3) position covariance [m^2] (None unless asked for)
    sigma_R_m : (N + 1, 3) position sigma [m] (None unless asked for)
    chi2 : float
        Sum of squared whitened residuals.
    dof : int
        Observations minus unknowns.
    """

    t_s: np.ndarray
    R_i: np.ndarray
    G_i: np.ndarray
    P_R: np.ndarray | None
    sigma_R_m: np.ndarray | None
    chi2: float
    dof: int


def inertial_inputs(t_s, C_eb, f_b, Gamma_e) -> tuple[np.ndarray, np.ndarray]:
    """Accelerations and gradients of an ECEF record in the inertial frame of :func:`aidnav.frames.C_ie`.

    Parameters
    ----------
    t_s : (n,) epochs [s]
    C_eb : (n, 3, 3) body-to-ECEF attitude (of a navigation solution or the truth)
    f_b : (n, 3) specific force [m/s^2], body axes
    Gamma_e : (n, 3, 3) gravitation tensor [1/s^2], ECEF

    Returns
    -------
    A_i : (n, 3) specific force [m/s^2], inertial frame
    Gamma_i : (n, 3, 3) gravitation tensor [1/s^2], inertial frame
    """
    C_ie = frames.C_ie(np.asarray(t_s, dtype=float))
    A = np.einsum("nij,njk,nk->ni", C_ie, np.asarray(C_eb, float), np.asarray(f_b, float))
    G = C_ie @ np.asarray(Gamma_e, float) @ np.swapaxes(C_ie, 1, 2)
    return A, G


def solve_bvp(
    t_s,
    A_i,
    Gamma_i,
    sigma_a_mps2,
    sigma_gamma_per_s2: float,
    known_R: dict[int, tuple[np.ndarray, np.ndarray]],
    known_G: dict[int, tuple[np.ndarray, float]],
    rule: str = "trapezoid",
    covariance: bool = True,
    gravity_link_floor_mps2: float = 1e-12,
    omega_field=OMEGA_IE_E,
) -> BvpResult:
    """Solve the report's boundary-value problem on the Stirling discretization.

    Parameters
    ----------
    t_s : (N + 1,) array_like
        Equally spaced epochs [s].
    A_i : (N + 1, 3) array_like
        Measured specific force at the epochs [m/s^2], inertial frame (rows 0 and N unused).
    Gamma_i : (N + 1, 3, 3) array_like
        Measured gravitation tensor at the epochs [1/s^2], inertial frame.
    sigma_a_mps2 : float or (N + 1,) array_like
        Sigma of each acceleration component at each epoch [m/s^2].
    sigma_gamma_per_s2 : float
        Sigma of each gradient component [1/s^2]; a link's sigma is ``sigma |R_i - R_{i-1}|``
        (evaluated on the reference path), with the floor ``gravity_link_floor_mps2``.
    known_R : dict
        ``epoch index -> (R (3,), sigma (3,) or covariance (3, 3))`` known positions [m]:
        the two ends, or fixes.
    known_G : dict
        ``epoch index -> (G (3,), sigma)`` known gravitation [m/s^2], at least one.
    rule : {"trapezoid", "first-order"}
    covariance : bool
        Compute the position covariance blocks (one sparse solve per position unknown).
    gravity_link_floor_mps2 : float
        Smallest sigma of a gradient link [m/s^2].
    omega_field : (3,) array_like
        Rotation rate of the gravity field in the frame [rad/s]: the Earth rate (default) in
        ECI, zeros for a field at rest in the frame. The report's eq. 5.2.4 holds where the
        field is at rest; in ECI each link carries ``G_{i-1}`` and ``Gamma_{i-1}`` over the
        step with the rotation ``P = exp([omega dt x])``.

    Returns
    -------
    BvpResult

    Raises
    ------
    DataError
        Unequal epochs, bad shapes, too few known values to determine the solution.
    ConfigError
        Unknown rule, non-positive sigma.
    """
    t = np.asarray(t_s, dtype=float)
    n = len(t)
    A = np.asarray(A_i, dtype=float)
    Gam = np.asarray(Gamma_i, dtype=float)
    if n < 3:
        raise DataError(f"t_s: expected at least 3 epochs, got {n}")
    dt = np.diff(t)
    h = float(dt.mean())
    if np.abs(dt - h).max() > 1e-9 * max(1.0, h):
        raise DataError(f"t_s: expected equally spaced epochs (Stirling's formula), got steps from {dt.min()!r} to {dt.max()!r} s")
    if A.shape != (n, 3) or Gam.shape != (n, 3, 3):
        raise DataError(f"A_i, Gamma_i: expected shapes ({n}, 3) and ({n}, 3, 3), got {A.shape} and {Gam.shape}")
    if rule not in RULES:
        raise ConfigError(f"rule: expected one of {RULES}, got {rule!r}")
    sig_a = np.broadcast_to(np.asarray(sigma_a_mps2, dtype=float), (n,))
    if not (np.isfinite(sig_a).all() and (sig_a > 0).all()) or not sigma_gamma_per_s2 >= 0:
        raise ConfigError(f"sigma_a_mps2, sigma_gamma_per_s2: expected > 0 and >= 0, got {sigma_a_mps2!r}, {sigma_gamma_per_s2!r}")
    if len(known_R) < 2 or not known_G:
        raise DataError(f"known_R, known_G: expected at least 2 known positions and 1 known gravitation, got {len(known_R)} and {len(known_G)}")
    for j in (*known_R, *known_G):
        if not 0 <= j < n:
            raise DataError(f"known epoch index: expected 0 <= j < {n}, got {j}")

    # reference path: straight line between the first and the last known position
    j0, j1 = min(known_R), max(known_R)
    R0, R1 = np.asarray(known_R[j0][0], float), np.asarray(known_R[j1][0], float)
    s = ((t - t[j0]) / (t[j1] - t[j0]))[:, None]
    R_ref = R0 + s * (R1 - R0)
    # the field turns with the Earth: carry G_{i-1} and Gamma_{i-1} over the step with P_i
    axis = np.asarray(omega_field, dtype=float)
    P_step = frames.rotvec_to_dcm(axis * h)[0]
    Gam_prev = P_step @ Gam[:-1] @ P_step.T
    Gam_bar = 0.5 * (Gam_prev + Gam[1:]) if rule == "trapezoid" else Gam_prev

    # unknowns: x = [dR_0 .. dR_N, G_0 .. G_N], dR = R - R_ref
    iR = lambda k: 3 * k  # noqa: E731
    iG = lambda k: 3 * (n + k)  # noqa: E731
    rows, cols, vals, rhs = [], [], [], []
    row = 0

    def put(r, c, v):
        rows.append(r)
        cols.append(c)
        vals.append(v)

    # Stirling equations (5.2.5), whitened by sigma_a
    second_ref = (R_ref[2:] - 2 * R_ref[1:-1] + R_ref[:-2]) / h**2
    for i in range(1, n - 1):
        w = 1.0 / sig_a[i]
        for c in range(3):
            put(row + c, iR(i + 1) + c, w / h**2)
            put(row + c, iR(i) + c, -2 * w / h**2)
            put(row + c, iR(i - 1) + c, w / h**2)
            put(row + c, iG(i) + c, -w)
            rhs.append(w * (A[i, c] - second_ref[i - 1, c]))
        row += 3
    # gradient links (5.2.4): G_i - P G_{i-1} - Gamma_bar (R_i - P R_{i-1}) = noise
    dR_ref = R_ref[1:] - R_ref[:-1] @ P_step.T
    sig_link = np.hypot(sigma_gamma_per_s2 * np.linalg.norm(dR_ref, axis=1), gravity_link_floor_mps2)
    for i in range(1, n):
        w = 1.0 / sig_link[i - 1]
        Gb = Gam_bar[i - 1]
        GbP = Gb @ P_step
        for c in range(3):
            put(row + c, iG(i) + c, w)
            for d in range(3):
                put(row + c, iG(i - 1) + d, -w * P_step[c, d])
                put(row + c, iR(i) + d, -w * Gb[c, d])
                put(row + c, iR(i - 1) + d, w * GbP[c, d])
            rhs.append(w * float(Gb[c] @ dR_ref[i - 1]))
        row += 3
    # known positions
    for j, (R_obs, S) in known_R.items():
        W = _whitener(S, f"known_R[{j}]")
        for c in range(3):
            for d in range(3):
                put(row + c, iR(j) + d, W[c, d])
        rhs.extend(W @ (np.asarray(R_obs, float) - R_ref[j]))
        row += 3
    # known gravitation
    for j, (G_obs, sg) in known_G.items():
        if not sg > 0:
            raise ConfigError(f"known_G[{j}] sigma: expected > 0, got {sg!r}")
        for c in range(3):
            put(row + c, iG(j) + c, 1.0 / sg)
        rhs.extend(np.asarray(G_obs, float) / sg)
        row += 3

    m, nx = row, 6 * n
    J = sp.csc_matrix((vals, (rows, cols)), shape=(m, nx))
    b = np.asarray(rhs)
    K = sp.bmat([[sp.identity(m, format="csc"), J], [J.T, None]], format="csc")
    lu = splu(K)
    sol = lu.solve(np.concatenate([b, np.zeros(nx)]))
    x = sol[m:]
    res = b - J @ x
    R = R_ref + x[: 3 * n].reshape(n, 3)
    G = x[3 * n :].reshape(n, 3)
    P = sig = None
    if covariance:
        P = np.empty((n, 3, 3))
        chunk = 192
        for k0 in range(0, 3 * n, chunk):
            k1 = min(3 * n, k0 + chunk)
            E = np.zeros((m + nx, k1 - k0))
            E[m + np.arange(k0, k1), np.arange(k1 - k0)] = 1.0
            X = -lu.solve(E)[m:]
            for c in range(k0, k1):
                P.reshape(n * 3, 3)[c] = X[3 * (c // 3) : 3 * (c // 3) + 3, c - k0]
        P = 0.5 * (P + np.swapaxes(P, 1, 2))
        sig = np.sqrt(np.einsum("nii->ni", P))
    return BvpResult(t.copy(), R, G, P, sig, float(res @ res), int(m - nx))


def _whitener(S, name: str) -> np.ndarray:
    """``W`` with ``W^T W = S^-1`` from a sigma vector (3,) or a covariance (3, 3)."""
    S = np.asarray(S, dtype=float)
    if S.shape == (3,):
        if not (S > 0).all():
            raise ConfigError(f"{name} sigma: expected > 0, got {S!r}")
        return np.diag(1.0 / S)
    if S.shape == (3, 3):
        L = np.linalg.cholesky(S)
        return np.linalg.inv(L)
    raise DataError(f"{name}: expected a sigma (3,) or covariance (3, 3), got shape {S.shape}")
