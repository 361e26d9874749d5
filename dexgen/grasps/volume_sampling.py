"""Grasp candidates on a fused volume's surface (the volumetric policy's training grasps): a
surface point, an approach and a closing direction, a depth. Pure functions of arrays.

Surface points are the seen voxels within half the truncation of the zero crossing
(:meth:`dexgen.scene.tsdf.TSDFVolume.surface_voxels`), above the table by ``min_height``; the
outward normal is the TSDF's gradient there. Each candidate takes one point p with normal n:

* ``top_down``: the gripper approaches straight down (z_G = -z_W), the closing axis x_G at a
  random yaw; only points whose normal faces up by ``max_tilt_deg`` or less;
* ``six_dof``: the gripper approaches against the normal (z_G = -n), x_G at a random angle about
  it; only normals within ``max_tilt_deg`` of up (so the hand comes from above the table).

The grasp centre lies ``depth`` below the surface point along the approach, in
[``min_depth``, ``max_depth``] and no deeper than the opened gripper stays clear in the volume
(:func:`clear_in_volume`): every point of its boxes (jaws and palm), at the grasp and swept back
along the approach by ``sweep``, lies in free space (:func:`free_space`: seen in front of the
surface, or an unseen voxel amid such) or outside the volume above its floor; other unseen
voxels count as occupied. The trial in MuJoCo is the
label; this only keeps the candidates the view already shows colliding out of it, as the image
sampler's clearance test does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np

from dexgen.common.config import AT_LEAST_ONE, NON_NEGATIVE, Range
from dexgen.hardware.gripper import GripperConfig, box_layout
from dexgen.scene.tsdf import TSDFVolume

ORIENTATIONS = ("top_down", "six_dof")
#: Depths tested from ``min_depth`` to ``max_depth`` for each candidate's deepest clear one.
DEPTH_LEVELS = 8
#: An unseen voxel with at least this many of its 26 neighbours free counts as free.
FREE_NEIGHBOURS = 20


@dataclass(frozen=True)
class VolumeSamplerConfig:
    """How grasps are drawn on a volume's surface (metres, degrees)."""

    orientation: str = "top_down"
    min_depth: Annotated[float, Range(ge=-0.1, le=0.2)] = 0.005
    max_depth: Annotated[float, Range(ge=-0.1, le=0.2)] = 0.04
    #: Surface points at least this high above the table (the volume's floor).
    min_height: Annotated[float, NON_NEGATIVE] = 0.01
    max_tilt_deg: Annotated[float, Range(ge=0.0, le=180.0)] = 60.0
    #: The gripper's boxes are tested at the grasp and this far back along the approach (m).
    sweep: Annotated[float, NON_NEGATIVE] = 0.05
    #: Candidates drawn per grasp asked for, of which the clear ones are kept.
    oversample: Annotated[int, AT_LEAST_ONE] = 25

    def __post_init__(self) -> None:
        if self.orientation not in ORIENTATIONS:
            raise ValueError(f"orientation must be one of {ORIENTATIONS}, got "
                             f"{self.orientation!r}")
        if self.min_depth > self.max_depth:
            raise ValueError(f"need min_depth <= max_depth, got {self.min_depth}, "
                             f"{self.max_depth}")


def surface_points(vol: TSDFVolume, min_height: float = 0.0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, 3) world frame, outward unit normals (n, 3)) of a volume's surface: the seen
    voxels within half the truncation of the zero crossing, each moved onto the zero crossing
    along its normal (the normalised TSDF gradient), those at least ``min_height`` above the
    volume's floor. Voxels whose gradient vanishes are left out."""
    idx = vol.surface_voxels(0.5)
    gx, gy, gz = np.gradient(vol.tsdf.astype(np.float64), vol.cfg.voxel)
    g = np.stack([gx[tuple(idx.T)], gy[tuple(idx.T)], gz[tuple(idx.T)]], axis=1)
    norm = np.linalg.norm(g, axis=1)
    ok = norm > 1e-6
    idx, g, norm = idx[ok], g[ok], norm[ok]
    n = g / norm[:, None]
    centre = vol.origin_W + (idx + 0.5) * vol.cfg.voxel
    p = centre - (vol.tsdf[tuple(idx.T)] * vol.cfg.truncation)[:, None] * n
    keep = p[:, 2] - vol.origin_W[2] >= min_height
    return p[keep], n[keep]


def grasp_frames(p: np.ndarray, approach: np.ndarray, angle: np.ndarray,
                 depth: np.ndarray) -> np.ndarray:
    """(n, 4, 4) grasp poses X_WG: z_G along ``approach`` (n, 3) unit, x_G at ``angle`` (n,)
    rad about it from the horizontal direction nearest world x (or world x itself when the
    approach is vertical), the centre ``depth`` (n,) beyond the surface point ``p`` (n, 3)."""
    z = np.asarray(approach, dtype=np.float64)
    ref = np.where(np.abs(z[:, 2:3]) > 1 - 1e-6, [[0.0, 1.0, 0.0]], [[0.0, 0.0, 1.0]])
    x0 = np.cross(ref, z)
    x0 /= np.linalg.norm(x0, axis=1, keepdims=True)
    y0 = np.cross(z, x0)
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    x = c * x0 + s * y0
    y = np.cross(z, x)
    X = np.tile(np.eye(4), (len(z), 1, 1))
    X[:, :3, 0], X[:, :3, 1], X[:, :3, 2] = x, y, z
    X[:, :3, 3] = p + depth[:, None] * z
    return X


