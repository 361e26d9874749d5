"""GQ-CNN: the networks, the streaming loader, training, resuming, the logistic baseline."""

import dataclasses

import h5py
import numpy as np
import pytest
import torch

from dexgen.common.config import ConfigError, from_dict, to_dict
from dexgen.dataset.shards import HAND_POSE, read_manifest, read_shard, write_manifest, write_shard
from gqcnn.baseline import fit_logistic, gradient_step, height_features
from gqcnn.data import AugmentConfig, ShardDataset, augment, training_subset
from gqcnn.model import (
    GraspQualityModel,
    Normalization,
    build_model,
    count_parameters,
    network_inputs,
)
from gqcnn.train import TrainConfig, split_datasets, train


def test_paper_network_shape_and_size():
    model = build_model("paper")
    assert count_parameters(model) == 18_025_826  # "about 18 M parameters"
    out = model(torch.zeros(5, 1, 32, 32), torch.zeros(5, 1))
    assert out.shape == (5, 2)
    assert count_parameters(build_model("gqcnn")) < count_parameters(model)
    assert count_parameters(build_model("small")) < 400_000
    with pytest.raises(ValueError, match="unknown GQ-CNN variant"):
        build_model("huge")


def test_channel_lrn_matches_torch_lrn():
    from gqcnn.model import ChannelLRN

    torch.manual_seed(0)
    x = (3 * torch.randn(4, 64, 8, 8)).contiguous(memory_format=torch.channels_last)
    for beta in (0.75, 0.5):
        ours = ChannelLRN(64, 5, alpha=0.1, beta=beta, k=1.0)(x)
        ref = torch.nn.LocalResponseNorm(5, alpha=0.1, beta=beta, k=1.0)(x)
        assert torch.allclose(ours, ref, atol=1e-5, rtol=1e-5)


def test_channel_lrn_gradient_matches_autograd_of_torch_lrn():
    """The hand-written backward against autograd of torch's LRN, in float64 (plain and
    channels_last input) and in bf16 under autocast, as in training."""
    from gqcnn.model import ChannelLRN

    torch.manual_seed(0)
    for beta in (0.75, 0.5):
        for fmt in (torch.contiguous_format, torch.channels_last):
            x = (3 * torch.randn(3, 16, 5, 6, dtype=torch.float64)).contiguous(memory_format=fmt)
            g = torch.randn(3, 16, 5, 6, dtype=torch.float64)
            grads = []
            for layer in (ChannelLRN(16, 5, alpha=0.1, beta=beta, k=1.0).double(),
                          torch.nn.LocalResponseNorm(5, alpha=0.1, beta=beta, k=1.0)):
                xi = x.clone().requires_grad_()
                layer(xi).backward(g)
                grads.append(xi.grad)
            # (the band is stored in float32: ~1e-8 relative)
            assert torch.allclose(grads[0], grads[1], atol=1e-6, rtol=1e-6)
            lrn = ChannelLRN(16, 5, alpha=0.1, beta=beta, k=1.0).double()
            assert torch.autograd.gradcheck(lrn, (x[:1, :, :2, :2].clone().requires_grad_(),))
    x = (3 * torch.randn(8, 64, 8, 8)).contiguous(memory_format=torch.channels_last)
    g = torch.randn(8, 64, 8, 8)
    ref = x.clone().requires_grad_()
    torch.nn.LocalResponseNorm(5, alpha=0.1, beta=0.75, k=1.0)(ref).backward(g)
    xb = x.bfloat16().requires_grad_()
    ChannelLRN(64, 5, alpha=0.1, beta=0.75, k=1.0)(xb).backward(g.bfloat16())
    assert (xb.grad.float() - ref.grad).abs().max() < 0.02 * ref.grad.abs().max()


def test_linear_gradients_match_nn_linear():
    """gqcnn.model.Linear (faster weight gradient) has nn.Linear's values and gradients."""
    from gqcnn.model import Linear

    torch.manual_seed(0)
    ours = Linear(40, 7).double()
    ref = torch.nn.Linear(40, 7).double()
    ref.load_state_dict(ours.state_dict())
    x = torch.randn(11, 40, dtype=torch.float64)
    g = torch.randn(11, 7, dtype=torch.float64)
    xs = [x.clone().requires_grad_(), x.clone().requires_grad_()]
    for layer, xi in zip((ours, ref), xs):
        layer(xi).backward(g)
    assert torch.allclose(xs[0].grad, xs[1].grad)
    assert torch.allclose(ours.weight.grad, ref.weight.grad)
    assert torch.allclose(ours.bias.grad, ref.bias.grad)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = Linear(40, 7)(torch.randn(11, 40))
    assert out.dtype == torch.bfloat16


