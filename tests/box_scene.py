"""The rendered test scene of the sampler and policy tests: a box on the table, seen from above
by a Primesense camera, and sensor-like damage to its depth image."""

from __future__ import annotations

import numpy as np
import trimesh

from dexgen.common.transforms import look_at, make_pose, rot_z
from dexgen.grasps.project import ProjectionConfig, project_grasps
from dexgen.hardware.camera import Intrinsics
from dexgen.scene.render import DepthRenderer

INTR = Intrinsics()  # Primesense, 640 x 480
BOX = np.array([0.03, 0.08, 0.03])  # the 8 cm side cannot fit the 5 cm opening
YAW = 0.5
OPENING = 0.05


def axis_error_deg(angle: np.ndarray, reference: float) -> np.ndarray:
    """Angle between undirected image axes, degrees in [0, 90]."""
    return np.degrees(np.abs((np.asarray(angle) - reference + np.pi / 2) % np.pi - np.pi / 2))


def box_scene() -> dict:
    """depth, mask, X_WO, X_WC and the image angle of the box's short side."""
    X_WO = make_pose(rot_z(YAW), [0.02, -0.01, BOX[2] / 2])
    X_WC = look_at([0.0, 0.0, 0.65], [0.0, 0.0, 0.0])
    depth, mask = DepthRenderer(trimesh.creation.box(extents=BOX)).render(X_WO, X_WC, INTR)
    # The box's short side (object x) as an image grasp, by the dataset's projection.
    ig = project_grasps(np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]), X_WO, X_WC, INTR,
                        OPENING, np.ones_like(mask), ProjectionConfig())
    return {"depth": depth, "mask": mask, "X_WO": X_WO, "X_WC": X_WC,
            "short_angle": float(ig.angle[0])}


def with_holes(depth: np.ndarray, seed: int = 0) -> np.ndarray:
    """A sensor-like copy: 5 % dropped pixels (0), a NaN patch over the box edge and the table,
    a zero shadow band, as (H, W, 1)."""
    rng = np.random.default_rng(seed)
    d = depth.copy()
    d[rng.random(d.shape) < 0.05] = 0.0
    d[230:250, 300:330] = np.nan
    d[100:110, :] = 0.0
    return d[..., None]
