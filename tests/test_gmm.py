"""The CEM's Gaussian mixtures: EM against scikit-learn's from the same start, k-means++ seeds,
sampling moments, and the errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from gqcnn.gmm import (
    em,
    fit_mixture,
    kmeans_plusplus_seeds,
    m_step,
    sample_mixture,
)


def _problem(rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """Standardised-CEM-like data: 2-80 points in 5-D around up to three centres, k = 40 %."""
    n = int(rng.integers(2, 80))
    x = rng.normal(size=(n, 5)) + 3.0 * rng.integers(0, 3, size=(n, 1))
    return x, int(min(max(np.ceil(0.4 * n), 1), n))


def test_em_is_scikit_learns_from_the_same_start():
    rng = np.random.default_rng(0)
    for _ in range(60):
        x, k = _problem(rng)
        resp = np.zeros((len(x), k))
        resp[kmeans_plusplus_seeds(x, k, rng), np.arange(k)] = 1.0
        _, means, cov = m_step(x, resp, 0.01)
        ours = em(x, np.full(k, 1.0 / k), means, cov, 0.01)
        ref = GaussianMixture(k, covariance_type="full", reg_covar=0.01,
                              weights_init=np.full(k, 1.0 / k), means_init=means,
                              precisions_init=np.linalg.inv(cov))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            ref.fit(x)
        assert ours.n_iter == ref.n_iter_
        assert ours.converged == ref.converged_
        np.testing.assert_allclose(ours.weights, ref.weights_, atol=1e-10)
        np.testing.assert_allclose(ours.means, ref.means_, atol=1e-10)
        np.testing.assert_allclose(ours.covariances, ref.covariances_, atol=1e-10)
        np.testing.assert_allclose(ours.cholesky @ np.swapaxes(ours.cholesky, 1, 2),
                                   ours.covariances, atol=1e-12)


def test_kmeans_plusplus_seeds_one_per_separated_cluster_and_repeat_per_seed():
    rng = np.random.default_rng(1)
    centres = np.array([[0.0] * 5, [50.0] * 5, [-50.0, 50.0, 0.0, 0.0, 0.0]])
    x = np.concatenate([c + rng.normal(scale=0.1, size=(20, 5)) for c in centres])
    for seed in range(20):
        seeds = kmeans_plusplus_seeds(x, 3, np.random.default_rng(seed))
        assert sorted(seeds // 20) == [0, 1, 2]
        np.testing.assert_array_equal(seeds, kmeans_plusplus_seeds(x, 3,
                                                                   np.random.default_rng(seed)))
    same = np.ones((6, 5))  # every row alike: still k seeds
    assert len(kmeans_plusplus_seeds(same, 4, rng)) == 4


def test_fit_finds_two_clusters_and_samples_have_the_mixtures_moments():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(300, 5))
    b = 0.5 * rng.normal(size=(100, 5)) + 6.0
    mix = fit_mixture(np.concatenate([a, b]), 2, rng, reg_covar=1e-6)
    order = np.argsort(mix.means[:, 0])
    np.testing.assert_allclose(mix.weights[order], [0.75, 0.25], atol=0.01)
    np.testing.assert_allclose(mix.means[order[1]], b.mean(axis=0), atol=1e-3)
    draws = sample_mixture(mix, 200_000, rng)
    mean = mix.weights @ mix.means
    second = sum(w * (c + np.outer(m, m)) for w, m, c in zip(mix.weights, mix.means,
                                                              mix.covariances))
    np.testing.assert_allclose(draws.mean(axis=0), mean, atol=0.02)
    np.testing.assert_allclose(np.cov(draws.T, bias=True), second - np.outer(mean, mean),
                               atol=0.05)
    again = sample_mixture(mix, 50, np.random.default_rng(7))
    np.testing.assert_array_equal(again, sample_mixture(mix, 50, np.random.default_rng(7)))


def test_bad_fits_are_value_errors():
    rng = np.random.default_rng(3)
    with pytest.raises(ValueError, match="N >= 2"):
        fit_mixture(np.zeros((1, 5)), 1, rng)
    with pytest.raises(ValueError, match="k <= N"):
        fit_mixture(np.zeros((3, 5)), 4, rng)
    with pytest.raises(ValueError, match="ill-defined covariance"):
        fit_mixture(np.ones((4, 5)), 2, rng, reg_covar=0.0)
    with pytest.raises(ValueError, match="at least one sample"):
        sample_mixture(fit_mixture(rng.normal(size=(4, 5)), 1, rng), 0, rng)
