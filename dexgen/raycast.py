"""First hits of arbitrary rays on a mesh (Embree through embreex), refined in float64.

Used by the grasp code: antipodal sampling casts rays from a surface point through the object,
jaw closing casts rays along the grasp axis. The scene holds the mesh in its object frame and is
built once; hits are refined on the float64 plane of the triangle Embree reports (as in
:mod:`dexgen.render`).
"""

from __future__ import annotations

import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

_REFINE_RTOL = 1e-4


class MeshRayCaster:
    """Ray casting on one mesh in its object frame.

    mesh : a watertight trimesh.Trimesh (object frame O).
    scene : an Embree scene already built from the same mesh (e.g. ``DepthRenderer.scene``),
        so that one object never builds two BVHs.
    """

    def __init__(self, mesh: trimesh.Trimesh,
                 scene: rtcore_scene.EmbreeScene | None = None) -> None:
        self.vertices = np.asarray(mesh.vertices, dtype=np.float64)
        self.faces = np.asarray(mesh.faces, dtype=np.int64)
        v0, v1, v2 = (self.vertices[self.faces[:, i]] for i in range(3))
        n = np.cross(v1 - v0, v2 - v0)
        length = np.linalg.norm(n, axis=1)
        #: Outward unit normals (F, 3) of the faces and their plane offsets n . p = w.
        self.face_normals = n / np.where(length > 0, length, 1.0)[:, None]
        self.plane_offsets = np.einsum("ij,ij->i", self.face_normals, v0)
        if scene is None:
            scene = rtcore_scene.EmbreeScene()
            TriangleMesh(scene, self.vertices.astype(np.float32), self.faces.astype(np.int32))
            scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))
        self._scene = scene

    def __reduce__(self):
        return (type(self), (trimesh.Trimesh(self.vertices, self.faces, process=False),))

    def first_hits(self, origins: np.ndarray, directions: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Distance along each ray to its first hit and the face hit.

        origins, directions : (n, 3) float64, directions unit (object frame).
        Returns t (n,) float64 (inf where nothing is hit) and face (n,) int64 (-1 there).
        """
        o = np.asarray(origins, dtype=np.float64)
        d = np.asarray(directions, dtype=np.float64)
        if o.shape != d.shape or o.ndim != 2 or o.shape[1] != 3:
            raise ValueError(f"origins and directions must both be (n, 3), got {o.shape}, "
                             f"{d.shape}")
        t = np.full(len(o), np.inf)
        face = np.full(len(o), -1, dtype=np.int64)
        if len(o) == 0:
            return t, face
        hits = self._scene.run(o.astype(np.float32), d.astype(np.float32), output=1)
        idx = np.flatnonzero(hits["primID"] >= 0)
        f = hits["primID"][idx].astype(np.int64)
        t_e = hits["tfar"][idx].astype(np.float64)
        n = self.face_normals[f]
        denom = np.einsum("ij,ij->i", n, d[idx])
        with np.errstate(divide="ignore", invalid="ignore"):
            t_r = (self.plane_offsets[f] - np.einsum("ij,ij->i", n, o[idx])) / denom
        good = np.isfinite(t_r) & (np.abs(t_r - t_e) <= _REFINE_RTOL * np.maximum(t_e, 1e-3))
        t[idx] = np.where(good, t_r, t_e)
        face[idx] = f
        return t, face
