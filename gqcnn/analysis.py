"""``gqcnn analyze``: validation metrics of a GQ-CNN and of the logistic-regression baseline.

Accuracy and error rate at P > 0.5, precision-recall (average precision) and ROC (area) curves,
calibration (reliability diagram, expected calibration error over 10 equal-width bins), training
curves, and example crops of true/false positives/negatives; PNGs and ``analysis.json`` in the
model directory, for the GQ-CNN and for the logistic-regression baseline that training fitted on
the same training split (:mod:`gqcnn.baseline`, ``baseline_logistic.json``). Where the split holds
the planner's own candidates (``grasp_source`` 1), also how each score ranks them within their
rendered view (:func:`within_image_metrics`: the mean within-image ROC AUC with its bootstrap
interval and the top-1 success, as ``gqcnn evaluate`` reports for the planner's candidates).
"""

from __future__ import annotations

import csv
import json
import logging
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import h5py  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from sklearn.metrics import (  # noqa: E402
    average_precision_score,
    precision_recall_curve,
    roc_auc_score,
    roc_curve,
)

from dexgen.config import from_dict  # noqa: E402
from dexgen.files import write_json  # noqa: E402
from dexgen.on_policy import IMAGE_SAMPLED, SOURCE_FIELD  # noqa: E402

from .baseline import LogisticBaseline  # noqa: E402
from .data import ShardDataset, collect  # noqa: E402
from .model import GraspQualityModel  # noqa: E402
from .ranking import score_metrics  # noqa: E402
from .train import TrainConfig, cpu_has_bf16, predict_split, split_datasets  # noqa: E402

log = logging.getLogger(__name__)


