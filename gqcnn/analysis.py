"""``gqcnn analyze``: validation metrics of a GQ-CNN and of the logistic-regression baseline.

Accuracy and error rate at P > 0.5, precision-recall (average precision) and ROC (area) curves,
calibration (reliability diagram, expected calibration error over 10 equal-width bins), training
curves, and example crops of true/false positives/negatives; PNGs and ``analysis.json`` in the
model directory, for the GQ-CNN and for the logistic-regression baseline that training fitted on
the same training split (:mod:`gqcnn.baseline`, ``baseline_logistic.json``). Where the split holds
the planner's own candidates (``grasp_source`` 1), also how each score ranks them within their
rendered view (:func:`within_image_metrics`: the mean within-image ROC AUC with its bootstrap
interval and the top-1 success, as ``gqcnn evaluate`` reports for the planner's candidates),
for a dataset joined by ``dexgen concat`` also per source dataset (``within_image_by_part``), and
with ``against`` a second model compared on the same rows (:func:`paired_comparison`: the
difference of the two within-image AUCs with a paired bootstrap interval over the shared views).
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

from dexgen.common.config import from_dict  # noqa: E402
from dexgen.common.files import write_json  # noqa: E402
from dexgen.dataset.on_policy import IMAGE_SAMPLED, SOURCE_FIELD  # noqa: E402
from gqcnn.baseline import LogisticBaseline  # noqa: E402
from gqcnn.data import ShardDataset, collect  # noqa: E402
from gqcnn.model import GraspQualityModel  # noqa: E402
from gqcnn.ranking import paired_image_auc, score_metrics  # noqa: E402
from gqcnn.train import TrainConfig, cpu_has_bf16, predict_split, split_datasets  # noqa: E402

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


def split_views(ds: ShardDataset) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each row of a split in shard order (that of ``predict_split`` and ``collect``): its
    rendered view (``image_labels``, (n,) int64), grasp source ((n,) int64; 0, mesh-sampled,
    for a dataset without the field) and object index (``obj_labels``, (n,) int64)."""
    views, sources, objects = ([np.zeros(0, np.int64)] for _ in range(3))
    for path, rows in zip(ds.files, ds.rows):
        with h5py.File(path, "r") as f:
            views.append(f["image_labels"][()][rows].astype(np.int64))
            sources.append(f[SOURCE_FIELD][()][rows].astype(np.int64) if SOURCE_FIELD in f
                           else np.zeros(len(rows), np.int64))
            objects.append(f["obj_labels"][()][rows].astype(np.int64))
    return np.concatenate(views), np.concatenate(sources), np.concatenate(objects)


def dataset_parts(manifest: dict) -> list[tuple[str, int, int]]:
    """The source datasets of a ``dexgen concat`` union as (dir, first object index, end):
    the union numbers each source's objects after those of the sources before it; [] for a
    dataset made by ``dexgen generate``."""
    parts, start = [], 0
    for src in manifest.get("concatenated_from", []):
        parts.append((str(src["dir"]), start, start + int(src["objects"])))
        start += int(src["objects"])
    return parts


def _view_groups(views: np.ndarray, sources: np.ndarray) -> list[np.ndarray]:
    """Row indices of the image-sampled rows, one array per rendered view (views ascending)."""
    on = np.flatnonzero(np.asarray(sources) == IMAGE_SAMPLED)
    order = on[np.argsort(np.asarray(views)[on], kind="stable")]
    _, starts = np.unique(np.asarray(views)[order], return_index=True)
    return np.split(order, starts[1:]) if len(order) else []


def within_image_metrics(p: np.ndarray, y: np.ndarray, views: np.ndarray, sources: np.ndarray,
                         seed: int = 0) -> dict | None:
    """How the scores ``p`` (n,) rank the image-sampled rows (``sources`` == 1) of each
    rendered view (``views`` (n,)) by their labels ``y`` (n,): :func:`gqcnn.ranking.score_metrics`
    over those views (mean within-image AUC over the views with both outcomes, its interval,
    top-1 success); None without image-sampled rows."""
    groups = _view_groups(views, sources)
    if not groups:
        return None
    y, p = np.asarray(y).astype(bool), np.asarray(p, np.float64)
    m = score_metrics([y[g] for g in groups], [p[g] for g in groups], seed)
    keep = ("mean_image_auc", "mean_image_auc_ci95", "images_with_both_outcomes",
            "top1_success", "top1_ci95")
    return {"views": len(groups), "rows": int(sum(len(g) for g in groups)),
            **{k: m[k] for k in keep}}


def paired_comparison(p_a: np.ndarray, p_b: np.ndarray, y: np.ndarray, views: np.ndarray,
                      sources: np.ndarray, seed: int = 0) -> dict:
    """Model b against model a on the same rows (scores (n,) each, labels ``y`` (n,)):
    the accuracy at P > 0.5 and ROC AUC over all rows of each, and over the image-sampled
    rows of each view :func:`gqcnn.ranking.paired_image_auc` (b − a with its paired interval)."""
    y = np.asarray(y).astype(int)
    out = {"a": classification_metrics(p_a, y), "b": classification_metrics(p_b, y)}
    groups = _view_groups(views, sources)
    if groups:
        yb = y.astype(bool)
        out["within_image"] = paired_image_auc([yb[g] for g in groups], [p_a[g] for g in groups],
                                               [p_b[g] for g in groups], seed)
    return out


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


