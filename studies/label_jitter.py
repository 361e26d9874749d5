"""How much of an analytic label can an image predict, if it shows the grasp's pose only so finely?

    python -m studies.label_jitter [--dataset data/datasets/default] [--objects 30] \
        [--draws 3] [--workers 2] [--jitter 0 0 --jitter 1 1 --jitter 2 2 --jitter 3 3]

For a seeded choice of the object-wise validation split's objects, every row (both grasp
sources) is labelled again from the shards alone, with the dataset's own label settings: the
grasp rebuilt from ``hand_poses`` and its view's X_WC (a mesh-sampled grasp's axis made
table-parallel again, as the mesh sampler keeps it), the object at the view's X_WO. An
image-sampled row takes the evaluation's ground truth (:func:`dexgen.grasps.labels.grasp_outcomes`
at
the view's mu); a mesh-sampled one the mesh sampler's label (robust epsilon at the labels'
friction, collision-free along any of the approach angles).

* ``replay``: the rebuilt grasp labelled once more (fresh robust samples): how often the stored
  label repeats, i.e. the Monte Carlo noise of the label and what the float32 storage loses.
* each ``--jitter MM DEG``: ``draws`` labels with the grasp moved by N(0, MM) mm along each axis
  and turned by N(0, DEG) degrees about its approach (a mesh-sampled grasp about the table
  normal). A score that cannot tell the grasp's pose more finely than that (a 32 px crop pixel
  is 2.7 mm at 0.7 m, the sensor's axial noise 1.2-2 mm) sees the stored label as one such draw:
  it can be right on at most E[max(p, 1 - p)] of the rows (p the chance of a positive draw),
  which lies in [A, (1 + sqrt(2A - 1)) / 2] for the agreement A of a draw with the stored
  label; the mean of the draws' labels, as a score, gives the accuracy it would reach (a
  lower estimate: p from ``draws`` samples), and their share of positive labels (ties broken
  by the mean robust epsilon) the ranking.

``--robust-samples N`` labels every draw from N robust samples instead of the dataset's and
takes a first N-sample replay as the reference in place of the stored label: the ceilings the
same grasps would leave had the dataset been labelled from N samples.

Printed per grasp source and for all rows (the object-wise validation accuracy's rows); the
mean within-image AUC over the image-sampled rows of each view (the evaluation's ranking gauge).
``--model MODEL`` prints a trained model's figures on the same rows beside them.
"""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

import numpy as np
from sklearn.metrics import roc_auc_score

from dexgen.common.progress import progress_bar
from dexgen.common.transforms import invert
from dexgen.common.workers import process_pool
from dexgen.dataset.on_policy import SOURCE_FIELD
from dexgen.dataset.shards import HAND_POSE, read_manifest, read_views
from dexgen.dataset.unit import dataset_config
from dexgen.grasps.collision import collision_free
from dexgen.grasps.labels import grasp_outcomes, is_positive, with_robust_samples
from dexgen.grasps.objects import GraspObject
from dexgen.grasps.robust import robust_epsilon
from dexgen.image_sampler.candidates import grasp_pose
from dexgen.meshes.intake import read_manifest as read_meshes
from studies.label_noise import read_rows
from studies.physics_label_noise import grasp_jitter

log = logging.getLogger(__name__)
FIELDS = ("hand_poses", "image_labels", "obj_labels", "robust_ferrari_canny", "collision_free")
MESH, IMAGE = 0, 1


def dataset_rows(dataset: Path) -> dict[str, np.ndarray]:
    """The columns of :data:`FIELDS` and the grasp source (all 0, mesh-sampled, in a dataset
    made without on-policy rows) of every row, in shard order."""
    with_source = SOURCE_FIELD in read_manifest(dataset).get("fields", {})
    r = read_rows(dataset, FIELDS + ((SOURCE_FIELD,) if with_source else ()))[1]
    if not with_source:
        r[SOURCE_FIELD] = np.zeros(len(r["image_labels"]), np.int64)
    return r


