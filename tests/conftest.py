"""Shared fixtures: a small procedural mesh set and a smoke dataset made from it."""

import dataclasses

import pytest

from dexgen.common.config import load_config
from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
from dexgen.meshes.procedural import generate_meshes


@pytest.fixture(scope="session")
def smoke_dataset(tmp_path_factory):
    """(dataset dir, mesh dir) of the smoke config on 8 procedural objects, 30-row shards."""
    root = tmp_path_factory.mktemp("smoke_dataset")
    generate_meshes(root / "meshes", 8, seed=0)
    cfg = dataclasses.replace(load_config(DatasetConfig, "configs/smoke.yaml"),
                              meshes_dir=str(root / "meshes"), shard_size=30)
    generate_dataset(cfg, root / "data", workers=1)
    return root / "data", root / "meshes"


@pytest.fixture(scope="session")
def smoke_model(smoke_dataset, tmp_path_factory):
    """A model trained briefly on the smoke dataset (with its baseline and its dexnet2 setup), as
    `gqcnn train` saves it; tests only read it."""
    from gqcnn.train import TrainConfig, train

    out = tmp_path_factory.mktemp("smoke_model") / "model"
    train(TrainConfig(variant="small", epochs=1, batch_size=32, max_train_samples_per_epoch=300,
                      precision="fp32", threads=1), smoke_dataset[0], out)
    return out


@pytest.fixture(scope="session")
def trained_model(smoke_dataset, tmp_path_factory):
    """A model trained long enough on the smoke dataset to rank grasps (6 epochs of 3,000 rows,
    about 10 s on one thread): it puts a box's grasp axis across the short side where the
    untrained network does not."""
    from gqcnn.train import TrainConfig, train

    out = tmp_path_factory.mktemp("trained_model") / "model"
    train(TrainConfig(variant="small", epochs=6, batch_size=32, max_train_samples_per_epoch=3000,
                      precision="fp32", threads=1), smoke_dataset[0], out)
    return out


@pytest.fixture(scope="session")
def angular_model(smoke_dataset, tmp_path_factory):
    """An angular GQ-CNN trained for an epoch on the smoke dataset's rows, their crops cut
    again as the image lies."""
    from dexgen.dataset.recrop import recrop_dataset
    from gqcnn.dense_train import AngularTrainConfig, train_angular

    root = tmp_path_factory.mktemp("angular")
    recrop_dataset(smoke_dataset[0], root / "data", rotate=False)
    cfg = AngularTrainConfig(bins=8, epochs=2, batch_size=32, threads=1)
    history = train_angular(cfg, root / "data", root / "model")
    return root, cfg, history


@pytest.fixture(scope="session")
def convex_meshes(tmp_path_factory):
    """(mesh dir, entries) of 6 convex procedural objects, for heaps."""
    from extras import need

    from dexgen.meshes.intake import read_manifest

    need("mujoco", "physics")
    root = tmp_path_factory.mktemp("heap") / "meshes"
    generate_meshes(root, 6, seed=3, family="convex")
    return root, read_manifest(root)
