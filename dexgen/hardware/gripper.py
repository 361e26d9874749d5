"""The parallel-jaw gripper: geometry in its grasp frame and python-fcl collision objects.

Grasp frame ``G``: the origin at the grasp centre (midway between the jaws), ``x_G`` the closing
axis, ``z_G`` the approach direction (from the palm towards the object), ``y_G = z_G x x_G``.
The box gripper has two jaws (finger pads) of ``jaw_size = (thickness along x, width along y,
length along z)`` whose inner faces are at ``x = +/- opening / 2`` and whose tips reach
``tip_depth`` beyond the grasp centre along ``z_G``, and a palm box behind the jaws;
:func:`box_layout` states this layout once, for the collision boxes (:func:`gripper_boxes`) and
for the image planner's jaw clearance (``dexgen.image_sampler.clearance``).
A mesh gripper gives a mesh file in its own frame and ``X_GM``, the mesh frame in ``G``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import fcl
import numpy as np
import trimesh

from dexgen.common.config import NON_NEGATIVE, POSITIVE
from dexgen.common.transforms import make_pose


@dataclass(frozen=True)
class GripperConfig:
    """A parallel-jaw gripper; default the Dex-Net 2.0 (ABB YuMi-like) gripper, metres."""

    max_width: Annotated[float, POSITIVE] = 0.05
    jaw_size: Annotated[tuple[float, float, float], POSITIVE] = (0.005, 0.02, 0.03)
    tip_depth: Annotated[float, NON_NEGATIVE] = 0.005
    palm_size: Annotated[tuple[float, float, float], POSITIVE] = (0.07, 0.03, 0.02)  # along x, y, z
    #: Optional gripper mesh (overrides the boxes) and its pose in the grasp frame (row-major 4x4).
    mesh_file: str | None = None
    mesh_pose: tuple[float, ...] = field(default=tuple(np.eye(4).ravel().tolist()))

    def __post_init__(self) -> None:
        if self.max_width <= 0 or min(self.jaw_size) <= 0 or min(self.palm_size) <= 0:
            raise ValueError(f"gripper dimensions must be positive: {self}")
        if len(self.mesh_pose) != 16:
            raise ValueError("gripper mesh_pose must hold 16 numbers (a row-major 4 x 4 pose)")


@dataclass(frozen=True, eq=False)
class BoxPart:
    """One box of the box gripper in the grasp frame.

    kind : 'jaw' or 'palm';
    extents : (3,) float64 — the box's size along x_G, y_G, z_G (m);
    centre : (3,) float64 — its centre in the grasp frame (m), axes along the frame's;
    bottom : float — the z_G of its face nearest the object, its lowest point along the
        approach (a jaw's is ``tip_depth``, the palm's ``tip_depth - jaw length``), stored as
        given (not as ``centre z + extent / 2``, which may differ in the last bit).
    """

    kind: str
    extents: np.ndarray
    centre: np.ndarray
    bottom: float


def box_layout(cfg: GripperConfig, opening: float | None = None) -> list[BoxPart]:
    """The box gripper opened to ``opening`` (default max), stated once: [the jaw at -x_G, the
    jaw at +x_G, the palm]. The jaws' inner faces at ``x = +/- opening / 2`` (centres at
    ``x = +/- (opening / 2 + thickness / 2)``), their tips ``tip_depth`` beyond the grasp centre
    along z_G; the palm behind them, at least as wide as the open jaws. Each part's bottom is
    stored exactly and its centre's z is the bottom less half its z extent."""
    w = cfg.max_width if opening is None else opening
    t, jw, length = cfg.jaw_size
    jaw_bottom = cfg.tip_depth
    z_jaw = jaw_bottom - length / 2.0
    parts = [BoxPart("jaw", np.array([t, jw, length]), np.array([s * (w / 2 + t / 2), 0.0, z_jaw]),
                     jaw_bottom) for s in (-1.0, 1.0)]
    px, py, pz = cfg.palm_size
    px = max(px, w + 2 * t)
    palm_bottom = cfg.tip_depth - length
    parts.append(BoxPart("palm", np.array([px, py, pz]),
                         np.array([0.0, 0.0, palm_bottom - pz / 2.0]), palm_bottom))
    return parts


