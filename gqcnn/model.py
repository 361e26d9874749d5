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
* ``small`` — a network for CPUs: conv 5x5x16, pool, conv 3x3x32, pool, fc 128, pose 16, fc 128;
* ``medium`` — between the two: conv 5x5x32, pool, conv 3x3x32, conv 3x3x64, pool, fc 256,
  pose 16, fc 256 (about 1.2 M parameters).

Every variant takes square crops of side ``im_size`` (32: Dex-Net's; a multiple of 2 to the
number of its pools), only fc3 grows with it; a saved model records the crops it was trained on
(``crops``: the cut ``crop_size`` in image pixels and the network's ``out_size``), and the
planner cuts exactly those.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.autograd.function import once_differentiable

from dexgen.common.files import atomic_path, read_json, sha256_file, write_json

log = logging.getLogger(__name__)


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
    "medium": Architecture(((5, 32), (3, 32), (3, 64)), (), (0, 2), 256, 16, 256),
}


class _LRNFunction(torch.autograd.Function):
    """Cross-channel LRN with a hand-written backward: 4 elementwise passes forward and 4
    backward over the activations plus one banded matmul each way (autograd of the plain
    expression takes about twice as many passes; on CPUs they are bandwidth-bound)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, band: torch.Tensor, k: float, beta: float) -> torch.Tensor:
        n, c, h, w = x.shape
        a = x.permute(0, 2, 3, 1).reshape(-1, c)  # (N*H*W, C); a view for channels_last input
        d = torch.addmm(torch.full((1, c), k, dtype=a.dtype, device=a.device), a * a,
                        band.to(a.dtype))
        if beta == 0.75:  # d^-3/4 = rsqrt(d) sqrt(rsqrt(d)): several times faster than pow
            r = torch.rsqrt(d)
            r.mul_(torch.sqrt(r))
        else:
            r = d.pow(-beta)
        ctx.save_for_backward(a, d, r, band)
        ctx.beta = beta
        return (a * r).view(n, h, w, c).permute(0, 3, 1, 2)

    @staticmethod
    @once_differentiable  # d and r are saved without their graph: no double backward
    def backward(ctx, g: torch.Tensor):
        # b_i = a_i r_i with r = d^-beta, d = k + B a^2 (B symmetric):
        # db/da_i = g_i r_i - 2 beta a_i sum_c B_ic g_c a_c r_c / d_c.
        a, d, r, band = ctx.saved_tensors
        n, c, h, w = g.shape
        g = g.permute(0, 2, 3, 1).reshape(-1, c)
        gr = g * r
        t = gr * a
        t.div_(d)
        u = t @ band.to(t.dtype)
        gx = torch.addcmul(gr, a, u, value=-2.0 * ctx.beta)
        return gx.view(n, h, w, c).permute(0, 3, 1, 2), None, None, None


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
        self.size, self.alpha, self.beta, self.k = size, alpha, beta, k

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, C, H, W), best in channels_last -> the same shape."""
        return _LRNFunction.apply(x, self.band, self.k, self.beta)


class _LinearFunction(torch.autograd.Function):
    """``x W^T + b`` whose weight gradient multiplies a contiguous copy of ``dY^T``: oneDNN's
    matmul with the transposed operand is 2-4x slower for fc3's (1024 x 64) @ (64 x 16384)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(x, weight)
        return torch.addmm(bias, x, weight.t())

    @staticmethod
    def backward(ctx, g: torch.Tensor):
        x, weight = ctx.saved_tensors
        need_x, need_w, need_b = ctx.needs_input_grad
        return (g @ weight if need_x else None, g.t().contiguous() @ x if need_w else None,
                g.sum(0) if need_b else None)


class Linear(nn.Linear):
    """``nn.Linear`` (same parameters and state dict) with the faster weight gradient; under
    CPU autocast its operands are cast like ``nn.Linear``'s."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w, b = self.weight, self.bias
        if not torch.is_grad_enabled() or x.dim() != 2 or b is None:
            return super().forward(x)
        if torch.is_autocast_enabled("cpu"):
            dt = torch.get_autocast_dtype("cpu")
            with torch.autocast("cpu", enabled=False):
                return _LinearFunction.apply(x.to(dt), w.to(dt), b.to(dt))
        return _LinearFunction.apply(x, w, b)


