"""Ray-cast depth images and object masks of one mesh on the table, with Embree (``embreex``).

Geometry
--------
A camera with intrinsics ``K`` casts one ray per pixel centre ``(u, v)`` (``u`` = column,
``v`` = row). In the camera frame the ray is ``p_C(t) = t * d_C`` with
``d_C = ((u - cx) / fx, (v - cy) / fy, 1)``: its z component is 1, so the ray parameter ``t`` of a
hit *is* the hit's camera z, which is what a depth image stores (metres, OpenCV camera frame:
x right, y down, z forward).

The Embree scene holds the mesh in its *object* frame and is built once. For a pose ``X_WO`` and a
camera ``X_WC`` the rays are moved into the object frame (``X_OC = X_WO^-1 X_WC``), so no pose ever
rebuilds the scene; rigid motions keep the ray parameter, so ``t`` is still camera z.

Precision: Embree works in float32 (~1e-7 relative error on its hit distance, more for grazing
rays). Each hit is therefore refined in float64 on the plane of the triangle Embree reports
(:mod:`dexgen.scene.embree`: the mesh's float64 unit-normal planes and the one rule, shared with
the ray
caster, for when the refined distance is trusted over Embree's). Here the plane is intersected
along the exact pixel ray in the camera frame (flat faces come out exact to rounding, ~1e-16 m).
Depth images are float32 by default (``dtype=np.float64`` keeps the float64 result).

The table is the world plane z = 0 (the world is the table frame, z up); it is intersected
analytically in float64, ``t = -o_W.z / d_W.z``, so table pixels are exact. An object hit nearer
than the table wins; the mask marks those pixels. Pixels whose ray hits nothing read depth 0.

Rays that cannot hit the object are not cast: the object's bounding box is projected into the
image and only the pixels inside that rectangle (plus one pixel of margin) go to Embree, the rest
take the table's depth. If a box corner lies behind the camera, every pixel is cast.

Embree's ``scene.run`` loops over the rays on the calling thread, holding the GIL; rendering is
single-threaded (Embree's BVH build may use its own threads, once, when the scene is committed),
so parallelism comes from processes (a renderer pickles by its mesh and rebuilds its scene).
One :class:`dexgen.scene.embree.EmbreeMesh` can serve a renderer and a ray caster (one BVH per
object).
``benchmarks/bench_render.py`` times it against the bare Embree call.
"""

from __future__ import annotations

import numpy as np
import trimesh

from dexgen.common.transforms import invert, transform_points
from dexgen.hardware.camera import Intrinsics
from dexgen.scene.embree import EmbreeMesh, choose_refined

# Margin in pixels around the projected bounding box of the object.
_CULL_MARGIN_PX = 1