def analyze(model_dir: str | Path, dataset_dir: str | Path, examples: int = 8,
            against: str | Path | None = None) -> dict:
    """Write the plots and ``analysis.json`` into ``model_dir``; returns the summary.
    ``against``: a second model scored on the same validation rows (``summary["against"]``,
    :func:`paired_comparison` with this model as a and it as b)."""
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
    views, sources, objects = split_views(val_ds)
    for key, score in (("gqcnn", p32), ("logistic_baseline", pb)):
        w = within_image_metrics(score, y, views, sources)
        if w is not None:
            summary[key]["within_image"] = w
            log.info("%s: mean within-image AUC %.3f (%.3f-%.3f) over %d of %d views", key,
                     w["mean_image_auc"], *w["mean_image_auc_ci95"],
                     w["images_with_both_outcomes"], w["views"])
    by_part = {}
    for part, lo, hi in dataset_parts(val_ds.manifest):
        mine = (objects >= lo) & (objects < hi)
        w = within_image_metrics(p32[mine], y[mine], views[mine], sources[mine])
        if mine.any():
            by_part[part] = {**classification_metrics(p32[mine], y[mine]), "within_image": w}
    if by_part:
        summary["gqcnn"]["by_part"] = by_part
    if against is not None:
        summary["against"] = _against(qm, against, val_ds, p32, y, views, sources,
                                      objects)
    summary["logistic_baseline"]["train_rows"] = min(tc.baseline_rows, len(train_ds))
    _plots(out, {"GQ-CNN": (p32, y), "logistic regression": (pb, y_v)})
    _training_curves(out)
    _examples(out, im_v, z_v, y_v, p32, examples)
    write_json(out / "analysis.json", summary)
    return summary


def _against(qm: GraspQualityModel, other_dir: str | Path, val_ds: ShardDataset,
             p_a: np.ndarray, y: np.ndarray, views: np.ndarray, sources: np.ndarray,
             objects: np.ndarray) -> dict:
    other = GraspQualityModel.load(other_dir)
    if (other.crop_size, other.im_size) != (qm.crop_size, qm.im_size):
        raise ValueError(f"{other_dir}: crops of {other.crop_size} px at {other.im_size} px; the "
                         f"model analysed ({qm.crop_size} px at {qm.im_size} px) cannot be "
                         "compared with it on the same rows")
    seen = _trained_on(other_dir, val_ds)
    if seen:
        log.warning("%s trained on %d of these %d validation objects: its figures here are "
                    "not held out", other_dir, len(seen), len(_validation_ids(val_ds)))
    p_b, _, _ = predict_split(other, val_ds, bf16=False)
    out = {"model": str(other_dir), "trained_on_validation_objects": sorted(seen),
           **paired_comparison(p_a, p_b, y, views, sources)}
    by_part = {part: paired_comparison(p_a[k], p_b[k], y[k], views[k], sources[k])
               for part, lo, hi in dataset_parts(val_ds.manifest)
               if (k := (objects >= lo) & (objects < hi)).any()}
    if by_part:
        out["by_part"] = by_part
    w = out.get("within_image")
    if w:
        log.info("against %s: mean within-image AUC %.3f -> %.3f, %+.4f (%+.4f to %+.4f) over "
                 "%d views", other_dir, w["mean_image_auc_a"], w["mean_image_auc_b"],
                 w["difference"], *w["difference_ci95"], w["images_with_both_outcomes"])
    return out


def _validation_ids(ds: ShardDataset) -> set[str]:
    return {o["id"] for o in ds.manifest["objects"] if o["split"] == "validation"}


def _trained_on(model_dir: str | Path, val_ds: ShardDataset) -> set[str]:
    """The validation objects of ``val_ds`` in the training split of the dataset the model at
    ``model_dir`` records (its ``model.json`` ``dataset``; a split is drawn per dataset, so
    another dataset of the same objects may split them otherwise); empty where that dataset
    is gone."""
    meta = json.loads((Path(model_dir) / GraspQualityModel.META).read_text())
    try:
        if not isinstance(meta.get("dataset"), str):
            raise TypeError("no dataset recorded")
        manifest = json.loads((Path(meta["dataset"]) / "manifest.json").read_text())
    except (OSError, json.JSONDecodeError, TypeError):
        log.warning("%s: its training dataset %s cannot be read; not checked for overlap with "
                    "the validation objects", model_dir, meta.get("dataset"))
        return set()
    trained = {o["id"] for o in manifest.get("objects", []) if o.get("split") == "train"}
    return trained & _validation_ids(val_ds)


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


