"""Streaming the HDF5 shards for training: splits, normalisation, augmentation, bounded memory.

* Splits (80/20 by default) from the dataset manifest: ``object`` (the manifest's object-wise
  split), ``pose`` (stable poses of an object, by a seeded hash) or ``image`` (rendered views);
  optionally only the rows of one ``grasp_source`` (mesh- or image-sampled; rows drawn on a
  clutter dataset's volumes, which have no crop, never), and training on
  only ``train_objects`` of the training objects (nested subsets, for scale studies).
* Batches stream shard by shard: each epoch visits the shards in a seeded order, holding at most
  ``max_shards`` of them in memory, and shuffles within that window, so a dataset larger than
  memory trains with bounded memory.
* Labels: :func:`dexgen.grasps.labels.is_positive` with the threshold of the dataset's own label
  config (its manifest), collision-free required unless disabled; or (``label="physics"``, datasets
  made with ``on_policy.physics``) the rows' MuJoCo outcomes ``physics_success``, only the rows
  a trial was run for, optionally with the share of each row's executions that held as a soft
  target (``soft_physics``).
* Augmentation (Dex-Net 2.0): image and grasp depth multiplied by alpha ~ Gamma(1000, 0.001),
  Gaussian-process noise (sigma 0.005 m, bandwidth sqrt(2) px) on half of the crops, random 180 deg
  rotations and flips (all keep the grasp axis horizontal and centred).
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import h5py
import numpy as np

from dexgen.common.config import FRACTION, NON_NEGATIVE, POSITIVE
from dexgen.dataset.on_policy import NOT_EXECUTED, PHYSICS_FRACTION, SOURCE_FIELD, VOLUME_SAMPLED
from dexgen.dataset.on_policy import PHYSICS_SUCCESS as PHYSICS_LABEL
from dexgen.dataset.shards import HAND_POSE, read_manifest, verify_shard
from dexgen.grasps.labels import dataset_labels, is_positive
from dexgen.scene.noise import gaussian_process_noise
from gqcnn.model import Normalization

SPLITS = ("object", "pose", "image")
#: What a row's label is: the analytic rule, or its MuJoCo outcome (:data:`PHYSICS_LABEL`).
LABELS = ("analytic", "physics")


@dataclass(frozen=True)
class Batch:
    """images (B, S, S) float32 metres, depths (B,) float32 metres, labels (B,) int64, the
    rows' robust epsilon (B,) float32, for soft physical labels targets (B,) float32 (the
    share of each row's MuJoCo executions that held) and, when asked for, the grasps' axis
    angles in the image (B,) float32 rad."""

    images: np.ndarray
    depths: np.ndarray
    labels: np.ndarray
    quality: np.ndarray
    targets: np.ndarray | None = None
    angles: np.ndarray | None = None


def training_subset(manifest: dict, count: int, seed: int, source: str = "dataset") -> np.ndarray:
    """Object indices (sorted) of ``count`` of a dataset's training-split objects, the first of
    a seeded permutation of them: a smaller count's objects are a subset of a larger's, and the
    validation objects are never among them (for training on a part of a dataset)."""
    train = np.array(sorted(o["index"] for o in manifest["objects"] if o["split"] == "train"))
    if not 1 <= count <= len(train):
        raise ValueError(f"{source}: train_objects must be 1..{len(train)} (its training "
                         f"objects), got {count}")
    perm = np.random.default_rng(np.random.SeedSequence([seed, 0x0B1EC7])).permutation(len(train))
    return np.sort(train[perm[:count]])


class ShardDataset:
    """The rows of one split of a dataset folder, streamed shard by shard."""

    #: Shards currently held in memory by any stream, and the most ever held (for tests).
    loaded_now = 0
    loaded_max = 0

    def __init__(self, dataset_dir: str | Path, split: str = "train", split_kind: str = "object",
                 require_collision_free: bool = True, validation_fraction: float = 0.2,
                 seed: int = 0, max_shards: int = 2, source: int | None = None,
                 train_objects: int | None = None, label: str = "analytic",
                 soft_physics: bool = False, angles: bool = False) -> None:
        if split not in ("train", "validation"):
            raise ValueError(f"split must be 'train' or 'validation', got {split!r}")
        if split_kind not in SPLITS:
            raise ValueError(f"split kind must be one of {SPLITS}, got {split_kind!r}")
        if label not in LABELS:
            raise ValueError(f"label must be one of {LABELS}, got {label!r}")
        self.dir = Path(dataset_dir)
        self.manifest = read_manifest(self.dir)
        #: "analytic" (the label rule on the stored robust epsilon) or "physics".
        self.physical = label == "physics"
        if self.physical and PHYSICS_LABEL not in self.manifest.get("fields", {}):
            raise ValueError(f"{self.dir}: no {PHYSICS_LABEL} field (a dataset made without "
                             "on_policy.physics), so it has no physical labels to train on")
        #: Batches carry the share of each row's MuJoCo executions that held as the target.
        self.soft_physics = soft_physics
        #: Batches carry the grasps' axis angles (a network with angular bins).
        self.angles = angles
        if soft_physics and not (self.physical and PHYSICS_FRACTION in self.manifest.get(
                "fields", {})):
            raise ValueError(f"{self.dir}: soft physical labels need label 'physics' and the "
                             f"{PHYSICS_FRACTION} field (a dataset made with "
                             "on_policy.physics_draws > 1)")
        #: The label threshold of the dataset (its label config, recorded in the manifest).
        self.threshold = dataset_labels(self.manifest, str(self.dir / "manifest.json")).threshold
        self.require_cf = require_collision_free
        self.max_shards = max(1, max_shards)
        self.files = [verify_shard(self.dir, s) for s in self.manifest["shards"]]
        val_objects = {o["index"] for o in self.manifest["objects"] if o["split"] == "validation"}
        subset = None
        if train_objects is not None and split == "train":
            subset = training_subset(self.manifest, train_objects, seed, str(self.dir))
        if source is not None and SOURCE_FIELD not in self.manifest.get("fields", {}):
            raise ValueError(f"{self.dir}: no {SOURCE_FIELD} field (a dataset without on-policy "
                             f"rows), so grasp_source {source} selects nothing")
        self.rows: list[np.ndarray] = []
        for path in self.files:
            with h5py.File(path, "r") as f:
                obj = f["obj_labels"][()]
                keep = f[SOURCE_FIELD][()] == source if source is not None else True
                if SOURCE_FIELD in f:  # grasps drawn on a volume have no image crop
                    keep = keep & (f[SOURCE_FIELD][()] != VOLUME_SAMPLED)
                if self.physical:
                    keep = keep & (f[PHYSICS_LABEL][()] != NOT_EXECUTED)
                if split_kind == "object":
                    val = np.isin(obj, list(val_objects))
                else:
                    key = f["pose_labels"][()] if split_kind == "pose" else f["image_labels"][()]
                    val = _hashed_fraction(obj, key, seed, split_kind) < validation_fraction
            if subset is not None:
                keep = keep & np.isin(obj, subset)
            self.rows.append(np.flatnonzero((val if split == "validation" else ~val) & keep))
        self.size = int(sum(len(r) for r in self.rows))

    def __len__(self) -> int:
        return self.size

    def _load(self, k: int) -> dict[str, np.ndarray]:
        rows = self.rows[k]
        with h5py.File(self.files[k], "r") as f:
            im = f["depth_ims_tf_table"][()][rows, :, :, 0]
            z = f["hand_poses"][()][rows, HAND_POSE["depth"]]
            q = f["robust_ferrari_canny"][()][rows]
            cf = f["collision_free"][()][rows] > 0
            held = f[PHYSICS_LABEL][()][rows] == 1 if self.physical else None
            frac = f[PHYSICS_FRACTION][()][rows] if self.soft_physics else None
            angle = f["hand_poses"][()][rows, HAND_POSE["angle"]] if self.angles else None
        label = (held if held is not None
                 else is_positive(q, cf if self.require_cf else None, self.threshold))
        out = {"images": im, "depths": z, "labels": label.astype(np.int64), "quality": q}
        if frac is not None:
            out["targets"] = frac.astype(np.float32)
        if angle is not None:
            out["angles"] = angle.astype(np.float32)
        return out

    def label_balance(self) -> float:
        """Fraction of positive rows."""
        pos = 0
        for k in range(len(self.files)):
            pos += int(self._load(k)["labels"].sum())
        return pos / self.size if self.size else float("nan")

    def batches(self, batch_size: int, rng: np.random.Generator | None = None,
                drop_last: bool = False) -> Iterator[Batch]:
        """Batches over the split: shards in a random order, a window of at most ``max_shards``
        shards in memory, shuffled within it; without ``rng`` the rows in shard order, those of
        ``files[0]`` at ``rows[0]`` first (what ``predict_split`` and tables read row by row
        from the shards rely on)."""
        order = rng.permutation(len(self.files)) if rng is not None else range(len(self.files))
        order = [k for k in order if len(self.rows[k])]
        carry: dict[str, np.ndarray] | None = None
        for start in range(0, len(order), self.max_shards):
            window = order[start:start + self.max_shards]
            parts = []
            try:
                for k in window:
                    ShardDataset.loaded_now += 1
                    ShardDataset.loaded_max = max(ShardDataset.loaded_max,
                                                  ShardDataset.loaded_now)
                    parts.append(self._load(k))
                if carry is not None and rng is None:  # the window before's last rows first
                    parts.insert(0, carry)
                elif carry is not None:
                    parts.append(carry)
                data = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
                del parts
                n = len(data["labels"])
                perm = rng.permutation(n) if rng is not None else np.arange(n)
                full = (n // batch_size) * batch_size
                for s in range(0, full, batch_size):
                    idx = perm[s:s + batch_size]
                    yield Batch(**{key: v[idx] for key, v in data.items()})
                rest = perm[full:]
                carry = {key: v[rest] for key, v in data.items()} if len(rest) else None
                del data
            finally:
                ShardDataset.loaded_now -= len(window)
        if carry is not None and not drop_last:
            yield Batch(**carry)


def collect(ds: ShardDataset, limit: int | None = None) -> tuple[np.ndarray, np.ndarray,
                                                                 np.ndarray]:
    """The first ``limit`` rows (all by default) of a split in shard order: images (n, S, S),
    depths (n,), labels (n,)."""
    limit = len(ds) if limit is None else limit
    ims, zs, ys, n = [], [], [], 0
    for b in ds.batches(8192):
        ims.append(b.images)
        zs.append(b.depths)
        ys.append(b.labels)
        n += len(b.labels)
        if n >= limit:
            break
    if not ims:
        raise ValueError(f"{ds.dir}: the split has no rows")
    return np.concatenate(ims)[:limit], np.concatenate(zs)[:limit], np.concatenate(ys)[:limit]


def _hashed_fraction(obj: np.ndarray, key: np.ndarray, seed: int, kind: str) -> np.ndarray:
    """A deterministic value in [0, 1) per (object, key) pair."""
    pairs = np.stack([obj.astype(np.int64), key.astype(np.int64)], axis=1)
    uniq, inv = np.unique(pairs, axis=0, return_inverse=True)
    vals = np.array([zlib.crc32(f"{kind}:{seed}:{a}:{b}".encode()) / 2**32 for a, b in uniq])
    return vals[inv.reshape(-1)]


def normalization(ds: ShardDataset, max_rows: int = 100_000,
                  relative: bool = False) -> Normalization:
    """Image and depth mean/std of (up to ``max_rows`` of) the training split, shard order; with
    ``relative`` the image statistics are those of the crops minus their grasp depths."""
    ims, zs, n = [], [], 0
    for b in ds.batches(4096):
        ims.append(b.images - b.depths[:, None, None] if relative else b.images)
        zs.append(b.depths)
        n += len(b.depths)
        if n >= max_rows:
            break
    im = np.concatenate(ims).astype(np.float64)
    z = np.concatenate(zs).astype(np.float64)
    return Normalization(float(im.mean()), float(im.std() + 1e-12), float(z.mean()),
                         float(z.std() + 1e-12), relative)


@dataclass(frozen=True)
class AugmentConfig:
    """Dex-Net 2.0's training-time augmentation."""

    enabled: bool = True
    gamma_shape: Annotated[float, POSITIVE] = 1000.0
    gamma_scale: Annotated[float, POSITIVE] = 0.001
    gp_prob: Annotated[float, FRACTION] = 0.5
    gp_sigma: Annotated[float, NON_NEGATIVE] = 0.005
    gp_bandwidth_px: Annotated[float, POSITIVE] = 1.4142135623730951
    rotate_flip: bool = True


