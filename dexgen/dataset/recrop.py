"""A dataset's crops cut again at another size, its labels kept (``dexgen recrop``).

Every row's grasp is stored in the image (``hand_poses``: centre pixel, axis angle, depth) and
every view can be rendered again from its own random stream, so a new crop of each row needs no
labelling, no sampling and no MuJoCo run: each view is rendered as the generator rendered it
(:func:`dexgen.dataset.unit.render_view`: the state redrawn from the view's stream and checked
against
the view table), the on-policy rows' image is noised and filled again from their stream
(:func:`dexgen.dataset.on_policy.sampler_view`), and each row is cut at its stored grasp with the
new
``projection`` (:func:`dexgen.grasps.project.grasp_crops`). Only ``depth_ims_tf_table`` changes;
every
other field, the view table, the split and the shard files' boundaries stay.

The rows are the source's: its grasps were chosen with its own crop margin, so a smaller crop
keeps them all, while ``dexgen generate`` with the new projection would also keep grasps nearer
the image border. A crop cut again at the source's own projection equals the stored one up to
the float32 rounding of the stored grasp (tests/test_recrop.py); the first row of each view and
grasp source is so cut and compared before its view's new crops, so a dataset that another
version made (another render, noise or filling) is refused rather than cut from other images.
A larger crop is refused where the on-policy noise covered only the old crops' reach
(``on_policy.noise_window``), and ``crop_size`` of metric crops (``crop_window``) means nothing.
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
from pathlib import Path

import numpy as np

from dexgen.common.files import atomic_path, output_dir, sha256_file
from dexgen.common.progress import progress_bar
from dexgen.common.workers import process_pool
from dexgen.dataset.on_policy import IMAGE_SAMPLED, SOURCE_FIELD, sampler_view
from dexgen.dataset.shards import (
    HAND_POSE,
    MANIFEST,
    VIEWS,
    read_manifest,
    read_shard,
    read_views,
    verify_dataset,
    verify_shard,
    write_manifest,
    write_shard,
)
from dexgen.grasps.project import ImageGrasps, ProjectionConfig, grasp_crops
from dexgen.meshes.intake import read_manifest as read_meshes

log = logging.getLogger(__name__)

#: The columns a unit needs of its rows.
ROW_KEYS = ("hand_poses", "obj_labels", "image_labels", SOURCE_FIELD)


def _image_grasps(hand_poses: np.ndarray) -> ImageGrasps:
    """The image grasps (n) of stored ``hand_poses`` rows (n, 7)."""
    hp = np.asarray(hand_poses, dtype=np.float64)
    return ImageGrasps(np.arange(len(hp)), *(hp[:, HAND_POSE[c]] for c in (
        "row", "col", "angle", "depth", "width_px")))


#: The largest mean difference (m) of a crop cut again at the source's projection from the stored
#: one: the float32 rounding of the stored grasp moves a few pixels by OpenCV's 1/32 px steps
#: (under 1e-6 m on average over a crop); a changed render, noise or filling moves every pixel.
SAME_CROP_TOL = 1e-5


def _check_crop(entry, image: int, what: str, cut: np.ndarray, stored: np.ndarray) -> None:
    diff = float(np.abs(cut - stored).mean())
    if diff > SAME_CROP_TOL:
        raise ValueError(f"object {entry.id}: view {image}'s {what} crop cut again differs from "
                         f"the stored one by {diff * 1e3:.3f} mm on average (the dataset was made "
                         "by another version: its render, noise or filling)")


def unit_crops(mesh_dir: str, entry, object_index: int, cfg, projection: ProjectionConfig,
               rows: dict[str, np.ndarray], views: dict[str, np.ndarray],
               checks: dict[int, np.ndarray]) -> np.ndarray:
    """The new crops (n, out, out, 1) float32 of one object's ``rows`` (its n rows' columns
    :data:`ROW_KEYS`) from its ``views`` (its rows of the view table), under the source's
    dataset config ``cfg``. ``checks`` maps a row (of ``rows``) to its stored crop: each is cut
    again at the source's projection first. A ValueError when a view drawn again is not the
    recorded one or a checked crop differs (:data:`SAME_CROP_TOL`)."""
    from dexgen.dataset.unit import on_policy_stream, render_view
    from dexgen.grasps.objects import GraspObject

    obj = GraspObject.load(mesh_dir, entry, verify=True)
    out = np.zeros((len(rows["hand_poses"]), projection.out_size, projection.out_size, 1),
                   dtype=np.float32)
    first = int(views["image_labels"].min()) if len(views["image_labels"]) else 0
    for i, image in enumerate(views["image_labels"]):
        k, v = divmod(int(image) - first, cfg.views_per_pose)
        state, depth, clean, mask = render_view(obj, entry, object_index, k, v, cfg)
        if k != int(views["pose_labels"][i]) or not (
                np.allclose(state.X_WO, views["X_WO"][i], atol=1e-9)
                and np.allclose(state.X_WC, views["X_WC"][i], atol=1e-9)):
            raise ValueError(f"object {entry.id}: view {int(image)} drawn again is not the "
                             "recorded one (the dataset was made by another version or config)")
        at = rows["image_labels"] == image
        for sampled in (False, True):
            sel = np.flatnonzero(at & ((rows[SOURCE_FIELD] == IMAGE_SAMPLED) == sampled))
            if not len(sel):
                continue
            img = depth if not sampled else sampler_view(
                clean, mask, state.intrinsics, on_policy_stream(cfg, entry, k, v),
                cfg.on_policy, cfg.projection)[2]
            fx = state.intrinsics.fx
            for r in sel[np.isin(sel, list(checks))]:
                _check_crop(entry, int(image), "image-sampled" if sampled else "mesh-sampled",
                            grasp_crops(img, _image_grasps(rows["hand_poses"][[r]]),
                                        cfg.projection, fx)[0], checks[r])
            out[sel] = grasp_crops(img, _image_grasps(rows["hand_poses"][sel]), projection, fx)
    return out


def _run_unit(job: tuple) -> np.ndarray:
    return unit_crops(*job)


def _jobs(src: Path, manifest: dict, cfg, projection: ProjectionConfig, mesh_dir: str):
    """The units' arguments, in object order; one read of each shard's index columns and
    crops, keeping the stored crop of the first row of each view and grasp source (a unit
    checks those)."""
    keys = list(ROW_KEYS if SOURCE_FIELD in manifest["fields"] else ROW_KEYS[:-1])
    cols: dict[str, list] = {k: [] for k in ROW_KEYS}
    stored, start, last = {}, 0, np.full((1, 3), -1)  # (object, image, source) of the row before
    for shard in manifest["shards"]:
        part = read_shard(verify_shard(src, shard), keys + ["depth_ims_tf_table"])
        n = len(part["obj_labels"])
        part.setdefault(SOURCE_FIELD, np.zeros(n, np.uint8))  # older datasets: mesh rows only
        for k in ROW_KEYS:
            cols[k].append(part[k])
        key = np.stack([part[k].astype(np.int64) for k in ROW_KEYS[1:]], axis=1)
        first = np.flatnonzero(np.any(key != np.vstack([last, key[:-1]])[:n], axis=1))
        stored.update(zip((first + start).tolist(), part["depth_ims_tf_table"][first]))
        last = key[-1:] if n else last
        start += n
    rows = {k: np.concatenate(v) for k, v in cols.items()}
    obj = rows["obj_labels"].astype(np.int64)
    if np.any(np.diff(obj) < 0):
        raise ValueError(f"{src}: the rows are not in object order")
    table = vars(read_views(src))
    entries = {e.id: e for e in read_meshes(mesh_dir)}
    jobs = []
    for o in manifest["objects"]:
        entry = entries.get(o["id"])
        if entry is None:
            raise ValueError(f"{mesh_dir}: holds no object {o['id']!r} of {src}")
        lo, hi = (int(i) for i in np.searchsorted(obj, [o["index"], o["index"] + 1]))
        at = table["obj_labels"] == o["index"]
        checks = {r - lo: stored[r] for r in range(lo, hi) if r in stored}
        jobs.append((mesh_dir, entry, o["index"], cfg, projection,
                     {k: v[lo:hi] for k, v in rows.items()},
                     {k: table[k][at] for k in ("image_labels", "pose_labels", "X_WO", "X_WC")},
                     checks))
    return jobs


def recrop_dataset(src_dir: str | Path, out_dir: str | Path, crop_size: int | None = None,
                   out_size: int | None = None, meshes_dir: str | Path | None = None,
                   workers: int = 1, rotate: bool | None = None) -> dict:
    """Write ``src_dir``'s dataset into the new folder ``out_dir`` with its crops cut again
    (``crop_size`` image px resized to ``out_size``, turned to the grasp axis as ``rotate``
    says; None keeps the source's), reading the
    objects from ``meshes_dir`` (default: the source's); returns the new manifest."""
    from dexgen.dataset.unit import dataset_config

    src, out = Path(src_dir), Path(out_dir)
    if src.resolve() == out.resolve():
        raise ValueError(f"{out}: the output folder cannot be the source")
    if (out / MANIFEST).exists():
        raise ValueError(f"{out}: holds a dataset already; use a new folder")
    manifest = read_manifest(src)
    if "scenes" in manifest:
        raise ValueError(f"{src}: a clutter dataset (heaps) cannot be recropped; generate it "
                         "again with the new projection")
    problems = verify_dataset(src)
    if problems:
        raise ValueError(f"{src}: " + "; ".join(problems))
    cfg = dataset_config(manifest, str(src / MANIFEST))
    old = cfg.projection
    if crop_size is not None and old.crop_window is not None:
        raise ValueError(f"{src}: its crops are metric (projection.crop_window "
                         f"{old.crop_window} m): their window, not crop_size, sets what they cut")
    if crop_size is not None and crop_size > old.crop_size:
        if cfg.on_policy.per_view and cfg.on_policy.noise_window:
            raise ValueError(f"{src}: its on-policy rows were noised only within the "
                             f"{old.crop_size} px crops' reach (on_policy.noise_window); "
                             f"crops of {crop_size} px would show clean pixels")
        log.warning("crops of %d px from grasps kept within the %d px crops' image margin: "
                    "those near the border repeat the edge pixels", crop_size, old.crop_size)
    projection = dataclasses.replace(
        old, crop_size=old.crop_size if crop_size is None else crop_size,
        out_size=old.out_size if out_size is None else out_size,
        rotate=old.rotate if rotate is None else rotate)
    mesh_dir = str(meshes_dir or manifest["meshes_dir"])
    jobs = _jobs(src, manifest, cfg, projection, mesh_dir)
    out = output_dir(out, "dataset folder")
    for stale in out.glob("shard_*.h5"):  # of an interrupted run: the manifest comes last
        stale.unlink()
    pending = list(manifest["shards"])
    shards, parts, held = [], [], 0
    bar = progress_bar(total=len(jobs), desc="recrop", unit="object")
    pool = process_pool(workers) if workers > 1 else None
    try:
        for part in (pool.map(_run_unit, jobs) if pool else map(_run_unit, jobs)):
            parts.append(part)
            held += len(part)
            bar.update(1)
            while pending and held >= pending[0]["count"]:  # a shard's rows are all cut
                shard = pending.pop(0)
                crops = np.concatenate(parts)
                data = read_shard(verify_shard(src, shard))
                data["depth_ims_tf_table"] = crops[:shard["count"]]
                shards.append({**shard, "sha256": write_shard(out / shard["file"], data)})
                parts, held = [crops[shard["count"]:]], held - shard["count"]
    finally:
        bar.close()
        if pool:
            pool.shutdown(cancel_futures=True)
    if pending or held:
        raise ValueError(f"{src}: its shards' row counts are not its objects' rows")
    with atomic_path(out / VIEWS) as tmp:
        shutil.copyfile(src / VIEWS, tmp)
    config = {**manifest["config"], "projection": dataclasses.asdict(projection),
              "meshes_dir": mesh_dir}
    fields = {**manifest["fields"], "depth_ims_tf_table": {
        **manifest["fields"]["depth_ims_tf_table"], "shape": [projection.out_size] * 2 + [1]}}
    new = {**manifest, "config": config, "fields": fields, "shards": shards,
           "meshes_dir": mesh_dir, "views_sha256": sha256_file(out / VIEWS),
           "recropped_from": {"dir": str(src), "projection": dataclasses.asdict(old)}}
    write_manifest(out, new)
    log.info("%s: %d rows cut again at %d px -> %d px%s (the source's %d -> %d)", out,
             manifest["datapoints"], projection.crop_size, projection.out_size,
             "" if projection.rotate else ", not turned", old.crop_size, old.out_size)
    return new
