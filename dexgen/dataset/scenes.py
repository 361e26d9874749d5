"""Clutter datasets: work units of heaps instead of single objects (``scene`` in the config).

With a ``scene`` block, :func:`dexgen.dataset.pipeline.generate_dataset` makes ``scenes`` heaps
of the mesh folder (:func:`dexgen.scene.heap.sample_heap`), each a work unit from its own stream
(:func:`scene_seed`). The mesh folder's objects are split into train and validation as for
single objects (:func:`dexgen.dataset.pipeline.object_split`) and each scene is drawn from the
objects of one split (a seeded ``validation_fraction`` of the scenes), so no validation object
is ever seen in a training image.

Per view of a heap: a camera from the state sampler's distribution looking at the workspace
centre, a friction from its distribution, the heap rendered in one Embree scene
(:class:`dexgen.scene.heap.HeapRenderer`) and seen through ``noise`` (the sensor model by
default); the image sampler's ``candidates`` on the whole heap (its instance mask as the
segmask) become rows, each labelled on the object its jaws close on
(:class:`dexgen.grasps.heap_labels.HeapObjects`: robust epsilon in that object's frame, the
gripper's approach checked against every object of the heap and the table). With ``physics``
each row is also executed in the heap itself (:class:`dexgen.physics.heap.HeapTrialScene`:
approach, close, lift, shake; judged on the object the jaws close on, else the nearest) and its
strict outcome stored in ``physics_success``.

The rows carry the shards' usual fields (``obj_labels`` the mesh-folder index of the object
judged, ``image_labels`` the view, ``pose_labels`` 0) and the scene's: ``scene_labels`` (the
scene's index), ``scene_objects`` (objects in the heap) and ``grasp_source`` 1 (image-sampled).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from pathlib import Path

import numpy as np

from dexgen.common.transforms import pose_to_quaternion
from dexgen.dataset.on_policy import IMAGE_SAMPLED, PHYSICS_SUCCESS, SOURCE_FIELD, VOLUME_SAMPLED
from dexgen.dataset.scene_config import SCENE_FIELDS, SceneDatasetConfig
from dexgen.dataset.shards import datapoint_rows
from dexgen.dataset.unit import STAGES, Unit, object_split

__all__ = ["SCENE_FIELDS", "SceneDatasetConfig", "generate_scene_unit", "scene_seed",
           "scene_splits"]

def _trial_rows(rows: dict, trials, judged: np.ndarray, X_WG: np.ndarray, mu: float,
                widths: bool) -> None:
    """Execute grasps X_WG (n, 4, 4) in the heap, each on its judged object, into ``rows``:
    the strict outcome, a settle of 0 (the heap is settled already) and with ``widths`` the
    jaws' opening once closed."""
    results = [trials.trial_on(int(k), X, mu) for k, X in zip(judged, X_WG)]
    rows[PHYSICS_SUCCESS] = np.array([r.strict for r in results], np.uint8)
    rows["physics_settle_deg"] = np.zeros(len(results))
    if widths:
        rows["physics_width"] = np.array([r.closed_width for r in results], np.float32)


def scene_seed(seed: int, scene: int, *more: int) -> np.random.SeedSequence:
    """The random stream of scene ``scene`` (and its sub-streams)."""
    return np.random.SeedSequence([seed, 0x5CE7E, scene, *more])


def scene_splits(ids: list[str], seed: int, validation_fraction: float, scenes: int
                 ) -> tuple[dict[str, list[str]], np.ndarray]:
    """The object split of the mesh folder's ``ids`` and which of the ``scenes`` (scenes,) bool
    are validation scenes (drawn from the validation objects)."""
    split = object_split(ids, seed, validation_fraction)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5CE7E, 0x5B117]))
    validation = rng.random(scenes) < validation_fraction
    if not split["validation"]:
        validation[:] = False
    if not split["train"]:
        validation[:] = True
    return split, validation


@functools.lru_cache(maxsize=4)
def _entries(mesh_dir: str):
    from dexgen.meshes.intake import read_manifest

    return read_manifest(mesh_dir)


