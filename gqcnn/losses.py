"""Training losses beyond the per-row cross-entropy."""

from __future__ import annotations

import torch
from torch import nn


def within_view_pair_loss(logits: torch.Tensor, labels: torch.Tensor,
                          views: torch.Tensor) -> torch.Tensor:
    """The mean pairwise logistic (RankNet) loss ``log(1 + exp(-(s_i - s_j)))`` over the pairs of
    rows of one view with label 1 (i) and 0 (j), where ``s = logit_1 - logit_0`` is each row's
    score; 0 when a batch has no such pair. logits (B, 2), labels (B,) int, views (B,) int.
    It asks the network to rank the candidates of one image as the planner does (the ranking
    gauge's within-image AUC counts exactly these pairs)."""
    s = logits[:, 1] - logits[:, 0]
    pos, neg = labels == 1, labels == 0
    pairs = (views[:, None] == views[None, :]) & pos[:, None] & neg[None, :]
    if not bool(pairs.any()):
        return s.sum() * 0.0
    return nn.functional.softplus(s[None, :] - s[:, None])[pairs].mean()
