"""The cross-entropy (CEM) grasping policy of Dex-Net 2.0 on a depth image.

1. Validate the image (:func:`dexgen.image_sampler.depth_image.check_depth_image`) and inpaint
   its holes (:meth:`CEMPolicy.plan`; :meth:`CEMPolicy.plan_filled` starts from an inpainted image).
2. Draw ``sampler.num_samples`` (250) antipodal seed candidates
   (:func:`dexgen.image_sampler.sampling.sample_antipodal_filled`).
3. Score them with the GQ-CNN: each candidate's grasp-aligned crop is cut exactly as the training
   crops (:func:`dexgen.grasps.project.grasp_crops`: centre to the middle, axis horizontal, 96 x 96
   cut,
   area-resized to 32 x 32), and all the crops of an iteration go through the network in one
   batch, normalised by the model's statistics, with the grasp depth as the pose input.
4. ``num_iters`` (3) times: keep the top ``elite_frac`` (25 %) of the last batch, fit a Gaussian
   mixture of ``ceil(gmm_component_frac x elites)`` components (:mod:`gqcnn.gmm`: k-means++
   seeds, EM with full covariances, every draw from the policy's generator) over the
   standardised features (:func:`cem_features`: jaw endpoints and depth), draw
   ``num_gmm_samples`` (50) new candidates, drop the invalid ones
   (:func:`candidates_from_features`: outside the image margin or the mask, wider than the
   gripper's opening, no clear depth; capped redraws) and score them.
5. Return the best grasp scored in any iteration (gqcnn returns the best of the last batch; the
   best of all is never worse), as a :class:`PlanResult`: centre pixel, angle, depth, width, q,
   the 6-DoF pose ``X_CG`` in the camera frame and its crop; or ``found=False`` with a reason.

The grasp pose: centre ``p_C = depth ((col - cx) / fx, (row - cy) / fy, 1)``, closing axis
``x_G = (cos angle, sin angle, 0)`` (image x right, y down = camera x, y), approach
``z_G = (0, 0, 1)`` (top-down along the view), ``y_G = z_G x x_G`` (the gripper frame of
:mod:`dexgen.hardware.gripper`).

Speed: the network sees one batch per iteration (250, then 50 crops) under
``torch.inference_mode``; in bf16 (``bf16=True`` or a model saved so) its weights are cast once
(:func:`inference_model`), which uses AMX-BF16 where the CPU has it. The GMM is fitted over all its
components at once (~4 ms for 60 elites and 25 components against ~22 ms with scikit-learn's
per-component loops), with BLAS on one thread (its matrices are tiny; more threads would only
contend with torch's pool).
"""

from __future__ import annotations

import copy
import json
import logging
import math
from dataclasses import dataclass, field, replace
from typing import Annotated

import numpy as np
import torch

from dexgen.common.config import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, Range
from dexgen.grasps.project import ProjectionConfig, grasp_crops, wrap_axis_angle
from dexgen.hardware.camera import Intrinsics
from dexgen.image_sampler.candidates import (
    ImageCandidates,
    concat_candidates,
    empty_candidates,
    grasp_pose,
)
from dexgen.image_sampler.depth_image import check_depth_image, inpaint_depth
from dexgen.image_sampler.edges import jaw_width, valid_centres
from dexgen.image_sampler.sampling import (
    DEFAULT_PROJECTION,
    SamplerConfig,
    depth_range,
    sample_antipodal_filled,
)
from gqcnn.gmm import fit_mixture, sample_mixture
from gqcnn.model import GraspQualityModel
from gqcnn.process_state import one_blas_thread

log = logging.getLogger(__name__)

#: Smallest standard deviation of each CEM feature (px, px, px, px, m) when standardising.
FEATURE_STD_FLOOR = np.array([1.0, 1.0, 1.0, 1.0, 1e-3])

DEFAULT_SAMPLER = SamplerConfig()


