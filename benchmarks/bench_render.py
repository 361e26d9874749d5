"""DepthRenderer.render against the bare embreex call on the same rays, in one run.

A ~10k-face superellipsoid on the table, a 640 x 480 Primesense camera 0.7 m above it looking
down with a small tilt. Times per depth image of

* the bare ``scene.run(origins, directions, output=1)`` on every pixel's ray (float32 arrays
  prepared outside the timer): the least a depth image costs without culling,
* ``DepthRenderer.render`` (what the pipeline calls: rays built and culled to the object's
  projected bounding box, float64 refinement, the analytic table), and the same with culling off,
* the bare call on just the culled rays, to show render's fixed per-image cost (the table and
  the ray set-up over all 640 x 480 pixels),

and the ratios to the bare calls. The calls are interleaved and both the median and the minimum
are printed: on a shared machine the minimum is the steadier number. BLAS / OpenMP pools are
pinned to one thread; embreex's ``run`` loops over the rays on the calling thread (holding the
GIL), which the CPU-time / wall-time ratio shows.

Run: ``python -m benchmarks.bench_render [--repeats 20] [--camera-height 0.7]``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from dexgen.common.transforms import invert, look_at, make_pose, rot_z  # noqa: E402
from dexgen.hardware.camera import Intrinsics  # noqa: E402
from dexgen.scene.render import DepthRenderer  # noqa: E402


def superellipsoid(axes=(0.06, 0.04, 0.035), exponent=0.6, count=(50, 51)) -> trimesh.Trimesh:
    """A boxy superellipsoid (about 10k faces) from a UV sphere: p = a sign(s) |s|^exponent."""
    sphere = trimesh.creation.uv_sphere(radius=1.0, count=count)
    s = sphere.vertices
    vertices = np.asarray(axes) * np.sign(s) * np.abs(s) ** exponent
    return trimesh.Trimesh(vertices, sphere.faces, process=False)


def timed(fns: dict, repeats: int) -> dict:
    """{name: (median, min) wall seconds, median CPU / wall}: the calls interleaved, so that
    load from other processes falls on all of them alike."""
    walls = {name: [] for name in fns}
    ratios = {name: [] for name in fns}
    for fn in fns.values():
        fn()  # warm-up
    for _ in range(repeats):
        for name, fn in fns.items():
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            walls[name].append(wall)
            ratios[name].append(cpu / wall)
    return {name: (statistics.median(walls[name]), min(walls[name]),
                   statistics.median(ratios[name])) for name in fns}


def cast_rays(renderer: DepthRenderer, X_WO, X_WC, intr: Intrinsics):
    """The float32 (origins (n, 3), directions (n, 3)) that ``renderer.render`` hands Embree,
    as contiguous copies (recorded by shadowing its EmbreeMesh's ``intersect`` for one call)."""
    mesh, rays = renderer.scene, []

    def recording(origins, directions):
        rays.append((np.ascontiguousarray(origins), np.ascontiguousarray(directions)))
        return type(mesh).intersect(mesh, origins, directions)

    mesh.intersect = recording
    try:
        renderer.render(X_WO, X_WC, intr)
    finally:
        del mesh.intersect
    return rays[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--camera-height", type=float, default=0.7,
                        help="metres above the table (0.25 fills ~18%% of the image)")
    args = parser.parse_args()

    mesh = superellipsoid()
    intr = Intrinsics()  # Primesense: 640 x 480, f = 525 px
    z_half = mesh.vertices[:, 2].max()
    X_WO = make_pose(rot_z(0.3), [0.0, 0.0, z_half])
    h = args.camera_height
    X_WC = look_at([0.08 * h / 0.7, -0.05 * h / 0.7, h], [0.0, 0.0, 0.0])  # ~8 degrees of tilt

    t0 = time.perf_counter()
    renderer = DepthRenderer(mesh)
    build_s = time.perf_counter() - t0
    depth, mask = renderer.render(X_WO, X_WC, intr)

    full = (0, intr.height, 0, intr.width)
    rect = renderer._cull_rect(invert(X_WC) @ X_WO, intr)

    class Unculled(DepthRenderer):
        def _cull_rect(self, X_CO, intrinsics):
            return full

    unculled = Unculled(renderer.scene)  # the same EmbreeMesh: one BVH
    depth_u, mask_u = unculled.render(X_WO, X_WC, intr)
    assert np.array_equal(depth, depth_u) and np.array_equal(mask, mask_u)
    # The very rays render casts, as contiguous float32 arrays for the bare calls.
    o_cull, d_cull = cast_rays(renderer, X_WO, X_WC, intr)
    o_full, d_full = cast_rays(unculled, X_WO, X_WC, intr)

    scene = renderer.scene.scene  # the bare embreex scene
    times = timed({
        "render": lambda: renderer.render(X_WO, X_WC, intr),
        "raw_cull": lambda: scene.run(o_cull, d_cull, output=1),
        "unculled": lambda: unculled.render(X_WO, X_WC, intr),
        "raw_full": lambda: scene.run(o_full, d_full, output=1),
    }, args.repeats)

    print(f"mesh: {len(mesh.faces)} faces, scene build {build_s * 1e3:.1f} ms; image "
          f"{intr.width}x{intr.height}, {mask.sum()} object pixels ({mask.mean():.1%}); "
          f"culled rectangle rows {rect[0]}:{rect[1]}, cols {rect[2]}:{rect[3]} = "
          f"{len(d_cull)} rays")
    print(f"threads: OMP/OPENBLAS/MKL_NUM_THREADS = {os.environ['OMP_NUM_THREADS']}, "
          f"{len(os.sched_getaffinity(0))} cores available; median CPU/wall: render "
          f"{times['render'][2]:.2f}, raw embreex {times['raw_full'][2]:.2f}")
    print(f"{args.repeats} repeats, interleaved         median ms    min ms")

    def row(label: str, name: str, base: str | None = None) -> None:
        med, low, _ = times[name]
        text = f"{label:34s} {med * 1e3:8.2f}  {low * 1e3:8.2f}"
        if base is not None:
            text += (f"   ratio {med / times[base][0]:.3f} (median), "
                     f"{low / times[base][1]:.3f} (min)")
        print(text)

    row("raw embreex, every pixel's ray", "raw_full")
    row("render", "render", "raw_full")
    row("render, culling off", "unculled", "raw_full")
    row("raw embreex, the culled rays", "raw_cull")
    row("render vs the culled rays", "render", "raw_cull")

if __name__ == "__main__":
    main()
