"""Depth edges and antipodal pairs of edge pixels in a depth image, pure functions of arrays.

* :func:`depth_edges` smooths a filled depth image (Gaussian, ``smooth_sigma_px``) and marks the
  pixels whose depth gradient exceeds ``grad_thresh`` (metres per pixel) as edges; the in-plane
  surface normal of an edge pixel is its unit gradient (pointing towards larger depth, i.e. out
  of the nearer surface, away from the object);
* :func:`image_edges` raises the smoothing on noisy images: depth edges are curves, so when more
  than ``max_edge_fraction`` (2 %) of the pixels are edges the image is noisy (e.g. the Dex-Net
  noise of :mod:`dexgen.scene.noise`, sigma 5 mm at a sqrt(2) px bandwidth, puts edges on ~30 % of
  the
  pixels) and it smooths more (1, 2, 3 px);
* :func:`mask_edges`: the boundary of an object mask as edges with outward normals (the
  sampler's fallback on depth whose edges are too blurred or holed to pass the threshold);
* :func:`antipodal_mask` and :func:`_antipodal_pairs` test Dex-Net's 2-D force closure of pairs
  ``(p1, p2)``: with ``v = (p2 - p1) / |p2 - p1|``, ``n1 . (-v) >= cos(atan(mu))`` and
  ``n2 . v >= cos(atan(mu))``;
* :func:`jaw_width`, :func:`valid_centres` and :func:`centre_depth`: a pair's jaw distance at a
  depth, whether its centre lies inside the border margin and the mask, the depth at its centre.

Image conventions (as :mod:`dexgen.grasps.project`): pixels as (row, col), x right = col, y down =
row.
"""

from __future__ import annotations

import logging
import math

import cv2
import numpy as np

from dexgen.hardware.camera import Intrinsics

log = logging.getLogger(__name__)


