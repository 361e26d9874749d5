"""Benchmark: the cost of the on-policy rows (the image sampler's candidates, labelled on the
mesh) by ``per_view``, ``views_per_pose``, the sampler's ``max_clearance_tests`` and
``max_pairs`` and ``noise_window``, beside the mesh-sampled rows alone, measured in one run on
the same objects.

    python -m benchmarks.bench_on_policy [--objects 12] [--meshes DIR]

Each line: the seconds of the ``on_policy`` stage and of the rest of ``generate_unit`` on the
first N objects (one process), and the rows made. The last line is the default dataset's
(configs/default.yaml). The objects are the first N procedural objects of seed 0 (those of
``data/meshes/train``), made in a temporary folder unless ``--meshes`` names a mesh folder.
"""

from __future__ import annotations

import argparse
import tempfile
import time

from dexgen.common.config import with_overrides
from dexgen.dataset.unit import DatasetConfig, generate_unit
from dexgen.meshes.intake import read_manifest
from dexgen.meshes.procedural import generate_meshes

#: (per_view, views_per_pose, max_clearance_tests, max_pairs, noise_window)
VARIANTS = ((0, 1, 2000, 100_000, False), (5, 1, 2000, 100_000, False),
            (5, 1, 200, 100_000, False), (10, 1, 2000, 100_000, False),
            (10, 1, 200, 100_000, False), (10, 3, 200, 100_000, False),
            (10, 3, 200, 100_000, True), (10, 3, 200, 20_000, True))


def measure(meshes: str, count: int) -> None:
    """Print the table on the first ``count`` objects of the mesh folder ``meshes``."""
    entries = read_manifest(meshes)[:count]
    print(f"{'per_view':>8} {'views':>5} {'max_tests':>9} {'max_pairs':>9} {'window':>6} "
          f"{'on-policy s':>11} {'other s':>8} {'rows':>6} {'image rows':>10}")
    base_rows = None
    for per_view, views, tests, pairs, window in VARIANTS:
        cfg = with_overrides(DatasetConfig(), {"on_policy": {
            "per_view": per_view, "views_per_pose": views, "noise_window": window,
            "sampler": {"max_clearance_tests": tests, "max_pairs": pairs}}})
        on, rest, rows = 0.0, 0.0, 0
        for i, e in enumerate(entries):
            t0 = time.perf_counter()
            unit = generate_unit(meshes, e, i, cfg)
            total = time.perf_counter() - t0
            on += unit.timings["on_policy"]
            rest += total - unit.timings["on_policy"]
            rows += len(unit)
        base_rows = rows if base_rows is None else base_rows
        print(f"{per_view:>8} {views:>5} {tests:>9} {pairs:>9} {str(window):>6} {on:>11.2f} "
              f"{rest:>8.2f} {rows:>6} {rows - base_rows:>10}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=12)
    ap.add_argument("--meshes", default=None, help="a mesh folder (default: made here)")
    args = ap.parse_args()
    if args.meshes is not None:
        measure(args.meshes, args.objects)
        return
    with tempfile.TemporaryDirectory(prefix="bench_on_policy_") as tmp:
        t0 = time.perf_counter()
        generate_meshes(tmp, args.objects, seed=0, workers=2)
        print(f"{args.objects} procedural objects of seed 0 made in "
              f"{time.perf_counter() - t0:.1f} s")
        measure(tmp, args.objects)


if __name__ == "__main__":
    main()
