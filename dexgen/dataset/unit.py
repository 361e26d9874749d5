"""One work unit of ``dexgen generate``: every datapoint of one object, and the run's config.

:class:`DatasetConfig` is a generation run; :func:`generate_unit` makes all datapoints of one
object from its own random streams (:func:`unit_seed`): grasps and robust labels once in the
object frame; per kept stable pose the table-parallel and collision filters; per view a state, a
rendered depth image (seen through ``view_noise``), the visible grasps and their crops, and the
image sampler's own candidates when ``on_policy`` asks for them. :mod:`dexgen.dataset.pipeline` runs
the units, resumes and assembles them.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np

from dexgen.common.config import AT_LEAST_ONE, NON_NEGATIVE, Range, from_dict
from dexgen.dataset.on_policy import OnPolicyConfig, mesh_sampled_extras, view_datapoints
from dexgen.dataset.scene_config import SceneDatasetConfig
from dexgen.dataset.shards import FIELDS, MANIFEST, datapoint_rows
from dexgen.grasps.labels import LabelConfig
from dexgen.grasps.project import ProjectionConfig, grasp_crops, project_grasps
from dexgen.meshes.intake import MeshEntry
from dexgen.scene.noise import ImageNoiseConfig
from dexgen.scene.state import StateConfig

STAGES = ("states", "grasps_labels", "collisions", "rendering", "crops", "on_policy", "writing")

@dataclass(frozen=True)
class DatasetConfig:
    """A dataset generation run."""

    meshes_dir: str = "data/meshes/train"
    seed: Annotated[int, NON_NEGATIVE] = 0
    views_per_pose: Annotated[int, AT_LEAST_ONE] = 5
    max_stable_poses: Annotated[int, AT_LEAST_ONE] = 10
    max_objects: Annotated[int | None, AT_LEAST_ONE] = None
    shard_size: Annotated[int, Range(ge=1, le=10_000_000)] = 10000
    validation_fraction: Annotated[float, Range(gt=0.0, lt=1.0)] = 0.2
    #: The noise the mesh-sampled crops are cut through (none: clean renders; sensor: the
    #: structured-light model, inpainted as the planner sees it; dexnet: Dex-Net's augmentation).
    view_noise: ImageNoiseConfig = field(default_factory=lambda: ImageNoiseConfig(kind="none"))
    store_views: bool = False
    state: StateConfig = field(default_factory=StateConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    #: Datapoints on the image sampler's grasps per view (:mod:`dexgen.dataset.on_policy`); off by
    #: default.
    on_policy: OnPolicyConfig = field(default_factory=OnPolicyConfig)
    #: Heaps instead of single objects (:mod:`dexgen.dataset.scenes`); None: single objects.
    scene: SceneDatasetConfig | None = None

    def __post_init__(self) -> None:
        if self.scene is not None and self.on_policy.per_view:
            raise ValueError("scene: a clutter dataset's rows are the image sampler's already; "
                             "on_policy.per_view must be 0 with a scene block")

    def fields(self) -> dict[str, tuple[tuple[int, ...], str]]:
        """The shard fields of this dataset: :data:`dexgen.dataset.shards.FIELDS`, and the grasp
        source (and the physical labels with ``on_policy.physics``) when it has on-policy rows,
        or the scene's fields for a clutter dataset."""
        extra = self.scene.fields() if self.scene is not None else self.on_policy.fields()
        return {**FIELDS, **extra}


def dataset_config(manifest: dict, source: str = MANIFEST) -> DatasetConfig:
    """The resolved config a dataset was made with, as recorded in its manifest (datasets made
    before ``view_noise`` record ``noisy_images``: true is Dex-Net's noise)."""
    config = dict(manifest.get("config") or {})
    if "noisy_images" in config and "view_noise" not in config:
        config["view_noise"] = {"kind": "dexnet" if config.pop("noisy_images") else "none"}
    return from_dict(DatasetConfig, config, f"{source}: config")


