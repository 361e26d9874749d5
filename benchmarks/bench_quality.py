"""Benchmark: exact Ferrari-Canny epsilon of two-soft-contact grasps.

Compares, on realistic near-antipodal grasps (m = 8 cone faces, mu = 0.5, torsion gamma, torque
scaling 1 / 0.03 about the object centre, contacts on an object of about 3 cm radius):

(a) a plain per-grasp loop calling scipy's ConvexHull on the 32 primitive wrenches (on a subset),
(b) :func:`dexgen.mechanics.soft_pair.epsilon_soft_pair` on one core,
(c) :func:`dexgen.mechanics.soft_pair.epsilon_soft_pair_parallel` on all cores (pool start-up
    included; the platform's default start method, and again with ``spawn``),

and prints evaluations per second, the speed-ups, the fraction of grasps on the fast path and the
largest difference from the plain loop. BLAS is pinned to one thread for (a) and (b).

Run as ``python -m benchmarks.bench_quality [--n 20000] [--subset 2000] [--workers N]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from scipy.spatial import ConvexHull, QhullError
from threadpoolctl import threadpool_limits

from dexgen.mechanics.contacts import ContactModel, primitive_wrenches
from dexgen.mechanics.hull import FC_TOL
from dexgen.mechanics.soft_pair import epsilon_soft_pair, epsilon_soft_pair_parallel


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def realistic_grasps(
    n: int,
    seed: int = 0,
    m: int = 8,
    mu: float = 0.5,
    gamma: float = 0.005,
    radius: float = 0.03,
    normal_noise: float = 0.25,
) -> np.ndarray:
    """Primitive wrenches (n, 2, 2m, 6) of roughly antipodal two-soft-contact grasps.

    The object centre (the torque origin) is random in a 10 cm box; the contacts sit at about
    ``radius`` on either side of it along a random axis, with 5 mm position noise, and their
    inward normals are the axis perturbed by Gaussian noise of ``normal_noise`` (per component).
    """
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-0.05, 0.05, size=(n, 3))
    axis = _unit(rng.normal(size=(n, 3)))
    r = radius * rng.uniform(0.7, 1.3, size=(n, 2, 1))
    points = (
        centre[:, None] + np.stack([axis, -axis], 1) * r + rng.normal(scale=0.005, size=(n, 2, 3))
    )
    normals = _unit(np.stack([-axis, axis], 1) + normal_noise * rng.normal(size=(n, 2, 3)))
    model = ContactModel(kind="soft", num_cone_faces=m, torsion=gamma)
    return primitive_wrenches(
        points, normals, mu, model, torque_origin=centre, torque_scaling=1.0 / radius
    )


def plain_loop(wrenches: np.ndarray) -> np.ndarray:
    """Epsilon by one scipy ConvexHull per grasp: ``-equations[:, -1].min()``, 0 if not closed."""
    out = np.zeros(len(wrenches))
    for i, w in enumerate(wrenches):
        pts = w.reshape(-1, w.shape[-1])
        try:
            d = float((-ConvexHull(pts).equations[:, -1]).min())
        except QhullError:
            continue
        tol = FC_TOL * float(np.linalg.norm(pts, axis=1).max())
        out[i] = d if d > tol else 0.0
    return out


def _rate(count: int, seconds: float) -> float:
    return count / max(seconds, 1e-12)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20_000, help="grasps for (b) and (c)")
    parser.add_argument("--subset", type=int, default=2_000, help="grasps for the plain loop (a)")
    parser.add_argument("--workers", type=int, default=None, help="processes for (c)")
    parser.add_argument("--gamma", type=float, default=0.005, help="torsion coefficient (m)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    workers = args.workers or os.cpu_count() or 1

    wrenches = realistic_grasps(args.n, seed=args.seed, gamma=args.gamma)
    sub = wrenches[: min(args.subset, args.n)]
    print(f"grasps: {args.n} (plain-loop subset {len(sub)}), m = 8, mu = 0.5, gamma = {args.gamma}")

    with threadpool_limits(1):
        t0 = time.perf_counter()
        eps_plain = plain_loop(sub)
        t_a = time.perf_counter() - t0

        t0 = time.perf_counter()
        eps, closure, fast = epsilon_soft_pair(wrenches)
        t_b = time.perf_counter() - t0

    t0 = time.perf_counter()
    par = epsilon_soft_pair_parallel(wrenches, workers=workers)
    t_c = time.perf_counter() - t0
    t0 = time.perf_counter()
    par_spawn = epsilon_soft_pair_parallel(wrenches, workers=workers, start_method="spawn")
    t_s = time.perf_counter() - t0

    rate_a, rate_b, rate_c = _rate(len(sub), t_a), _rate(args.n, t_b), _rate(args.n, t_c)
    diff = float(np.abs(eps[: len(sub)] - eps_plain).max()) if len(sub) else 0.0
    same = all(
        np.array_equal(x, y) for res in (par, par_spawn) for x, y in zip((eps, closure, fast), res)
    )
    print(f"(a) plain ConvexHull loop, 1 core : {rate_a:10.0f} evals/s ({t_a:.2f} s)")
    print(f"(b) epsilon_soft_pair, 1 core     : {rate_b:10.0f} evals/s ({t_b:.2f} s)")
    print(f"{f'(c) parallel, {workers} workers':34s}: {rate_c:10.0f} evals/s ({t_c:.2f} s)")
    print(f"    same with spawn start-up      : {_rate(args.n, t_s):10.0f} evals/s ({t_s:.2f} s)")
    print(f"speed-up (b)/(a): {rate_b / rate_a:.1f}x, (c)/(a): {rate_c / rate_a:.1f}x")
    print(f"fast path: {fast.mean():.4f} of grasps; force closure: {closure.mean():.4f}")
    print(f"max |eps - plain loop| on the subset: {diff:.3e}")
    print(f"parallel identical to serial: {same}")


if __name__ == "__main__":
    main()
