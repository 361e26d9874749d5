"""Benchmark: the cost of the on-policy rows (the image sampler's candidates, labelled on the
mesh) by ``per_view`` and the sampler's ``max_clearance_tests``, beside the mesh-sampled rows
alone, measured in one run on the same objects.

    python -m benchmarks.bench_on_policy [--objects 12] [--meshes data/meshes/train]

Each line: the seconds of the ``on_policy`` stage and of the rest of ``generate_unit`` on the
first N objects (one process), and the rows made. The default dataset config uses per_view 10
and max_clearance_tests 200.
"""

from __future__ import annotations

import argparse
import time

from dexgen.config import with_overrides
from dexgen.meshes import read_manifest
from dexgen.unit import DatasetConfig, generate_unit

VARIANTS = ((0, 2000), (5, 2000), (5, 300), (5, 200), (5, 100), (10, 2000), (10, 200))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=12)
    ap.add_argument("--meshes", default="data/meshes/train")
    args = ap.parse_args()
    entries = read_manifest(args.meshes)[: args.objects]
    print(f"{'per_view':>8} {'max_tests':>9} {'on-policy s':>11} {'other s':>8} {'rows':>6} "
          f"{'image rows':>10}")
    base_rows = None
    for per_view, tests in VARIANTS:
        cfg = with_overrides(DatasetConfig(), {"on_policy": {
            "per_view": per_view, "sampler": {"max_clearance_tests": tests}}})
        on, rest, rows = 0.0, 0.0, 0
        for i, e in enumerate(entries):
            t0 = time.perf_counter()
            unit = generate_unit(args.meshes, e, i, cfg)
            total = time.perf_counter() - t0
            on += unit.timings["on_policy"]
            rest += total - unit.timings["on_policy"]
            rows += len(unit)
        base_rows = rows if base_rows is None else base_rows
        print(f"{per_view:>8} {tests:>9} {on:>11.2f} {rest:>8.2f} {rows:>6} "
              f"{rows - base_rows:>10}")


if __name__ == "__main__":
    main()
