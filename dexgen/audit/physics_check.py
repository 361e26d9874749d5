"""The physics audit (``dexgen physics-check``): analytic labels against MuJoCo trials.

For a dataset (its manifest's config) or a mesh folder (the default dataset config):

1. a seeded choice of ``objects`` objects; per object its grasps and labels exactly as the
   generator made them (:func:`dexgen.grasps.labels.label_object` on the unit's own stream, so a
   dataset's grasps are the ones it holds), the (stable pose, grasp) pairs the dataset keeps
   (table-parallel), and up to ``grasps`` of them, half labelled positive and half negative
   (the rest filled from the other class when one runs short);
2. each pair in the state of the pose's first view (its planar pose and friction), approached
   along the label's first clear approach frame (the vertical one when none is clear), in a
   :class:`dexgen.physics.trials.PhysicsScene` trial;
3. ``report.json`` + ``report.md``: label against outcome, counted strictly (the hand touching
   the object or the table during the approach is a failure, as "collision-free" claims) and
   with pushing
   allowed; agreement, precision and recall of positive labels with 95 % intervals, and the
   same reweighted to the objects' natural positive rate; ROC AUC of robust epsilon; per family;
   agreement for other thresholds; trials on poses that do not stand are counted apart. Plots:
   success against robust epsilon, the confusion matrix, and a strip of trial frames.
"""

from __future__ import annotations

import logging
import math
import time
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated

import numpy as np

from dexgen.common.config import AT_LEAST_ONE, NON_NEGATIVE, Range, load_config
from dexgen.common.files import output_dir, read_json
from dexgen.common.stats import wilson_interval
from dexgen.common.transforms import invert, rotate_vectors, transform_points
from dexgen.common.workers import process_pool
from dexgen.dataset.unit import DatasetConfig, unit_labels, unit_seed
from dexgen.dataset.unit import dataset_config as dataset_config_of
from dexgen.grasps.collision import approach_clear, approach_frames
from dexgen.grasps.labels import is_positive
from dexgen.grasps.robust import perturb_poses
from dexgen.meshes.intake import MeshEntry
from dexgen.meshes.intake import read_manifest as read_meshes
from dexgen.physics.trials import PhysicsConfig, mesh_folder_scene, require_physics

log = logging.getLogger(__name__)

#: Label thresholds whose agreement the report also gives.
THRESHOLDS = (0.001, 0.002, 0.005)


@dataclass(frozen=True)
class AuditConfig:
    """What the audit samples and how it simulates."""

    objects: Annotated[int, AT_LEAST_ONE] = 20
    grasps: Annotated[int, AT_LEAST_ONE] = 25
    seed: Annotated[int, NON_NEGATIVE] = 0
    #: Per audited grasp, this many more executions under the labels' own perturbations (object
    #: and gripper pose, friction; :func:`dexgen.grasps.robust.perturb_poses`): the physical
    #: counterpart of robust epsilon. 0: the nominal trial only.
    perturbed: Annotated[int, Range(ge=0, le=1000)] = 0
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)


def family_of(object_id: str) -> str:
    """The object family of a mesh id: the procedural family, ``pybullet`` or ``other``."""
    if object_id.startswith("pb-"):
        return "pybullet"
    for fam in ("convex", "superquadric", "union", "extrusion"):
        if object_id.endswith(fam):
            return fam
    return "other"


