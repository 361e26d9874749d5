"""Training the GQ-CNN with angular bins (:mod:`gqcnn.dense`) on a dataset whose crops are cut as
the image lies (``dexgen recrop SRC OUT --no-rotate``): each row's axis angle picks the output
channel its label trains (binary cross-entropy on that channel alone), with Dex-Net's
augmentation (a flip negates the angle), Adam, checkpoints and resume, and the validation
split's loss, accuracy and ROC AUC of the rows' own channels.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
import torch.nn.functional as F

from dexgen.common.config import (
    AT_LEAST_ONE,
    NON_NEGATIVE,
    POSITIVE,
    Range,
    dump_config,
    to_dict,
)
from dexgen.common.files import output_dir
from dexgen.common.progress import progress_bar
from dexgen.dataset.setups import dataset_setup
from dexgen.dataset.shards import dataset_meshes
from dexgen.dataset.unit import dataset_config
from dexgen.grasps.labels import dataset_labels
from gqcnn.data import AugmentConfig, ShardDataset, augment, normalization
from gqcnn.dense import KIND, AngularModel, angle_bins, build_angular, normalise
from gqcnn.train import resume_checkpoint, save_checkpoint, write_history

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AngularTrainConfig:
    """A training run of the angular GQ-CNN."""

    kind: str = KIND
    variant: str = "small"
    #: Angle bins over half a turn (Dex-Net 4.0: 16).
    bins: Annotated[int, Range(ge=1, le=180)] = 16
    epochs: Annotated[int, Range(ge=1, le=100_000)] = 8
    batch_size: Annotated[int, AT_LEAST_ONE] = 128
    lr: Annotated[float, POSITIVE] = 0.001
    weight_decay: Annotated[float, NON_NEGATIVE] = 0.0
    require_collision_free: bool = True
    seed: Annotated[int, NON_NEGATIVE] = 0
    threads: Annotated[int, Range(ge=0, le=1024)] = 0
    max_shards_in_memory: Annotated[int, AT_LEAST_ONE] = 2
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    #: Only the rows of this grasp source (0 mesh-sampled, 1 the image sampler's); None: all.
    grasp_source: Annotated[int | None, Range(ge=0, le=1)] = None
    #: Fine-tuning: start from this angular model's weights and normalisation (same variant
    #: and bins).
    init_from: str | None = None

    def __post_init__(self) -> None:
        if self.kind != KIND:
            raise ValueError(f"kind must be {KIND!r} for an angular run, got {self.kind!r}")


def _datasets(cfg: AngularTrainConfig, dataset_dir) -> tuple[ShardDataset, ShardDataset]:
    kw = dict(require_collision_free=cfg.require_collision_free, seed=cfg.seed,
              max_shards=cfg.max_shards_in_memory, angles=True, source=cfg.grasp_source)
    return (ShardDataset(dataset_dir, "train", **kw),
            ShardDataset(dataset_dir, "validation", **kw))


def _logits(model: AngularModel, b) -> tuple[torch.Tensor, torch.Tensor]:
    """The logits of each row's own angle bin (B,) and its label (B,) float."""
    im, z = normalise(model.norm, b.images, b.depths)
    out = model.net(im, z)
    k = torch.from_numpy(angle_bins(b.angles, model.net.bins))
    return out.gather(1, k[:, None])[:, 0], torch.from_numpy(b.labels.astype(np.float32))


@torch.no_grad()
def evaluate_angular(model: AngularModel, ds: ShardDataset, batch: int = 2048) -> dict:
    """Loss, accuracy (at 0.5) and ROC AUC of the rows' own channels over a split."""
    from sklearn.metrics import roc_auc_score

    model.net.eval()
    logit, label = [], []
    for b in ds.batches(batch):
        lg, y = _logits(model, b)
        logit.append(lg.numpy())
        label.append(y.numpy())
    lg, y = np.concatenate(logit), np.concatenate(label)
    loss = float(F.binary_cross_entropy_with_logits(torch.from_numpy(lg), torch.from_numpy(y)))
    auc = float(roc_auc_score(y, lg)) if 0 < y.mean() < 1 else float("nan")
    return {"val_loss": loss, "val_accuracy": float(((lg > 0) == (y > 0.5)).mean()),
            "val_auc": auc, "val_rows": int(len(y))}


