"""Judging a label change on the trials of a physics audit, without simulating again.

A physics audit (:func:`dexgen.audit.physics_check.physics_check`) stores every trial (object, pose,
grasp index, state, physical outcome) in ``trials.json``. A label change (a :class:`LabelConfig`
variant: the threshold, the collision sweep, the robust perturbations, ...) is judged on *the
same trials*: each audited object is labelled again with the variant, from the same seed stream
as the audit's own labels (so the same grasps are sampled and the same perturbations drawn while
the antipodal sampler and the number of robust samples are unchanged), and the new labels are
compared with the stored outcomes by :func:`dexgen.audit.physics_check.agreement_table`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from dexgen.audit.physics_check import agreement_table, audit_source
from dexgen.common.config import with_overrides
from dexgen.common.files import read_json
from dexgen.dataset.unit import DatasetConfig, unit_labels
from dexgen.grasps.labels import LabelConfig, is_positive
from dexgen.meshes.intake import read_manifest as read_meshes


def read_audit(audit_dir: str | Path) -> tuple[list[dict], dict]:
    """The per-object results (``trials.json``) and the report (``report.json``) of an audit."""
    d = Path(audit_dir)
    trials = read_json(d / "trials.json", "physics audit trials", "run dexgen physics-check")
    report = read_json(d / "report.json", "physics audit report", "run dexgen physics-check")
    return trials["objects"], report


def relabel(objects: list[dict], cfg: DatasetConfig, labels: LabelConfig
            ) -> tuple[np.ndarray, np.ndarray]:
    """Robust epsilon (n,) and collision-free (n,) bool of all the audited grasps (the objects'
    trials in order) under ``labels``.

    Raises ValueError when a variant samples other grasps than the audit did (a changed
    antipodal sampler): the trials would not be the same grasps.
    """
    entries = {e.id: e for e in read_meshes(cfg.meshes_dir)}
    eps, free = [], []
    for o in objects:
        if not o["trials"]:
            continue
        _, lab = unit_labels(cfg.meshes_dir, entries[o["id"]],
                             dataclasses.replace(cfg, labels=labels))
        k = np.array([t["pose"] for t in o["trials"]], int)
        g = np.array([t["grasp"] for t in o["trials"]], int)
        X_OG = np.array([t["X_OG"] for t in o["trials"]], np.float64)
        if g.max() >= len(lab.grasps) or not np.allclose(lab.grasps.centers[g], X_OG[:, :3, 3],
                                                          atol=1e-9):
            raise ValueError(f"{o['id']}: the label variant samples other grasps than the "
                             "audit (keep the antipodal sampler unchanged)")
        eps.append(lab.robust.robust_epsilon[g])
        free.append(lab.collision_free[k, g])
    return np.concatenate(eps or [np.zeros(0)]), np.concatenate(free or [np.zeros(0, bool)])


def strict_outcomes(objects: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Per trial of all objects: stable (n,) bool (the pose did not turn while settling) and the
    strict outcome (n,) bool (held, no contact on the way in)."""
    trials = [t for o in objects for t in o["trials"]]
    stable = np.array([not t["unstable"] for t in trials], bool)
    return stable, np.array([t["strict"] for t in trials], bool)


def judge(audit_dir: str | Path, variants: dict[str, dict]) -> dict[str, dict]:
    """Agreement tables (strict counting, stable poses) of the audit's own labels and of each
    label variant, given as overrides of the audited dataset's label config, e.g.
    ``{"threshold 0.001": {"threshold": 0.001}}``."""
    objects, report = read_audit(audit_dir)
    cfg, natural = audit_source(report["source"], report.get("dataset_config"))
    natural = report["strict"]["natural_positive_rate"] if natural is None else natural
    stable, strict = strict_outcomes(objects)
    stored = np.array([t["label"] for o in objects for t in o["trials"]], bool)
    table = {"audit": agreement_table(stored[stable], strict[stable], natural)}
    for name, override in variants.items():
        labels = with_overrides(cfg.labels, override, f"label variant {name!r}")
        eps, free = relabel(objects, cfg, labels)
        lab = is_positive(eps, free, labels.threshold)
        table[name] = agreement_table(lab[stable], strict[stable], natural)
        table[name]["robust_epsilon"] = eps.tolist()
        table[name]["collision_free"] = free.tolist()
    return table

