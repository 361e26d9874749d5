"""Policy evaluation: ground-truth success of known grasps, the held-out check, determinism
(the physical ruler: tests/test_evaluate_physics.py)."""

import dataclasses
import json

import pytest

from dexgen.dataset.shards import read_manifest
from dexgen.grasps.labels import dataset_labels
from gqcnn.baseline import BASELINE_FILE, LogisticBaseline
from gqcnn.evaluate import EvalConfig, evaluate
from gqcnn.held_out import HeldOutError, model_labels
from gqcnn.policy import PolicyConfig
from gqcnn.ranking import wilson_interval
from gqcnn.train import TrainConfig, train


def test_wilson_interval():
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-3) and hi == pytest.approx(0.5962, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0
    # the bounds bracket the rate in floating point too (k = 0 or n: a plot's error bars were
    # negative at 104 of these before, e.g. (0, 11) and (6, 6), and matplotlib refused them)
    for n in range(1, 300):
        for k in (0, n // 3, n):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0


@pytest.fixture(scope="module")
def tiny_model(smoke_dataset, tmp_path_factory):
    data, meshes = smoke_dataset
    out = tmp_path_factory.mktemp("model")
    train(TrainConfig(variant="small", epochs=1, batch_size=16, precision="fp32"), data, out)
    return out


def test_training_leaves_the_baseline_and_the_dataset_labels(tiny_model, smoke_dataset):
    data, _ = smoke_dataset
    assert (tiny_model / BASELINE_FILE).exists()
    base = LogisticBaseline.load(tiny_model)  # a model folder or the file itself
    assert base.theta.shape == (8 * 8 + 2,)
    labels = dataset_labels(read_manifest(data))
    assert model_labels(tiny_model) == labels
    assert labels.robust.num_samples == 10  # the smoke config's, not the default 25


def test_refuses_meshes_of_the_training_data(tiny_model, smoke_dataset, tmp_path):
    _, meshes = smoke_dataset
    with pytest.raises(HeldOutError, match="proc-s0-00000"):
        evaluate(tiny_model, meshes, tmp_path / "ev", EvalConfig(trials=1))


def test_refuses_a_training_mesh_renamed_turned_and_rescaled(tiny_model, smoke_dataset,
                                                             tmp_path):
    """A copy of a training mesh under a new name, turned and 3x larger, re-imported (new id,
    new sha256) is refused by its shape; a distinct object is not."""
    import trimesh

    from dexgen.meshes.intake import import_meshes, load_entry_mesh
    from dexgen.meshes.intake import read_manifest as read_meshes
    from dexgen.meshes.procedural import generate_object

    _, meshes = smoke_dataset
    train_ids = {o["id"] for o in read_manifest(smoke_dataset[0])["objects"]
                 if o["split"] == "train"}
    entry = next(e for e in read_meshes(meshes) if e.id in train_ids)
    copy = load_entry_mesh(meshes, entry)
    copy.apply_transform(trimesh.transformations.rotation_matrix(1.1, [0.3, 0.5, 0.8]))
    copy.apply_scale(3.0)
    src = tmp_path / "src"
    src.mkdir()
    copy.export(src / "innocent_name.obj")
    generate_object(12345, 1)[1].export(src / "other.obj")
    import_meshes(src, tmp_path / "copies")
    with pytest.raises(HeldOutError, match=f"innocent_name \\(the shape of {entry.id}\\)"):
        evaluate(tiny_model, tmp_path / "copies", tmp_path / "ev", EvalConfig(trials=1))


def test_same_seed_same_report_whatever_the_workers(tiny_model, tmp_path):
    from dexgen.meshes.procedural import generate_meshes

    generate_meshes(tmp_path / "heldout", 2, seed=9)
    cfg = dataclasses.replace(EvalConfig(trials=3, seed=3),
                              policy=PolicyConfig(num_gmm_samples=20, num_iters=1))
    a = evaluate(tiny_model, tmp_path / "heldout", tmp_path / "a", cfg)
    evaluate(tiny_model, tmp_path / "heldout", tmp_path / "b", cfg, workers=2)

    def strip(report_path):
        r = json.loads(report_path.read_text())
        for t in r["trials"]:
            for p in ("gqcnn", "logistic", "random", "oracle"):
                t[p].pop("seconds", None)
        for p in r["policies"].values():
            p.pop("seconds_median"), p.pop("seconds_p95")
        return r

    assert strip(tmp_path / "a" / "report.json") == strip(tmp_path / "b" / "report.json")
    assert a["trials_run"] == 3 and set(a["policies"]) == {"gqcnn", "logistic", "random",
                                                           "oracle"}
    assert (tmp_path / "a" / "report.md").read_text().startswith("# Policy evaluation")
    rank = a["ranking"]  # the ranking gauge of the sampler's candidates, per score
    assert rank["images"] == 3 and set(rank["scores"]) == {"gqcnn", "logistic"}
    assert 0 <= rank["oracle_top1_success"] <= 1
    assert "mean within-image AUC" in (tmp_path / "a" / "report.md").read_text()
    assert (tmp_path / "a" / "success.png").exists() and (tmp_path / "a" / "gallery.png").exists()
    # a ground truth of more robust samples: the same trials and candidates, other labels
    c = evaluate(tiny_model, tmp_path / "heldout", tmp_path / "c",
                 dataclasses.replace(cfg, robust_samples=60))
    assert c["robust_samples"] == 60 and a["robust_samples"] == 0
    assert c["ranking"]["candidates"] == rank["candidates"]


def test_trial_images_from_another_camera_are_resampled(tiny_model, tmp_path):
    """``camera``: the same states seen through D435-like intrinsics, resampled to the model's
    focal lengths before planning; the plans' images are the model camera's scale, and the
    trials' objects and frictions are those of the native run."""
    from dexgen.hardware.camera import Intrinsics
    from dexgen.meshes.procedural import generate_meshes

    generate_meshes(tmp_path / "heldout", 2, seed=9)
    cfg = dataclasses.replace(EvalConfig(trials=3, seed=3),
                              policy=PolicyConfig(num_gmm_samples=20, num_iters=1))
    d435 = Intrinsics(fx=446.8, fy=433.0, cx=423.5, cy=239.5, width=848, height=480)
    native = evaluate(tiny_model, tmp_path / "heldout", tmp_path / "a", cfg)
    other = evaluate(tiny_model, tmp_path / "heldout", tmp_path / "b",
                     dataclasses.replace(cfg, camera=d435))
    assert other["trial_camera"]["fx"] == 446.8 and native["trial_camera"] is None
    a, b = (json.loads((tmp_path / x / "report.json").read_text())["trials"] for x in "ab")
    assert [(t["object"], t["mu"]) for t in a] == [(t["object"], t["mu"]) for t in b]
    assert sum(t["candidates"] for t in b) > 0
