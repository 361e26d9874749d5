"""How noisy are a dataset's labels, and what ranking would a perfect network reach against them?

    python -m studies.label_noise [--dataset data/datasets/default] [--source 1]

Robust epsilon is a Monte Carlo mean of S perturbation samples (``labels.robust.num_samples``),
stored with its spread s. For the rows of one grasp source (default the image sampler's), each
row's label is drawn again as another S-sample estimate (normal, mean the stored q, standard
error s / sqrt(S)), for S and 4 S and 16 S, and compared with the stored label; the score of a
predictor that knew each row's expected epsilon (the stored q, collisions known) is ranked
against the redrawn labels: the mean within-image ROC AUC and the overall AUC it reaches are
the ceilings that label noise alone leaves (an estimate: the stored q stands for the
expectation).

``--against OTHER`` compares the labels with another dataset made of the same rows under other
label settings (e.g. ``labels: {outcome_friction: mean}``, the image-sampled rows labelled at the
labels' mean friction instead of each state's): the share of rows whose label differs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import h5py
import numpy as np
from sklearn.metrics import roc_auc_score

from dexgen.dataset.shards import read_manifest, verify_shard
from dexgen.dataset.unit import dataset_config
from dexgen.grasps.labels import dataset_labels, is_positive

FIELDS = ("robust_ferrari_canny", "robust_ferrari_canny_std", "collision_free", "image_labels",
          "grasp_source", "hand_poses")


def read_rows(dataset: str | Path, fields: tuple[str, ...] = FIELDS
              ) -> tuple[dict, dict[str, np.ndarray]]:
    """The manifest and the columns ``fields`` (default :data:`FIELDS`) of every shard
    (verified)."""
    manifest = read_manifest(Path(dataset))
    cols: dict[str, list] = {k: [] for k in fields}
    for shard in manifest["shards"]:
        with h5py.File(verify_shard(Path(dataset), shard), "r") as f:
            for k in fields:
                cols[k].append(f[k][()])
    return manifest, {k: np.concatenate(v) for k, v in cols.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default="data/datasets/default")
    ap.add_argument("--source", type=int, default=1, help="grasp source (0 mesh, 1 image)")
    ap.add_argument("--against", help="another dataset of the same rows: compare the labels")
    args = ap.parse_args()
    manifest, r = read_rows(args.dataset)
    labels = dataset_labels(manifest, f"{args.dataset}/manifest.json")
    if args.against:
        compare(r, labels.threshold, args.against, args.source)
    sel = r["grasp_source"] == args.source
    q, s = r["robust_ferrari_canny"][sel].astype(float), r["robust_ferrari_canny_std"][sel]
    free, image = r["collision_free"][sel] > 0, r["image_labels"][sel]
    stored = is_positive(q, free, labels.threshold)
    score = np.where(free, q, -1.0)
    rng = np.random.default_rng(0)
    n = dataset_config(manifest, f"{args.dataset}/manifest.json").labels.robust.num_samples
    print(f"{args.dataset}: {sel.sum()} rows of grasp source {args.source}, "
          f"{stored.mean():.1%} positive, labels of {n} samples")
    for samples in (n, 4 * n, 16 * n):
        redrawn = (q + rng.normal(size=len(q)) * s / np.sqrt(samples) > labels.threshold) & free
        aucs = [roc_auc_score(redrawn[k], score[k]) for k in
                (image == i for i in np.unique(image)) if 0 < redrawn[k].sum() < k.sum()]
        print(f"labels of {samples} samples: {np.mean(redrawn != stored):.1%} differ from the "
              f"stored ones; a perfect predictor's mean within-image AUC {np.mean(aucs):.3f} "
              f"({len(aucs)} images), overall AUC {roc_auc_score(redrawn, score):.3f}")


def compare(r: dict[str, np.ndarray], threshold: float, other: str, source: int) -> None:
    """Print the share of rows of ``source`` whose label differs in dataset ``other``."""
    manifest, o = read_rows(other)
    if len(o["hand_poses"]) != len(r["hand_poses"]) or not np.array_equal(o["hand_poses"],
                                                                          r["hand_poses"]):
        raise SystemExit(f"{other}: not the same rows (grasps) as the dataset compared")
    t = dataset_labels(manifest, f"{other}/manifest.json").threshold
    sel = r["grasp_source"] == source
    a = is_positive(r["robust_ferrari_canny"], r["collision_free"], threshold)
    b = is_positive(o["robust_ferrari_canny"], o["collision_free"], t)
    print(f"against {other}: {np.mean(a[sel] != b[sel]):.1%} of the {sel.sum()} rows of grasp "
          f"source {source} have another label ({a[sel].mean():.1%} vs {b[sel].mean():.1%} "
          f"positive); of the others {np.mean(a[~sel] != b[~sel]):.1%}")


if __name__ == "__main__":
    main()
