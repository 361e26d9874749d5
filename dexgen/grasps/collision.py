"""Which grasps a parallel-jaw gripper can reach in a stable pose (python-fcl).

For an object resting in a stable pose ``X_WO`` on the table:

1. keep the grasps whose axis is within ``parallel_tolerance`` (5 deg) of parallel to the table;
2. for each, build ``len(approach_angles)`` (5) approach directions within +/-10 deg of vertical:
   the downward vertical projected perpendicular to the axis, turned about the axis;
3. the grasp is collision-free if, for at least one direction, the opened gripper is clear of the
   object and the table at the grasp and at every step of a straight ``approach_dist`` (0.1 m)
   approach from above (steps of ``approach_step``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, ClassVar

import numpy as np
import trimesh

from dexgen.common.config import NON_NEGATIVE, POSITIVE, Range
from dexgen.common.transforms import make_pose, rotate_vectors, transform_points
from dexgen.hardware.gripper import GripperCollider, GripperConfig


@dataclass(frozen=True)
class CollisionConfig:
    """The table-parallel filter and the approach sweep (angles in degrees, lengths in m)."""

    parallel_tolerance_deg: Annotated[float, Range(ge=0.0, le=90.0)] = 5.0
    approach_angles_deg: Annotated[tuple[float, ...], Range(ge=-90.0, le=90.0)] = (
        0.0, -5.0, 5.0, -10.0, 10.0)
    approach_dist: Annotated[float, NON_NEGATIVE] = 0.1
    approach_step: Annotated[float, POSITIVE] = 0.005

    #: Removed options, at the value at which they did nothing (:mod:`dexgen.common.config`).
    RETIRED: ClassVar[dict[str, object]] = {"clearance": 0.0}


def table_parallel(axes_W: np.ndarray, tolerance_deg: float) -> np.ndarray:
    """Whether axes (G, 3) in the world are within ``tolerance_deg`` of the table plane."""
    return np.abs(np.asarray(axes_W)[:, 2]) <= np.sin(np.radians(tolerance_deg))


def approach_frames(center_W: np.ndarray, axis_W: np.ndarray,
                    angles_deg: tuple[float, ...]) -> np.ndarray:
    """Grasp frames X_WG (A, 4, 4): x_G the axis, z_G an approach from above turned about it."""
    a = np.asarray(axis_W, dtype=np.float64)
    a = a / np.linalg.norm(a)
    down = np.array([0.0, 0.0, -1.0])
    z0 = down - np.dot(down, a) * a
    z0 /= np.linalg.norm(z0)
    frames = []
    for ang in np.radians(np.asarray(angles_deg, dtype=np.float64)):
        # Rodrigues: turn z0 about a (z0 is perpendicular to a).
        z = np.cos(ang) * z0 + np.sin(ang) * np.cross(a, z0)
        frames.append(make_pose(np.stack([a, np.cross(z, a), z], axis=1), center_W))
    return np.stack(frames)


def approach_clear(collider: GripperCollider, X_WG: np.ndarray, dist: float,
                   step: float) -> bool:
    """Whether the gripper is clear at ``X_WG`` and along a straight approach of ``dist``."""
    approach = X_WG[:3, 2]
    for s in np.arange(0.0, dist + 1e-12, step):
        X = X_WG.copy()
        X[:3, 3] = X_WG[:3, 3] - s * approach
        if collider.collides(X):
            return False
    return True


def collision_free(mesh: trimesh.Trimesh, X_WO: np.ndarray, centers_O: np.ndarray,
                   axes_O: np.ndarray, gripper: GripperConfig,
                   cfg: CollisionConfig | None = None,
                   collider: GripperCollider | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Table-parallel mask and collision-free mask (G,) of grasps (object frame) in pose X_WO.

    Grasps that are not table-parallel are reported as not collision-free.
    """
    cfg = cfg or CollisionConfig()
    collider = collider or GripperCollider(gripper, mesh, X_WO)
    c_W = transform_points(X_WO, centers_O)
    a_W = rotate_vectors(X_WO, axes_O)
    parallel = table_parallel(a_W, cfg.parallel_tolerance_deg)
    free = np.zeros(len(c_W), dtype=bool)
    for i in np.flatnonzero(parallel):
        for X_WG in approach_frames(c_W[i], a_W[i], cfg.approach_angles_deg):
            if approach_clear(collider, X_WG, cfg.approach_dist, cfg.approach_step):
                free[i] = True
                break
    return parallel, free
