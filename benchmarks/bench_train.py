"""Benchmark: GQ-CNN training samples/s and inference crops/s on this CPU, fp32 and bf16.

    python -m benchmarks.bench_train [--threads 2] [--dataset data/datasets/default]

For every variant: SGD steps (batch 64, the training recipe; ``--batch`` to change) and batched
inference (batch 512) on random inputs, with fp32 and with bf16 autocast. For the paper network
also the same step with torch's own LRN and ``nn.Linear`` (the baseline of the hand-written
backward passes) and the time spent in the convolution and matmul kernels alone (a ceiling on
the samples/s that no change outside those kernels can pass). Then it trains the small network
for one short epoch in fp32 and in bf16 from the same seed and prints both validation
accuracies, the check behind ``precision: auto``: on ``--dataset`` (up to ``--samples`` rows),
or without it on the default recipe's dataset (configs/default.yaml) of ``--objects`` procedural
objects, made in a temporary folder. bf16 is timed where the CPU runs it natively (AMX or
AVX-512 BF16, where ``precision: auto`` trains in it); elsewhere autocast emulates it over 10x
slower than fp32 and every run is fp32, so it is left out unless ``--bf16 on``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

import torch
from torch import nn

from gqcnn.cpu import tune_cpu
from gqcnn.model import VARIANTS, ChannelLRN, Linear, build_model, count_parameters
from gqcnn.train import TrainConfig, cpu_has_bf16, train

BATCH = 64  # the recipe's batch size


def _rate(fn, n: int, warm: int = 3, reps: int = 10) -> float:
    for _ in range(warm):
        fn()
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return n * reps / (time.perf_counter() - t0)


def plain_layers(model: nn.Module) -> nn.Module:
    """The same network with torch's own LRN and nn.Linear (autograd backward): the baseline
    of the hand-written LRN and linear backward passes."""
    for seq in model.modules():
        if not isinstance(seq, nn.Sequential):
            continue
        for i, layer in enumerate(seq):
            if isinstance(layer, ChannelLRN):
                seq[i] = nn.LocalResponseNorm(layer.size, alpha=layer.alpha, beta=layer.beta,
                                              k=layer.k)
            elif isinstance(layer, Linear):
                plain = nn.Linear(layer.in_features, layer.out_features)
                plain.load_state_dict(layer.state_dict())
                seq[i] = plain
    return model


def _train_step(variant: str, bf16: bool, plain: bool = False):
    torch.manual_seed(0)
    m = build_model(variant)
    if plain:
        m = plain_layers(m)
    m = m.to(memory_format=torch.channels_last)
    opt = torch.optim.SGD(m.parameters(), lr=0.01, momentum=0.9, weight_decay=5e-4, fused=True)
    x = torch.randn(BATCH, 1, 32, 32).contiguous(memory_format=torch.channels_last)
    z, y = torch.randn(BATCH, 1), torch.randint(0, 2, (BATCH,))

    def step():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = nn.functional.cross_entropy(m(x, z).float(), y)
        opt.zero_grad()
        loss.backward()
        opt.step()

    return m, step


def throughput(variant: str, bf16: bool, plain: bool = False) -> tuple[float, float]:
    """(training samples/s at batch BATCH, inference crops/s at batch 512)."""
    m, step = _train_step(variant, bf16, plain)
    xi = torch.randn(512, 1, 32, 32).contiguous(memory_format=torch.channels_last)
    zi = torch.randn(512, 1)

    @torch.inference_mode()
    def infer():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            m(xi, zi)

    return _rate(step, BATCH), _rate(infer, 512, warm=2, reps=5)


#: oneDNN convolution and matmul ops of a training step (forward and backward).
KERNEL_OPS = ("aten::mkldnn_convolution", "aten::convolution_backward", "aten::mm",
              "aten::addmm", "aten::bmm")


def kernel_floor(variant: str, bf16: bool, steps: int = 5) -> float:
    """Milliseconds per step (batch BATCH) spent in the convolution and matmul kernels alone:
    the time no change outside those kernels can remove (it includes the LRN's banded channel
    matmuls, ~3 ms of a paper step, a choice of this implementation)."""
    from torch.profiler import ProfilerActivity, profile

    _, step = _train_step(variant, bf16)
    for _ in range(3):
        step()
    saved = os.dup(2)  # the profiler's native library logs its start and stop to stderr
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            with profile(activities=[ProfilerActivity.CPU]) as prof:
                for _ in range(steps):
                    step()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    total_us = sum(e.self_cpu_time_total for e in prof.key_averages() if e.key in KERNEL_OPS)
    return total_us / 1e3 / steps


def main() -> None:
    global BATCH
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--dataset", default=None, help="default: a small dataset made here")
    ap.add_argument("--objects", type=int, default=12, help="objects of the dataset made here")
    ap.add_argument("--samples", type=int, default=40_000)
    ap.add_argument("--batch", type=int, default=64, help="training batch size (recipe: 64)")
    ap.add_argument("--bf16", choices=("auto", "on", "off"), default="auto",
                    help="time bf16 too (auto: where the CPU runs it natively)")
    args = ap.parse_args()
    with_bf16 = args.bf16 == "on" or (args.bf16 == "auto" and cpu_has_bf16())
    precisions = (False, True) if with_bf16 else (False,)
    BATCH = args.batch
    torch.set_num_threads(args.threads)
    tune_cpu()  # as in training: subnormals flushed, freed activations kept in the heap
    print(f"torch {torch.__version__}, {args.threads} threads, CPU bf16: {cpu_has_bf16()}"
          + ("" if with_bf16 else " (bf16 not timed: emulated here; --bf16 on times it)"))
    print(f"{'variant':<8}{'params':>12}{'precision':>10}{'train samples/s':>17}"
          f"{'infer crops/s':>15}")
    for v in VARIANTS:
        for bf16 in precisions:
            tr, inf = throughput(v, bf16)
            print(f"{v:<8}{count_parameters(build_model(v)):>12,}{'bf16' if bf16 else 'fp32':>10}"
                  f"{tr:>17,.0f}{inf:>15,.0f}")
    print(f"\npaper network, training at batch {BATCH} (target >= 1,000 samples/s; "
          "Dex-Net 2.0 on a GTX 1080: ~190 samples/s):")
    for bf16 in precisions:
        prec = "bf16" if bf16 else "fp32"
        base, _ = throughput("paper", bf16, plain=True)
        ours, _ = throughput("paper", bf16)
        floor_ms = kernel_floor("paper", bf16)
        print(f"  {prec}: {ours:,.0f} samples/s vs {base:,.0f} with torch's LRN and nn.Linear "
              f"({ours / base:.2f}x); conv + matmul kernels alone {floor_ms:.1f} ms per step "
              f"= at most {BATCH * 1e3 / floor_ms:,.0f} samples/s")
    with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
        dataset = args.dataset or small_dataset(Path(tmp), args.objects)
        base = TrainConfig(epochs=1, threads=args.threads,
                           max_train_samples_per_epoch=args.samples)
        for precision in ("fp32", "bf16") if with_bf16 else ("fp32",):
            r = train(dataclasses.replace(base, precision=precision), dataset,
                      Path(tmp) / f"model_{precision}")
            h = r.history[-1]
            print(f"small, {min(args.samples, r.train_rows)} samples of {dataset}, {precision}: "
                  f"validation accuracy {h['val_accuracy']:.4f}, {h['samples_per_s']:.0f} "
                  "samples/s end to end")


def small_dataset(root: Path, objects: int) -> Path:
    """The default recipe's dataset (configs/default.yaml) of the first ``objects`` procedural
    objects of seed 0, in ``root``."""
    from dexgen.common.config import load_config
    from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
    from dexgen.meshes.procedural import generate_meshes

    t0 = time.perf_counter()
    generate_meshes(root / "meshes", objects, seed=0, workers=2)
    cfg = dataclasses.replace(load_config(DatasetConfig, "configs/default.yaml"),
                              meshes_dir=str(root / "meshes"))
    generate_dataset(cfg, root / "dataset", workers=2)
    print(f"configs/default.yaml's dataset of {objects} procedural objects made in "
          f"{time.perf_counter() - t0:.1f} s")
    return root / "dataset"


if __name__ == "__main__":
    main()
