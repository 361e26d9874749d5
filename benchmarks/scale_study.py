"""The scale study of issue 13: object-wise validation accuracy, candidate ranking and policy
success against the number of training datapoints, as a table (Markdown on stdout) and a plot.

Reads the models ``data/models/scale_N`` (``configs/scale/train_N.yaml`` on N of
``data/datasets/scale``'s training objects) and their evaluations
``data/evaluations/scale_N_{heldout_none,heldout_sensor,pybullet_heldout_sensor}``.

    python -m benchmarks.scale_study [--out docs/scale.png]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gqcnn.data import ShardDataset  # noqa: E402

EVALS = (("heldout_none", "procedural, noise-free"), ("heldout_sensor", "procedural, sensor"),
         ("pybullet_heldout_sensor", "pybullet_data, sensor"))


def row(models: Path, evals: Path, n: int, dataset: Path) -> dict | None:
    model = models / f"scale_{n}"
    if not (model / "history.csv").exists():
        return None
    with open(model / "history.csv") as fh:
        hist = list(csv.DictReader(fh))
    cfg = json.loads((model / "model.json").read_text()).get("config", {})
    rows = len(ShardDataset(dataset, "train", train_objects=n, seed=cfg.get("seed", 0)))
    out = {"objects": n, "rows": rows, "epochs": len(hist),
           "val_accuracy": float(hist[-1]["val_accuracy"]),
           "train_minutes": sum(float(h["seconds"]) for h in hist) / 60}
    for key, _ in EVALS:
        path = evals / f"scale_{n}_{key}" / "report.json"
        if path.exists():
            r = json.loads(path.read_text())
            pol, rank = r["policies"], r["ranking"]
            out[key] = {"cem": pol["gqcnn"]["success_rate"], "random": pol["random"][
                "success_rate"], "oracle": pol["oracle"]["success_rate"],
                "auc": rank["scores"]["gqcnn"]["mean_image_auc"],
                "no_grasp": pol["gqcnn"]["no_grasp_graspable_rate"]}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="data/models")
    ap.add_argument("--evaluations", default="data/evaluations")
    ap.add_argument("--dataset", default="data/datasets/scale")
    ap.add_argument("--sizes", default="69,277,1106")
    ap.add_argument("--out", default="docs/scale.png")
    args = ap.parse_args()
    rows = [r for n in map(int, args.sizes.split(",")) if (r := row(
        Path(args.models), Path(args.evaluations), n, Path(args.dataset)))]
    head = ("| training objects | training rows | object-wise val. accuracy | training (min) | "
            + " | ".join(f"CEM / random / oracle, within-image AUC ({name})" for _, name in EVALS)
            + " |")
    print(head)
    print("|" + "---|" * (4 + len(EVALS)))
    for r in rows:
        cells = []
        for key, _ in EVALS:
            e = r.get(key)
            cells.append("—" if e is None else f"{e['cem']:.0%} / {e['random']:.0%} / "
                         f"{e['oracle']:.0%}, {e['auc']:.3f}")
        print(f"| {r['objects']} | {r['rows']:,} | {r['val_accuracy']:.1%} | "
              f"{r['train_minutes']:.1f} | " + " | ".join(cells) + " |")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    x = [r["rows"] for r in rows]
    axes[0].plot(x, [r["val_accuracy"] for r in rows], "o-")
    axes[0].set_ylabel("object-wise validation accuracy")
    for key, name in EVALS:
        pts = [(r["rows"], r[key]) for r in rows if key in r]
        if pts:
            axes[1].plot([p[0] for p in pts], [p[1]["auc"] for p in pts], "o-", label=name)
            axes[2].plot([p[0] for p in pts], [p[1]["cem"] / p[1]["oracle"] if p[1]["oracle"]
                                               else math.nan for p in pts], "o-", label=name)
    axes[1].set_ylabel("mean within-image candidate AUC")
    axes[2].set_ylabel("CEM success / oracle")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("training datapoints")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.suptitle("GQ-CNN (small) against training-set size: procedural + pybullet_data objects")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)


if __name__ == "__main__":
    main()
