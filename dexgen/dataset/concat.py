"""One dataset from several made with the same settings on different objects (``dexgen concat``).

A dataset's rows refer to their object and rendered view by index (``obj_labels``,
``image_labels``), so the union renumbers them: the objects of the second source follow those of
the first, and so on. Each object keeps the split its source gave it (a validation object stays
one, so a model trained on the union is still validated on objects it never saw). The sources
must agree on every setting but the mesh folder and ``max_objects`` (the labels, the sensor, the
projection, the on-policy stage, the setup): rows made otherwise would mean different things.
``meshes_dir`` names one folder holding every object (e.g. ``dexgen meshes merge``), checked
against each source's own mesh folder by sha256 where that is still there. The union's recorded
config is the first source's with that folder and the object count: it describes the rows, while
``concatenated_from`` says how they were made (``dexgen generate`` on it would order the objects
by id instead).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from dexgen.common.files import output_dir, sha256_file
from dexgen.dataset.on_policy import PHYSICS_COUNTS
from dexgen.dataset.shards import (
    MANIFEST,
    VIEWS,
    ShardWriter,
    read_manifest,
    read_shard,
    read_views,
    verify_dataset,
    verify_shard,
    write_manifest,
    write_views,
)
from dexgen.meshes.intake import read_manifest as read_meshes

log = logging.getLogger(__name__)

#: Config keys that may differ between the sources of a union.
FREE_KEYS = ("meshes_dir", "max_objects")


def _renumbered(cols: dict, offsets: dict[str, int]) -> dict:
    """``cols`` (rows or view-table columns) with ``offsets`` added to the named index columns,
    each keeping its dtype."""
    return {k: (np.asarray(v).astype(np.int64) + offsets[k]).astype(np.asarray(v).dtype)
            if k in offsets else v for k, v in cols.items()}


def _settings(manifest: dict) -> dict:
    return {k: v for k, v in manifest["config"].items() if k not in FREE_KEYS}


def check_sources(src_dirs: list[Path]) -> list[dict]:
    """The sources' manifests once they can be joined (verified, same settings, same fields,
    same setup, object ids unique), else a ValueError naming the folder and what differs."""
    if len(src_dirs) < 2:
        raise ValueError("concat needs at least two dataset folders")
    manifests, ids = [], {}
    for src in src_dirs:
        m = read_manifest(src)
        if "scenes" in m:
            raise ValueError(f"{src}: a clutter dataset (heaps) cannot be concatenated")
        damaged = verify_dataset(src)
        if damaged:
            raise ValueError(f"{src}: damaged ({damaged[0]}); run `dexgen inspect {src}`")
        if manifests:
            first = manifests[0]
            a, b = _settings(first), _settings(m)
            diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            if diff:
                raise ValueError(f"{src}: made with other settings than {src_dirs[0]} "
                                 f"(config {', '.join(diff)}); only the mesh folder and "
                                 "max_objects may differ")
            if m["fields"] != first["fields"]:
                raise ValueError(f"{src}: other fields than {src_dirs[0]}")
            if m.get("setup") != first.get("setup"):
                raise ValueError(f"{src}: another gripper and camera setup than {src_dirs[0]}")
        for o in m["objects"]:
            if o["id"] in ids:
                raise ValueError(f"{src}: object {o['id']!r} is also in {ids[o['id']]}; "
                                 "a union needs different objects")
            ids[o["id"]] = src
        manifests.append(m)
    return manifests


def _check_meshes(meshes_dir: Path, src_dirs: list[Path], manifests: list[dict]) -> None:
    """Every object of the sources is in ``meshes_dir`` with the mesh its source was made of."""
    have = {e.id: e.sha256 for e in read_meshes(meshes_dir)}
    for src, m in zip(src_dirs, manifests):
        try:
            made = {e.id: e.sha256 for e in read_meshes(m["meshes_dir"])}
        except (FileNotFoundError, ValueError):
            made = {}
        for o in m["objects"]:
            if o["id"] not in have:
                raise ValueError(f"{meshes_dir}: has no mesh {o['id']!r} (an object of {src})")
            if o["id"] in made and made[o["id"]] != have[o["id"]]:
                raise ValueError(f"{meshes_dir}: mesh {o['id']!r} differs from the one {src} "
                                 f"was made of ({m['meshes_dir']})")


def concat_datasets(out_dir: str | Path, src_dirs: list[str | Path],
                    meshes_dir: str | Path) -> dict:
    """Write the union of the datasets ``src_dirs`` into ``out_dir`` (a new folder): shards of
    the first source's shard size, the view table and the manifest; returns the manifest."""
    srcs = [Path(s) for s in src_dirs]
    out = Path(out_dir)
    if any(s.resolve() == out.resolve() for s in srcs):
        raise ValueError(f"{out}: the output folder cannot be one of the inputs")
    if (out / MANIFEST).exists():
        raise ValueError(f"{out}: holds a dataset already; use a new folder")
    manifests = check_sources(srcs)
    _check_meshes(Path(meshes_dir), srcs, manifests)
    out = output_dir(out, "dataset folder")
    for stale in out.glob("shard_*.h5"):  # of an interrupted union: the manifest comes last
        stale.unlink()
    fields = list(manifests[0]["fields"])
    objects: list[dict] = []
    views: dict[str, list[np.ndarray]] = {}
    writer = ShardWriter(out, int(manifests[0]["config"]["shard_size"]),
                         lambda i: objects[i]["id"])
    image_offset = 0
    for src, m in zip(srcs, manifests):
        offsets = {"obj_labels": len(objects), "image_labels": image_offset}
        objects += [{**o, "index": o["index"] + len(objects)} for o in m["objects"]]
        table = {k: c for k, c in vars(read_views(src, images=True)).items() if c is not None}
        for k, col in _renumbered(table, offsets).items():
            views.setdefault(k, []).append(col)
        for shard in m["shards"]:
            rows = _renumbered(read_shard(verify_shard(src, shard)), offsets)
            writer.add({k: rows[k] for k in fields})
        image_offset += int(m["images"])
    shards = writer.close()
    write_views(out / VIEWS, views)
    first = manifests[0]
    config = {**first["config"], "meshes_dir": str(meshes_dir), "max_objects": len(objects)}
    total = sum(s["count"] for s in shards)
    positives = sum(m["positives"] for m in manifests)
    manifest = {k: v for k, v in first.items() if k not in ("shards", "objects", "split")}
    manifest.update({
        "config": config, "meshes_dir": str(meshes_dir), "datapoints": total,
        "positives": positives, "positive_rate": positives / total if total else float("nan"),
        "grasps": sum(m["grasps"] for m in manifests), "images": image_offset,
        "shards": shards, "views_sha256": sha256_file(out / VIEWS), "objects": objects,
        "split": {s: sorted(o["id"] for o in objects if o["split"] == s)
                  for s in ("train", "validation")},
        "stage_seconds": {k: sum(m["stage_seconds"].get(k, 0.0) for m in manifests)
                          for k in first["stage_seconds"]},
        "concatenated_from": [{"dir": str(s), "datapoints": m["datapoints"],
                               "objects": len(m["objects"]), "meshes_dir": m["meshes_dir"]}
                              for s, m in zip(srcs, manifests)]})
    if "physics" in first:
        manifest["physics"] = {k: sum(m["physics"][k] for m in manifests) for k in PHYSICS_COUNTS}
    write_manifest(out, manifest)
    log.info("%d datapoints of %d objects from %d datasets in %s", total, len(objects),
             len(srcs), out)
    return manifest

