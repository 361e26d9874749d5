"""The dense policy: the angular GQ-CNN's fully convolutional form (:mod:`gqcnn.dense`) scores
every cell of a grid over the image, every angle bin and every depth bin in one pass; the best
of them that the image sampler's own checks accept are scored again at their own depth, and the
best is the plan.

The image (inpainted) is cut to the segmask's bounding box and the crops' reach around it
(without a mask, the pixels standing in front of the table's fitted plane are the mask,
:func:`foreground`) and area-resized to the network's scale, as the training crops were. A
cell's grasp is centred where its crop's centre lies; the grid steps half the network's stride
(``grid`` 2: the network also runs on the image shifted by half a stride), at the middle angle
of its bin, at one of ``depth_bins`` depths from the mask's nearest point to the image's
farthest (Dex-Net 4.0's bins). Candidates (:meth:`DensePolicy.fitting`): cells centred on the
mask, at the depth bins the image sampler's depth range holds at their centre, whose jaws' tips
clear the image at their middles and ends. They are taken best first, in batches of
``check_batch``, through the image sampler's checks
(:func:`gqcnn.policy.candidates_from_features`: the opened gripper clear of the depth image, the
centre inside the border margin, the depth clipped into the range that clears); the first
``rescore`` that pass are scored by the same network on their crops at the depth the checks
gave them, and the best of those is the plan.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import cv2
import numpy as np

from dexgen.common.config import AT_LEAST_ONE, Range
from dexgen.grasps.project import ProjectionConfig, grasp_crops
from dexgen.hardware.camera import Intrinsics
from dexgen.image_sampler.candidates import concat_candidates, grasp_pose
from dexgen.image_sampler.clearance import clearance_surface
from dexgen.image_sampler.depth_image import check_depth_image, inpaint_depth
from dexgen.image_sampler.sampling import SamplerConfig
from gqcnn.dense import AngularModel, angle_bins, bin_angles
from gqcnn.policy import PlanResult, _not_found, candidates_from_features


@dataclass(frozen=True)
class DensePolicyConfig:
    """The dense policy (Dex-Net 4.0: 16 angle bins, 16 depth bins)."""

    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    depth_bins: Annotated[int, Range(ge=1, le=256)] = 16
    #: Cells per network stride along each axis: 2 halves the grid's step (the network run on
    #: the image shifted by half a stride too, 4 passes), 1 the network's own stride.
    grid: Annotated[int, Range(ge=1, le=4)] = 2
    #: Grasps checked a batch, best first, until one passes.
    check_batch: Annotated[int, AT_LEAST_ONE] = 64
    #: At most this many grasps checked in all.
    max_checks: Annotated[int, AT_LEAST_ONE] = 4096
    #: The best grasps that pass (each at the depth the checks clip its bin's depth to),
    #: scored again by the crop-wise network at that depth; the best of them is the plan.
    rescore: Annotated[int, AT_LEAST_ONE] = 64


@dataclass
class DenseMap:
    """The scores of one image: q (D, A, U, V) P(success), depths (D,) m, angles (A,) rad, and
    the image pixel (row0, col0) of cell (0, 0)'s centre, cells ``step`` px apart."""

    q: np.ndarray
    depths: np.ndarray
    angles: np.ndarray
    row0: float
    col0: float
    step: float

    @property
    def grasps(self) -> int:
        return int(self.q.size)

    def centres(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image (row, col) of cells (u, v)."""
        return self.row0 + self.step * np.asarray(u), self.col0 + self.step * np.asarray(v)


def _region(shape: tuple[int, int], mask: np.ndarray | None, crop: int,
            align: int) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1) — the image rows/columns the crops of the mask's centres reach (the
    whole image without a mask), r0 and c0 multiples of ``align``."""
    H, W = shape
    if mask is None:
        return 0, H, 0, W
    rows, cols = np.nonzero(mask)
    half = crop // 2 + align
    r0 = max(int(rows.min()) - half, 0) // align * align
    c0 = max(int(cols.min()) - half, 0) // align * align
    return r0, min(int(rows.max()) + half + 1, H), c0, min(int(cols.max()) + half + 1, W)


class DensePolicy:
    """``plan(depth, intrinsics, rng, mask) -> PlanResult`` with an :class:`AngularModel`."""

    def __init__(self, model: AngularModel, cfg: DensePolicyConfig = DensePolicyConfig()) -> None:
        scale = model.crop_size / model.net.im_size
        if model.net.stride % cfg.grid:
            raise ValueError(f"grid {cfg.grid} does not divide the network's stride "
                             f"{model.net.stride}")
        if abs(scale - round(scale)) > 1e-9 or round(scale) < 1:
            raise ValueError(f"the dense policy needs crops that shrink by a whole factor, got "
                             f"{model.crop_size} px -> {model.net.im_size} px")
        self.model, self.cfg, self.scale = model, cfg, int(round(scale))
        self.projection = ProjectionConfig(crop_size=model.crop_size,
                                           out_size=model.net.im_size, rotate=False)

    @classmethod
    def load(cls, model_dir, sampler: SamplerConfig) -> DensePolicy:
        """The policy of a saved angular model, with the image sampler's checks of
        ``sampler`` (the CEM's beside it: the same gripper, offsets and margins)."""
        return cls(AngularModel.load(model_dir), DensePolicyConfig(sampler=sampler))

    def score_map(self, filled: np.ndarray, mask: np.ndarray | None = None) -> DenseMap:
        """The dense map of a filled image (H, W) metres (and optional mask (H, W) bool)."""
        s, crop = self.scale, self.model.crop_size
        r0, r1, c0, c1 = _region(filled.shape, mask, crop, s)
        h, w = (r1 - r0) // s, (c1 - c0) // s
        S = self.model.net.im_size
        if h < S or w < S:
            return DenseMap(np.zeros((0, 0, 0, 0), np.float32), np.zeros(0), np.zeros(0), 0, 0, 1)
        window = filled[r0:r0 + h * s, c0:c0 + w * s]
        small = cv2.resize(window, (w, h), interpolation=cv2.INTER_AREA) if s > 1 else window
        near = float(filled[mask].min() if mask is not None else filled.min())
        depths = np.linspace(near, float(filled.max()), self.cfg.depth_bins)
        g, stride = self.cfg.grid, self.model.net.stride
        shift = stride // g  # network pixels between interleaved cells
        parts = {(a, b): self.model.dense(small[a * shift:, b * shift:], depths.astype(
            np.float32)) for a in range(g) for b in range(g)
            if small.shape[0] - a * shift >= S and small.shape[1] - b * shift >= S}
        U = min(p.shape[2] for p in parts.values())
        V = min(p.shape[3] for p in parts.values())
        q = np.zeros((len(depths), self.model.net.bins, U * g, V * g), np.float32)
        for (a, b), part in parts.items():
            q[:, :, a::g, b::g] = part[:, :, :U, :V]
        half = (crop - 1) / 2.0
        return DenseMap(q, depths, bin_angles(self.model.net.bins), r0 + half, c0 + half,
                        float(shift * s))

    def fitting(self, dm: DenseMap, filled: np.ndarray, intrinsics: Intrinsics,
                mask: np.ndarray, surface: np.ndarray | None = None) -> np.ndarray:
        """(D, A, U, V) bool — the grasps whose centre is on the mask (H, W) bool, at the depth
        bins the sampler's range holds there (from the centre's surface depth plus the
        shallowest offset to plus ``max_depth_offset``), whose jaws' tips clear the image's
        surface (``surface``: its :func:`clearance_surface`, made when None) at their middles
        and ends (a necessary condition of the sampler's clearance
        test, which the checks then apply in full)."""
        cfg = self.cfg.sampler
        U, V = dm.q.shape[2:]
        H, W = filled.shape
        row, col = dm.centres(np.arange(U), np.arange(V))
        r = np.clip(np.round(row).astype(int), 0, H - 1)
        c = np.clip(np.round(col).astype(int), 0, W - 1)
        d_c = filled[r[:, None], c[None, :]]  # (U, V)
        on = mask[r[:, None], c]
        z = dm.depths[:, None, None]
        fits = (z >= d_c + min(cfg.min_depth_floor, cfg.min_depth_offset)) & (
            z <= d_c + cfg.max_depth_offset) & on  # (D, U, V)
        if not cfg.clearance:
            return np.broadcast_to(fits[:, None], dm.q.shape)
        g = cfg.gripper
        surface = clearance_surface(filled) if surface is None else surface
        along = g.max_width / 2 + g.jaw_size[0] / 2  # the jaws' middles from the centre (m)
        across = np.array([-g.jaw_size[1] / 2, 0.0, g.jaw_size[1] / 2])
        lowest = np.full((len(dm.angles), U, V), np.inf)
        scale = intrinsics.fx / (d_c + g.tip_depth)  # px a metre at the tips (U, V)
        for i, t in enumerate(dm.angles):
            ca, sa = np.cos(t), np.sin(t)
            for side in (-1.0, 1.0):
                for w in across:  # (row, col) offsets: along the axis and across it
                    dr = (side * along * sa + w * ca) * scale
                    dc = (side * along * ca - w * sa) * scale
                    rr = np.clip(np.round(row[:, None] + dr).astype(int), 0, H - 1)
                    cc = np.clip(np.round(col[None, :] + dc).astype(int), 0, W - 1)
                    lowest[i] = np.minimum(lowest[i], surface[rr, cc])
        reach = lowest - g.tip_depth - cfg.clearance_margin  # the deepest the tips allow
        return fits[:, None] & (z[:, None] <= reach[None])

    def plan(self, depth: np.ndarray, intrinsics: Intrinsics,
             rng: np.random.Generator | int | None = 0,
             mask: np.ndarray | None = None) -> PlanResult:
        """Plan on a depth image (H, W) metres, holes 0 or NaN; ``rng`` is unused (the plan is
        a function of the image)."""
        d, m = check_depth_image(depth, intrinsics, mask)
        filled = inpaint_depth(d, self.cfg.sampler.inpaint_scale)
        return self.plan_filled(filled, intrinsics, rng, m)

    def plan_filled(self, filled: np.ndarray, intrinsics: Intrinsics,
                    rng: np.random.Generator | int | None = 0, mask: np.ndarray | None = None,
                    observed: np.ndarray | None = None) -> PlanResult:
        """Plan on a checked, inpainted image (as :meth:`gqcnn.policy.CEMPolicy.plan_filled`)."""
        return self.plan_map(filled, intrinsics, mask)[0]

    def plan_map(self, filled: np.ndarray, intrinsics: Intrinsics,
                 mask: np.ndarray | None = None) -> tuple[PlanResult, DenseMap | None]:
        """The plan on a checked, inpainted image and the dense map it was chosen from; without
        a mask, the pixels in front of the table (:func:`foreground`) are the mask."""
        if mask is not None and not mask.any():
            return _not_found("the segmentation mask is empty"), None
        if mask is None:
            mask = foreground(filled, intrinsics)
            if not mask.any():
                return _not_found("nothing stands in front of the table"), None
        dm = self.score_map(filled, mask)
        if not dm.grasps:
            return _not_found("the image (or the mask's surroundings) is smaller than a "
                              "crop"), dm
        cfg = self.cfg.sampler
        surface = clearance_surface(filled) if cfg.clearance else None  # once a plan
        fits = self.fitting(dm, filled, intrinsics, mask, surface)
        score = np.where(fits, dm.q, -1.0)
        order = best_first(score.reshape(-1), self.cfg.max_checks)
        order = order[score.reshape(-1)[order] >= 0]
        kept: list = []  # (candidates, their angle bins) of the grasps that pass, best first
        count = 0
        for start in range(0, len(order), self.cfg.check_batch):
            k, a, u, v = np.unravel_index(order[start:start + self.cfg.check_batch], dm.q.shape)
            row, col = dm.centres(u, v)
            angle, z = dm.angles[a], dm.depths[k]
            # the jaws' endpoints at the opening's edge at that depth
            half_px = 0.5 * 0.98 * cfg.gripper.max_width * intrinsics.fx / z
            dr, dc = half_px * np.sin(angle), half_px * np.cos(angle)
            feats = np.column_stack([row - dr, col - dc, row + dr, col + dc, z])
            c = candidates_from_features(feats, filled, intrinsics, mask, cfg, self.projection,
                                         surface)
            if len(c):
                kept.append((c, angle_bins(c.angle, self.model.net.bins)))
                count += len(c)
            if count >= self.cfg.rescore:
                break
        if not kept:
            return _not_found("no grasp of the dense map passes the image sampler's checks"), dm
        c = concat_candidates([p for p, _ in kept]).take(np.arange(min(count, self.cfg.rescore)))
        bins = np.concatenate([b for _, b in kept])[:len(c)]
        # each at the depth the checks gave it (a bin's depth clipped into the sampler's
        # range), scored there by the same network on its crop
        crops = grasp_crops(filled, c.image_grasps(intrinsics, cfg.gripper.max_width),
                            self.projection, intrinsics.fx)
        q_all = self.model.predict(crops, c.depth)[np.arange(len(c)), bins]
        i = int(np.argmax(q_all))
        r, cl, ang, dep = float(c.row[i]), float(c.col[i]), float(c.angle[i]), float(c.depth[i])
        return PlanResult(True, "ok", r, cl, ang, dep, float(c.width[i]),
                          cfg.gripper.max_width * intrinsics.fx / dep, float(q_all[i]),
                          c.p1[i].copy(), c.p2[i].copy(), grasp_pose(r, cl, ang, dep, intrinsics),
                          crops[i].copy(), dm.grasps, dm.grasps + len(c), 0), dm


def best_first(score: np.ndarray, k: int) -> np.ndarray:
    """(min(k, n),) int64 — the indices of the ``k`` highest of ``score`` (n,), highest first,
    ties in index order: ``np.argsort(-score, kind="stable")[:k]`` by a partition (a whole
    image's map holds millions of grasps, of which only the first thousands are checked)."""
    n = len(score)
    if k >= n:
        return np.argsort(-score, kind="stable")
    kth = np.partition(-score, k - 1)[k - 1]  # the k-th highest, negated
    above = np.flatnonzero(-score < kth)
    tied = np.flatnonzero(-score == kth)[:k - len(above)]
    idx = np.concatenate([above, tied])
    return idx[np.lexsort((idx, -score[idx]))]


def foreground(filled: np.ndarray, intrinsics: Intrinsics, height: float = 0.005,
               rounds: int = 3) -> np.ndarray:
    """(H, W) bool — the pixels at least ``height`` (m) in front of the table: the plane fitted
    by least squares to the image's points in the camera frame, refitted ``rounds`` times to
    those within ``height`` of it (the table fills most of a grasping image)."""
    H, W = filled.shape
    v, u = np.mgrid[0:H:4, 0:W:4]
    z = filled[v, u].astype(np.float64).ravel()
    x = (u.ravel() - intrinsics.cx) / intrinsics.fx * z
    y = (v.ravel() - intrinsics.cy) / intrinsics.fy * z
    A = np.column_stack([x, y, np.ones_like(x)])
    keep = np.ones(len(z), dtype=bool)
    for _ in range(rounds):  # z = a x + b y + c over the table's points
        coef = np.linalg.lstsq(A[keep], z[keep], rcond=None)[0]
        keep = np.abs(A @ coef - z) < height
    vv, uu = np.mgrid[0:H, 0:W]
    zz = filled.astype(np.float64)
    xx = (uu - intrinsics.cx) / intrinsics.fx * zz
    yy = (vv - intrinsics.cy) / intrinsics.fy * zz
    return coef[0] * xx + coef[1] * yy + coef[2] - zz > height


def dense_picture(filled: np.ndarray, dm: DenseMap, plan: PlanResult | None = None,
                  fits: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) uint8 BGR — the image in grey (near bright) with each cell's best score over
    the angles and depth bins that ``fits`` (D, A, U, V) allows (all without it) as a colour
    overlay (red high; cells with none left clear), and the plan's jaws drawn."""
    H, W = filled.shape
    lo, hi = np.percentile(filled, [1, 99])
    grey = (np.clip((hi - filled) / max(hi - lo, 1e-6), 0, 1) * 215 + 40).astype(np.uint8)
    out = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    if dm.grasps:
        q = dm.q if fits is None else np.where(fits, dm.q, -1.0)
        best = q.max(axis=(0, 1))
        heat = np.zeros((H, W), np.float32)
        alpha = np.zeros((H, W), np.float32)
        U, V = best.shape
        for u in range(U):
            r = int(round(dm.row0 + dm.step * u - dm.step / 2))
            for v in range(V):
                c = int(round(dm.col0 + dm.step * v - dm.step / 2))
                if best[u, v] < 0:
                    continue
                heat[max(r, 0):r + int(dm.step), max(c, 0):c + int(dm.step)] = best[u, v]
                alpha[max(r, 0):r + int(dm.step), max(c, 0):c + int(dm.step)] = 0.55
        colour = cv2.applyColorMap((heat * 255).astype(np.uint8), cv2.COLORMAP_JET)
        out = (out * (1 - alpha[..., None]) + colour * alpha[..., None]).astype(np.uint8)
    if plan is not None and plan.found:
        p1 = (int(round(plan.p1[1])), int(round(plan.p1[0])))
        p2 = (int(round(plan.p2[1])), int(round(plan.p2[0])))
        cv2.line(out, p1, p2, (255, 255, 255), 2)
        for p in (p1, p2):
            cv2.circle(out, p, 4, (255, 255, 255), -1)
    return out