def expected_calibration_error(p: np.ndarray, y: np.ndarray, bins: int = 10
                               ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """ECE and the reliability diagram: per-bin mean confidence, accuracy and count."""
    edges = np.linspace(0.0, 1.0, bins + 1)
    idx = np.clip(np.digitize(p, edges[1:-1]), 0, bins - 1)
    conf, acc, cnt = np.zeros(bins), np.zeros(bins), np.zeros(bins, dtype=np.int64)
    for b in range(bins):
        m = idx == b
        cnt[b] = int(m.sum())
        if cnt[b]:
            conf[b], acc[b] = p[m].mean(), y[m].mean()
    ece = float(np.sum(cnt * np.abs(conf - acc)) / max(cnt.sum(), 1))
    return ece, conf, acc, cnt


def classification_metrics(p: np.ndarray, y: np.ndarray) -> dict:
    """Accuracy, error rate, AP, ROC AUC, ECE and the class balance of predictions ``p``."""
    y = np.asarray(y).astype(int)
    acc = float(np.mean((p > 0.5) == y))
    both = 0 < y.sum() < len(y)
    ece = expected_calibration_error(p, y)[0]
    return {"accuracy": acc, "error_rate": 1.0 - acc,
            "average_precision": float(average_precision_score(y, p)) if both else float("nan"),
            "roc_auc": float(roc_auc_score(y, p)) if both else float("nan"), "ece": ece,
            "positive_rate": float(y.mean()), "count": int(len(y))}


def split_views(ds: ShardDataset) -> tuple[np.ndarray, np.ndarray]:
    """Each row of a split in shard order (that of ``predict_split`` and ``collect``): its
    rendered view (``image_labels``, (n,) int64) and grasp source ((n,) int64; 0, mesh-sampled,
    for a dataset without the field)."""
    views, sources = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for path, rows in zip(ds.files, ds.rows):
        with h5py.File(path, "r") as f:
            views.append(f["image_labels"][()][rows].astype(np.int64))
            sources.append(f[SOURCE_FIELD][()][rows].astype(np.int64) if SOURCE_FIELD in f
                           else np.zeros(len(rows), np.int64))
    return np.concatenate(views), np.concatenate(sources)


def within_image_metrics(p: np.ndarray, y: np.ndarray, views: np.ndarray, sources: np.ndarray,
                         seed: int = 0) -> dict | None:
    """How the scores ``p`` (n,) rank the image-sampled rows (``sources`` == 1) of each
    rendered view (``views`` (n,)) by their labels ``y`` (n,): :func:`gqcnn.ranking.score_metrics`
    over those views (mean within-image AUC over the views with both outcomes, its interval,
    top-1 success); None without image-sampled rows."""
    on = np.flatnonzero(np.asarray(sources) == IMAGE_SAMPLED)
    if not len(on):
        return None
    order = on[np.argsort(np.asarray(views)[on], kind="stable")]
    _, starts = np.unique(np.asarray(views)[order], return_index=True)
    groups = np.split(order, starts[1:])
    y, p = np.asarray(y).astype(bool), np.asarray(p, np.float64)
    m = score_metrics([y[g] for g in groups], [p[g] for g in groups], seed)
    keep = ("mean_image_auc", "mean_image_auc_ci95", "images_with_both_outcomes",
            "top1_success", "top1_ci95")
    return {"views": len(groups), "rows": int(len(on)), **{k: m[k] for k in keep}}


def training_config(model_dir: str | Path) -> TrainConfig:
    """The training config saved with a model (its ``model.json``), as a :class:`TrainConfig`."""
    path = Path(model_dir) / GraspQualityModel.META
    try:
        meta = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the model record ({exc})") from None
    if "config" not in meta:
        raise ValueError(f"{path}: the model does not record its training config")
    return from_dict(TrainConfig, meta["config"], f"{path}: config")


def analyze(model_dir: str | Path, dataset_dir: str | Path, examples: int = 8) -> dict:
    """Write the plots and ``analysis.json`` into ``model_dir``; returns the summary."""
    out = Path(model_dir)
    qm = GraspQualityModel.load(out)
    tc = training_config(out)
    base = LogisticBaseline.load(out)
    train_ds, val_ds = split_datasets(tc, dataset_dir)
    t0 = time.perf_counter()
    p32, y, _ = predict_split(qm, val_ds, bf16=False)
    summary: dict = {"model": str(out), "dataset": str(dataset_dir), "variant": qm.variant,
                     "split": tc.split, "gqcnn": classification_metrics(p32, y)}
    if cpu_has_bf16():
        pbf, _, _ = predict_split(qm, val_ds, bf16=True)
        summary["gqcnn_bf16"] = classification_metrics(pbf, y)
        summary["bf16_max_abs_probability_difference"] = float(np.abs(pbf - p32).max())
    log.info("GQ-CNN evaluated on %d validation rows in %.1f s", len(y), time.perf_counter() - t0)
    im_v, z_v, y_v = collect(val_ds)
    pb = base.predict(im_v, z_v)
    summary["logistic_baseline"] = classification_metrics(pb, y_v)
    views, sources = split_views(val_ds)
    for key, score in (("gqcnn", p32), ("logistic_baseline", pb)):
        w = within_image_metrics(score, y, views, sources)
        if w is not None:
            summary[key]["within_image"] = w
            log.info("%s: mean within-image AUC %.3f (%.3f-%.3f) over %d of %d views", key,
                     w["mean_image_auc"], *w["mean_image_auc_ci95"],
                     w["images_with_both_outcomes"], w["views"])
    summary["logistic_baseline"]["train_rows"] = min(tc.baseline_rows, len(train_ds))
    _plots(out, {"GQ-CNN": (p32, y), "logistic regression": (pb, y_v)})
    _training_curves(out)
    _examples(out, im_v, z_v, y_v, p32, examples)
    write_json(out / "analysis.json", summary)
    return summary


def _plots(out: Path, models: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    for name, (p, y) in models.items():
        prec, rec, _ = precision_recall_curve(y, p)
        axes[0].plot(rec, prec, label=f"{name} (AP {average_precision_score(y, p):.3f})")
        fpr, tpr, _ = roc_curve(y, p)
        axes[1].plot(fpr, tpr, label=f"{name} (AUC {roc_auc_score(y, p):.3f})")
        ece, conf, acc, cnt = expected_calibration_error(p, y)
        m = cnt > 0
        axes[2].plot(conf[m], acc[m], "o-", label=f"{name} (ECE {ece:.3f})")
    axes[0].set(xlabel="recall", ylabel="precision", title="precision-recall (validation)")
    axes[1].plot([0, 1], [0, 1], "k:", lw=0.8)
    axes[1].set(xlabel="false positive rate", ylabel="true positive rate", title="ROC")
    axes[2].plot([0, 1], [0, 1], "k:", lw=0.8)
    axes[2].set(xlabel="predicted P(success)", ylabel="observed success rate",
                title="reliability diagram")
    for ax in axes:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.savefig(out / "curves.png", dpi=100)
    plt.close(fig)


def _training_curves(out: Path) -> None:
    path = out / "history.csv"
    if not path.exists():
        return
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    ep = [int(r["epoch"]) for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for key in ("train_loss", "val_loss"):
        axes[0].plot(ep, [float(r[key]) for r in rows], "o-", label=key)
    for key in ("train_accuracy", "val_accuracy"):
        axes[1].plot(ep, [float(r[key]) for r in rows], "o-", label=key)
    axes[0].set(xlabel="epoch", title="loss")
    axes[1].set(xlabel="epoch", title="accuracy")
    for ax in axes:
        ax.legend()
        ax.grid(alpha=0.3)
    fig.savefig(out / "training_curves.png", dpi=100)
    plt.close(fig)


def _examples(out: Path, im: np.ndarray, z: np.ndarray, y: np.ndarray, p: np.ndarray,
              k: int) -> None:
    pred = p > 0.5
    groups = {"true positives": pred & (y == 1), "false positives": pred & (y == 0),
              "true negatives": ~pred & (y == 0), "false negatives": ~pred & (y == 1)}
    fig, axes = plt.subplots(4, k, figsize=(1.5 * k, 6.6), constrained_layout=True)
    rng = np.random.default_rng(0)
    for r, (name, mask) in enumerate(groups.items()):
        idx = np.flatnonzero(mask)
        pick = rng.choice(idx, size=min(k, len(idx)), replace=False) if len(idx) else []
        for c in range(k):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c < len(pick):
                ax.imshow(im[pick[c]], cmap="gray_r")
                ax.set_title(f"q {p[pick[c]]:.2f}", fontsize=7)
        axes[r, 0].set_ylabel(name, fontsize=8)
    fig.savefig(out / "examples.png", dpi=100)
    plt.close(fig)


