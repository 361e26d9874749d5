"""Datapoints on the grasps the planner proposes ("on-policy" data).

The mesh-sampled datapoints of :mod:`dexgen.dataset.pipeline` are grasps found on the mesh, seen at
their
true contact depth in a clean image. The planner asks the network about other grasps: the image
sampler's antipodal pairs (:mod:`dexgen.image_sampler`) on a noisy view, at depths drawn over a
few centimetres. For each rendered view, :func:`view_datapoints` runs that sampler on the view as
the planner would see it (the sensor model by default), labels every candidate on the true mesh
with the evaluation's ground truth (:func:`dexgen.grasps.labels.grasp_outcomes`: the jaws closed on
the
mesh, robust epsilon at the state's friction, the approach along the camera's z) and cuts its
crop from the same inpainted image, in the dataset's fields (``grasp_source`` = 1; the
mesh-sampled rows have 0). ``per_view`` sets how many candidates a view draws (about 70 % of
them fit and become rows, beside ~10 mesh-sampled rows per view by default) on the first
``views_per_pose`` views of each stable pose; ``per_view`` 0 turns them off. Cost: ~10 ms per row
on one core (robust epsilon, the approach sweep, the sampler's clearance), ~20 ms per view for
the sensor model over the whole 640 x 480 image (``noise_window``: over the object's window
only, the rest of the view clean; a fifth less on-policy time).

Physical labels (``physics``, off by default; extra [physics]): each image-sampled row is also
executed in MuJoCo in its own state (:meth:`dexgen.physics.trials.PhysicsScene.trial`: the object
settled in its pose at the view's friction, the grasp approached along its z, closed, lifted and
shaken) and its strict outcome stored in ``physics_success`` (1 held with nothing touched on
the way in, 0 not; :data:`NOT_EXECUTED` where the pose does not stand in MuJoCo, and on the
mesh-sampled rows), with the pose's settling rotation in ``physics_settle_deg``. ~0.12 CPU-s a
row (CoACD decompositions cached next to the meshes, by mesh hash): a recipe of its own
(configs/physics_labels.yaml), not ``make dataset``. With ``physics_draws`` d > 1 each row is
executed d times, first at the view's friction (``physics_success``, as with one draw), then
at d - 1 frictions drawn again from the state sampler's distribution (the friction is what the
image does not show), and ``physics_held_fraction`` stores the share of the executed draws
that held (NaN where none ran): a soft physical label at d times the cost.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Annotated, ClassVar

import numpy as np

from dexgen.common.config import NON_NEGATIVE, Range
from dexgen.dataset.shards import datapoint_rows
from dexgen.grasps.labels import LabelConfig, grasp_outcomes
from dexgen.grasps.objects import GraspObject
from dexgen.grasps.project import ProjectionConfig, crop_margin_px, grasp_crops
from dexgen.hardware.camera import Intrinsics
from dexgen.image_sampler.depth_image import check_depth_image, inpaint_depth
from dexgen.image_sampler.sampling import SamplerConfig, sample_antipodal_filled
from dexgen.physics.model import PhysicsConfig
from dexgen.scene.noise import ImageNoiseConfig
from dexgen.scene.state import State

#: The field that tells the kinds of rows apart (only in datasets with on-policy rows): grasps
#: sampled on the mesh, in the image, or on a fused volume's surface (clutter datasets with a
#: volume; those rows have no image crop).
SOURCE_FIELD = "grasp_source"
MESH_SAMPLED, IMAGE_SAMPLED, VOLUME_SAMPLED = 0, 1, 2
#: The physical labels' fields (only in datasets made with ``on_policy.physics``).
PHYSICS_SUCCESS = "physics_success"
PHYSICS_FIELDS: dict[str, tuple[tuple[int, ...], str]] = {
    PHYSICS_SUCCESS: ((), "uint8"), "physics_settle_deg": ((), "float32")}
#: The share of a row's executions that held (only with ``on_policy.physics_draws`` > 1).
PHYSICS_FRACTION = "physics_held_fraction"
#: ``physics_success`` of a row no trial was run for.
NOT_EXECUTED = 255


@dataclass(frozen=True)
class OnPolicyConfig:
    """Image-sampled datapoints per view (see the module docstring)."""

    #: Candidates drawn and labelled per view (the sampler's num_samples); 0: none.
    per_view: Annotated[int, Range(ge=0, le=100_000)] = 0
    #: On the first this many views of each stable pose (each row costs ~10 ms on one core).
    views_per_pose: Annotated[int, NON_NEGATIVE] = 1
    #: The image noise the sampler sees (the sensor model by default).
    noise: ImageNoiseConfig = field(default_factory=ImageNoiseConfig)
    #: The image sampler; its gripper is always the labels' gripper.
    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    #: The noise only over the object's window (:func:`noised_view`: its mask's bounding box
    #: and the half diagonal of a crop around it), the clean render elsewhere: the same crops
    #: and candidates in distribution at a fraction of the sensor model's cost.
    noise_window: bool = False
    #: Execute every image-sampled row in MuJoCo with these settings and store its outcome
    #: (the module docstring); None (the default): no physical labels.
    physics: PhysicsConfig | None = None
    #: Executions of each image-sampled row with ``physics``: the first at the view's friction,
    #: the others at frictions drawn again (``physics_held_fraction``; module docstring).
    physics_draws: Annotated[int, Range(ge=1, le=100)] = 1

    #: Removed options, at the value at which they did nothing (:mod:`dexgen.common.config`):
    #: these rows' robust samples are the labels' own (``labels.robust.num_samples``).
    RETIRED: ClassVar[dict[str, object]] = {"robust_samples": 0}

    def fields(self) -> dict[str, tuple[tuple[int, ...], str]]:
        """The shard fields these rows add to :data:`dexgen.dataset.shards.FIELDS`."""
        if not self.per_view:
            return {}
        soft = {PHYSICS_FRACTION: ((), "float32")} if self.physics_draws > 1 else {}
        return {SOURCE_FIELD: ((), "uint8"), **(PHYSICS_FIELDS if self.physics else {}), **soft}

    def __post_init__(self) -> None:
        if self.per_view < 0 or self.views_per_pose < 0:
            raise ValueError(f"per_view and views_per_pose must be >= 0, got {self.per_view}, "
                             f"{self.views_per_pose}")
        if self.physics is not None and not (self.per_view and self.views_per_pose):
            raise ValueError("physics labels the image-sampled rows: it needs per_view and "
                             "views_per_pose > 0")
        if self.physics_draws > 1 and self.physics is None:
            raise ValueError(f"physics_draws {self.physics_draws} executes the rows in MuJoCo: "
                             "it needs on_policy.physics")


#: The manifest's counts of physical labels (per object, and in total under "physics").
PHYSICS_COUNTS = ("physics_executed", "physics_held")


def physics_counts(fields: dict[str, np.ndarray]) -> dict[str, int]:
    """The rows of ``fields`` (a unit's arrays) executed in MuJoCo and those held; {} for a
    dataset without physical labels."""
    if PHYSICS_SUCCESS not in fields:
        return {}
    ps = fields[PHYSICS_SUCCESS]
    return dict(zip(PHYSICS_COUNTS, (int(np.sum(ps != NOT_EXECUTED)), int(np.sum(ps == 1)))))


def mesh_sampled_extras(n: int, cfg: OnPolicyConfig) -> dict[str, np.ndarray]:
    """The fields of :meth:`OnPolicyConfig.fields` for n mesh-sampled rows (no trial run)."""
    out = {SOURCE_FIELD: np.full(n, MESH_SAMPLED)} if cfg.per_view else {}
    if cfg.per_view and cfg.physics:
        out[PHYSICS_SUCCESS] = np.full(n, NOT_EXECUTED)
        out["physics_settle_deg"] = np.full(n, np.nan)
        if cfg.physics_draws > 1:
            out[PHYSICS_FRACTION] = np.full(n, np.nan)
    return out


def physical_labels(scene, X_WO: np.ndarray, X_WG: np.ndarray, mu: float,
                    extra_mu: tuple[float, ...] = ()) -> dict[str, np.ndarray]:
    """The physical-label fields of grasps X_WG (n, 4, 4; x_G closing, z_G approach) on the
    object of ``scene`` (a :class:`dexgen.physics.trials.PhysicsScene`) released at X_WO (4, 4) with
    friction ``mu``: ``physics_success`` (n,) (:data:`NOT_EXECUTED` each when the pose turns
    more than the scene's ``unstable_deg`` while settling) and ``physics_settle_deg`` (n,);
    with frictions ``extra_mu`` (d - 1,), each grasp is executed again at each of them and
    :data:`PHYSICS_FRACTION` (n,) is the share of the executed draws that held (a draw whose
    pose does not stand is left out; NaN when the first did not stand)."""
    n = len(X_WG)
    X_OW = np.linalg.inv(np.asarray(X_WO, dtype=np.float64))
    X_OG = [X_OW @ X for X in X_WG]
    held, settle_deg = scene.strict_outcomes(X_WO, X_OG, mu)
    success = np.full(n, NOT_EXECUTED, dtype=np.uint8) if held is None else held.astype(np.uint8)
    out = {PHYSICS_SUCCESS: success, "physics_settle_deg": np.full(n, settle_deg)}
    if len(extra_mu):
        runs = [] if held is None else [held] + [
            r for r in (scene.strict_outcomes(X_WO, X_OG, float(m))[0] for m in extra_mu)
            if r is not None]
        out[PHYSICS_FRACTION] = np.mean(runs, axis=0) if runs else np.full(n, np.nan)
    return out


def noised_view(depth: np.ndarray, mask: np.ndarray, intrinsics: Intrinsics,
                rng: np.random.Generator, cfg: OnPolicyConfig,
                projection: ProjectionConfig) -> np.ndarray:
    """The clean render depth (H, W) m with object mask (H, W) bool as the sampler sees it:
    through ``cfg.noise`` everywhere, or with ``cfg.noise_window`` only inside the rectangle
    of :func:`object_window`, which holds every crop a candidate can have (its centre lies on
    the mask; 2 px of slack cover a metric crop widened by the noise), the clean render
    outside."""
    window = object_window(depth, mask, intrinsics, projection) if cfg.noise_window else None
    if window is None:
        return cfg.noise.apply(depth, intrinsics, rng)
    r0, r1, c0, c1 = window
    sub = dataclasses.replace(intrinsics, cx=intrinsics.cx - c0, cy=intrinsics.cy - r0,
                              width=c1 - c0, height=r1 - r0)
    image = np.array(depth, dtype=np.float32)
    image[r0:r1, c0:c1] = cfg.noise.apply(image[r0:r1, c0:c1], sub, rng)
    return image


def sampler_view(depth: np.ndarray, mask: np.ndarray, intrinsics: Intrinsics,
                 rng: np.random.Generator, cfg: OnPolicyConfig, projection: ProjectionConfig
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(the observed depth (H, W) m, 0 where missing; the checked mask (H, W); the inpainted
    image the candidates are found and cropped in) of a clean render ``depth`` through
    :func:`noised_view`: what the image sampler sees of one view."""
    d, m = check_depth_image(noised_view(depth, mask, intrinsics, rng, cfg, projection),
                             intrinsics, mask)
    return d, m, inpaint_depth(d, cfg.sampler.inpaint_scale)


def object_window(depth: np.ndarray, mask: np.ndarray, intrinsics: Intrinsics,
                  projection: ProjectionConfig) -> tuple[int, int, int, int] | None:
    """(row0, row1, col0, col1), half-open: the bounding box of ``mask`` (H, W) grown by the
    half diagonal of a crop (:func:`dexgen.grasps.project.crop_margin_px`; metric crops at the
    object's nearest depth in ``depth`` (H, W) m) and 2 px, clipped to the image; None for an
    empty mask."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return None
    near = float(depth[mask].min())
    margin = int(np.ceil(crop_margin_px(projection, intrinsics.fx, max(near, 1e-3)))) + 2
    H, W = mask.shape
    return (max(int(rows[0]) - margin, 0), min(int(rows[-1]) + 1 + margin, H),
            max(int(cols[0]) - margin, 0), min(int(cols[-1]) + 1 + margin, W))


def view_datapoints(obj: GraspObject, state: State, depth: np.ndarray, mask: np.ndarray,
                    pose_label: int, image_label: int, rng: np.random.Generator,
                    cfg: OnPolicyConfig, labels: LabelConfig,
                    projection: ProjectionConfig, scene=None,
                    extra_mu: tuple[float, ...] = ()) -> dict[str, np.ndarray]:
    """The image-sampled datapoints of one clean rendered view (depth (H, W), mask (H, W)) of
    ``obj`` in ``state``: a dict of the dataset's fields (n rows each; n may be 0); with
    ``cfg.physics``, ``scene`` is the object's :class:`dexgen.physics.trials.PhysicsScene` and
    ``extra_mu`` the ``physics_draws - 1`` frictions of the further executions."""
    intr = state.intrinsics
    sampler = dataclasses.replace(cfg.sampler, num_samples=max(cfg.per_view, 1),
                                  gripper=labels.gripper)
    d, m, filled = sampler_view(depth, mask, intr, rng, cfg, projection)
    cands = sample_antipodal_filled(filled, intr, rng, m, sampler, projection, observed=d > 0)
    n = len(cands)
    if n == 0:
        return {}
    X_CG = cands.poses(intr)
    X_WG = state.X_WC[None] @ X_CG
    truth = grasp_outcomes(obj, state.X_WO, state.mu, X_WG, rng, labels)
    ig = cands.image_grasps(intr, labels.gripper.max_width)
    rows = datapoint_rows(grasp_crops(filled, ig, projection, intr.fx), ig, intr, state.X_WC,
                          state.object_index, pose_label, image_label,
                          robust_ferrari_canny=truth.robust_epsilon,
                          robust_ferrari_canny_std=truth.robust.robust_epsilon_std,
                          ferrari_canny=truth.robust.epsilon,
                          force_closure=truth.robust.force_closure,
                          collision_free=truth.collision_free)
    rows[SOURCE_FIELD] = np.full(n, IMAGE_SAMPLED)
    if cfg.physics:
        if scene is None:
            raise ValueError("on_policy.physics is set but no physics scene was given")
        if len(extra_mu) != cfg.physics_draws - 1:
            raise ValueError(f"physics_draws {cfg.physics_draws} needs {cfg.physics_draws - 1} "
                             f"further frictions, got {len(extra_mu)}")
        rows.update(physical_labels(scene, state.X_WO, X_WG, state.mu, extra_mu))
    return rows