def rebuilt_grasps(hand_poses: np.ndarray, X_WC: np.ndarray, intr, source: int) -> np.ndarray:
    """X_WG (n, 4, 4) of stored rows (hand_poses (n, 7)) of one view: z_G the camera's z; for
    mesh-sampled rows (``source`` 0) x_G the table-parallel direction whose camera-frame
    projection has the stored angle."""
    X_CG = np.stack([grasp_pose(h[HAND_POSE["row"]], h[HAND_POSE["col"]], h[HAND_POSE["angle"]],
                                h[HAND_POSE["depth"]], intr) for h in hand_poses])
    X_WG = X_WC[None] @ X_CG
    if source == MESH:
        angle = hand_poses[:, HAND_POSE["angle"]].astype(np.float64)
        r = X_WC[2, :3]
        a_C = np.stack([np.cos(angle), np.sin(angle),
                        -(r[0] * np.cos(angle) + r[1] * np.sin(angle)) / r[2]], axis=1)
        a_W = a_C @ X_WC[:3, :3].T
        X_WG[:, :3, 0] = a_W / np.linalg.norm(a_W, axis=1, keepdims=True)
    return X_WG


def jittered(X_WG: np.ndarray, rng: np.random.Generator, mm: float, deg: float,
             source: int) -> np.ndarray:
    """X_WG (n, 4, 4) moved by N(0, mm) mm per axis and turned by N(0, deg) degrees about the
    approach (mesh-sampled rows: about the world's z, so the axis stays table-parallel)."""
    if source == IMAGE:
        return np.stack([X @ grasp_jitter(rng, mm, deg) for X in X_WG])
    out = X_WG.copy()
    for X in out:
        a = math.radians(rng.normal(0.0, deg))
        c, s = math.cos(a), math.sin(a)
        x = X[:3, 0]
        X[:3, 0] = [c * x[0] - s * x[1], s * x[0] + c * x[1], x[2]]
        X[:3, 3] += rng.normal(0.0, mm * 1e-3, 3)
    return out


def labels_of(obj: GraspObject, X_WO: np.ndarray, mu: float, X_WG: np.ndarray, source: int,
              rng: np.random.Generator, cfg) -> np.ndarray:
    """(2, n) float: the dataset's label (1 or 0) of grasps X_WG (n, 4, 4) of one grasp source,
    and their robust epsilon where collision-free (else -1)."""
    if source == IMAGE:
        t = grasp_outcomes(obj, X_WO, mu, X_WG, rng, cfg)
        return np.stack([t.success, np.where(t.collision_free, t.robust_epsilon, -1.0)])
    X_OW = invert(X_WO)
    c_O = X_WG[:, :3, 3] @ X_OW[:3, :3].T + X_OW[:3, 3]
    a_O = X_WG[:, :3, 0] @ X_OW[:3, :3].T
    eps = robust_epsilon(obj.caster, c_O, a_O, cfg.friction, cfg.gripper.max_width, rng,
                         cfg.robust).robust_epsilon
    _, free = collision_free(obj.mesh, X_WO, c_O, a_O, cfg.gripper, cfg.collision,
                             obj.collider(X_WO, cfg.gripper))
    return np.stack([is_positive(eps, free, cfg.threshold), np.where(free, eps, -1.0)])