def gripper_points(gripper: GripperConfig, sweep: float, step: float) -> np.ndarray:
    """(P, 3) points in the grasp frame filling the opened box gripper's parts and the volume
    they sweep back along the approach (-z_G) by ``sweep``, at most ``step`` apart."""
    pts = []
    for part in box_layout(gripper):
        lo = part.centre - part.extents / 2
        hi = part.centre + part.extents / 2
        lo = lo - np.array([0.0, 0.0, sweep])
        axes = [np.linspace(a, b, max(int(np.ceil((b - a) / step)) + 1, 2))
                for a, b in zip(lo, hi)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        pts.append(g)
    return np.concatenate(pts)


def free_space(vol: TSDFVolume, min_free_neighbours: int = FREE_NEIGHBOURS) -> np.ndarray:
    """(R, R, R) bool — the voxels the gripper may pass through: those seen in front of the
    surface, and the unseen ones with at least ``min_free_neighbours`` of their 26 neighbours
    seen in front of it (a sensor's missing pixels leave single unseen voxels in free space;
    the shadow behind an object is a region, whose voxels keep fewer free neighbours)."""
    from scipy import ndimage

    free = (vol.weight > 0) & (vol.tsdf > 0)
    count = ndimage.convolve(free.astype(np.int16), np.ones((3, 3, 3), np.int16),
                             mode="constant", cval=0) - free
    return free | ((vol.weight == 0) & (count >= min_free_neighbours))


def clear_in_volume(vol: TSDFVolume, free: np.ndarray, X_WG: np.ndarray,
                    points_G: np.ndarray) -> np.ndarray:
    """(n,) bool — whether every point ``points_G`` (P, 3; grasp frame) of each grasp X_WG
    (n, 4, 4) lies in a ``free`` voxel (R, R, R) bool of the volume (:func:`free_space`), or
    outside the volume but not below its floor (the table)."""
    X = np.asarray(X_WG, dtype=np.float64).reshape(-1, 4, 4)
    p_W = np.einsum("nij,pj->npi", X[:, :3, :3], points_G) + X[:, None, :3, 3]
    ijk = vol.voxel_of(p_W.reshape(-1, 3)).reshape(len(X), -1, 3)
    R = vol.cfg.resolution
    inside = np.all((ijk >= 0) & (ijk < R), axis=2)
    i, j, k = (np.clip(ijk[..., a], 0, R - 1) for a in range(3))
    below = p_W[..., 2] < vol.origin_W[2]
    return np.all((free[i, j, k] | ~inside) & ~below, axis=1)


def sample_volume_grasps(vol: TSDFVolume, n: int, rng: np.random.Generator,
                         cfg: VolumeSamplerConfig = VolumeSamplerConfig(),
                         gripper: GripperConfig | None = None) -> np.ndarray:
    """Up to ``n`` grasp poses X_WG (m, 4, 4) on the volume's surface whose opened
    ``gripper`` (default :class:`~dexgen.hardware.gripper.GripperConfig`) is clear in the
    volume: ``oversample`` * n candidates drawn (surface points with replacement, a closing
    angle, a depth); each is tested at ``DEPTH_LEVELS`` depths from ``min_depth`` to
    ``max_depth`` and its depth drawn uniformly up to the deepest level it reaches clear through
    every shallower one; the first n that are clear at ``min_depth`` are kept (fewer when fewer
    are, none when the surface has no point the orientation allows)."""
    p, nrm = surface_points(vol, cfg.min_height)
    up = nrm[:, 2] >= np.cos(np.radians(cfg.max_tilt_deg))
    p, nrm = p[up], nrm[up]
    if not len(p) or n <= 0:
        return np.zeros((0, 4, 4))
    m = n * cfg.oversample
    pick = rng.integers(len(p), size=m)
    angle = rng.uniform(0.0, np.pi, m)  # the jaws are symmetric: half a turn covers them all
    u = rng.uniform(0.0, 1.0, m)
    if cfg.orientation == "top_down":
        approach = np.tile([0.0, 0.0, -1.0], (m, 1))
    else:
        approach = -nrm[pick]
    points = gripper_points(gripper or GripperConfig(), cfg.sweep, vol.cfg.voxel / 2)
    free = free_space(vol)
    levels = np.linspace(cfg.min_depth, cfg.max_depth, DEPTH_LEVELS)
    deepest = np.full(m, np.nan)
    reach = np.ones(m, dtype=bool)
    for d in levels:
        X = grasp_frames(p[pick], approach, angle, np.full(m, d))
        reach &= clear_in_volume(vol, free, X, points)
        deepest[reach] = d
    ok = np.flatnonzero(~np.isnan(deepest))[:n]
    depth = cfg.min_depth + u[ok] * (deepest[ok] - cfg.min_depth)
    return grasp_frames(p[pick[ok]], approach[ok], angle[ok], depth)