@dataclass
class Unit:
    """All datapoints of one object: ``fields`` the arrays of :data:`dexgen.dataset.shards.FIELDS`
    (image labels local, ``pose * views_per_pose + view``, until assembly), ``views`` the columns
    of its rendered views, ``timings`` seconds per stage, ``grasps`` the grasps sampled."""

    fields: dict[str, np.ndarray]
    views: dict[str, np.ndarray]
    timings: dict[str, float]
    grasps: int

    def __len__(self) -> int:
        return len(self.fields["hand_poses"])


def unit_seed(seed: int, object_id: str, *more: int) -> np.random.SeedSequence:
    """The random stream of a work unit (and its sub-streams)."""
    return np.random.SeedSequence([seed, zlib.crc32(object_id.encode("utf-8")), *more])


def unit_labels(mesh_dir: str, entry: MeshEntry, cfg: DatasetConfig,
                timings: dict[str, float] | None = None):
    """(the :class:`GraspObject`, its :class:`ObjectLabels`) of one object exactly as its work
    unit makes them: grasps and labels from the unit's own stream ``unit_seed(seed, id, 0)``
    on its first ``max_stable_poses`` stable poses (the dataset, its physics audit and any
    relabelling of that audit share this)."""
    from dexgen.grasps.labels import label_object
    from dexgen.grasps.objects import GraspObject

    obj = GraspObject.load(mesh_dir, entry, verify=True)
    n_poses = min(len(entry.stable_poses), cfg.max_stable_poses)
    labels = label_object(obj, entry.stable_poses[:n_poses],
                          np.random.default_rng(unit_seed(cfg.seed, entry.id, 0)), cfg.labels,
                          timings)
    return obj, labels


def physics_scene(mesh_dir: str, entry: MeshEntry, obj, cfg: DatasetConfig):
    """The MuJoCo scene of a unit's object (a loaded :class:`GraspObject`) for the on-policy
    rows' physical labels, with the labels' gripper and ``cfg.on_policy.physics``."""
    from dexgen.physics.trials import mesh_folder_scene

    return mesh_folder_scene(mesh_dir, obj.mesh, entry.sha256, cfg.labels.gripper,
                             cfg.on_policy.physics)


def render_view(obj, entry: MeshEntry, object_index: int, k: int, v: int, cfg: DatasetConfig,
                timings: dict[str, float] | None = None):
    """View ``v`` of stable pose ``k`` of a unit's object (a loaded :class:`GraspObject`) from
    the view's own stream: (its :class:`dexgen.scene.state.State`, the image (H, W) its mesh-sampled
    crops are cut from (the render through ``view_noise``, holes filled), the clean render (H, W)
    and the object's mask (H, W)); ``timings`` gains the seconds of "states" and "rendering"."""
    from dexgen.image_sampler.depth_image import inpaint_depth
    from dexgen.scene.state import sample_view

    t0 = time.perf_counter()
    vrng = np.random.default_rng(unit_seed(cfg.seed, entry.id, 1, k, v))
    state = sample_view(vrng, entry, object_index, k, cfg.state)
    t1 = time.perf_counter()
    clean, mask = obj.render(state.X_WO, state.X_WC, state.intrinsics)
    depth = clean
    if cfg.view_noise.kind != "none":
        # Holes (the sensor's) are filled as the planner fills them; a render has none.
        depth = inpaint_depth(cfg.view_noise.apply(clean, state.intrinsics, vrng))
    if timings is not None:
        timings["states"] += t1 - t0
        timings["rendering"] += time.perf_counter() - t1
    return state, depth, clean, mask


def on_policy_stream(cfg: DatasetConfig, entry: MeshEntry, k: int,
                     v: int) -> np.random.Generator:
    """The random stream of the on-policy rows of view ``v`` of pose ``k``."""
    return np.random.default_rng(unit_seed(cfg.seed, entry.id, 2, k, v))


def redrawn_frictions(cfg: DatasetConfig, entry: MeshEntry, k: int, v: int) -> tuple[float, ...]:
    """The ``on_policy.physics_draws - 1`` frictions (from the state sampler's distribution)
    that view ``v`` of pose ``k`` executes its image-sampled rows at again, from the view's own
    stream (so the other fields do not depend on the number of draws)."""
    from dexgen.scene.state import sample_friction

    draws = cfg.on_policy.physics_draws
    if draws == 1:
        return ()
    frng = np.random.default_rng(unit_seed(cfg.seed, entry.id, 3, k, v))
    return tuple(sample_friction(frng, cfg.state) for _ in range(draws - 1))


