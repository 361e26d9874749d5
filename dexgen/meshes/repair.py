"""Mesh repair: one closed, outward-wound solid from a triangle soup, or the reason it cannot
be one (:class:`MeshError`). Holes are filled only where the fill is not a guess about the
volume (:func:`hole_volume_bound`)."""

from __future__ import annotations

import logging

import numpy as np
import trimesh

log = logging.getLogger(__name__)

#: A mesh thinner than this fraction of its largest extent is flat (degenerate).
MIN_EXTENT = 1e-6


class MeshError(ValueError):
    """A mesh cannot be used; the message says why."""


def _union_bodies(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Union of the watertight bodies of a multi-body mesh (manifold3d), or the mesh as it is."""
    bodies = mesh.split(only_watertight=False)
    if len(bodies) <= 1 or not all(b.is_watertight for b in bodies):
        return mesh
    try:
        merged = trimesh.boolean.union(bodies, engine="manifold")
    except Exception as exc:  # noqa: BLE001 - a failed Boolean keeps the concatenation
        log.debug("union of %d bodies failed: %s", len(bodies), exc)
        return mesh
    return merged if merged.is_watertight and merged.volume > 0 else mesh


def clean_mesh(mesh: trimesh.Trimesh, max_hole_edges: int = 64,
               max_fill_volume: float = 0.02) -> trimesh.Trimesh:
    """Repair a mesh into one closed, outward-wound solid, or raise :class:`MeshError`.

    Merges duplicate vertices, drops degenerate and duplicate faces, fills holes of at most
    ``max_hole_edges`` boundary edges (refused when the fill could change the volume by more
    than ``max_fill_volume`` of it, see :func:`hole_volume_bound`), fixes the winding and the
    normals, unions overlapping bodies.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if len(v) == 0:
        raise MeshError("no vertices")
    if not np.all(np.isfinite(v)):
        raise MeshError(f"{int((~np.isfinite(v)).any(axis=1).sum())} vertices are NaN or infinite")
    m = trimesh.Trimesh(vertices=v, faces=np.asarray(mesh.faces), process=True, validate=True)
    m.update_faces(m.unique_faces())
    m.update_faces(m.nondegenerate_faces())
    m.remove_unreferenced_vertices()
    if len(m.faces) < 4:
        raise MeshError(f"degenerate: {len(m.faces)} non-degenerate faces")
    if float(m.extents.min()) < MIN_EXTENT * max(float(m.extents.max()), 1e-300):
        raise MeshError(f"degenerate: flat, extents {np.round(m.extents, 9).tolist()}")
    loops: list[np.ndarray] = []
    if not m.is_watertight:
        loops = _fill_small_holes(m, max_hole_edges)
    trimesh.repair.fix_winding(m)
    trimesh.repair.fix_inversion(m)
    if not m.is_watertight:
        raise MeshError("open surface: holes larger than max_hole_edges or non-manifold edges, "
                        "cannot be closed for ray casting and stable poses")
    m = _union_bodies(m)
    if m.volume <= 0:
        raise MeshError(f"degenerate: non-positive volume {m.volume:.3g}")
    if loops:
        bound = sum(hole_volume_bound(p) for p in loops) / float(m.volume)
        if bound > max_fill_volume:
            raise MeshError(f"open surface: its {len(loops)} hole(s) are not flat, and the "
                            f"ways of filling them differ by up to {100 * bound:.1f} % of the "
                            f"volume (max_fill_volume {100 * max_fill_volume:g} %)")
        if bound > 0:
            log.warning("filled %d hole(s); the fill could change the volume by up to %.2f %%",
                        len(loops), 100 * bound)
    return m


def hole_volume_bound(p: np.ndarray) -> float:
    """An upper bound on how much the ways of filling a hole with boundary points p (N, 3)
    differ in enclosed volume: every fill made of triangles on these points lies inside their
    convex hull, whose volume this is (0 for a flat hole; a quad's two fills differ by
    exactly its tetrahedron)."""
    from scipy.spatial import ConvexHull, QhullError

    q = p - p.mean(axis=0)
    if len(p) < 4 or np.linalg.svd(q, compute_uv=False)[-1] <= 1e-9 * max(np.abs(q).max(), 1e-300):
        return 0.0
    try:
        return float(ConvexHull(q).volume)
    except QhullError:
        return 0.0


def _fill_small_holes(m: trimesh.Trimesh, max_hole_edges: int) -> list[np.ndarray]:
    """Fill boundary loops of at most ``max_hole_edges`` edges (in place), else raise.
    Returns the points (N, 3) of each loop."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    unique, counts = np.unique(m.edges_sorted, axis=0, return_counts=True)
    boundary = unique[counts == 1]
    if len(boundary) == 0:
        return []
    n = len(m.vertices)
    adj = coo_matrix((np.ones(len(boundary)), (boundary[:, 0], boundary[:, 1])), shape=(n, n))
    _, labels = connected_components(adj, directed=False)
    sizes = np.bincount(labels[boundary[:, 0]])
    if sizes.max() > max_hole_edges:
        raise MeshError(f"open surface: a hole with {int(sizes.max())} boundary edges "
                        f"(limit {max_hole_edges}) cannot be closed")
    trimesh.repair.fill_holes(m)
    ends = labels[boundary[:, 0]]
    return [m.vertices[np.unique(boundary[ends == k])] for k in np.unique(ends)]
