"""Filter consistency: NEES and NIS with their chi-square acceptance bands (Bar-Shalom et al. 2001, ch. 5.4).

For a consistent filter the normalised estimation error squared ``NEES = e^T P^-1 e`` of a
``d``-dimensional state is chi-square with ``d`` degrees of freedom, and so is the
normalised innovation squared ``NIS = y^T S^-1 y`` of a ``d``-dimensional measurement.

Monte Carlo bands
-----------------
The average of ``N`` independent runs at one epoch, ``eps_bar = (1/N) sum_i NEES_i``, has
``N eps_bar ~ chi2(N d)``: its two-sided band of probability ``p`` is
``[chi2_{(1-p)/2}(N d) / N, chi2_{(1+p)/2}(N d) / N]`` (:func:`chi2_band`). The fraction of
epochs whose run average lies in that band should be close to ``p``.

For the mean over runs *and* epochs the same band is used: the time average of each run is
a sample whose variance is at most that of one epoch (the epochs of one run are correlated,
so they cannot be counted as independent samples), so the ``N``-run band is the
conservative one for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import chdtri  # chi2.ppf(q, k) is chdtri(k, 1 - q); scipy.stats costs a second to import

from aidnav.errors import DataError, field_error


def nees(e, P) -> np.ndarray:
    """Normalised estimation error squared ``e^T P^-1 e`` of each epoch.

    Parameters
    ----------
    e : (n, d) array_like
        Estimation errors (estimate minus truth).
    P : (n, d, d) array_like
        Their covariances (positive definite).

    Returns
    -------
    (n,) ndarray

    Raises
    ------
    DataError
        Mismatched shapes, non-finite values or a covariance that is not positive definite.
    """
    e = np.asarray(e, dtype=float)
    P = np.asarray(P, dtype=float)
    if e.ndim != 2 or P.shape != e.shape + (e.shape[1],):
        raise DataError(f"nees: expected e (n, d) and P (n, d, d), got {e.shape} and {P.shape}")
    if not (np.isfinite(e).all() and np.isfinite(P).all()):
        raise DataError("nees: expected finite errors and covariances, got a non-finite value")
    # scale each state to unit sigma first: navigation covariances span 1e-12 rad^2 to 1e2 m^2
    s = np.sqrt(np.einsum("nii->ni", P))
    if (s <= 0).any():
        raise DataError("nees.P: expected positive variances, got a zero or negative one")
    Pn = P / (s[:, :, None] * s[:, None, :])
    en = e / s
    try:
        L = np.linalg.cholesky(Pn)
    except np.linalg.LinAlgError:
        raise DataError("nees.P: expected positive-definite covariances, got a singular one") from None
    u = np.linalg.solve(L, en[..., None])[..., 0]
    return np.einsum("ni,ni->n", u, u)


def chi2_band(dof: int, n_runs: int = 1, probability: float = 0.95) -> tuple[float, float]:
    """Two-sided band of probability ``probability`` for the average of ``n_runs`` chi-square(``dof``) values."""
    if not (isinstance(dof, (int, np.integer)) and dof >= 1):
        raise field_error("dof", "an integer >= 1", dof)
    if not (isinstance(n_runs, (int, np.integer)) and n_runs >= 1):
        raise field_error("n_runs", "an integer >= 1", n_runs)
    if not 0.0 < probability < 1.0:
        raise field_error("probability", "a probability in (0, 1)", probability)
    k = int(dof) * int(n_runs)
    lo, hi = chdtri(k, [(1.0 + probability) / 2.0, (1.0 - probability) / 2.0])
    return float(lo / n_runs), float(hi / n_runs)


@dataclass(frozen=True)
class ConsistencyReport:
    """Monte Carlo consistency of one statistic (NEES or NIS).

    Attributes
    ----------
    dof : int
    n_runs : int
    n_epochs : int
    mean : float
        Mean over runs and epochs.
    band : (float, float)
        :func:`chi2_band` of the run average.
    mean_inside : bool
        Whether ``mean`` lies in ``band``.
    fraction_inside : float
        Fraction of epochs whose run average lies in ``band``.
    """

    dof: int
    n_runs: int
    n_epochs: int
    mean: float
    band: tuple[float, float]
    mean_inside: bool
    fraction_inside: float

    def as_dict(self) -> dict:
        return {
            "dof": self.dof,
            "n_runs": self.n_runs,
            "n_epochs": self.n_epochs,
            "mean": self.mean,
            "band": list(self.band),
            "mean_inside": self.mean_inside,
            "fraction_inside": self.fraction_inside,
        }


def monte_carlo_consistency(values, dof: int, probability: float = 0.95) -> ConsistencyReport:
    """Consistency of per-epoch NEES (or NIS) values of ``N`` runs at common epochs.

    Parameters
    ----------
    values : (N, n_epochs) array_like
        One row per run.
    dof : int
        Degrees of freedom of one value.
    probability : float
        Band probability.
    """
    v = np.asarray(values, dtype=float)
    if v.ndim != 2 or v.size == 0 or not np.isfinite(v).all():
        raise DataError(f"values: expected a finite (runs, epochs) array, got shape {v.shape}")
    n_runs = v.shape[0]
    lo, hi = chi2_band(dof, n_runs, probability)
    avg = v.mean(axis=0)
    mean = float(v.mean())
    return ConsistencyReport(
        int(dof), n_runs, v.shape[1], mean, (lo, hi), bool(lo <= mean <= hi), float(np.mean((avg >= lo) & (avg <= hi)))
    )