def generate_unit(mesh_dir: str, entry: MeshEntry, object_index: int,
                  cfg: DatasetConfig) -> Unit:
    """All datapoints of one object (Dex-Net field names), from its own random streams."""
    timings = dict.fromkeys(STAGES, 0.0)
    lc = cfg.labels
    obj, labels = unit_labels(mesh_dir, entry, cfg, timings)
    n_poses = labels.table_parallel.shape[0]
    grasps, robust = labels.grasps, labels.robust
    fields = cfg.fields()
    scene = physics_scene(mesh_dir, entry, obj, cfg) if cfg.on_policy.physics else None
    records: dict[str, list] = {k: [] for k in fields}
    views = {k: [] for k in ("image_labels", "pose_labels", "X_WO", "X_WC", "mu", "camera_intrs")}
    if cfg.store_views:
        views.update(depth=[], mask=[])
    for k in range(n_poses):
        free = labels.collision_free[k]
        sel = np.flatnonzero(labels.table_parallel[k])
        for v in range(cfg.views_per_pose):
            state, depth, clean, mask = render_view(obj, entry, object_index, k, v, cfg, timings)
            intr = state.intrinsics
            t2 = time.perf_counter()
            image = k * cfg.views_per_pose + v
            intrs = [intr.fx, intr.fy, intr.cx, intr.cy]
            for key, value in (("image_labels", image), ("pose_labels", k), ("X_WO", state.X_WO),
                               ("X_WC", state.X_WC), ("mu", state.mu), ("camera_intrs", intrs)):
                views[key].append(value)
            if cfg.store_views:
                views["depth"].append(depth)
                views["mask"].append(mask)
            ig = project_grasps(grasps.centers[sel], grasps.axes[sel], state.X_WO, state.X_WC,
                                intr, lc.gripper.max_width, mask, cfg.projection)
            gi = sel[ig.index]
            n = len(gi)
            if n:
                rows = datapoint_rows(
                    grasp_crops(depth, ig, cfg.projection, intr.fx), ig, intr, state.X_WC,
                    object_index, k, image, robust_ferrari_canny=robust.robust_epsilon[gi],
                    robust_ferrari_canny_std=robust.robust_epsilon_std[gi],
                    ferrari_canny=robust.epsilon[gi], force_closure=robust.force_closure[gi],
                    collision_free=free[gi])
                rows.update(mesh_sampled_extras(n, cfg.on_policy))
                for key, value in rows.items():
                    records[key].append(value)
            t3 = time.perf_counter()
            timings["crops"] += t3 - t2
            if cfg.on_policy.per_view and v < cfg.on_policy.views_per_pose:
                orng = on_policy_stream(cfg, entry, k, v)
                rows = view_datapoints(obj, state, clean, mask, k, image, orng, cfg.on_policy,
                                       lc, cfg.projection, scene,
                                       redrawn_frictions(cfg, entry, k, v))
                for key, value in rows.items():
                    records[key].append(value)
                timings["on_policy"] += time.perf_counter() - t3
    out = {}
    size = cfg.projection.out_size
    for name, (shape, dtype) in fields.items():
        shape = (size, size, 1) if name == "depth_ims_tf_table" else shape
        parts = records[name]
        out[name] = (np.concatenate(parts).astype(dtype) if parts
                     else np.zeros((0, *shape), dtype=dtype))
    return Unit(out, {k: np.asarray(v) for k, v in views.items()}, timings, len(grasps))


def object_split(ids: list[str], seed: int, validation_fraction: float) -> dict[str, list[str]]:
    """Object-wise train/validation split, by a seeded permutation of the sorted ids."""
    ordered = sorted(ids)
    perm = np.random.default_rng(np.random.SeedSequence([seed, 0x5B117])).permutation(len(ids))
    n_val = int(round(validation_fraction * len(ids)))
    val = sorted(ordered[i] for i in perm[:n_val])
    return {"train": sorted(set(ordered) - set(val)), "validation": val}
