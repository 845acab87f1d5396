"""Kalman core of the error-state EKF: predict, Joseph-form update, chi-square gate, NIS.

This module is the package's only import of filterpy: the correction is
:func:`filterpy.kalman.update` (Joseph form ``P = (I - K H) P (I - K H)^T + K R K^T``, which
stays symmetric positive semi-definite for any gain). The covariance propagation ``Phi P Phi^T + Qd`` is
filterpy's ``predict`` without the (zero) state, compiled with numba so that a stack of steps
costs one call, on the block structure of ``Phi`` (:func:`predict`). The gate and the NIS are
computed here, before the update, so a rejected measurement costs no correction;
:func:`gate_inflation` gives the least covariance inflation with which a rejected measurement
would pass.

Measurement convention
----------------------
``z`` is the *error measurement* ``predicted - measured`` (the nominal state's prediction
of the measurement minus the measurement), so that ``z = H x + v`` with the error state
``x`` of :mod:`aidnav.estimation.states` and ``v ~ N(0, R)``.

Closed loop
-----------
The EKF keeps the error state at zero between measurements: after each accepted update
it applies ``dx`` to the nominal state with the signs of :mod:`aidnav.estimation.states`
(navigation blocks subtracted, sensor blocks added) and sets the error state back to
zero; ``P`` is kept (the reset Jacobian is the identity to first order). With ``x = 0``
the innovation is ``z`` itself and ``predict`` needs no state, only ``P``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np
from filterpy.kalman import update as _filterpy_update
from scipy.optimize import brentq
from scipy.stats import chi2 as _chi2

from aidnav.errors import DataError, field_error

DEFAULT_GATE_PROBABILITY = 0.999
"""Default acceptance probability of the chi-square gate."""


@lru_cache(maxsize=64)
def _chi2_quantile(probability: float, dof: int) -> float:
    return float(_chi2.ppf(probability, dof))


@dataclass(frozen=True)
class ChiSquareGate:
    """Chi-square innovation gate: accept when ``NIS <= threshold``.

    Give the threshold as an acceptance probability (the chi-square quantile for the
    measurement dimension) or as a fixed chi-square value; neither means
    ``probability = 0.999``.

    Parameters
    ----------
    probability : float, optional
        Acceptance probability of a consistent measurement, in (0, 1).
    chi2 : float, optional
        Fixed threshold on the NIS, > 0, for every measurement dimension.

    Raises
    ------
    ConfigError
        Both given, or a value out of range.
    """

    probability: float | None = None
    chi2: float | None = None

    def __post_init__(self):
        if self.probability is not None and self.chi2 is not None:
            raise field_error("gate", "either probability or chi2", (self.probability, self.chi2))
        if self.probability is not None and not (0.0 < self.probability < 1.0):
            raise field_error("gate.probability", "a probability in (0, 1)", self.probability)
        if self.chi2 is not None and not (np.isfinite(self.chi2) and self.chi2 > 0.0):
            raise field_error("gate.chi2", "a finite threshold > 0", self.chi2)

    def threshold(self, dof: int) -> float:
        """NIS threshold for a measurement of dimension ``dof``."""
        if self.chi2 is not None:
            return float(self.chi2)
        p = DEFAULT_GATE_PROBABILITY if self.probability is None else self.probability
        return _chi2_quantile(float(p), int(dof))


@dataclass(frozen=True, eq=False)
class UpdateResult:
    """Outcome of one measurement update.

    Attributes
    ----------
    dx : (n,) ndarray
        Correction of the error state, ``x_post = x + dx`` (zeros when rejected).
    P : (n, n) ndarray
        Posterior covariance (Joseph form); the prior when rejected.
    innovation : (m,) ndarray
        ``y = z - H x``.
    S : (m, m) ndarray
        Innovation covariance ``H P H^T + R``.
    nis : float
        Normalised innovation squared ``y^T S^-1 y`` (chi-square with m degrees of
        freedom for a consistent filter).
    accepted : bool
        Whether the gate let the measurement through.
    threshold : float
        Gate threshold used (``inf`` without a gate).
    """

    dx: np.ndarray
    P: np.ndarray
    innovation: np.ndarray
    S: np.ndarray
    nis: float
    accepted: bool
    threshold: float


def predict(P, Phi, Qd, out=None) -> np.ndarray:
    """Propagate the covariance: ``P = Phi P Phi^T + Qd`` (symmetric), over one or more steps.

    ``Phi`` and ``Qd`` may be stacks ``(k, n, n)`` of consecutive steps (from a vectorised
    :func:`aidnav.estimation.error_model.discretize`), applied in order. This is the
    covariance half of :func:`filterpy.kalman.predict`, compiled, because the closed-loop
    filter has no state to predict (it is zero). Each step uses the structure of ``Phi``:
    the rows that hold their diagonal entry alone (the sensor blocks: constant, random walk,
    Gauss-Markov) are a diagonal ``D``, so with the other rows ``d``, ``R = Phi_d P``
    (``d x n``), ``P_dd = R Phi_d^T``, ``P_ds = R_s D`` and ``P_ss = D P_ss D`` (plus
    ``Qd``), the upper triangle computed and mirrored: the dense product to rounding at a
    fraction of its cost.

    Parameters
    ----------
    P : (n, n) array_like
    Phi, Qd : (n, n) or (k, n, n) array_like
    out : (k, n, n) ndarray, optional
        Receives the covariance after each step.

    Returns
    -------
    (n, n) ndarray
        Covariance after the last step (``out[-1]`` with ``out``).
    """
    P = np.asarray(P, dtype=float)
    n = _square("P", P)
    Phi = np.asarray(Phi, dtype=float)
    Qd = np.asarray(Qd, dtype=float)
    for name, a in (("Phi", Phi), ("Qd", Qd)):
        if a.ndim not in (2, 3) or a.shape[-2:] != (n, n):
            raise DataError(f"predict.{name}: expected shape ({n}, {n}) or (k, {n}, {n}), got {a.shape}")
    Phi, Qd = Phi.reshape(-1, n, n), Qd.reshape(-1, n, n)
    if Phi.shape[0] != Qd.shape[0]:
        raise DataError(f"predict.Qd: expected {Phi.shape[0]} steps (as Phi), got {Qd.shape[0]}")
    if out is None:
        out = np.empty((2, n, n))
        propagate_into(P, np.ascontiguousarray(Phi), np.ascontiguousarray(Qd), out, True)
        return out[(Phi.shape[0] - 1) % 2].copy()
    if out.shape != Phi.shape or out.dtype != np.float64 or not out.flags.c_contiguous:
        raise DataError(f"predict.out: expected a C-contiguous float array of shape {Phi.shape}, got {out.shape}")
    propagate_into(P, np.ascontiguousarray(Phi), np.ascontiguousarray(Qd), out, False)
    return out[-1]


@numba.njit(cache=True)
def propagate_into(P, Phi, Qd, out, alternate):
    """``Phi P Phi^T + Qd`` step by step into ``out[s]`` (``alternate``: into ``out[s % 2]``)."""
    n = P.shape[0]
    dyn = np.empty(n, dtype=np.int64)
    is_dyn = np.empty(n, dtype=np.bool_)
    R = np.empty((n, n))
    prev = P
    for s in range(Phi.shape[0]):
        A, Q = Phi[s], Qd[s]
        new = out[s % 2] if alternate else out[s]
        nd = 0
        for i in range(n):
            is_dyn[i] = False
            for j in range(n):
                if j != i and A[i, j] != 0.0:
                    is_dyn[i] = True
                    dyn[nd] = i
                    nd += 1
                    break
        for u in range(nd):  # R = Phi_d P
            i = dyn[u]
            for c in range(n):
                R[u, c] = 0.0
            for j in range(n):
                a = A[i, j]
                if a != 0.0:
                    for c in range(n):
                        R[u, c] += a * prev[j, c]
        for i in range(n):  # static rows
            if not is_dyn[i]:
                for j in range(i, n):
                    if not is_dyn[j]:
                        new[i, j] = A[i, i] * prev[i, j] * A[j, j] + 0.5 * (Q[i, j] + Q[j, i])
                        new[j, i] = new[i, j]
        for u in range(nd):  # dynamic rows
            i = dyn[u]
            for c in range(n):
                if is_dyn[c]:
                    if c < i:
                        continue
                    acc = 0.0
                    for j in range(n):
                        acc += R[u, j] * A[c, j]
                else:
                    acc = R[u, c] * A[c, c]
                new[i, c] = acc + 0.5 * (Q[i, c] + Q[c, i])
                new[c, i] = new[i, c]
        prev = new


def update(x, P, z, H, R, gate: ChiSquareGate | None = ChiSquareGate()) -> UpdateResult:
    """Gate and apply one measurement ``z = H x + v``, ``v ~ N(0, R)``.

    Parameters
    ----------
    x : (n,) array_like
        Prior error state (zeros in the closed loop).
    P : (n, n) array_like
        Prior covariance.
    z : (m,) array_like
        Error measurement (predicted minus measured).
    H : (m, n) array_like
    R : (m, m) array_like
        Measurement noise covariance, positive definite.
    gate : ChiSquareGate or None
        Innovation gate (default: 99.9 %); ``None`` accepts every measurement.

    Returns
    -------
    UpdateResult

    Raises
    ------
    DataError
        Wrong shapes, non-finite values, or an innovation covariance that is not
        positive definite.
    """
    x, P, z, H, R = (np.asarray(a, dtype=float) for a in (x, P, z, H, R))
    n = _square("P", P)
    z = np.atleast_1d(z)
    m = z.shape[0]
    for name, a, shape in (("x", x, (n,)), ("z", z, (m,)), ("H", H, (m, n)), ("R", R, (m, m))):
        if a.shape != shape:
            raise DataError(f"update.{name}: expected shape {shape}, got {a.shape}")
        if not np.isfinite(a).all():
            raise DataError(f"update.{name}: expected finite values, got {a!r}")
    return gated_update(x, P, z, H, R, np.inf if gate is None else gate.threshold(m))


def gated_update(x, P, z, H, R, threshold: float) -> UpdateResult:
    """:func:`update` of arrays of checked shapes (float, ``z`` (m,)) with the gate's ``threshold`` on the NIS.

    Raises
    ------
    DataError
        An innovation covariance that is not positive definite, or a non-finite innovation.
    """
    y, S, nis, ok = _innovation(x, P, z, H, R)  # P H^T is filterpy's to form again
    if not ok:
        raise DataError(f"update.S: expected a positive-definite innovation covariance, got {S!r}")
    if not np.isfinite(nis):
        raise DataError(f"update.z: expected finite values, got {z!r}")
    if nis > threshold:
        return UpdateResult(np.zeros(len(x)), P, y, S, nis, False, threshold)
    x_post, P_post = _filterpy_update(x, P, z, R, H)
    return UpdateResult(x_post - x, 0.5 * (P_post + P_post.T), y, S, nis, True, threshold)


@numba.njit(cache=True)
def _innovation(x, P, z, H, R):
    """``y = z - H x``, ``S = H P H^T + R`` (symmetrised), the NIS ``y^T S^-1 y`` from the Cholesky factor of ``S``,
    and whether ``S`` is positive definite."""
    n, m = P.shape[0], H.shape[0]
    y = z - H @ x
    U = np.zeros((n, m))
    for c in range(m):
        for j in range(n):
            h = H[c, j]
            if h != 0.0:
                for i in range(n):
                    U[i, c] += P[i, j] * h
    S = np.empty((m, m))
    for a in range(m):
        for b in range(a, m):
            acc = 0.0
            for j in range(n):
                acc += H[a, j] * U[j, b]
            S[a, b] = S[b, a] = acc + 0.5 * (R[a, b] + R[b, a])
    L = np.zeros((m, m))
    for a in range(m):
        for b in range(a + 1):
            acc = S[a, b]
            for c in range(b):
                acc -= L[a, c] * L[b, c]
            if a == b:
                if not acc > 0.0:
                    return y, S, np.nan, False
                L[a, a] = np.sqrt(acc)
            else:
                L[a, b] = acc / L[b, b]
    u = y.copy()  # L^-1 y
    for a in range(m):
        for c in range(a):
            u[a] -= L[a, c] * u[c]
        u[a] /= L[a, a]
    return y, S, u @ u, True


def gate_inflation(x, P, z, H, R, gate: ChiSquareGate, D) -> float | None:
    """Least inflation ``P + beta D`` that brings a rejected measurement to the gate's edge.

    ``D`` is the shape of the inflation (positive semi-definite), ``beta >= 0`` the smallest
    value with which the part of the NIS that ``D`` can explain equals the gate threshold of
    that part's dimension: with ``M = H D H^T`` of rank ``r`` and ``S = L L^T``, the NIS
    ``y^T (S + beta M)^-1 y`` is a sum over the eigenvectors of ``L^-1 M L^-T``, decreasing in
    ``beta`` in the ``r`` directions ``M`` reaches, and those are brought to ``threshold(r)``.
    For ``r = m`` (every innovation direction reached) the NIS then equals the threshold.

    Parameters
    ----------
    x, P, z, H, R
        As :func:`update`.
    gate : ChiSquareGate
    D : (n, n) array_like
        Shape of the inflation, symmetric positive semi-definite.

    Returns
    -------
    float or None
        ``beta``; ``None`` when the measurement passes the gate as it is (0 when it does not
        but ``D`` cannot lower the part of its NIS above the threshold).

    Raises
    ------
    DataError
        As :func:`update`.
    """
    res = update(x, P, z, H, R, gate)
    if res.accepted:
        return None
    H = np.atleast_2d(np.asarray(H, dtype=float))
    L = np.linalg.cholesky(res.S)
    LiH = np.linalg.solve(L, H)
    W = LiH @ np.asarray(D, dtype=float) @ LiH.T  # L^-1 M L^-T
    lam, V = np.linalg.eigh(0.5 * (W + W.T))
    seen = lam > len(lam) * np.finfo(float).eps * max(lam.max(), 0.0)
    if not seen.any():
        return 0.0
    u2 = (V.T @ np.linalg.solve(L, res.innovation))[seen] ** 2
    lam = lam[seen]
    target = gate.threshold(int(seen.sum()))
    if not u2.sum() > target:
        return 0.0
    hi = u2.sum() / (target * lam.min())  # there the sum is below the target
    return float(brentq(lambda b: np.sum(u2 / (1.0 + b * lam)) - target, 0.0, hi, xtol=1e-300, rtol=1e-12))


def _square(name: str, P: np.ndarray) -> int:
    if P.ndim != 2 or P.shape[0] != P.shape[1]:
        raise DataError(f"kalman.{name}: expected a square matrix, got shape {P.shape}")
    if not np.isfinite(P).all():
        raise DataError(f"kalman.{name}: expected finite values, got a non-finite entry")
    return P.shape[0]
