"""Truncated signed distance volumes fused from depth images (Curless and Levoy's running
average), over the clutter workspace. Pure functions of arrays.

The volume is a cube of side ``size`` (m) split into ``resolution`` voxels a side, its corner
at ``origin_W`` (by default the workspace's: centred on the world origin in x and y, standing
on the table, z >= 0). Voxel (i, j, k) has its centre at ``origin_W + (i + 1/2, j + 1/2,
k + 1/2) * voxel``, i along x_W, j along y_W, k along z_W.

Each view updates the voxels in front of its surface: the projective signed distance of a voxel
centre is the depth read at the pixel it projects to less the voxel's own camera z (positive in
front of the surface); where that is above ``-truncation`` the voxel takes it, divided by the
truncation and clipped to 1, into a weighted mean (weight 1 a view). Voxels no view has seen
keep weight 0 and value 0. Open3D's ``UniformTSDFVolume`` does the same; it does not install
here as a wheel alone (its binary needs the system's libusb and its requirements a web stack),
and this is the few vectorised lines it would replace.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from dexgen.common.config import POSITIVE, Range
from dexgen.common.transforms import invert
from dexgen.hardware.camera import Intrinsics


@dataclass(frozen=True)
class TSDFConfig:
    """The volume: a cube of side ``size`` (m), ``resolution`` voxels a side, the truncation
    distance ``truncation_voxels`` voxels (VGN: 0.30 m, 40 voxels, 4 voxels)."""

    size: Annotated[float, POSITIVE] = 0.30
    resolution: Annotated[int, Range(ge=2, le=512)] = 40
    truncation_voxels: Annotated[float, POSITIVE] = 4.0

    @property
    def voxel(self) -> float:
        """The voxel's side (m)."""
        return self.size / self.resolution

    @property
    def truncation(self) -> float:
        """The truncation distance (m)."""
        return self.truncation_voxels * self.voxel

    def origin_W(self) -> np.ndarray:
        """(3,) the volume's corner in the world frame: the workspace centred on the world
        origin in x and y, its floor the table plane z = 0."""
        return np.array([-self.size / 2, -self.size / 2, 0.0])


def voxel_centres(cfg: TSDFConfig, origin_W: np.ndarray | None = None) -> np.ndarray:
    """(R, R, R, 3) float64 — the world-frame centre of every voxel, indexed (i, j, k) along
    (x_W, y_W, z_W)."""
    o = cfg.origin_W() if origin_W is None else np.asarray(origin_W, dtype=np.float64)
    c = (np.arange(cfg.resolution) + 0.5) * cfg.voxel
    i, j, k = np.meshgrid(c, c, c, indexing="ij")
    return np.stack([i, j, k], axis=-1) + o


@functools.lru_cache(maxsize=8)
def _centres(cfg: TSDFConfig, origin_W: tuple[float, float, float]) -> tuple[np.ndarray, ...]:
    """The voxel centres' world x, y, z, each (R^3,) float64 in (i, j, k) order (cached)."""
    c = voxel_centres(cfg, np.array(origin_W)).reshape(-1, 3)
    return tuple(np.ascontiguousarray(c[:, a]) for a in range(3))


