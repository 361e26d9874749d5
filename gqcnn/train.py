"""Training a GQ-CNN with Dex-Net 2.0's recipe, checkpoints and resume.

SGD with momentum 0.9, base learning rate 0.01 decayed by 0.95 every ``decay_epochs`` (0.66) of an
epoch (staircase), L2 weight decay 5e-4, batch 64, cross-entropy on the dataset's own label
(robust epsilon above the threshold of its label config, and collision-free) or its MuJoCo
outcome (``label: physics``). Every epoch draws its shard order and its augmentation from
``SeedSequence([seed, epoch, ...])`` and the weights start from ``torch.manual_seed(seed)``, so
a run resumed from the checkpoint of epoch k ends with the same weights as an uninterrupted one.
The model directory holds ``model.pt`` / ``model.json`` (weights, variant, normalisation),
``config.yaml`` (the resolved config), ``history.csv`` (per-epoch metrics), ``checkpoint.pt``
(the last epoch's full state) and ``baseline_logistic.json``, the logistic-regression baseline
fitted on the same training split when training ends.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, ClassVar

import numpy as np
import torch
from torch import nn

from dexgen.common.config import (
    AT_LEAST_ONE,
    NON_NEGATIVE,
    POSITIVE,
    ConfigError,
    Range,
    dump_config,
    from_dict,
    to_dict,
)
from dexgen.common.files import atomic_path, output_dir
from dexgen.common.progress import progress_bar
from dexgen.dataset.setups import dataset_setup
from dexgen.dataset.shards import dataset_meshes
from dexgen.dataset.unit import dataset_config
from dexgen.grasps.labels import dataset_labels
from gqcnn.baseline import BASELINE_FILE, GRID, fit_baseline
from gqcnn.cpu import tune_cpu
from gqcnn.data import LABELS, AugmentConfig, ShardDataset, augment, normalization
from gqcnn.model import GraspQualityModel, Normalization, build_model, network_inputs

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfig:
    """A training run (Dex-Net 2.0 recipe by default)."""

    variant: str = "small"
    epochs: Annotated[int, Range(ge=1, le=100_000)] = 10
    batch_size: Annotated[int, Range(ge=1, le=1_000_000)] = 64
    base_lr: Annotated[float, POSITIVE] = 0.01
    momentum: Annotated[float, Range(ge=0.0, lt=1.0)] = 0.9
    decay_rate: Annotated[float, Range(gt=0.0, le=1.0)] = 0.95
    decay_epochs: Annotated[float, POSITIVE] = 0.66
    weight_decay: Annotated[float, NON_NEGATIVE] = 0.0005
    require_collision_free: bool = True
    split: str = "object"
    validation_fraction: Annotated[float, Range(gt=0.0, lt=1.0)] = 0.2
    seed: Annotated[int, NON_NEGATIVE] = 0
    #: "auto" (bf16 autocast when the CPU has AMX or AVX-512 BF16), "bf16" or "fp32".
    precision: str = "auto"
    threads: Annotated[int, Range(ge=0, le=1024)] = 0
    max_shards_in_memory: Annotated[int, AT_LEAST_ONE] = 2
    max_train_samples_per_epoch: Annotated[int, NON_NEGATIVE] = 0
    #: Training rows (shard order) that the logistic-regression baseline is fitted on.
    baseline_rows: Annotated[int, AT_LEAST_ONE] = 100_000
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    #: Only the rows of this grasp source, for training and validation (0 mesh-sampled, 1 the
    #: image sampler's; datasets with on-policy rows); None: all.
    grasp_source: Annotated[int | None, Range(ge=0, le=1)] = None
    #: With label "physics": each row's target is the share of its MuJoCo executions that held
    #: (datasets made with ``on_policy.physics_draws`` > 1), not the 0/1 outcome of the first;
    #: validation is on the first execution's outcome either way.
    soft_labels: bool = False
    #: The network sees each crop minus its grasp depth (``Normalization.relative``) instead of
    #: absolute depths; a fine-tuning run must match its starting model.
    relative_crops: bool = False
    #: Fine-tuning: start from this model folder's weights and normalisation (same variant).
    init_from: str | None = None
    #: "analytic" (the label rule on robust epsilon) or "physics": each row's MuJoCo outcome
    #: (datasets made with ``on_policy.physics``; only the rows a trial was run for, in
    #: training and validation).
    label: str = "analytic"
    #: Train on only this many of the dataset's training objects (a seeded choice, nested across
    #: counts; the validation split is unchanged); None: all of them.
    train_objects: Annotated[int | None, AT_LEAST_ONE] = None

    #: Removed options, at the value at which they did nothing (:mod:`dexgen.common.config`):
    #: a model's ``model.json`` or checkpoint that records one there still reads.
    RETIRED: ClassVar[dict[str, object]] = {"weighted_loss": False, "tensorboard": False,
                                            "pairwise_weight": 0.0}

    def __post_init__(self) -> None:
        if self.label not in LABELS:
            raise ValueError(f"label must be one of {LABELS}, got {self.label!r}")
        if self.soft_labels and self.label != "physics":
            raise ValueError("soft_labels trains on the share of a row's MuJoCo executions that "
                             "held: it needs label: physics")


@dataclass(frozen=True)
class TrainResult:
    """What a training run reports: the per-epoch rows of ``history.csv``, the normalisation,
    whether it trained in bf16, the training split's positive rate and the split sizes."""

    history: list[dict]
    normalization: Normalization
    bf16: bool
    train_positive_rate: float
    train_rows: int
    validation_rows: int


