"""On-policy datapoints: the image sampler's grasps on the rendered view, labelled on the mesh."""

import dataclasses

import numpy as np
import pytest

from dexgen.common.config import ConfigError, from_dict, load_config
from dexgen.dataset.on_policy import IMAGE_SAMPLED, MESH_SAMPLED, SOURCE_FIELD, OnPolicyConfig
from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
from dexgen.dataset.shards import HAND_POSE, read_manifest, read_shard, sha256_file
from dexgen.dataset.unit import dataset_config
from dexgen.grasps.labels import LabelConfig, dataset_labels, grasp_outcomes, is_positive
from dexgen.grasps.objects import GraspObject
from dexgen.meshes.procedural import generate_meshes
from gqcnn.data import ShardDataset


@pytest.fixture(scope="module")
def on_policy(tmp_path_factory):
    root = tmp_path_factory.mktemp("on_policy")
    generate_meshes(root / "meshes", 3, seed=0)
    cfg = dataclasses.replace(load_config(DatasetConfig, "configs/smoke.yaml"),
                              meshes_dir=str(root / "meshes"), shard_size=200,
                              on_policy=OnPolicyConfig(per_view=6, views_per_pose=2,
                                                        noise_window=True))
    return root, cfg


def _digests(folder):
    return {p.name: sha256_file(p) for p in sorted(folder.glob("*.h5"))}


