"""Grasp labels of one object: antipodal grasps, robust epsilon, collisions per stable pose.

The costly, camera-independent work is done once per object: the grasps and their robust
epsilon live in the object frame; the table-parallel and collision filters are per stable pose.
Robust epsilon uses the mean state friction (0.5) perturbed by sigma = 0.1, the same spread as the
state sampler's friction, so one label per grasp serves every state.
A datapoint is positive when robust epsilon > ``threshold`` (Dex-Net's delta = 0.002) and the
grasp is collision-free in its stable pose.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import trimesh

from .antipodal import AntipodalConfig, Grasps, sample_antipodal
from .collision import CollisionConfig, collision_free
from .gripper import GripperCollider, GripperConfig
from .raycast import MeshRayCaster
from .robust import RobustConfig, RobustLabels, robust_epsilon

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LabelConfig:
    """Everything that makes a grasp label."""

    gripper: GripperConfig = field(default_factory=GripperConfig)
    antipodal: AntipodalConfig = field(default_factory=AntipodalConfig)
    robust: RobustConfig = field(default_factory=RobustConfig)
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    friction: float = 0.5
    threshold: float = 0.002


@dataclass(frozen=True)
class ObjectLabels:
    """Grasps of one object and their labels; per-pose arrays are (P, G)."""

    grasps: Grasps
    robust: RobustLabels
    table_parallel: np.ndarray
    collision_free: np.ndarray

    def positive(self, threshold: float) -> np.ndarray:
        """(P, G) bool: robust epsilon > threshold and collision-free in the pose."""
        return (self.robust.robust_epsilon[None, :] > threshold) & self.collision_free

    def positive_rate(self, threshold: float) -> float:
        """Positives among the table-parallel (pose, grasp) pairs: the datapoints."""
        n = int(self.table_parallel.sum())
        return float(self.positive(threshold).sum() / n) if n else float("nan")


def label_object(mesh: trimesh.Trimesh, stable_poses: np.ndarray, rng: np.random.Generator,
                 cfg: LabelConfig | None = None, caster: MeshRayCaster | None = None,
                 timings: dict[str, float] | None = None) -> ObjectLabels:
    """Sample grasps on ``mesh`` (object frame) and label them for every stable pose (P, 4, 4).

    ``timings``, when given, accumulates the seconds of ``grasps_labels`` and ``collisions``.
    """
    cfg = cfg or LabelConfig()
    t0 = time.perf_counter()
    caster = caster or MeshRayCaster(mesh)
    grasps = sample_antipodal(mesh, rng, cfg.gripper.max_width, cfg.antipodal, caster)
    labels = robust_epsilon(caster, grasps.centers, grasps.axes, cfg.friction,
                            cfg.gripper.max_width, rng, cfg.robust)
    t1 = time.perf_counter()
    poses = np.asarray(stable_poses, dtype=np.float64).reshape(-1, 4, 4)
    parallel = np.zeros((len(poses), len(grasps)), dtype=bool)
    free = np.zeros_like(parallel)
    for k, X_WO in enumerate(poses):
        collider = GripperCollider(cfg.gripper, mesh, X_WO)
        parallel[k], free[k] = collision_free(mesh, X_WO, grasps.centers, grasps.axes,
                                              cfg.gripper, cfg.collision, collider)
    if timings is not None:
        timings["grasps_labels"] = timings.get("grasps_labels", 0.0) + t1 - t0
        timings["collisions"] = timings.get("collisions", 0.0) + time.perf_counter() - t1
    if len(grasps) == 0:
        log.info("object has no antipodal grasp: no labels")
    return ObjectLabels(grasps, labels, parallel, free)
