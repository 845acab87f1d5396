"""Seeded error processes: statistics against their continuous-time definitions."""

import numpy as np
import pytest

from aidnav.errors import ConfigError
from aidnav.sensors import processes as p


def rel_sampling_error(n_independent: float) -> float:
    """4-sigma relative sampling error of a variance estimate from n independent samples.

    Four sigma because each test makes several checks: the family-wise false-alarm rate
    stays below 1e-3.
    """
    return 4.0 * np.sqrt(2.0 / n_independent)


def test_white_noise_sample_sigma_is_density_over_root_dt():
    rng = np.random.default_rng(0)
    n, dt, density = 100_000, 0.01, np.array([1e-3, 2e-3, 5e-3])
    x = p.white_noise(rng, n, density, dt)
    ratio = x.var(axis=0) / (density**2 / dt)
    assert np.all(np.abs(ratio - 1.0) < rel_sampling_error(n))
    # the integral is a random walk of density `density`: var of the sum over 1 s = density^2 * 1 s
    sums = x.reshape(-1, 100, 3).sum(axis=1) * dt
    ratio = sums.var(axis=0) / density**2
    assert np.all(np.abs(ratio - 1.0) < rel_sampling_error(n / 100))


def test_random_walk_variance_grows_linearly():
    rng = np.random.default_rng(1)
    runs, n, dt, q = 2000, 400, 0.5, 0.3
    x = np.stack([p.random_walk(rng, n, q, dt, shape=()) for _ in range(runs)])
    assert np.all(x[:, 0] == 0.0)
    t = np.arange(n) * dt
    for k in (50, 200, 399):
        assert x[:, k].var() / (q**2 * t[k]) == pytest.approx(1.0, abs=rel_sampling_error(runs))


def test_gauss_markov_variance_and_correlation_time():
    rng = np.random.default_rng(2)
    sigma, tau, dt, n = 2.0, 50.0, 1.0, 400_000
    x = p.gauss_markov(rng, n, sigma, tau, dt, shape=())
    n_eff = n * dt / (2 * tau)  # independent samples of a GM process
    assert x.var() / sigma**2 == pytest.approx(1.0, abs=rel_sampling_error(n_eff))
    for lag in (10, 50, 100):
        rho = np.mean(x[:-lag] * x[lag:]) / x.var()
        assert rho == pytest.approx(np.exp(-lag * dt / tau), abs=4.0 / np.sqrt(n_eff))


def test_gauss_markov_is_stationary_from_the_first_sample():
    rng = np.random.default_rng(3)
    first = np.array([p.gauss_markov(rng, 2, 1.5, 100.0, 1.0, shape=())[0] for _ in range(4000)])
    assert first.var() / 1.5**2 == pytest.approx(1.0, abs=rel_sampling_error(4000))


def test_quantization_step_and_remainder_carry():
    rng = np.random.default_rng(4)
    x = rng.normal(0.0, 0.37, size=(5000, 3))
    step = np.array([0.1, 0.05, 0.0])
    q = p.quantize(x, step)
    for j in range(2):
        np.testing.assert_allclose(np.round(q[:, j] / step[j]) * step[j], q[:, j], atol=1e-12)
        assert np.abs(np.cumsum(q[:, j] - x[:, j])).max() <= step[j] / 2 + 1e-12
    np.testing.assert_array_equal(q[:, 2], x[:, 2])


def test_same_seed_same_samples_bit_for_bit():
    def draw(seed):
        rng = np.random.default_rng(seed)
        return np.concatenate([p.white_noise(rng, 100, 1.0, 0.1), p.random_walk(rng, 100, 1.0, 0.1), p.gauss_markov(rng, 100, 1.0, 5.0, 0.1)])

    assert np.array_equal(draw(7), draw(7))
    assert not np.array_equal(draw(7), draw(8))


@pytest.mark.parametrize(
    "call",
    [
        lambda rng: p.white_noise(rng, 10, -1.0, 0.1),
        lambda rng: p.random_walk(rng, 10, np.nan, 0.1),
        lambda rng: p.gauss_markov(rng, 10, 1.0, 0.0, 0.1),
        lambda rng: p.gauss_markov(rng, 10, -1.0, 5.0, 0.1),
        lambda rng: p.quantize(np.zeros((3, 3)), -0.1),
    ],
)
def test_non_physical_parameters_are_rejected(call):
    with pytest.raises(ConfigError, match="expected"):
        call(np.random.default_rng(0))
