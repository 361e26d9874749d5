"""A volumetric grasp network in the manner of VGN (Breyer et al., 2020): a fully convolutional
3-D encoder-decoder over a fused TSDF volume that predicts, at every voxel, a grasp quality, an
orientation (unit quaternion) and an opening width.

Input (B, 2, R, R, R): the TSDF (signed distance / truncation in [-1, 1], 0 where unseen) and
the seen mask (1 where some view reached the voxel). Encoder: three strided convolutions (5, 3,
3; 16, 32, 64 channels) to R / 8; decoder: three 3x3x3 convolutions, the first two followed by
a 2x nearest upsampling, the last by a 2x trilinear one back to R; heads: one pointwise
convolution for the quality (a logit), the quaternion (normalised where read) and the width
(the opening over the gripper's, in [0, 1] as trained). R must be a multiple of 8 (40: VGN's).
Against VGN's 5x5x5 heads at full resolution this costs a tenth of the arithmetic on a CPU (the
heads there are the largest layers); the trilinear step keeps the output smooth at the voxel.

Loss at the voxels of labelled grasps (:func:`volume_loss`): binary cross-entropy on the
quality, and for the grasps that held the orientation error 1 - |<q, q_hat>| (the smaller over
the grasp and its half-turn about the approach, the same grasp for parallel jaws) plus the
squared width error: L = BCE(q, y) + y ((1 - |r . r_hat|) + w_scale (w - w_hat)^2).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

#: Multiplies the quaternion (w, x, y, z) of a grasp to turn it half a turn about its z (the
#: approach): the same parallel-jaw grasp.
HALF_TURN_Z = (0.0, 0.0, 0.0, 1.0)


def quaternion_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product of quaternions (..., 4) as (w, x, y, z)."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([aw * bw - ax * bx - ay * by - az * bz,
                        aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx,
                        aw * bz + ax * by - ay * bx + az * bw], dim=-1)


def _conv(cin: int, cout: int, k: int, stride: int = 1) -> nn.Conv3d:
    return nn.Conv3d(cin, cout, k, stride=stride, padding=k // 2)


class VolumeGraspNet(nn.Module):
    """The network: ``forward(x (B, 2, R, R, R)) -> (quality logits (B, R, R, R), quaternions
    (B, 4, R, R, R), widths (B, R, R, R))``; the quaternions are normalised where they are read
    (:func:`at_voxels`), not over the whole grid."""

    def __init__(self, channels: tuple[int, int, int] = (16, 32, 64)) -> None:
        super().__init__()
        c1, c2, c3 = channels
        self.encoder = nn.ModuleList([_conv(2, c1, 5, 2), _conv(c1, c2, 3, 2),
                                      _conv(c2, c3, 3, 2)])
        self.decoder = nn.ModuleList([_conv(c3, c3, 3), _conv(c3, c2, 3), _conv(c2, c1, 3)])
        #: quality logit, quaternion (w, x, y, z), width, per voxel
        self.heads = nn.Conv3d(c1, 6, 1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if x.shape[-1] % 8 or x.shape[1] != 2:
            raise ValueError(f"the network takes (B, 2, R, R, R) with R a multiple of 8, got "
                             f"{tuple(x.shape)}")
        for conv in self.encoder:
            x = F.relu(conv(x))
        last = len(self.decoder) - 1
        for n, conv in enumerate(self.decoder):
            x = F.interpolate(F.relu(conv(x)), scale_factor=2,
                              mode="trilinear" if n == last else "nearest")
        h = self.heads(x)
        return h[:, 0], h[:, 1:5], h[:, 5]


def network_input(tsdf: torch.Tensor) -> torch.Tensor:
    """(B, 2, R, R, R) float32 from TSDF volumes (B, R, R, R) with NaN where unseen: the values
    (unseen 0) and the seen mask."""
    seen = ~torch.isnan(tsdf)
    return torch.stack([torch.nan_to_num(tsdf, nan=0.0), seen.float()], dim=1).float()


def at_voxels(out: tuple[torch.Tensor, torch.Tensor, torch.Tensor], scene: torch.Tensor,
              ijk: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The predictions at grasp voxels: ``scene`` (n,) the batch index of each grasp's volume,
    ``ijk`` (n, 3) its voxel; (logits (n,), unit quaternions (n, 4), widths (n,))."""
    q, r, w = out
    i, j, k = ijk.unbind(-1)
    return q[scene, i, j, k], F.normalize(r[scene, :, i, j, k], dim=-1), w[scene, i, j, k]


def volume_loss(logit: torch.Tensor, quat: torch.Tensor, width: torch.Tensor,
                label: torch.Tensor, quat_true: torch.Tensor, width_true: torch.Tensor,
                width_scale: float = 1.0) -> torch.Tensor:
    """Mean loss over n grasps: BCE of the quality logits (n,) against the labels (n,) {0, 1},
    and for the positives the orientation error of ``quat`` (n, 4) against ``quat_true`` (n, 4)
    (the smaller over the grasp and its half-turn about z) plus ``width_scale`` times the
    squared width error."""
    label = label.float()
    bce = F.binary_cross_entropy_with_logits(logit, label, reduction="none")
    flipped = quaternion_multiply(quat_true, quat_true.new_tensor(HALF_TURN_Z).expand_as(
        quat_true))
    rot = torch.minimum(1 - (quat * quat_true).sum(-1).abs(), 1 - (quat * flipped).sum(-1).abs())
    return (bce + label * (rot + width_scale * (width - width_true) ** 2)).mean()