def cpu_has_bf16() -> bool:
    """Whether this CPU runs bf16 natively (AMX tiles or AVX-512 BF16)."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def use_bf16(precision: str) -> bool:
    if precision not in ("auto", "bf16", "fp32"):
        raise ValueError(f"precision must be auto, bf16 or fp32, got {precision!r}")
    return precision == "bf16" or (precision == "auto" and cpu_has_bf16())


def split_datasets(cfg: TrainConfig, dataset_dir: str | Path) -> tuple[ShardDataset,
                                                                       ShardDataset]:
    """The (train, validation) splits of a dataset as the training config defines them."""
    common = dict(split_kind=cfg.split, require_collision_free=cfg.require_collision_free,
                  validation_fraction=cfg.validation_fraction, seed=cfg.seed,
                  max_shards=cfg.max_shards_in_memory, source=cfg.grasp_source,
                  label=cfg.label)
    return (ShardDataset(dataset_dir, "train", train_objects=cfg.train_objects,
                         soft_physics=cfg.soft_labels, **common),
            ShardDataset(dataset_dir, "validation", **common))


def predict_split(model: GraspQualityModel, ds: ShardDataset, bf16: bool | None = None,
                  batch_size: int = 1024) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P(success), labels and robust epsilon of every row of a split, in shard order
    (``bf16``: the precision, default the model's)."""
    if bf16 is not None and bf16 != model.bf16:
        model = model.with_network(bf16=bf16)
    model.model.eval()
    probs, labels, quality = [], [], []
    for b in ds.batches(batch_size):
        probs.append(model.predict(b.images, b.depths, batch=batch_size))
        labels.append(b.labels)
        quality.append(b.quality)
    if not probs:
        return np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0)
    return np.concatenate(probs), np.concatenate(labels), np.concatenate(quality)


def save_checkpoint(path: Path, state: dict) -> None:
    """``torch.save`` of ``state``, atomically."""
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def resume_checkpoint(path: Path, config_type, cfg, net: torch.nn.Module,
                      opt: torch.optim.Optimizer) -> tuple[list[dict], int, dict]:
    """Load a checkpoint written with :func:`save_checkpoint` (``config``, ``model``,
    ``optimizer``, ``history``, ``epoch``, and whatever else its trainer keeps) into ``net`` and
    ``opt``: (history, epochs done, the whole state); ValueError when it was written with
    another config than ``cfg`` (a ``config_type``, :func:`_same_config`)."""
    state = torch.load(path, map_location="cpu", weights_only=False)
    if not _same_config(state["config"], cfg, config_type):
        raise ValueError(f"{path}: checkpoint of another config; use a new folder")
    net.load_state_dict(state["model"])
    opt.load_state_dict(state["optimizer"])
    log.info("resuming after epoch %d", state["epoch"])
    return state["history"], state["epoch"], state