def depth_edges(depth: np.ndarray, grad_thresh: float,
                smooth_sigma_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Depth edges of a filled depth image (H, W) and their in-plane normals.

    The gradient is the central difference (as ``numpy.gradient``) of the image smoothed by a
    Gaussian of ``smooth_sigma_px`` (0: no smoothing).

    Returns
    -------
    edges : (E, 2) int64 — (row, col) of the pixels whose gradient exceeds ``grad_thresh`` m/px,
        in row-major order;
    normals : (E, 2) float64 — their unit gradients (d/d row, d/d col), towards larger depth.
    """
    d = np.asarray(depth, dtype=np.float32)
    if smooth_sigma_px > 0:
        d = cv2.GaussianBlur(d, (0, 0), smooth_sigma_px, borderType=cv2.BORDER_REPLICATE)
    kernel = np.array([[-0.5, 0.0, 0.5]], dtype=np.float32)
    g_col = cv2.filter2D(d, -1, kernel, borderType=cv2.BORDER_REPLICATE)
    g_row = cv2.filter2D(d, -1, kernel.T, borderType=cv2.BORDER_REPLICATE)
    # numpy's square root is correctly rounded; cv2.magnitude's last bit depends on the process
    # state (it changes once torch has run), which would break same seed, same plan.
    mag = np.sqrt(g_col * g_col + g_row * g_row)
    edges = np.argwhere(mag > grad_thresh)
    r, c = edges[:, 0], edges[:, 1]
    normals = np.column_stack([g_row[r, c], g_col[r, c]]).astype(np.float64)
    normals /= mag[r, c].astype(np.float64)[:, None]
    return edges, normals


def image_edges(filled: np.ndarray, grad_thresh: float, smooth_sigma_px: float,
                max_edge_fraction: float, smoothing_step_px: float,
                max_smoothing_rounds: int) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`depth_edges` of a filled image (H, W) with the smoothing raised for noisy images:
    ``smooth_sigma_px``, then ``+ smoothing_step_px`` while more than ``max_edge_fraction`` of
    the pixels are edges, at most ``max_smoothing_rounds`` (>= 1) tries. Returns (edges (E, 2)
    int64, normals (E, 2) float64, the smoothing used in pixels)."""
    for k in range(max_smoothing_rounds):
        sigma = smooth_sigma_px + k * smoothing_step_px
        edges, normals = depth_edges(filled, grad_thresh, sigma)
        if len(edges) <= max_edge_fraction * filled.size:
            break
        log.info("sampler: %d edge pixels at smoothing %.1f px: a noisy image", len(edges), sigma)
    return edges, normals, sigma


def mask_edges(mask: np.ndarray, smooth_sigma_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The boundary of an object mask (H, W) bool as edges: (E, 2) int64 (row, col) of the mask
    pixels with a 4-neighbour outside it, row-major, and (E, 2) float64 unit normals pointing out
    of the mask (minus the gradient of the mask smoothed by ``max(smooth_sigma_px, 1)``; the
    direction of larger depth at a silhouette against the table). Pixels whose smoothed gradient
    vanishes (one-pixel slivers) are left out."""
    m = np.asarray(mask, dtype=bool)
    inner = cv2.erode(m.astype(np.uint8), np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8),
                      borderType=cv2.BORDER_REPLICATE) > 0
    edges = np.argwhere(m & ~inner)
    f = cv2.GaussianBlur(m.astype(np.float32), (0, 0), max(smooth_sigma_px, 1.0),
                         borderType=cv2.BORDER_REPLICATE)
    g_row, g_col = np.gradient(f)
    r, c = edges[:, 0], edges[:, 1]
    normals = -np.column_stack([g_row[r, c], g_col[r, c]]).astype(np.float64)
    mag = np.sqrt(np.sum(normals**2, axis=1))
    keep = mag > 1e-6
    return edges[keep], normals[keep] / mag[keep, None]


def antipodal_mask(p1: np.ndarray, p2: np.ndarray, n1: np.ndarray, n2: np.ndarray,
                   friction_coef: float) -> np.ndarray:
    """(n,) bool — the 2-D pairs (p1, p2 (n, 2) points, n1, n2 (n, 2) unit outward normals) whose
    normals both lie in the friction cone of the axis: ``n1 . -v`` and ``n2 . v`` at least
    ``cos(atan(mu))``, with ``v = (p2 - p1) / |p2 - p1|``."""
    v = np.asarray(p2, dtype=np.float64) - np.asarray(p1, dtype=np.float64)
    length = np.linalg.norm(v, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        v = v / length[:, None]
    cos_cone = math.cos(math.atan(friction_coef))
    ok = (np.einsum("ij,ij->i", n1, -v) >= cos_cone) & (np.einsum("ij,ij->i", n2, v) >= cos_cone)
    return ok & (length > 0)


def _antipodal_pairs(pts: np.ndarray, nrm: np.ndarray, i: np.ndarray, j: np.ndarray,
                     friction_coef: float, min_dist: float, slack: float = 0.0) -> np.ndarray:
    """(P,) bool — :func:`antipodal_mask` of the pairs (i, j) (P,) of points pts (E, 2) with
    normals nrm (E, 2), at least ``min_dist`` apart, with the cone's cosine lowered by ``slack``;
    on 1-D float32 columns and without divisions (``n . d >= cos |d|``), for the ~10^5 pairs of
    an image."""
    pr, pc = (np.ascontiguousarray(pts[:, k], dtype=np.float32) for k in (0, 1))
    nr, nc = (np.ascontiguousarray(nrm[:, k], dtype=np.float32) for k in (0, 1))
    dr, dc = pr[j] - pr[i], pc[j] - pc[i]
    length = np.hypot(dr, dc)
    cos_len = np.float32(math.cos(math.atan(friction_coef)) - slack) * length
    ok = nr[j] * dr + nc[j] * dc >= cos_len  # n2 . v >= cos(atan(mu))
    ok &= -(nr[i] * dr + nc[i] * dc) >= cos_len  # n1 . -v >= cos(atan(mu))
    return ok & (length >= np.float32(min_dist * (1 - slack)))


def jaw_width(p1: np.ndarray, p2: np.ndarray, depth: np.ndarray,
              intrinsics: Intrinsics) -> np.ndarray:
    """(n,) metres — the in-plane distance of the endpoints p1, p2 (n, 2) (row, col) at depth z
    (n,): ``hypot(d_col z / fx, d_row z / fy)``."""
    d = np.asarray(p2, dtype=np.float64) - np.asarray(p1, dtype=np.float64)
    z = np.asarray(depth, dtype=np.float64)
    return np.hypot(d[:, 1] * z / intrinsics.fx, d[:, 0] * z / intrinsics.fy)


def valid_centres(row: np.ndarray, col: np.ndarray, shape: tuple[int, int], margin: float,
                  mask: np.ndarray | None) -> np.ndarray:
    """(n,) bool — centres (n,) at least ``margin`` px inside an image of ``shape`` (H, W) (the
    rule of :func:`dexgen.grasps.project.project_grasps`) and on ``mask`` (H, W) bool when given."""
    H, W = shape
    ok = np.isfinite(row) & np.isfinite(col)
    ok &= (row >= margin) & (row < H - margin) & (col >= margin) & (col < W - margin)
    if mask is not None:
        r = np.clip(np.round(np.where(ok, row, 0)).astype(np.int64), 0, H - 1)
        c = np.clip(np.round(np.where(ok, col, 0)).astype(np.int64), 0, W - 1)
        ok &= mask[r, c]
    return ok


def centre_depth(filled: np.ndarray, row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """(n,) float64 — the filled depth (H, W) at the rounded centre pixels (n,) (clipped)."""
    H, W = filled.shape
    r = np.clip(np.round(row).astype(np.int64), 0, H - 1)
    c = np.clip(np.round(col).astype(np.int64), 0, W - 1)
    return filled[r, c].astype(np.float64)
