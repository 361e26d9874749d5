"""Grasp candidates in one depth image: the record the sampler and the policy pass around.

Image conventions (as :mod:`dexgen.grasps.project`): pixels as (row, col); the angle of a grasp
axis is
``atan2(axis_row, axis_col)`` (x right = col, y down = row) wrapped to (-pi/2, pi/2]; the grasp
depth is the camera z of the grasp centre (metres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dexgen.grasps.project import ImageGrasps
from dexgen.hardware.camera import Intrinsics

#: The per-candidate arrays of :class:`ImageCandidates`, in field order.
ARRAY_FIELDS = ("p1", "p2", "n1", "n2", "row", "col", "angle", "depth", "width")


@dataclass(frozen=True, eq=False)
class ImageCandidates:
    """``n`` grasp candidates in one image.

    p1, p2 : (n, 2) float64 — the jaw endpoints (contacts) as (row, col) pixels;
    n1, n2 : (n, 2) float64 — unit in-plane edge normals at p1, p2 as (row, col) components,
        pointing towards larger depth (zeros for resampled candidates, which have none);
    row, col : (n,) float64 — the centre pixel (p1 + p2) / 2;
    angle : (n,) float64 — the axis angle atan2(d_row, d_col) in (-pi/2, pi/2];
    depth : (n,) float64 — camera z of the grasp centre (m);
    width : (n,) float64 — the distance between the jaw endpoints at the grasp depth (m);
    num_edge_pixels, num_pairs — what the sampler found (edge pixels, antipodal pairs);
    smoothing_px — the Gaussian smoothing its edges were found with.
    """

    p1: np.ndarray
    p2: np.ndarray
    n1: np.ndarray
    n2: np.ndarray
    row: np.ndarray
    col: np.ndarray
    angle: np.ndarray
    depth: np.ndarray
    width: np.ndarray
    num_edge_pixels: int = 0
    num_pairs: int = 0
    smoothing_px: float = 0.0

    def __len__(self) -> int:
        return len(self.row)

    def take(self, idx: np.ndarray) -> ImageCandidates:
        """The candidates ``idx`` (an index array or a boolean mask)."""
        return ImageCandidates(self.p1[idx], self.p2[idx], self.n1[idx], self.n2[idx],
                               self.row[idx], self.col[idx], self.angle[idx], self.depth[idx],
                               self.width[idx], self.num_edge_pixels, self.num_pairs,
                               self.smoothing_px)

    def poses(self, intrinsics: Intrinsics) -> np.ndarray:
        """X_CG (n, 4, 4): the candidates as top-down grasps in the camera frame
        (:func:`grasp_pose`)."""
        if len(self) == 0:
            return np.zeros((0, 4, 4))
        return np.stack([grasp_pose(r, c, a, z, intrinsics) for r, c, a, z in
                         zip(self.row, self.col, self.angle, self.depth)])

    def image_grasps(self, intrinsics: Intrinsics, opening: float) -> ImageGrasps:
        """The dataset's image grasps (width in pixels: ``opening * fx / depth``)."""
        n = len(self)
        return ImageGrasps(np.arange(n), self.row.astype(np.float64),
                           self.col.astype(np.float64), self.angle.astype(np.float64),
                           self.depth.astype(np.float64), opening * intrinsics.fx / self.depth)


def empty_candidates(num_edge_pixels: int = 0, num_pairs: int = 0,
                     smoothing_px: float = 0.0) -> ImageCandidates:
    """No candidates: (0, 2) and (0,) float64 arrays, with the sampler's counts."""
    z2, z1 = np.zeros((0, 2)), np.zeros(0)
    return ImageCandidates(z2, z2, z2, z2, z1, z1, z1, z1, z1, num_edge_pixels, num_pairs,
                           smoothing_px)


def concat_candidates(parts: list[ImageCandidates]) -> ImageCandidates:
    """The candidates of ``parts`` (a non-empty list) one after the other; the counts
    (num_edge_pixels, num_pairs, smoothing_px) are left at zero."""
    return ImageCandidates(*(np.concatenate([getattr(p, n) for p in parts])
                             for n in ARRAY_FIELDS))


def grasp_pose(row: float, col: float, angle: float, depth: float,
               intrinsics: Intrinsics) -> np.ndarray:
    """X_CG (4, 4): a top-down grasp at pixel (row, col), image angle ``angle``, camera z
    ``depth``; x_G the closing axis, z_G = camera z (approach), y_G = z_G x x_G."""
    p_C = depth * np.array([(col - intrinsics.cx) / intrinsics.fx,
                            (row - intrinsics.cy) / intrinsics.fy, 1.0])
    # The image direction (cos a, sin a) in pixels is (cos a / fx, sin a / fy) in normalised
    # camera coordinates; with fx = fy it is (cos a, sin a).
    x_G = np.array([math.cos(angle) / intrinsics.fx, math.sin(angle) / intrinsics.fy, 0.0])
    x_G /= np.linalg.norm(x_G)
    z_G = np.array([0.0, 0.0, 1.0])
    X = np.eye(4)
    X[:3, 0], X[:3, 1], X[:3, 2], X[:3, 3] = x_G, np.cross(z_G, x_G), z_G, p_C
    return X
