"""The GQ-CNN of Dex-Net 2.0 in PyTorch, its named variants, and a saved model with its
normalisation.

Image stream: conv1_1 7x7x64, conv1_2 5x5x64, local response normalisation, 2x2 max-pool, conv2_1
3x3x64, conv2_2 3x3x64, local response normalisation, fc3 1024; pose stream: the grasp depth z
into 16 units; merged into fc4 1024; fc5 with 2 outputs (softmax: P(failure), P(success)).
Convolutions keep the image size (padding "same") and use ReLU, as in Dex-Net's network.

Variants (``VARIANTS``):

* ``paper`` — the network of the paper (about 18 M parameters, fc3 on 16 x 16 x 64);
* ``gqcnn`` — the later gqcnn configuration with a second 2x2 pool after conv2_2 (fc3 on
  8 x 8 x 64, about 5.4 M parameters);
* ``small`` — a network for CPUs: conv 5x5x16, pool, conv 3x3x32, pool, fc 128, pose 16, fc 128.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn


@dataclass(frozen=True)
class Architecture:
    """Layer sizes of a GQ-CNN variant."""

    convs: tuple[tuple[int, int], ...]  # (kernel, channels) per conv layer
    lrn_after: tuple[int, ...]  # conv indices followed by LRN
    pool_after: tuple[int, ...]  # conv indices followed by 2x2 max-pool
    fc3: int
    pose: int
    fc4: int
    im_size: int = 32


VARIANTS = {
    "paper": Architecture(((7, 64), (5, 64), (3, 64), (3, 64)), (1, 3), (1,), 1024, 16, 1024),
    "gqcnn": Architecture(((7, 64), (5, 64), (3, 64), (3, 64)), (1, 3), (1, 3), 1024, 16, 1024),
    "small": Architecture(((5, 16), (3, 32)), (), (0, 1), 128, 16, 128),
}


class ChannelLRN(nn.Module):
    """Local response normalisation across channels, ``b_c = a_c (k + alpha/n sum a^2)^-beta``
    over the ``n`` channels centred on c (as ``torch.nn.LocalResponseNorm``), computed with one
    banded channel matmul instead of a 3-D average pool (several times faster on CPUs)."""

    def __init__(self, channels: int, size: int = 5, alpha: float = 1e-4, beta: float = 0.75,
                 k: float = 1.0) -> None:
        super().__init__()
        idx = torch.arange(channels)
        band = (idx[:, None] - idx[None, :]).abs() <= size // 2
        self.register_buffer("band", band.float() * (alpha / size), persistent=False)
        self.beta, self.k = beta, k

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        sq = (x * x).permute(0, 2, 3, 1)  # (N, H, W, C): contiguous for channels_last input
        denom = (sq @ self.band.to(sq.dtype)).permute(0, 3, 1, 2) + self.k
        if self.beta == 0.75:  # d^-3/4 = rsqrt(d) sqrt(rsqrt(d)): ~1.6x faster than pow in bf16
            r = torch.rsqrt(denom)
            return x * (r * torch.sqrt(r))
        return x * denom.pow(-self.beta)


class GQCNN(nn.Module):
    """forward(im (N, 1, S, S) normalised depth, z (N, 1) normalised depth) -> logits (N, 2)."""

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        channels, size = 1, arch.im_size
        for i, (k, c) in enumerate(arch.convs):
            layers += [nn.Conv2d(channels, c, k, padding=k // 2), nn.ReLU(inplace=True)]
            channels = c
            if i in arch.lrn_after:
                # Dex-Net: depth radius 2, alpha 2e-5, beta 0.75, bias 1 (alpha here is per n).
                layers.append(ChannelLRN(c, 5, alpha=5 * 2e-5, beta=0.75, k=1.0))
            if i in arch.pool_after:
                layers.append(nn.MaxPool2d(2))
                size //= 2
        self.image = nn.Sequential(*layers, nn.Flatten(),
                                   nn.Linear(channels * size * size, arch.fc3),
                                   nn.ReLU(inplace=True))
        self.pose = nn.Sequential(nn.Linear(1, arch.pose), nn.ReLU(inplace=True))
        self.merge = nn.Sequential(nn.Linear(arch.fc3 + arch.pose, arch.fc4),
                                   nn.ReLU(inplace=True), nn.Linear(arch.fc4, 2))

    def forward(self, im: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.merge(torch.cat([self.image(im), self.pose(z)], dim=1))


def build_model(variant: str) -> GQCNN:
    if variant not in VARIANTS:
        raise ValueError(f"unknown GQ-CNN variant {variant!r}; expected one of {sorted(VARIANTS)}")
    return GQCNN(VARIANTS[variant])


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


@dataclass(frozen=True)
class Normalization:
    """Statistics of the training split: image mean/std (metres) and depth mean/std (metres)."""

    im_mean: float
    im_std: float
    z_mean: float
    z_std: float


class GraspQualityModel:
    """A trained GQ-CNN with its normalisation: ``predict(crops, depths) -> P(success)``."""

    WEIGHTS, META = "model.pt", "model.json"

    def __init__(self, model: GQCNN, variant: str, norm: Normalization,
                 threshold: float = 0.002, bf16: bool = False) -> None:
        torch.set_flush_denormal(True)  # subnormals slow CPU kernels down by orders of magnitude
        self.model = model.eval()
        self.variant = variant
        self.norm = norm
        self.threshold = threshold
        self.bf16 = bf16

    def inputs(self, crops: np.ndarray, depths: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised network inputs from crops (N, S, S) or (N, S, S, 1) and depths (N,)."""
        im = np.asarray(crops, dtype=np.float32)
        if im.ndim == 4:
            im = im[..., 0]
        n = self.norm
        im_t = torch.from_numpy((im - n.im_mean) / n.im_std).unsqueeze(1)
        z_t = torch.from_numpy(((np.asarray(depths, dtype=np.float32) - n.z_mean) / n.z_std)
                               .reshape(-1, 1))
        return im_t.contiguous(memory_format=torch.channels_last), z_t

    @torch.no_grad()
    def predict(self, crops: np.ndarray, depths: np.ndarray, batch: int = 512) -> np.ndarray:
        """P(success) (N,) float32 of grasp crops (N, S, S[, 1]) metres at depths (N,) metres."""
        if len(crops) == 0:
            return np.zeros(0, dtype=np.float32)
        out = []
        for s in range(0, len(crops), batch):
            im, z = self.inputs(crops[s:s + batch], depths[s:s + batch])
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
                logits = self.model(im, z)
            out.append(torch.softmax(logits.float(), dim=1)[:, 1].numpy())
        return np.concatenate(out)

    def save(self, model_dir: str | Path, extra: dict | None = None) -> None:
        d = Path(model_dir)
        d.mkdir(parents=True, exist_ok=True)
        tmp = d / f".{self.WEIGHTS}.tmp"
        torch.save(self.model.state_dict(), tmp)
        tmp.replace(d / self.WEIGHTS)
        meta = {"variant": self.variant, "normalization": asdict(self.norm),
                "threshold": self.threshold, "bf16": self.bf16, **(extra or {})}
        (d / self.META).write_text(json.dumps(meta, indent=1))

    @classmethod
    def load(cls, model_dir: str | Path) -> GraspQualityModel:
        d = Path(model_dir)
        try:
            meta = json.loads((d / cls.META).read_text())
            state = torch.load(d / cls.WEIGHTS, map_location="cpu", weights_only=True)
        except (OSError, json.JSONDecodeError, RuntimeError) as exc:
            raise ValueError(f"{d}: not a GQ-CNN model directory ({exc})") from None
        model = build_model(meta["variant"])
        model.load_state_dict(state)
        model = model.to(memory_format=torch.channels_last)
        return cls(model, meta["variant"], Normalization(**meta["normalization"]),
                   meta.get("threshold", 0.002), meta.get("bf16", False))
