"""Hand-made hard objects for the image planner, each lying on the table
under a Primesense camera: a flat clamp-like part, a thin handle with a heavy head, and a bottle
wider than the 5 cm opening whose only graspable part is its neck (lying, and standing)."""

from __future__ import annotations

import math

import manifold3d as m3d
import numpy as np
import trimesh

from dexgen.common.transforms import look_at, make_pose, rot_z
from dexgen.hardware.camera import Intrinsics
from dexgen.meshes.procedural import _from_manifold

INTR = Intrinsics()


def _box(size, centre) -> m3d.Manifold:
    return m3d.Manifold.cube(list(size), center=True).translate(list(centre))


def clamp() -> trimesh.Trimesh:
    """A flat C-clamp-like part 1.2 cm thick: a 9 cm spine and two 6 cm arms, 1.4 cm wide."""
    t = 0.012
    part = (_box((0.014, 0.09, t), (0.0, 0.0, 0.0))
            + _box((0.06, 0.014, t), (0.023, 0.038, 0.0))
            + _box((0.06, 0.014, t), (0.023, -0.038, 0.0)))
    return _from_manifold(part)


def handle() -> trimesh.Trimesh:
    """A hammer-like tool: a 16 cm round handle of 1.8 cm diameter and a 3 x 9 x 3 cm head."""
    grip = m3d.Manifold.cylinder(0.16, 0.009, 0.009, 32, center=True).rotate([0.0, 90.0, 0.0])
    head = _box((0.03, 0.09, 0.03), (0.085, 0.0, 0.006))
    return _from_manifold(grip.translate([0.0, 0.0, 0.0]) + head)


def bottle() -> trimesh.Trimesh:
    """A bottle along z: a 7 cm wide, 12 cm body (wider than the opening), a 3 cm shoulder, and
    a 5 cm neck of 2.4 cm diameter."""
    body = m3d.Manifold.cylinder(0.12, 0.035, 0.035, 48)
    shoulder = m3d.Manifold.cylinder(0.03, 0.035, 0.012, 48).translate([0.0, 0.0, 0.12])
    neck = m3d.Manifold.cylinder(0.05, 0.012, 0.012, 32).translate([0.0, 0.0, 0.15])
    return _from_manifold(body + shoulder + neck)


def resting(mesh: trimesh.Trimesh, R: np.ndarray, yaw: float = 0.4,
            xy=(0.01, -0.01)) -> np.ndarray:
    """X_WO (4, 4): ``mesh`` turned by R (3, 3) then ``yaw`` about z, its lowest point on the
    table (z = 0) at ``xy``."""
    X = make_pose(rot_z(yaw)[:3, :3] @ R, [0.0, 0.0, 0.0])
    v = mesh.vertices @ X[:3, :3].T
    X[:3, 3] = [xy[0], xy[1], -v[:, 2].min()]
    return X


def on_side() -> np.ndarray:
    """A rotation (3, 3) laying an object's z axis along the world x."""
    c, s = math.cos(math.pi / 2), math.sin(math.pi / 2)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def cases() -> dict[str, tuple[trimesh.Trimesh, np.ndarray]]:
    """name -> (mesh, X_WO) of every hard case."""
    b = bottle()
    c, h = clamp(), handle()
    return {"clamp": (c, resting(c, np.eye(3))), "handle": (h, resting(h, np.eye(3))),
            "bottle_lying": (b, resting(b, on_side())),
            "bottle_standing": (b, resting(b, np.eye(3)))}


def camera(polar_deg: float = 0.0, azimuth_deg: float = 0.0, radius: float = 0.7) -> np.ndarray:
    """X_WC (4, 4): a camera at ``radius`` from the table origin, ``polar_deg`` from vertical."""
    p, a = math.radians(polar_deg), math.radians(azimuth_deg)
    eye = radius * np.array([math.sin(p) * math.cos(a), math.sin(p) * math.sin(a), math.cos(p)])
    return look_at(eye, [0.0, 0.0, 0.0])