@dataclass(frozen=True)
class PolicyConfig:
    """The CEM policy (defaults: gqcnn's ``CrossEntropyRobustGraspingPolicy`` for Dex-Net 2.0)."""

    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    num_iters: Annotated[int, Range(ge=0, le=1000)] = 3
    num_gmm_samples: Annotated[int, AT_LEAST_ONE] = 50
    elite_frac: Annotated[float, Range(gt=0.0, le=1.0)] = 0.25
    gmm_component_frac: Annotated[float, Range(gt=0.0, le=1.0)] = 0.4
    #: added to the covariance diagonal (standardised units)
    gmm_reg_covar: Annotated[float, POSITIVE] = 0.01
    #: GMM draws per iteration to replace invalid samples
    max_resample_rounds: Annotated[int, NON_NEGATIVE] = 5
    batch: Annotated[int, AT_LEAST_ONE] = 512  # network batch
    #: score each crop as the mean over its mirror images that show the same grasp axis
    #: (1: the crop alone; 2: and its 180 degree turn; 4: and both flips), the symmetries the
    #: training augmentation (``AugmentConfig.rotate_flip``) teaches the network
    symmetric_views: Annotated[int, Range(ge=1, le=4)] = 1

    def __post_init__(self) -> None:
        if self.num_iters < 0 or self.num_gmm_samples < 1 or self.max_resample_rounds < 1:
            raise ValueError("need num_iters >= 0, num_gmm_samples >= 1, max_resample_rounds >= 1")
        if not 0 < self.elite_frac <= 1 or not 0 < self.gmm_component_frac <= 1:
            raise ValueError("elite_frac and gmm_component_frac must be in (0, 1]")
        if self.symmetric_views not in (1, 2, 4):
            raise ValueError(f"symmetric_views must be 1, 2 or 4, got {self.symmetric_views}")


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A planned grasp, or ``found=False`` and the reason.

    row, col : centre pixel; angle : axis angle in the image (rad, (-pi/2, pi/2]); depth : camera z
    of the grasp centre (m); width : jaw distance at that depth (m, <= the opening); width_px :
    the gripper opening in pixels at that depth (the dataset's); q : P(success) from the GQ-CNN;
    p1, p2 : (2,) the jaw endpoints (row, col); X_CG : (4, 4) the grasp pose in the camera frame;
    crop : (32, 32, 1) float32 the network's input crop (metres); num_candidates : seed
    candidates drawn; num_evaluations : network evaluations; iterations : CEM iterations run.
    """

    found: bool
    reason: str
    row: float = math.nan
    col: float = math.nan
    angle: float = math.nan
    depth: float = math.nan
    width: float = math.nan
    width_px: float = math.nan
    q: float = math.nan
    p1: np.ndarray | None = None
    p2: np.ndarray | None = None
    X_CG: np.ndarray | None = None
    crop: np.ndarray | None = None
    num_candidates: int = 0
    num_evaluations: int = 0
    iterations: int = 0

    def to_dict(self) -> dict:
        """A JSON-ready dict (no crop); NaN fields of a failed plan are None."""
        def num(x: float) -> float | None:
            return None if not math.isfinite(x) else float(x)

        out = {"found": self.found, "reason": self.reason}
        for name in ("row", "col", "angle", "depth", "width", "width_px", "q"):
            out[name] = num(getattr(self, name))
        out["p1"] = None if self.p1 is None else [float(v) for v in self.p1]
        out["p2"] = None if self.p2 is None else [float(v) for v in self.p2]
        out["center_C"] = None if self.X_CG is None else [float(v) for v in self.X_CG[:3, 3]]
        out["X_CG"] = None if self.X_CG is None else np.asarray(self.X_CG).tolist()
        out.update(num_candidates=self.num_candidates, num_evaluations=self.num_evaluations,
                   iterations=self.iterations)
        return out

    def to_json(self, indent: int | None = 1) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_dict(cls, d: dict) -> PlanResult:
        """The result of :meth:`to_dict` (as ``gqcnn serve`` answers it; no crop)."""
        def num(x) -> float:
            return math.nan if x is None else float(x)

        def arr(x, shape) -> np.ndarray | None:
            return None if x is None else np.asarray(x, dtype=np.float64).reshape(shape)

        return cls(bool(d["found"]), str(d["reason"]),
                   *(num(d.get(k)) for k in ("row", "col", "angle", "depth", "width",
                                             "width_px", "q")),
                   arr(d.get("p1"), (2,)), arr(d.get("p2"), (2,)), arr(d.get("X_CG"), (4, 4)),
                   None, int(d.get("num_candidates", 0)), int(d.get("num_evaluations", 0)),
                   int(d.get("iterations", 0)))


def cem_features(cands: ImageCandidates) -> np.ndarray:
    """(n, 5) float64 — (p1 row, p1 col, p2 row, p2 col, depth) of candidates, Dex-Net's CEM
    features, the endpoints ordered along the axis direction (cos angle, sin angle)."""
    c, s = np.cos(cands.angle), np.sin(cands.angle)
    forward = (cands.p2[:, 1] - cands.p1[:, 1]) * c + (cands.p2[:, 0] - cands.p1[:, 0]) * s >= 0
    a = np.where(forward[:, None], cands.p1, cands.p2)
    b = np.where(forward[:, None], cands.p2, cands.p1)
    return np.column_stack([a, b, cands.depth])


def candidates_from_features(features: np.ndarray, filled: np.ndarray, intrinsics: Intrinsics,
                             mask: np.ndarray | None = None,
                             cfg: SamplerConfig = DEFAULT_SAMPLER,
                             projection: ProjectionConfig = DEFAULT_PROJECTION,
                             surface: np.ndarray | None = None) -> ImageCandidates:
    """The valid candidates among CEM feature vectors (n, 5) (:func:`cem_features`) in a filled
    depth image (H, W), with an optional mask (H, W) bool.

    Each grasp's depth is clipped into :func:`dexgen.image_sampler.sampling.depth_range` at its
    new centre (the range the seeds were drawn from; ``surface``, the
    :func:`dexgen.image_sampler.clearance.clearance_surface` of ``filled``, made when None);
    it is kept when some depth clears the scene, its endpoints are at least ``min_dist_px``
    apart, its jaw width at that depth fits the gripper's opening and its centre lies inside the
    border margin and the mask. The normals are zero (the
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
    ok = (dist >= cfg.min_dist_px) & (width <= cfg.gripper.max_width) & clear
    near = float(depth.min()) if len(depth) else 1.0  # metric crops: the largest crop's margin
    ok &= valid_centres(row, col, filled.shape, cfg.margin_px(projection, intrinsics.fx, near),
                        mask)
    d = p2[ok] - p1[ok]
    zeros = np.zeros_like(d)
    return ImageCandidates(p1[ok], p2[ok], zeros, zeros.copy(), row[ok], col[ok],
                           wrap_axis_angle(np.arctan2(d[:, 0], d[:, 1])), depth[ok], width[ok])


def symmetric_scores(model: GraspQualityModel, crops: np.ndarray, depths: np.ndarray,
                     views: int = 1, batch: int = 512) -> np.ndarray:
    """Mean P(success) (N,) float32 of crops (N, S, S, 1) at depths (N,) over ``views`` of each
    crop: 1 the crop, 2 with its 180 degree turn, 4 with its left-right and up-down flips too
    (each keeps the grasp axis horizontal and centred)."""
    if views not in (1, 2, 4):
        raise ValueError(f"symmetric_views must be 1, 2 or 4, got {views}")
    flips = [(1, 2)] if views == 2 else [(2,), (1,), (1, 2)] if views == 4 else []
    with torch.inference_mode():
        q = model.predict(crops, depths, batch=batch).astype(np.float64)
        for axes in flips:
            q += model.predict(np.ascontiguousarray(np.flip(crops, axis=axes)), depths,
                               batch=batch)
    return (q / views).astype(np.float32)


def inference_model(model: GraspQualityModel, bf16: bool | None = None) -> GraspQualityModel:
    """The model as the policy runs it; ``bf16`` (default: the model's setting) picks the
    precision. In bf16 the network is a bf16 copy run under the model's bf16 autocast: the same
    arithmetic as autocast alone (which casts the fp32 weights on every call, ~15 ms per call for
    the 18 M weights of 'paper'). In fp32 the model's own network is used."""
    use_bf16 = model.bf16 if bf16 is None else bf16
    if not use_bf16:
        if not model.bf16:
            return model
        return model.with_network(bf16=False)
    net = copy.deepcopy(model.model).eval().to(memory_format=torch.channels_last)
    return model.with_network(net.to(torch.bfloat16), bf16=True)


def _not_found(reason: str, **counts: int) -> PlanResult:
    log.info("no grasp found: %s", reason)
    return PlanResult(False, f"no grasp found: {reason}", **counts)


def _no_candidate_reason(cands: ImageCandidates, cfg: SamplerConfig, masked: bool) -> str:
    where = " near the mask" if masked else ""
    if cands.num_edge_pixels < 2:
        return f"no depth edges{where} (gradient above {cfg.depth_grad_thresh} m/px)"
    if cands.num_pairs == 0:
        return (f"{cands.num_edge_pixels} edge pixels{where} but no antipodal pair under "
                f"mu = {cfg.friction_coef} within the opening")
    return (f"{cands.num_pairs} antipodal pairs, none narrower than the "
            f"{cfg.gripper.max_width} m opening with its centre inside the image margin"
            + (" and the mask" if masked else "")
            + (" and the opened gripper clear of the observed surface" if cfg.clearance else ""))


class CEMPolicy:
    """Dex-Net 2.0's cross-entropy policy: ``plan(depth, intrinsics, rng, mask) -> PlanResult``
    (or ``plan_filled`` on an image already checked and inpainted).

    ``model`` scores the crops, in bf16 or fp32 as ``bf16`` says (default: as the model was
    saved; see :func:`inference_model`); the crops are cut as its network was trained
    (``GraspQualityModel.projection``), whatever ``cfg.projection`` says of their size.
    """

    def __init__(self, model: GraspQualityModel, cfg: PolicyConfig = PolicyConfig(),
                 bf16: bool | None = None) -> None:
        self.cfg = replace(cfg, projection=model.projection(cfg.projection))
        self.model = inference_model(model, bf16)

    def score(self, filled: np.ndarray, cands: ImageCandidates,
              intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
        """(q (n,) float32, crops (n, 32, 32, 1) float32) of candidates in a filled image."""
        ig = cands.image_grasps(intrinsics, self.cfg.sampler.gripper.max_width)
        crops = grasp_crops(filled, ig, self.cfg.projection, intrinsics.fx)
        q = symmetric_scores(self.model, crops, ig.depth.astype(np.float32),
                             self.cfg.symmetric_views, self.cfg.batch)
        return q, crops

    def _resample(self, features: np.ndarray, filled: np.ndarray, intrinsics: Intrinsics,
                  mask: np.ndarray | None, rng: np.random.Generator) -> ImageCandidates:
        """Up to ``num_gmm_samples`` valid candidates from a GMM fit to elite features (m, 5)."""
        cfg = self.cfg
        mean = features.mean(axis=0)
        std = np.maximum(features.std(axis=0), FEATURE_STD_FLOOR)
        x = (features - mean) / std
        if len(x) == 1:  # the fit needs two samples: one elite is a Gaussian of reg_covar
            x = np.repeat(x, 2, axis=0)
        k = min(max(math.ceil(cfg.gmm_component_frac * len(x)), 1), len(x))
        with one_blas_thread():  # tiny matrices: BLAS threads would contend with torch's pool
            try:
                gmm = fit_mixture(x, k, rng, reg_covar=cfg.gmm_reg_covar)
            except ValueError as exc:  # a collapsed component: stop refining
                log.info("GMM fit failed (%s): no resampling", exc)
                return empty_candidates()
        parts: list[ImageCandidates] = []
        count = 0
        for _ in range(cfg.max_resample_rounds):
            samples = sample_mixture(gmm, cfg.num_gmm_samples - count, rng)
            c = candidates_from_features(samples * std + mean, filled, intrinsics, mask,
                                         cfg.sampler, cfg.projection)
            if len(c):
                parts.append(c)
                count += len(c)
            if count >= cfg.num_gmm_samples:
                break
        if not parts:
            return empty_candidates()
        return concat_candidates(parts)

    def plan(self, depth: np.ndarray, intrinsics: Intrinsics,
             rng: np.random.Generator | int | None = 0,
             mask: np.ndarray | None = None) -> PlanResult:
        """Plan a grasp on a depth image.

        Parameters
        ----------
        depth : (H, W) or (H, W, 1) float — metres, holes as 0 or NaN.
        intrinsics : Intrinsics — of this image (its width and height must match).
        rng : numpy.random.Generator or a seed — the same seed gives the same plan.
        mask : (H, W) optional — nonzero on the object to grasp.

        Raises ``ValueError`` on bad inputs; returns ``found=False`` when there is no grasp.
        """
        d, m = check_depth_image(depth, intrinsics, mask)
        filled = inpaint_depth(d, self.cfg.sampler.inpaint_scale)
        return self.plan_filled(filled, intrinsics, rng, m, observed=d > 0)

    def plan_filled(self, filled: np.ndarray, intrinsics: Intrinsics,
                    rng: np.random.Generator | int | None = 0, mask: np.ndarray | None = None,
                    observed: np.ndarray | None = None) -> PlanResult:
        """Plan a grasp on a checked, inpainted depth image (as :meth:`plan` after
        :func:`~dexgen.image_sampler.depth_image.check_depth_image` and
        :func:`~dexgen.image_sampler.depth_image.inpaint_depth`; the inputs are trusted).

        filled : (H, W) float32 — metres, every pixel > 0; intrinsics : of this image;
        rng : a Generator or a seed; mask : (H, W) bool, optional — the object;
        observed : (H, W) bool, optional — the pixels that had a reading (``depth > 0`` before
        inpainting): contacts are only taken there.
        """
        cfg = self.cfg
        if not isinstance(rng, np.random.Generator):
            rng = np.random.default_rng(rng)
        if mask is not None and not mask.any():
            return _not_found("the segmentation mask is empty")
        cands = sample_antipodal_filled(filled, intrinsics, rng, mask, cfg.sampler,
                                        cfg.projection, observed=observed)
        if len(cands) == 0:
            return _not_found(_no_candidate_reason(cands, cfg.sampler, mask is not None))
        num_candidates = len(cands)
        q, crops = self.score(filled, cands, intrinsics)
        evaluations = len(q)
        k = int(np.argmax(q))
        best = (cands.take([k]), float(q[k]), crops[k])
        iterations = 0
        for _ in range(cfg.num_iters):
            n_elite = max(math.ceil(cfg.elite_frac * len(cands)), 1)
            elite = np.argsort(-q, kind="stable")[:n_elite]
            new = self._resample(cem_features(cands)[elite], filled, intrinsics, mask, rng)
            if len(new) == 0:
                log.info("CEM iteration %d: no valid sample, stopping", iterations + 1)
                break
            cands = new
            q, crops = self.score(filled, cands, intrinsics)
            evaluations += len(q)
            iterations += 1
            k = int(np.argmax(q))
            if q[k] > best[1]:
                best = (cands.take([k]), float(q[k]), crops[k])
            log.info("CEM iteration %d: %d samples, best q %.4f", iterations, len(q), best[1])
        g, q_best, crop = best
        row, col, angle, z = float(g.row[0]), float(g.col[0]), float(g.angle[0]), float(g.depth[0])
        return PlanResult(True, "ok", row, col, angle, z, float(g.width[0]),
                          cfg.sampler.gripper.max_width * intrinsics.fx / z, q_best,
                          g.p1[0].copy(), g.p2[0].copy(),
                          grasp_pose(row, col, angle, z, intrinsics), crop.copy(),
                          num_candidates, evaluations, iterations)


def plan_grasp(model: GraspQualityModel, depth: np.ndarray, intrinsics: Intrinsics,
               rng: np.random.Generator | int | None = 0, mask: np.ndarray | None = None,
               cfg: PolicyConfig = PolicyConfig()) -> PlanResult:
    """One-off ``CEMPolicy(model, cfg).plan(depth, intrinsics, rng, mask)``; keep a
    :class:`CEMPolicy` to plan on many images (it copies the network once)."""
    return CEMPolicy(model, cfg).plan(depth, intrinsics, rng, mask)
