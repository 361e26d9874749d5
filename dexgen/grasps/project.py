"""Grasps into images: the centre pixel, in-plane angle, depth and width; grasp-aligned crops.

A grasp (object frame: centre ``c_O``, axis ``a_O``) seen by a camera ``X_WC`` with the object at
``X_WO``: ``p_C = X_CW X_WO c_O`` and ``a_C = R_CW R_WO a_O``. Its image grasp is the centre pixel
``(row, col)`` of ``p_C``, the angle ``atan2(a_C.y, a_C.x)`` of the axis in the image (x right,
y down, radians, in (-pi/2, pi/2] since the axis has no direction), the depth ``p_C.z`` and the
gripper opening in pixels ``opening * fx / z``. It is visible when its axis is within
``max_axis_tilt`` of the image plane, its centre pixel lies on the object's mask (nothing in front
of the object) and the crop fits inside the image.

The crop (Dex-Net's ``depth_ims_tf_table``): move the centre pixel to the middle, rotate so that
the axis is horizontal, cut ``crop_size`` x ``crop_size`` pixels, and resize to ``out_size``.
With ``crop_window`` (metres) the cut covers that window at the grasp's depth instead
(``crop_window * fx / depth`` pixels, resampled to ``crop_size`` and then to ``out_size``): the
same grasp seen from another distance or through another lens gives the same crop, so one model
serves a range of cameras. Without it the crops are Dex-Net 2.0's, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import cv2
import numpy as np

from dexgen.common.config import Range
from dexgen.common.transforms import invert, rotate_vectors, transform_points
from dexgen.hardware.camera import Intrinsics


@dataclass(frozen=True)
class ProjectionConfig:
    """Image grasps and crops."""

    crop_size: Annotated[int, Range(ge=2, le=4096)] = 96
    out_size: Annotated[int, Range(ge=2, le=1024)] = 32
    max_axis_tilt_deg: Annotated[float, Range(ge=0.0, le=90.0)] = 30.0
    #: Metric crops: the window (m) the crop covers at the grasp's depth; None: ``crop_size``
    #: pixels whatever the depth (Dex-Net 2.0). Set by a setup (:mod:`dexgen.dataset.setups`).
    crop_window: Annotated[float | None, Range(gt=0.0, le=10.0)] = None
    #: Crops turned so the grasp axis is horizontal (Dex-Net 2.0); False: cut as the image lies,
    #: the axis left to the network (a GQ-CNN with angular bins, :mod:`gqcnn.dense`).
    rotate: bool = True

    def crop_px(self, fx: float | None, depth: np.ndarray) -> np.ndarray:
        """The side (n,) in image pixels of the crops of grasps at ``depth`` (n,) metres."""
        depth = np.asarray(depth, dtype=np.float64)
        if self.crop_window is None:
            return np.full(depth.shape, float(self.crop_size))
        if fx is None:
            raise ValueError("metric crops (crop_window) need the camera's fx")
        return self.crop_window * fx / np.maximum(depth, 1e-6)


@dataclass(frozen=True)
class ImageGrasps:
    """Grasps in one image, (n,) each; ``index`` picks them out of the object's grasps."""

    index: np.ndarray
    row: np.ndarray
    col: np.ndarray
    angle: np.ndarray
    depth: np.ndarray
    width_px: np.ndarray


def wrap_axis_angle(angle: np.ndarray) -> np.ndarray:
    """Angles of undirected axes into (-pi/2, pi/2]."""
    a = np.mod(np.asarray(angle, dtype=np.float64) + np.pi / 2, np.pi) - np.pi / 2
    return np.where(a <= -np.pi / 2 + 1e-15, a + np.pi, a)


def crop_margin_px(cfg: ProjectionConfig, fx: float | None = None,
                   depth: float | np.ndarray = 1.0) -> float | np.ndarray:
    """The border margin (pixels) of a grasp centre whose crop fits inside the image: the half
    diagonal of the crop's square (``crop_size``, or the metric window at ``depth`` through
    ``fx``), since a rotated crop needs its diagonal."""
    side = cfg.crop_px(fx, depth) if cfg.crop_window is not None else float(cfg.crop_size)
    return side / 2.0 * np.sqrt(2.0)


