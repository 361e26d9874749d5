"""Analytic outcomes of grasps on a heap: the object the jaws close on, its robust epsilon, and
the gripper's clearance of every object of the heap and the table along the approach.

A grasp X_WG (x_G the closing axis, z_G the approach, at the grasp centre) closes on an object
when both jaws, moving in from the full opening along x_G, first meet faces of that one object;
jaws that meet two objects, or nothing, close on none (no success). The robust epsilon is that
object's, in its own frame (:func:`dexgen.grasps.robust.robust_epsilon`); the approach is checked
with python-fcl against the whole heap (one BVH of every object in the world frame) and the
table, as :func:`dexgen.grasps.collision.approach_clear` does for one object.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import trimesh

from dexgen.common.transforms import invert, rotate_vectors, transform_points
from dexgen.grasps.collision import approach_clear
from dexgen.grasps.labels import LabelConfig, is_positive
from dexgen.grasps.objects import GraspObject
from dexgen.grasps.robust import robust_epsilon
from dexgen.hardware.gripper import GripperCollider
from dexgen.scene.heap import heap_mesh
from dexgen.scene.raycast import MeshRayCaster


@dataclass(frozen=True)
class HeapGraspOutcomes:
    """Per grasp (n,): the heap index of the object the jaws close on (-1: none), its robust
    epsilon with its standard deviation, the unperturbed epsilon and force closure (0 where
    none), whether the approach is clear of the heap and the table, and
    :func:`dexgen.grasps.labels.is_positive` of the two."""

    target: np.ndarray
    robust_epsilon: np.ndarray
    collision_free: np.ndarray
    success: np.ndarray
    robust_epsilon_std: np.ndarray
    epsilon: np.ndarray
    force_closure: np.ndarray


class HeapObjects:
    """The objects of a settled heap (meshes in their frames, poses X_WO (N, 4, 4)) for
    labelling: the heap as one world-frame ray caster, and, when outcomes are asked for, each
    object as a :class:`GraspObject` and one gripper collider (each built once)."""

    def __init__(self, meshes: list[trimesh.Trimesh], X_WO: np.ndarray,
                 cfg: LabelConfig | None = None) -> None:
        self.cfg = cfg or LabelConfig()
        self.X_WO = np.asarray(X_WO, dtype=np.float64).reshape(-1, 4, 4)
        self.meshes = list(meshes)
        self.world, self.owner = heap_mesh(self.meshes, self.X_WO)
        self.caster = MeshRayCaster(self.world)

    @functools.cached_property
    def objects(self) -> list[GraspObject]:
        """Each object in its own frame (built on the first labelling: targets need none)."""
        return [GraspObject(m) for m in self.meshes]

    @functools.cached_property
    def collider(self) -> GripperCollider:
        """The gripper against every object of the heap and the table (one world BVH)."""
        return GripperCollider(self.cfg.gripper, self.world, np.eye(4))

    def targets(self, X_WG: np.ndarray) -> np.ndarray:
        """The heap index (n,) of the object each grasp's jaws close on, -1 for none."""
        X_WG = np.asarray(X_WG, dtype=np.float64).reshape(-1, 4, 4)
        c, a = X_WG[:, :3, 3], X_WG[:, :3, 0]
        half = self.cfg.gripper.max_width / 2
        origins = np.concatenate([c - half * a, c + half * a])
        t, face = self.caster.first_hits(origins, np.concatenate([a, -a]))
        hit = np.where((face >= 0) & (t <= 2 * half), self.owner[np.maximum(face, 0)], -1)
        left, right = hit[:len(c)], hit[len(c):]
        return np.where((left == right) & (left >= 0), left, -1)

    def judged(self, X_WG: np.ndarray) -> np.ndarray:
        """The heap index (n,) of the object each grasp is judged on: the one its jaws close
        on, else the object whose centre is nearest the grasp centre (what a trial in MuJoCo
        may still lift)."""
        X_WG = np.asarray(X_WG, dtype=np.float64).reshape(-1, 4, 4)
        k = self.targets(X_WG)
        gap = np.linalg.norm(X_WG[:, None, :3, 3] - self.X_WO[None, :, :3, 3], axis=2)
        return np.where(k >= 0, k, np.argmin(gap, axis=1))

    def outcomes(self, X_WG: np.ndarray, mu: float, rng: np.random.Generator
                 ) -> HeapGraspOutcomes:
        """The outcomes of grasps X_WG (n, 4, 4) at friction ``mu``."""
        X_WG = np.asarray(X_WG, dtype=np.float64).reshape(-1, 4, 4)
        cfg = self.cfg
        target = self.targets(X_WG)
        n = len(X_WG)
        eps, std, eps0, fc = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool)
        for k in np.unique(target[target >= 0]):
            idx = np.flatnonzero(target == k)
            X_OW = invert(self.X_WO[k])
            centres = transform_points(X_OW, X_WG[idx, :3, 3])
            axes = rotate_vectors(X_OW, X_WG[idx, :3, 0])
            r = robust_epsilon(self.objects[k].caster, centres, axes, mu, cfg.gripper.max_width,
                               rng, cfg.robust)
            eps[idx], std[idx] = r.robust_epsilon, r.robust_epsilon_std
            eps0[idx], fc[idx] = r.epsilon, r.force_closure
        free = np.array([approach_clear(self.collider, X, cfg.collision.approach_dist,
                                        cfg.collision.approach_step) for X in X_WG], dtype=bool)
        success = is_positive(eps, free, cfg.threshold) & (target >= 0)
        return HeapGraspOutcomes(target, eps, free, success, std, eps0, fc)