def gripper_boxes(cfg: GripperConfig, opening: float | None = None) -> list[tuple[np.ndarray,
                                                                                 np.ndarray]]:
    """The boxes of the gripper opened to ``opening`` (default max): [(extents (3,), X_GB)], the
    parts of :func:`box_layout`."""
    return [(p.extents, make_pose(np.eye(3), p.centre)) for p in box_layout(cfg, opening)]


def gripper_mesh(cfg: GripperConfig, opening: float | None = None) -> trimesh.Trimesh:
    """The gripper as one mesh in the grasp frame (boxes, or the configured mesh file)."""
    if cfg.mesh_file is not None:
        path = Path(cfg.mesh_file)
        try:
            mesh = trimesh.load(str(path), force="mesh")
        except Exception as exc:  # noqa: BLE001 - trimesh raises many types
            raise ValueError(f"{path}: cannot read the gripper mesh ({exc})") from None
        return mesh.apply_transform(np.asarray(cfg.mesh_pose, dtype=np.float64).reshape(4, 4))
    parts = [trimesh.creation.box(ext, X) for ext, X in gripper_boxes(cfg, opening)]
    return trimesh.util.concatenate(parts)


def fcl_transform(X: np.ndarray) -> fcl.Transform:
    return fcl.Transform(np.asarray(X[:3, :3], dtype=np.float64),
                         np.asarray(X[:3, 3], dtype=np.float64))


def mesh_geometry(mesh: trimesh.Trimesh) -> fcl.BVHModel:
    """A python-fcl BVH of a triangle mesh."""
    bvh = fcl.BVHModel()
    bvh.beginModel(len(mesh.vertices), len(mesh.faces))
    bvh.addSubModel(np.asarray(mesh.vertices, dtype=np.float64),
                    np.asarray(mesh.faces, dtype=np.int32))
    bvh.endModel()
    return bvh


class GripperCollider:
    """python-fcl collision objects of a gripper, an object and the table, built once.

    ``collides(X_WG)`` says whether the gripper at pose ``X_WG`` (grasp frame in the world)
    touches the object (at ``X_WO``) or the table (the half-space z <= 0). ``object_geometry``,
    the object's BVH (:func:`mesh_geometry`) when already built, is shared instead of rebuilt
    (one BVH per object for all its poses).
    """

    def __init__(self, cfg: GripperConfig, object_mesh: trimesh.Trimesh, X_WO: np.ndarray,
                 opening: float | None = None, table: bool = True,
                 object_geometry: fcl.BVHModel | None = None) -> None:
        if cfg.mesh_file is not None:
            parts = [(mesh_geometry(gripper_mesh(cfg)), np.eye(4))]
        else:
            parts = [(fcl.Box(*ext), X) for ext, X in gripper_boxes(cfg, opening)]
        self._parts = [(fcl.CollisionObject(g, fcl_transform(np.eye(4))), X) for g, X in parts]
        geometry = object_geometry if object_geometry is not None else mesh_geometry(object_mesh)
        self._object = fcl.CollisionObject(geometry, fcl_transform(X_WO))
        self._table = fcl.CollisionObject(fcl.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0),
                                          fcl_transform(np.eye(4))) if table else None
        self._request = fcl.CollisionRequest()

    def collides(self, X_WG: np.ndarray) -> bool:
        """Whether the gripper at ``X_WG`` (4, 4) collides with the object or the table."""
        for obj, X_GB in self._parts:
            obj.setTransform(fcl_transform(X_WG @ X_GB))
            for other in (self._object, self._table):
                if other is None:
                    continue
                if fcl.collide(obj, other, self._request, fcl.CollisionResult()) > 0:
                    return True
        return False
