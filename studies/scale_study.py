"""The scale study: object-wise validation accuracy, candidate ranking and policy success
against the number of training datapoints, as a table (Markdown on stdout) and a plot.

Reads the models ``data/models/scale_N`` (``configs/studies/scale/train_N.yaml`` on N of
``data/datasets/scale``'s training objects) and their evaluations
``data/evaluations/scale_N_{heldout_none,heldout_sensor,pybullet_heldout_sensor}``; then the
other models named by ``--others`` (network variants ``scale_69_paper``, fine-tuned
``scale_N_ft``) in a second table, and in the plot as single points.

    python -m studies.scale_study [--out docs/scale.png]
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


def row(models: Path, evals: Path, name: str, dataset: Path) -> dict | None:
    """The figures of model ``name``: its size (pretraining objects and rows of ``dataset``),
    variant, last epoch's validation accuracy, training minutes and evaluations."""
    model = models / name
    if not (model / "history.csv").exists():
        return None
    with open(model / "history.csv") as fh:
        hist = list(csv.DictReader(fh))
    cfg = json.loads((model / "model.json").read_text()).get("config", {})
    base = cfg
    while base.get("init_from"):  # a fine-tuned model: its size is its starting model's
        base = json.loads((Path(base["init_from"]) / "model.json").read_text()).get("config", {})
    n = base.get("train_objects") or 0
    rows = len(ShardDataset(dataset, "train", train_objects=n, seed=base.get("seed", 0)))
    out = {"name": name, "objects": n, "rows": rows, "epochs": len(hist),
           "variant": cfg.get("variant", "small"), "fine_tuned": bool(cfg.get("init_from")),
           "val_accuracy": float(hist[-1]["val_accuracy"]),
           "train_minutes": sum(float(h["seconds"]) for h in hist) / 60}
    for key, _ in EVALS:
        path = evals / f"{name}_{key}" / "report.json"
        if path.exists():
            r = json.loads(path.read_text())
            pol, rank = r["policies"], r["ranking"]
            out[key] = {"cem": pol["gqcnn"]["success_rate"], "random": pol["random"][
                "success_rate"], "oracle": pol["oracle"]["success_rate"],
                "auc": rank["scores"]["gqcnn"]["mean_image_auc"],
                "no_grasp": pol["gqcnn"]["no_grasp_graspable_rate"]}
    return out


def _cells(r: dict) -> str:
    cells = []
    for key, _ in EVALS:
        e = r.get(key)
        cells.append("—" if e is None else f"{e['cem']:.0%} / {e['random']:.0%} / "
                     f"{e['oracle']:.0%}, {e['auc']:.3f}")
    return " | ".join(cells)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="data/models")
    ap.add_argument("--evaluations", default="data/evaluations")
    ap.add_argument("--dataset", default="data/datasets/scale")
    ap.add_argument("--sizes", default="69,277,1106")
    ap.add_argument("--others", default="scale_69_gqcnn,scale_69_paper,scale_277_ft,"
                    "scale_1106_ft", help="more models: a second table and single points")
    ap.add_argument("--out", default="docs/scale.png")
    args = ap.parse_args()
    where = (Path(args.models), Path(args.evaluations))
    rows = [r for n in map(int, args.sizes.split(",")) if (r := row(
        *where, f"scale_{n}", Path(args.dataset)))]
    others = [r for name in args.others.split(",") if name and (r := row(
        *where, name, Path(args.dataset)))]
    cols = " | ".join(f"CEM / random / oracle, within-image AUC ({name})" for _, name in EVALS)
    print(f"| training objects | training rows | epochs | object-wise val. accuracy | training "
          f"(min) | {cols} |")
    print("|" + "---|" * (5 + len(EVALS)))
    for r in rows:
        print(f"| {r['objects']} | {r['rows']:,} | {r['epochs']} | {r['val_accuracy']:.1%} | "
              f"{r['train_minutes']:.1f} | {_cells(r)} |")
    if others:
        print(f"\n| model | network | pretraining rows | epochs | validation accuracy | training "
              f"(min) | {cols} |")
        print("|" + "---|" * (6 + len(EVALS)))
        for r in others:
            what = "fine-tuned, image-sampled rows" if r["fine_tuned"] else "object-wise"
            print(f"| `{r['name']}` | {r['variant']} | {r['rows']:,} | {r['epochs']} | "
                  f"{r['val_accuracy']:.1%} ({what}) | {r['train_minutes']:.1f} | {_cells(r)} |")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True, sharex=True)
    x = [r["rows"] for r in rows]
    axes[0].plot(x, [r["val_accuracy"] for r in rows], "o-")
    axes[0].set_ylabel("object-wise validation accuracy")
    for key, name in EVALS:
        pts = [(r["rows"], r[key]) for r in rows if key in r]
        if pts:
            axes[1].plot([p[0] for p in pts], [p[1]["auc"] for p in pts], "o-", label=name)
            axes[2].plot([p[0] for p in pts], [p[1]["cem"] / p[1]["oracle"] if p[1]["oracle"]
                                               else math.nan for p in pts], "o-", label=name)
    colours = {key: line.get_color() for (key, _), line in zip(
        [e for e in EVALS if any(e[0] in r for r in rows)], axes[1].get_lines())}
    for r in others:
        marker = "*" if r["fine_tuned"] else {"paper": "s", "gqcnn": "^"}.get(r["variant"], "x")
        for key, _ in EVALS:
            if key in r and key in colours:
                e = r[key]
                axes[1].plot(r["rows"], e["auc"], marker, color=colours[key], ms=9)
                axes[2].plot(r["rows"], e["cem"] / e["oracle"] if e["oracle"] else math.nan,
                             marker, color=colours[key], ms=9)
        if not r["fine_tuned"]:
            axes[0].plot(r["rows"], r["val_accuracy"], marker, color="C0", ms=9)
    axes[1].set_ylabel("mean within-image candidate AUC")
    axes[2].set_ylabel("CEM success / oracle")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("training datapoints")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    marks = {"paper": "squares: paper network", "gqcnn": "triangles: gqcnn network"}
    shown = ["lines: small network"] + [marks[v] for v in sorted(
        {r["variant"] for r in others if not r["fine_tuned"]}) if v in marks]
    if any(r["fine_tuned"] for r in others):
        shown.append("stars: fine-tuned on the planner's candidates")
    fig.suptitle(f"GQ-CNN against training-set size ({'; '.join(shown)})", fontsize=10)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)


if __name__ == "__main__":
    main()
