"""Antipodal parallel-jaw grasps on a mesh (Dex-Net 2.0) and contacts by closing the jaws.

A grasp in the object frame is a centre ``c`` (3,), a unit closing axis ``a`` (3,) and the width
between its two sampled contacts (m). Sampling, with every loop capped:

1. draw surface points ``x1`` (area-uniform) with inward normals ``n1``;
2. for each, draw directions ``v`` uniformly inside the friction cone of ``n1`` (sampling friction
   mu = 0.6) and cast the ray ``x1 + t v`` through the object: its first hit is the opposite
   contact ``x2`` with inward normal ``n2``;
3. keep the pairs that are antipodal under mu (the axis ``a = (x2 - x1) / |x2 - x1|`` within the
   friction cone of ``n1``, and ``-a`` within that of ``n2``), no wider than the gripper opening
   and with contacts at least ``min_contact_dist`` apart;
4. drop near-duplicates: Dex-Net's grasp distance ``|c - c'| + alpha (1 - |a . a'|)`` below
   ``dedup_dist``;

until ``num_grasps`` are found or ``max_rounds`` rounds are spent. Closing the jaws: the jaws
move along the axis line from outside the object and stop at its outermost surface points.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Annotated

import numpy as np
import trimesh

from dexgen.common.config import NON_NEGATIVE, Range
from dexgen.mechanics.contacts import tangent_basis
from dexgen.scene.raycast import MeshRayCaster

log = logging.getLogger(__name__)

#: Rays start this far inside the surface, so they do not hit their own face.
RAY_OFFSET = 1e-7


@dataclass(frozen=True)
class AntipodalConfig:
    """Antipodal sampling (defaults as Dex-Net 2.0)."""

    num_grasps: Annotated[int, Range(ge=1, le=100_000)] = 100
    sampling_friction: Annotated[float, NON_NEGATIVE] = 0.6
    min_contact_dist: Annotated[float, NON_NEGATIVE] = 0.0025
    surface_points: Annotated[int, Range(ge=1, le=1_000_000)] = 500
    directions_per_point: Annotated[int, Range(ge=1, le=1000)] = 2
    max_rounds: Annotated[int, Range(ge=1, le=1000)] = 8
    dedup_dist: Annotated[float, NON_NEGATIVE] = 0.0025
    dedup_alpha: Annotated[float, NON_NEGATIVE] = 0.005


@dataclass(frozen=True)
class Grasps:
    """A batch of grasps in the object frame: centres (G, 3), axes (G, 3), widths (G,),
    and the two sampled contacts (G, 2, 3)."""

    centers: np.ndarray
    axes: np.ndarray
    widths: np.ndarray
    contacts: np.ndarray

    def __len__(self) -> int:
        return len(self.widths)

    @classmethod
    def empty(cls) -> Grasps:
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2, 3)))


def cone_directions(rng: np.random.Generator, normals: np.ndarray, mu: float) -> np.ndarray:
    """Unit directions (n, 3) uniform (in the tangent disc) inside the cones of ``normals``."""
    t1, t2 = tangent_basis(normals)
    r = mu * np.sqrt(rng.uniform(size=len(normals)))
    phi = rng.uniform(0.0, 2.0 * np.pi, size=len(normals))
    v = normals + r[:, None] * (np.cos(phi)[:, None] * t1 + np.sin(phi)[:, None] * t2)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def is_antipodal(axes: np.ndarray, n1: np.ndarray, n2: np.ndarray, mu: float) -> np.ndarray:
    """Whether ``axes`` (G, 3) lies in the cone of inward ``n1`` and ``-axes`` in that of ``n2``."""
    cos_max = 1.0 / np.sqrt(1.0 + mu * mu)
    return (np.einsum("ij,ij->i", axes, n1) >= cos_max) & \
        (np.einsum("ij,ij->i", -axes, n2) >= cos_max)


def dedup(centers: np.ndarray, axes: np.ndarray, dist: float, alpha: float,
          limit: int) -> np.ndarray:
    """Indices of a greedy subset with pairwise grasp distance >= ``dist`` (at most ``limit``)."""
    keep: list[int] = []
    for i in range(len(centers)):
        if len(keep) >= limit:
            break
        if keep:
            k = np.asarray(keep)
            d = np.linalg.norm(centers[k] - centers[i], axis=1)
            d = d + alpha * (1.0 - np.abs(axes[k] @ axes[i]))
            if np.any(d < dist):
                continue
        keep.append(i)
    return np.asarray(keep, dtype=np.int64)


def sample_antipodal(mesh: trimesh.Trimesh, rng: np.random.Generator, max_width: float,
                     cfg: AntipodalConfig | None = None,
                     caster: MeshRayCaster | None = None) -> Grasps:
    """Up to ``cfg.num_grasps`` antipodal grasps on ``mesh`` (object frame); may be empty."""
    cfg = cfg or AntipodalConfig()
    caster = caster or MeshRayCaster(mesh)
    mu = cfg.sampling_friction
    found_c, found_a, found_w, found_p = [], [], [], []
    n_found = 0
    for _ in range(cfg.max_rounds):
        seed = int(rng.integers(2**31 - 1))
        x1, face1 = trimesh.sample.sample_surface(mesh, cfg.surface_points, seed=seed)[:2]
        x1 = np.repeat(np.asarray(x1, dtype=np.float64), cfg.directions_per_point, axis=0)
        n1 = -caster.face_normals[np.repeat(face1, cfg.directions_per_point)]
        v = cone_directions(rng, n1, mu)
        t, face2 = caster.first_hits(x1 + RAY_OFFSET * v, v)
        ok = (face2 >= 0) & np.isfinite(t)
        with np.errstate(invalid="ignore"):  # missed rays (t = inf) give NaN, masked by ok
            x2 = x1 + (t + RAY_OFFSET)[:, None] * v
            seg = x2 - x1
            width = np.linalg.norm(seg, axis=1)
            axes = seg / np.where(width > 0, width, 1.0)[:, None]
        n2 = -caster.face_normals[np.where(ok, face2, 0)]
        ok &= (width >= cfg.min_contact_dist) & (width <= max_width)
        ok &= is_antipodal(axes, n1, n2, mu)
        idx = np.flatnonzero(ok)
        found_c.append(0.5 * (x1[idx] + x2[idx]))
        found_a.append(axes[idx])
        found_w.append(width[idx])
        found_p.append(np.stack([x1[idx], x2[idx]], axis=1))
        n_found += len(idx)
        if n_found >= 3 * cfg.num_grasps:
            break
    if n_found == 0:
        log.info("no antipodal grasp found after %d rounds (mu %.2f, max width %.3f m)",
                 cfg.max_rounds, mu, max_width)
        return Grasps.empty()
    centers, axes = np.concatenate(found_c), np.concatenate(found_a)
    widths, contacts = np.concatenate(found_w), np.concatenate(found_p)
    order = rng.permutation(len(centers))
    keep = order[dedup(centers[order], axes[order], cfg.dedup_dist, cfg.dedup_alpha,
                       cfg.num_grasps)]
    return Grasps(centers[keep], axes[keep], widths[keep], contacts[keep])


def close_jaws(caster: MeshRayCaster, centers: np.ndarray, axes: np.ndarray,
               opening: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contacts where the two jaws touch the surface when they close along the grasp axis.

    centers, axes : (n, 3) in the object frame. The jaws close on the line ``c + s a`` from
    outside the object (a symmetric gripper centred off the object along its axis pushes it until
    both jaws touch), so each contact is the outermost surface point of the line on its side.
    Returns points (n, 2, 3) (jaw 0 on the ``-a`` side), inward unit normals (n, 2, 3) and
    ``valid`` (n,): both jaws touch a front face and the contacts are at most ``opening`` apart.
    """
    c = np.asarray(centers, dtype=np.float64)
    a = np.asarray(axes, dtype=np.float64)
    reach = (np.linalg.norm(c, axis=1) + float(np.linalg.norm(caster.vertices, axis=1).max())
             + 1e-3)[:, None]
    origins = np.concatenate([c - reach * a, c + reach * a])
    dirs = np.concatenate([a, -a])
    t, face = caster.first_hits(origins, dirs)
    hit = (face >= 0) & np.isfinite(t)
    n_out = caster.face_normals[np.where(hit, face, 0)]
    front = np.einsum("ij,ij->i", n_out, dirs) < 0
    points = origins + np.where(hit, t, 0.0)[:, None] * dirs
    n = len(c)
    pts = np.stack([points[:n], points[n:]], axis=1)
    nrm = np.stack([-n_out[:n], -n_out[n:]], axis=1)
    span = np.einsum("ij,ij->i", pts[:, 1] - pts[:, 0], a)
    valid = hit[:n] & hit[n:] & front[:n] & front[n:] & (span > 0) & (span <= opening)
    return pts, nrm, valid