def _check_pose(X: np.ndarray, name: str) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.shape != (4, 4):
        raise ValueError(f"{name} must be a (4, 4) pose, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError(f"{name} must be finite, got {X}")
    return X


class DepthRenderer:
    """Depth images of one mesh, from a cached Embree scene of the mesh in its object frame.

    Parameters
    ----------
    mesh : trimesh.Trimesh or dexgen.scene.embree.EmbreeMesh
        The object, in its object frame O (metres); an EmbreeMesh is used as it is (its scene
        is shared, not rebuilt).

    Examples
    --------
    >>> renderer = DepthRenderer(trimesh.creation.box((0.1, 0.1, 0.1)))
    >>> depth, mask = renderer.render(X_WO, X_WC, Intrinsics())  # doctest: +SKIP
    """

    def __init__(self, mesh: trimesh.Trimesh | EmbreeMesh):
        self._mesh = EmbreeMesh.of(mesh)
        lo, hi = self.vertices_O.min(axis=0), self.vertices_O.max(axis=0)
        self._corners_O = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                    for z in (lo[2], hi[2])])

    def __reduce__(self):
        # The Embree scene cannot be pickled; the EmbreeMesh pickles by its mesh (process pools).
        return (type(self), (self._mesh,))

    @property
    def scene(self) -> EmbreeMesh:
        """The mesh's committed Embree scene and planes (object frame), for callers that cast
        their own rays: ``MeshRayCaster(mesh, renderer.scene)`` shares the BVH."""
        return self._mesh

    @property
    def vertices_O(self) -> np.ndarray:
        """(n, 3) float64 vertices in the object frame."""
        return self._mesh.vertices

    @property
    def faces(self) -> np.ndarray:
        """(m, 3) int64 faces."""
        return self._mesh.faces

    def _cull_rect(self, X_CO: np.ndarray, intrinsics: Intrinsics) -> tuple[int, int, int, int]:
        """Pixel rectangle (row0, row1, col0, col1), half-open, that can see the object."""
        W, H = intrinsics.width, intrinsics.height
        corners_C = transform_points(X_CO, self._corners_O)
        if np.any(corners_C[:, 2] <= 1e-9):
            return 0, H, 0, W
        uv = intrinsics.project(corners_C)
        c0, r0 = np.floor(uv.min(axis=0)).astype(int) - _CULL_MARGIN_PX
        c1, r1 = np.ceil(uv.max(axis=0)).astype(int) + _CULL_MARGIN_PX + 1
        r0, r1 = min(max(int(r0), 0), H), min(max(int(r1), 0), H)
        c0, c1 = min(max(int(c0), 0), W), min(max(int(c1), 0), W)
        return r0, max(r1, r0), c0, max(c1, c0)

    def render_faces(self, X_WO: np.ndarray, X_WC: np.ndarray, intrinsics: Intrinsics,
                     table: bool = True, dtype: type = np.float32
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`render`, with the face seen at each pixel: (depth, mask, face (H, W) int64,
        -1 where no face of the mesh is the nearest surface)."""
        return self._render(X_WO, X_WC, intrinsics, table, dtype, True)

    def render(self, X_WO: np.ndarray, X_WC: np.ndarray, intrinsics: Intrinsics,
               table: bool = True, dtype: type = np.float32) -> tuple[np.ndarray, np.ndarray]:
        """Depth image and object mask of the mesh at ``X_WO`` seen by a camera at ``X_WC``.

        Parameters
        ----------
        X_WO : (4, 4) float64
            Object pose in the world (table frame, z up, table top z = 0).
        X_WC : (4, 4) float64
            Camera pose in the world (OpenCV camera frame: x right, y down, z forward).
        intrinsics : Intrinsics
            Pinhole intrinsics; one ray per pixel centre.
        table : bool
            Also render the table plane z = 0 (seen from either side).
        dtype : numpy float dtype
            Of the depth image; float32 (the dataset's) by default, float64 keeps the full
            precision of the computation (exact table depth, ~1e-12 m on flat faces).

        Returns
        -------
        depth : (H, W) ``dtype`` (float32)
            Camera z of the nearest surface in metres; 0 where the ray hits nothing.
        mask : (H, W) bool
            Pixels whose nearest surface is the object (nearer than the table).
        """
        return self._render(X_WO, X_WC, intrinsics, table, dtype, False)

    def _render(self, X_WO, X_WC, intrinsics, table, dtype, faces: bool):
        X_WO = _check_pose(X_WO, "X_WO")
        X_WC = _check_pose(X_WC, "X_WC")
        if not isinstance(intrinsics, Intrinsics):
            raise ValueError(f"intrinsics must be an Intrinsics, got {type(intrinsics).__name__}")
        if np.dtype(dtype) not in (np.float32, np.float64):
            raise ValueError(f"dtype must be float32 or float64, got {np.dtype(dtype)}")
        H, W = intrinsics.height, intrinsics.width
        # Normalised image coordinates of the pixel centres: d_C = (x[col], y[row], 1).
        x = (np.arange(W, dtype=np.float64) - intrinsics.cx) / intrinsics.fx
        y = (np.arange(H, dtype=np.float64) - intrinsics.cy) / intrinsics.fy

        mask = np.zeros((H, W), dtype=bool)
        face = np.full((H, W), -1, dtype=np.int64) if faces else None
        if table:
            # The world z of each ray, d_W.z = R_WC[2] . d_C = zx[col] + zy[row], and the ray
            # parameter (= camera z) where it meets z = 0. Only t in (0, inf) is a hit.
            zx, zy = X_WC[2, 0] * x, X_WC[2, 1] * y + X_WC[2, 2]
            dz_W = np.add.outer(zy, zx)
            # d_W.z is linear in (x, y): its sign over the image is decided by the 4 corners.
            corners = zy[[0, 0, -1, -1]] + zx[[0, -1, 0, -1]]
            if X_WC[2, 3] > 0 and corners.max() < 0:  # above the table, every ray goes down
                depth = np.empty((H, W), dtype=dtype)
                np.divide(-X_WC[2, 3], dz_W, out=depth)  # float64 division, rounded once
            else:
                depth = np.zeros((H, W), dtype=dtype)
                with np.errstate(divide="ignore", invalid="ignore"):
                    t_table = np.divide(-X_WC[2, 3], dz_W, out=dz_W)
                np.copyto(depth, t_table, where=(t_table > 0) & (t_table < np.inf))
        else:
            depth = np.zeros((H, W), dtype=dtype)

        X_OC = invert(X_WO) @ X_WC
        r0, r1, c0, c1 = self._cull_rect(invert(X_OC), intrinsics)
        if r1 <= r0 or c1 <= c0:
            return (depth, mask, face) if faces else (depth, mask)
        R_OC, o_O = X_OC[:3, :3], X_OC[:3, 3]
        # Ray directions in the object frame for the rectangle, component by component (each a
        # contiguous (h, w) plane; Embree reads the strided (n, 3) view): d_O = R_OC d_C.
        x_r, y_r = x[c0:c1], y[r0:r1]
        planes = np.empty((3, r1 - r0, c1 - c0), dtype=np.float32)
        for k in range(3):  # float32 terms: an all-float32 loop is ~2x faster than a casting one
            np.add.outer((R_OC[k, 1] * y_r + R_OC[k, 2]).astype(np.float32),
                         (R_OC[k, 0] * x_r).astype(np.float32), out=planes[k])
        d_O = planes.reshape(3, -1).T
        origins_O = np.broadcast_to(o_O.astype(np.float32), d_O.shape)
        prim, tfar = self._mesh.intersect(origins_O, d_O)

        hit = np.flatnonzero(prim >= 0)
        if len(hit) == 0:
            return (depth, mask, face) if faces else (depth, mask)
        # Row and column in the rectangle; floor((i + 0.5) / w) in float64 is exact here (i + 0.5
        # is never a multiple of w) and several times faster than integer divmod.
        rows = ((hit + 0.5) * (1.0 / (c1 - c0))).astype(np.int64)
        cols = hit - rows * (c1 - c0)
        x_hit, y_hit = x_r[cols], y_r[rows]
        t_obj = self._refine(prim[hit], tfar[hit], X_OC, x_hit, y_hit)
        pixel = (rows + r0) * W + (cols + c0)
        if table:
            with np.errstate(divide="ignore", invalid="ignore"):
                t_tab = -X_WC[2, 3] / (zy[rows + r0] + zx[cols + c0])
            near = (t_obj < t_tab) | ~(t_tab > 0)
            pixel, t_obj = pixel[near], t_obj[near]
            if faces:
                hit = hit[near]
        depth.ravel()[pixel] = t_obj  # depth and mask are contiguous: ravel() is a view
        mask.ravel()[pixel] = True
        if faces:
            face.ravel()[pixel] = prim[hit]
            return depth, mask, face
        return depth, mask

    def _refine(self, face: np.ndarray, tfar: np.ndarray, X_OC: np.ndarray, x: np.ndarray,
                y: np.ndarray) -> np.ndarray:
        """Hit distances (k,) float64 along the exact pixel rays d_C = (x, y, 1) (x, y: (k,)),
        from the float64 planes of the hit triangles ``face`` (k,) where they agree with
        Embree's ``tfar`` (k,) float32 (:func:`dexgen.scene.embree.choose_refined`).

        The plane n . p_O = w of a face, seen along the ray p_O = o_O + t R_OC d_C, is met at
        t = (w - n . o_O) / ((R_OC^T n) . d_C): n is taken into the camera frame per hit.
        """
        plane = np.take(self._mesh.planes, face, axis=0)  # (k, 4): n_O, w; take: ~10x [face]
        n_C = X_OC[:3, :3].T @ plane[:, :3].T  # (3, k): R_OC^T n_O, one contiguous row per axis
        t = plane[:, 3] - plane[:, :3] @ X_OC[:3, 3]
        den = n_C[0] * x
        den += n_C[1] * y
        den += n_C[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t /= den
        # Keep Embree's distance where the plane's disagrees (grazing rays, degenerate faces).
        return choose_refined(t, tfar)


def render_depth(mesh: trimesh.Trimesh, X_WO: np.ndarray, X_WC: np.ndarray,
                 intrinsics: Intrinsics, table: bool = True,
                 dtype: type = np.float32) -> tuple[np.ndarray, np.ndarray]:
    """One-off ``DepthRenderer(mesh).render(...)``: (depth (H, W) float32, mask (H, W) bool).

    Builds the Embree scene on every call; keep a :class:`DepthRenderer` to render many views.
    """
    return DepthRenderer(mesh).render(X_WO, X_WC, intrinsics, table=table, dtype=dtype)
