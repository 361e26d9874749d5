"""Depth images for the planner: validation and hole filling, pure functions of arrays.

* :func:`check_depth_image` validates a depth image (metres, (H, W) or (H, W, 1)) against the
  intrinsics and an optional object mask, and marks missing readings (0, NaN, inf, negative) as 0;
* :func:`inpaint_depth` fills the missing readings (OpenCV Navier-Stokes inpainting at half
  resolution, the valid readings kept as they are).

The planner checks an image once, inpaints it once, and hands the filled image (H, W) float32
and ``observed = depth > 0`` to the sampler and the policy.
"""

from __future__ import annotations

import cv2
import numpy as np

from dexgen.hardware.camera import Intrinsics

#: Depths above this (metres) are taken for a unit mistake (millimetres) and rejected.
MAX_PLAUSIBLE_DEPTH = 10.0
#: ... and nearer than this (m): no depth camera measures a scene this close.
MIN_PLAUSIBLE_DEPTH = 0.05


def check_depth_image(depth: np.ndarray, intrinsics: Intrinsics,
                      mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Validate the inputs of the planner; raise ``ValueError`` saying what is wrong.

    Parameters
    ----------
    depth : (H, W) or (H, W, 1) real — metres; 0, NaN, inf and negative values are missing.
    intrinsics : Intrinsics — its width and height must be the image's.
    mask : (H, W) or (H, W, 1), optional — nonzero on the object.

    Returns
    -------
    depth : (H, W) float32, missing readings set to 0;  mask : (H, W) bool or None.
    """
    if not isinstance(intrinsics, Intrinsics):
        raise ValueError(f"intrinsics must be an Intrinsics, got {type(intrinsics).__name__}")
    d = np.asarray(depth)
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[..., 0]
    if d.ndim != 2 or d.shape[0] < 2 or d.shape[1] < 2:
        raise ValueError(f"depth image must be (H, W) or (H, W, 1), got shape {np.shape(depth)}")
    if not (np.issubdtype(d.dtype, np.floating) or np.issubdtype(d.dtype, np.integer)):
        raise ValueError(f"depth image must hold real numbers (metres), got dtype {d.dtype}")
    d = d.astype(np.float32)
    H, W = d.shape
    if (intrinsics.width, intrinsics.height) != (W, H):
        raise ValueError(f"intrinsics are for {intrinsics.width} x {intrinsics.height} images "
                         f"but the depth image is {W} x {H} (width x height)")
    finite = np.isfinite(d)
    if not finite.any():
        raise ValueError("depth image has no finite value (all NaN or inf)")
    valid = finite & (d > 0)
    if not valid.any():
        raise ValueError("depth image has no positive depth (all zero or negative)")
    median = float(np.median(d[valid]))
    if median > MAX_PLAUSIBLE_DEPTH:
        raise ValueError(f"depth image median is {median:.4g}: depth must be in metres "
                         "(millimetres? divide by 1000)")
    if median < MIN_PLAUSIBLE_DEPTH:
        raise ValueError(f"depth image median is {median:.4g} m, nearer than "
                         f"{MIN_PLAUSIBLE_DEPTH} m: depth must be in metres (kilometres? "
                         "multiply by 1000)")
    d = np.where(valid, d, np.float32(0.0))
    m = None
    if mask is not None:
        m = np.asarray(mask)
        if m.ndim == 3 and m.shape[2] == 1:
            m = m[..., 0]
        if m.shape != (H, W):
            raise ValueError(f"mask must be (H, W) = {(H, W)} like the depth image, "
                             f"got shape {np.shape(mask)}")
        m = m != 0
    return d, m


def inpaint_depth(depth: np.ndarray, scale: float = 0.5) -> np.ndarray:
    """Fill the missing readings (<= 0) of a depth image (H, W) float32; returns (H, W) float32.

    Navier-Stokes inpainting (``cv2.INPAINT_NS``, radius 1 px) runs at ``scale`` of the resolution
    (as perception's ``DepthImage.inpaint``) and is resized back; valid readings are kept exactly.
    """
    d = np.asarray(depth, dtype=np.float32)
    missing = ~(d > 0)
    if not missing.any():
        return d.copy()
    H, W = d.shape
    if scale < 1.0:
        size = (max(int(round(W * scale)), 1), max(int(round(H * scale)), 1))
        # Mean of the valid readings in each cell (an INTER_AREA resize of depth and of validity).
        valid = (~missing).astype(np.float32)
        num = cv2.resize(d, size, interpolation=cv2.INTER_AREA)
        den = cv2.resize(valid, size, interpolation=cv2.INTER_AREA)
        small = np.where(den > 1e-6, num / np.maximum(den, 1e-6), 0.0).astype(np.float32)
    else:
        small = d
    holes = (small <= 0).astype(np.uint8)
    # A 1-pixel replicated border lets inpainting reach the image edges.
    padded = cv2.copyMakeBorder(small, 1, 1, 1, 1, cv2.BORDER_REPLICATE)
    holes_p = cv2.copyMakeBorder(holes, 1, 1, 1, 1, cv2.BORDER_REPLICATE)
    filled = cv2.inpaint(padded, holes_p, 1, cv2.INPAINT_NS)[1:-1, 1:-1]
    if scale < 1.0:
        filled = cv2.resize(filled, (W, H), interpolation=cv2.INTER_LINEAR)
    out = np.where(missing, filled, d).astype(np.float32)
    if not np.all(out > 0):  # inpainting leaves nothing behind in practice; be sure
        out[~(out > 0)] = float(np.median(d[~missing]))
    return out
