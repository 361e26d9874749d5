"""One object as every stage sees it: its mesh, one Embree BVH, a ray caster and colliders.

:class:`GraspObject` replaces the hand wiring of a mesh, a
:class:`~dexgen.scene.render.DepthRenderer`,
a :class:`~dexgen.scene.raycast.MeshRayCaster` on the renderer's scene (one BVH per object) and a
python-fcl :class:`~dexgen.hardware.gripper.GripperCollider` per stable pose or state. Colliders are
built
on first use and cached per (pose, gripper) (a few per object, least recently used dropped),
all on one python-fcl BVH of the mesh.
:class:`ObjectCache` keeps the loaded objects of a mesh folder for runs that revisit them (the
evaluation). Objects pickle by their mesh, so they can be sent to worker processes.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
import trimesh

from dexgen.hardware.camera import Intrinsics
from dexgen.hardware.gripper import GripperCollider, GripperConfig, mesh_geometry
from dexgen.meshes.intake import MeshEntry, load_entry_mesh
from dexgen.scene.raycast import MeshRayCaster
from dexgen.scene.render import DepthRenderer

#: Colliders kept per object (one per stable pose in a dataset unit is the common case).
MAX_COLLIDERS = 16


class GraspObject:
    """A mesh in its object frame O (metres) with its renderer, ray caster and colliders."""

    def __init__(self, mesh: trimesh.Trimesh, object_id: str = "") -> None:
        self.mesh = mesh
        self.id = object_id
        self.renderer = DepthRenderer(mesh)
        self.caster = MeshRayCaster(mesh, self.renderer.scene)
        self._colliders: OrderedDict[tuple, GripperCollider] = OrderedDict()
        self._bvh = None  # the python-fcl BVH of the mesh, built on the first collider

    @classmethod
    def load(cls, mesh_dir: str | Path, entry: MeshEntry, verify: bool = True) -> GraspObject:
        """The object of a mesh-folder entry (its sha256 checked when ``verify``)."""
        return cls(load_entry_mesh(mesh_dir, entry, verify=verify), entry.id)

    def __reduce__(self):
        return (type(self), (self.mesh, self.id))

    def render(self, X_WO: np.ndarray, X_WC: np.ndarray,
               intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
        """Depth (H, W) float32 and mask (H, W) bool of the object at X_WO on the table."""
        return self.renderer.render(X_WO, X_WC, intrinsics)

    def collider(self, X_WO: np.ndarray, gripper: GripperConfig) -> GripperCollider:
        """The python-fcl collider of ``gripper`` against this object at X_WO (4, 4) and the
        table, cached."""
        key = (np.asarray(X_WO, dtype=np.float64).tobytes(), gripper)
        found = self._colliders.get(key)
        if found is None:
            if self._bvh is None:
                self._bvh = mesh_geometry(self.mesh)
            found = GripperCollider(gripper, self.mesh, X_WO, object_geometry=self._bvh)
            self._colliders[key] = found
            while len(self._colliders) > MAX_COLLIDERS:
                self._colliders.popitem(last=False)
        else:
            self._colliders.move_to_end(key)
        return found


class ObjectCache:
    """The objects of one mesh folder, loaded (and verified) once each, at most ``size`` kept."""

    def __init__(self, mesh_dir: str | Path, entries: list[MeshEntry], size: int = 64) -> None:
        self.mesh_dir, self.entries, self.size = mesh_dir, entries, size
        self._objects: OrderedDict[int, GraspObject] = OrderedDict()

    def __getitem__(self, index: int) -> GraspObject:
        obj = self._objects.get(index)
        if obj is None:
            obj = GraspObject.load(self.mesh_dir, self.entries[index])
            self._objects[index] = obj
            while len(self._objects) > self.size:
                self._objects.popitem(last=False)
        else:
            self._objects.move_to_end(index)
        return obj