def _choose(labels: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of up to ``count`` items, half of them positive where possible (sorted)."""
    pos, neg = np.flatnonzero(labels), np.flatnonzero(~labels)
    half = count // 2
    n_pos = min(len(pos), max(half, count - len(neg)))
    n_neg = min(len(neg), count - n_pos)
    pick = np.concatenate([rng.choice(pos, n_pos, replace=False),
                           rng.choice(neg, n_neg, replace=False)]).astype(int)
    return np.sort(pick)


def audit_object(args: tuple[str, MeshEntry, int, DatasetConfig, AuditConfig]) -> dict:
    """The trials of one object: a dict with its id, family, trials (list of dicts), poses'
    settling rotations and seconds."""
    from dexgen.scene.state import sample_view

    mesh_dir, entry, index, cfg, audit = args
    t0 = time.perf_counter()
    lc = cfg.labels
    obj, labels = unit_labels(mesh_dir, entry, cfg)
    kk, gg = np.nonzero(labels.table_parallel)
    positive = is_positive(labels.robust.robust_epsilon[gg], labels.collision_free[kk, gg],
                           lc.threshold)
    out = {"id": entry.id, "index": index, "family": family_of(entry.id), "trials": [],
           "pairs": int(len(kk)), "pair_positives": int(positive.sum()), "poses": {}}
    if not len(kk):
        out["seconds"] = time.perf_counter() - t0
        return out
    rng = np.random.default_rng(np.random.SeedSequence(
        [audit.seed, zlib.crc32(entry.id.encode("utf-8")), 0xA0D17]))
    pick = _choose(positive, audit.grasps, rng)
    scene = mesh_folder_scene(mesh_dir, obj.mesh, entry.sha256, lc.gripper, audit.physics)
    states = {}
    for i in pick:
        k, g = int(kk[i]), int(gg[i])
        if k not in states:
            vrng = np.random.default_rng(unit_seed(cfg.seed, entry.id, 1, k, 0))
            states[k] = sample_view(vrng, entry, index, k, cfg.state)
        state = states[k]
        c_W = transform_points(state.X_WO, labels.grasps.centers[g:g + 1])[0]
        a_W = rotate_vectors(state.X_WO, labels.grasps.axes[g:g + 1])[0]
        frames = approach_frames(c_W, a_W, lc.collision.approach_angles_deg)
        collider = obj.collider(state.X_WO, lc.gripper)
        X_WG = next((X for X in frames if approach_clear(
            collider, X, lc.collision.approach_dist, lc.collision.approach_step)), frames[0])
        X_OG = invert(state.X_WO) @ X_WG
        t1 = time.perf_counter()
        res = scene.trial(state.X_WO, X_OG, state.mu)
        extra = {}
        if audit.perturbed:
            prng = np.random.default_rng(np.random.SeedSequence(
                [audit.seed, zlib.crc32(entry.id.encode("utf-8")), 0xA0D17, k, g]))
            X_s, mu_s = perturb_poses(X_OG, state.mu, audit.perturbed, prng, lc.robust)
            runs = [scene.trial(state.X_WO, X, m) for X, m in zip(X_s, mu_s)]
            extra["perturbed_held"] = [r.held for r in runs]
            extra["perturbed_strict"] = [r.strict for r in runs]
        out["trials"].append({
            "object": entry.id, "family": out["family"], "pose": k, "grasp": g,
            "robust_epsilon": float(labels.robust.robust_epsilon[g]),
            "collision_free": bool(labels.collision_free[k, g]),
            "label": bool(positive[i]), "mu": float(state.mu), "X_OG": X_OG.tolist(),
            "X_WO": np.asarray(state.X_WO).tolist(),
            "seconds": time.perf_counter() - t1, **res.to_json(), **extra})
        out["poses"][str(k)] = res.settle_deg
    out["convex_parts"] = scene.parts
    out["seconds"] = time.perf_counter() - t0
    return out


def _rate(k: int, n: int) -> dict:
    lo, hi = wilson_interval(k, n)
    return {"value": k / n if n else float("nan"), "ci95": [lo, hi], "k": int(k), "n": int(n)}


def agreement_table(label: np.ndarray, outcome: np.ndarray, natural_rate: float) -> dict:
    """Label (n,) bool against physical outcome (n,) bool: the confusion matrix, agreement,
    precision and recall of the positive labels (Wilson 95 % intervals), and agreement and
    recall reweighted from the sample's positive rate to ``natural_rate`` (the precision,
    P(held | positive label), does not depend on that rate)."""
    label, outcome = np.asarray(label, bool), np.asarray(outcome, bool)
    tp = int(np.sum(label & outcome))
    fp = int(np.sum(label & ~outcome))
    fn = int(np.sum(~label & outcome))
    tn = int(np.sum(~label & ~outcome))
    n = len(label)
    out = {"n": n, "confusion": {"tp": tp, "fp": fp, "fn": fn, "tn": tn},
           "agreement": _rate(tp + tn, n), "precision": _rate(tp, tp + fp),
           "recall": _rate(tp, tp + fn)}
    # P(held | label) per class (independent of how many of each class were sampled, so the
    # precision is the natural one), recombined at the natural share of positive labels
    held_pos = tp / (tp + fp) if tp + fp else float("nan")
    held_neg = fn / (fn + tn) if fn + tn else float("nan")
    p = natural_rate
    out["natural_positive_rate"] = p
    out["agreement_natural"] = p * held_pos + (1 - p) * (1 - held_neg)
    held = p * held_pos + (1 - p) * held_neg
    out["recall_natural"] = p * held_pos / held if held > 0 else float("nan")
    return out


def _auc(y: np.ndarray, s: np.ndarray) -> float:
    from sklearn.metrics import roc_auc_score

    y = np.asarray(y, bool)
    return float(roc_auc_score(y, s)) if 0 < y.sum() < len(y) else float("nan")


def summarize(objects: list[dict], threshold: float, unstable_deg: float = 5.0,
              natural_rate: float | None = None) -> dict:
    """The audit's figures from the per-object results of :func:`audit_object` (``natural_rate``
    by default the positive share of all the objects' table-parallel pairs)."""
    trials = [t for o in objects for t in o["trials"]]
    pairs = sum(o["pairs"] for o in objects)
    if natural_rate is None:
        natural_rate = sum(o["pair_positives"] for o in objects) / pairs if pairs else 0.0
    stable = [t for t in trials if not t["unstable"]]
    poses = [d for o in objects for d in o["poses"].values()]
    eps = np.array([t["robust_epsilon"] for t in stable])
    free = np.array([t["collision_free"] for t in stable], bool)
    label = np.array([t["label"] for t in stable], bool)
    held = np.array([t["held"] for t in stable], bool)
    touched = np.array([t["approach_contact"] or t["approach_table"] for t in stable], bool)
    strict = np.array([t["strict"] for t in stable], bool)  # TrialResult.strict
    r = {"objects": len(objects), "trials": len(trials), "stable_trials": len(stable),
         "unstable_trials": len(trials) - len(stable), "threshold": threshold,
         "poses_checked": len(poses),
         "unstable_pose_rate": (float(np.mean(np.array(poses) > unstable_deg)) if poses
                                else float("nan")),
         "strict": agreement_table(label, strict, natural_rate),
         "pushing_allowed": agreement_table(label, held, natural_rate),
         "approach_contact_rate": float(touched.mean()) if len(touched) else float("nan"),
         "epsilon_auc": {"all": _auc(strict, eps), "clear_in_both": _auc(
             strict[free & ~touched], eps[free & ~touched])},
         "by_threshold": {}, "by_family": {},
         "seconds_per_trial": float(np.mean([t["seconds"] for t in trials])) if trials else
         float("nan")}
    for d in THRESHOLDS:
        a = agreement_table(is_positive(eps, free, d), strict, natural_rate)
        r["by_threshold"][f"{d:g}"] = {k: a[k] for k in ("agreement", "precision", "recall")}
    if stable and "perturbed_strict" in stable[0]:
        r["perturbed"] = perturbed_summary(stable, label, eps)
    for fam in sorted({t["family"] for t in stable}):
        sel = np.array([t["family"] == fam for t in stable])
        r["by_family"][fam] = {"trials": int(sel.sum()),
                               "agreement": _rate(int(np.sum(label[sel] == strict[sel])),
                                                  int(sel.sum())),
                               "label_positive": int(label[sel].sum()),
                               "held": int(strict[sel].sum())}
    return r


