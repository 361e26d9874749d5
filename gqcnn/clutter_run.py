"""The clutter-removal runs (:mod:`gqcnn.clutter`): rounds in worker processes, every policy on
the same heaps, the report."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from gqcnn.clutter import GALLERY_STEPS, OUTCOMES, ClutterBench, RoundResult
from gqcnn.clutter_report import ORACLE_TRIES, POLICIES, rates

_BENCH: tuple[ClutterBench, int] | None = None


def _start_worker(args: tuple, seed: int) -> None:
    """Pool initializer: one torch thread and this process's own bench."""
    import torch

    from gqcnn.cpu import tune_cpu

    global _BENCH
    torch.set_num_threads(1)
    tune_cpu()
    _BENCH = (ClutterBench(*args), seed)


def _worker_round(r: int) -> dict[str, RoundResult]:
    bench, seed = _BENCH
    return bench.round(r, seed)


def run_clutter(model_dir, mesh_dir, scene, rounds: int, seed: int = 0, names=POLICIES,
                max_failures: int = 2, workers: int = 1, oracle_tries: int = ORACLE_TRIES,
                models: dict | None = None, min_q: float = 0.0) -> tuple[dict, list]:
    """``rounds`` rounds of clutter removal per policy on heaps of ``mesh_dir`` drawn by
    ``scene`` (:class:`dexgen.scene.heap.HeapConfig`), in ``workers`` processes (the same
    report whatever their number); every policy clears the same heaps; ``models``: the
    model folders of the extra policies run (``{"volumetric": DIR, "dense": DIR}``); ``min_q``
    the scoring policies' threshold (:class:`gqcnn.clutter.ClutterBench`). Returns
    the report ({"policies": {name: rates + "rounds_table"}, ...}) and the gallery's steps
    (the GQ-CNN's first steps: dicts with depth, X_WG, object, held)."""
    import torch

    from dexgen.common.progress import progress_bar
    from dexgen.common.workers import process_pool
    from gqcnn.cpu import tune_cpu

    t_start = time.perf_counter()
    tune_cpu()
    from dexgen.meshes.intake import read_manifest
    from gqcnn.held_out import HeldOutError, check_held_out

    try:
        near = check_held_out(model_dir, read_manifest(mesh_dir), mesh_dir)
        for extra in (models or {}).values():
            near += check_held_out(extra, read_manifest(mesh_dir), mesh_dir)
    except HeldOutError as exc:
        raise ValueError(f"refusing to clear heaps of {mesh_dir}: {exc}") from None
    models = {k: str(v) for k, v in (models or {}).items()}
    args = (str(model_dir), str(mesh_dir), scene, tuple(names), oracle_tries, max_failures,
            models, min_q)
    bench = ClutterBench(*args)  # loads and checks everything up front
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in every worker: plans identical whatever the worker count
    results: dict[str, list[RoundResult]] = {n: [] for n in bench.policies}
    pool = process_pool(workers, _start_worker, (args, seed)) if workers > 1 else None
    rounds_iter = pool.map(_worker_round, range(rounds)) if pool else (
        bench.round(r, seed) for r in range(rounds))
    gallery: list[dict] = []
    try:
        with progress_bar(rounds, "clutter", "round") as bar:
            for by_policy in rounds_iter:
                for name, res in by_policy.items():
                    results[name].append(res)
                    if name == "gqcnn":
                        gallery += [s | {"round": len(results[name]) - 1, "step": i}
                                    for i, s in enumerate(res.steps) if "depth" in s]
                bar.update(1)
                bar.set_postfix(**{n: f"{rates(v)['gsr']:.0%}" for n, v in results.items()})
    finally:
        torch.set_num_threads(threads)
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    out = {}
    for name, rs in results.items():
        seconds = [s["seconds"] for r in rs for s in r.steps]
        hows = [s["outcome"] for r in rs for s in r.steps]
        out[name] = rates(rs) | {
            "plan_seconds_median": float(np.median(seconds)) if seconds else None,
            "outcomes": {o: hows.count(o) for o in OUTCOMES},
            "rounds_table": [r.row() for r in rs]}
    report = {"scene": dataclasses.asdict(scene), "rounds": rounds, "seed": seed,
              "model": str(model_dir), "meshes": str(mesh_dir), "workers": workers,
              "volume_model": models.get("volumetric"), "dense_model": models.get("dense"),
              "max_failures": max_failures, "oracle_tries": oracle_tries, "min_q": min_q,
              "camera": bench.intr.to_dict(), "X_WC": bench.X_WC.tolist(),
              "opening": bench.labels.gripper.max_width,
              "near_duplicates": near, "seconds": time.perf_counter() - t_start,
              "policies": out}
    return report, gallery[:GALLERY_STEPS]
