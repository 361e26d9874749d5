"""Clutter datasets (``scene`` in the dataset config): heaps as work units, the same shards
whatever the worker count, the backend or a kill, every scene drawn from one split's objects,
rows labelled on the object their jaws close on, and the trial in the heap itself."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from extras import need

from dexgen.common.config import from_dict, to_dict
from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
from dexgen.dataset.shards import read_shard, read_views, sha256_file
from dexgen.meshes.procedural import generate_meshes

SCENE = {"scenes": 4, "views_per_scene": 2, "candidates": 30,
         "heap": {"kind": "packed", "objects": 3, "settle_time": 0.5}}


def _digests(folder):
    return {p.name: sha256_file(p) for p in sorted(folder.glob("*.h5"))}


@pytest.fixture(scope="module")
def scene_cfg(tmp_path_factory):
    need("mujoco", "physics")
    root = tmp_path_factory.mktemp("clutter")
    generate_meshes(root / "meshes", 10, seed=4, family="convex")
    cfg = from_dict(DatasetConfig, {"meshes_dir": str(root / "meshes"), "shard_size": 40,
                                    "labels": {"robust": {"num_samples": 5}},
                                    "scene": SCENE}, "test")
    return root, cfg


@pytest.fixture(scope="module")
def one_worker(scene_cfg):
    root, cfg = scene_cfg
    return generate_dataset(cfg, root / "w1"), root / "w1"


def test_a_clutter_dataset_is_the_same_with_two_workers(scene_cfg, one_worker):
    root, cfg = scene_cfg
    manifest, folder = one_worker
    assert manifest["datapoints"] > 0 and len(manifest["shards"]) >= 2
    generate_dataset(cfg, root / "w2", workers=2)
    assert _digests(root / "w2") == _digests(folder)


def test_every_scene_is_drawn_from_one_split(scene_cfg, one_worker):
    root, cfg = scene_cfg
    manifest, folder = one_worker
    split = {o["index"]: o["split"] for o in manifest["objects"]}
    ids = {o["id"]: o["split"] for o in manifest["objects"]}
    assert len(manifest["scenes"]) == 4
    rows = {k: np.concatenate([read_shard(folder / s["file"])[k] for s in manifest["shards"]])
            for k in ("obj_labels", "scene_labels", "scene_objects", "image_labels",
                      "grasp_source", "robust_ferrari_canny", "collision_free")}
    for scene in manifest["scenes"]:
        assert 1 <= len(scene["objects"]) <= 3
        assert {ids[i] for i in scene["objects"]} == {scene["split"]}
        mine = rows["scene_labels"] == scene["index"]
        assert mine.sum() == scene["datapoints"]
        assert {split[int(k)] for k in rows["obj_labels"][mine]} <= {scene["split"]}
        assert np.all(rows["scene_objects"][mine] == len(scene["objects"]))
        assert set(rows["image_labels"][mine] // 2) <= {scene["index"]}
    assert np.all(rows["grasp_source"] == 1)
    assert sum(o["datapoints"] for o in manifest["objects"]) == manifest["datapoints"]
    positive = (rows["robust_ferrari_canny"] > cfg.labels.threshold) & (rows["collision_free"] > 0)
    assert manifest["positives"] == int(positive.sum())
    views = read_views(folder)
    assert len(views.X_WC) == 8


def test_the_labels_are_the_heaps_own(scene_cfg, one_worker):
    """Each row's object and clearance as the heap labeller gives them, recomputed from the
    heap recorded in views.h5 and the row's grasp (float32 in the shard: a few may differ)."""
    import h5py

    from dexgen.grasps.heap_labels import HeapObjects
    from dexgen.image_sampler.candidates import grasp_pose
    from dexgen.meshes.intake import load_entry_mesh, read_manifest

    root, cfg = scene_cfg
    manifest, folder = one_worker
    entries = read_manifest(cfg.meshes_dir)
    with h5py.File(folder / "views.h5") as f:
        index, X_WO, X_WC = f["object_indices"][0], f["X_WO"][0], f["X_WC"][0]
    keep = index >= 0
    meshes = [load_entry_mesh(cfg.meshes_dir, entries[i]) for i in index[keep]]
    heap = HeapObjects(meshes, X_WO[keep], cfg.labels)
    s = read_shard(folder / manifest["shards"][0]["file"])
    first = s["image_labels"] == 0
    assert first.sum() > 5
    # hand_poses columns: row, col, depth, angle, ...
    X_WG = np.stack([X_WC @ grasp_pose(h[0], h[1], h[3], h[2], cfg.state.intrinsics)
                     for h in s["hand_poses"][first].astype(np.float64)])
    same_object = np.mean(index[keep][heap.judged(X_WG)] == s["obj_labels"][first])
    out = heap.outcomes(X_WG, 0.5, np.random.default_rng(0))
    same_clearance = np.mean(out.collision_free == s["collision_free"][first].astype(bool))
    assert same_object >= 0.95 and same_clearance >= 0.95, (same_object, same_clearance)


