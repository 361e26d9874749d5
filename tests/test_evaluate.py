"""Policy evaluation: ground-truth success of known grasps, the held-out check, determinism."""

import dataclasses
import json

import numpy as np
import pytest
import trimesh

from dexgen.transforms import make_pose
from gqcnn.baseline import fit_logistic
from gqcnn.data import ShardDataset
from gqcnn.evaluate import EvalConfig, GroundTruth, HeldOutError, evaluate, wilson_interval
from gqcnn.policy import PolicyConfig
from gqcnn.train import TrainConfig, train


def grasp_frame(center, axis, approach=(0.0, 0.0, -1.0)):
    x = np.asarray(axis, float) / np.linalg.norm(axis)
    z = np.asarray(approach, float)
    return make_pose(np.stack([x, np.cross(z, x), z], axis=1), center)


def test_success_of_known_grasps_on_a_box():
    box = trimesh.creation.box((0.03, 0.08, 0.04))  # 3 cm across, 8 cm long, 4 cm tall
    X_WO = make_pose(np.eye(3), [0.0, 0.0, 0.02])
    truth = GroundTruth(box, X_WO, 0.5, EvalConfig())
    rng = np.random.default_rng(0)
    X = np.stack([grasp_frame([0, 0, 0.025], [1, 0, 0]),  # across the 3 cm side: success
                  grasp_frame([0, 0, 0.025], [0, 1, 0]),  # along the 8 cm side: too wide
                  grasp_frame([0, 0, 0.002], [1, 0, 0]),  # fingertips through the table
                  grasp_frame([0, 0, 0.025], [1, 1, 0])])  # jaws on the vertical edges
    eps, free, success = truth.outcomes(X, rng)
    assert success.tolist() == [True, False, False, False]
    assert eps[0] > 0.002 and free[0]
    assert eps[1] == 0.0  # the jaws cannot close on 8 cm
    assert not free[2] and eps[2] > 0.002  # good contacts, but the gripper hits the table
    assert eps[3] < 0.002


def test_wilson_interval():
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-3) and hi == pytest.approx(0.5962, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0


@pytest.fixture(scope="module")
def tiny_model(smoke_dataset, tmp_path_factory):
    data, meshes = smoke_dataset
    out = tmp_path_factory.mktemp("model")
    train(TrainConfig(variant="small", epochs=1, batch_size=16, precision="fp32"), data, out)
    ds = ShardDataset(data, "train")
    b = next(ds.batches(len(ds)))
    fit_logistic(b.images, b.depths, b.labels, iterations=50).save(out / "baseline_logistic.json")
    return out


def test_refuses_meshes_of_the_training_data(tiny_model, smoke_dataset, tmp_path):
    _, meshes = smoke_dataset
    with pytest.raises(HeldOutError, match="proc-s0-00000"):
        evaluate(tiny_model, meshes, tmp_path / "ev", EvalConfig(trials=1))


def test_same_seed_same_report(tiny_model, tmp_path):
    from dexgen.procedural import generate_meshes

    generate_meshes(tmp_path / "heldout", 2, seed=9)
    cfg = dataclasses.replace(EvalConfig(trials=2, seed=3),
                              policy=PolicyConfig(num_gmm_samples=20, num_iters=1))
    a = evaluate(tiny_model, tmp_path / "heldout", tmp_path / "a", cfg)
    evaluate(tiny_model, tmp_path / "heldout", tmp_path / "b", cfg)

    def strip(report_path):
        r = json.loads(report_path.read_text())
        for t in r["trials"]:
            for p in ("gqcnn", "logistic", "random", "oracle"):
                t[p].pop("seconds", None)
        for p in r["policies"].values():
            p.pop("seconds_median"), p.pop("seconds_p95")
        return r

    assert strip(tmp_path / "a" / "report.json") == strip(tmp_path / "b" / "report.json")
    assert a["trials_run"] == 2 and set(a["policies"]) == {"gqcnn", "logistic", "random",
                                                           "oracle"}
    assert (tmp_path / "a" / "report.md").read_text().startswith("# Policy evaluation")
    assert (tmp_path / "a" / "success.png").exists() and (tmp_path / "a" / "gallery.png").exists()