def perturbed_summary(stable: list[dict], label: np.ndarray, eps: np.ndarray) -> dict:
    """Robust epsilon and the labels against the physical success rates under the labels'
    perturbations (each trial's ``perturbed_held`` and ``perturbed_strict``), counted with pushing
    allowed (``held``: what robust epsilon, which ignores collisions, claims) and strictly: per
    counting the mean rate of positive and negative labels, the label's agreement etc. with "holds
    in at least half of them", robust epsilon's ROC AUC for that and its Spearman correlation with
    the rate."""
    from scipy.stats import spearmanr

    out: dict = {"executions": len(stable[0]["perturbed_strict"])}
    for counting in ("held", "strict"):
        rate = np.array([np.mean(t[f"perturbed_{counting}"]) for t in stable])
        majority = rate >= 0.5
        varied = len(rate) > 2 and np.ptp(rate) > 0 and np.ptp(eps) > 0
        out[counting] = {
            "rate_positive": float(rate[label].mean()) if label.any() else float("nan"),
            "rate_negative": float(rate[~label].mean()) if (~label).any() else float("nan"),
            "majority": agreement_table(label, majority, float(np.mean(label))),
            "epsilon_auc": _auc(majority, eps),
            "spearman": float(spearmanr(eps, rate).statistic) if varied else float("nan")}
    return out