class GQCNN(nn.Module):
    """forward(im (N, 1, S, S) normalised depth, z (N, 1) normalised depth) -> logits (N, 2)."""

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        self.im_size = arch.im_size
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
                                   Linear(channels * size * size, arch.fc3),
                                   nn.ReLU(inplace=True))
        self.pose = nn.Sequential(Linear(1, arch.pose), nn.ReLU(inplace=True))
        self.merge = nn.Sequential(Linear(arch.fc3 + arch.pose, arch.fc4),
                                   nn.ReLU(inplace=True), Linear(arch.fc4, 2))

    def forward(self, im: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.merge(torch.cat([self.image(im), self.pose(z)], dim=1))


def build_model(variant: str, im_size: int = 32) -> GQCNN:
    """The network of ``variant`` for crops of side ``im_size`` px."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown GQ-CNN variant {variant!r}; expected one of {sorted(VARIANTS)}")
    arch = VARIANTS[variant]
    pools = len(arch.pool_after)
    if im_size < 2 ** pools or im_size % 2 ** pools:
        raise ValueError(f"a {variant!r} network needs crops whose side is a multiple of "
                         f"{2 ** pools} px, got {im_size}")
    return GQCNN(dataclasses.replace(arch, im_size=im_size))


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


@dataclass(frozen=True)
class Normalization:
    """Statistics of the training split: image mean/std (metres) and depth mean/std (metres)."""

    im_mean: float
    im_std: float
    z_mean: float
    z_std: float
    #: The image channel is the crop minus the grasp depth (the depth of the surface relative to
    #: the jaws' centre, gqcnn's ``im_depth_sub``) before ``im_mean``/``im_std``; False: absolute
    #: depths (Dex-Net 2.0).
    relative: bool = False


def network_inputs(norm: Normalization, crops: np.ndarray,
                   depths: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """The network's inputs from crops (N, S, S) or (N, S, S, 1) and grasp depths (N,), metres:
    (N, 1, S, S) float32 channels_last images and (N, 1) depths, normalised by ``norm``. The one
    place that normalises, for training and inference alike."""
    im = np.asarray(crops, dtype=np.float32)
    if im.ndim == 4:
        im = im[..., 0]
    z = np.asarray(depths, dtype=np.float32)
    if norm.relative:
        im = im - z.reshape(-1, 1, 1)
    im_t = torch.from_numpy((im - norm.im_mean) / norm.im_std).unsqueeze(1)
    z_t = torch.from_numpy(((z - norm.z_mean) / norm.z_std).reshape(-1, 1))
    return im_t.contiguous(memory_format=torch.channels_last), z_t


class GraspQualityModel:
    """A trained GQ-CNN with its normalisation: ``predict(crops, depths) -> P(success)``."""

    WEIGHTS, META = "model.pt", "model.json"

    def __init__(self, model: GQCNN, variant: str, norm: Normalization,
                 threshold: float | None = None, bf16: bool = False,
                 crop_size: int = 96) -> None:
        torch.set_flush_denormal(True)  # subnormals slow CPU kernels down by orders of magnitude
        self.model = model.eval()
        self.variant = variant
        self.norm = norm
        #: The label threshold of the training dataset (recorded; None when unknown).
        self.threshold = threshold
        self.bf16 = bf16
        #: The crops of the training data: cut ``crop_size`` image px, resized to ``im_size``.
        self.crop_size = crop_size
        self.im_size = model.im_size

    def with_network(self, model: GQCNN | None = None, bf16: bool | None = None
                     ) -> GraspQualityModel:
        """This model with another copy of its network and/or another precision."""
        return GraspQualityModel(self.model if model is None else model, self.variant,
                                 self.norm, self.threshold, self.bf16 if bf16 is None else bf16,
                                 self.crop_size)

    def projection(self, projection):
        """``projection`` (a :class:`dexgen.grasps.project.ProjectionConfig`) cutting this model's
        crops."""
        return dataclasses.replace(projection, crop_size=self.crop_size, out_size=self.im_size)

    def inputs(self, crops: np.ndarray, depths: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised network inputs (:func:`network_inputs`) of crops and depths."""
        side = np.shape(crops)[1:3]
        if side != (self.im_size, self.im_size):
            raise ValueError(f"the network takes {self.im_size} x {self.im_size} crops, got "
                             f"{' x '.join(map(str, side))}")
        return network_inputs(self.norm, crops, depths)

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
        """Write the weights (atomically) and ``model.json``, which records their sha256."""
        d = Path(model_dir)
        d.mkdir(parents=True, exist_ok=True)
        with atomic_path(d / self.WEIGHTS) as tmp:
            torch.save(self.model.state_dict(), tmp)
        meta = {"variant": self.variant, "normalization": asdict(self.norm),
                "threshold": self.threshold, "bf16": self.bf16,
                "crops": {"crop_size": self.crop_size, "out_size": self.im_size},
                "weights_sha256": sha256_file(d / self.WEIGHTS), **(extra or {})}
        write_json(d / self.META, meta)

    @classmethod
    def load(cls, model_dir: str | Path) -> GraspQualityModel:
        """Load a model directory, verifying ``model.json`` (its fields) and the weights (their
        sha256, their tensors' names and shapes); every failure is a ValueError naming the
        file."""
        d = Path(model_dir)
        meta_path, weights = d / cls.META, d / cls.WEIGHTS
        if not d.is_dir():
            raise FileNotFoundError(f"{d}: no such model directory")
        meta = read_json(meta_path, "model description", "train a model with gqcnn train")
        if not isinstance(meta, dict):
            raise ValueError(f"{meta_path}: must hold a JSON object, got {type(meta).__name__}")
        variant = meta.get("variant")
        if variant not in VARIANTS:
            raise ValueError(f"{meta_path}: 'variant' must be one of {sorted(VARIANTS)}, got "
                             f"{variant!r}")
        norm = meta.get("normalization")
        fields = {f.name for f in dataclasses.fields(Normalization)} - {"relative"}
        if isinstance(norm, dict) and "relative" not in norm:  # a model saved before the flag
            norm = {**norm, "relative": False}
        if not isinstance(norm, dict) or set(norm) != fields | {"relative"} or not all(
                isinstance(norm[k], (int, float)) and not isinstance(norm[k], bool)
                and math.isfinite(norm[k]) for k in fields) or not isinstance(
                norm["relative"], bool) or min(norm["im_std"], norm["z_std"]) <= 0:
            raise ValueError(f"{meta_path}: 'normalization' must hold finite numbers "
                             f"{sorted(fields)} with positive standard deviations and "
                             f"'relative' true or false, got {norm!r}")
        if not weights.is_file():
            raise FileNotFoundError(f"{weights}: the model's weights are missing")
        want = meta.get("weights_sha256")
        if want is None:
            log.warning("%s records no weights checksum (a model saved before checksums); "
                        "the weights are not verified", meta_path)
        elif sha256_file(weights) != want:
            raise ValueError(f"{weights}: checksum mismatch with {meta_path} (the weights are "
                             "corrupted or were replaced)")
        try:
            state = torch.load(weights, map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a bad file
            raise ValueError(f"{weights}: not readable GQ-CNN weights ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
        crops = meta.get("crops", {"crop_size": 96, "out_size": 32})  # older models: Dex-Net's
        if not isinstance(crops, dict) or set(crops) != {"crop_size", "out_size"} or not all(
                isinstance(v, int) and not isinstance(v, bool) and 2 <= v <= 4096
                for v in crops.values()):
            raise ValueError(f"{meta_path}: 'crops' must hold integers crop_size and out_size "
                             f"in [2, 4096], got {crops!r}")
        try:
            model = build_model(variant, crops["out_size"])
        except ValueError as exc:
            raise ValueError(f"{meta_path}: {exc}") from None
        try:
            model.load_state_dict(state)
        except (RuntimeError, TypeError, AttributeError) as exc:
            raise ValueError(f"{weights}: not the weights of a {variant!r} network "
                             f"({str(exc).splitlines()[0]})") from None
        if not all(torch.isfinite(t).all() for t in state.values()
                   if torch.is_floating_point(t)):
            raise ValueError(f"{weights}: the weights hold NaN or infinite values")
        model = model.to(memory_format=torch.channels_last)
        return cls(model, variant, Normalization(**{k: float(norm[k]) for k in fields},
                                                 relative=norm["relative"]),
                   meta.get("threshold"), bool(meta.get("bf16", False)), crops["crop_size"])