def test_physical_labels_in_the_heap(scene_cfg, tmp_path):
    from dexgen.physics.model import PhysicsConfig

    root, cfg = scene_cfg
    block = dataclasses.replace(cfg.scene, scenes=1, views_per_scene=1, candidates=12,
                                physics=PhysicsConfig())
    manifest = generate_dataset(dataclasses.replace(cfg, scene=block), tmp_path / "phys")
    s = read_shard(tmp_path / "phys" / manifest["shards"][0]["file"])
    assert set(np.unique(s["physics_success"])) <= {0, 1}
    assert manifest["physics"]["physics_executed"] == manifest["datapoints"] > 0
    assert manifest["physics"]["physics_held"] == int(s["physics_success"].sum())


def test_a_killed_clutter_run_resumes_and_ray_agrees(scene_cfg, one_worker, tmp_path):
    root, cfg = scene_cfg
    manifest, folder = one_worker
    out = tmp_path / "resumed"
    generate_dataset(cfg, out)
    # as a kill leaves it: the units of two scenes, one cut short, no manifest
    for p in list(out.glob("*.h5")) + [out / "manifest.json"]:
        p.unlink()
    units = out / ".units"
    units.mkdir()
    from dexgen.dataset.pipeline import SCENE_UNIT, _unit_path, save_unit
    from dexgen.dataset.scenes import generate_scene_unit, scene_splits

    (units / "config.json").write_text(json.dumps(to_dict(cfg)))
    split, val = scene_splits([o["id"] for o in manifest["objects"]], cfg.seed,
                              cfg.validation_fraction, 4)
    for i in (0, 2):
        save_unit(_unit_path(out, i, SCENE_UNIT),
                  generate_scene_unit(cfg.meshes_dir, i, bool(val[i]), split, cfg))
    with open(_unit_path(out, 2, SCENE_UNIT), "r+b") as fh:
        fh.truncate(64)
    generate_dataset(cfg, out)
    assert _digests(out) == _digests(folder)
    need("ray", "ray")
    generate_dataset(cfg, tmp_path / "ray", workers=2, backend="ray")
    assert _digests(tmp_path / "ray") == _digests(folder)


def test_a_scene_block_refuses_on_policy_rows():
    with pytest.raises(ValueError, match="on_policy.per_view"):
        from_dict(DatasetConfig, {"scene": {}, "on_policy": {"per_view": 10}}, "test")
    with pytest.raises(ValueError, match="scene.heap.*heap kind"):
        from_dict(DatasetConfig, {"scene": {"heap": {"kind": "tower"}}}, "test")


def test_training_reads_a_clutter_dataset(scene_cfg, one_worker):
    from gqcnn.data import ShardDataset

    manifest, folder = one_worker
    val = {o["index"] for o in manifest["objects"] if o["split"] == "validation"}
    train, valid = ShardDataset(folder, "train"), ShardDataset(folder, "validation")
    assert len(train) > 0
    rows = np.concatenate([read_shard(folder / s["file"])["obj_labels"]
                           for s in manifest["shards"]])
    free = np.concatenate([read_shard(folder / s["file"])["collision_free"]
                           for s in manifest["shards"]]) > 0
    assert len(valid) == int(np.sum(np.isin(rows, list(val)) & free))


def test_show_draws_a_clutter_dataset(one_worker, tmp_path):
    import matplotlib.image as mpimg

    from dexgen.cli.main import main

    _, folder = one_worker
    assert main(["show", str(folder), "--out", str(tmp_path / "rows.png"), "--count", "8"]) == 0
    assert mpimg.imread(tmp_path / "rows.png").shape[1] > 500


