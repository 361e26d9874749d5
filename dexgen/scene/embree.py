"""One Embree (``embreex``) scene of a mesh in its object frame, with the mesh's float64 planes.

:class:`EmbreeMesh` is the one place that builds a BVH: the depth renderer
(:class:`dexgen.scene.render.DepthRenderer`) and the ray caster
(:class:`dexgen.scene.raycast.MeshRayCaster`)
both compose it, so one object passed to both builds one scene.

Precision: Embree works in float32, so its hit distance carries an error of ~1e-7 relative (and
more for grazing rays). Callers refine each hit in float64 on the plane of the triangle Embree
reports, ``n . p = w`` with the outward *unit* normal ``n`` and ``w = n . v0``
(:attr:`EmbreeMesh.planes`): ``t = (w - n . o) / (n . d)``, exact to rounding on flat faces. The
refined distance is trusted only where it agrees with Embree's (:func:`accept_refined`, one rule for
every caller); elsewhere (grazing rays, degenerate faces, whose zero normal gives NaN) Embree's
distance is kept (:func:`choose_refined`).

An Embree scene cannot be pickled: an :class:`EmbreeMesh` pickles by its mesh and rebuilds the
scene when it is loaded (for process pools).
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

log = logging.getLogger(__name__)

#: A refined (float64 plane) hit distance t is trusted when it agrees with Embree's float32
#: ``t_embree`` to ``REFINE_RTOL`` relative, measured against at least ``REFINE_MIN_T`` (metres):
#: ``|t - t_embree| <= REFINE_RTOL * max(t_embree, REFINE_MIN_T)``. The floor keeps hits a few
#: micrometres from the ray origin (contacts cast from just inside a surface) refined, where
#: Embree's absolute error (~1e-8 m at the origins' float32 rounding) is no longer small relative.
REFINE_RTOL = 1e-4
REFINE_MIN_T = 1e-3


def accept_refined(t: np.ndarray, t_embree: np.ndarray) -> np.ndarray:
    """Where the refined distances ``t`` (float64) agree with Embree's ``t_embree`` (float64,
    same shape): bool; False where ``t`` is NaN or infinite (a ray parallel to the plane, a
    degenerate face)."""
    return np.abs(t - t_embree) <= REFINE_RTOL * np.maximum(t_embree, REFINE_MIN_T)


def choose_refined(t: np.ndarray, t_embree: np.ndarray) -> np.ndarray:
    """``t`` where :func:`accept_refined`, else ``t_embree`` (float64; ``t`` is overwritten)."""
    t_embree = np.asarray(t_embree, dtype=np.float64)
    bad = ~accept_refined(t, t_embree)
    t[bad] = t_embree[bad]
    return t


def _validated(mesh) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise ValueError(f"mesh vertices must be (n, 3) with n > 0, got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ValueError(f"mesh faces must be (m, 3) with m > 0, got {faces.shape}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError("mesh faces index vertices out of range")
    if not np.all(np.isfinite(vertices)):
        raise ValueError("mesh vertices must be finite")
    return vertices, faces


class EmbreeMesh:
    """A mesh in its object frame O with its committed Embree scene and float64 face planes.

    Parameters
    ----------
    mesh : trimesh.Trimesh (or anything with ``vertices`` (n, 3) and ``faces`` (m, 3))
        The object, in its object frame (metres). Validated: non-empty, finite, faces in range.

    Attributes
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    planes : (m, 4) float64
        Per face the outward unit normal ``n`` (zero for a degenerate face) and the offset
        ``w = n . v0``: the face's points satisfy ``n . p = w``.
    scene : embreex.rtcore_scene.EmbreeScene
        The committed scene (float32 copy of the mesh); prefer :meth:`intersect`.
    """

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        self.vertices, self.faces = _validated(mesh)
        v0, v1, v2 = (self.vertices[self.faces[:, i]] for i in range(3))
        n = np.cross(v1 - v0, v2 - v0)
        length = np.linalg.norm(n, axis=1)
        n /= np.where(length > 0, length, 1.0)[:, None]
        self.planes = np.column_stack([n, np.einsum("ij,ij->i", n, v0)])
        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(self.scene, self.vertices.astype(np.float32), self.faces.astype(np.int32))
        # The scene is committed (BVH built) on the first run: do it now with one dummy ray.
        self.scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))
        log.debug("embree scene built: %d vertices, %d faces", len(self.vertices),
                  len(self.faces))

    @classmethod
    def of(cls, mesh: trimesh.Trimesh | EmbreeMesh) -> EmbreeMesh:
        """``mesh`` itself if it is an :class:`EmbreeMesh`, else a new one built from it."""
        return mesh if isinstance(mesh, cls) else cls(mesh)

    def __reduce__(self):
        # The Embree scene cannot be pickled: rebuild it from the mesh.
        return (type(self), (self.to_trimesh(),))

    def to_trimesh(self) -> trimesh.Trimesh:
        """The mesh (float64 vertices, unprocessed)."""
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def same_mesh(self, mesh: trimesh.Trimesh | EmbreeMesh) -> bool:
        """Whether ``mesh`` has exactly these vertices and faces."""
        return mesh is self or (
            np.array_equal(np.asarray(mesh.vertices, dtype=np.float64), self.vertices)
            and np.array_equal(np.asarray(mesh.faces), self.faces))

    @property
    def normals(self) -> np.ndarray:
        """(m, 3) float64 outward unit face normals (a view of :attr:`planes`)."""
        return self.planes[:, :3]

    @property
    def offsets(self) -> np.ndarray:
        """(m,) float64 plane offsets ``w = n . v0`` (a view of :attr:`planes`)."""
        return self.planes[:, 3]

    def intersect(self, origins: np.ndarray, directions: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Embree's first hits of the rays ``origins + t directions`` (object frame).

        origins, directions : (k, 3) float32 (strided or broadcast views are read as they are).
        Returns the face hit (k,) int32 (-1 for a miss) and Embree's float32 distance (k,) in
        units of ``|directions|`` (meaningless for a miss), both unrefined.
        """
        if origins.dtype != np.float32 or directions.dtype != np.float32:
            raise TypeError(f"origins and directions must be float32, got {origins.dtype}, "
                            f"{directions.dtype}")
        hits = self.scene.run(origins, directions, output=1)
        return hits["primID"], hits["tfar"]
