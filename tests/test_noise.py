"""Dex-Net 2.0 depth noise: gamma moments, Gaussian-process variance and correlation, seeds,
batches and invalid pixels."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dexgen.scene.noise import (
    apply_depth_noise,
    gaussian_process_correlation,
    gaussian_process_noise,
    sample_gamma,
)


def _lag_correlation(eps: np.ndarray, lag: int, axis: int) -> float:
    """Sample correlation (zero mean known) of (N, H, W) noise at ``lag`` pixels along ``axis``."""
    n = eps.shape[axis]
    a = np.take(eps, range(0, n - lag), axis=axis)
    b = np.take(eps, range(lag, n), axis=axis)
    return float(np.mean(a * b) / np.sqrt(np.mean(a * a) * np.mean(b * b)))


def test_gamma_moments():
    alpha = sample_gamma(np.random.default_rng(0), size=200_000)
    # Standard errors: mean 0.0316 / sqrt(2e5) = 7e-5; std about half of that.
    assert abs(alpha.mean() - 1.0) < 4e-4
    assert abs(alpha.std() - 1.0 / math.sqrt(1000.0)) < 4e-4
    assert isinstance(sample_gamma(np.random.default_rng(0)), float)
    with pytest.raises(ValueError, match="shape and scale"):
        sample_gamma(np.random.default_rng(0), shape=0.0)


def test_exact_correlation_is_the_squared_exponential_kernel():
    lags = np.arange(12)
    bw = math.sqrt(2.0)
    rho = gaussian_process_correlation(lags, bw)
    assert rho[0] == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(rho, np.exp(-lags**2 / (2 * bw * bw)), atol=2e-4)
    np.testing.assert_allclose(gaussian_process_correlation(lags, 3.0),
                               np.exp(-lags**2 / 18.0), atol=1e-5)
    assert gaussian_process_correlation(1, 0.0) == 0.0


@pytest.fixture(scope="module")
def gp_batch():
    return gaussian_process_noise(np.random.default_rng(1), (16, 96, 128))


def test_gp_std(gp_batch):
    assert gp_batch.shape == (16, 96, 128)
    # ~2e5 pixels, correlated over ~2 pi l^2 ~ 13 px: relative standard error ~1%.
    assert abs(gp_batch.std() - 0.005) < 2.5e-4
    assert abs(gp_batch.mean()) < 2.5e-4


@pytest.mark.parametrize("axis", [1, 2])
def test_gp_correlation_at_1_and_3_px(gp_batch, axis):
    for lag in (1, 3):
        expected = math.exp(-lag**2 / 4.0)  # exp(-d^2 / (2 l^2)), l = sqrt(2)
        assert _lag_correlation(gp_batch, lag, axis) == pytest.approx(expected, abs=0.02)
    # Diagonal lag (1, 1): rho = a(1)^2 = exp(-2 / 4).
    diag = np.mean(gp_batch[:, 1:, 1:] * gp_batch[:, :-1, :-1]) / gp_batch.var()
    assert diag == pytest.approx(math.exp(-0.5), abs=0.02)


def test_gp_is_stationary_up_to_the_border(gp_batch):
    # The border pixels have the same variance as the interior (the noise is padded).
    border = np.concatenate([gp_batch[:, 0], gp_batch[:, -1]], axis=1)
    assert abs(border.std() - 0.005) < 5e-4


def test_iid_when_bandwidth_is_zero():
    eps = gaussian_process_noise(np.random.default_rng(2), (64, 64), bandwidth_px=0.0)
    assert abs(_lag_correlation(eps[None], 1, 2)) < 0.05


def test_same_seed_same_noise():
    depth = np.full((4, 32, 32), 0.6, dtype=np.float32)
    a = apply_depth_noise(depth, np.random.default_rng(7))
    b = apply_depth_noise(depth, np.random.default_rng(7))
    c = apply_depth_noise(depth, np.random.default_rng(8))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_zeros_stay_zero_and_dtypes():
    depth = np.full((3, 32, 32), 0.7, dtype=np.float32)
    depth[:, :5] = 0.0
    noisy = apply_depth_noise(depth, np.random.default_rng(3))
    assert noisy.dtype == np.float32 and noisy.shape == depth.shape
    assert np.all(noisy[:, :5] == 0) and np.all(noisy[:, 5:] != 0)
    kept = apply_depth_noise(depth, np.random.default_rng(3), only_valid=False)
    assert np.all(kept[:, :5] != 0)
    single = apply_depth_noise(depth[0].astype(np.float64), np.random.default_rng(3))
    assert single.dtype == np.float64 and single.shape == (32, 32)


def test_each_image_its_own_alpha():
    # Without GP noise, each image is a constant times its input.
    depth = np.ones((2000, 4, 4))
    noisy = apply_depth_noise(depth, np.random.default_rng(4), gp_prob=0.0)
    alpha = noisy[:, 0, 0]
    assert np.all(noisy == alpha[:, None, None])
    assert abs(alpha.std() - 1.0 / math.sqrt(1000.0)) < 3e-3
    # With GP noise on a constant image the residual has std sigma.
    noisy = apply_depth_noise(np.ones((200, 32, 32)), np.random.default_rng(5))
    residual = noisy - noisy.mean(axis=(1, 2), keepdims=True)
    assert abs(residual.std() - 0.005) < 5e-4


def test_gp_prob_selects_images():
    depth = np.ones((1000, 8, 8))
    noisy = apply_depth_noise(depth, np.random.default_rng(6), gp_prob=0.3)
    with_gp = np.ptp(noisy, axis=(1, 2)) > 0
    assert abs(with_gp.mean() - 0.3) < 0.05


def test_bad_inputs_raise():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="depth"):
        apply_depth_noise(np.ones(5), rng)
    with pytest.raises(ValueError, match="gp_prob"):
        apply_depth_noise(np.ones((4, 4)), rng, gp_prob=2.0)
    with pytest.raises(ValueError, match="shape"):
        gaussian_process_noise(rng, (4,))
    with pytest.raises(ValueError, match="bandwidth"):
        gaussian_process_noise(rng, (4, 4), bandwidth_px=-1.0)
    with pytest.raises(ValueError, match="lag"):
        gaussian_process_correlation(1.5)
