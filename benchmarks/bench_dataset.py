"""Benchmark: dataset generation rate with 1 and 2 workers, the scaling ratio, time by stage.

    python -m benchmarks.bench_dataset [--objects 24]

Both runs generate the same dataset (default config, procedural objects of seed 100) and must
give identical shards.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

from dexgen.common.config import load_config
from dexgen.common.files import sha256_file
from dexgen.dataset.pipeline import STAGES, DatasetConfig, generate_dataset
from dexgen.meshes.procedural import generate_meshes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=24)
    ap.add_argument("--config", default="configs/default.yaml")
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench_dataset_"))
    generate_meshes(root / "meshes", args.objects, seed=100, workers=2)
    cfg = dataclasses.replace(load_config(DatasetConfig, args.config),
                              meshes_dir=str(root / "meshes"))
    rates, manifests = {}, {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        manifests[workers] = generate_dataset(cfg, root / f"w{workers}", workers=workers)
        dt = time.perf_counter() - t0
        rates[workers] = manifests[workers]["datapoints"] / dt * 3600
        print(f"{workers} worker(s): {manifests[workers]['datapoints']} datapoints in {dt:.1f} s "
              f"= {rates[workers]:,.0f} datapoints/hour")
    same = all(sha256_file(root / "w1" / s["file"]) == sha256_file(root / "w2" / s["file"])
               for s in manifests[1]["shards"])
    print(f"scaling 2 workers / 1 worker: {rates[2] / rates[1]:.2f}x (identical shards: {same})")
    stage = manifests[1]["stage_seconds"]
    total = sum(stage.values())
    print("time by stage (1 worker): " + ", ".join(f"{s} {stage[s] / total:.0%}" for s in STAGES))


if __name__ == "__main__":
    main()
