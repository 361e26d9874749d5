"""Training the volumetric network (:mod:`gqcnn.volume_net`) on a clutter dataset with volumes
(:mod:`gqcnn.volume_data`): Adam, batches of scenes (each with every grasp executed in it), a
quarter-turn augmentation, a checkpoint after every epoch (``--resume`` continues from it), and
per epoch the validation scenes' loss, quality ROC AUC and average precision, and for the grasps
that held the orientation error (degrees) and the width error (mm).

The model folder: ``volume_model.pt`` (weights), ``model.json`` (kind ``volumetric``, the
volume's geometry, the gripper's opening, the dataset, the config, the sha256 of the weights,
the training meshes), ``config.yaml``, ``history.csv``, ``checkpoint.pt``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch

from dexgen.common.config import (
    AT_LEAST_ONE,
    NON_NEGATIVE,
    POSITIVE,
    Range,
    dump_config,
    from_dict,
    to_dict,
)
from dexgen.common.files import atomic_path, output_dir, sha256_file, write_json
from dexgen.common.progress import progress_bar
from dexgen.dataset.shards import dataset_meshes
from gqcnn.train import resume_checkpoint, save_checkpoint, write_history
from gqcnn.volume_data import VIEW_CHOICES, SceneGrasps, VolumeDataset
from gqcnn.volume_net import (
    HALF_TURN_Z,
    VolumeGraspNet,
    at_voxels,
    network_input,
    quaternion_multiply,
    volume_loss,
)

log = logging.getLogger(__name__)

KIND = "volumetric"
WEIGHTS = "volume_model.pt"
META = "model.json"


@dataclass(frozen=True)
class VolumeTrainConfig:
    """A volumetric training run."""

    kind: str = KIND
    epochs: Annotated[int, Range(ge=1, le=100_000)] = 20
    #: Scenes (volumes) per batch; every grasp executed in them is in the batch.
    batch_scenes: Annotated[int, AT_LEAST_ONE] = 8
    lr: Annotated[float, POSITIVE] = 0.001
    weight_decay: Annotated[float, NON_NEGATIVE] = 0.0
    #: The network sees one view's volume ("1", VGN's setting) or all of a scene's fused.
    views: str = "1"
    #: Random quarter turns of each scene about the vertical.
    augment: bool = True
    width_scale: Annotated[float, NON_NEGATIVE] = 1.0
    channels: tuple[int, int, int] = (16, 32, 64)
    seed: Annotated[int, NON_NEGATIVE] = 0
    threads: Annotated[int, Range(ge=0, le=1024)] = 0

    def __post_init__(self) -> None:
        if self.kind != KIND:
            raise ValueError(f"kind must be {KIND!r} for a volumetric run, got {self.kind!r}")
        if self.views not in VIEW_CHOICES:
            raise ValueError(f"views must be one of {VIEW_CHOICES}, got {self.views!r}")


def _batch(ds: VolumeDataset, idx, rng: np.random.Generator | None
           ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    vols, scene, parts = [], [], []
    for b, k in enumerate(idx):
        tsdf, g = ds.sample(int(k), int(rng.integers(4)) if rng is not None else 0)
        vols.append(tsdf)
        scene.append(np.full(len(g), b))
        parts.append(g)
    g = SceneGrasps(*(np.concatenate([getattr(p, f) for p in parts]) for f in (
        "voxel", "quaternion", "width", "label")))
    x = network_input(torch.from_numpy(np.stack(vols)))
    return x, {"scene": torch.from_numpy(np.concatenate(scene)),
               "voxel": torch.from_numpy(g.voxel), "quaternion": torch.from_numpy(g.quaternion),
               "width": torch.from_numpy(g.width), "label": torch.from_numpy(g.label)}


def evaluate_split(net: VolumeGraspNet, ds: VolumeDataset, width_scale: float = 1.0,
                   batch_scenes: int = 8) -> dict:
    """Loss, quality AUC and AP, and the positives' orientation (deg) and width (mm) errors
    of ``net`` on a split, the grasps of every sample pooled."""
    from sklearn.metrics import average_precision_score, roc_auc_score

    net.eval()
    probs, labels, rot, width, loss_sum, n = [], [], [], [], 0.0, 0
    with torch.inference_mode():
        for start in range(0, len(ds), batch_scenes):
            x, t = _batch(ds, range(start, min(start + batch_scenes, len(ds))), None)
            logit, quat, w = at_voxels(net(x), t["scene"], t["voxel"])
            loss_sum += float(volume_loss(logit, quat, w, t["label"], t["quaternion"],
                                          t["width"], width_scale)) * len(logit)
            n += len(logit)
            probs.append(torch.sigmoid(logit).numpy())
            labels.append(t["label"].numpy())
            pos = t["label"] > 0
            d = (quat[pos] * t["quaternion"][pos]).sum(-1).abs().clamp(max=1.0)
            # the grasp or its half-turn about the approach, whichever is nearer
            qt = t["quaternion"][pos]
            flipped = quaternion_multiply(qt, qt.new_tensor(HALF_TURN_Z).expand_as(qt))
            d = torch.maximum(d, (quat[pos] * flipped).sum(-1).abs().clamp(max=1.0))
            rot.append(np.degrees(2 * np.arccos(d.numpy())))
            width.append((w[pos] - t["width"][pos]).abs().numpy() * ds.max_width * 1000)
    p, y = np.concatenate(probs) if probs else np.zeros(0), \
        np.concatenate(labels) if labels else np.zeros(0)
    both = len(np.unique(y)) == 2
    r, w = (np.concatenate(rot), np.concatenate(width)) if rot else (np.zeros(0),) * 2
    return {"loss": loss_sum / max(n, 1), "grasps": int(n), "positive_rate": float(y.mean())
            if n else float("nan"),
            "auc": float(roc_auc_score(y, p)) if both else float("nan"),
            "ap": float(average_precision_score(y, p)) if both else float("nan"),
            "accuracy": float(np.mean((p > 0.5) == (y > 0))) if n else float("nan"),
            "rotation_error_deg": float(np.median(r)) if len(r) else float("nan"),
            "width_error_mm": float(np.median(w)) if len(w) else float("nan")}


def save_volume_model(out: Path, net: VolumeGraspNet, meta: dict) -> None:
    """Write the weights (atomically) and ``model.json`` recording their sha256."""
    with atomic_path(out / WEIGHTS) as tmp:
        torch.save(net.state_dict(), tmp)
    write_json(out / META, {**meta, "kind": KIND, "weights": WEIGHTS,
                            "weights_sha256": sha256_file(out / WEIGHTS)})


def train_volume(cfg: VolumeTrainConfig, dataset_dir: str | Path, model_dir: str | Path,
                 resume: bool = False, stop_after_epoch: int | None = None) -> list[dict]:
    """Train (or resume) into ``model_dir``; returns the per-epoch history."""
    out = output_dir(model_dir, "model folder", create=False)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    train_ds = VolumeDataset(dataset_dir, "train", cfg.views)
    val_ds = VolumeDataset(dataset_dir, "validation", cfg.views)
    if not len(train_ds):
        raise ValueError(f"{dataset_dir}: no training scene with executed grasps")
    torch.manual_seed(cfg.seed)
    net = VolumeGraspNet(cfg.channels)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / "checkpoint.pt"
    history: list[dict] = []
    start = 0
    if resume and ckpt.exists():
        history, start, _ = resume_checkpoint(ckpt, VolumeTrainConfig, cfg, net, opt)
    dump_config(cfg, out / "config.yaml")
    log.info("train %d samples (%.1f %% of grasps held), validation %d samples", len(train_ds),
             100 * train_ds.positive_rate(), len(val_ds))
    for epoch in range(start, cfg.epochs):
        net.train()
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, epoch]))
        order = rng.permutation(len(train_ds))
        t0, loss_sum, seen = time.perf_counter(), 0.0, 0
        steps = math.ceil(len(order) / cfg.batch_scenes)
        bar = progress_bar(steps, f"epoch {epoch + 1}/{cfg.epochs}", "batch", leave=False)
        for s in range(steps):
            x, t = _batch(train_ds, order[s * cfg.batch_scenes:(s + 1) * cfg.batch_scenes],
                          rng if cfg.augment else None)
            logit, quat, w = at_voxels(net(x), t["scene"], t["voxel"])
            loss = volume_loss(logit, quat, w, t["label"], t["quaternion"], t["width"],
                               cfg.width_scale)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            loss_sum += float(loss.detach()) * len(logit)
            seen += len(logit)
            bar.update(1)
            bar.set_postfix(loss=f"{loss_sum / max(seen, 1):.4f}")
        bar.close()
        seconds = time.perf_counter() - t0
        val = evaluate_split(net, val_ds, cfg.width_scale, cfg.batch_scenes) if len(val_ds) \
            else {}
        row = {"epoch": epoch + 1, "train_loss": loss_sum / max(seen, 1), "seconds": seconds,
               **{f"val_{k}": v for k, v in val.items()}}
        history.append(row)
        log.info("epoch %d: %s", epoch + 1, row)
        write_history(out / "history.csv", history)
        save_volume_model(out, net, {
            "config": to_dict(cfg), "dataset": str(dataset_dir),
            "tsdf": to_dict(train_ds.tsdf_cfg), "max_width": train_ds.max_width,
            "setup": train_ds.manifest.get("setup"), "epochs_done": epoch + 1,
            "training_meshes": dataset_meshes(train_ds.manifest),
            "validation": val})
        save_checkpoint(ckpt, {"model": net.state_dict(), "optimizer": opt.state_dict(),
                               "history": history, "epoch": epoch + 1, "config": to_dict(cfg)})
        if stop_after_epoch is not None and epoch + 1 >= stop_after_epoch:
            break
    return history


def load_volume_model(model_dir: str | Path) -> tuple[VolumeGraspNet, dict]:
    """The network of a volumetric model folder (its weights verified against model.json) and
    its model.json."""
    d = Path(model_dir)
    try:
        meta = json.loads((d / META).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{d / META}: cannot read the model ({exc})") from None
    if meta.get("kind") != KIND:
        raise ValueError(f"{d / META}: not a volumetric model (kind {meta.get('kind')!r})")
    weights = d / meta.get("weights", WEIGHTS)
    if not weights.exists() or sha256_file(weights) != meta.get("weights_sha256"):
        raise ValueError(f"{weights}: missing or not the weights model.json records")
    cfg = from_dict(VolumeTrainConfig, meta["config"], f"{d / META}: config")
    net = VolumeGraspNet(tuple(cfg.channels))
    net.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    return net.eval(), meta

