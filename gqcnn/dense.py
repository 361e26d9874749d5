"""A GQ-CNN with angular bins as output channels, and its fully convolutional form (Dex-Net 4.0's
FC-GQ-CNN): one pass over a depth image scores every pixel of a grid, every angle bin and every
depth bin.

The network (``AngularGQCNN``) sees crops cut as the image lies (``ProjectionConfig.rotate``
False) and gives a logit per angle bin: bin ``a`` of ``bins`` holds grasps whose axis angle lies
in ``[a pi / bins, (a + 1) pi / bins)`` (the jaws are symmetric: half a turn covers them all).
Convolutions are unpadded ("valid") and pools 2 x 2, so the image stream is exactly
translation-equivariant: run on a whole image, its features at grid cell (u, v) are those of
the crop whose top-left pixel is at ``stride (u, v)``, ``stride`` = 2 ** pools network pixels.
The fully connected layers become convolutions at load time (:meth:`AngularGQCNN.dense`): fc3 a
convolution with the last feature map's size as its kernel, the merge with the pose stream a
1 x 1 convolution plus a bias per depth bin (the pose stream sees only the grasp depth), the
output a 1 x 1 convolution. The image crops are absolute depths (Dex-Net's), so the image
stream is run once for all depth bins.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from dexgen.common.files import atomic_path, read_json, sha256_file, write_json
from gqcnn.model import Architecture, Normalization

#: Layer sizes of the angular variants (unpadded convolutions).
ANGULAR_VARIANTS = {
    "small": Architecture(((5, 16), (3, 32)), (), (0, 1), 128, 16, 128),
    "medium": Architecture(((5, 32), (3, 32), (3, 64)), (), (0, 2), 256, 16, 256),
}
KIND = "angular"


def angle_bins(angle: np.ndarray, bins: int) -> np.ndarray:
    """(n,) int64 — the bin of each axis angle (n,) rad: ``floor((angle mod pi) / (pi / bins))``."""
    a = np.mod(np.asarray(angle, dtype=np.float64), np.pi)
    return np.minimum((a / (np.pi / bins)).astype(np.int64), bins - 1)


def bin_angles(bins: int) -> np.ndarray:
    """(bins,) float64 — each bin's middle angle (rad, in [0, pi))."""
    return (np.arange(bins) + 0.5) * np.pi / bins