def generate_scene_unit(mesh_dir: str, scene: int, validation: bool, split: dict, cfg):
    """Every row of heap ``scene`` (a :class:`dexgen.dataset.unit.Unit`) of the dataset config
    ``cfg`` (its ``scene`` block set), drawn from the objects of its split (``split``: the
    object ids per split; ``validation`` which one)."""
    from dexgen.grasps.heap_labels import HeapObjects
    from dexgen.grasps.project import grasp_crops
    from dexgen.grasps.volume_sampling import sample_volume_grasps
    from dexgen.image_sampler.depth_image import check_depth_image, inpaint_depth
    from dexgen.image_sampler.sampling import sample_antipodal_filled
    from dexgen.meshes.intake import load_entry_mesh
    from dexgen.physics.heap import HeapTrialScene, heap_body
    from dexgen.physics.trials import CACHE
    from dexgen.scene.heap import HeapRenderer, sample_heap
    from dexgen.scene.state import camera_pose, sample_camera, sample_friction
    from dexgen.scene.tsdf import TSDFVolume

    sc, lc, st = cfg.scene, cfg.labels, cfg.state
    # the stages as for single objects: the heap is the state; the sampler and the trials
    # are the on-policy work, the analytic labels the labels'
    timings = dict.fromkeys(STAGES, 0.0)
    t0 = time.perf_counter()
    entries = _entries(mesh_dir)
    ids = set(split["validation" if validation else "train"])
    pool = [i for i, e in enumerate(entries) if e.id in ids]
    heap = sample_heap(np.random.default_rng(scene_seed(cfg.seed, scene, 0)), mesh_dir,
                       [entries[i] for i in pool], sc.heap)
    index = np.array([pool[i] for i in heap.object_indices], dtype=np.int64)
    meshes = [load_entry_mesh(mesh_dir, entries[i]) for i in index]
    objects = HeapObjects(meshes, heap.X_WO, lc)
    renderer = HeapRenderer(meshes, heap.X_WO)
    trials = None
    if sc.physics is not None and len(meshes):
        cache = Path(mesh_dir) / CACHE
        bodies = [heap_body(m, sc.physics, cache, entries[i].sha256)
                  for m, i in zip(meshes, index)]
        trials = HeapTrialScene(bodies, heap.X_WO, lc.gripper, sc.physics)
    timings["states"] += time.perf_counter() - t0
    sampler = dataclasses.replace(sc.sampler, num_samples=sc.candidates, gripper=lc.gripper)
    records: dict[str, list] = {}
    views: dict[str, list] = {k: [] for k in ("image_labels", "scene_labels", "X_WC", "mu",
                                              "camera_intrs", "objects")}
    volume = sc.volume
    if volume is not None:
        views["tsdf"] = []
        scene_volume = TSDFVolume.empty(volume.tsdf)
    for v in range(sc.views_per_scene if len(meshes) else 0):
        t0 = time.perf_counter()
        rng = np.random.default_rng(scene_seed(cfg.seed, scene, 1, v))
        mu = sample_friction(rng, st)
        X_WC = camera_pose(*sample_camera(rng, st))
        intr = st.intrinsics
        image = scene * sc.views_per_scene + v
        for key, value in (("image_labels", image), ("scene_labels", scene), ("X_WC", X_WC),
                           ("mu", mu), ("camera_intrs", [intr.fx, intr.fy, intr.cx, intr.cy]),
                           ("objects", len(meshes))):
            views[key].append(value)
        clean, instance = renderer.render(X_WC, intr)
        t1 = time.perf_counter()
        d, m = check_depth_image(sc.noise.apply(clean, intr, rng), intr, instance >= 0)
        if volume is not None:
            own = TSDFVolume.empty(volume.tsdf)
            own.integrate(d, intr, X_WC)
            scene_volume.integrate(d, intr, X_WC)
            views["tsdf"].append(np.where(own.weight > 0, own.tsdf, np.nan).astype(np.float16))
        filled = inpaint_depth(d, sampler.inpaint_scale)
        cands = sample_antipodal_filled(filled, intr, rng, m, sampler, cfg.projection,
                                        observed=d > 0)
        t2 = time.perf_counter()
        timings["rendering"] += t1 - t0
        timings["on_policy"] += t2 - t1
        n = len(cands)
        if not n:
            continue
        X_WG = X_WC[None] @ cands.poses(intr)
        truth = objects.outcomes(X_WG, mu, rng)
        judged = objects.judged(X_WG)
        ig = cands.image_grasps(intr, lc.gripper.max_width)
        rows = datapoint_rows(grasp_crops(filled, ig, cfg.projection, intr.fx), ig, intr, X_WC,
                              0, 0, image, robust_ferrari_canny=truth.robust_epsilon,
                              robust_ferrari_canny_std=truth.robust_epsilon_std,
                              ferrari_canny=truth.epsilon, force_closure=truth.force_closure,
                              collision_free=truth.collision_free)
        rows["obj_labels"] = index[judged]
        rows.update({SOURCE_FIELD: np.full(n, IMAGE_SAMPLED), "scene_labels": np.full(n, scene),
                     "scene_objects": np.full(n, len(meshes))})
        t3 = time.perf_counter()
        timings["grasps_labels"] += t3 - t2
        if volume is not None:
            rows["grasp_pose_W"] = np.stack([pose_to_quaternion(X) for X in X_WG])
        if trials is not None:
            _trial_rows(rows, trials, judged, X_WG, mu, volume is not None)
            timings["on_policy"] += time.perf_counter() - t3
        for key, value in rows.items():
            records.setdefault(key, []).append(value)
    if volume is not None and volume.grasps and trials is not None:
        t0 = time.perf_counter()
        rng = np.random.default_rng(scene_seed(cfg.seed, scene, 2))
        mu = sample_friction(rng, st)
        X_WG = sample_volume_grasps(scene_volume, volume.grasps, rng, volume.sampler,
                                    lc.gripper)
        n = len(X_WG)
        t1 = time.perf_counter()
        timings["on_policy"] += t1 - t0
        if n:
            truth = objects.outcomes(X_WG, mu, rng)
            judged = objects.judged(X_WG)
            rows = {"robust_ferrari_canny": truth.robust_epsilon,
                    "robust_ferrari_canny_std": truth.robust_epsilon_std,
                    "ferrari_canny": truth.epsilon, "force_closure": truth.force_closure,
                    "collision_free": truth.collision_free, "obj_labels": index[judged],
                    "pose_labels": np.zeros(n), "image_labels": np.full(n, scene *
                                                                        sc.views_per_scene),
                    SOURCE_FIELD: np.full(n, VOLUME_SAMPLED), "scene_labels": np.full(n, scene),
                    "scene_objects": np.full(n, len(meshes)),
                    "grasp_pose_W": np.stack([pose_to_quaternion(X) for X in X_WG])}
            t2 = time.perf_counter()
            timings["grasps_labels"] += t2 - t1
            _trial_rows(rows, trials, judged, X_WG, mu, True)
            timings["on_policy"] += time.perf_counter() - t2
            # no image: zeros in the image's fields (the crop, the image grasp, the camera)
            size = cfg.projection.out_size
            for name, (shape, dtype) in cfg.fields().items():
                if name not in rows:
                    shape = (size, size, 1) if name == "depth_ims_tf_table" else shape
                    rows[name] = np.zeros((n, *shape), dtype=dtype)
            for key, value in rows.items():
                records.setdefault(key, []).append(value)
    out = {}
    size = cfg.projection.out_size
    for name, (shape, dtype) in cfg.fields().items():
        shape = (size, size, 1) if name == "depth_ims_tf_table" else shape
        parts = records.get(name, [])
        out[name] = (np.concatenate(parts).astype(dtype) if parts
                     else np.zeros((0, *shape), dtype=dtype))
    view_arrays = {k: np.asarray(v) for k, v in views.items()}
    # the heap's objects and poses per view, padded to the heap size (-1, NaN)
    V, K = len(views["X_WC"]), sc.heap.objects
    view_arrays["object_indices"] = np.full((V, K), -1, dtype=np.int64)
    view_arrays["object_indices"][:, :len(index)] = index
    view_arrays["X_WO"] = np.full((V, K, 4, 4), np.nan)
    view_arrays["X_WO"][:, :len(index)] = heap.X_WO
    return Unit(out, view_arrays, timings, sum(len(r) for r in records.get("obj_labels", [])))
