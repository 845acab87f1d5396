"""NEES/NIS statistics and chi-square bands against sampled Gaussian errors and scipy's quantiles."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binom, chi2

from aidnav.analysis.consistency import chi2_band, monte_carlo_consistency, nees
from aidnav.errors import ConfigError, DataError


def random_covariances(rng, n, d, spread=(-12.0, 2.0)):
    """Covariances whose sigmas span ``spread`` decades (rad^2 to m^2) with random correlations."""
    out = np.empty((n, d, d))
    for i in range(n):
        A = rng.normal(size=(d, d))
        corr = A @ A.T + d * np.eye(d)
        s = np.sqrt(np.diag(corr))
        corr /= np.outer(s, s)
        sig = 10.0 ** (0.5 * rng.uniform(*spread, d))
        out[i] = corr * np.outer(sig, sig)
    return out


def test_nees_of_gaussian_errors_is_chi_square():
    """e ~ N(0, P): the NEES sample follows chi2(d); mean within 4 standard errors, KS-like quantiles."""
    rng = np.random.default_rng(7)
    n, d = 4000, 9
    P = random_covariances(rng, n, d)
    L = np.linalg.cholesky(P)
    e = np.einsum("nij,nj->ni", L, rng.standard_normal((n, d)))
    v = nees(e, P)
    assert abs(v.mean() - d) < 4 * np.sqrt(2 * d / n)
    for q in (0.1, 0.5, 0.9):
        assert abs(np.mean(v <= chi2.ppf(q, d)) - q) < 4 * np.sqrt(q * (1 - q) / n)


def test_nees_matches_the_direct_formula_for_a_well_scaled_case():
    rng = np.random.default_rng(3)
    P = random_covariances(rng, 5, 4, spread=(-1.0, 1.0))
    e = rng.normal(size=(5, 4))
    direct = np.einsum("ni,ni->n", e, np.linalg.solve(P, e[..., None])[..., 0])
    np.testing.assert_allclose(nees(e, P), direct, rtol=1e-10)


def test_chi2_band_is_the_run_average_quantile():
    lo, hi = chi2_band(9, 50, 0.95)
    assert lo == pytest.approx(chi2.ppf(0.025, 450) / 50)
    assert hi == pytest.approx(chi2.ppf(0.975, 450) / 50)
    assert lo < 9 < hi
    lo1, hi1 = chi2_band(1, 1, 0.95)
    assert (lo1, hi1) == pytest.approx((0.000982069, 5.023886), rel=1e-5)


def test_monte_carlo_consistency_accepts_a_consistent_and_rejects_an_overconfident_filter():
    rng = np.random.default_rng(11)
    runs, epochs, d = 50, 400, 9
    consistent = chi2.rvs(d, size=(runs, epochs), random_state=rng)
    rep = monte_carlo_consistency(consistent, d)
    assert rep.mean_inside
    # each epoch is inside with probability 0.95: a binomial lower bound at 1e-4
    assert rep.fraction_inside >= binom.ppf(1e-4, epochs, 0.95) / epochs
    overconfident = monte_carlo_consistency(1.3 * consistent, d)  # covariances 30 % too small
    assert not overconfident.mean_inside and overconfident.fraction_inside < 0.2
    assert rep.as_dict()["band"] == list(rep.band)


@pytest.mark.parametrize(
    "call, error",
    [
        (lambda: nees(np.zeros((2, 3)), np.zeros((2, 3, 3))), DataError),
        (lambda: nees(np.zeros((2, 3)), np.tile(np.eye(3), (3, 1, 1))), DataError),
        (lambda: nees(np.full((1, 2), np.nan), np.eye(2)[None]), DataError),
        (lambda: nees(np.zeros((1, 2)), np.array([[[1.0, 2.0], [2.0, 1.0]]])), DataError),
        (lambda: chi2_band(0, 5), ConfigError),
        (lambda: chi2_band(3, 5, 1.5), ConfigError),
        (lambda: monte_carlo_consistency(np.zeros(5), 3), DataError),
    ],
)
def test_bad_input_raises(call, error):
    with pytest.raises(error):
        call()