def relabel_object(args) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per (view, source) group of one object: the replayed labels (replays, n) bool (two with
    ``samples``, else one) and the jittered ones (levels, draws, 2, n): label, and robust epsilon
    where collision-free (else -1). ``samples``: robust samples per label (0: the dataset's)."""
    dataset, obj_index, groups, levels, draws, seed, samples = args
    manifest = read_manifest(dataset)
    cfg = dataset_config(manifest, str(dataset / "manifest.json"))
    lab = with_robust_samples(cfg.labels, samples)
    entry = {e.id: e for e in read_meshes(cfg.meshes_dir)}[manifest["objects"][obj_index]["id"]]
    obj = GraspObject.load(cfg.meshes_dir, entry, verify=True)
    rng = np.random.default_rng([seed, obj_index])
    out = []
    for X_WO, X_WC, mu, intr, source, hp in groups:
        X_WG = rebuilt_grasps(hp, X_WC, intr, source)
        replay = np.array([labels_of(obj, X_WO, mu, X_WG, source, rng, lab)[0] > 0
                           for _ in range(2 if samples else 1)])
        jit = np.array([[labels_of(obj, X_WO, mu, jittered(X_WG, rng, mm, deg, source), source,
                                   rng, lab) for _ in range(draws)] for mm, deg in levels])
        out.append((replay, jit.reshape(len(levels), draws, 2, len(hp))))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default="data/datasets/default")
    ap.add_argument("--objects", type=int, default=30, help="validation objects to relabel")
    ap.add_argument("--draws", type=int, default=3, help="jittered labels per row and level")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jitter", type=float, nargs=2, metavar=("MM", "DEG"), action="append",
                    help="a level of pose noise (repeatable; default 0 0, 1 1, 2 2, 3 3)")
    ap.add_argument("--robust-samples", type=int, default=0,
                    help="label from this many robust samples; a first replay is the reference")
    ap.add_argument("--out", help="save the labels (npz) for a later look")
    ap.add_argument("--model", help="a model trained on this dataset: its figures on these rows")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    levels = [tuple(j) for j in args.jitter] if args.jitter else [(0, 0), (1, 1), (2, 2), (3, 3)]
    dataset = Path(args.dataset)
    manifest = read_manifest(dataset)
    cfg = dataset_config(manifest, str(dataset / "manifest.json"))
    val = [o["index"] for o in manifest["objects"] if o["split"] == "validation"]
    chosen = sorted(np.random.default_rng(args.seed).choice(
        val, min(args.objects, len(val)), replace=False).tolist())
    r, views = dataset_rows(dataset), read_views(dataset)
    stored_all = is_positive(r["robust_ferrari_canny"], r["collision_free"],
                             cfg.labels.threshold)
    jobs, rows = [], []
    for o in chosen:
        groups = []
        for im in np.unique(r["image_labels"][r["obj_labels"] == o]):
            v = views.index(int(im))
            intr = views.intrinsics(v, cfg.state.intrinsics)
            for s in (MESH, IMAGE):
                sel = (r["image_labels"] == im) & (r[SOURCE_FIELD] == s)
                if not sel.any():
                    continue
                groups.append((views.X_WO[v], views.X_WC[v], float(views.mu[v]), intr, s,
                               r["hand_poses"][sel].astype(np.float64)))
                rows.append(np.flatnonzero(sel))
        jobs.append((dataset, o, groups, levels, args.draws, args.seed, args.robust_samples))
    rows = np.concatenate(rows)
    log.info("%d validation objects, %d rows, %d levels x %d draws", len(chosen), len(rows),
             len(levels), args.draws)
    results = []
    with process_pool(args.workers) as pool, progress_bar(len(jobs), "objects", "obj") as bar:
        for res in pool.map(relabel_object, jobs):
            results.extend(res)
            bar.update(1)
    y, image, source = stored_all[rows], r["image_labels"][rows], r[SOURCE_FIELD][rows]
    replays = np.concatenate([a for a, _ in results], axis=1)
    if args.robust_samples:
        log.info("labels of %d robust samples; the first replay is the reference",
                 args.robust_samples)
        y = replays[0]
    replay = replays[-1]
    jit = np.concatenate([b for _, b in results], axis=3)
    if args.out:
        np.savez_compressed(args.out, y=y, image=image, source=source, replay=replay, jit=jit,
                            levels=np.array(levels), rows=rows)
    for name, keep in (("mesh-sampled", source == MESH), ("image-sampled", source == IMAGE),
                       ("all rows", np.ones(len(y), bool))):
        if keep.any():
            report(name, y[keep], image[keep], replay[keep], jit[..., keep], levels,
                   ranking=name == "image-sampled")
    if args.model:
        refs = {"the stored labels": stored_all}
        if args.robust_samples:
            refs[f"the {args.robust_samples}-sample reference"] = np.zeros(len(stored_all), bool)
            refs[f"the {args.robust_samples}-sample reference"][rows] = y
        model_figures(args.model, dataset, rows, refs, r["image_labels"],
                      r[SOURCE_FIELD])


def model_figures(model_dir: str, dataset: Path, rows: np.ndarray, refs: dict[str, np.ndarray],
                  views: np.ndarray, sources: np.ndarray) -> None:
    """Print a model's accuracy per grasp source on the dataset's rows ``rows`` (indices into
    all its rows in shard order, all in the model's validation split) against each label of
    ``refs`` (name -> (N,) bool over all rows), and its mean within-image AUC over their
    image-sampled rows (``views``, ``sources``: (N,) of all rows)."""
    from gqcnn.analysis import training_config, within_image_metrics
    from gqcnn.model import GraspQualityModel
    from gqcnn.train import predict_split, split_datasets

    val_ds = split_datasets(training_config(model_dir), dataset)[1]
    p_val = predict_split(GraspQualityModel.load(model_dir), val_ds, bf16=False)[0]
    offsets = np.cumsum([0] + [s["count"] for s in val_ds.manifest["shards"]])
    val_rows = np.concatenate([offsets[i] + np.asarray(r, np.int64)
                               for i, r in enumerate(val_ds.rows)])
    p = np.full(len(views), np.nan)
    p[val_rows] = p_val
    if np.isnan(p[rows]).any():
        raise SystemExit(f"{model_dir}: some of these rows are not in its validation split")
    p, views, sources = p[rows], views[rows], sources[rows]
    for name, ref in refs.items():
        y = ref[rows]
        right = (p > 0.5) == y
        acc = ", ".join(f"{k} {right[m].mean():.1%}" for k, m in (
            ("mesh-sampled", sources == MESH), ("image-sampled", sources == IMAGE),
            ("all rows", np.ones(len(y), bool))) if m.any())
        w = within_image_metrics(p, y, views, sources)
        print(f"{model_dir} against {name}: accuracy {acc}" + (
            "" if w is None else f"; mean within-image AUC {w['mean_image_auc']:.3f} "
            f"({w['images_with_both_outcomes']} images)"))