def train(cfg: TrainConfig, dataset_dir: str | Path, model_dir: str | Path,
          resume: bool = False, stop_after_epoch: int | None = None) -> TrainResult:
    """Train (or resume) into ``model_dir``; returns the final metrics. ``stop_after_epoch``
    ends the run early after that epoch (for tests of resuming)."""
    out = output_dir(model_dir, "model folder", create=False)  # made once the inputs passed
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    tune_cpu()  # subnormals flushed to zero; freed activations kept in the heap
    bf16 = use_bf16(cfg.precision)
    train_ds, val_ds = split_datasets(cfg, dataset_dir)
    labels = dataset_labels(train_ds.manifest, str(Path(dataset_dir) / "manifest.json"))
    if len(train_ds) == 0:
        raise ValueError(f"{dataset_dir}: the training split is empty")
    crops = dataset_config(train_ds.manifest, f"{dataset_dir}/manifest.json").projection
    if crops.out_size % GRID:  # found now, not after the training
        raise ValueError(f"{dataset_dir}: crops of {crops.out_size} px; the logistic baseline "
                         f"needs a side that is a multiple of {GRID} px")
    torch.manual_seed(cfg.seed)
    model = build_model(cfg.variant, crops.out_size).to(memory_format=torch.channels_last)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "checkpoint.pt"
    # The fused CPU kernel does the momentum and weight-decay update in one pass over the
    # parameters (~15 % faster for the 18 M-parameter paper network).
    opt = torch.optim.SGD(model.parameters(), lr=cfg.base_lr, momentum=cfg.momentum,
                          weight_decay=cfg.weight_decay, fused=True)
    per_epoch = len(train_ds)
    if cfg.max_train_samples_per_epoch:
        per_epoch = min(per_epoch, cfg.max_train_samples_per_epoch)
    steps_per_epoch = math.ceil(per_epoch / cfg.batch_size)
    decay_steps = max(1, round(cfg.decay_epochs * steps_per_epoch))
    sched = torch.optim.lr_scheduler.StepLR(opt, decay_steps, gamma=cfg.decay_rate)
    history: list[dict] = []
    start = 0
    if resume and ckpt_path.exists():
        history, start, state = resume_checkpoint(ckpt_path, TrainConfig, cfg, model, opt)
        sched.load_state_dict(state["scheduler"])
        norm = Normalization(**state["normalization"])
    elif cfg.init_from:
        start_model = GraspQualityModel.load(cfg.init_from)
        if start_model.variant != cfg.variant:
            raise ValueError(f"init_from {cfg.init_from}: a {start_model.variant!r} network, "
                             f"the config trains {cfg.variant!r}")
        if start_model.norm.relative != cfg.relative_crops:
            raise ValueError(f"init_from {cfg.init_from}: its network sees "
                             f"{'relative' if start_model.norm.relative else 'absolute'} crops, "
                             f"the config sets relative_crops: {str(cfg.relative_crops).lower()}")
        if start_model.im_size != crops.out_size:
            raise ValueError(f"init_from {cfg.init_from}: its network takes {start_model.im_size}"
                             f" px crops, the dataset's are {crops.out_size} px (projection."
                             "out_size)")
        if start_model.crop_size != crops.crop_size:
            log.warning("fine-tuning a network trained on crops cut %d px wide on the dataset's "
                        "crops cut %d px wide", start_model.crop_size, crops.crop_size)
        model.load_state_dict(start_model.model.state_dict())
        norm = start_model.norm
        log.info("fine-tuning from %s", cfg.init_from)
    else:
        norm = normalization(train_ds, relative=cfg.relative_crops)
    positive = train_ds.label_balance()
    log.info("train %d rows (%.1f %% positive), validation %d rows; bf16 %s", len(train_ds),
             100 * positive, len(val_ds), bf16)
    dump_config(cfg, out / "config.yaml")
    seen_meshes = dataset_meshes(train_ds.manifest)
    setup = dataset_setup(train_ds.manifest, f"{dataset_dir}/manifest.json")
    if cfg.init_from:  # a fine-tuned model has also seen its starting model's meshes
        start_meta = json.loads((Path(cfg.init_from) / GraspQualityModel.META).read_text())
        known = {m["id"] for m in seen_meshes}
        seen_meshes += [m for m in start_meta.get("training_meshes", []) if m["id"] not in known]
    trained = False
    for epoch in range(start, cfg.epochs):
        trained = True
        model.train()
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, epoch, 0]))
        aug_rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, epoch, 1]))
        t0 = time.perf_counter()
        seen, loss_sum, correct = 0, 0.0, 0
        bar = progress_bar(per_epoch, f"epoch {epoch + 1}/{cfg.epochs}", "sample", leave=False)
        for b in train_ds.batches(cfg.batch_size, rng, drop_last=True):
            if seen >= per_epoch:
                break
            b = augment(b, aug_rng, cfg.augment)
            im, z = network_inputs(norm, b.images, b.depths)
            y = torch.from_numpy(b.labels)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                logits = model(im, z)
            if b.targets is not None:  # class probabilities (1 - p, p) as the target
                t = torch.from_numpy(b.targets)
                loss = nn.functional.cross_entropy(logits.float(), torch.stack([1 - t, t], 1))
            else:
                loss = nn.functional.cross_entropy(logits.float(), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            n = len(y)
            seen += n
            loss_sum += float(loss.detach()) * n
            correct += int((logits.argmax(1) == y).sum())
            bar.update(n)
            bar.set_postfix(loss=f"{loss_sum / seen:.4f}", acc=f"{correct / seen:.3f}")
        bar.close()
        train_time = time.perf_counter() - t0
        current = GraspQualityModel(model, cfg.variant, norm, labels.threshold, bf16,
                                    crops.crop_size)
        p, lab, _ = predict_split(current, val_ds)
        eps = 1e-7
        val_loss = float(-np.mean(lab * np.log(p + eps) + (1 - lab) * np.log(1 - p + eps))) \
            if len(p) else float("nan")
        val_acc = float(np.mean((p > 0.5) == lab)) if len(p) else float("nan")
        row = {"epoch": epoch + 1, "train_loss": loss_sum / max(seen, 1),
               "train_accuracy": correct / max(seen, 1), "val_loss": val_loss,
               "val_accuracy": val_acc, "lr": opt.param_groups[0]["lr"],
               "samples_per_s": seen / train_time, "seconds": train_time}
        history.append(row)
        log.info("epoch %d: %s", epoch + 1, row)
        write_history(out / "history.csv", history)
        current.save(out, {"config": to_dict(cfg), "dataset": str(dataset_dir),
                           "labels": to_dict(labels), "setup": setup,
                           "train_positive_rate": positive,
                           "epochs_done": epoch + 1, "training_meshes": seen_meshes})
        save_checkpoint(ckpt_path, {"model": model.state_dict(), "optimizer": opt.state_dict(),
                                     "scheduler": sched.state_dict(), "history": history,
                                     "epoch": epoch + 1, "config": to_dict(cfg),
                                     "normalization": asdict(norm)})
        if stop_after_epoch is not None and epoch + 1 >= stop_after_epoch:
            break
    if history and history[-1]["epoch"] == cfg.epochs and (
            trained or not (out / BASELINE_FILE).exists()):
        fit_baseline(train_ds, cfg.baseline_rows).save(out / BASELINE_FILE)
    return TrainResult(history, norm, bf16, positive, len(train_ds), len(val_ds))


def _same_config(recorded: dict, cfg, config_type=TrainConfig) -> bool:
    """Whether a checkpoint's recorded config is ``cfg`` once read back as today's
    ``config_type`` (a field added since at its default, a retired one at its old default,
    change nothing)."""
    try:
        return to_dict(from_dict(config_type, recorded)) == to_dict(cfg)
    except ConfigError:
        return False


def write_history(path: Path, history: list[dict]) -> None:
    """``history.csv``: one row per epoch, the columns every row has named (atomically)."""
    keys = list(dict.fromkeys(k for row in history for k in row))
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(history)
