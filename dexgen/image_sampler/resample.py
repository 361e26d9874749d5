"""Another camera's depth image at a model's pixel scale.

A GQ-CNN learns grasps at its camera's pixel scale: ``fx`` pixels per unit of x / z (metres on
the object per metre of distance). An image from a camera of other focal lengths, taken from a
distance the model knows, is resampled so that its focal lengths become the model's
(:func:`resample_to_focal`): the same rays, a different pixel grid. Depth values are kept (a
pixel of the new grid takes the nearest source pixel's depth, so holes stay holes and no depth
is blended across an edge); the principal point and the image size follow the scale. Pixel
coordinates map back with :func:`source_pixels`. Pixel centres are at integer coordinates.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from dexgen.hardware.camera import Intrinsics


def resampled_intrinsics(intrinsics: Intrinsics, fx: float, fy: float) -> Intrinsics:
    """The intrinsics of ``intrinsics``' image resampled to focal lengths close to ``fx``,
    ``fy`` (px): the size rounded to whole pixels, the focal lengths and principal point
    scaled by the same factors as the size (so the rays of the new pixels are exact)."""
    width = max(1, int(round(intrinsics.width * fx / intrinsics.fx)))
    height = max(1, int(round(intrinsics.height * fy / intrinsics.fy)))
    sx, sy = width / intrinsics.width, height / intrinsics.height
    return dataclasses.replace(intrinsics, fx=intrinsics.fx * sx, fy=intrinsics.fy * sy,
                               cx=(intrinsics.cx + 0.5) * sx - 0.5,
                               cy=(intrinsics.cy + 0.5) * sy - 0.5, width=width, height=height)


def source_pixels(rows: np.ndarray, cols: np.ndarray, source: Intrinsics,
                  resampled: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (rows, cols) (n,) of the resampled image in the source image."""
    sx, sy = resampled.width / source.width, resampled.height / source.height
    return ((np.asarray(rows, dtype=np.float64) + 0.5) / sy - 0.5,
            (np.asarray(cols, dtype=np.float64) + 0.5) / sx - 0.5)


def resample_to_focal(depth: np.ndarray, intrinsics: Intrinsics, fx: float, fy: float,
                      mask: np.ndarray | None = None
                      ) -> tuple[np.ndarray, Intrinsics, np.ndarray | None]:
    """The depth image (H, W) m of ``intrinsics`` resampled to focal lengths ``fx``, ``fy``:
    (depth (H', W') float32, its intrinsics (:func:`resampled_intrinsics`), the mask (H', W')
    bool resampled alike, or None)."""
    out = resampled_intrinsics(intrinsics, fx, fy)
    rows, cols = source_pixels(np.arange(out.height), np.arange(out.width), intrinsics, out)
    map_x = np.broadcast_to(np.clip(cols, 0, intrinsics.width - 1)[None, :],
                            (out.height, out.width)).astype(np.float32)
    map_y = np.broadcast_to(np.clip(rows, 0, intrinsics.height - 1)[:, None],
                            (out.height, out.width)).astype(np.float32)
    d = cv2.remap(np.asarray(depth, dtype=np.float32), map_x, map_y, cv2.INTER_NEAREST)
    m = None
    if mask is not None:
        m = cv2.remap(np.asarray(mask, dtype=np.uint8), map_x, map_y, cv2.INTER_NEAREST) > 0
    return d, out, m