def report(name: str, y: np.ndarray, image: np.ndarray, replay: np.ndarray, jit: np.ndarray,
           levels: list[tuple[float, float]], ranking: bool) -> None:
    """Print the replay's agreement and, per level (``jit`` (levels, draws, 2, n): labels and
    robust epsilon), the accuracy bounds, the accuracy of the majority of the draws and the
    ranking by their share of positive labels (see the module); with 3 or more draws also
    both figures from the first k draws and their limit as k grows (a fit of a + b / k: the
    figures of a score that knew p exactly)."""
    print(f"{name}: {len(y)} rows, {y.mean():.1%} positive; replay: {np.mean(replay == y):.1%} "
          f"repeat the stored label")
    groups = [k for k in (image == i for i in np.unique(image)) if 0 < y[k].sum() < k.sum()]
    for (mm, deg), level in zip(levels, jit):
        draws = level[:, 0] > 0
        A = float(np.mean(draws == y[None]))
        acc, auc, img = zip(*(plug_in(y, replay, level[:k], groups if ranking else [])
                              for k in range(1, len(level) + 1)))
        line = (f"  moved {mm:g} mm, {deg:g} deg: a draw agrees {A:.1%}; a pose-blind score's "
                f"accuracy between {A:.1%} and {(1 + np.sqrt(max(2 * A - 1, 0))) / 2:.1%} "
                f"(the draws' majority: {acc[-1]:.1%}); their share of positives' ")
        if ranking:
            line += f"mean within-image AUC {img[-1]:.3f} ({len(groups)} images), "
        print(f"{line}overall AUC {auc[-1]:.3f}")
        if len(level) >= 3:
            odd = np.arange(1, len(level) + 1, 2)
            limit = (f"    as the draws grow: accuracy (odd k) "
                     f"{' '.join(f'{acc[k - 1]:.1%}' for k in odd)} -> {limit_of(odd, acc):.1%}")
            if ranking:
                ks = np.arange(1, len(level) + 1)
                limit += (f"; within-image AUC {' '.join(f'{a:.3f}' for a in img)} -> "
                          f"{limit_of(ks, img):.3f}")
            print(limit)


def plug_in(y: np.ndarray, replay: np.ndarray, level: np.ndarray,
            groups: list[np.ndarray]) -> tuple[float, float, float]:
    """Accuracy of the majority of the draws ``level`` (k, 2, n) (ties: the replay), the overall
    ROC AUC of their share of positives (ties broken by the mean robust epsilon), and its mean
    AUC within the row groups ``groups`` (nan without groups)."""
    share = (level[:, 0] > 0).mean(axis=0)
    score = share + 1e-3 * np.clip(level[:, 1], 0.0, 1.0).mean(axis=0)
    acc = float(np.mean(np.where(share == 0.5, replay, share > 0.5) == y))
    auc = roc_auc_score(y, score) if 0 < y.sum() < len(y) else float("nan")
    img = float(np.mean([roc_auc_score(y[g], score[g]) for g in groups])) if groups else \
        float("nan")
    return acc, auc, img


def limit_of(k: np.ndarray, values) -> float:
    """a of the least-squares fit values ~ a + b / k (k (m,) draws, m >= 2)."""
    A = np.c_[np.ones(len(k)), 1.0 / np.asarray(k, float)]
    return float(np.linalg.lstsq(A, np.asarray(values, float)[np.asarray(k) - 1], rcond=None)[0][0])

if __name__ == "__main__":
    main()
