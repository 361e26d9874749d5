"""The scene block of a dataset config: a clutter dataset's heaps (:mod:`dexgen.dataset.scenes`
makes them)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

from dexgen.common.config import AT_LEAST_ONE, Range
from dexgen.dataset.on_policy import PHYSICS_FIELDS, SOURCE_FIELD
from dexgen.image_sampler.sampling import SamplerConfig
from dexgen.physics.model import PhysicsConfig
from dexgen.scene.heap import HeapConfig
from dexgen.scene.noise import ImageNoiseConfig

#: The fields every clutter dataset adds to the shards' usual ones.
SCENE_FIELDS: dict[str, tuple[tuple[int, ...], str]] = {
    SOURCE_FIELD: ((), "uint8"), "scene_labels": ((), "uint32"), "scene_objects": ((), "uint8")}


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

    def fields(self) -> dict[str, tuple[tuple[int, ...], str]]:
        """The fields these rows add to :data:`dexgen.dataset.shards.FIELDS`."""
        return {**SCENE_FIELDS, **(PHYSICS_FIELDS if self.physics else {})}
