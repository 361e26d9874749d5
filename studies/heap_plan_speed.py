"""Planning on a heap's image against planning on one object's: the same model, the same planner,
the images taken in turns (``dexgen snapshot`` with and without ``--scene``), each planned with
its segmask (every object of the heap; the one object).

Run: ``python -m studies.heap_plan_speed MODEL MESH_DIR [--images 12] [--scene pile]
[--objects 5] [--threads 2]``. Prints per kind the median and minimum seconds per plan, the
share of plans found and, for heaps, the share whose centre lies on an object.
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np

log = logging.getLogger("studies.heap_plan_speed")


def main(argv: list[str] | None = None) -> int:
    import torch

    from dexgen.cli.snapshot_cmd import take_heap_snapshot, take_snapshot
    from gqcnn.planner import Planner

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("model")
    p.add_argument("mesh_dir")
    p.add_argument("--images", type=int, default=12)
    p.add_argument("--scene", choices=("pile", "packed", "bin"), default="pile")
    p.add_argument("--objects", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(args.threads)
    planner = Planner(args.model, any_setup=True)
    times: dict[str, list[float]] = {"object": [], "heap": []}
    found = {"object": 0, "heap": 0}
    on_object = 0
    for i in range(args.images):
        single = take_snapshot(args.mesh_dir, seed=i)
        heap = take_heap_snapshot(args.mesh_dir, args.scene, args.objects, seed=i)
        for kind, (depth, mask, intr, _) in (("object", single), ("heap", heap)):
            segmask = mask if mask.dtype == bool else mask >= 0
            t0 = time.perf_counter()
            plan = planner.plan(depth, intr, segmask, seed=i)
            times[kind].append(time.perf_counter() - t0)
            found[kind] += int(plan.found)
            if kind == "heap" and plan.found:
                on_object += int(mask[int(round(plan.row)), int(round(plan.col))] >= 0)
    for kind, t in times.items():
        log.info("%-6s: median %.3f s, min %.3f s per plan, %d of %d found%s", kind,
                 float(np.median(t)), float(np.min(t)), found[kind], args.images,
                 f", {on_object} centred on an object" if kind == "heap" else "")
    log.info("heap / object: median %.2f, min %.2f", np.median(times["heap"]) /
             np.median(times["object"]), np.min(times["heap"]) / np.min(times["object"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