def audit_source(source: str | Path, dataset_config: str | Path | None = None
                 ) -> tuple[DatasetConfig, float | None]:
    """The dataset config of a dataset folder (its manifest's, and its positive rate) or of a
    mesh folder (``dataset_config``'s, a YAML file as ``dexgen generate`` takes, or the defaults,
    on those meshes; natural rate None: from the audited objects)."""
    path = Path(source) / "manifest.json"
    manifest = read_json(path, "manifest", "give a dataset folder or a mesh folder")
    kind = manifest.get("kind")
    if kind == "dexgen-dataset":
        if dataset_config is not None:
            raise ValueError(f"{source}: a dataset is audited with its own config (its "
                             "manifest's); a dataset config is for a mesh folder")
        return dataset_config_of(manifest, str(path)), float(manifest["positive_rate"])
    if kind == "dexgen-meshes":
        cfg = DatasetConfig() if dataset_config is None else load_config(DatasetConfig,
                                                                         dataset_config)
        return replace(cfg, meshes_dir=str(source)), None
    raise ValueError(f"{path}: neither a dataset nor a mesh folder (kind {kind!r})")


def physics_check(source: str | Path, out_dir: str | Path, audit: AuditConfig | None = None,
                  workers: int = 1, pictures: bool = True,
                  dataset_config: str | Path | None = None) -> dict:
    """Run the audit of a dataset or mesh folder (labelled as ``dataset_config`` labels, see
    :func:`audit_source`); writes and returns the report."""
    from dexgen.common.progress import progress_bar

    require_physics()
    audit = audit or AuditConfig()
    cfg, natural = audit_source(source, dataset_config)
    entries = read_meshes(cfg.meshes_dir)
    if cfg.max_objects:
        entries = entries[:cfg.max_objects]
    rng = np.random.default_rng(np.random.SeedSequence([audit.seed, 0xA0D17]))
    chosen = np.sort(rng.choice(len(entries), min(audit.objects, len(entries)), replace=False))
    jobs = [(cfg.meshes_dir, entries[i], int(i), cfg, audit) for i in chosen]
    out = Path(out_dir)
    output_dir(out, "report folder", create=False)  # checked now, made when the report is
    t0 = time.perf_counter()
    results = []
    with progress_bar(len(jobs), "physics", "obj") as bar:
        if workers > 1 and len(jobs) > 1:
            with process_pool(workers) as pool:
                for r in pool.map(audit_object, jobs, chunksize=1):
                    results.append(r)
                    bar.update()
        else:
            for job in jobs:
                results.append(audit_object(job))
                bar.update()
    wall = time.perf_counter() - t0
    report = summarize(results, cfg.labels.threshold, audit.physics.unstable_deg, natural)
    from dexgen.common.config import to_dict

    report.update({"source": str(source), "dataset_config": None if dataset_config is None
                   else str(dataset_config), "meshes": cfg.meshes_dir, "wall_seconds": wall,
                   "workers": workers, "trials_per_second": report["trials"] / wall if wall
                   else float("nan"), "config": to_dict(audit)})
    from dexgen.common.files import write_json

    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "trials.json", {"objects": results})
    write_json(out / "report.json", report)
    (out / "report.md").write_text("\n".join(report_markdown(report)) + "\n")
    if pictures and report["trials"]:
        from dexgen.audit.pictures import save_audit_plots, save_trial_strip

        save_audit_plots(results, report, out)
        save_trial_strip(results, cfg, audit.physics, out / "trials.png")
    return report


