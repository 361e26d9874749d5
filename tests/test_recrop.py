"""``dexgen recrop``: the same rows with their crops cut again from the views rendered again."""

import dataclasses
import json
import shutil

import numpy as np
import pytest

from dexgen.common.config import load_config
from dexgen.dataset.on_policy import IMAGE_SAMPLED, SOURCE_FIELD, OnPolicyConfig
from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
from dexgen.dataset.recrop import recrop_dataset
from dexgen.dataset.shards import read_manifest, read_shard, sha256_file, verify_dataset
from dexgen.meshes.procedural import generate_meshes
from dexgen.scene.noise import ImageNoiseConfig


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A dataset of a few objects with sensor-noised mesh-sampled crops and on-policy rows (of the
    first of 2 views a pose), in 30-row shards."""
    root = tmp_path_factory.mktemp("recrop")
    generate_meshes(root / "meshes", 4, seed=0)
    cfg = dataclasses.replace(load_config(DatasetConfig, "configs/smoke.yaml"),
                              meshes_dir=str(root / "meshes"), shard_size=30,
                              view_noise=ImageNoiseConfig(kind="sensor"),
                              on_policy=OnPolicyConfig(per_view=6, views_per_pose=1))
    generate_dataset(cfg, root / "data", workers=1)
    return root


def _rows(folder):
    parts = [read_shard(folder / s["file"]) for s in read_manifest(folder)["shards"]]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def test_the_same_projection_gives_back_the_stored_crops(source):
    recrop_dataset(source / "data", source / "same")
    a, b = _rows(source / "data"), _rows(source / "same")
    assert len(read_manifest(source / "data")["shards"]) > 1
    assert set(np.unique(a[SOURCE_FIELD])) == {0, IMAGE_SAMPLED}
    for k in a:
        if k != "depth_ims_tf_table":
            assert np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f"), k
    # Equal up to the float32 rounding of the stored grasp (a fraction of a pixel).
    n = len(a["hand_poses"])
    diff = np.abs(a["depth_ims_tf_table"] - b["depth_ims_tf_table"]).reshape(n, -1).max(1)
    for s in (0, IMAGE_SAMPLED):
        assert np.median(diff[a[SOURCE_FIELD] == s]) < 1e-4 and diff.max() < 2e-3


def test_other_crops_identical_across_worker_counts(source):
    m1 = recrop_dataset(source / "data", source / "w1", crop_size=64, out_size=16)
    m2 = recrop_dataset(source / "data", source / "w2", crop_size=64, out_size=16, workers=2)
    assert [s["sha256"] for s in m1["shards"]] == [s["sha256"] for s in m2["shards"]]
    assert verify_dataset(source / "w1") == []
    assert m1["fields"]["depth_ims_tf_table"]["shape"] == [16, 16, 1]
    assert (m1["config"]["projection"]["crop_size"], m1["config"]["projection"]["out_size"]) \
        == (64, 16)
    assert m1["recropped_from"]["projection"]["crop_size"] == 96
    crops = _rows(source / "w1")["depth_ims_tf_table"]
    assert crops.shape[1:] == (16, 16, 1) and np.all(crops > 0.3)
    assert sha256_file(source / "w1" / "views.h5") == sha256_file(source / "data" / "views.h5")


def test_refusals_name_what_is_wrong(source, tmp_path):
    with pytest.raises(ValueError, match="cannot be the source"):
        recrop_dataset(source / "data", source / "data")
    recrop_dataset(source / "data", tmp_path / "taken", out_size=16)
    with pytest.raises(ValueError, match="holds a dataset already"):
        recrop_dataset(source / "data", tmp_path / "taken", out_size=16)
    # The same meshes resting 1 cm higher: no view is drawn as it was.
    moved = tmp_path / "moved"
    shutil.copytree(source / "meshes", moved)
    index = json.loads((moved / "manifest.json").read_text())
    for entry in index["meshes"]:
        for pose in entry["stable_poses"]:
            pose[2][3] += 0.01
    (moved / "manifest.json").write_text(json.dumps(index))
    with pytest.raises(ValueError, match="view 0 drawn again is not the recorded one"):
        recrop_dataset(source / "data", tmp_path / "o", out_size=16, meshes_dir=moved)
    generate_meshes(tmp_path / "others", 2, seed=1)
    with pytest.raises(ValueError, match="holds no object 'proc-s0-00000-convex'"):
        recrop_dataset(source / "data", tmp_path / "p", out_size=16,
                       meshes_dir=tmp_path / "others")


def _edited_copy(source, folder, edit):
    """A copy of the source dataset whose manifest ``edit`` changed."""
    shutil.copytree(source / "data", folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    edit(manifest["config"])
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return folder


def test_a_dataset_another_version_made_is_refused(source, tmp_path):
    # Another sensor than the one the crops were cut through: the mesh-sampled crops differ.
    other = _edited_copy(source, tmp_path / "louder", lambda c: c["view_noise"]["sensor"].update(
        axial_a=3 * c["view_noise"]["sensor"]["axial_a"]))
    with pytest.raises(ValueError, match="mesh-sampled crop cut again differs from the stored"):
        recrop_dataset(other, tmp_path / "o", out_size=16)
    windowed = _edited_copy(source, tmp_path / "windowed",
                            lambda c: c["on_policy"].update(noise_window=True))
    with pytest.raises(ValueError, match="noised only within the 96 px crops' reach"):
        recrop_dataset(windowed, tmp_path / "w", crop_size=128)
    metric = _edited_copy(source, tmp_path / "metric",
                          lambda c: c["projection"].update(crop_window=0.12))
    with pytest.raises(ValueError, match="crops are metric"):
        recrop_dataset(metric, tmp_path / "m", crop_size=64)


def test_unturned_crops_are_the_turned_ones_before_the_turn(source):
    """``rotate=False`` cuts the crops as the image lies: turned by the row's axis angle about
    their centre, they show what the stored (turned) crops show, within their inner disc."""
    import cv2

    m = recrop_dataset(source / "data", source / "flat", rotate=False)
    assert m["config"]["projection"]["rotate"] is False and verify_dataset(source / "flat") == []
    a, b = _rows(source / "data"), _rows(source / "flat")
    S = a["depth_ims_tf_table"].shape[1]
    yy, xx = np.mgrid[0:S, 0:S] - (S - 1) / 2
    disc = np.hypot(xx, yy) < S / 4
    diffs, same = [], []
    for k in range(0, len(a["hand_poses"]), 7):
        angle = float(a["hand_poses"][k, 3])
        M = cv2.getRotationMatrix2D(((S - 1) / 2, (S - 1) / 2), np.degrees(angle), 1.0)
        turned = cv2.warpAffine(b["depth_ims_tf_table"][k, :, :, 0], M, (S, S),
                                flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        stored = a["depth_ims_tf_table"][k, :, :, 0]
        diffs.append(np.median(np.abs(turned - stored)[disc]))
        same.append(np.median(np.abs(b["depth_ims_tf_table"][k, :, :, 0] - stored)[disc]))
    assert np.median(diffs) < 1e-3
    assert np.median(same) > 3 * np.median(diffs)  # not turned: unlike the stored crops
