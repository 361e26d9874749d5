"""The volumetric network's training data: a clutter dataset made with ``scene.volume`` and
``scene.physics`` (:mod:`dexgen.dataset.scenes`), read as scenes.

A sample is one view of a scene (``views: 1``; VGN's single-view setting) or all its views fused
(``views: all``): the TSDF volume (views.h5 ``tsdf``, each view's alone, NaN where unseen;
several are fused as their seen-weighted mean, which is what fusing them together gives), and
every grasp executed in that scene's heap — the image sampler's and those drawn on the volume —
with its voxel (the grasp centre's), its world orientation (quaternion w, x, y, z), the jaws'
opening once closed over the gripper's, and its strict MuJoCo outcome. The split is the
dataset's scene split (each scene drawn from the objects of one split).

Augmentation: turns of the scene by a multiple of a quarter about the vertical axis through the
workspace centre (exact on the voxel grid of a centred square workspace); each grasp's voxel and
orientation turn with it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from dexgen.dataset.on_policy import NOT_EXECUTED, PHYSICS_SUCCESS
from dexgen.dataset.shards import VIEWS, read_manifest, verify_shard
from dexgen.dataset.unit import dataset_config

VIEW_CHOICES = ("1", "all")


@dataclass
class SceneGrasps:
    """The grasps of one scene: voxel (n, 3) int64, quaternion (n, 4) float32 (w, x, y, z),
    width (n,) float32 (the closed opening over the gripper's, clipped to [0, 1]), label (n,)
    float32 {0, 1}."""

    voxel: np.ndarray
    quaternion: np.ndarray
    width: np.ndarray
    label: np.ndarray

    def __len__(self) -> int:
        return len(self.label)


def fuse_views(tsdf: np.ndarray) -> np.ndarray:
    """(R, R, R) float32 — per-view volumes (V, R, R, R) (NaN unseen) fused: the mean over the
    views that saw each voxel, NaN where none did."""
    t = np.asarray(tsdf, dtype=np.float32)
    seen = ~np.isnan(t)
    count = seen.sum(axis=0)
    total = np.where(seen, t, 0.0).sum(axis=0)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan).astype(np.float32)


def quarter_turn(tsdf: np.ndarray, grasps: SceneGrasps, k: int) -> tuple[np.ndarray,
                                                                      SceneGrasps]:
    """The scene turned by k quarter turns (counter-clockwise seen from above) about the world
    z axis through the workspace centre: the volume (R, R, R) (i along x_W, j along y_W) and
    its grasps."""
    k = k % 4
    if k == 0:
        return tsdf, grasps
    R = tsdf.shape[0]
    turned = np.rot90(tsdf, k, axes=(0, 1))
    i, j = grasps.voxel[:, 0], grasps.voxel[:, 1]
    for _ in range(k):  # (x, y) -> (-y, x): voxel (i, j) -> (R - 1 - j, i)
        i, j = R - 1 - j, i
    voxel = np.stack([i, j, grasps.voxel[:, 2]], axis=1)
    half = k * np.pi / 4  # the turn as a quaternion about z, composed on the left
    rz = np.array([np.cos(half), 0.0, 0.0, np.sin(half)])
    q = grasps.quaternion.astype(np.float64)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    a, d = rz[0], rz[3]
    rotated = np.stack([a * w - d * z, a * x - d * y, a * y + d * x, a * z + d * w], axis=1)
    return (np.ascontiguousarray(turned),
            SceneGrasps(voxel, rotated.astype(np.float32), grasps.width, grasps.label))


class VolumeDataset:
    """The scenes of one split of a clutter dataset with volumes, each a (volume, grasps) sample
    per view (``views`` "1") or one per scene (``views`` "all")."""

    def __init__(self, dataset_dir: str | Path, split: str = "train", views: str = "1") -> None:
        if views not in VIEW_CHOICES:
            raise ValueError(f"views must be one of {VIEW_CHOICES}, got {views!r}")
        self.dir = Path(dataset_dir)
        self.manifest = read_manifest(self.dir)
        fields = self.manifest.get("fields", {})
        where = f"{self.dir}/manifest.json"
        if "scenes" not in self.manifest:
            raise ValueError(f"{where}: not a clutter dataset (no scenes); the volumetric "
                             "network trains on heaps (a dataset config's scene block)")
        if "grasp_pose_W" not in fields or PHYSICS_SUCCESS not in fields:
            raise ValueError(f"{where}: no volumes or no physical labels; make the dataset "
                             "with scene.volume and scene.physics")
        cfg = dataset_config(self.manifest, where)
        self.tsdf_cfg = cfg.scene.volume.tsdf
        self.max_width = cfg.labels.gripper.max_width
        scenes = [s["index"] for s in self.manifest["scenes"] if s["split"] == (
            "validation" if split == "validation" else "train")]
        with h5py.File(self.dir / VIEWS, "r") as f:
            scene_of_view = f["scene_labels"][()]
            self._tsdf = f["tsdf"][()]
        self.views = {s: np.flatnonzero(scene_of_view == s) for s in scenes}
        self.grasps = self._read_grasps(set(scenes))
        keep = [s for s in scenes if len(self.views[s]) and s in self.grasps]
        self.samples = ([(s, (int(v),)) for s in keep for v in self.views[s]] if views == "1"
                        else [(s, tuple(int(v) for v in self.views[s])) for s in keep])

    def _read_grasps(self, scenes: set[int]) -> dict[int, SceneGrasps]:
        parts: dict[str, list[np.ndarray]] = {}
        for entry in self.manifest["shards"]:
            with h5py.File(verify_shard(self.dir, entry), "r") as f:
                done = f[PHYSICS_SUCCESS][()] != NOT_EXECUTED
                for k in ("scene_labels", "grasp_pose_W", "physics_width", PHYSICS_SUCCESS):
                    parts.setdefault(k, []).append(f[k][()][done])
        cols = {k: np.concatenate(v) for k, v in parts.items()}
        cfg = self.tsdf_cfg
        p = cols["grasp_pose_W"][:, :3].astype(np.float64)
        origin = cfg.origin_W()
        voxel = np.floor((p - origin) / cfg.voxel).astype(np.int64)
        inside = np.all((voxel >= 0) & (voxel < cfg.resolution), axis=1)
        out = {}
        for s in scenes:
            m = (cols["scene_labels"] == s) & inside
            if m.any():
                out[s] = SceneGrasps(voxel[m], cols["grasp_pose_W"][m, 3:].astype(np.float32),
                                     np.clip(cols["physics_width"][m] / self.max_width, 0, 1
                                             ).astype(np.float32),
                                     (cols[PHYSICS_SUCCESS][m] == 1).astype(np.float32))
        return out

    def __len__(self) -> int:
        return len(self.samples)

    def sample(self, k: int, turns: int = 0) -> tuple[np.ndarray, SceneGrasps]:
        """Sample k: its volume (R, R, R) float32 (NaN unseen) and grasps, turned by
        ``turns`` quarter turns."""
        scene, views = self.samples[k]
        tsdf = (self._tsdf[views[0]].astype(np.float32) if len(views) == 1
                else fuse_views(self._tsdf[list(views)]))
        return quarter_turn(tsdf, self.grasps[scene], turns)

    def positive_rate(self) -> float:
        """The share of the split's grasps that held."""
        labels = np.concatenate([self.grasps[s].label for s, _ in self.samples]) \
            if self.samples else np.zeros(0)
        return float(labels.mean()) if len(labels) else float("nan")
