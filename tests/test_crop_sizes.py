"""Crops of another size: a dataset cut at 48 px and resized to 16 px trains a network for 16 x 16
inputs, the model records its crops, and the planner cuts exactly those."""

import dataclasses
import json

import numpy as np
import pytest
from box_scene import INTR, box_scene

from dexgen.common.config import load_config
from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
from dexgen.dataset.recrop import recrop_dataset
from dexgen.grasps.project import ImageGrasps, ProjectionConfig, grasp_crops
from gqcnn.model import GraspQualityModel, build_model
from gqcnn.policy import CEMPolicy
from gqcnn.train import TrainConfig, train

PROJECTION = ProjectionConfig(crop_size=48, out_size=16)


@pytest.fixture(scope="module")
def small_crops(smoke_dataset, tmp_path_factory):
    """(dataset, model) of 2 smoke objects with 48 -> 16 px crops."""
    root = tmp_path_factory.mktemp("crop16")
    cfg = dataclasses.replace(load_config(DatasetConfig, "configs/smoke.yaml"),
                              meshes_dir=str(smoke_dataset[1]), max_objects=2,
                              projection=PROJECTION)
    generate_dataset(cfg, root / "data", workers=1)
    train(TrainConfig(variant="small", epochs=1, batch_size=32, precision="fp32", threads=1),
          root / "data", root / "model")
    return root / "data", root / "model"


def test_the_model_records_and_plans_with_its_crops(small_crops):
    data, model_dir = small_crops
    manifest = json.loads((data / "manifest.json").read_text())
    assert manifest["fields"]["depth_ims_tf_table"]["shape"] == [16, 16, 1]
    assert json.loads((model_dir / "model.json").read_text())["crops"] == {
        "crop_size": 48, "out_size": 16}
    model = GraspQualityModel.load(model_dir)
    assert (model.crop_size, model.im_size) == (48, 16)
    policy = CEMPolicy(model)  # the config's crops (96 -> 32) give way to the model's
    assert (policy.cfg.projection.crop_size, policy.cfg.projection.out_size) == (48, 16)
    scene = box_scene()
    result = policy.plan(scene["depth"], INTR, 0, scene["mask"])
    assert result.found and result.crop.shape == (16, 16, 1)
    ig = ImageGrasps(np.arange(1), np.array([result.row]), np.array([result.col]),
                     np.array([result.angle]), np.array([result.depth]),
                     np.array([result.width_px]))
    np.testing.assert_array_equal(result.crop, grasp_crops(scene["depth"], ig, PROJECTION)[0])


def test_crops_of_another_size_are_refused(small_crops, smoke_model):
    data, model_dir = small_crops
    model = GraspQualityModel.load(model_dir)
    with pytest.raises(ValueError, match="takes 16 x 16 crops, got 32 x 32"):
        model.predict(np.zeros((2, 32, 32, 1), np.float32), np.full(2, 0.6, np.float32))
    with pytest.raises(ValueError, match="its network takes 32 px crops, the dataset's are 16"):
        train(TrainConfig(variant="small", epochs=1, init_from=str(smoke_model),
                          precision="fp32"), data, data.parent / "tuned")
    with pytest.raises(ValueError, match="multiple of 4 px, got 30"):
        build_model("small", 30)
    recrop_dataset(data, data.parent / "c20", out_size=20)
    with pytest.raises(ValueError, match="crops of 20 px; the logistic baseline needs a side "
                                         "that is a multiple of 8"):
        train(TrainConfig(variant="small", epochs=1), data.parent / "c20", data.parent / "m20")
    meta = json.loads((model_dir / "model.json").read_text())
    meta["crops"] = {"crop_size": 48}
    (model_dir.parent / "bad").mkdir()
    (model_dir.parent / "bad" / "model.pt").write_bytes((model_dir / "model.pt").read_bytes())
    (model_dir.parent / "bad" / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="'crops' must hold integers crop_size and out_size"):
        GraspQualityModel.load(model_dir.parent / "bad")


def test_a_model_saved_before_crops_were_recorded_reads_as_dex_nets(smoke_model, tmp_path):
    old = tmp_path / "old"
    old.mkdir()
    (old / "model.pt").write_bytes((smoke_model / "model.pt").read_bytes())
    meta = json.loads((smoke_model / "model.json").read_text())
    assert meta.pop("crops") == {"crop_size": 96, "out_size": 32}
    (old / "model.json").write_text(json.dumps(meta))
    model = GraspQualityModel.load(old)
    assert (model.crop_size, model.im_size) == (96, 32)
    meta["crops"] = {"crop_size": 96, "out_size": 30}
    (old / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="model.json: a 'small' network needs crops whose side "
                                         "is a multiple of 4 px, got 30"):
        GraspQualityModel.load(old)