def _pct(r: dict) -> str:
    v, (lo, hi) = r["value"], r["ci95"]
    if not math.isfinite(v):
        return "—"
    return f"{v:.1%} ({lo:.1%}–{hi:.1%}, {r['k']}/{r['n']})"


def report_markdown(r: dict) -> list[str]:
    """The audit report as Markdown lines."""
    lines = [f"# Physics check of {r['source']}", "",
             f"{r['trials']} trials on {r['objects']} objects ({r['unstable_trials']} on poses "
             f"that turned > unstable limit while settling, counted apart; "
             f"{r['unstable_pose_rate']:.1%} of the {r['poses_checked']} poses tried), "
             f"{r['seconds_per_trial']:.3f} s per trial, {r['trials_per_second']:.1f} trials/s "
             f"with {r['workers']} workers; label threshold {r['threshold']:g}.", "",
             "| counting | agreement (95 % CI) | precision of positive labels | recall | "
             "agreement / recall at the natural positive rate | TP | FP | FN | TN |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, key in (("strict (approach contact fails)", "strict"),
                      ("pushing allowed", "pushing_allowed")):
        a = r[key]
        c = a["confusion"]
        lines.append(f"| {name} | {_pct(a['agreement'])} | {_pct(a['precision'])} | "
                     f"{_pct(a['recall'])} | {a['agreement_natural']:.1%} / "
                     f"{a['recall_natural']:.1%} (rate {a['natural_positive_rate']:.1%}) | "
                     f"{c['tp']} | {c['fp']} | {c['fn']} | {c['tn']} |")
    e = r["epsilon_auc"]
    lines += ["", f"Robust epsilon as a predictor of holding (strict): ROC AUC {e['all']:.3f} "
              f"over all trials, {e['clear_in_both']:.3f} over those clear in both checks; the "
              f"hand touched the object or the table on the way in on "
              f"{r['approach_contact_rate']:.1%}.", "",
              "| threshold δ | agreement (strict) | precision | recall |", "|---|---|---|---|"]
    lines += [f"| {d} | {_pct(a['agreement'])} | {_pct(a['precision'])} | {_pct(a['recall'])} |"
              for d, a in r["by_threshold"].items()]
    if "perturbed" in r:
        pr = r["perturbed"]
        lines += ["", f"Under the labels' own perturbations ({pr['executions']} executions per "
                  "grasp):", "",
                  "| counting | held, positive labels | held, negative labels | agreement with "
                  "\"held in at least half\" | precision | recall | robust-ε AUC | Spearman |",
                  "|---|---|---|---|---|---|---|---|"]
        for name, key in (("pushing allowed", "held"), ("strict", "strict")):
            a = pr[key]
            m = a["majority"]
            lines.append(f"| {name} | {a['rate_positive']:.1%} | {a['rate_negative']:.1%} | "
                         f"{_pct(m['agreement'])} | {_pct(m['precision'])} | "
                         f"{_pct(m['recall'])} | {a['epsilon_auc']:.3f} | {a['spearman']:.3f} |")
    lines += ["", "| family | trials | labelled positive | held | agreement (strict) |",
              "|---|---|---|---|---|"]
    lines += [f"| {f} | {a['trials']} | {a['label_positive']} | {a['held']} | "
              f"{_pct(a['agreement'])} |" for f, a in r["by_family"].items()]
    return lines
