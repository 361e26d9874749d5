"""`dexgen concat`: the union of datasets made with the same settings on different objects."""

import dataclasses

import h5py
import numpy as np
import pytest

from dexgen.cli.main import main as dexgen_main
from dexgen.common.config import load_config
from dexgen.dataset.concat import concat_datasets
from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
from dexgen.dataset.shards import read_manifest, read_views, verify_dataset
from dexgen.meshes.merge import merge_meshes
from dexgen.meshes.procedural import generate_meshes
from gqcnn.data import ShardDataset


@pytest.fixture(scope="module")
def second(smoke_dataset, tmp_path_factory):
    """A second smoke dataset, on 3 other objects, and a mesh folder holding both sets."""
    root = tmp_path_factory.mktemp("concat")
    generate_meshes(root / "meshes", 3, seed=5)
    cfg = dataclasses.replace(load_config(DatasetConfig, "configs/smoke.yaml"),
                              meshes_dir=str(root / "meshes"), shard_size=30)
    generate_dataset(cfg, root / "data", workers=1)
    merge_meshes(root / "both", [smoke_dataset[1], root / "meshes"])
    return root / "data", root / "both"


def _rows(d):
    m = read_manifest(d)
    cols = {}
    for s in m["shards"]:
        with h5py.File(d / s["file"]) as f:
            for k in f:
                cols.setdefault(k, []).append(f[k][()])
    return m, {k: np.concatenate(v) for k, v in cols.items()}


def test_the_union_holds_every_row_once_renumbered_with_its_split(smoke_dataset, second,
                                                                  tmp_path):
    a, b = smoke_dataset[0], second[0]
    out = tmp_path / "ab"
    assert dexgen_main(["concat", str(out), str(a), str(b), "--meshes", str(second[1])]) == 0
    assert verify_dataset(out) == []
    (ma, ra), (mb, rb), (mu, ru) = _rows(a), _rows(b), _rows(out)
    na = len(ra["hand_poses"])
    assert mu["datapoints"] == na + len(rb["hand_poses"]) == len(ru["hand_poses"])
    for k in ra:  # the first source's rows unchanged, the second's after them, renumbered
        np.testing.assert_array_equal(ru[k][:na], ra[k])
        shift = {"obj_labels": len(ma["objects"]), "image_labels": ma["images"]}.get(k, 0)
        np.testing.assert_array_equal(ru[k][na:].astype(np.int64), rb[k].astype(np.int64) + shift)
    ids = [o["id"] for o in mu["objects"]]
    assert ids == [o["id"] for o in ma["objects"] + mb["objects"]]
    assert [o["index"] for o in mu["objects"]] == list(range(len(ids)))
    split = {o["id"]: o["split"] for o in ma["objects"] + mb["objects"]}
    assert {o["id"]: o["split"] for o in mu["objects"]} == split
    assert mu["images"] == ma["images"] + mb["images"]
    # the view table follows the rows: each row's view is of the row's object
    v = read_views(out)
    obj_of_view = dict(zip(v.image_labels.tolist(), v.obj_labels.tolist()))
    assert all(obj_of_view[int(i)] == int(o) for i, o in zip(ru["image_labels"], ru["obj_labels"]))
    # a model's validation split of the union is the sources' validation rows
    val = ShardDataset(out, "validation", require_collision_free=False)
    assert len(val) == sum(len(ShardDataset(d, "validation", require_collision_free=False))
                           for d in (a, b))


def test_a_union_is_refused_for_other_settings_shared_objects_or_missing_meshes(
        smoke_dataset, second, tmp_path):
    a, b = smoke_dataset[0], second[0]
    with pytest.raises(ValueError, match="also in"):
        concat_datasets(tmp_path / "aa", [a, a], second[1])
    with pytest.raises(ValueError, match="has no mesh"):
        concat_datasets(tmp_path / "ab", [a, b], smoke_dataset[1])
    other = tmp_path / "other"  # the second source with another label threshold recorded
    other.mkdir()
    for f in b.iterdir():
        (other / f.name).write_bytes(f.read_bytes())
    m = read_manifest(other)
    m["config"]["labels"]["threshold"] = 0.5
    from dexgen.dataset.shards import write_manifest

    write_manifest(other, m)
    with pytest.raises(ValueError, match="config labels"):
        concat_datasets(tmp_path / "ao", [a, other], second[1])
    assert not (tmp_path / "ao").exists()


def test_analyze_reports_each_source_dataset_of_a_union(smoke_dataset, second, tmp_path):
    """``gqcnn analyze`` on a union: the figures per source dataset (their rows partition the
    validation split, their accuracies average to the whole one's), for the model and, with
    ``against``, for the pair."""
    import shutil

    from gqcnn.analysis import analyze
    from gqcnn.train import TrainConfig, train

    out = tmp_path / "ab"
    concat_datasets(out, [smoke_dataset[0], second[0]], meshes_dir=second[1])
    train(TrainConfig(variant="small", epochs=1, batch_size=32, max_train_samples_per_epoch=200,
                      precision="fp32", threads=1, baseline_rows=200), out, tmp_path / "m")
    shutil.copytree(tmp_path / "m", tmp_path / "m_copy")
    s = analyze(tmp_path / "m", out, examples=2, against=tmp_path / "m_copy")
    parts = s["gqcnn"]["by_part"]
    assert list(parts) == [str(smoke_dataset[0]), str(second[0])]
    counts = [p["count"] for p in parts.values()]
    assert sum(counts) == s["gqcnn"]["count"]
    mean = sum(p["accuracy"] * c for p, c in zip(parts.values(), counts)) / sum(counts)
    assert mean == pytest.approx(s["gqcnn"]["accuracy"])
    pair = s["against"]["by_part"]
    assert list(pair) == list(parts)
    for name, p in pair.items():
        assert p["a"]["accuracy"] == p["b"]["accuracy"] == pytest.approx(parts[name]["accuracy"])
