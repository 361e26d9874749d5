"""Dex-Net 2.0 depth-image noise: ``y = alpha * yhat + eps``.

* ``alpha ~ Gamma(shape k, scale theta)``, one draw per image; with ``k = 1000``,
  ``theta = 1 / 1000`` it has mean ``k theta = 1`` and standard deviation
  ``sqrt(k) theta = 1 / sqrt(1000) ~ 0.0316``: a multiplicative depth-scale error.
* ``eps`` a zero-mean, stationary Gaussian process over the pixel grid with standard deviation
  ``sigma`` (0.005 m) and bandwidth ``l`` (sqrt(2) px).

The Gaussian process, precisely
-------------------------------
``eps = sigma * (g (x) g) * w``: iid standard normal white noise ``w`` on the pixel grid, padded
so the output is exactly stationary up to the image border, correlated with the separable filter
``g (x) g``, where ``g`` is a Gaussian of standard deviation ``s = l / sqrt(2)`` pixels sampled at
integer offsets ``|k| <= ceil(4 s)`` and normalised to ``sum g_k^2 = 1``. Then ``Var eps = sigma^2``
exactly and the correlation between pixels ``(dr, dc)`` apart is

    rho(dr, dc) = a(dr) a(dc),   a(d) = sum_k g_k g_{k+d},

which, because the autocorrelation of a Gaussian of std ``s`` is a Gaussian of std
``s sqrt(2) = l``, equals the squared-exponential kernel

    rho(d) = exp(-|d|^2 / (2 l^2))

up to the aliasing of the sampled filter: within 2e-4 for ``l >= sqrt(2)`` (1e-5 for
``l >= 2``, but 2e-2 at ``l = 1``). For ``l = sqrt(2)`` (``s = 1`` px): ``a(1) = 0.7786`` against
``exp(-1/4) = 0.7788``, ``a(3) = 0.1054`` against ``exp(-9/4) = 0.1054``.
:func:`gaussian_process_correlation` returns the exact ``a(d)``.

This differs from gqcnn's training code, which draws iid noise on a grid 4x coarser
(``gaussian_process_scaling_factor: 4.0``) and upsamples it bicubically, for half of the images
(``gaussian_process_rate: 0.5``, our ``gp_prob``): a correlation length of ~4 px that is not
stationary (it depends on the position within the coarse grid). We take the bandwidth stated in
the Dex-Net 2.0 paper.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import correlate1d

from dexgen.scene.sensor import SensorConfig, apply_sensor_noise

log = logging.getLogger(__name__)

GAMMA_SHAPE = 1000.0
GAMMA_SCALE = 1.0 / 1000.0
GP_SIGMA = 0.005
GP_BANDWIDTH_PX = math.sqrt(2.0)


def _gp_filter(bandwidth_px: float) -> np.ndarray:
    """1-D filter (2 r + 1,) float64 with sum of squares 1, for bandwidth ``l`` pixels."""
    if not (np.isfinite(bandwidth_px) and bandwidth_px >= 0):
        raise ValueError(f"bandwidth_px must be finite and >= 0, got {bandwidth_px}")
    s = bandwidth_px / math.sqrt(2.0)
    if s == 0:
        return np.ones(1)
    radius = max(1, math.ceil(4.0 * s))
    k = np.arange(-radius, radius + 1, dtype=np.float64)
    g = np.exp(-(k**2) / (2.0 * s * s))
    return g / np.sqrt(np.sum(g**2))


def gaussian_process_correlation(lag_px, bandwidth_px: float = GP_BANDWIDTH_PX) -> np.ndarray:
    """Exact correlation of :func:`gaussian_process_noise` at integer lags along one axis.

    The 2-D correlation at ``(dr, dc)`` is ``a(dr) * a(dc)``; ``a(d) ~ exp(-d^2 / (2 l^2))``.

    Parameters
    ----------
    lag_px : int or (n,) int
        Lags in pixels.
    bandwidth_px : float
        The process's bandwidth ``l`` in pixels.

    Returns
    -------
    rho : float64, the shape of ``lag_px``
    """
    g = _gp_filter(bandwidth_px)
    lags = np.abs(np.asarray(lag_px))
    if not np.issubdtype(lags.dtype, np.integer):
        raise ValueError(f"lag_px must be integers, got dtype {lags.dtype}")
    auto = np.correlate(g, g, mode="full")[len(g) - 1:]  # a(0), a(1), ..., a(2 r)
    auto = np.r_[auto, 0.0]
    return auto[np.minimum(lags, len(auto) - 1)]


def sample_gamma(rng: np.random.Generator, shape: float = GAMMA_SHAPE,
                 scale: float = GAMMA_SCALE, size=None):
    """Multiplicative depth scale ``alpha ~ Gamma(shape, scale)`` (mean ``shape * scale``).

    Parameters
    ----------
    rng : numpy.random.Generator
    shape, scale : float
        Gamma shape ``k`` and scale ``theta``, both > 0.
    size : None, int or tuple
        As in ``Generator.gamma``; None draws one float.

    Returns
    -------
    alpha : float or float64 array of ``size``
    """
    if not (shape > 0 and scale > 0):
        raise ValueError(f"gamma shape and scale must be > 0, got shape={shape}, scale={scale}")
    return rng.gamma(shape, scale, size=size)


def gaussian_process_noise(rng: np.random.Generator, shape, sigma: float = GP_SIGMA,
                           bandwidth_px: float = GP_BANDWIDTH_PX) -> np.ndarray:
    """Zero-mean stationary Gaussian-process noise images (see the module docstring).

    Parameters
    ----------
    rng : numpy.random.Generator
    shape : (H, W) or (N, H, W)
        Size of one image or of a batch; each image is an independent draw.
    sigma : float
        Standard deviation of every pixel (metres), >= 0.
    bandwidth_px : float
        Bandwidth ``l`` in pixels: correlation ``~ exp(-d^2 / (2 l^2))``; 0 gives iid noise.

    Returns
    -------
    eps : (H, W) or (N, H, W) float64
    """
    shape = tuple(int(n) for n in shape)
    if len(shape) not in (2, 3) or min(shape) < 1:
        raise ValueError(f"shape must be (H, W) or (N, H, W) with positive sizes, got {shape}")
    if not (np.isfinite(sigma) and sigma >= 0):
        raise ValueError(f"sigma must be finite and >= 0, got {sigma}")
    g = _gp_filter(bandwidth_px)
    r = len(g) // 2
    *batch, H, W = shape
    # White noise with an r-pixel border so every output pixel sees a full filter support.
    w = rng.standard_normal((*batch, H + 2 * r, W + 2 * r))
    if r > 0:
        w = correlate1d(w, g, axis=-1, mode="constant")[..., r:-r]
        w = correlate1d(w, g, axis=-2, mode="constant")[..., r:-r, :]
    return sigma * w


def apply_depth_noise(depth: np.ndarray, rng: np.random.Generator, *,
                      gamma_shape: float = GAMMA_SHAPE, gamma_scale: float = GAMMA_SCALE,
                      gp_sigma: float = GP_SIGMA, gp_bandwidth_px: float = GP_BANDWIDTH_PX,
                      gp_prob: float = 1.0, only_valid: bool = True) -> np.ndarray:
    """Noisy depth ``alpha * depth + eps``, each image with its own ``alpha`` and ``eps``.

    Draws, in this order: ``alpha`` (N,), whether each image gets GP noise (N,) with
    probability ``gp_prob``, then ``eps`` for the images that do (in batch order).

    Parameters
    ----------
    depth : (H, W) or (N, H, W) float
        Depth images in metres (0 = no reading).
    rng : numpy.random.Generator
    gamma_shape, gamma_scale : float
        Gamma distribution of ``alpha``.
    gp_sigma, gp_bandwidth_px : float
        The Gaussian process ``eps``, see :func:`gaussian_process_noise`.
    gp_prob : float
        Probability, per image, of adding ``eps``; the others get ``alpha`` only.
    only_valid : bool
        Keep pixels with depth 0 at 0 (no reading stays no reading).

    Returns
    -------
    noisy : same shape as ``depth``; float32 unless ``depth`` is float64
    """
    depth = np.asarray(depth)
    if depth.ndim not in (2, 3) or depth.size == 0:
        raise ValueError(f"depth must be (H, W) or (N, H, W) and non-empty, got {depth.shape}")
    if not 0.0 <= gp_prob <= 1.0:
        raise ValueError(f"gp_prob must be in [0, 1], got {gp_prob}")
    out_dtype = np.float64 if depth.dtype == np.float64 else np.float32
    batch = depth if depth.ndim == 3 else depth[None]
    n = batch.shape[0]

    alpha = sample_gamma(rng, gamma_shape, gamma_scale, size=n)
    noisy = alpha[:, None, None] * batch.astype(np.float64)
    with_gp = np.flatnonzero(rng.random(n) < gp_prob)
    if len(with_gp) and gp_sigma > 0:
        noisy[with_gp] += gaussian_process_noise(rng, (len(with_gp), *batch.shape[1:]),
                                                 gp_sigma, gp_bandwidth_px)
    if only_valid:
        noisy[batch == 0] = 0.0
    noisy = noisy.astype(out_dtype, copy=False)
    return noisy if depth.ndim == 3 else noisy[0]


#: The image noise models by name: none, the structured-light sensor (:mod:`dexgen.scene.sensor`,
#: what one real depth image suffers) and Dex-Net's training noise (:func:`apply_depth_noise`, a
#: whole-image depth scale plus correlated noise: an augmentation, not a camera).
IMAGE_NOISE = ("none", "sensor", "dexnet")


@dataclass(frozen=True)
class ImageNoiseConfig:
    """The noise a rendered image is seen through: ``kind`` of :data:`IMAGE_NOISE` and the
    sensor model's settings (:class:`dexgen.scene.sensor.SensorConfig`, used when kind is
    sensor)."""

    kind: str = "sensor"
    sensor: SensorConfig = field(default_factory=SensorConfig)

    def __post_init__(self) -> None:
        if self.kind not in IMAGE_NOISE:
            raise ValueError(f"image noise must be one of {IMAGE_NOISE}, got {self.kind!r}")

    def apply(self, depth: np.ndarray, intrinsics, rng: np.random.Generator) -> np.ndarray:
        """The rendered depth (H, W) metres seen through this noise."""
        return apply_image_noise(self.kind, depth, intrinsics, rng, self.sensor)


def apply_image_noise(kind: str, depth: np.ndarray, intrinsics, rng: np.random.Generator,
                      sensor=None) -> np.ndarray:
    """The rendered depth (H, W) metres seen through noise model ``kind`` (:data:`IMAGE_NOISE`);
    ``sensor`` a :class:`dexgen.scene.sensor.SensorConfig` (default its defaults)."""
    if kind == "none":
        return depth
    if kind == "dexnet":
        return apply_depth_noise(depth, rng)
    if kind == "sensor":
        return apply_sensor_noise(depth, intrinsics, rng, sensor or SensorConfig())
    raise ValueError(f"image noise must be one of {IMAGE_NOISE}, got {kind!r}")
