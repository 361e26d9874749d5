"""Antipodal grasp candidates in a depth image (Dex-Net 2.0's image-based sampler).

The steps, each a pure function of arrays:

1. :func:`check_depth_image` validates a depth image (metres, (H, W) or (H, W, 1)) against the
   intrinsics and an optional object mask, and marks missing readings (0, NaN, inf, negative);
2. :func:`inpaint_depth` fills the missing readings (OpenCV Navier-Stokes inpainting at half
   resolution, the valid readings kept as they are);
3. :func:`depth_edges` smooths the filled image (Gaussian, ``smooth_sigma_px``) and marks the pixels
   whose depth gradient exceeds ``depth_grad_thresh`` (metres per pixel) as edges; the in-plane
   surface normal of an edge pixel is its unit gradient (pointing towards larger depth, i.e. out
   of the nearer surface, away from the object). Depth edges are curves: when more than
   ``max_edge_fraction`` (2 %) of the pixels are edges the image is noisy (e.g. the Dex-Net
   noise of :mod:`dexgen.noise`, sigma 5 mm at a sqrt(2) px bandwidth, puts edges on ~30 % of the
   pixels), and :func:`image_edges` smooths more (1, 2, 3 px);
4. :func:`sample_antipodal_image` draws random pairs of edge pixels ``(p1, p2)`` (observed
   pixels only: inpainting can invent edges inside holes) with
   ``v = (p2 - p1) / |p2 - p1|`` whose normals lie in the friction cone of the axis,
   ``n1 . (-v) >= cos(atan(mu))`` and ``n2 . v >= cos(atan(mu))`` (Dex-Net's 2-D force closure;
   sampling friction ``mu = 0.8``), then a grasp depth uniformly in
   ``[d_centre + 0.005, d_centre + 0.04]`` (``d_centre``: the filled depth at the centre pixel;
   the grasp centre lies below the visible top surface, as in training), its top lowered by
   :func:`clear_depth` so that the opened jaws and the palm, descending along the camera's z,
   stay above the observed surface under them (the table around a 4 cm object lies less than
   4 cm below its top: without this, most deep grasps put the jaw tips into the table), and
   keeps the grasps
   whose jaw distance at that depth, ``|p2 - p1|`` in pixels scaled by ``depth / f``, fits the
   gripper opening, whose centre lies inside the mask (when one is given) and at least
   ``border_margin_px`` from the image border (by default the half diagonal of the 96 x 96 crop,
   so that every crop lies inside the image, as in training).

Pairs are drawn without a rejection loop: a k-d tree lists every pair of edge pixels closer than
the largest possible opening in pixels, the conditions are tested on all of them at once and
``num_samples`` valid pairs are drawn uniformly without replacement, which is what uniform
rejection sampling of pairs converges to, without its waste. Edge pixels and pairs are capped
(``max_edge_pixels``; ``max_pairs``, by keeping a random subset of the edge pixels, so every pair
stays equally likely), so the cost is bounded on any image; the smoothing loop has 3 rounds.

Image conventions (as :mod:`dexgen.project`): pixels as (row, col); the angle of a grasp axis is
``atan2(axis_row, axis_col)`` (x right = col, y down = row) wrapped to (-pi/2, pi/2]; the grasp
depth is the camera z of the grasp centre (metres).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from dexgen.camera import Intrinsics
from dexgen.gripper import GripperConfig
from dexgen.project import ImageGrasps, ProjectionConfig, wrap_axis_angle

log = logging.getLogger(__name__)

#: The training crops (:mod:`dexgen.project`'s defaults).
DEFAULT_PROJECTION = ProjectionConfig()

#: Depths above this (metres) are taken for a unit mistake (millimetres) and rejected.
MAX_PLAUSIBLE_DEPTH = 10.0


@dataclass(frozen=True)
class SamplerConfig:
    """Antipodal candidates in a depth image (defaults: Dex-Net 2.0 / gqcnn's policy)."""

    num_samples: int = 250
    friction_coef: float = 0.8
    depth_grad_thresh: float = 0.0025  # metres per pixel
    smooth_sigma_px: float = 1.0  # Gaussian smoothing before the gradient (0: none)
    # Noisy images: while more than max_edge_fraction of the pixels are edges (depth edges are
    # curves, noise is everywhere), smooth more, by smoothing_step_px, up to the rounds given.
    max_edge_fraction: float = 0.02
    smoothing_step_px: float = 1.0
    max_smoothing_rounds: int = 3
    opening: float = 0.05  # gripper opening (m), dexgen.gripper.GripperConfig().max_width
    min_depth_offset: float = 0.005  # grasp depth in [d_centre + min, d_centre + max] (m)
    max_depth_offset: float = 0.04
    min_dist_px: float = 2.0  # contacts at least this far apart (pixels)
    border_margin_px: float | None = None  # None: half diagonal of the training crop
    mask_dilation_px: int = 3  # edge pixels within this distance of the mask count
    max_edge_pixels: int = 4000
    max_pairs: int = 100_000
    inpaint_scale: float = 0.5  # inpaint at this fraction of the resolution
    # Jaw clearance: the grasp depth is capped so that the opened gripper (the boxes of
    # ``gripper``: jaw tips tip_depth beyond the centre, the palm behind the jaws), descending
    # along the camera's z, stays clearance_margin above the observed surface under its jaws
    # and palm (the evaluation's collision test, seen from the image).
    clearance: bool = True
    clearance_margin: float = 0.002
    max_clearance_tests: int = 2000  # pairs tested at most per image (~55 us each)
    gripper: GripperConfig = GripperConfig()

    def __post_init__(self) -> None:
        if self.num_samples < 1:
            raise ValueError(f"num_samples must be >= 1, got {self.num_samples}")
        if self.friction_coef <= 0:
            raise ValueError(f"friction_coef must be positive, got {self.friction_coef}")
        if self.opening <= 0:
            raise ValueError(f"opening must be positive, got {self.opening}")
        if not 0 <= self.min_depth_offset <= self.max_depth_offset:
            raise ValueError("need 0 <= min_depth_offset <= max_depth_offset, got "
                             f"{self.min_depth_offset}, {self.max_depth_offset}")
        if not 0 < self.inpaint_scale <= 1:
            raise ValueError(f"inpaint_scale must be in (0, 1], got {self.inpaint_scale}")
        if self.max_edge_pixels < 2 or self.max_pairs < 1:
            raise ValueError("max_edge_pixels must be >= 2 and max_pairs >= 1")
        if self.max_smoothing_rounds < 1 or self.smooth_sigma_px < 0:
            raise ValueError("max_smoothing_rounds must be >= 1 and smooth_sigma_px >= 0")
        if self.clearance_margin < 0:
            raise ValueError(f"clearance_margin must be >= 0, got {self.clearance_margin}")
        if self.max_clearance_tests < 1:
            raise ValueError(f"max_clearance_tests must be >= 1, got {self.max_clearance_tests}")

    def margin_px(self, projection: ProjectionConfig = DEFAULT_PROJECTION) -> float:
        """The border margin of grasp centres in pixels."""
        if self.border_margin_px is not None:
            return float(self.border_margin_px)
        return projection.crop_size / 2.0 * math.sqrt(2.0)


@dataclass(frozen=True, eq=False)
class ImageCandidates:
    """``n`` grasp candidates in one image.

    p1, p2 : (n, 2) float64 — the jaw endpoints (contacts) as (row, col) pixels;
    n1, n2 : (n, 2) float64 — unit in-plane edge normals at p1, p2 as (row, col) components,
        pointing towards larger depth (zeros for resampled candidates, which have none);
    row, col : (n,) float64 — the centre pixel (p1 + p2) / 2;
    angle : (n,) float64 — the axis angle atan2(d_row, d_col) in (-pi/2, pi/2];
    depth : (n,) float64 — camera z of the grasp centre (m);
    width : (n,) float64 — the distance between the jaw endpoints at the grasp depth (m);
    num_edge_pixels, num_pairs — what the sampler found (edge pixels, antipodal pairs);
    smoothing_px — the Gaussian smoothing its edges were found with.
    """

    p1: np.ndarray
    p2: np.ndarray
    n1: np.ndarray
    n2: np.ndarray
    row: np.ndarray
    col: np.ndarray
    angle: np.ndarray
    depth: np.ndarray
    width: np.ndarray
    num_edge_pixels: int = 0
    num_pairs: int = 0
    smoothing_px: float = 0.0

    def __len__(self) -> int:
        return len(self.row)

    def take(self, idx: np.ndarray) -> ImageCandidates:
        """The candidates ``idx`` (an index array or a boolean mask)."""
        return ImageCandidates(self.p1[idx], self.p2[idx], self.n1[idx], self.n2[idx],
                               self.row[idx], self.col[idx], self.angle[idx], self.depth[idx],
                               self.width[idx], self.num_edge_pixels, self.num_pairs,
                               self.smoothing_px)

    def features(self) -> np.ndarray:
        """(n, 5) float64 — (p1 row, p1 col, p2 row, p2 col, depth), Dex-Net's CEM features,
        the endpoints ordered along the axis direction (cos angle, sin angle)."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        forward = (self.p2[:, 1] - self.p1[:, 1]) * c + (self.p2[:, 0] - self.p1[:, 0]) * s >= 0
        a = np.where(forward[:, None], self.p1, self.p2)
        b = np.where(forward[:, None], self.p2, self.p1)
        return np.column_stack([a, b, self.depth])

    def image_grasps(self, intrinsics: Intrinsics, opening: float) -> ImageGrasps:
        """The dataset's image grasps (width in pixels: ``opening * fx / depth``)."""
        n = len(self)
        return ImageGrasps(np.arange(n), self.row.astype(np.float64),
                           self.col.astype(np.float64), self.angle.astype(np.float64),
                           self.depth.astype(np.float64), opening * intrinsics.fx / self.depth)


def empty_candidates(num_edge_pixels: int = 0, num_pairs: int = 0,
                     smoothing_px: float = 0.0) -> ImageCandidates:
    z2, z1 = np.zeros((0, 2)), np.zeros(0)
    return ImageCandidates(z2, z2, z2, z2, z1, z1, z1, z1, z1, num_edge_pixels, num_pairs,
                           smoothing_px)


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


def image_edges(filled: np.ndarray, cfg: SamplerConfig) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`depth_edges` of a filled image (H, W) with the smoothing raised for noisy images:
    ``smooth_sigma_px``, then ``+ smoothing_step_px`` while more than ``max_edge_fraction`` of
    the pixels are edges, at most ``max_smoothing_rounds`` tries. Returns (edges (E, 2), normals
    (E, 2), the smoothing used in pixels)."""
    for k in range(cfg.max_smoothing_rounds):
        sigma = cfg.smooth_sigma_px + k * cfg.smoothing_step_px
        edges, normals = depth_edges(filled, cfg.depth_grad_thresh, sigma)
        if len(edges) <= cfg.max_edge_fraction * filled.size:
            break
        log.info("sampler: %d edge pixels at smoothing %.1f px: a noisy image", len(edges), sigma)
    return edges, normals, sigma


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
    rule of :func:`dexgen.project.project_grasps`) and on ``mask`` (H, W) bool when given."""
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


def _footprint(length_u: float, length_v: float, nu: int, nv: int) -> np.ndarray:
    """(nu * nv, 2) offsets (along u, along v) of a grid covering a length_u x length_v box."""
    u, v = np.meshgrid(np.linspace(-length_u / 2, length_u / 2, nu),
                       np.linspace(-length_v / 2, length_v / 2, nv), indexing="ij")
    return np.column_stack([u.ravel(), v.ravel()])


#: Clearance test resolution (m): footprint grid spacing of the jaws and of the palm, spacing of
#: the levels of the swept column and its height above the lowest point.
CLEARANCE_JAW_GRID, CLEARANCE_PALM_GRID = 0.005, 0.006  # a 4 mm part is ~5 px after the 3 x 3 min
CLEARANCE_STEP, CLEARANCE_HEIGHT = 0.005, 0.06


def clear_depth(surface: np.ndarray, p1: np.ndarray, p2: np.ndarray, lo: np.ndarray,
                hi: np.ndarray, intrinsics: Intrinsics, cfg: SamplerConfig) -> np.ndarray:
    """(n,) metres — the deepest grasp depth up to ``hi`` (n,) whose opened gripper, descending
    along the camera's z, stays clear of the observed scene; NaN where that is above ``lo``.

    ``surface`` (H, W) is the :func:`clearance_surface` of the image; p1, p2 (n, 2) the jaw
    endpoints (row, col). Occupancy is the single view's 2.5-D one: a point q is occupied when
    the ray through it meets the surface first, ``surface(project(q)) <= z_q``. The opened jaws
    sit at ``+/- (opening + thickness) / 2`` from the grasp centre along the axis (thickness x
    width footprint) with their tips ``tip_depth`` below the centre; the palm (``palm_size``, at
    least as wide as the open jaws) ends ``jaw length - tip_depth`` above it. A footprint point
    at height h above a part's lowest point is free for grasp depth z when ``surface > z + bottom
    - h + clearance_margin`` (``bottom``: the lowest point's depth below the centre), so the
    deepest clear z is ``min over points and h of (surface + h) - bottom - margin``; the points
    are projected with the centre at the middle of [lo, hi] (their pixels move by under a pixel
    over that range). Footprints on a ``CLEARANCE_*_GRID`` grid, levels ``CLEARANCE_STEP`` apart
    up to ``CLEARANCE_HEIGHT``. ``hi`` unchanged for a mesh gripper (no box footprint).
    """
    n = len(p1)
    if cfg.gripper.mesh_file is not None or n == 0:
        return np.array(hi, dtype=np.float64)
    H, W = surface.shape
    p1, p2 = np.asarray(p1, np.float64), np.asarray(p2, np.float64)
    centre = (p1 + p2) / 2.0
    # Grasp centre ray (x/z, y/z) and the unit axis and its normal in camera (x, y).
    ray = np.column_stack([(centre[:, 1] - intrinsics.cx) / intrinsics.fx,
                           (centre[:, 0] - intrinsics.cy) / intrinsics.fy])
    d = np.column_stack([(p2[:, 1] - p1[:, 1]) / intrinsics.fx,
                         (p2[:, 0] - p1[:, 0]) / intrinsics.fy])
    u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    v = np.column_stack([-u[:, 1], u[:, 0]])
    t, jw, length = cfg.gripper.jaw_size
    px, py, _ = cfg.gripper.palm_size
    px = max(px, cfg.opening + 2 * t)
    tip = cfg.gripper.tip_depth

    def grid(a: float, b: float, step: float) -> np.ndarray:  # points at most `step` apart
        return _footprint(a, b, math.ceil(a / step - 1e-9) + 1, math.ceil(b / step - 1e-9) + 1)

    shift = np.array([(cfg.opening + t) / 2.0, 0.0])
    jaw = grid(t, jw, CLEARANCE_JAW_GRID)
    parts = [(np.vstack([jaw + shift, jaw - shift]), tip),
             (grid(px, py, CLEARANCE_PALM_GRID), tip - length)]
    h = np.arange(0.0, CLEARANCE_HEIGHT + 1e-9, CLEARANCE_STEP)  # (L,) above the lowest point
    z_ref = (lo + np.minimum(hi, lo + 1.0)) / 2.0  # (n,)
    deepest = np.full(n, np.inf)
    for offsets, bottom in parts:  # offsets (P, 2) in (u, v); bottom: lowest point - centre z
        xy = z_ref[:, None, None] * ray[:, None] + offsets[None, :, :1] * u[:, None] + \
            offsets[None, :, 1:] * v[:, None]  # (n, P, 2) camera x, y
        zq = (z_ref + bottom)[:, None, None] - h[None, :, None]  # (n, L, 1)
        front = zq > 1e-3  # levels behind the camera's plane are outside its view: free
        zq = np.where(front, zq, 1.0)
        c = np.round(intrinsics.fx * xy[:, None, :, 0] / zq + intrinsics.cx)
        r = np.round(intrinsics.fy * xy[:, None, :, 1] / zq + intrinsics.cy)
        r = np.clip(r, 0, H - 1).astype(np.int64)
        c = np.clip(c, 0, W - 1).astype(np.int64)
        s = np.where(front, surface[r, c] + h[None, :, None], np.inf)  # (n, L, P)
        deepest = np.minimum(deepest, s.min(axis=(1, 2)) - bottom - cfg.clearance_margin)
    out = np.minimum(deepest, hi)
    out[out < lo] = np.nan
    return out


def depth_range(filled: np.ndarray, surface: np.ndarray | None, p1: np.ndarray, p2: np.ndarray,
                intrinsics: Intrinsics, cfg: SamplerConfig) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (n,) metres — the grasp depths of endpoint pairs (n, 2), (n, 2):
    ``[d_centre + min_depth_offset, d_centre + max_depth_offset]``, the top lowered by
    :func:`clear_depth` when ``cfg.clearance`` (``surface``: :func:`clearance_surface` of
    ``filled``, made here when None); hi is NaN where no depth clears."""
    centre = (np.asarray(p1, np.float64) + np.asarray(p2, np.float64)) / 2.0
    d_c = centre_depth(filled, centre[:, 0], centre[:, 1])
    lo, hi = d_c + cfg.min_depth_offset, d_c + cfg.max_depth_offset
    if cfg.clearance and len(lo):
        if surface is None:
            surface = clearance_surface(filled)
        hi = np.minimum(hi, clear_depth(surface, p1, p2, lo, hi, intrinsics, cfg))
    return lo, hi


def clearance_surface(filled: np.ndarray) -> np.ndarray:
    """(H, W) float32 — the nearest observed surface around each pixel: the 3 x 3 minimum of the
    filled depth image (H, W). Not smoothed: a smoothed image reads too deep on the near side of
    every depth step and on thin parts (~7 % of the step at sigma 1 px, ~25 % at 2-3 px) and
    lets jaws into the object; on noisy images the minimum is conservative."""
    d = np.asarray(filled, dtype=np.float32)
    return cv2.erode(d, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)


def sample_antipodal_filled(filled: np.ndarray, intrinsics: Intrinsics,
                            rng: np.random.Generator, mask: np.ndarray | None = None,
                            cfg: SamplerConfig = SamplerConfig(),
                            projection: ProjectionConfig = DEFAULT_PROJECTION,
                            observed: np.ndarray | None = None) -> ImageCandidates:
    """Antipodal candidates in a filled (inpainted) depth image (H, W) float32 metres, with an
    optional object mask (H, W) bool; the inputs are trusted (see :func:`check_depth_image`).
    ``observed`` (H, W) bool marks the pixels that had a reading: contacts are only taken there
    (inpainting invents edges inside holes).

    Returns at most ``cfg.num_samples`` distinct pairs (fewer when fewer exist)."""
    H, W = filled.shape
    px, nrm, sigma = image_edges(filled, cfg)
    if observed is not None:
        seen = observed[px[:, 0], px[:, 1]]
        px, nrm = px[seen], nrm[seen]
    if mask is not None:
        near = mask
        if cfg.mask_dilation_px > 0:
            k = 2 * cfg.mask_dilation_px + 1
            near = cv2.dilate(mask.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
        on = near[px[:, 0], px[:, 1]]
        px, nrm = px[on], nrm[on]
    num_edges = len(px)
    if num_edges > cfg.max_edge_pixels:
        pick = np.sort(rng.choice(num_edges, cfg.max_edge_pixels, replace=False))
        px, nrm = px[pick], nrm[pick]
    if len(px) < 2:
        log.info("sampler: %d edge pixels, no pairs", num_edges)
        return empty_candidates(num_edges, 0, sigma)
    pts = px.astype(np.float64)

    # The widest possible pair in pixels: the opening at the nearest grasp depth (the nearest
    # depth, ignoring the 0.1 % nearest pixels, so that a few outliers cannot widen the search).
    z_near = float(np.quantile(filled, 0.001)) + cfg.min_depth_offset
    radius = cfg.opening * max(intrinsics.fx, intrinsics.fy) / z_near
    tree = cKDTree(pts)
    # Bound the pair list before making it: when it would be longer than max_pairs, keep a
    # random fraction sqrt(max_pairs / pairs) of the edge pixels (every pair equally likely).
    if len(pts) * (len(pts) - 1) // 2 > cfg.max_pairs:
        expected = (int(tree.count_neighbors(tree, radius)) - len(pts)) // 2
        if expected > cfg.max_pairs:
            keep = max(int(len(pts) * math.sqrt(cfg.max_pairs / expected)), 2)
            pick = np.sort(rng.choice(len(pts), keep, replace=False))
            pts, nrm = pts[pick], nrm[pick]
            tree = cKDTree(pts)
    pairs = tree.query_pairs(radius, output_type="ndarray").reshape(-1, 2)
    if len(pairs) > cfg.max_pairs:  # a statistical overshoot of the thinning
        pairs = pairs[np.sort(rng.choice(len(pairs), cfg.max_pairs, replace=False))]
    i, j = pairs[:, 0], pairs[:, 1]
    # A float32 pass with a little slack over all pairs, then the exact test on the survivors.
    ok = _antipodal_pairs(pts, nrm, i, j, cfg.friction_coef, cfg.min_dist_px, slack=1e-4)
    i, j = i[ok], j[ok]
    p1, p2, n1, n2 = pts[i], pts[j], nrm[i], nrm[j]
    ok = antipodal_mask(p1, p2, n1, n2, cfg.friction_coef)
    ok &= np.linalg.norm(p2 - p1, axis=1) >= cfg.min_dist_px
    p1, p2, n1, n2 = p1[ok], p2[ok], n1[ok], n2[ok]
    num_antipodal = len(p1)

    centre = (p1 + p2) / 2.0
    row, col = centre[:, 0], centre[:, 1]
    inside = valid_centres(row, col, (H, W), cfg.margin_px(projection), mask)
    lo, hi = depth_range(filled, None, p1, p2, intrinsics,
                         dataclasses.replace(cfg, clearance=False))
    # The narrowest jaw distance is at the shallowest depth: pairs wider there never fit.
    fits = np.flatnonzero(inside & (jaw_width(p1, p2, lo, intrinsics) <= cfg.opening))
    u = rng.uniform(0.0, 1.0, len(row))  # each pair's place in its depth range
    depth = np.full(len(row), np.nan)
    surface = None
    if cfg.clearance and cfg.gripper.mesh_file is None and len(fits):
        surface = clearance_surface(filled)

    def draw(part: np.ndarray) -> np.ndarray:
        """Depths of pairs ``part`` in their (capped) ranges; the indices that are valid."""
        top = hi[part]
        if surface is not None:
            top = clear_depth(surface, p1[part], p2[part], lo[part], top, intrinsics, cfg)
        ok = ~np.isnan(top)
        depth[part] = lo[part] + u[part] * np.where(ok, top - lo[part], 0.0)
        ok &= jaw_width(p1[part], p2[part], depth[part], intrinsics) <= cfg.opening
        return part[ok]

    if surface is not None:
        # Clearance in random order, a few times num_samples at once, until enough are valid
        # (the first num_samples valid ones are a uniform draw from all valid ones) or
        # max_clearance_tests pairs were tested (a bounded cost where most pairs are blocked).
        order = rng.permutation(fits)[:cfg.max_clearance_tests]
        parts, found, start = [], 0, 0
        while start < len(order) and found < cfg.num_samples:
            part = draw(order[start:start + 2 * cfg.num_samples])
            parts.append(part)
            found += len(part)
            start += 2 * cfg.num_samples
        idx = np.concatenate(parts)
        num_tested = min(start, len(order))
    else:
        idx = draw(fits)
        num_tested = len(fits)
    num_valid = len(idx)
    if len(idx) > cfg.num_samples:
        idx = rng.choice(idx, cfg.num_samples, replace=False)
    idx = np.sort(idx)
    d = p2[idx] - p1[idx]
    angle = wrap_axis_angle(np.arctan2(d[:, 0], d[:, 1]))
    log.info("sampler: %d edge pixels, %d pairs in reach, %d antipodal, %d of %d tested valid, "
             "%d drawn", num_edges, len(pairs), num_antipodal, num_valid, num_tested, len(idx))
    return ImageCandidates(p1[idx], p2[idx], n1[idx], n2[idx], row[idx], col[idx], angle,
                           depth[idx], jaw_width(p1[idx], p2[idx], depth[idx], intrinsics),
                           num_edges, num_antipodal, sigma)


def sample_antipodal_image(depth: np.ndarray, intrinsics: Intrinsics, rng: np.random.Generator,
                           mask: np.ndarray | None = None,
                           cfg: SamplerConfig = SamplerConfig()) -> ImageCandidates:
    """Antipodal grasp candidates in a depth image.

    Parameters
    ----------
    depth : (H, W) or (H, W, 1) float — metres; 0 / NaN are holes (inpainted first).
    intrinsics : Intrinsics — of the image (width and height must match).
    rng : numpy.random.Generator
    mask : (H, W) optional — nonzero on the object; candidate centres must lie on it.
    cfg : SamplerConfig

    Returns
    -------
    ImageCandidates with at most ``cfg.num_samples`` candidates.
    """
    d, m = check_depth_image(depth, intrinsics, mask)
    return sample_antipodal_filled(inpaint_depth(d, cfg.inpaint_scale), intrinsics, rng, m, cfg,
                                   observed=d > 0)


def candidates_from_features(features: np.ndarray, filled: np.ndarray, intrinsics: Intrinsics,
                             mask: np.ndarray | None = None,
                             cfg: SamplerConfig = SamplerConfig(),
                             projection: ProjectionConfig = DEFAULT_PROJECTION,
                             surface: np.ndarray | None = None) -> ImageCandidates:
    """The valid candidates among CEM feature vectors (n, 5) (p1 row, p1 col, p2 row, p2 col,
    depth) in a filled depth image (H, W).

    Each grasp's depth is clipped into :func:`depth_range` at its new centre (the range the seeds
    were drawn from; ``surface``, the :func:`clearance_surface` of ``filled``, made when None);
    it is kept when some depth clears the scene, its endpoints are at least
    ``min_dist_px`` apart, its jaw width at that depth fits the
    opening and its centre lies inside the border margin and the mask. The normals are zero (the
    endpoints of a resampled grasp need not lie on an edge).
    """
    f = np.asarray(features, dtype=np.float64).reshape(-1, 5)
    f = f[np.all(np.isfinite(f), axis=1)]
    p1, p2 = f[:, 0:2], f[:, 2:4]
    row, col = (p1[:, 0] + p2[:, 0]) / 2.0, (p1[:, 1] + p2[:, 1]) / 2.0
    lo, hi = depth_range(filled, surface, p1, p2, intrinsics, cfg)
    clear = ~np.isnan(hi)
    depth = np.clip(f[:, 4], lo, np.where(clear, np.maximum(hi, lo), lo))
    width = jaw_width(p1, p2, depth, intrinsics)
    dist = np.linalg.norm(p2 - p1, axis=1)
    ok = (dist >= cfg.min_dist_px) & (width <= cfg.opening) & clear
    ok &= valid_centres(row, col, filled.shape, cfg.margin_px(projection), mask)
    d = p2[ok] - p1[ok]
    zeros = np.zeros_like(d)
    return ImageCandidates(p1[ok], p2[ok], zeros, zeros.copy(), row[ok], col[ok],
                           wrap_axis_angle(np.arctan2(d[:, 0], d[:, 1])), depth[ok], width[ok])