def test_on_policy_rows_are_identical_across_worker_counts(on_policy):
    root, cfg = on_policy
    m1 = generate_dataset(cfg, root / "w1", workers=1)
    m2 = generate_dataset(cfg, root / "w2", workers=2)
    assert _digests(root / "w1") == _digests(root / "w2")
    assert m1["datapoints"] == m2["datapoints"] and m1["positives"] == m2["positives"]
    assert m1["fields"][SOURCE_FIELD] == {"shape": [], "dtype": "uint8"}
    rows = [read_shard(root / "w1" / s["file"]) for s in m1["shards"]]
    data = {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
    source = data[SOURCE_FIELD]
    assert set(np.unique(source)) == {MESH_SAMPLED, IMAGE_SAMPLED}
    on = source == IMAGE_SAMPLED
    # At most per_view image-sampled rows per view, both outcomes among them.
    _, per_image = np.unique(data["image_labels"][on], return_counts=True)
    assert per_image.max() <= 6
    pos = is_positive(data["robust_ferrari_canny"][on], data["collision_free"][on] > 0,
                      cfg.labels.threshold)
    assert 0 < pos.sum() < pos.size
    # The planner's grasp depths lie below the visible surface, inside the sampler's range.
    assert np.all(data["hand_poses"][on, HAND_POSE["depth"]] > 0.5)
    assert np.all(data["depth_ims_tf_table"][on] > 0)  # crops from the inpainted image
    # Training reads the mixed dataset like any other.
    ds = ShardDataset(root / "w1", "train")
    assert len(ds) + len(ShardDataset(root / "w1", "validation")) == len(source)
    assert dataset_labels(read_manifest(root / "w1")).threshold == cfg.labels.threshold


def test_off_by_default_keeps_the_fields():
    cfg = DatasetConfig()
    assert cfg.on_policy.per_view == 0 and SOURCE_FIELD not in cfg.fields()
    assert OnPolicyConfig().noise.kind == "sensor"
    with pytest.raises(ValueError, match="per_view"):
        OnPolicyConfig(per_view=-1)


def test_noise_window_noises_only_around_the_object():
    """noise_window: the sensor model inside the object's window (its mask's box grown by a
    crop's half diagonal, so every candidate's crop lies in it), the clean render outside."""
    from box_scene import INTR, box_scene

    from dexgen.dataset.on_policy import noised_view, object_window
    from dexgen.grasps.project import ProjectionConfig, crop_margin_px

    scene = box_scene()
    depth, mask, proj = scene["depth"], scene["mask"], ProjectionConfig()
    cfg = OnPolicyConfig(per_view=10, noise_window=True)
    image = noised_view(depth, mask, INTR, np.random.default_rng(0), cfg, proj)
    r0, r1, c0, c1 = object_window(depth, mask, INTR, proj)
    rows, cols = np.nonzero(mask)
    m = crop_margin_px(proj)
    assert (r0, c0) <= (rows.min() - m, cols.min() - m) and r0 >= 0 and c0 >= 0
    assert r1 >= rows.max() + 1 + m and c1 >= cols.max() + 1 + m
    assert (r1 - r0) * (c1 - c0) < 0.5 * mask.size  # a fraction of the sensor model's work
    outside = np.ones(mask.shape, bool)
    outside[r0:r1, c0:c1] = False
    np.testing.assert_array_equal(image[outside], depth[outside])
    inside = image[r0:r1, c0:c1]
    assert np.mean(inside != depth[r0:r1, c0:c1]) > 0.5 and np.any(inside == 0)  # noise, holes
    whole = noised_view(depth, mask, INTR, np.random.default_rng(0),
                        dataclasses.replace(cfg, noise_window=False), proj)
    assert np.mean(whole[outside] != depth[outside]) > 0.5
    # no object in view: the whole image
    assert object_window(depth, np.zeros_like(mask), INTR, proj) is None


def test_retired_robust_samples_reads_only_at_its_old_default():
    # the image-sampled rows' robust samples are the labels' own (labels.robust.num_samples);
    # a manifest written before on_policy.robust_samples left records it at 0, which did nothing
    assert from_dict(OnPolicyConfig, {"robust_samples": 0}) == OnPolicyConfig()
    with pytest.raises(ConfigError, match="'on_policy.robust_samples' is no longer an option"):
        dataset_config({"config": {"on_policy": {"robust_samples": 100}}})


def test_outcomes_carry_the_full_robust_labels():
    import trimesh

    from dexgen.common.transforms import make_pose

    box = GraspObject(trimesh.creation.box((0.03, 0.08, 0.04)))
    X_WO = make_pose(np.eye(3), [0.0, 0.0, 0.02])
    x, z = np.array([1.0, 0, 0]), np.array([0, 0, -1.0])
    X_WG = make_pose(np.stack([x, np.cross(z, x), z], axis=1), [0, 0, 0.025])[None]
    out = grasp_outcomes(box, X_WO, 0.5, X_WG, np.random.default_rng(0), LabelConfig())
    assert out.robust.robust_epsilon_std.shape == (1,) and out.robust.force_closure[0]
    assert out.robust.epsilon[0] > 0


def test_training_on_one_grasp_source_and_fine_tuning(on_policy, smoke_dataset, tmp_path):
    """``grasp_source`` keeps one kind of rows (both splits); ``init_from`` starts from a
    model's weights and normalisation (with a zero learning rate they stay as they were), and
    the fine-tuned model records its starting model's meshes too."""
    import torch

    from gqcnn.model import GraspQualityModel
    from gqcnn.train import TrainConfig, train

    root, cfg = on_policy
    data = root / "ft"
    generate_dataset(cfg, data, workers=1)
    for split in ("train", "validation"):
        mixed = ShardDataset(data, split)
        parts = [ShardDataset(data, split, source=s) for s in (MESH_SAMPLED, IMAGE_SAMPLED)]
        assert all(len(p) > 0 for p in parts) and sum(map(len, parts)) == len(mixed)
    with pytest.raises(ValueError, match="grasp_source"):
        ShardDataset(smoke_dataset[0], "train", source=IMAGE_SAMPLED)
    tc = dataclasses.replace(load_config(TrainConfig, "configs/train_smoke.yaml"), epochs=1,
                             grasp_source=IMAGE_SAMPLED)
    train(tc, data, tmp_path / "a")
    start = GraspQualityModel.load(tmp_path / "a")
    frozen = dataclasses.replace(tc, base_lr=0.0, init_from=str(tmp_path / "a"))
    train(frozen, data, tmp_path / "b")
    tuned = GraspQualityModel.load(tmp_path / "b")
    assert tuned.norm == start.norm
    for (k, v), w in zip(start.model.state_dict().items(), tuned.model.state_dict().values()):
        assert torch.equal(v, w), k
    with pytest.raises(ValueError, match="variant|network"):
        train(dataclasses.replace(frozen, variant="gqcnn"), data, tmp_path / "c")


def test_within_image_metrics_against_a_hand_computed_case():
    from gqcnn.analysis import within_image_metrics

    views = np.array([4, 4, 7, 4, 7, 9, 7])
    sources = np.array([1, 1, 1, 1, 1, 1, 0])  # the last row, mesh-sampled, is left out
    y = np.array([1, 0, 1, 0, 0, 1, 1])
    p = np.array([0.9, 0.2, 0.1, 0.5, 0.8, 0.3, 0.99])
    w = within_image_metrics(p, y, views, sources)
    # view 4: the positive above both negatives (AUC 1, top-1 holds); view 7: below (AUC 0,
    # top-1 fails); view 9: one outcome only (no AUC, top-1 holds).
    assert w["views"] == 3 and w["rows"] == 6 and w["images_with_both_outcomes"] == 2
    assert w["mean_image_auc"] == pytest.approx(0.5)
    assert w["top1_success"] == pytest.approx(2 / 3)
    assert within_image_metrics(p, y, views, np.zeros(7)) is None


def test_split_views_line_up_with_the_split_rows(on_policy):
    from gqcnn.analysis import split_views

    root, cfg = on_policy
    generate_dataset(cfg, root / "w1", workers=1)  # made by the first test, or now
    ds = ShardDataset(root / "w1", "validation", max_shards=1)
    views, sources, objects = split_views(ds)
    assert len(views) == len(sources) == len(objects) == len(ds)
    val_objects = {o["index"] for o in read_manifest(root / "w1")["objects"]
                   if o["split"] == "validation"}
    assert set(np.unique(objects)) <= val_objects
    assert set(np.unique(sources)) == {MESH_SAMPLED, IMAGE_SAMPLED}
    quality = np.concatenate([b.quality for b in ds.batches(5)])
    _, per_view = np.unique(views[sources == IMAGE_SAMPLED], return_counts=True)
    assert per_view.max() <= 6
    rows = [read_shard(f) for f in ds.files]
    want = np.concatenate([r["robust_ferrari_canny"][k] for r, k in zip(rows, ds.rows)])
    assert np.array_equal(quality, want)  # the rows the views were read for, in that order


def test_paired_image_auc_against_a_hand_computed_case():
    from gqcnn.ranking import paired_image_auc

    success = [np.array([1, 0, 0], bool), np.array([1, 0], bool), np.array([1, 1], bool)]
    a = [np.array([0.9, 0.5, 0.1]), np.array([0.1, 0.9]), np.array([0.3, 0.2])]
    # b: image 0 ranks the positive between the negatives (AUC 0.5), image 1 above (AUC 1);
    # image 2 has one outcome only and counts in neither mean.
    b = [np.array([0.4, 0.5, 0.1]), np.array([0.8, 0.7]), np.array([0.0, 0.0])]
    r = paired_image_auc(success, a, b)
    assert r["images_with_both_outcomes"] == 2
    assert r["mean_image_auc_a"] == pytest.approx(0.5)  # (1 + 0) / 2
    assert r["mean_image_auc_b"] == pytest.approx(0.75)  # (0.5 + 1) / 2
    assert r["difference"] == pytest.approx(0.25)
    assert r["b_better_share"] == pytest.approx(0.5) and r["a_better_share"] == pytest.approx(0.5)
    lo, hi = r["difference_ci95"]
    assert -0.5 <= lo <= 0.25 <= hi <= 1.0  # the per-image differences are -0.5 and +1
    same = paired_image_auc(success, a, a)
    assert same["difference"] == 0.0 and same["difference_ci95"] == [0.0, 0.0]


def test_dataset_parts_number_the_sources_objects_in_order():
    from gqcnn.analysis import dataset_parts

    manifest = {"concatenated_from": [{"dir": "a", "objects": 3}, {"dir": "b", "objects": 2}]}
    assert dataset_parts(manifest) == [("a", 0, 3), ("b", 3, 5)]
    assert dataset_parts({"objects": []}) == []


def test_analyze_against_a_second_model_on_the_same_rows(on_policy, tmp_path):
    """``analyze(..., against=b)``: b's own within-image AUC on the same validation rows as its
    own analysis gives, a copy of a model differs from it by exactly 0, and a model cut for
    other crops is refused."""
    import json
    import shutil

    from gqcnn.analysis import analyze
    from gqcnn.train import TrainConfig, train

    root, cfg = on_policy
    generate_dataset(cfg, root / "w1", workers=1)
    tc = TrainConfig(variant="small", epochs=1, batch_size=32, max_train_samples_per_epoch=200,
                     precision="fp32", threads=1, baseline_rows=200)
    train(tc, root / "w1", tmp_path / "a")
    train(dataclasses.replace(tc, base_lr=0.03), root / "w1", tmp_path / "b")
    shutil.copytree(tmp_path / "a", tmp_path / "a_copy")
    own_b = analyze(tmp_path / "b", root / "w1", examples=2)["gqcnn"]
    s = analyze(tmp_path / "a", root / "w1", examples=2, against=tmp_path / "b")
    w = s["against"]["within_image"]
    assert s["against"]["trained_on_validation_objects"] == []  # b's training split is a's
    assert w["mean_image_auc_a"] == pytest.approx(s["gqcnn"]["within_image"]["mean_image_auc"])
    assert w["mean_image_auc_b"] == pytest.approx(own_b["within_image"]["mean_image_auc"])
    assert s["against"]["b"]["accuracy"] == pytest.approx(own_b["accuracy"])
    assert s["against"]["a"]["roc_auc"] == pytest.approx(s["gqcnn"]["roc_auc"])
    assert w["difference"] == pytest.approx(w["mean_image_auc_b"] - w["mean_image_auc_a"])
    assert json.loads((tmp_path / "a" / "analysis.json").read_text())["against"]["model"] == \
        str(tmp_path / "b")
    same = analyze(tmp_path / "a", root / "w1", examples=2, against=tmp_path / "a_copy")
    assert same["against"]["within_image"]["difference"] == 0.0
    meta = json.loads((tmp_path / "a_copy" / "model.json").read_text())
    meta["crops"]["crop_size"] += 32
    (tmp_path / "a_copy" / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="crops"):
        analyze(tmp_path / "a", root / "w1", examples=2, against=tmp_path / "a_copy")
