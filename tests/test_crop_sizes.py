"""Crops of another size: a dataset cut at 48 px and resized to 16 px trains a network for 16 x 16
inputs, the model records its crops, and the planner cuts exactly those."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from box_scene import INTR, box_scene

from dexgen.config import load_config
from dexgen.pipeline import DatasetConfig, generate_dataset
from dexgen.project import ImageGrasps, ProjectionConfig, grasp_crops
from dexgen.recrop import recrop_dataset
from gqcnn.model import (
    GraspQualityModel,
    Normalization,
    build_model,
    count_parameters,
    two_scale_channels,
)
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


def test_the_two_scale_network_sees_the_middle_and_the_whole_crop(tmp_path):
    im = torch.arange(64, dtype=torch.float32).reshape(1, 1, 8, 8)
    two = two_scale_channels(im)
    assert two.shape == (1, 2, 4, 4)
    np.testing.assert_array_equal(two[0, 0].numpy(), im[0, 0, 2:6, 2:6].numpy())
    assert two[0, 1, 0, 0] == (0 + 1 + 8 + 9) / 4 and two[0, 1, 3, 3] == (54 + 55 + 62 + 63) / 4
    with pytest.raises(ValueError, match="multiple of 8 px, got 36"):
        build_model("small_two_scale", 36)
    # Its layers are small's on half the side: a 64 px two-scale network has the parameters of
    # a 32 px small one but for conv1's second input channel (5 x 5 x 16 weights).
    n = count_parameters(build_model("small_two_scale", 64))
    assert n - count_parameters(build_model("small", 32)) == 5 * 5 * 16
    torch.manual_seed(0)
    saved = GraspQualityModel(build_model("small_two_scale", 64), "small_two_scale",
                              Normalization(0.6, 0.02, 0.6, 0.02), crop_size=128)
    saved.save(tmp_path / "m")
    loaded = GraspQualityModel.load(tmp_path / "m")
    assert (loaded.variant, loaded.crop_size, loaded.im_size) == ("small_two_scale", 128, 64)
    crops = np.random.default_rng(0).normal(0.6, 0.01, (3, 64, 64, 1)).astype(np.float32)
    depths = np.full(3, 0.6, np.float32)
    np.testing.assert_array_equal(loaded.predict(crops, depths), saved.predict(crops, depths))
    # The coarse channel reaches the outer ring: changing it changes the score.
    ringed = crops.copy()
    ringed[:, :8] += 0.05
    assert not np.allclose(loaded.predict(ringed, depths), loaded.predict(crops, depths))
