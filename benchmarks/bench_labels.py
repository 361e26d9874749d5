"""Benchmark: robust grasp labels and collision checks per second.

Robust labels (25 perturbation samples, two soft contacts, 8 cone faces) on procedural objects,
on one core and on all cores (a process pool over objects), printed beside the same epsilon
values computed one ``scipy.spatial.ConvexHull`` at a time on the same wrench sets in the same
run; then gripper collision checks (table-parallel filter, 5 approach directions, 0.1 m approach
sweep) per second.

    python -m benchmarks.bench_labels [--objects 8] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from scipy.spatial import ConvexHull
from threadpoolctl import threadpool_limits

from dexgen.grasps.antipodal import sample_antipodal
from dexgen.grasps.collision import collision_free
from dexgen.grasps.robust import RobustConfig, contact_wrenches, perturb_grasps, robust_epsilon
from dexgen.hardware.gripper import GripperConfig
from dexgen.meshes.intake import load_entry_mesh, read_manifest
from dexgen.meshes.procedural import generate_meshes
from dexgen.scene.raycast import MeshRayCaster

OPENING = GripperConfig().max_width


def _label_job(args):
    mesh_dir, entry, seed = args
    mesh = load_entry_mesh(mesh_dir, entry)
    caster = MeshRayCaster(mesh)
    rng = np.random.default_rng(seed)
    g = sample_antipodal(mesh, rng, OPENING, caster=caster)
    t0 = time.perf_counter()
    lab = robust_epsilon(caster, g.centers, g.axes, 0.5, OPENING, rng)
    return len(g), time.perf_counter() - t0, lab.robust_epsilon


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--hull-grasps", type=int, default=40, help="grasps for the qhull loop")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="bench_labels_")
    generate_meshes(tmp, args.objects, seed=100)
    entries = read_manifest(tmp)
    jobs = [(tmp, e, i) for i, e in enumerate(entries)]
    with threadpool_limits(1):
        t0 = time.perf_counter()
        serial = [_label_job(j) for j in jobs]
        wall1 = time.perf_counter() - t0
    n_labels = sum(r[0] for r in serial)
    t_robust = sum(r[1] for r in serial)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        par = list(pool.map(_label_job, jobs))
    wall2 = time.perf_counter() - t0
    same = all(np.array_equal(a[2], b[2]) for a, b in zip(serial, par))

    # The same wrench sets, one qhull hull at a time.
    mesh = load_entry_mesh(tmp, entries[0])
    caster = MeshRayCaster(mesh)
    rng = np.random.default_rng(0)
    g = sample_antipodal(mesh, rng, OPENING, caster=caster)
    k = min(args.hull_grasps, len(g))
    cfg = RobustConfig()
    c_s, a_s, mu_s = perturb_grasps(g.centers[:k], g.axes[:k], 0.5, rng, cfg)
    w, idx = contact_wrenches(caster, c_s, a_s, mu_s, OPENING, cfg)
    from dexgen.mechanics.soft_pair import epsilon_soft_pair

    with threadpool_limits(1):
        t0 = time.perf_counter()
        fast = epsilon_soft_pair(w)[0]
        t_fast = time.perf_counter() - t0
        t0 = time.perf_counter()
        plain = []
        for x in w:
            try:
                plain.append(max(0.0, float((-ConvexHull(x.reshape(-1, 6)).equations[:, -1])
                                            .min())))
            except Exception:  # noqa: BLE001 - flat sets: epsilon 0
                plain.append(0.0)
        t_plain = time.perf_counter() - t0
    plain = np.array(plain)
    plain[plain <= 1e-9 * np.abs(w).max()] = 0.0
    hulls_per_label = cfg.num_samples + 1
    print(f"objects: {len(entries)}, grasps (robust labels): {n_labels}, "
          f"{cfg.num_samples} samples each")
    print(f"robust labels, 1 core        : {n_labels / t_robust:8.0f} labels/s "
          f"(wall incl. sampling {wall1:.2f} s)")
    print(f"robust labels, {args.workers} workers     : {n_labels / wall2:8.0f} labels/s "
          f"(wall {wall2:.2f} s, identical to serial: {same})")
    print(f"same epsilons, ConvexHull one at a time: {len(w)} hulls in {t_plain:.2f} s = "
          f"{len(w) / t_plain / hulls_per_label:6.1f} labels/s "
          f"(fast path on them: {len(w) / t_fast / hulls_per_label:.0f} labels/s)")
    print(f"max |fast - ConvexHull| over {len(w)} perturbed grasps: "
          f"{np.abs(fast - plain).max():.2e}")

    gripper = GripperConfig()
    checks = 0
    t0 = time.perf_counter()
    for e in entries:
        m = load_entry_mesh(tmp, e)
        gr = sample_antipodal(m, np.random.default_rng(1), OPENING)
        for X_WO in e.stable_poses[:4]:
            par_mask, _ = collision_free(m, X_WO, gr.centers, gr.axes, gripper)
            checks += int(par_mask.sum())
    dt = time.perf_counter() - t0
    print(f"collision checks (5 approaches, 0.1 m sweep, fcl): {checks / dt:8.0f} grasp-poses/s "
          f"({checks} table-parallel grasp-poses in {dt:.2f} s)")


if __name__ == "__main__":
    main()