def test_logistic_step_matches_lecture_example():
    x = np.array([[0.0, 2.0, 1.0], [1.0, 0.5, 1.0], [-1.0, 0.0, 1.0]])
    y = np.array([1.0, 0.0, 1.0])
    theta = gradient_step(np.array([1.0, 1.0, -1.0]), x, y, 0.1)
    assert np.round(theta, 4).tolist() == [0.8497, 1.0227, -0.9473]


def test_logistic_baseline_learns_a_height_rule():
    rng = np.random.default_rng(0)
    im = 0.6 + 0.002 * rng.normal(size=(2000, 32, 32))
    y = rng.uniform(size=2000) < 0.5
    im[y, 12:20, :] -= 0.02  # positives have a ridge across the middle rows
    z = np.full(2000, 0.6)
    assert height_features(im, z).shape == (2000, 66)
    base = fit_logistic(im, z, y, iterations=300)
    assert np.mean((base.predict(im, z) > 0.5) == y) > 0.95


def test_loader_holds_a_bounded_number_of_shards(smoke_dataset):
    data, _ = smoke_dataset
    ds = ShardDataset(data, "train", max_shards=2)
    assert len(ds.files) >= 4
    ShardDataset.loaded_now = ShardDataset.loaded_max = 0
    seen = sum(len(b.labels) for b in ds.batches(16, np.random.default_rng(0)))
    assert seen == len(ds)
    assert ShardDataset.loaded_max <= 2 and ShardDataset.loaded_now == 0
    val = ShardDataset(data, "validation")
    assert len(val) > 0 and len(val) + len(ds) == sum(
        s["count"] for s in ds.manifest["shards"])
    b = next(ds.batches(16, np.random.default_rng(1)))
    a = augment(b, np.random.default_rng(2), AugmentConfig())
    assert a.images.shape == b.images.shape and not np.array_equal(a.images, b.images)


def test_train_objects_are_nested_subsets_of_the_training_split(smoke_dataset):
    data, _ = smoke_dataset
    full = ShardDataset(data, "train")
    manifest = full.manifest
    train_ids = {o["index"] for o in manifest["objects"] if o["split"] == "train"}
    val_ids = {o["index"] for o in manifest["objects"] if o["split"] == "validation"}
    subsets = [set(training_subset(manifest, n, seed=0).tolist()) for n in (1, 3, len(train_ids))]
    assert [len(s) for s in subsets] == [1, 3, len(train_ids)]
    assert subsets[0] < subsets[1] < subsets[2] == train_ids and not subsets[1] & val_ids

    def rows_of(ds):
        objs = []
        for f, rows in zip(ds.files, ds.rows):
            with h5py.File(f, "r") as h:
                objs.append(h["obj_labels"][()][rows])
        return np.concatenate(objs)

    part = ShardDataset(data, "train", train_objects=3)
    assert 0 < len(part) < len(full) and set(rows_of(part).tolist()) == subsets[1]
    counts = {o["index"]: o["datapoints"] for o in manifest["objects"]}
    assert len(part) == sum(counts[i] for i in subsets[1])
    # the validation split does not depend on it
    assert len(ShardDataset(data, "validation", train_objects=3)) == len(
        ShardDataset(data, "validation"))
    with pytest.raises(ValueError, match=f"smoke: train_objects must be 1..{len(train_ids)}"):
        training_subset(manifest, len(train_ids) + 1, seed=0, source="smoke")


def tiny_dataset(smoke_dataset, folder, rows=48, repeat=20):
    """``rows`` real datapoints of the smoke dataset, each repeated ``repeat`` times, one shard."""
    data, _ = smoke_dataset
    manifest = read_manifest(data)
    parts = [read_shard(data / s["file"]) for s in manifest["shards"]]
    merged = {k: np.concatenate([p[k] for p in parts])[:rows] for k in parts[0]}
    merged = {k: np.concatenate([v] * repeat) for k, v in merged.items()}
    folder.mkdir()
    digest = write_shard(folder / "shard_00000.h5", merged)
    manifest["shards"] = [{"file": "shard_00000.h5", "count": rows * repeat, "sha256": digest,
                           "objects": []}]
    for o in manifest["objects"]:
        o["split"] = "train"
    write_manifest(folder, manifest)
    return folder, merged


def test_tiny_dataset_is_fit(smoke_dataset, tmp_path):
    folder, merged = tiny_dataset(smoke_dataset, tmp_path / "tiny")
    cfg = TrainConfig(variant="small", epochs=6, batch_size=16, base_lr=0.02,
                      augment=AugmentConfig(enabled=False), precision="fp32",
                      require_collision_free=False, weight_decay=0.0)
    result = train(cfg, folder, tmp_path / "m")
    assert len(result.history) == 6
    model = GraspQualityModel.load(tmp_path / "m")
    labels = merged["robust_ferrari_canny"] > model.threshold  # the dataset's threshold
    assert 0.1 < labels.mean() < 0.9
    depths = merged["hand_poses"][:, HAND_POSE["depth"]]
    pred = model.predict(merged["depth_ims_tf_table"], depths) > 0.5
    assert np.mean(pred == labels) > 0.95


