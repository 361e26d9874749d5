"""Benchmark: MuJoCo grasp trials per second, default and fast protocols, 1 and N workers.

A physics audit of procedural objects (``dexgen.audit.physics_check``, which also fills the convex
decomposition cache) gives the trials; they are then run again, object by object in a process
pool, for each protocol and worker count, and their wall time is printed as trials per second
beside the serial default run of the same trials (the baseline of the same run), with how often
the fast protocol's outcome equals the default's.

    python -m benchmarks.bench_physics [--objects 8] [--grasps 12] [--workers 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from dexgen.audit.physics_check import AuditConfig, physics_check
from dexgen.meshes.intake import load_entry_mesh, read_manifest
from dexgen.meshes.procedural import generate_meshes
from dexgen.physics.trials import PhysicsConfig, mesh_folder_scene


def _trials_job(args) -> list[bool]:
    mesh_dir, entry, trials, cfg = args
    with threadpool_limits(1):
        scene = mesh_folder_scene(mesh_dir, load_entry_mesh(mesh_dir, entry), entry.sha256,
                                  cfg=cfg)
        return [scene.trial(np.array(t["X_WO"]), np.array(t["X_OG"]), t["mu"]).held
                for t in trials]


def run(jobs: list, workers: int) -> tuple[float, list[bool]]:
    t0 = time.perf_counter()
    if workers <= 1:
        held = [_trials_job(j) for j in jobs]
    else:
        with ProcessPoolExecutor(workers) as pool:
            held = list(pool.map(_trials_job, jobs))
    return time.perf_counter() - t0, [h for part in held for h in part]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--grasps", type=int, default=12)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_physics_"))
    generate_meshes(tmp / "meshes", args.objects, seed=100)
    t0 = time.perf_counter()
    physics_check(tmp / "meshes", tmp / "audit", AuditConfig(args.objects, args.grasps),
                  workers=args.workers, pictures=False)
    audit_s = time.perf_counter() - t0
    objects = json.loads((tmp / "audit" / "trials.json").read_text())["objects"]
    entries = {e.id: e for e in read_manifest(tmp / "meshes")}
    n = sum(len(o["trials"]) for o in objects)
    print(f"{n} trials on {len(objects)} objects (audit incl. labels and decomposition: "
          f"{audit_s:.1f} s)")
    base = None
    for protocol in ("default", "fast"):
        cfg = dataclasses.replace(PhysicsConfig(), protocol=protocol)
        jobs = [(str(tmp / "meshes"), entries[o["id"]], o["trials"], cfg) for o in objects]
        for workers in sorted({1, args.workers}):
            wall, held = run(jobs, workers)
            if base is None:
                base, base_held = wall, held
            same = np.mean(np.array(held) == np.array(base_held))
            print(f"{protocol:>8} protocol, {workers} worker(s): {n / wall:6.1f} trials/s "
                  f"({wall / n * workers:.3f} CPU-s per trial; {base / wall:.2f}x the serial "
                  f"default; outcome as the default's on {same:.1%})")


if __name__ == "__main__":
    main()
