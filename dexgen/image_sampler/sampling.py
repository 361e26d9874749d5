"""Antipodal grasp candidates in a depth image (Dex-Net 2.0's image-based sampler).

The steps, each a pure function of arrays (the pieces in the modules named):

1. :func:`gqcnn.depth_image.check_depth_image` validates a depth image (metres, (H, W) or
   (H, W, 1)) and :func:`gqcnn.depth_image.inpaint_depth` fills its missing readings;
2. :func:`gqcnn.edges.image_edges` finds the depth edges of the filled image and their in-plane
   normals (unit gradients, towards larger depth), smoothing more on noisy images;
3. :func:`sample_antipodal_filled` draws random pairs of edge pixels ``(p1, p2)`` (observed
   pixels only: inpainting can invent edges inside holes) with
   ``v = (p2 - p1) / |p2 - p1|`` whose normals lie in the friction cone of the axis,
   ``n1 . (-v) >= cos(atan(mu))`` and ``n2 . v >= cos(atan(mu))`` (Dex-Net's 2-D force closure;
   sampling friction ``mu = 0.8``), then a grasp depth uniformly in
   ``[d_centre + 0.005, d_centre + 0.04]`` (``d_centre``: the filled depth at the centre pixel;
   the grasp centre lies below the visible top surface, as in training), its top lowered by
   :func:`gqcnn.clearance.clear_depth` so that the opened jaws and the palm, descending along the
   camera's z, stay above the observed surface under them (the table around a 4 cm object lies
   less than 4 cm below its top: without this, most deep grasps put the jaw tips into the
   table); when fewer than ``num_samples`` pairs clear that way (a flat part, 1.2 cm thick, leaves
   the 5 mm offset, the 5 mm jaw tips and the 2 mm margin no room above the table) the blocked
   pairs try the shallow range ``[d_centre + min_depth_floor, d_centre + min_depth_offset]``
   (2 to 5 mm) to fill the rest; and keeps the grasps whose jaw distance at that depth,
   ``|p2 - p1|`` in pixels scaled by ``depth / f``, fits the gripper's opening
   (``cfg.gripper.max_width``), whose centre lies inside the mask (when one is given) and at
   least ``border_margin_px`` from the image border
   (by default :func:`dexgen.grasps.project.crop_margin_px`, the half diagonal of the 96 x 96 crop,
   so
   that every crop lies inside the image, as in training).

Pairs are drawn without a rejection loop: a k-d tree lists every pair of edge pixels closer than
the largest possible opening in pixels, the conditions are tested on all of them at once and
``num_samples`` valid pairs are drawn uniformly without replacement, which is what uniform
rejection sampling of pairs converges to, without its waste. Edge pixels and pairs are capped
(``max_edge_pixels``; ``max_pairs``, by keeping a random subset of the edge pixels, so every pair
stays equally likely), so the cost is bounded on any image; the smoothing loop has 3 rounds.

Image conventions: see :mod:`gqcnn.candidates`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Annotated

import cv2
import numpy as np
from scipy.spatial import cKDTree

from dexgen.common.config import AT_LEAST_ONE, FRACTION, NON_NEGATIVE, POSITIVE, Range
from dexgen.grasps.project import ProjectionConfig, crop_margin_px, wrap_axis_angle
from dexgen.hardware.camera import Intrinsics
from dexgen.hardware.gripper import GripperConfig
from dexgen.image_sampler.candidates import ImageCandidates, empty_candidates
from dexgen.image_sampler.clearance import clear_depth, clearance_surface
from dexgen.image_sampler.depth_image import check_depth_image, inpaint_depth
from dexgen.image_sampler.edges import (
    _antipodal_pairs,
    antipodal_mask,
    centre_depth,
    image_edges,
    jaw_width,
    mask_edges,
    valid_centres,
)

log = logging.getLogger(__name__)

#: The training crops (:mod:`dexgen.grasps.project`'s defaults).
DEFAULT_PROJECTION = ProjectionConfig()


@dataclass(frozen=True)
class SamplerConfig:
    """Antipodal candidates in a depth image (defaults: Dex-Net 2.0 / gqcnn's policy); the
    opening is the gripper's, ``gripper.max_width``."""

    num_samples: Annotated[int, Range(ge=1, le=100_000)] = 250
    friction_coef: Annotated[float, NON_NEGATIVE] = 0.8
    depth_grad_thresh: Annotated[float, POSITIVE] = 0.0025  # metres per pixel
    #: Gaussian smoothing before the gradient (0: none)
    smooth_sigma_px: Annotated[float, NON_NEGATIVE] = 1.0
    # Noisy images: while more than max_edge_fraction of the pixels are edges (depth edges are
    # curves, noise is everywhere), smooth more, by smoothing_step_px, up to the rounds given.
    max_edge_fraction: Annotated[float, FRACTION] = 0.02
    smoothing_step_px: Annotated[float, NON_NEGATIVE] = 1.0
    max_smoothing_rounds: Annotated[int, NON_NEGATIVE] = 3
    #: grasp depth in [d_centre + min, d_centre + max] (m)
    min_depth_offset: Annotated[float, Range(ge=0.0, le=1.0)] = 0.005
    max_depth_offset: Annotated[float, Range(ge=0.0, le=1.0)] = 0.04
    # Flat parts: when too few pairs clear the table at d_centre + min_depth_offset, the blocked
    # ones may rise to d_centre + min_depth_floor (a 1.2 cm thick part leaves 0.005 m + the
    # 0.005 m tips + the 0.002 m margin no room); min_depth_floor = min_depth_offset: never.
    min_depth_floor: Annotated[float, Range(ge=0.0, le=1.0)] = 0.002
    min_dist_px: Annotated[float, NON_NEGATIVE] = 2.0  # contacts at least this far apart (pixels)
    #: None: half diagonal of the training crop
    border_margin_px: Annotated[float | None, NON_NEGATIVE] = None
    #: edge pixels within this distance of the mask count
    mask_dilation_px: Annotated[int, Range(ge=0, le=1000)] = 3
    # No candidate from the depth edges (blurred, holed real depth): add the mask's boundary.
    mask_edge_fallback: bool = True
    max_edge_pixels: Annotated[int, AT_LEAST_ONE] = 4000
    max_pairs: Annotated[int, AT_LEAST_ONE] = 100_000
    #: inpaint at this fraction of the resolution
    inpaint_scale: Annotated[float, Range(gt=0.0, le=1.0)] = 0.5
    # Jaw clearance: the grasp depth is capped so that the opened gripper (the boxes of
    # ``gripper``: jaw tips tip_depth beyond the centre, the palm behind the jaws), descending
    # along the camera's z, stays clearance_margin above the observed surface under its jaws
    # and palm (the evaluation's collision test, seen from the image).
    clearance: bool = True
    clearance_margin: Annotated[float, NON_NEGATIVE] = 0.002
    #: pairs tested at most per image (~55 us each)
    max_clearance_tests: Annotated[int, AT_LEAST_ONE] = 2000
    gripper: GripperConfig = GripperConfig()

    def __post_init__(self) -> None:
        if self.num_samples < 1:
            raise ValueError(f"num_samples must be >= 1, got {self.num_samples}")
        if self.friction_coef <= 0:
            raise ValueError(f"friction_coef must be positive, got {self.friction_coef}")
        if not 0 <= self.min_depth_floor <= self.min_depth_offset <= self.max_depth_offset:
            raise ValueError("need 0 <= min_depth_floor <= min_depth_offset <= max_depth_offset, "
                             f"got {self.min_depth_floor}, {self.min_depth_offset}, "
                             f"{self.max_depth_offset}")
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

    def margin_px(self, projection: ProjectionConfig = DEFAULT_PROJECTION,
                  fx: float | None = None, depth: float = 1.0) -> float:
        """The border margin of grasp centres in pixels (metric crops: their window at
        ``depth`` through ``fx``)."""
        if self.border_margin_px is not None:
            return float(self.border_margin_px)
        if projection.crop_window is not None:
            return float(crop_margin_px(projection, fx, depth))
        return crop_margin_px(projection)


def depth_range(filled: np.ndarray, surface: np.ndarray | None, p1: np.ndarray, p2: np.ndarray,
                intrinsics: Intrinsics, cfg: SamplerConfig) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (n,) metres — the grasp depths of endpoint pairs (n, 2), (n, 2):
    ``[d_centre + min_depth_offset, d_centre + max_depth_offset]``, the top lowered by
    :func:`clear_depth` when ``cfg.clearance`` (``surface``: :func:`clearance_surface` of
    ``filled``, made here when None), and the bottom raised to ``d_centre + min_depth_floor``
    where the top is shallower than the bottom (:func:`clear_range`); hi is NaN where no depth
    clears."""
    centre = (np.asarray(p1, np.float64) + np.asarray(p2, np.float64)) / 2.0
    d_c = centre_depth(filled, centre[:, 0], centre[:, 1])
    lo, hi = d_c + cfg.min_depth_offset, d_c + cfg.max_depth_offset
    if cfg.clearance and len(lo):
        if surface is None:
            surface = clearance_surface(filled)
        lo, hi = clear_range(surface, p1, p2, lo, hi, d_c + cfg.min_depth_floor, intrinsics, cfg)
    return lo, hi


def clear_range(surface: np.ndarray, p1: np.ndarray, p2: np.ndarray, lo: np.ndarray,
                hi: np.ndarray, floor: np.ndarray, intrinsics: Intrinsics,
                cfg: SamplerConfig) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (n,) — the depth range [lo, hi] (n,) of pairs p1, p2 (n, 2) with its top
    lowered by :func:`clear_depth`; where nothing in it clears, the range [floor, lo] (n,) is
    searched instead (a flat part: the bottom becomes ``floor``); hi NaN where neither clears."""
    def clear(k: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.minimum(b, clear_depth(surface, p1[k], p2[k], a, b, intrinsics, cfg.gripper,
                                         cfg.gripper.max_width, cfg.clearance_margin))

    lo, hi = np.array(lo, np.float64), np.array(hi, np.float64)
    top = clear(np.arange(len(lo)), lo, hi)
    retry = np.flatnonzero(np.isnan(top) & (floor < lo))
    if len(retry):
        top[retry] = clear(retry, floor[retry], lo[retry])
        lo[retry] = floor[retry]
    return lo, top


def sample_antipodal_filled(filled: np.ndarray, intrinsics: Intrinsics,
                            rng: np.random.Generator, mask: np.ndarray | None = None,
                            cfg: SamplerConfig = SamplerConfig(),
                            projection: ProjectionConfig = DEFAULT_PROJECTION,
                            observed: np.ndarray | None = None) -> ImageCandidates:
    """Antipodal candidates in a filled (inpainted) depth image (H, W) float32 metres, with an
    optional object mask (H, W) bool; the inputs are trusted (see :func:`check_depth_image`).
    ``observed`` (H, W) bool marks the pixels that had a reading: contacts are only taken there
    (inpainting invents edges inside holes). When the depth edges give no candidate at all and
    a mask is given (``cfg.mask_edge_fallback``), the mask's boundary joins them as edges
    (:func:`mask_edges`: real depth blurs a 1 cm step below the gradient threshold and drops
    readings along it; the silhouette stays).

    Returns at most ``cfg.num_samples`` distinct pairs (fewer when fewer exist)."""
    cands = _sample(filled, intrinsics, rng, mask, cfg, projection, observed)
    if len(cands) == 0 and mask is not None and cfg.mask_edge_fallback:
        log.info("sampler: no candidate from depth edges, adding the mask's boundary")
        cands = _sample(filled, intrinsics, rng, mask, cfg, projection, observed,
                        mask_edges(mask, cfg.smooth_sigma_px))
    return cands


def _sample(filled: np.ndarray, intrinsics: Intrinsics, rng: np.random.Generator,
            mask: np.ndarray | None, cfg: SamplerConfig, projection: ProjectionConfig,
            observed: np.ndarray | None,
            extra: tuple[np.ndarray, np.ndarray] | None = None) -> ImageCandidates:
    """:func:`sample_antipodal_filled` on the image's depth edges, plus the edge pixels and
    normals ``extra`` ((k, 2) int64, (k, 2) float64; taken observed or not) when given."""
    H, W = filled.shape
    opening = cfg.gripper.max_width
    px, nrm, sigma = image_edges(filled, cfg.depth_grad_thresh, cfg.smooth_sigma_px,
                                 cfg.max_edge_fraction, cfg.smoothing_step_px,
                                 cfg.max_smoothing_rounds)
    if observed is not None:
        seen = observed[px[:, 0], px[:, 1]]
        px, nrm = px[seen], nrm[seen]
    if extra is not None:
        px, nrm = np.concatenate([px, extra[0]]), np.concatenate([nrm, extra[1]])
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
    radius = opening * max(intrinsics.fx, intrinsics.fy) / z_near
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
    near = 1.0  # metric crops: the margin of the nearest (largest) crop in the image
    if projection.crop_window is not None:
        seen = filled[mask] if mask is not None and mask.any() else filled[filled > 0]
        near = float(seen.min()) if seen.size else 1.0
    inside = valid_centres(row, col, (H, W), cfg.margin_px(projection, intrinsics.fx, near),
                           mask)
    lo, hi = depth_range(filled, None, p1, p2, intrinsics,
                         dataclasses.replace(cfg, clearance=False))
    # The narrowest jaw distance is at the shallowest depth: pairs wider there never fit.
    fits = np.flatnonzero(inside & (jaw_width(p1, p2, lo, intrinsics) <= opening))
    u = rng.uniform(0.0, 1.0, len(row))  # each pair's place in its depth range
    depth = np.full(len(row), np.nan)
    surface = None
    if cfg.clearance and cfg.gripper.mesh_file is None and len(fits):
        surface = clearance_surface(filled)

    def draw(part: np.ndarray, floor: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Depths of pairs ``part`` in their (capped) ranges, or with ``floor`` in
        [d_centre + min_depth_floor, d_centre + min_depth_offset]; (the indices that are valid,
        those whose jaws hit the observed surface at every depth of the range)."""
        low, top = lo[part], hi[part]
        if floor:
            low, top = low - cfg.min_depth_offset + cfg.min_depth_floor, low
        if surface is not None:
            top = clear_depth(surface, p1[part], p2[part], low, top, intrinsics, cfg.gripper,
                              opening, cfg.clearance_margin)
        ok = ~np.isnan(top)
        depth[part] = low + u[part] * np.where(ok, top - low, 0.0)
        blocked = part[~ok]
        ok &= jaw_width(p1[part], p2[part], depth[part], intrinsics) <= opening
        return part[ok], blocked

    if surface is not None:
        # Clearance in random order, a few times num_samples at once, until enough are valid
        # (the first num_samples valid ones are a uniform draw from all valid ones) or
        # max_clearance_tests pairs were tested (a bounded cost where most pairs are blocked).
        order = rng.permutation(fits)[:cfg.max_clearance_tests]
        parts, blocked, found, start = [], [], 0, 0
        while start < len(order) and found < cfg.num_samples:
            part, hit = draw(order[start:start + 2 * cfg.num_samples])
            parts.append(part)
            blocked.append(hit)
            found += len(part)
            start += 2 * cfg.num_samples
        num_tested = min(start, len(order))
        if found < cfg.num_samples and cfg.min_depth_floor < cfg.min_depth_offset and blocked:
            # Too few: a flat part, whose jaws hit the table at every depth of the range. The
            # blocked pairs (in their random order) try the shallow range, to fill the rest.
            shallow, _ = draw(np.concatenate(blocked), floor=True)
            parts.append(shallow[:cfg.num_samples - found])
        idx = np.concatenate(parts)
    else:
        idx, _ = draw(fits)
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
