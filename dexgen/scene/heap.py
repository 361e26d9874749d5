"""Heaps: several objects of a mesh folder settled together on the table in MuJoCo.

Three kinds, as the clutter benchmarks use them (lengths in metres, the workspace a square of
side ``workspace`` centred on the world origin):

* ``pile``: the objects, turned at random, are dropped one after the other from
  ``drop_height`` into a box of inner side ``box_size``, each settling ``drop_settle`` before
  the next; then the box is lifted away and they settle again;
* ``packed``: each object stands in one of its stable poses (drawn by probability) with a random
  yaw, placed where its footprint clears the others', then all settle;
* ``bin``: as ``pile``, the walls (inner side ``bin_size``, height ``wall_height``) kept.

Objects whose centre ends outside the workspace, or below the table, are removed. The same
seed and config give the same heap. :class:`HeapRenderer` renders a heap's depth image and
instance mask.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
import trimesh

from dexgen.common.config import NON_NEGATIVE, POSITIVE, Range
from dexgen.common.transforms import make_pose, rot_z, transform_points
from dexgen.hardware.camera import Intrinsics
from dexgen.meshes.intake import MeshEntry, load_entry_mesh
from dexgen.physics.heap import HeapSimulation, heap_body
from dexgen.physics.model import PhysicsConfig
from dexgen.physics.trials import CACHE
from dexgen.scene.render import DepthRenderer

KINDS = ("pile", "packed", "bin")
#: Packed objects start this far above their resting height (their convex pieces may reach a
#: little below the mesh).
LIFT = 0.002


@dataclass(frozen=True)
class HeapConfig:
    """How a heap is made (metres, seconds)."""

    kind: str = "pile"
    objects: Annotated[int, Range(ge=1, le=25)] = 5
    workspace: Annotated[float, POSITIVE] = 0.30
    box_size: Annotated[float, POSITIVE] = 0.15
    bin_size: Annotated[float, POSITIVE] = 0.30
    wall_height: Annotated[float, POSITIVE] = 0.12
    #: Height of a dropped object's lowest possible point (its centre less its bounding
    #: radius) when it is released, and how long it settles before the next is dropped.
    drop_height: Annotated[float, POSITIVE] = 0.2
    drop_settle: Annotated[float, POSITIVE] = 0.5
    settle_time: Annotated[float, POSITIVE] = 1.5
    friction: Annotated[float, NON_NEGATIVE] = 0.5
    #: Placement tries per object of a packed scene before it is left out.
    packed_tries: Annotated[int, Range(ge=1, le=10_000)] = 200
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"heap kind must be one of {KINDS}, got {self.kind!r}")


@dataclass(frozen=True)
class Heap:
    """A settled heap: the mesh-folder indices (N,) of its objects and their poses X_WO
    (N, 4, 4); ``removed`` the indices of objects that left the workspace."""

    kind: str
    object_indices: np.ndarray
    X_WO: np.ndarray
    removed: np.ndarray

    def __len__(self) -> int:
        return len(self.object_indices)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (3, 3) from a normalised Gaussian quaternion."""
    q = rng.standard_normal(4)
    return trimesh.transformations.quaternion_matrix(q / np.linalg.norm(q))[:3, :3]


def _drop_poses(rng: np.random.Generator, radii: np.ndarray, half: float, cfg: HeapConfig
                ) -> np.ndarray:
    """Random orientations and places inside a box of inner half-width ``half``, each object
    ``drop_height`` above the table (its bounding radius below its centre); ``radii`` (N,) the
    objects' bounding radii about their centres."""
    X = np.tile(np.eye(4), (len(radii), 1, 1))
    for k, r in enumerate(radii):
        X[k, :3, :3] = _random_rotation(rng)
        reach = max(half - r, 0.0)
        X[k, :2, 3] = rng.uniform(-reach, reach, size=2)
        X[k, 2, 3] = cfg.drop_height + r
    return X


