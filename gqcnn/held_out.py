"""Is an evaluation's mesh set held out from the model's training data?

By name and bytes: a mesh whose id or sha256 is among the training meshes (recorded in the
model, or read from its training dataset) is refused. By geometry
(:mod:`dexgen.meshes.signature`): the training meshes are found again in their folders (the
training dataset's mesh folder, and those of the model a fine-tuned model started from), and a
held-out mesh whose shape signature lies within ``SAME_SHAPE`` of a training mesh's (a copy under
another name, re-exported, rescaled or turned) is refused too; those within ``NEAR_DUPLICATE``
are reported as near-duplicates (warned and returned) but allowed.

Also what the model was trained for: its label config (:func:`model_labels`) and setup
(:func:`model_setup`), and an evaluation config made to a setup (:func:`with_setup`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np

from dexgen.common.config import from_dict
from dexgen.dataset.shards import dataset_meshes
from dexgen.dataset.shards import read_manifest as read_dataset
from dexgen.grasps.labels import LabelConfig, dataset_labels
from dexgen.meshes.intake import MeshEntry
from dexgen.meshes.intake import read_manifest as read_meshes
from dexgen.meshes.signature import NEAR_DUPLICATE, folder_signatures, signature_distance
from gqcnn.model import GraspQualityModel

log = logging.getLogger(__name__)

#: Signatures this close are the same shape (a copy): refused like a matching id.
SAME_SHAPE = 1e-3


class HeldOutError(ValueError):
    """A held-out mesh is part of the model's training data."""


def _model_record(model_dir: str | Path) -> dict:
    path = Path(model_dir) / GraspQualityModel.META
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the model record ({exc})") from None


def model_labels(model_dir: str | Path) -> LabelConfig:
    """The label config of the model's training dataset (recorded with the model, or read from
    the dataset's manifest for models that predate that record)."""
    meta = _model_record(model_dir)
    if "labels" in meta:
        return from_dict(LabelConfig, meta["labels"], f"{model_dir}/model.json: labels")
    if "dataset" not in meta:
        raise ValueError(f"{model_dir}: the model does not record its training data")
    return dataset_labels(read_dataset(meta["dataset"]), f"{meta['dataset']}/manifest.json")


def model_setup(model_dir: str | Path):
    """The setup (:class:`dexgen.dataset.setups.SetupConfig`) the model was trained for:
    recorded with the model, or the one its training dataset holds; None for a model that records
    neither (its dataset gone)."""
    from dexgen.dataset.setups import dataset_setup, setup_from_json

    meta = _model_record(model_dir)
    source = f"{model_dir}/model.json"
    if "setup" in meta:
        return setup_from_json(meta["setup"], f"{source}: setup")
    try:
        manifest = read_dataset(meta["dataset"])
    except (KeyError, OSError, ValueError):
        return None
    return setup_from_json(dataset_setup(manifest, f"{meta['dataset']}/manifest.json"), source)


def with_setup(cfg, model_dir: str | Path):
    """(the evaluation config ``cfg`` (:class:`gqcnn.evaluate.EvalConfig`) with its setup's
    camera, sensor, gripper and the model's crops, that setup or None): the setup is
    ``cfg.setup`` or else the model's own. The images and the gripper are the setup's; the crops
    stay the model's own (what its network was trained on), so another setup shows what the
    mismatch costs. With the model's own setup, what the config sets itself (a camera, sensor
    constants, labels) is kept; ``cfg.setup`` replaces them."""
    from dexgen.dataset.setups import (
        load_setup,
        setup_labels,
        setup_noise,
        setup_policy,
        setup_projection,
        setup_state,
    )

    own = model_setup(model_dir)
    setup = load_setup(cfg.setup) if cfg.setup else own
    if setup is None:
        return cfg, None
    given, default = cfg.setup is not None, type(cfg)()
    policy = setup_policy(cfg.policy, setup)
    policy = dataclasses.replace(policy, projection=setup_projection(
        policy.projection, own) if own is not None else cfg.policy.projection)
    state = setup_state(cfg.state, setup) if given or cfg.state == default.state else cfg.state
    noise = setup_noise(cfg.noise, setup) if given or \
        cfg.noise.sensor == default.noise.sensor else cfg.noise
    labels = cfg.labels if cfg.labels is not None and not given else setup_labels(
        cfg.labels or model_labels(model_dir), setup)
    return dataclasses.replace(cfg, state=state, noise=noise, policy=policy,
                               labels=labels), setup


def training_meshes(model_dir: str | Path) -> tuple[set[str], set[str]]:
    """Ids and mesh sha256s of the objects of the model's training dataset."""
    meta = _model_record(model_dir)
    if "training_meshes" in meta:
        rows = meta["training_meshes"]
    elif "dataset" in meta:
        rows = dataset_meshes(read_dataset(meta["dataset"]))
    else:
        raise ValueError(f"{model_dir}: the model does not record its training data")
    return {r["id"] for r in rows}, {r["sha256"] for r in rows if r["sha256"]}


def training_folders(model_dir: str | Path, depth: int = 0) -> list[tuple[str, list[MeshEntry]]]:
    """(mesh folder, its training entries) of the model's training dataset and, for a
    fine-tuned model, of its starting model's (recursively); folders gone are left out."""
    meta = _model_record(model_dir)
    out = []
    try:
        manifest = read_dataset(meta["dataset"])
        train = {o["id"] for o in manifest["objects"] if o.get("split") == "train"}
        entries = [e for e in read_meshes(manifest["meshes_dir"]) if e.id in train]
        out.append((manifest["meshes_dir"], entries))
    except (KeyError, ValueError, FileNotFoundError) as exc:
        log.warning("%s: the training meshes cannot be found for the geometric held-out "
                    "check (%s)", model_dir, exc)
    start = (meta.get("config") or {}).get("init_from")
    if start and depth < 8:
        out += training_folders(start, depth + 1)
    return out


def check_held_out(model_dir: str | Path, entries: list[MeshEntry],
                   meshes_dir: str | Path | None = None) -> list[dict]:
    """Raise :class:`HeldOutError` naming the meshes that the model was trained on (by id,
    sha256 or, with ``meshes_dir`` (the entries' folder), the same shape); returns the
    near-duplicates ``[{"mesh", "training_mesh", "distance"}]``."""
    ids, shas = training_meshes(model_dir)
    seen = sorted(e.id for e in entries if e.id in ids or e.sha256 in shas)
    near: list[dict] = []
    if meshes_dir is not None and not seen and entries:
        sig = folder_signatures(meshes_dir, entries)
        for folder, train in training_folders(model_dir):
            if not train:
                continue
            d = signature_distance(sig, folder_signatures(folder, train))
            j = d.argmin(axis=1)
            best = d[np.arange(len(entries)), j]
            for i in np.flatnonzero(best <= NEAR_DUPLICATE):
                row = {"mesh": entries[i].id, "training_mesh": train[j[i]].id,
                       "training_folder": str(folder), "distance": float(best[i])}
                (seen.append(f"{entries[i].id} (the shape of {train[j[i]].id})")
                 if best[i] <= SAME_SHAPE else near.append(row))
    if seen:
        more = f" (and {len(seen) - 10} more)" if len(seen) > 10 else ""
        raise HeldOutError(f"{len(seen)} of the {len(entries)} meshes are in the model's "
                           f"training data: {', '.join(seen[:10])}{more}")
    for r in near:
        log.warning("near-duplicate of a training mesh: %s ~ %s (shape distance %.4f)",
                    r["mesh"], r["training_mesh"], r["distance"])
    return near
