"""Jaw clearance: how deep a top-down grasp in a depth image can go before its opened gripper,
descending along the camera's z, meets the observed surface. Pure functions of arrays.

The gripper is the box gripper of :func:`dexgen.hardware.gripper.box_layout` (two jaws and a palm;
the
evaluation's python-fcl collision test uses the same boxes): each part's footprint, a grid over
its x_G, y_G extents about its centre, is tested below the surface from the part's bottom (its
lowest point along the approach) up to ``CLEARANCE_HEIGHT`` above it.

* :func:`clearance_surface`: the nearest observed surface around each pixel (3 x 3 minimum);
* :func:`footprint` / :func:`part_footprint`: the grid points of a box's footprint;
* :func:`clear_depth`: the deepest clear grasp depth of each endpoint pair.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from dexgen.hardware.camera import Intrinsics
from dexgen.hardware.gripper import BoxPart, GripperConfig, box_layout

#: Clearance test resolution (m): footprint grid spacing of the jaws and of the palm, spacing of
#: the levels of the swept column and its height above the lowest point.
CLEARANCE_JAW_GRID, CLEARANCE_PALM_GRID = 0.005, 0.006  # a 4 mm part is ~5 px after the 3 x 3 min
CLEARANCE_STEP, CLEARANCE_HEIGHT = 0.005, 0.06


def clearance_surface(filled: np.ndarray) -> np.ndarray:
    """(H, W) float32 — the nearest observed surface around each pixel: the 3 x 3 minimum of the
    filled depth image (H, W). Not smoothed: a smoothed image reads too deep on the near side of
    every depth step and on thin parts (~7 % of the step at sigma 1 px, ~25 % at 2-3 px) and
    lets jaws into the object; on noisy images the minimum is conservative."""
    d = np.asarray(filled, dtype=np.float32)
    return cv2.erode(d, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)


def footprint(length_u: float, length_v: float, nu: int, nv: int) -> np.ndarray:
    """(nu * nv, 2) offsets (along u, along v) of a grid covering a length_u x length_v box
    centred at the origin."""
    u, v = np.meshgrid(np.linspace(-length_u / 2, length_u / 2, nu),
                       np.linspace(-length_v / 2, length_v / 2, nv), indexing="ij")
    return np.column_stack([u.ravel(), v.ravel()])


def part_footprint(part: BoxPart) -> np.ndarray:
    """(P, 2) offsets (along x_G, along y_G) from the grasp centre of the footprint of a gripper
    part: points at most ``CLEARANCE_JAW_GRID`` (jaws) or ``CLEARANCE_PALM_GRID`` (palm) apart
    over its x_G, y_G extents, moved to its centre."""
    step = CLEARANCE_JAW_GRID if part.kind == "jaw" else CLEARANCE_PALM_GRID
    a, b = float(part.extents[0]), float(part.extents[1])
    grid = footprint(a, b, math.ceil(a / step - 1e-9) + 1, math.ceil(b / step - 1e-9) + 1)
    return grid + part.centre[:2]


def clear_depth(surface: np.ndarray, p1: np.ndarray, p2: np.ndarray, lo: np.ndarray,
                hi: np.ndarray, intrinsics: Intrinsics, gripper: GripperConfig, opening: float,
                margin: float) -> np.ndarray:
    """(n,) metres — the deepest grasp depth up to ``hi`` (n,) whose ``gripper`` opened to
    ``opening`` (m), descending along the camera's z, stays ``margin`` (m) clear of the observed
    scene; NaN where that is above ``lo`` (n,).

    ``surface`` (H, W) is the :func:`clearance_surface` of the image; p1, p2 (n, 2) the jaw
    endpoints (row, col), x_G along p2 - p1 and z_G along the camera's z. Occupancy is the
    single view's 2.5-D one: a point q is occupied when the ray through it meets the surface
    first, ``surface(project(q)) <= z_q``. The parts are those of
    :func:`dexgen.hardware.gripper.box_layout` (:func:`part_footprint` each). A footprint point at
    height
    h above a part's bottom is free for grasp depth z when ``surface > z + bottom - h + margin``,
    so the deepest clear z is ``min over parts, points and h of (surface + h) - bottom -
    margin``; the points are projected with the centre at the middle of [lo, hi] (their pixels
    move by under a pixel over that range). Levels ``CLEARANCE_STEP`` apart up to
    ``CLEARANCE_HEIGHT``. ``hi`` unchanged for a mesh gripper (no box footprint).
    """
    n = len(p1)
    if gripper.mesh_file is not None or n == 0:
        return np.array(hi, dtype=np.float64)
    H, W = surface.shape
    p1, p2 = np.asarray(p1, np.float64), np.asarray(p2, np.float64)
    centre = (p1 + p2) / 2.0
    # Grasp centre ray (x/z, y/z) and the unit axis and its normal in camera (x, y).
    ray = np.column_stack([(centre[:, 1] - intrinsics.cx) / intrinsics.fx,
                           (centre[:, 0] - intrinsics.cy) / intrinsics.fy])
    d = np.column_stack([(p2[:, 1] - p1[:, 1]) / intrinsics.fx,
                         (p2[:, 0] - p1[:, 0]) / intrinsics.fy])
    u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    v = np.column_stack([-u[:, 1], u[:, 0]])
    z_ref = (lo + np.minimum(hi, lo + 1.0)) / 2.0  # (n,)
    # every part's footprint points at once: offsets (P, 2) in (u, v) from the grasp centre and
    # each point's part bottom (P,) (min over parts = min over all their points)
    offsets, bottom = gripper_footprint(gripper, float(opening))
    h = LEVELS
    xy = z_ref[:, None, None] * ray[:, None] + offsets[None, :, :1] * u[:, None] + \
        offsets[None, :, 1:] * v[:, None]  # (n, P, 2) camera x, y
    zq = (z_ref[:, None, None] + bottom[None, None, :]) - h[None, :, None]  # (n, L, P)
    front = zq > 1e-3  # levels behind the camera's plane are outside its view: free
    zq = np.where(front, zq, 1.0)
    c = np.round(intrinsics.fx * xy[:, None, :, 0] / zq + intrinsics.cx)
    r = np.round(intrinsics.fy * xy[:, None, :, 1] / zq + intrinsics.cy)
    r = np.clip(r, 0, H - 1).astype(np.int64)
    c = np.clip(c, 0, W - 1).astype(np.int64)
    s = np.where(front, surface[r, c] + h[None, :, None], np.inf)  # (n, L, P)
    deepest = (s - bottom[None, None, :]).min(axis=(1, 2)) - margin
    out = np.minimum(deepest, hi)
    out[out < lo] = np.nan
    return out


#: The levels (m) of the swept column above each part's lowest point.
LEVELS = np.arange(0.0, CLEARANCE_HEIGHT + 1e-9, CLEARANCE_STEP)


@functools.lru_cache(maxsize=64)
def gripper_footprint(gripper: GripperConfig, opening: float) -> tuple[np.ndarray, np.ndarray]:
    """The footprint points of all the box gripper's parts (:func:`part_footprint` each),
    (P, 2) offsets along (x_G, y_G), and each point's part bottom (P,); cached (read-only)."""
    parts = box_layout(gripper, opening)
    prints = [part_footprint(p) for p in parts]
    offsets = np.concatenate(prints)
    bottom = np.concatenate([np.full(len(f), p.bottom) for f, p in zip(prints, parts)])
    offsets.setflags(write=False)
    bottom.setflags(write=False)
    return offsets, bottom
