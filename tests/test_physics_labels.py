"""Physical labels: the image-sampled rows executed in MuJoCo, stored in the shards, trained on."""

import dataclasses

import numpy as np
import pytest
from extras import need

from dexgen.common.config import ConfigError, load_config
from dexgen.common.transforms import invert, make_pose
from dexgen.dataset.on_policy import (
    IMAGE_SAMPLED,
    NOT_EXECUTED,
    PHYSICS_FIELDS,
    PHYSICS_FRACTION,
    SOURCE_FIELD,
    OnPolicyConfig,
    physical_labels,
)
from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
from dexgen.dataset.shards import read_shard, sha256_file
from dexgen.meshes.procedural import generate_meshes
from dexgen.physics.trials import PhysicsConfig, PhysicsScene
from gqcnn.data import ShardDataset
from gqcnn.train import TrainConfig, train

need("mujoco", "physics")


@pytest.fixture(scope="module")
def physical(tmp_path_factory):
    root = tmp_path_factory.mktemp("physics_labels")
    generate_meshes(root / "meshes", 2, seed=3, family="convex")  # hulls: no CoACD here
    cfg = dataclasses.replace(
        load_config(DatasetConfig, "configs/smoke.yaml"), meshes_dir=str(root / "meshes"),
        shard_size=40, on_policy=OnPolicyConfig(per_view=12, views_per_pose=1, noise_window=True,
                                                physics=PhysicsConfig(protocol="fast")))
    manifest = generate_dataset(cfg, root / "w1", workers=1)
    return root, cfg, manifest


def _rows(folder, manifest):
    parts = [read_shard(folder / s["file"]) for s in manifest["shards"]]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def test_physical_labels_in_the_shards_and_the_same_across_workers(physical):
    root, cfg, m1 = physical
    m2 = generate_dataset(cfg, root / "w2", workers=2)
    assert [sha256_file(root / "w1" / s["file"]) for s in m1["shards"]] == \
        [sha256_file(root / "w2" / s["file"]) for s in m2["shards"]]
    for name, (shape, dtype) in PHYSICS_FIELDS.items():
        assert m1["fields"][name] == {"shape": list(shape), "dtype": dtype}
    d = _rows(root / "w1", m1)
    on = d[SOURCE_FIELD] == IMAGE_SAMPLED
    # mesh-sampled rows are not executed; image-sampled ones are, unless their pose tipped
    assert np.all(d["physics_success"][~on] == NOT_EXECUTED)
    assert np.all(np.isnan(d["physics_settle_deg"][~on]))
    ps, settle = d["physics_success"][on], d["physics_settle_deg"][on]
    assert np.all(np.isfinite(settle))
    run = settle <= cfg.on_policy.physics.unstable_deg
    assert np.all(np.isin(ps[run], (0, 1))) and np.all(ps[~run] == NOT_EXECUTED)
    assert 0 < ps[run].sum() < run.sum()  # both outcomes among the executed rows
    assert m1["physics"] == {"physics_executed": int(run.sum()),
                             "physics_held": int((ps == 1).sum())}
    assert sum(o["physics_executed"] for o in m1["objects"]) == run.sum()
    # one settling rotation per rendered view (one state)
    for image in np.unique(d["image_labels"][on]):
        assert len(np.unique(settle[d["image_labels"][on] == image])) == 1


def test_physical_labels_are_the_trials_of_the_grasps():
    """:func:`physical_labels` returns each grasp's strict trial outcome; a tipping pose runs
    none."""
    import trimesh

    def down_grasp(center, axis):  # X_OG closing along axis, approaching from above
        x = np.asarray(axis, float) / np.linalg.norm(axis)
        z = np.array([0.0, 0.0, -1.0])
        return make_pose(np.stack([x, np.cross(z, x), z], axis=1), np.asarray(center, float))

    box = trimesh.creation.box(extents=[0.06, 0.03, 0.04])
    scene = PhysicsScene(box, cfg=PhysicsConfig(protocol="fast"))
    X_WO = make_pose(np.eye(3), [0.0, 0.0, 0.02])
    X_OG_good = down_grasp([0, 0, 0], [0, 1, 0])  # through the 3 cm faces' centres
    X_OG_bad = down_grasp([0, 0, 0], [1, 0, 0])  # the 6 cm side: wider than the opening
    X_WG = np.stack([X_WO @ X_OG_good, X_WO @ X_OG_bad])
    out = physical_labels(scene, X_WO, X_WG, 0.5)
    assert out["physics_success"].tolist() == [1, 0]
    assert out["physics_success"].tolist() == [
        int(scene.trial(X_WO, invert(X_WO) @ X, 0.5).strict) for X in X_WG]
    tipping = make_pose(trimesh.transformations.rotation_matrix(0.5, [1, 0, 0])[:3, :3],
                        [0.0, 0.0, 0.04])  # on an edge: turns while settling
    out = physical_labels(scene, tipping, X_WG, 0.5)
    assert np.all(out["physics_success"] == NOT_EXECUTED)
    assert np.all(out["physics_settle_deg"] > scene.cfg.unstable_deg)