def train_angular(cfg: AngularTrainConfig, dataset_dir: str | Path, model_dir: str | Path,
                  resume: bool = False, stop_after_epoch: int | None = None) -> list[dict]:
    """Train (or resume) into ``model_dir``; returns the per-epoch history."""
    out = output_dir(model_dir, "model folder", create=False)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    train_ds, val_ds = _datasets(cfg, dataset_dir)
    where = f"{dataset_dir}/manifest.json"
    crops = dataset_config(train_ds.manifest, where).projection
    if crops.rotate:
        raise ValueError(f"{where}: its crops are turned to the grasp axis; the angular "
                         "network trains on crops cut as the image lies (dexgen recrop SRC "
                         "OUT --no-rotate)")
    if not len(train_ds):
        raise ValueError(f"{dataset_dir}: the training split is empty")
    torch.manual_seed(cfg.seed)
    net = build_angular(cfg.variant, cfg.bins, crops.out_size)
    if cfg.init_from is not None:
        start = AngularModel.load(cfg.init_from)
        if (start.variant, start.net.bins, start.crop_size, start.net.im_size) != (
                cfg.variant, cfg.bins, crops.crop_size, crops.out_size):
            raise ValueError(f"{cfg.init_from}: a {start.variant!r} network with "
                             f"{start.net.bins} bins on {start.crop_size} -> "
                             f"{start.net.im_size} px crops; this run is {cfg.variant!r} with "
                             f"{cfg.bins} bins on {crops.crop_size} -> {crops.out_size} px")
        net.load_state_dict(start.net.state_dict())
        norm = start.norm
    else:
        norm = normalization(train_ds)
    model = AngularModel(net, cfg.variant, norm, crops.crop_size)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / "checkpoint.pt"
    history: list[dict] = []
    start = 0
    if resume and ckpt.exists():
        history, start, _ = resume_checkpoint(ckpt, AngularTrainConfig, cfg, net, opt)
    dump_config(cfg, out / "config.yaml")
    for epoch in range(start, cfg.epochs):
        rng = np.random.default_rng([cfg.seed, epoch])
        net.train()
        t0, total, n = time.perf_counter(), 0.0, 0
        bar = progress_bar(total=-(-len(train_ds) // cfg.batch_size),
                           desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="batch")
        for b in train_ds.batches(cfg.batch_size, rng, drop_last=True):
            lg, y = _logits(model, augment(b, rng, cfg.augment))
            loss = F.binary_cross_entropy_with_logits(lg, y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(y)
            n += len(y)
            bar.update(1)
            bar.set_postfix(loss=f"{total / max(n, 1):.4f}")
        bar.close()
        row = {"epoch": epoch + 1, "train_loss": total / max(n, 1),
               "seconds": time.perf_counter() - t0, **evaluate_angular(model, val_ds)}
        history.append(row)
        log.info("epoch %d: train loss %.4f, validation AUC %.3f", epoch + 1, row["train_loss"],
                 row["val_auc"])
        save_checkpoint(ckpt, {"config": to_dict(cfg), "model": net.state_dict(),
                               "optimizer": opt.state_dict(), "history": history,
                               "epoch": epoch + 1})
        write_history(out / "history.csv", history)
        if stop_after_epoch is not None and epoch + 1 >= stop_after_epoch:
            return history
    net.eval()
    manifest = train_ds.manifest
    model.save(out, {"config": to_dict(cfg), "dataset": str(dataset_dir),
                     "labels": to_dict(dataset_labels(manifest, where)),
                     "setup": dataset_setup(manifest, where),
                     "training_meshes": dataset_meshes(manifest),
                     "validation": history[-1] if history else {}})
    return history