def project_grasps(centers_O: np.ndarray, axes_O: np.ndarray, X_WO: np.ndarray,
                   X_WC: np.ndarray, intr: Intrinsics, opening: float, mask: np.ndarray,
                   cfg: ProjectionConfig) -> ImageGrasps:
    """The visible grasps of an object (centres, axes (G, 3), object frame) in one view."""
    X_CO = invert(X_WC) @ X_WO
    p_C = transform_points(X_CO, centers_O)
    a_C = rotate_vectors(X_CO, axes_O)
    z = p_C[:, 2]
    front = z > 1e-6
    z_safe = np.where(front, z, 1.0)
    col = intr.fx * p_C[:, 0] / z_safe + intr.cx
    row = intr.fy * p_C[:, 1] / z_safe + intr.cy
    tilt_ok = np.abs(a_C[:, 2]) <= np.sin(np.radians(cfg.max_axis_tilt_deg))
    half = crop_margin_px(cfg, intr.fx, z_safe) if cfg.crop_window is not None else \
        crop_margin_px(cfg)
    inside = (row >= half) & (row < intr.height - half) & (col >= half) & (col < intr.width - half)
    ok = front & tilt_ok & inside
    r_px = np.clip(np.round(row).astype(np.int64), 0, intr.height - 1)
    c_px = np.clip(np.round(col).astype(np.int64), 0, intr.width - 1)
    ok &= mask[r_px, c_px]
    idx = np.flatnonzero(ok)
    angle = wrap_axis_angle(np.arctan2(a_C[idx, 1], a_C[idx, 0]))
    return ImageGrasps(idx, row[idx], col[idx], angle, z[idx], opening * intr.fx / z[idx])


def crop_transform(row: float, col: float, angle: float, crop_size: int,
                   out_size: int) -> np.ndarray:
    """The 2 x 3 affine map from image pixels (x = col, y = row) to crop pixels: the centre to the
    middle, the axis (at ``angle``) to horizontal, ``crop_size`` px scaled to ``out_size``."""
    s = out_size / crop_size
    c, sn = np.cos(angle), np.sin(angle)
    # Rotate by -angle about the grasp centre, scale, then move to the crop centre.
    R = s * np.array([[c, sn], [-sn, c]])
    mid = (out_size - 1) / 2.0
    t = np.array([mid, mid]) - R @ np.array([col, row])
    return np.c_[R, t]


def grasp_crops(depth: np.ndarray, grasps: ImageGrasps, cfg: ProjectionConfig,
                fx: float | None = None) -> np.ndarray:
    """Grasp-aligned crops (n, out, out, 1) float32 of a depth image (H, W) (turned to the
    grasp axis unless ``cfg.rotate`` is False); ``fx`` (px) is needed for metric crops
    (``cfg.crop_window``).

    Each crop is cut at full resolution (``crop_size``, bilinear) and then area-resized to
    ``out_size``, so the downsampling averages rather than aliases.
    """
    n = len(grasps.index)
    out = np.zeros((n, cfg.out_size, cfg.out_size, 1), dtype=np.float32)
    img = np.asarray(depth, dtype=np.float32)
    side = cfg.crop_px(fx, grasps.depth)
    for k in range(n):
        M = crop_transform(grasps.row[k], grasps.col[k], grasps.angle[k] if cfg.rotate else 0.0,
                           cfg.crop_size if cfg.crop_window is None else side[k], cfg.crop_size)
        big = cv2.warpAffine(img, M, (cfg.crop_size, cfg.crop_size), flags=cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REPLICATE)
        out[k, :, :, 0] = cv2.resize(big, (cfg.out_size, cfg.out_size),
                                     interpolation=cv2.INTER_AREA)
    return out
