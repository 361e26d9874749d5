"""The within-view ranking loss and the view-by-view batches it trains on."""

import dataclasses
import math

import numpy as np
import torch

from dexgen.config import load_config
from gqcnn.data import ShardDataset
from gqcnn.losses import within_view_pair_loss
from gqcnn.train import TrainConfig, train


def test_within_view_pair_loss_by_hand():
    s = torch.tensor([2.0, 1.0, 3.0, 0.0, 0.5], requires_grad=True)
    logits = torch.stack([torch.zeros(5), s], 1)
    labels = torch.tensor([1, 0, 0, 1, 0])
    views = torch.tensor([0, 0, 0, 1, 1])
    loss = within_view_pair_loss(logits, labels, views)
    # the pairs (0, 1), (0, 2) of view 0 and (3, 4) of view 1; none across views
    expect = (math.log1p(math.exp(1 - 2)) + math.log1p(math.exp(3 - 2))
              + math.log1p(math.exp(0.5 - 0))) / 3
    assert abs(loss.item() - expect) < 1e-6
    loss.backward()
    assert s.grad[0] < 0 and s.grad[1] > 0 and s.grad[2] > 0  # positives up, negatives down
    # one label per view: no pair, a zero loss that still back-propagates
    none = within_view_pair_loss(logits, torch.tensor([1, 1, 1, 0, 0]), views)
    assert none.item() == 0.0 and none.requires_grad


def test_batches_by_view_keep_each_view_together(smoke_dataset):
    data, _ = smoke_dataset
    ds = ShardDataset(data, "train", max_shards=1000)  # one window: every view in one run
    stream = [b for b in ds.batches(16, np.random.default_rng(0), by_view=True)]
    views = np.concatenate([b.views for b in stream])
    assert len(views) == len(ds)
    starts = np.r_[True, views[1:] != views[:-1]]
    assert starts.sum() == len(np.unique(views))  # each view's rows side by side
    # views in a random order, the same for the same seed
    again = np.concatenate([b.views for b in ds.batches(16, np.random.default_rng(0),
                                                        by_view=True)])
    np.testing.assert_array_equal(views, again)
    assert not np.all(np.diff(views[starts]) > 0)
    assert next(ds.batches(16, np.random.default_rng(0))).views is None


def test_training_with_the_pair_loss(smoke_dataset, tmp_path):
    data, _ = smoke_dataset
    cfg = dataclasses.replace(load_config(TrainConfig, "configs/train_smoke.yaml"), epochs=1)
    plain = train(cfg, data, tmp_path / "plain")
    ranked = train(dataclasses.replace(cfg, pairwise_weight=1.0), data, tmp_path / "ranked")
    assert math.isfinite(ranked.history[0]["train_loss"])
    assert ranked.history[0]["train_loss"] != plain.history[0]["train_loss"]
