"""The Gaussian mixtures of the CEM policy: k-means++ seeding, EM for full covariances and
sampling, each over arrays of all components at once.

scikit-learn's ``GaussianMixture`` loops over components in Python (a Cholesky factor, a
triangular solve and a log-density per component and iteration) and validates its inputs on
every call; for the CEM's problems (tens of elites, up to tens of components, 5 features) that
overhead was most of a plan's fitting time (~25 ms a fit), and heaps, whose elites spread over
several objects, take twice the EM iterations of one object. The EM here is scikit-learn's
(``covariance_type="full"``, ``10 eps`` added to each component's weight, ``reg_covar`` on the
covariance diagonals, stopping when the mean log-likelihood changes by less than ``tol``;
tested against it from the same start); the seeding is scikit-learn's greedy k-means++
(``2 + floor(ln k)`` candidates a centre, the one that lowers the potential most kept), and
sampling draws each component's share from one multinomial and its points through the
Cholesky factor of its covariance. All draws come from one ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: the message of a fit whose covariance is not positive definite
ILL_DEFINED = ("a mixture component has an ill-defined covariance (collapsed samples); "
               "raise reg_covar or use fewer components")


@dataclass(frozen=True)
class Mixture:
    """A fitted mixture of K Gaussians in D dimensions.

    weights : (K,) summing to 1; means : (K, D); covariances : (K, D, D); cholesky : (K, D, D)
    lower-triangular L with L L^T = covariance; n_iter : EM iterations run; converged : whether
    the mean log-likelihood settled within ``tol`` before ``max_iter``.
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    cholesky: np.ndarray
    n_iter: int
    converged: bool


def kmeans_plusplus_seeds(x: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """(k,) int — distinct-where-possible rows of x (N, D) chosen by greedy k-means++: the first
    uniformly, each next among ``2 + floor(ln k)`` rows drawn with probability proportional to
    the squared distance to the nearest chosen row, the one leaving the smallest total."""
    n = len(x)
    trials = 2 + int(math.log(k))
    sq = np.einsum("nd,nd->n", x, x)
    first = int(rng.integers(n))
    chosen = [first]
    nearest = np.maximum(sq + sq[first] - 2.0 * x @ x[first], 0.0)  # (N,)
    for _ in range(1, k):
        total = nearest.sum()
        if total <= 0.0:  # every row coincides with a chosen one
            cand = rng.integers(n, size=trials)
        else:
            cum = np.cumsum(nearest)
            cand = np.minimum(np.searchsorted(cum, rng.random(trials) * total), n - 1)
        d = np.maximum(sq[cand, None] + sq[None, :] - 2.0 * x[cand] @ x.T, 0.0)  # (T, N)
        d = np.minimum(nearest[None, :], d)
        best = int(np.argmin(d.sum(axis=1)))
        chosen.append(int(cand[best]))
        nearest = d[best]
    return np.asarray(chosen)


def _cholesky(covariances: np.ndarray) -> np.ndarray:
    """(K, D, D) lower Cholesky factors; ValueError when a covariance is not positive
    definite."""
    try:
        return np.linalg.cholesky(covariances)
    except np.linalg.LinAlgError as exc:
        raise ValueError(ILL_DEFINED) from exc


def m_step(x: np.ndarray, resp: np.ndarray,
           reg_covar: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(weights (K,) unnormalised, means (K, D), covariances (K, D, D)) of samples x (N, D)
    with responsibilities resp (N, K)."""
    nk = resp.sum(axis=0) + 10 * np.finfo(resp.dtype).eps
    means = (resp.T @ x) / nk[:, None]
    diff = x[None, :, :] - means[:, None, :]  # (K, N, D)
    cov = np.einsum("kn,knd,kne->kde", resp.T, diff, diff) / nk[:, None, None]
    d = x.shape[1]
    cov[:, np.arange(d), np.arange(d)] += reg_covar
    return nk, means, cov


def e_step(x: np.ndarray, weights: np.ndarray, means: np.ndarray,
           cholesky: np.ndarray) -> tuple[float, np.ndarray]:
    """(mean log-likelihood, log responsibilities (N, K)) of samples x (N, D) under a mixture
    of weights (K,), means (K, D) and covariance factors (K, D, D)."""
    d = x.shape[1]
    diff = x[None, :, :] - means[:, None, :]  # (K, N, D)
    y = np.linalg.solve(cholesky, np.swapaxes(diff, 1, 2))  # (K, D, N): L^-1 (x - mu)
    log_det = np.log(np.diagonal(cholesky, axis1=1, axis2=2)).sum(axis=1)  # (K,)
    log_prob = -0.5 * (d * math.log(2 * math.pi) + np.square(y).sum(axis=1).T) - log_det
    weighted = log_prob + np.log(weights)
    top = weighted.max(axis=1, keepdims=True)
    norm = (top + np.log(np.exp(weighted - top).sum(axis=1, keepdims=True)))[:, 0]
    with np.errstate(under="ignore"):
        log_resp = weighted - norm[:, None]
    return float(norm.mean()), log_resp


def em(x: np.ndarray, weights: np.ndarray, means: np.ndarray, covariances: np.ndarray,
       reg_covar: float, max_iter: int = 100, tol: float = 1e-3) -> Mixture:
    """EM on x (N, D) from a mixture (weights (K,), means (K, D), covariances (K, D, D)) until
    the mean log-likelihood changes by less than ``tol`` or ``max_iter`` iterations."""
    chol = _cholesky(covariances)
    lower_bound = -math.inf
    converged = False
    n_iter = 0
    while n_iter < max_iter and not converged:
        n_iter += 1
        previous = lower_bound
        lower_bound, log_resp = e_step(x, weights, means, chol)
        weights, means, covariances = m_step(x, np.exp(log_resp), reg_covar)
        weights = weights / weights.sum()
        chol = _cholesky(covariances)
        converged = abs(lower_bound - previous) < tol
    return Mixture(weights, means, covariances, chol, n_iter, converged)


def fit_mixture(x: np.ndarray, k: int, rng: np.random.Generator, reg_covar: float = 1e-6,
                max_iter: int = 100, tol: float = 1e-3) -> Mixture:
    """A mixture of ``k`` full-covariance Gaussians fitted to x (N, D) by EM: each component
    starts as one k-means++ seed row's (its covariance ``reg_covar I``), with weight 1/k.

    Raises ValueError when k < 1 or N < max(k, 2), or a covariance is not positive definite."""
    x = np.asarray(x, dtype=np.float64)
    n = len(x)
    if k < 1 or n < max(k, 2):
        raise ValueError(f"need 1 <= k <= N and N >= 2 samples, got k = {k}, N = {n}")
    resp = np.zeros((n, k))
    resp[kmeans_plusplus_seeds(x, k, rng), np.arange(k)] = 1.0
    _, means, cov = m_step(x, resp, reg_covar)
    return em(x, np.full(k, 1.0 / k), means, cov, reg_covar, max_iter, tol)


def sample_mixture(mixture: Mixture, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, D) float64 draws from ``mixture``, grouped by component (a multinomial share each,
    ``mean + L z`` with z standard normal)."""
    if n < 1:
        raise ValueError(f"need at least one sample, got {n}")
    counts = rng.multinomial(n, mixture.weights / mixture.weights.sum())
    comp = np.repeat(np.arange(len(counts)), counts)
    z = rng.standard_normal((n, mixture.means.shape[1]))
    return np.einsum("nde,ne->nd", mixture.cholesky[comp], z) + mixture.means[comp]