def test_volumes_and_volume_grasps(scene_cfg, tmp_path):
    """With a volume: each view fused alone into the workspace's TSDF (NaN unseen) in views.h5,
    free space positive and the objects' insides never so, grasps drawn on the scene's volume
    executed in the heap (rows of grasp_source 2, no crop, the jaws' closed opening), every row's
    pose in the world frame; the same files with two workers; the GQ-CNN's reader skips the
    volume rows."""
    import h5py

    from dexgen.common.transforms import invert, transform_points
    from dexgen.dataset.scene_config import VolumeDataConfig
    from dexgen.meshes.intake import load_entry_mesh, read_manifest
    from dexgen.physics.model import PhysicsConfig
    from dexgen.scene.tsdf import voxel_centres
    from gqcnn.data import ShardDataset

    root, cfg = scene_cfg
    block = dataclasses.replace(cfg.scene, scenes=2, views_per_scene=2, candidates=6,
                                physics=PhysicsConfig(),
                                volume=VolumeDataConfig(grasps=6))
    vcfg = dataclasses.replace(cfg, scene=block)
    manifest = generate_dataset(vcfg, tmp_path / "v1")
    generate_dataset(vcfg, tmp_path / "v2", workers=2)
    assert _digests(tmp_path / "v2") == _digests(tmp_path / "v1")
    rows = {k: np.concatenate([read_shard(tmp_path / "v1" / s["file"])[k]
                               for s in manifest["shards"]])
            for k in ("grasp_source", "depth_ims_tf_table", "grasp_pose_W", "physics_width",
                      "physics_success", "scene_labels")}
    vol = rows["grasp_source"] == 2
    assert 0 < vol.sum() <= 12 and (~vol).sum() > 0
    assert not rows["depth_ims_tf_table"][vol].any()
    q = rows["grasp_pose_W"][:, 3:]
    assert np.allclose(np.linalg.norm(q, axis=1), 1, atol=1e-5)
    assert np.all(np.abs(rows["grasp_pose_W"][:, :2]) < 0.15)
    w = rows["physics_width"]
    assert np.all((w > -0.002) & (w <= cfg.labels.gripper.max_width + 1e-6))
    with h5py.File(tmp_path / "v1" / "views.h5") as f:
        tsdf, X_WO, index = f["tsdf"][()], f["X_WO"][()], f["object_indices"][()]
    assert tsdf.shape == (4, 40, 40, 40) and tsdf.dtype == np.float16
    seen = ~np.isnan(tsdf)
    assert 0.5 < seen.mean() < 1 and np.nanmax(np.abs(tsdf)) <= 1
    entries = read_manifest(cfg.meshes_dir)
    p = voxel_centres(vol_cfg := block.volume.tsdf).reshape(-1, 3)
    for v in (0, 2):  # the first view of each scene
        k = index[v][index[v] >= 0]
        # the fixture's objects are convex: depth inside = the least distance to a face plane
        depth = np.full(len(p), -np.inf)
        for i, X in zip(k, X_WO[v][:len(k)]):
            mesh = load_entry_mesh(cfg.meshes_dir, entries[i])
            p_O = transform_points(invert(X), p)
            d = (np.einsum("fj,fj->f", mesh.face_normals, mesh.triangles[:, 0])[None]
                 - p_O @ mesh.face_normals.T).min(axis=1)
            depth = np.maximum(depth, d)
        deep = np.flatnonzero(depth > vol_cfg.voxel)  # a voxel or more inside an object
        top = max(float(transform_points(X, load_entry_mesh(cfg.meshes_dir, entries[i]).vertices
                                         )[:, 2].max()) for i, X in zip(k, X_WO[v]))
        t = tsdf[v].reshape(-1).astype(np.float32)
        assert len(deep) > 10
        assert not np.any(t[deep] > 0)
        high = p[:, 2] > top + 2 * vol_cfg.truncation
        assert np.all(t[high & ~np.isnan(t)] == 1)
    train = ShardDataset(tmp_path / "v1", "train")
    valid = ShardDataset(tmp_path / "v1", "validation")
    assert len(train) + len(valid) <= (~vol).sum()
    with pytest.raises(ValueError, match="need scene.physics"):
        from_dict(DatasetConfig, {"scene": {"volume": {"grasps": 4}}}, "test")