def test_resume_gives_the_same_weights(smoke_dataset, tmp_path):
    data, _ = smoke_dataset
    cfg = TrainConfig(variant="small", epochs=2, batch_size=16, precision="fp32")
    train(cfg, data, tmp_path / "full")
    train(cfg, data, tmp_path / "cut", stop_after_epoch=1)
    # a checkpoint that records the retired options at their old defaults is the same config
    ckpt = tmp_path / "cut" / "checkpoint.pt"
    state = torch.load(ckpt, weights_only=False)
    state["config"].update(TrainConfig.RETIRED)
    torch.save(state, ckpt)
    train(cfg, data, tmp_path / "cut", resume=True)
    a = torch.load(tmp_path / "full" / "model.pt", weights_only=True)
    b = torch.load(tmp_path / "cut" / "model.pt", weights_only=True)
    assert all(torch.equal(a[k], b[k]) for k in a)
    hist = (tmp_path / "cut" / "history.csv").read_text().splitlines()
    assert len(hist) == 3  # header + 2 epochs
    with pytest.raises(ValueError, match="another config"):
        train(dataclasses.replace(cfg, base_lr=0.5), data, tmp_path / "cut", resume=True)


def test_soft_labels_are_physical_and_retired_options_read_only_at_their_old_defaults(
        smoke_dataset):
    with pytest.raises(ValueError, match="needs label: physics"):
        TrainConfig(soft_labels=True)
    data, _ = smoke_dataset
    train_ds, val_ds = split_datasets(TrainConfig(), data)  # analytic labels: no soft targets
    assert next(train_ds.batches(64)).targets is None and next(val_ds.batches(64)).targets is None
    # a model.json written before the options left records them at their defaults: it reads
    old = {**to_dict(TrainConfig()), "weighted_loss": False, "tensorboard": False,
           "pairwise_weight": 0.0}
    assert from_dict(TrainConfig, old, "model.json") == TrainConfig()
    for key, value in (("weighted_loss", True), ("tensorboard", True), ("pairwise_weight", 1.0),
                       ("weighted_loss", 0)):
        with pytest.raises(ConfigError, match=f"'{key}' is no longer an option"):
            from_dict(TrainConfig, {**old, key: value}, "model.json")


def test_relative_crops_see_the_surface_relative_to_the_grasp_depth(smoke_dataset, tmp_path):
    rng = np.random.default_rng(0)
    crops = (0.6 + 0.03 * rng.random((4, 32, 32))).astype(np.float32)
    z = rng.uniform(0.55, 0.7, 4).astype(np.float32)
    rel = Normalization(0.0, 0.02, 0.6, 0.03, relative=True)
    absolute = Normalization(0.6, 0.02, 0.6, 0.03)
    shifted = network_inputs(rel, crops + 0.05, z + 0.05)[0]  # the scene 5 cm farther away
    np.testing.assert_allclose(shifted, network_inputs(rel, crops, z)[0], atol=1e-4)
    assert (network_inputs(absolute, crops + 0.05, z)[0]
            - network_inputs(absolute, crops, z)[0]).abs().min() > 1.0
    data, _ = smoke_dataset
    cfg = TrainConfig(variant="small", epochs=1, batch_size=16, precision="fp32",
                      relative_crops=True)
    result = train(cfg, data, tmp_path / "rel")
    # The image statistics are those of crop - depth (near 0: the surface around the jaws).
    assert result.normalization.relative and abs(result.normalization.im_mean) < 0.1
    assert GraspQualityModel.load(tmp_path / "rel").norm == result.normalization
    with pytest.raises(ValueError, match="relative crops, the config sets relative_crops"):
        train(dataclasses.replace(cfg, relative_crops=False, init_from=str(tmp_path / "rel")),
              data, tmp_path / "ft")


def test_unshuffled_batches_keep_shard_order_across_windows(smoke_dataset):
    """Without a generator the batches follow the shards' rows, also when a window of
    ``max_shards`` ends with a partial batch (carried into the next window)."""
    data, _ = smoke_dataset
    ds = ShardDataset(data, "train", max_shards=2)
    # A batch size that leaves a partial batch at the end of the first window.
    first_window = sum(len(r) for r in ds.rows[:2])
    batch = next(b for b in range(5, 40) if first_window % b and len(ds) % b)
    assert len(ds.files) >= 3
    want = []
    for path, rows in zip(ds.files, ds.rows):
        with h5py.File(path, "r") as f:
            want.append(f["robust_ferrari_canny"][()][rows])
    want = np.concatenate(want)
    got = np.concatenate([b.quality for b in ds.batches(batch)])
    assert np.array_equal(got, want)
