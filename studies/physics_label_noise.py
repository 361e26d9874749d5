"""How much of a physical label can an image predict? The hidden friction's share of it.

    python -m studies.physics_label_noise [--dataset data/datasets/physics240] \
        [--objects 12] [--draws 2] [--workers 2] [--jitter MM DEG]

A dataset made with ``on_policy.physics`` stores, per image-sampled row, the strict MuJoCo
outcome of its grasp in its state, at the state's friction mu (drawn per view from the state
sampler's truncated normal; the image does not show it). For a seeded choice of the validation
split's objects, each executed row is run again from the shards alone (the grasp rebuilt from
``hand_poses`` and the view's X_WC, the object at the view's X_WO):

* at the stored mu (``replay``): how often the outcome repeats (float32 storage of the pose is
  the only difference, so this measures how chaotic the outcome is at the margin);
* at ``draws`` fresh draws of mu from the state's distribution: the agreement A with the stored
  outcome. A predictor that sees the image but not mu can be right on at most E[max(p, 1 - p)]
  of the rows (p = P(held | image)); that lies in [A, (1 + sqrt(2A - 1)) / 2].
  The mean of the fresh outcomes, a score that knows each row's p up to ``draws`` samples,
  ranked against the stored outcome gives a lower estimate of the ranking ceiling (mean
  within-image and overall ROC AUC).

With ``--jitter MM DEG`` the fresh draws keep the stored mu and move the grasp instead: its
centre by N(0, MM) millimetres along each axis of the grasp frame (in the image plane and in
depth) and its angle by N(0, DEG) degrees about the approach. That is the share of the label a
predictor cannot know if it cannot tell the grasp's pose to better than that (a crop pixel is
2.7 mm at 0.7 m, the sensor's axial noise 1.2-2 mm): the ceiling of an image-based score at that
resolution, as the fresh frictions give it for the hidden friction.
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
from dexgen.dataset.on_policy import NOT_EXECUTED, PHYSICS_SUCCESS, SOURCE_FIELD
from dexgen.dataset.shards import HAND_POSE, read_manifest, read_views
from dexgen.dataset.unit import dataset_config, physics_scene
from dexgen.grasps.objects import GraspObject
from dexgen.image_sampler.candidates import grasp_pose
from dexgen.meshes.intake import read_manifest as read_meshes
from dexgen.physics.trials import require_physics
from dexgen.scene.state import sample_truncated_normal
from studies.label_noise import read_rows

log = logging.getLogger(__name__)
FIELDS = ("hand_poses", "image_labels", "obj_labels", SOURCE_FIELD, PHYSICS_SUCCESS)


def executed_rows(dataset: Path) -> dict[str, np.ndarray]:
    """The columns of :data:`FIELDS` of the image-sampled rows that were executed."""
    r = read_rows(dataset, FIELDS)[1]
    keep = (r[SOURCE_FIELD] == 1) & (r[PHYSICS_SUCCESS] != NOT_EXECUTED)
    return {k: v[keep] for k, v in r.items()}


def grasp_jitter(rng: np.random.Generator, sigma_mm: float, sigma_deg: float) -> np.ndarray:
    """X_GG' (4, 4): a rotation about the approach z_G by N(0, sigma_deg) degrees and a
    translation by N(0, sigma_mm) millimetres along each grasp axis."""
    a = math.radians(rng.normal(0.0, sigma_deg))
    X = np.eye(4)
    X[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    X[:3, 3] = rng.normal(0.0, sigma_mm * 1e-3, 3)
    return X


def rerun_object(args) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per view of one object: the replayed outcomes (n,) and the fresh ones (draws, n), both
    int8 (1 held, 0 not, -1 the pose did not stand)."""
    dataset, obj_index, views, rows, draws, seed, jitter = args
    manifest = read_manifest(dataset)
    cfg = dataset_config(manifest, str(dataset / "manifest.json"))
    entry = {e.id: e for e in read_meshes(cfg.meshes_dir)}[manifest["objects"][obj_index]["id"]]
    obj = GraspObject.load(cfg.meshes_dir, entry, verify=True)
    scene = physics_scene(cfg.meshes_dir, entry, obj, cfg)
    rng = np.random.default_rng([seed, obj_index])
    st = cfg.state
    out = []
    for (X_WO, X_WC, mu, intr), hp in zip(views, rows):
        X_OC = invert(X_WO) @ X_WC
        X_OG = [X_OC @ grasp_pose(h[HAND_POSE["row"]], h[HAND_POSE["col"]],
                                  h[HAND_POSE["angle"]], h[HAND_POSE["depth"]], intr) for h in hp]
        runs = [(mu, X_OG)] + [
            (mu, [X @ grasp_jitter(rng, *jitter) for X in X_OG]) if jitter else
            (sample_truncated_normal(rng, st.friction_mean, st.friction_std, st.friction_min,
                                     st.friction_max), X_OG) for _ in range(draws)]
        res = []
        for m, grasps in runs:
            held, _ = scene.strict_outcomes(X_WO, grasps, m)
            res.append(np.full(len(hp), -1, np.int8) if held is None else held.astype(np.int8))
        out.append((res[0], np.stack(res[1:])))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default="data/datasets/physics240")
    ap.add_argument("--objects", type=int, default=12, help="validation objects to rerun")
    ap.add_argument("--draws", type=int, default=2, help="fresh friction draws per row")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jitter", type=float, nargs=2, metavar=("MM", "DEG"), default=None,
                    help="fresh draws move the grasp (N(0, MM) mm, N(0, DEG) deg) at the stored "
                    "mu instead of drawing mu again")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    require_physics()
    dataset = Path(args.dataset)
    manifest = read_manifest(dataset)
    cfg = dataset_config(manifest, str(dataset / "manifest.json"))
    val = [o["index"] for o in manifest["objects"] if o["split"] == "validation"]
    chosen = sorted(np.random.default_rng(args.seed).choice(
        val, min(args.objects, len(val)), replace=False).tolist())
    r, views = executed_rows(dataset), read_views(dataset)
    jobs, stored, image = [], [], []
    for o in chosen:
        vs, hs = [], []
        for im in np.unique(r["image_labels"][r["obj_labels"] == o]):
            sel = r["image_labels"] == im
            v = views.index(int(im))
            intr = views.intrinsics(v, cfg.state.intrinsics)
            vs.append((views.X_WO[v], views.X_WC[v], float(views.mu[v]), intr))
            hs.append(r["hand_poses"][sel].astype(np.float64))
            stored.append(r[PHYSICS_SUCCESS][sel].astype(np.int8))
            image.append(np.full(sel.sum(), im))
        jobs.append((dataset, o, vs, hs, args.draws, args.seed, args.jitter))
    log.info("%d validation objects, %d executed rows, %d fresh draws each (%s)", len(chosen),
             sum(map(len, stored)), args.draws,
             f"grasp moved by {args.jitter[0]} mm, {args.jitter[1]} deg" if args.jitter
             else "friction drawn again")
    results = []
    with process_pool(args.workers) as pool, progress_bar(len(jobs), "objects", "obj") as bar:
        for res in pool.map(rerun_object, jobs):
            results.extend(res)
            bar.update(1)
    y, image = np.concatenate(stored), np.concatenate(image)
    replay = np.concatenate([a for a, _ in results])
    fresh = np.concatenate([b for _, b in results], axis=1)
    report(y, image, replay, fresh)


