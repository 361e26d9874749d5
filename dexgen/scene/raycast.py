"""First hits of arbitrary rays on a mesh (Embree through embreex), refined in float64.

Used by the grasp code: antipodal sampling casts rays from a surface point through the object,
jaw closing casts rays along the grasp axis. The scene holds the mesh in its object frame and is
built once (:class:`dexgen.scene.embree.EmbreeMesh`, which a
:class:`dexgen.scene.render.DepthRenderer` of the
same mesh can share); hits are refined on the float64 plane of the triangle Embree reports, under
the same rule as the renderer's (:func:`dexgen.scene.embree.choose_refined`).
"""

from __future__ import annotations

import numpy as np
import trimesh

from dexgen.scene.embree import EmbreeMesh, choose_refined


class MeshRayCaster:
    """Ray casting on one mesh in its object frame.

    mesh : a watertight trimesh.Trimesh (object frame O), or an EmbreeMesh of it.
    scene : the :class:`dexgen.scene.embree.EmbreeMesh` of the same mesh (e.g.
        ``DepthRenderer(mesh).scene``), so that one object never builds two BVHs.
    """

    def __init__(self, mesh: trimesh.Trimesh | EmbreeMesh,
                 scene: EmbreeMesh | None = None) -> None:
        if scene is None:
            scene = EmbreeMesh.of(mesh)
        elif not isinstance(scene, EmbreeMesh):
            raise TypeError(f"scene must be a dexgen.scene.embree.EmbreeMesh "
                            f"(DepthRenderer.scene), "
                            f"got {type(scene).__name__}")
        elif not scene.same_mesh(mesh):
            raise ValueError("scene was built from another mesh")
        self.scene = scene
        self.vertices = scene.vertices
        self.faces = scene.faces
        #: Outward unit normals (F, 3) of the faces and their plane offsets n . p = w.
        self.face_normals = scene.normals
        self.plane_offsets = scene.offsets

    def __reduce__(self):
        # The EmbreeMesh pickles by its mesh and rebuilds its scene.
        return (type(self), (self.scene,))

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
        prim, tfar = self.scene.intersect(o.astype(np.float32), d.astype(np.float32))
        idx = np.flatnonzero(prim >= 0)
        f = prim[idx].astype(np.int64)
        n = self.face_normals[f]
        denom = np.einsum("ij,ij->i", n, d[idx])
        with np.errstate(divide="ignore", invalid="ignore"):
            t_r = (self.plane_offsets[f] - np.einsum("ij,ij->i", n, o[idx])) / denom
        t[idx] = choose_refined(t_r, tfar[idx])
        face[idx] = f
        return t, face