def _packed_poses(rng: np.random.Generator, entries: list[MeshEntry], meshes, cfg: HeapConfig
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Stable poses with random yaw whose footprints (bounding circles) do not overlap; the
    poses (M, 4, 4) and which of the objects were placed (N,) bool."""
    half = cfg.workspace / 2
    placed, circles = [], []
    keep = np.zeros(len(entries), dtype=bool)
    for k, (e, mesh) in enumerate(zip(entries, meshes)):
        probs = e.stable_probabilities
        X_rest = e.stable_poses[int(rng.choice(len(probs), p=probs / probs.sum()))]
        for _ in range(cfg.packed_tries):
            X = make_pose(rot_z(rng.uniform(0, 2 * np.pi)), [0.0, 0.0, 0.0]) @ X_rest
            p_W = mesh.vertices @ X[:3, :3].T
            c = 0.5 * (p_W[:, :2].min(axis=0) + p_W[:, :2].max(axis=0))
            r = float(np.linalg.norm(p_W[:, :2] - c, axis=1).max())
            if r > half:
                break
            xy = rng.uniform(-half + r, half - r, size=2)
            if all(np.linalg.norm(xy - q) >= r + s for q, s in circles):
                X[:2, 3] = xy - c
                X[2, 3] += LIFT
                placed.append(X)
                circles.append((xy, r))
                keep[k] = True
                break
    return np.array(placed).reshape(-1, 4, 4), keep


def sample_heap(rng: np.random.Generator, mesh_dir: str | Path, entries: list[MeshEntry],
                cfg: HeapConfig | None = None) -> Heap:
    """Draw ``cfg.objects`` objects of the mesh folder ``mesh_dir`` (its manifest's
    ``entries``, without repeats while there are enough) and settle them as ``cfg.kind``."""
    cfg = cfg or HeapConfig()
    if not entries:
        raise ValueError(f"{mesh_dir}: the mesh folder has no objects to heap")
    n = cfg.objects
    chosen = rng.choice(len(entries), size=n, replace=n > len(entries))
    picked = [entries[i] for i in chosen]
    meshes = [load_entry_mesh(mesh_dir, e) for e in picked]
    cache = Path(mesh_dir) / CACHE
    bodies = [heap_body(m, cfg.physics, cache, e.sha256) for m, e in zip(meshes, picked)]
    if cfg.kind == "packed":
        X0, keep = _packed_poses(rng, picked, meshes, cfg)
        chosen, bodies = chosen[keep], [b for b, k in zip(bodies, keep) if k]
        sim = HeapSimulation(bodies, cfg.physics)
        X = sim.settle(X0, cfg.settle_time, cfg.friction)
    else:
        size = cfg.box_size if cfg.kind == "pile" else cfg.bin_size
        radii = np.array([float(np.linalg.norm(m.vertices, axis=1).max()) for m in meshes])
        sim = HeapSimulation(bodies, cfg.physics, (size / 2, cfg.wall_height))
        X = sim.drop(_drop_poses(rng, radii, size / 2, cfg), cfg.drop_settle, cfg.friction)
        sim.walls(cfg.kind == "bin")
        X = sim.run(cfg.settle_time)
    inside = in_workspace(X, cfg.workspace)
    return Heap(cfg.kind, chosen[inside], X[inside], chosen[~inside])


def in_workspace(X_WO: np.ndarray, workspace: float) -> np.ndarray:
    """Which objects at X_WO (N, 4, 4) have their centre over the square workspace of side
    ``workspace`` (m) centred on the origin and above the table (less 1 cm): (N,) bool."""
    X_WO = np.asarray(X_WO, dtype=np.float64).reshape(-1, 4, 4)
    return (np.abs(X_WO[:, :2, 3]).max(axis=1) <= workspace / 2) & (X_WO[:, 2, 3] > -0.01)


def heap_mesh(meshes: list[trimesh.Trimesh], X_WO: np.ndarray
              ) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Every object of a heap in the world frame as one mesh, and the heap index (F,) of the
    object each of its faces belongs to."""
    X_WO = np.asarray(X_WO, dtype=np.float64).reshape(-1, 4, 4)
    if len(meshes) != len(X_WO) or not len(meshes):
        raise ValueError(f"a heap needs one pose per mesh, got {len(meshes)} meshes and "
                         f"{len(X_WO)} poses")
    vertices, faces, owner, offset = [], [], [], 0
    for k, (m, X) in enumerate(zip(meshes, X_WO)):
        vertices.append(transform_points(X, np.asarray(m.vertices, dtype=np.float64)))
        faces.append(np.asarray(m.faces, dtype=np.int64) + offset)
        owner.append(np.full(len(m.faces), k, dtype=np.int64))
        offset += len(m.vertices)
    world = trimesh.Trimesh(np.concatenate(vertices), np.concatenate(faces), process=False)
    return world, np.concatenate(owner)


class HeapRenderer:
    """Depth images and instance masks of a settled heap: one Embree scene of every object in
    the world frame (built once), the table plane z = 0 as in :class:`DepthRenderer`."""

    def __init__(self, meshes: list[trimesh.Trimesh], X_WO: np.ndarray) -> None:
        world, self.owner = heap_mesh(meshes, X_WO)
        self.renderer = DepthRenderer(world)

    def render(self, X_WC: np.ndarray, intrinsics: Intrinsics
               ) -> tuple[np.ndarray, np.ndarray]:
        """Depth (H, W) float32 (0 where nothing is hit) and the instance (H, W) int16: the
        heap index of the object seen at each pixel, -1 for the table or nothing."""
        depth, _, face = self.renderer.render_faces(np.eye(4), X_WC, intrinsics)
        instance = np.where(face >= 0, self.owner[np.maximum(face, 0)], -1).astype(np.int16)
        return depth, instance