def report(y: np.ndarray, image: np.ndarray, replay: np.ndarray, fresh: np.ndarray) -> None:
    """Print the agreements, the accuracy bounds and the ranking ceiling (see the module)."""
    stood = (replay >= 0) & (fresh >= 0).all(axis=0)
    y, image, replay, fresh = y[stood], image[stood], replay[stood], fresh[:, stood]
    A = float(np.mean(fresh == y[None]))
    print(f"{len(y)} rows ({(~stood).sum()} left out: a rerun pose did not stand), "
          f"{y.mean():.1%} held")
    print(f"replay at the stored mu: {np.mean(replay == y):.1%} repeat")
    print(f"fresh draws: {A:.1%} agree with the stored outcome (draws agree with each other "
          f"{np.mean(fresh[0] == fresh[-1]) if len(fresh) > 1 else float('nan'):.1%})")
    print(f"accuracy a predictor blind to the draw can reach: between {A:.1%} and "
          f"{(1 + np.sqrt(max(2 * A - 1, 0))) / 2:.1%}")
    score = fresh.mean(axis=0)
    aucs = [roc_auc_score(y[k], score[k]) for k in (image == i for i in np.unique(image))
            if 0 < y[k].sum() < k.sum()]
    print(f"score = mean of the fresh outcomes: mean within-image AUC {np.mean(aucs):.3f} "
          f"({len(aucs)} images), overall AUC {roc_auc_score(y, score):.3f}, accuracy "
          f"(score > 0.5, ties by the replay) "
          f"{np.mean(np.where(score == 0.5, replay, score > 0.5) == y):.1%}")


if __name__ == "__main__":
    main()