@dataclass
class TSDFVolume:
    """A fused volume: ``tsdf`` (R, R, R) float32 in [-1, 1] (signed distance / truncation,
    positive in front of the surface) and ``weight`` (R, R, R) float32 (views fused into each
    voxel; 0: never seen), over the cube of ``cfg`` with its corner at ``origin_W``."""

    cfg: TSDFConfig
    tsdf: np.ndarray
    weight: np.ndarray
    origin_W: np.ndarray

    @classmethod
    def empty(cls, cfg: TSDFConfig = TSDFConfig(),
              origin_W: np.ndarray | None = None) -> TSDFVolume:
        shape = (cfg.resolution,) * 3
        o = cfg.origin_W() if origin_W is None else np.asarray(origin_W, dtype=np.float64)
        return cls(cfg, np.zeros(shape, np.float32), np.zeros(shape, np.float32), o.copy())

    def integrate(self, depth: np.ndarray, intrinsics: Intrinsics, X_WC: np.ndarray) -> None:
        """Fuse one depth image (H, W) metres (0 or NaN: no reading) seen from camera pose
        X_WC (4, 4) with ``intrinsics``."""
        d = np.asarray(depth, dtype=np.float32)
        if d.ndim == 3 and d.shape[2] == 1:
            d = d[..., 0]
        if d.shape != (intrinsics.height, intrinsics.width):
            raise ValueError(f"depth image is {d.shape}, the intrinsics say "
                             f"{(intrinsics.height, intrinsics.width)}")
        d = np.where(np.isfinite(d) & (d > 0), d, 0.0)
        # camera-frame voxel centres, one coordinate at a time (a (n, 3) @ (3, 3) product goes
        # through BLAS threads, many times slower on a busy CPU)
        X_CW = invert(np.asarray(X_WC, dtype=np.float64))
        c = _centres(self.cfg, tuple(self.origin_W))
        x, y, z = (X_CW[r, 0] * c[0] + X_CW[r, 1] * c[1] + X_CW[r, 2] * c[2] + X_CW[r, 3]
                   for r in range(3))
        front = z > 1e-6
        zs = np.where(front, z, 1.0)
        u = np.rint(intrinsics.fx * x / zs + intrinsics.cx).astype(np.int64)
        v = np.rint(intrinsics.fy * y / zs + intrinsics.cy).astype(np.int64)
        inside = front & (u >= 0) & (u < intrinsics.width) & (v >= 0) & (v < intrinsics.height)
        read = np.zeros(len(z))
        read[inside] = d[v[inside], u[inside]]
        sdf = read - z
        trunc = self.cfg.truncation
        update = inside & (read > 0) & (sdf >= -trunc)
        value = np.minimum(sdf[update] / trunc, 1.0).astype(np.float32)
        tsdf, weight = self.tsdf.reshape(-1), self.weight.reshape(-1)
        w = weight[update]
        tsdf[update] = (tsdf[update] * w + value) / (w + 1.0)
        weight[update] = w + 1.0

    def signed_distance(self) -> np.ndarray:
        """(R, R, R) float32 — the fused signed distance in metres (clipped to the
        truncation; 0 where unseen)."""
        return self.tsdf * np.float32(self.cfg.truncation)

    def surface_voxels(self, band: float = 0.5) -> np.ndarray:
        """(n, 3) int64 — the seen voxels within ``band`` of the truncation of the surface
        (|tsdf| < band, weight > 0)."""
        return np.argwhere((np.abs(self.tsdf) < band) & (self.weight > 0))

    def voxel_of(self, p_W: np.ndarray) -> np.ndarray:
        """(n, 3) int64 — the voxel index holding each world point (n, 3) (may lie outside
        [0, R))."""
        q = (np.asarray(p_W, dtype=np.float64).reshape(-1, 3) - self.origin_W) / self.cfg.voxel
        return np.floor(q).astype(np.int64)


def fuse(depths: list[np.ndarray], intrinsics: Intrinsics, X_WCs: list[np.ndarray],
         cfg: TSDFConfig = TSDFConfig()) -> TSDFVolume:
    """One volume fused from depth images (each (H, W) metres) seen from the poses X_WC
    (4, 4) with ``intrinsics``."""
    if len(depths) != len(X_WCs) or not len(depths):
        raise ValueError(f"need one camera pose per depth image, got {len(depths)} images and "
                         f"{len(X_WCs)} poses")
    vol = TSDFVolume.empty(cfg)
    for depth, X_WC in zip(depths, X_WCs):
        vol.integrate(depth, intrinsics, X_WC)
    return vol


def tsdf_picture(vol: TSDFVolume, height: float = 0.02, scale: int = 8) -> np.ndarray:
    """(H, W, 3) uint8 BGR: two slices of a volume side by side, the horizontal one at
    ``height`` (m) above the volume's floor (seen from above, x_W to the right, y_W up) and the
    vertical one through the volume's middle along x_W (z_W up); red in front of the surface,
    blue behind, white at it, grey where no view reached; each voxel ``scale`` pixels."""
    import cv2

    R = vol.cfg.resolution
    k = int(np.clip(height / vol.cfg.voxel, 0, R - 1))
    panels = []
    for name, t, w in ((f"z = {height * 100:.1f} cm", vol.tsdf[:, :, k], vol.weight[:, :, k]),
                       ("y = middle", vol.tsdf[:, R // 2, :], vol.weight[:, R // 2, :])):
        # rows top to bottom: the second index falling (y_W or z_W up), columns along x_W
        t, w = np.flipud(t.T), np.flipud(w.T)
        a = np.clip(t, -1.0, 1.0)[..., None]
        white = np.ones(3)
        red, blue = np.array([40.0, 40.0, 220.0]) / 255, np.array([200.0, 80.0, 30.0]) / 255
        rgb = np.where(a > 0, white + a * (red - white), white - a * (blue - white))
        rgb[w == 0] = 0.55
        img = cv2.resize((rgb * 255).astype(np.uint8), (R * scale, R * scale),
                         interpolation=cv2.INTER_NEAREST)
        cv2.putText(img, name, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                    cv2.LINE_AA)
        panels.append(img)
    gap = np.full((R * scale, 6, 3), 255, np.uint8)
    return np.concatenate([panels[0], gap, panels[1]], axis=1)