def test_training_on_physical_labels(physical, smoke_dataset, tmp_path):
    root, _, manifest = physical
    d = _rows(root / "w1", manifest)
    executed = d["physics_success"] != NOT_EXECUTED
    ds = {s: ShardDataset(root / "w1", s, label="physics") for s in ("train", "validation")}
    assert sum(len(x) for x in ds.values()) == executed.sum()
    labels = np.concatenate([b.labels for s in ds.values() for b in s.batches(1000)])
    assert labels.sum() == (d["physics_success"] == 1).sum()
    with pytest.raises(ValueError, match="physics_success"):
        ShardDataset(smoke_dataset[0], "train", label="physics")
    tc = dataclasses.replace(load_config(TrainConfig, "configs/train_smoke.yaml"), epochs=1,
                             grasp_source=IMAGE_SAMPLED, label="physics")
    result = train(tc, root / "w1", tmp_path / "m")
    assert result.train_rows == len(ds["train"])
    with pytest.raises(ValueError, match="per_view"):
        OnPolicyConfig(physics=PhysicsConfig())
    with pytest.raises(ValueError, match="label must be"):
        TrainConfig(label="mujoco")
    with pytest.raises(ValueError, match="physics_held_fraction"):  # one draw: no soft labels
        ShardDataset(root / "w1", "train", label="physics", soft_physics=True)
    bad = tmp_path / "bad.yaml"
    bad.write_text("label: physic\n")
    with pytest.raises(ConfigError, match="bad.yaml"):
        load_config(TrainConfig, bad)


def test_redrawn_frictions_give_soft_physical_labels(physical, tmp_path):
    """physics_draws 3: the same rows and first outcomes as one draw, plus the share held over
    the view's friction and two redrawn ones; a fine-tuning trains on that share."""
    root, cfg, m1 = physical
    on_policy = dataclasses.replace(cfg.on_policy, physics_draws=3)
    m3 = generate_dataset(dataclasses.replace(cfg, on_policy=on_policy), tmp_path / "d3",
                          workers=2)
    assert m3["fields"][PHYSICS_FRACTION] == {"shape": [], "dtype": "float32"}
    assert PHYSICS_FRACTION not in m1["fields"]
    d1, d3 = _rows(root / "w1", m1), _rows(tmp_path / "d3", m3)
    for name in d1:  # every field of one draw, to the bit
        np.testing.assert_array_equal(d3[name], d1[name], err_msg=name)
    run = d3["physics_success"] != NOT_EXECUTED
    frac = d3[PHYSICS_FRACTION]
    assert np.all(np.isnan(frac[~run])) and np.all((frac[run] >= 0) & (frac[run] <= 1))
    # a share of 2 or 3 executions that includes the first
    assert np.all(np.isclose(frac[run] * 3, np.round(frac[run] * 3))
                  | np.isclose(frac[run] * 2, np.round(frac[run] * 2)))
    first = d3["physics_success"][run] == 1
    assert np.all(frac[run][first] > 0) and np.all(frac[run][~first] < 1)
    assert np.any((frac[run] > 0) & (frac[run] < 1))  # the friction changes some outcomes
    ds = ShardDataset(tmp_path / "d3", "train", label="physics", soft_physics=True)
    targets = np.concatenate([b.targets for b in ds.batches(1000)])
    assert len(targets) == len(ds) and set(np.unique(targets)) <= set(np.unique(frac[run]))
    tc = dataclasses.replace(load_config(TrainConfig, "configs/train_smoke.yaml"), epochs=1,
                             grasp_source=IMAGE_SAMPLED, label="physics", soft_labels=True)
    assert train(tc, tmp_path / "d3", tmp_path / "m").train_rows == len(ds)
    with pytest.raises(ValueError, match="needs on_policy.physics"):
        OnPolicyConfig(per_view=4, physics_draws=2)


def test_without_the_extra_generation_stops_before_writing(physical, monkeypatch, tmp_path):
    import sys

    _, cfg, _ = physical
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ImportError, match=r"pip install -e '\.\[physics\]'"):
        generate_dataset(cfg, tmp_path / "none", workers=1)
    assert not (tmp_path / "none").exists() or not any((tmp_path / "none").iterdir())