class AngularGQCNN(nn.Module):
    """forward(im (N, 1, S, S) normalised depth, z (N, 1) normalised depth) -> logits (N, bins),
    one per angle bin; :meth:`dense` on a whole image."""

    def __init__(self, arch: Architecture, bins: int) -> None:
        super().__init__()
        if bins < 1:
            raise ValueError(f"need at least one angle bin, got {bins}")
        self.im_size, self.bins = arch.im_size, bins
        layers: list[nn.Module] = []
        channels, size = 1, arch.im_size
        for i, (k, c) in enumerate(arch.convs):
            layers += [nn.Conv2d(channels, c, k), nn.ReLU(inplace=True)]
            channels, size = c, size - k + 1
            if i in arch.pool_after:
                if size % 2:
                    raise ValueError(f"crops of {arch.im_size} px leave an odd {size} px map "
                                     f"before pool {i}; pick another crop size")
                layers.append(nn.MaxPool2d(2))
                size //= 2
        if size < 1:
            raise ValueError(f"crops of {arch.im_size} px are too small for this network")
        self.features = nn.Sequential(*layers)
        self.feature_size, self.channels = size, channels
        self.stride = 2 ** len(arch.pool_after)
        self.fc3 = nn.Linear(channels * size * size, arch.fc3)
        self.pose = nn.Linear(1, arch.pose)
        self.fc4 = nn.Linear(arch.fc3 + arch.pose, arch.fc4)
        self.out = nn.Linear(arch.fc4, bins)

    def forward(self, im: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        f = F.relu(self.fc3(self.features(im).flatten(1)))
        h = F.relu(self.fc4(torch.cat([f, F.relu(self.pose(z))], dim=1)))
        return self.out(h)

    def dense(self, im: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Logits (D, bins, H', W') of every crop of the image im (1, 1, H, W) (normalised) at
        each of D normalised grasp depths z (D, 1): cell (u, v) is the crop whose top-left
        network pixel is ``stride (u, v)``; H' = (H - S) // stride + 1."""
        f = self.features(im)
        s, c = self.feature_size, self.channels
        w3 = self.fc3.weight.view(-1, c, s, s)
        f3 = F.relu(F.conv2d(f, w3, self.fc3.bias))  # (1, fc3, H', W')
        n3 = f3.shape[1]
        w4 = self.fc4.weight
        image_part = F.conv2d(f3, w4[:, :n3, None, None])  # (1, fc4, H', W')
        pose = F.relu(self.pose(z))  # (D, pose)
        bias = pose @ w4[:, n3:].T + self.fc4.bias  # (D, fc4)
        h = F.relu(image_part + bias[:, :, None, None])
        return F.conv2d(h, self.out.weight[:, :, None, None], self.out.bias)


def build_angular(variant: str, bins: int, im_size: int = 32) -> AngularGQCNN:
    """The angular network of ``variant`` for crops of side ``im_size`` px."""
    if variant not in ANGULAR_VARIANTS:
        raise ValueError(f"unknown angular GQ-CNN variant {variant!r}; expected one of "
                         f"{sorted(ANGULAR_VARIANTS)}")
    return AngularGQCNN(dataclasses.replace(ANGULAR_VARIANTS[variant], im_size=im_size), bins)


def normalise(norm: Normalization, im: np.ndarray, z: np.ndarray) -> tuple[torch.Tensor,
                                                                          torch.Tensor]:
    """(N, 1, S, S) images and (N, 1) depths from crops or images (N, S, S) and depths (N,),
    metres, normalised by ``norm`` (absolute crops)."""
    im_t = torch.from_numpy((np.asarray(im, np.float32) - norm.im_mean) / norm.im_std)
    z_t = torch.from_numpy((np.asarray(z, np.float32).reshape(-1, 1) - norm.z_mean) / norm.z_std)
    return im_t.unsqueeze(1), z_t


@dataclass
class AngularModel:
    """A trained angular GQ-CNN with its normalisation and crops: ``predict(crops, depths)`` ->
    P(success) (N, bins); ``dense(image, depths)`` -> (D, bins, H', W')."""

    net: AngularGQCNN
    variant: str
    norm: Normalization
    crop_size: int

    WEIGHTS = "model.pt"
    META = "model.json"

    def __post_init__(self) -> None:
        # channels-last: the dense map of a whole image 2.2x faster on this CPU, the same plans
        self.net = self.net.to(memory_format=torch.channels_last)

    @property
    def scale(self) -> float:
        """Image pixels a network pixel (crop_size / im_size)."""
        return self.crop_size / self.net.im_size

    @torch.no_grad()
    def predict(self, crops: np.ndarray, depths: np.ndarray, batch: int = 1024) -> np.ndarray:
        """P(success) (N, bins) float32 of crops (N, S, S[, 1]) at depths (N,), metres."""
        crops = np.asarray(crops, np.float32).reshape(len(crops), self.net.im_size, -1)
        out = [torch.sigmoid(self.net(*normalise(self.norm, crops[s:s + batch],
                                                 depths[s:s + batch]))).numpy()
               for s in range(0, len(crops), batch)]
        return np.concatenate(out) if out else np.zeros((0, self.net.bins), np.float32)

    @torch.no_grad()
    def dense(self, image: np.ndarray, depths: np.ndarray) -> np.ndarray:
        """P(success) (D, bins, H', W') float32 over an image (H, W) metres already at the
        network's scale, at depths (D,) metres."""
        im, z = normalise(self.norm, np.asarray(image, np.float32)[None], depths)
        im = im.contiguous(memory_format=torch.channels_last)
        return torch.sigmoid(self.net.dense(im, z)).contiguous().numpy()

    def save(self, model_dir: str | Path, extra: dict | None = None) -> None:
        d = Path(model_dir)
        d.mkdir(parents=True, exist_ok=True)
        with atomic_path(d / self.WEIGHTS) as tmp:
            torch.save(self.net.state_dict(), tmp)
        write_json(d / self.META, {
            "kind": KIND, "variant": self.variant, "bins": self.net.bins,
            "normalization": asdict(self.norm),
            "crops": {"crop_size": self.crop_size, "out_size": self.net.im_size},
            "weights_sha256": sha256_file(d / self.WEIGHTS), **(extra or {})})

    @classmethod
    def load(cls, model_dir: str | Path) -> AngularModel:
        """A saved angular model; ValueError naming the file on a bad description or weights."""
        d = Path(model_dir)
        meta_path = d / cls.META
        meta = read_json(meta_path, "model description", "train a model with gqcnn train")
        if not isinstance(meta, dict) or meta.get("kind") != KIND:
            raise ValueError(f"{meta_path}: not an angular GQ-CNN (kind {KIND!r})")
        try:
            crops, bins = meta["crops"], int(meta["bins"])
            norm = Normalization(**{k: meta["normalization"][k] for k in
                                    ("im_mean", "im_std", "z_mean", "z_std")})
            net = build_angular(meta["variant"], bins, int(crops["out_size"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{meta_path}: {exc}") from None
        if not all(math.isfinite(v) for v in asdict(norm).values() if isinstance(v, float)):
            raise ValueError(f"{meta_path}: the normalisation holds NaN or infinite values")
        weights = d / cls.WEIGHTS
        if not weights.is_file():
            raise FileNotFoundError(f"{weights}: the model's weights are missing")
        if sha256_file(weights) != meta.get("weights_sha256"):
            raise ValueError(f"{weights}: checksum mismatch with {meta_path}")
        try:
            net.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
        except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a bad file
            raise ValueError(f"{weights}: not the weights of this network ({exc})") from None
        return cls(net.eval(), meta["variant"], norm, int(crops["crop_size"]))


def is_angular(model_dir: str | Path | None) -> bool:
    """Whether a model folder holds an angular GQ-CNN (its model.json's kind)."""
    if model_dir is None:
        return False
    try:
        return read_json(Path(model_dir) / AngularModel.META, "model description",
                         "").get("kind") == KIND
    except (OSError, ValueError, AttributeError):
        return False