def augment(batch: Batch, rng: np.random.Generator, cfg: AugmentConfig) -> Batch:
    """Augmented copy of a batch (images (B, S, S), depths (B,)); a flip of a crop with its
    angle (a crop not turned to the grasp axis) negates the angle, which is its axis's angle
    in the flipped crop (a half turn keeps it)."""
    if not cfg.enabled:
        return batch
    im = batch.images.astype(np.float32, copy=True)
    z = batch.depths.astype(np.float32, copy=True)
    n = len(z)
    alpha = rng.gamma(cfg.gamma_shape, cfg.gamma_scale, size=n).astype(np.float32)
    im *= alpha[:, None, None]
    z *= alpha
    noisy = np.flatnonzero(rng.uniform(size=n) < cfg.gp_prob)
    if len(noisy):
        im[noisy] += gaussian_process_noise(rng, (len(noisy), *im.shape[1:]), cfg.gp_sigma,
                                            cfg.gp_bandwidth_px).astype(np.float32)
    if cfg.rotate_flip:
        rot = rng.uniform(size=n) < 0.5
        im[rot] = im[rot, ::-1, ::-1]
        flip_lr = rng.uniform(size=n) < 0.5
        im[flip_lr] = im[flip_lr, :, ::-1]
        flip_ud = rng.uniform(size=n) < 0.5
        im[flip_ud] = im[flip_ud, ::-1, :]
        if batch.angles is not None:
            angles = np.where(flip_lr ^ flip_ud, -batch.angles, batch.angles)
            return dataclasses.replace(batch, images=im, depths=z,
                                       angles=angles.astype(np.float32))
    return dataclasses.replace(batch, images=im, depths=z)
