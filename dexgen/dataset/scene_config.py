"""The scene block of a dataset config: a clutter dataset's heaps (:mod:`dexgen.dataset.scenes`
makes them)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

from dexgen.common.config import AT_LEAST_ONE, NON_NEGATIVE, Range
from dexgen.dataset.on_policy import PHYSICS_FIELDS, SOURCE_FIELD
from dexgen.grasps.volume_sampling import VolumeSamplerConfig
from dexgen.image_sampler.sampling import SamplerConfig
from dexgen.physics.model import PhysicsConfig
from dexgen.scene.heap import HeapConfig
from dexgen.scene.noise import ImageNoiseConfig
from dexgen.scene.tsdf import TSDFConfig

#: The fields every clutter dataset adds to the shards' usual ones.
SCENE_FIELDS: dict[str, tuple[tuple[int, ...], str]] = {
    SOURCE_FIELD: ((), "uint8"), "scene_labels": ((), "uint32"), "scene_objects": ((), "uint8")}
#: The fields a clutter dataset with a volume adds: every row's grasp pose in the world frame
#: (position, then the quaternion w, x, y, z) and, with physics, the jaws' opening once closed.
VOLUME_FIELDS: dict[str, tuple[tuple[int, ...], str]] = {"grasp_pose_W": ((7,), "float32")}
VOLUME_PHYSICS_FIELDS: dict[str, tuple[tuple[int, ...], str]] = {
    "physics_width": ((), "float32")}


@dataclass(frozen=True)
class VolumeDataConfig:
    """A clutter dataset's volumes: each view fused alone into the workspace's TSDF (stored in
    views.h5 as ``tsdf``, NaN where unseen), and ``grasps`` grasps a scene drawn on the surface
    of all its views fused together (:func:`dexgen.grasps.volume_sampling.sample_volume_grasps`),
    each executed in the heap (rows of grasp_source 2, without an image crop)."""

    tsdf: TSDFConfig = field(default_factory=TSDFConfig)
    grasps: Annotated[int, NON_NEGATIVE] = 0
    sampler: VolumeSamplerConfig = field(default_factory=VolumeSamplerConfig)


@dataclass(frozen=True)
class SceneDatasetConfig:
    """The scene block of a dataset config: heaps instead of single objects."""

    scenes: Annotated[int, Range(ge=1, le=10_000_000)] = 100
    views_per_scene: Annotated[int, AT_LEAST_ONE] = 2
    #: The image sampler's candidates per view (about 70 % become rows).
    candidates: Annotated[int, Range(ge=1, le=100_000)] = 100
    heap: HeapConfig = field(default_factory=HeapConfig)
    #: The image noise the sampler and the crops see (the sensor model by default).
    noise: ImageNoiseConfig = field(default_factory=ImageNoiseConfig)
    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    #: Execute every row in the heap in MuJoCo with these settings (None: analytic labels only).
    physics: PhysicsConfig | None = None
    #: Fuse each view into a TSDF volume and add grasps drawn on it (None: no volumes).
    volume: VolumeDataConfig | None = None

    def __post_init__(self) -> None:
        if self.volume is not None and self.volume.grasps and self.physics is None:
            raise ValueError("scene.volume.grasps are labelled by their trial in the heap: "
                             "they need scene.physics")

    def fields(self) -> dict[str, tuple[tuple[int, ...], str]]:
        """The fields these rows add to :data:`dexgen.dataset.shards.FIELDS`."""
        out = {**SCENE_FIELDS, **(PHYSICS_FIELDS if self.physics else {})}
        if self.volume is not None:
            out.update(VOLUME_FIELDS)
            if self.physics:
                out.update(VOLUME_PHYSICS_FIELDS)
        return out
