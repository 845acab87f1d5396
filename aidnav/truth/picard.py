"""Chebyshev-Picard integration of a smooth, non-stiff ODE on one interval.

On ``[a, b]`` the solution is a Chebyshev series of degree ``K + 1`` whose derivative
interpolates ``f(t, y)`` at the ``K + 1`` Chebyshev points of the first kind; the series
is found by Picard iteration, which converges geometrically when the Lipschitz constant
of ``f`` times the half-interval is small (for navigation on the Earth it is about
``1e-4`` per second). For an analytic right-hand side the result is accurate to
rounding, its derivative matches ``f`` to rounding, and it is evaluated anywhere on the
interval without further work (dense output of spectral accuracy).
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np
from numpy.polynomial import chebyshev as cheb


class ChebyshevPicard:
    """Integrator of ``y' = f(t, y)`` on an interval by Chebyshev-Picard iteration.

    Parameters
    ----------
    degree : int
        Degree ``K`` of the interpolant of ``f`` (``K + 1`` nodes); the solution has
        degree ``K + 1``.
    max_iterations : int
        Picard iterations allowed before giving up.
    """

    def __init__(self, degree: int = 24, max_iterations: int = 60):
        k = degree + 1
        self.degree = degree
        self.max_iterations = max_iterations
        self.tau = np.cos(np.pi * (np.arange(k) + 0.5) / k)[::-1]
        T = cheb.chebvander(self.tau, degree)  # (k, k): T_j(tau_i)
        self._values_to_coef = np.linalg.inv(T)
        integ = np.column_stack([cheb.chebint(np.eye(k)[j], lbnd=-1.0) for j in range(k)])  # (k+1, k)
        self._coef_to_integral_coef = integ
        self._values_to_integral_nodes = cheb.chebvander(self.tau, degree + 1) @ integ @ self._values_to_coef

    def solve(
        self,
        f: Callable[[np.ndarray, np.ndarray], np.ndarray],
        a: float,
        b: float,
        y_a: np.ndarray,
        atol: np.ndarray,
        rtol: float = 1e-14,
    ) -> tuple[np.ndarray, bool]:
        """Solve on ``[a, b]`` from ``y(a) = y_a``.

        Parameters
        ----------
        f : callable
            ``f(t (k,), y (k, m)) -> (k, m)``, vectorised over the nodes.
        a, b : float
            Interval ends, ``b > a``.
        y_a : (m,) ndarray
            Initial state.
        atol : (m,) ndarray
            Absolute tolerance per state component (iteration and resolution tests).
        rtol : float
            Relative tolerance on the resolution test.

        Returns
        -------
        coef : (degree + 2, m) ndarray
            Chebyshev coefficients of ``y`` in ``tau = (2 t - a - b) / (b - a)``.
        resolved : bool
            False when the trailing coefficients of ``f`` exceed the tolerance: the
            caller should split the interval.

        Raises
        ------
        RuntimeError
            If the Picard iteration does not converge (interval far too long).
        """
        r = 0.5 * (b - a)
        t = 0.5 * (a + b) + r * self.tau
        y_a = np.asarray(y_a, dtype=float)
        Y = np.broadcast_to(y_a, (self.tau.size, y_a.size)).copy()
        for _ in range(self.max_iterations):
            F = f(t, Y)
            Y_new = y_a + r * (self._values_to_integral_nodes @ F)
            change = np.abs(Y_new - Y).max(axis=0)
            Y = Y_new
            if (change <= 0.1 * atol + 4.0 * np.finfo(float).eps * np.abs(Y).max(axis=0)).all():
                break
        else:
            raise RuntimeError(f"Chebyshev-Picard iteration on [{a!r}, {b!r}] did not converge")
        F = f(t, Y)
        c_f = self._values_to_coef @ F
        scale = r * np.abs(c_f).max(axis=0)
        tail = r * np.abs(c_f[-3:]).max(axis=0)
        resolved = bool((tail <= atol + rtol * scale).all())
        coef = r * (self._coef_to_integral_coef @ c_f)
        coef[0] += y_a
        return coef, resolved


def chebval_rows(coef: np.ndarray, row: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Evaluate one of many Chebyshev series per sample (Clenshaw).

    Parameters
    ----------
    coef : (n_series, n_coef, m) ndarray
    row : (n,) int ndarray
        Series used by each sample.
    tau : (n,) ndarray
        Argument in [-1, 1].

    Returns
    -------
    (n, m) ndarray
    """
    return _clenshaw_rows(
        np.ascontiguousarray(coef, dtype=float), np.ascontiguousarray(row, dtype=np.int64), np.ascontiguousarray(tau, dtype=float)
    )


@numba.njit(cache=True)
def _clenshaw_rows(coef, row, tau):
    n, n_coef, m = tau.size, coef.shape[1], coef.shape[2]
    out = np.empty((n, m))
    for i in range(n):
        c = coef[row[i]]
        x2 = 2.0 * tau[i]
        for j in range(m):
            b1 = 0.0
            b2 = 0.0
            for k in range(n_coef - 1, 0, -1):
                b1, b2 = x2 * b1 - b2 + c[k, j], b1
            out[i, j] = 0.5 * x2 * b1 - b2 + c[0, j]
    return out
