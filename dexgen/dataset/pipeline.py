"""The dataset generation run: work units, seeds, resume, process-pool and Ray backends.

The table of contents of ``dexgen generate``:

1. read the mesh manifest; one work unit per object;
2. each unit (:func:`dexgen.dataset.unit.generate_unit`), from its own stream
   ``SeedSequence([seed, crc32(id), ...])``: sample grasps and robust labels once (object
   frame); per kept stable pose the table-parallel and collision filters; per view a state
   (friction, planar pose, camera), a rendered depth image, the visible grasps and their crops;
3. the driver writes each finished unit atomically to ``DIR/.units/`` (a killed run restarts from
   the units it has), so results never depend on the number of workers or the order they finish;
4. when every unit is done, the units are assembled in object order into fixed-size shards and a
   ``views.h5`` table of every rendered view, and ``manifest.json`` is written last.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
import zipfile
from concurrent.futures import as_completed
from pathlib import Path

import numpy as np

from dexgen.common.config import to_dict
from dexgen.common.files import atomic_path, output_dir, sha256_file, write_json
from dexgen.common.progress import progress_bar
from dexgen.common.workers import process_pool
from dexgen.dataset.on_policy import (
    NOT_EXECUTED,
    PHYSICS_COUNTS,
    PHYSICS_SUCCESS,
    physics_counts,
)
from dexgen.dataset.scenes import generate_scene_unit, scene_splits
from dexgen.dataset.shards import (
    FIELDS,
    MANIFEST,
    VIEWS,
    ShardWriter,
    base_manifest,
    read_manifest,
    verify_dataset,
    write_manifest,
    write_views,
)
from dexgen.dataset.unit import (
    STAGES,
    DatasetConfig,
    Unit,
    dataset_config,
    generate_unit,
    object_split,
    unit_seed,
)
from dexgen.grasps.labels import is_positive
from dexgen.meshes.intake import MeshEntry
from dexgen.meshes.intake import read_manifest as read_mesh_manifest

__all__ = ["STAGES", "DatasetConfig", "Unit", "dataset_config", "generate_dataset",
           "generate_unit", "unit_seed"]

log = logging.getLogger(__name__)
UNITS = ".units"
#: The name part of a clutter dataset's unit files (``00012-scene.npz``).
SCENE_UNIT = "scene"


def _unit_path(out: Path, index: int, object_id: str) -> Path:
    return out / UNITS / f"{index:05d}-{object_id}.npz"


def save_unit(path: Path, unit: Unit) -> float:
    """Write a unit atomically; returns the seconds it took."""
    t0 = time.perf_counter()
    flat = dict(unit.fields)
    flat.update({f"views__{k}": v for k, v in unit.views.items()})
    flat["timings"] = np.array([unit.timings[s] for s in STAGES])
    flat["grasps"] = np.array(unit.grasps)
    with atomic_path(path, ".npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **flat)
    return time.perf_counter() - t0


def load_unit(path: Path) -> Unit | None:
    """A finished unit, or None when the file is missing or unreadable (then it is redone)."""
    try:
        with np.load(path) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
        return None
    if not all(k in data for k in (*FIELDS, "timings", "grasps")):
        return None
    views = {k[len("views__"):]: data.pop(k) for k in list(data) if k.startswith("views__")}
    timings = dict(zip(STAGES, (float(t) for t in data.pop("timings"))))
    grasps = int(data.pop("grasps"))
    return Unit(data, views, timings, grasps)


def _run_units(todo: list[tuple[int, str, tuple]], job, cfg: DatasetConfig, out: Path,
               workers: int, backend: str, ray_address: str | None, what: str = "objects"
               ) -> None:
    """Generate the missing units (index, name, ``job``'s arguments before ``cfg``) with the
    chosen backend, writing each as it finishes."""
    bar = progress_bar(len(todo), what, "obj" if what == "objects" else "scene")
    done_points = 0
    t_start = time.perf_counter()

    def finish(index: int, name: str, unit: Unit) -> None:
        nonlocal done_points
        unit.timings["writing"] += save_unit(_unit_path(out, index, name), unit)
        done_points += len(unit)
        rate = done_points / max(time.perf_counter() - t_start, 1e-9)
        bar.set_postfix(datapoints=done_points, rate=f"{rate:.0f}/s")
        bar.update()

    if backend == "ray":
        import ray

        started = not ray.is_initialized()
        if started:
            ray.init(address=ray_address, num_cpus=None if ray_address else workers,
                     include_dashboard=False, log_to_driver=False)
        try:
            task = ray.remote(job)
            refs = {task.remote(*args, cfg): (i, name) for i, name, args in todo}
            pending = list(refs)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                finish(*refs[ready[0]], ray.get(ready[0]))
        finally:
            if started:
                ray.shutdown()
    elif workers <= 1:
        for i, name, args in todo:
            finish(i, name, job(*args, cfg))
    else:
        with process_pool(workers) as pool:
            futures = {pool.submit(job, *args, cfg): (i, name) for i, name, args in todo}
            for fut in as_completed(futures):
                finish(*futures[fut], fut.result())
    bar.close()


def _assemble(out: Path, entries: list[MeshEntry], cfg: DatasetConfig, cfg_dict: dict,
              setup: dict | None = None) -> dict:
    """Concatenate the units in object order into shards, views.h5 and the manifest."""
    t0 = time.perf_counter()
    for stale in out.glob("shard_*.h5"):
        stale.unlink()
    names = cfg.fields()
    writer = ShardWriter(out, cfg.shard_size, lambda i: entries[i].id)
    objects = []
    timings = dict.fromkeys(STAGES, 0.0)
    image_offset = 0
    view_rows: dict[str, list[np.ndarray]] = {}
    total_grasps = 0

    for index, entry in enumerate(entries):
        unit = load_unit(_unit_path(out, index, entry.id))
        if unit is None:
            raise RuntimeError(f"unit of {entry.id} is missing or unreadable after generation")
        n = len(unit)
        fields = unit.fields
        fields["image_labels"] = (fields["image_labels"].astype(np.int64) + image_offset).astype(
            np.uint32)
        v = unit.views
        v_img = v["image_labels"].astype(np.int64) + image_offset
        image_offset += cfg.views_per_pose * min(len(entry.stable_poses), cfg.max_stable_poses)
        view_rows.setdefault("image_labels", []).append(v_img.astype(np.uint32))
        view_rows.setdefault("obj_labels", []).append(np.full(len(v_img), index, np.uint32))
        for key in v:
            if key != "image_labels":
                view_rows.setdefault(key, []).append(v[key])
        for k in names:
            if k not in fields:
                raise RuntimeError(f"unit of {entry.id} lacks the field {k}")
        writer.add({k: fields[k] for k in names})
        for s in STAGES:
            timings[s] += unit.timings.get(s, 0.0)
        total_grasps += unit.grasps
        pos = int(np.sum(is_positive(fields["robust_ferrari_canny"], fields["collision_free"],
                                     cfg.labels.threshold)))
        objects.append({"id": entry.id, "index": index, "datapoints": n, "positives": pos,
                        "grasps": unit.grasps, **physics_counts(fields)})
    return _finish_manifest(out, entries, cfg, cfg_dict, writer, view_rows, objects, timings,
                            t0, total_grasps, image_offset, setup)


def _finish_manifest(out: Path, entries: list[MeshEntry], cfg: DatasetConfig, cfg_dict: dict,
                     writer: ShardWriter, view_rows: dict, objects: list[dict], timings: dict,
                     t0: float, total_grasps: int, images: int, setup: dict | None,
                     extra: dict | None = None) -> dict:
    """Close the shards, write views.h5 and the manifest (objects with their split)."""
    names = cfg.fields()
    shards = writer.close()
    write_views(out / VIEWS, view_rows)
    views_sha = sha256_file(out / VIEWS)
    split = object_split([e.id for e in entries], cfg.seed, cfg.validation_fraction)
    val = set(split["validation"])
    for o in objects:
        o["split"] = "validation" if o["id"] in val else "train"
    total = sum(s["count"] for s in shards)
    positives = sum(o["positives"] for o in objects)
    timings["writing"] += time.perf_counter() - t0
    manifest = base_manifest(cfg_dict, cfg.seed)
    manifest["fields"]["depth_ims_tf_table"]["shape"] = [cfg.projection.out_size] * 2 + [1]
    for name, (shape, dtype) in names.items():  # the on-policy rows' fields
        manifest["fields"].setdefault(name, {"shape": list(shape), "dtype": dtype})
    if cfg.on_policy.physics or (cfg.scene is not None and cfg.scene.physics):
        manifest["physics"] = {k: sum(o[k] for o in objects) for k in PHYSICS_COUNTS}
    manifest.update({"meshes_dir": cfg.meshes_dir, "datapoints": total, "positives": positives,
                     "positive_rate": positives / total if total else float("nan"),
                     "grasps": total_grasps, "images": images, "shards": shards,
                     "views_file": VIEWS, "views_sha256": views_sha, "objects": objects,
                     "split": split,
                     "stage_seconds": timings})
    manifest.update(extra or {})
    if setup is not None:
        manifest["setup"] = setup
    write_manifest(out, manifest)
    return manifest


def _assemble_scenes(out: Path, entries: list[MeshEntry], cfg: DatasetConfig, cfg_dict: dict,
                     validation: np.ndarray, setup: dict | None = None) -> dict:
    """Concatenate the scene units in scene order into shards, views.h5 and the manifest
    (per object its rows over every scene; per scene its split, objects and rows)."""
    t0 = time.perf_counter()
    for stale in out.glob("shard_*.h5"):
        stale.unlink()
    names = cfg.fields()
    writer = ShardWriter(out, cfg.shard_size, lambda i: entries[i].id)
    timings = dict.fromkeys(STAGES, 0.0)
    view_rows: dict[str, list[np.ndarray]] = {}
    counts = {k: np.zeros(len(entries), np.int64) for k in ("datapoints", "positives",
                                                             *PHYSICS_COUNTS)}
    scenes = []
    for i in range(cfg.scene.scenes):
        unit = load_unit(_unit_path(out, i, SCENE_UNIT))
        if unit is None:
            raise RuntimeError(f"unit of scene {i} is missing or unreadable after generation")
        fields = unit.fields
        writer.add({k: fields[k] for k in names})
        for key, value in unit.views.items():
            view_rows.setdefault(key, []).append(value)
        for s in STAGES:
            timings[s] += unit.timings.get(s, 0.0)
        obj = fields["obj_labels"].astype(np.int64)
        pos = is_positive(fields["robust_ferrari_canny"], fields["collision_free"],
                          cfg.labels.threshold)
        np.add.at(counts["datapoints"], obj, 1)
        np.add.at(counts["positives"], obj, pos.astype(np.int64))
        if cfg.scene.physics:
            ps = fields[PHYSICS_SUCCESS]
            np.add.at(counts["physics_executed"], obj, (ps != NOT_EXECUTED).astype(np.int64))
            np.add.at(counts["physics_held"], obj, (ps == 1).astype(np.int64))
        placed = unit.views["object_indices"][0] if len(unit.views["object_indices"]) else []
        scenes.append({"index": i, "split": "validation" if validation[i] else "train",
                       "objects": [entries[k].id for k in placed if k >= 0],
                       "datapoints": len(unit), "positives": int(pos.sum())})
    physics = cfg.scene.physics is not None
    objects = [{"id": e.id, "index": k, "datapoints": int(counts["datapoints"][k]),
                "positives": int(counts["positives"][k]), "grasps": 0,
                **({c: int(counts[c][k]) for c in PHYSICS_COUNTS} if physics else {})}
               for k, e in enumerate(entries)]
    rows = sum(o["datapoints"] for o in objects)
    return _finish_manifest(out, entries, cfg, cfg_dict, writer, view_rows, objects, timings,
                            t0, rows, cfg.scene.scenes * cfg.scene.views_per_scene, setup,
                            {"scenes": scenes})


def _same_config(recorded: dict | None, cfg_dict: dict) -> bool:
    """Whether a recorded config is ``cfg_dict`` once read back with today's defaults (a field
    added since, at its default, changes nothing that was made)."""
    try:
        return to_dict(dataset_config({"config": recorded})) == cfg_dict
    except (ValueError, TypeError):
        return False


def generate_dataset(cfg: DatasetConfig, out_dir: str | Path, workers: int = 1,
                     backend: str = "process", ray_address: str | None = None,
                     setup: dict | None = None) -> dict:
    """Generate (or finish) a dataset in ``out_dir``; returns its manifest. ``setup`` (a
    :class:`dexgen.dataset.setups.SetupConfig` as JSON, already applied to ``cfg``) is recorded in
    it."""
    out = output_dir(out_dir, "dataset folder", create=False)
    cfg_dict = to_dict(cfg)
    if (out / MANIFEST).exists():
        manifest = read_manifest(out)
        if not _same_config(manifest.get("config"), cfg_dict):
            raise ValueError(f"{out}: holds a dataset made with another config; use a new folder")
        if not verify_dataset(out):
            log.info("%s is complete (%d datapoints)", out, manifest["datapoints"])
            return manifest
        raise ValueError(f"{out}: the dataset is complete but damaged: run `dexgen inspect`")
    if cfg.on_policy.physics:  # the extra before anything is written
        from dexgen.physics.trials import require_physics

        require_physics()
    # the meshes before anything is written: a bad mesh folder leaves no partial output
    entries = read_mesh_manifest(cfg.meshes_dir)[: cfg.max_objects]
    if not entries:
        raise ValueError(f"{cfg.meshes_dir}: no meshes")
    units = out / UNITS
    units.mkdir(parents=True, exist_ok=True)
    stamp = units / "config.json"
    if stamp.exists():
        if not _same_config(json.loads(stamp.read_text()), cfg_dict):
            raise ValueError(f"{out}: an unfinished run with another config is here; "
                             "use a new folder or delete it")
    else:
        write_json(stamp, cfg_dict)
    for tmp in units.glob(".*.tmp*"):
        tmp.unlink()
    if cfg.scene is not None:
        split, validation = scene_splits([e.id for e in entries], cfg.seed,
                                         cfg.validation_fraction, cfg.scene.scenes)
        units_all = [(i, SCENE_UNIT, (cfg.meshes_dir, i, bool(validation[i]), split))
                     for i in range(cfg.scene.scenes)]
        job, what = generate_scene_unit, "scenes"
    else:
        units_all = [(i, e.id, (cfg.meshes_dir, e, i)) for i, e in enumerate(entries)]
        job, what = generate_unit, "objects"
    todo = [u for u in units_all if load_unit(_unit_path(out, u[0], u[1])) is None]
    if len(todo) < len(units_all):
        log.info("resuming: %d of %d %s already done", len(units_all) - len(todo),
                 len(units_all), what)
    _run_units(todo, job, cfg, out, workers, backend, ray_address, what)
    if cfg.scene is not None:
        manifest = _assemble_scenes(out, entries, cfg, cfg_dict, validation, setup)
    else:
        manifest = _assemble(out, entries, cfg, cfg_dict, setup)
    shutil.rmtree(units)
    return manifest
