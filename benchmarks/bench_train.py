"""Benchmark: GQ-CNN training samples/s and inference crops/s on this CPU, fp32 and bf16.

    python -m benchmarks.bench_train [--threads 2] [--dataset data/datasets/default]

For every variant: SGD steps (batch 64, the training recipe) and batched inference (batch 512)
on random inputs, with fp32 and with bf16 autocast. With ``--dataset``, also trains the small
network for one short epoch in fp32 and in bf16 from the same seed and prints both validation
accuracies, the check behind ``precision: auto``.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import torch

from gqcnn.model import VARIANTS, build_model, count_parameters
from gqcnn.train import TrainConfig, cpu_has_bf16, train


def _rate(fn, n: int, warm: int = 3, reps: int = 10) -> float:
    for _ in range(warm):
        fn()
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return n * reps / (time.perf_counter() - t0)


def throughput(variant: str, bf16: bool) -> tuple[float, float]:
    torch.manual_seed(0)
    m = build_model(variant).to(memory_format=torch.channels_last)
    opt = torch.optim.SGD(m.parameters(), lr=0.01, momentum=0.9, weight_decay=5e-4, fused=True)
    x = torch.randn(64, 1, 32, 32).contiguous(memory_format=torch.channels_last)
    z, y = torch.randn(64, 1), torch.randint(0, 2, (64,))

    def step():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = torch.nn.functional.cross_entropy(m(x, z).float(), y)
        opt.zero_grad()
        loss.backward()
        opt.step()

    xi = torch.randn(512, 1, 32, 32).contiguous(memory_format=torch.channels_last)
    zi = torch.randn(512, 1)

    @torch.inference_mode()
    def infer():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            m(xi, zi)

    return _rate(step, 64), _rate(infer, 512, warm=2, reps=5)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--dataset", default=None)
    ap.add_argument("--samples", type=int, default=40_000)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.set_flush_denormal(True)  # as in training: subnormals slow CPU kernels down
    print(f"torch {torch.__version__}, {args.threads} threads, CPU bf16: {cpu_has_bf16()}")
    print(f"{'variant':<8}{'params':>12}{'precision':>10}{'train samples/s':>17}"
          f"{'infer crops/s':>15}")
    for v in VARIANTS:
        for bf16 in (False, True):
            tr, inf = throughput(v, bf16)
            print(f"{v:<8}{count_parameters(build_model(v)):>12,}{'bf16' if bf16 else 'fp32':>10}"
                  f"{tr:>17,.0f}{inf:>15,.0f}")
    if args.dataset and Path(args.dataset).exists():
        base = TrainConfig(epochs=1, threads=args.threads,
                           max_train_samples_per_epoch=args.samples)
        for precision in ("fp32", "bf16"):
            with tempfile.TemporaryDirectory() as tmp:
                r = train(dataclasses.replace(base, precision=precision), args.dataset, tmp)
            h = r["history"][-1]
            print(f"small, {args.samples} samples, {precision}: validation accuracy "
                  f"{h['val_accuracy']:.4f}, {h['samples_per_s']:.0f} samples/s end to end")


if __name__ == "__main__":
    main()
