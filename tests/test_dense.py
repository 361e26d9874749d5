"""The angular GQ-CNN, its fully convolutional form and the dense policy."""

import numpy as np
import pytest
import torch

from dexgen.grasps.project import ImageGrasps, ProjectionConfig, grasp_crops
from gqcnn.data import AugmentConfig, Batch, augment
from gqcnn.dense import AngularModel, angle_bins, bin_angles, build_angular
from gqcnn.model import Normalization


def _model(variant="small", bins=8, seed=0, crop_size=64):
    torch.manual_seed(seed)
    net = build_angular(variant, bins, 32)
    for p in net.parameters():  # away from the initial biases, so every unit matters
        p.data.normal_(0.0, 0.1)
    return AngularModel(net.eval(), variant, Normalization(0.6, 0.02, 0.6, 0.02), crop_size)


def test_angle_bins_cover_half_a_turn():
    a = np.array([0.0, np.pi / 8 - 1e-9, np.pi / 8, np.pi - 1e-9, np.pi, -np.pi / 16, 3.0])
    assert angle_bins(a, 8).tolist() == [0, 0, 1, 7, 0, 7, 7]
    assert np.array_equal(angle_bins(bin_angles(16), 16), np.arange(16))


@pytest.mark.parametrize("variant", ["small", "medium"])
def test_dense_form_equals_the_crop_wise_network(variant):
    model = _model(variant)
    net = model.net
    rng = np.random.default_rng(0)
    image = (0.6 + 0.02 * rng.standard_normal((76, 92))).astype(np.float32)
    depths = np.array([0.58, 0.6, 0.63], np.float32)
    dense = model.dense(image, depths)
    S, st = net.im_size, net.stride
    assert dense.shape == (3, 8, (76 - S) // st + 1, (92 - S) // st + 1)
    cells = [(0, 0), (3, 5), (dense.shape[2] - 1, dense.shape[3] - 1), (7, 2)]
    crops = np.stack([image[st * u:st * u + S, st * v:st * v + S] for u, v in cells])
    for d, z in enumerate(depths):
        crop_wise = model.predict(crops, np.full(len(cells), z))
        at_cells = np.stack([dense[d, :, u, v] for u, v in cells])
        np.testing.assert_allclose(at_cells, crop_wise, atol=2e-6)


@pytest.mark.parametrize("grid", [1, 2])
def test_the_grid_cells_are_the_unturned_crops_of_the_image(grid):
    """A cell's crop is what grasp_crops cuts (not turned) at the centre the policy gives it, so
    the dense map scores exactly the crops the network was trained on (on a grid of half the
    network's stride too)."""
    from gqcnn.dense_policy import DensePolicy, DensePolicyConfig

    model = _model()
    policy = DensePolicy(model, DensePolicyConfig(grid=grid))
    rng = np.random.default_rng(1)
    filled = (0.6 + 0.01 * rng.standard_normal((160, 200))).astype(np.float32)
    dm = policy.score_map(filled)
    u, v = np.array([0, 4, 9]) * grid + grid - 1, np.array([0, 7, 12]) * grid + grid - 1
    row, col = dm.centres(u, v)
    for a in (0, 5):
        ig = ImageGrasps(np.arange(3), row, col, np.full(3, dm.angles[a]), np.full(3, 0.6),
                         np.full(3, 40.0))
        crops = grasp_crops(filled, ig, ProjectionConfig(crop_size=64, out_size=32,
                                                         rotate=False))
        for d in (0, len(dm.depths) - 1):
            q = model.predict(crops, np.full(3, dm.depths[d]))[:, a]
            np.testing.assert_allclose(q, dm.q[d, a, u, v], atol=2e-6)


def test_a_flip_negates_the_angle_of_an_unturned_crop():
    """A bar drawn at the row's angle lies at the batch's angle after the augmentation's flips
    and half turns."""
    n, S = 64, 32
    rng = np.random.default_rng(2)
    theta = rng.uniform(0, np.pi, n)
    yy, xx = np.mgrid[0:S, 0:S] - (S - 1) / 2
    ims = np.stack([np.where(np.abs(-np.sin(t) * xx + np.cos(t) * yy) < 1.5, 0.55, 0.6)
                    for t in theta]).astype(np.float32)
    b = Batch(ims, np.full(n, 0.6, np.float32), np.zeros(n, np.int64), np.zeros(n, np.float32),
              angles=theta.astype(np.float32))
    out = augment(b, rng, AugmentConfig(gp_prob=0.0, gamma_shape=1e9, gamma_scale=1e-9))
    assert not np.allclose(np.mod(out.angles, np.pi), theta)  # some were flipped
    for im, t in zip(out.images, out.angles):
        w = (im < 0.58).astype(np.float64)
        cx, cy = (w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()
        cxx = (w * (xx - cx) ** 2).sum()
        cyy = (w * (yy - cy) ** 2).sum()
        cxy = (w * (xx - cx) * (yy - cy)).sum()
        found = 0.5 * np.arctan2(2 * cxy, cxx - cyy)  # the bar's axis (x = col, y = row)
        diff = np.mod(found - t + np.pi / 2, np.pi) - np.pi / 2
        assert abs(diff) < np.radians(4)


def test_saved_model_reads_back_and_a_bad_one_is_refused(tmp_path):
    model = _model()
    model.save(tmp_path / "m")
    back = AngularModel.load(tmp_path / "m")
    x = np.random.default_rng(3).normal(0.6, 0.01, (4, 32, 32)).astype(np.float32)
    z = np.full(4, 0.6)
    np.testing.assert_array_equal(back.predict(x, z), model.predict(x, z))
    (tmp_path / "m" / "model.pt").write_bytes(b"broken")
    with pytest.raises(ValueError, match="model.pt: checksum mismatch"):
        AngularModel.load(tmp_path / "m")


def test_angular_training_resumes_to_the_same_weights(angular_model):
    from gqcnn.dense_train import train_angular

    root, cfg, history = angular_model
    assert [h["epoch"] for h in history] == [1, 2] and 0 <= history[-1]["val_auc"] <= 1
    train_angular(cfg, root / "data", root / "cut", stop_after_epoch=1)
    train_angular(cfg, root / "data", root / "cut", resume=True)
    a, b = AngularModel.load(root / "model"), AngularModel.load(root / "cut")
    for (k, x), (_, y) in zip(a.net.state_dict().items(), b.net.state_dict().items()):
        assert torch.equal(x, y), k


def test_turned_crops_are_refused_for_the_angular_network(smoke_dataset, tmp_path):
    from gqcnn.dense_train import AngularTrainConfig, train_angular

    with pytest.raises(ValueError, match="--no-rotate"):
        train_angular(AngularTrainConfig(epochs=1), smoke_dataset[0], tmp_path / "m")


def test_dense_plan_from_the_command_line_and_the_server(angular_model, tmp_path, capsys):
    """``gqcnn plan`` with an angular model plans with the dense policy (its picture shows the
    map beside the plan), and ``gqcnn serve`` answers the same plan."""
    import json

    import cv2
    from test_serve import Server

    from gqcnn.cli import main as gqcnn
    from gqcnn.client import PlanClient
    from gqcnn.planner import Planner
    from gqcnn.serve import create_app, warm_up_image

    model = angular_model[0] / "model"
    planner = Planner(model)
    depth, intr = warm_up_image(planner)
    local = planner.plan(depth, intr)
    assert local.found and local.num_evaluations >= 1000
    np.save(tmp_path / "d.npy", depth)
    (tmp_path / "i.json").write_text(json.dumps(intr.to_dict()))
    rc = gqcnn(["plan", str(model), "--depth", str(tmp_path / "d.npy"), "--intrinsics",
                str(tmp_path / "i.json"), "--out", str(tmp_path / "p.png")])
    assert rc == 0 and json.loads(capsys.readouterr().out)["q"] == pytest.approx(local.q)
    picture = cv2.imread(str(tmp_path / "p.png"))
    assert picture.shape == (depth.shape[0], 2 * depth.shape[1], 3)
    s = Server(create_app(model, queue_size=2))
    try:
        s.wait_ready()
        with PlanClient(s.url) as client:
            assert client.plan(depth, intr).to_dict() == local.to_dict()
    finally:
        s.stop()


def test_the_evaluation_runs_the_dense_policy_beside_the_cem(angular_model, smoke_model,
                                                             smoke_dataset, tmp_path):
    from dexgen.meshes.intake import read_manifest
    from dexgen.meshes.procedural import generate_meshes
    from gqcnn.evaluate import EvalConfig, evaluate
    from gqcnn.held_out import HeldOutError, check_held_out

    dense = str(angular_model[0] / "model")
    generate_meshes(tmp_path / "heldout", 2, seed=9)
    report = evaluate(smoke_model, tmp_path / "heldout", tmp_path / "e", EvalConfig(
        trials=3, dense_model=dense))
    entry = report["policies"]["dense"]
    assert entry["trials"] == 3 and entry["seconds_median"] > 0
    assert "dense (FC-GQ-CNN)" in (tmp_path / "e" / "report.md").read_text()
    # the angular model records its training meshes, so the held-out check sees them
    with pytest.raises(HeldOutError, match="8 of the 8 meshes"):
        check_held_out(dense, read_manifest(smoke_dataset[1]), smoke_dataset[1])


def test_the_dense_policy_clears_heaps_beside_the_cem(convex_meshes, trained_model,
                                                      angular_model):
    """``models={"dense": DIR}`` adds the dense policy on the same heaps (its rounds placed as
    the CEM's), and the policy needs its model."""
    from dexgen.scene.heap import HeapConfig
    from gqcnn.clutter_run import run_clutter

    root, _ = convex_meshes
    scene = HeapConfig(kind="packed", objects=3)
    report, _ = run_clutter(trained_model, root, scene, rounds=1, seed=0,
                            names=("gqcnn", "dense"),
                            models={"dense": angular_model[0] / "model"})
    dense, cem = report["policies"]["dense"], report["policies"]["gqcnn"]
    assert dense["placed"] == cem["placed"] == 3 and dense["attempts"] >= 1
    assert report["dense_model"] == str(angular_model[0] / "model")
    with pytest.raises(ValueError, match="go together"):
        run_clutter(trained_model, root, scene, rounds=1, names=("gqcnn", "dense"))


def test_best_first_is_the_stable_sort_of_the_highest():
    from gqcnn.dense_policy import best_first

    rng = np.random.default_rng(4)
    score = np.round(rng.uniform(-1, 1, 5000), 2)  # many ties
    for k in (1, 37, 600, 4999, 5000, 9000):
        np.testing.assert_array_equal(best_first(score, k),
                                      np.argsort(-score, kind="stable")[:k])
