"""``dexgen show-scene MESH_DIR --out heap.png``: a heap settled in MuJoCo, drawn.

Three panels: the settled objects from above (each object's faces projected onto the table,
shaded by height, in its own colour), the depth image of the setup's camera looking straight
down from the middle of its distance range (the part that holds the heap), and the instance mask
(the object seen at each pixel, in the same colours). Needs the physics extra (MuJoCo, CoACD).
"""

from __future__ import annotations

import argparse
import sys

from dexgen.cli.command import SEED, fail, int_in


def save_scene_picture(meshes, heap, depth, instance, ids, path, title: str) -> None:
    """Draw a settled heap (its ``meshes`` at ``heap.X_WO``), its ``depth`` (H, W) and
    ``instance`` (H, W) images into the PNG ``path``."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    from dexgen.common.transforms import transform_points

    colours = plt.get_cmap("tab10")
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.2))
    ax = axes[0]
    polys, shades = [], []
    for k, (m, X) in enumerate(zip(meshes, heap.X_WO)):
        p_W = transform_points(X, np.asarray(m.vertices))
        tri = p_W[m.faces]
        order = np.argsort(tri[:, :, 2].mean(axis=1))  # lowest first: the top faces drawn last
        base = np.array(colours(k % 10)[:3])
        for f in order:
            polys.append(tri[f, :, :2] * 1000)
            h = float(np.clip(tri[f, :, 2].mean() / 0.08, 0.0, 1.0))
            shades.append((*(base * (0.45 + 0.55 * h)), 1.0))
    ax.add_collection(PolyCollection(polys, facecolors=shades, edgecolors="none"))
    half = 1000 * heap_workspace_half(heap, meshes)
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(f"settled {heap.kind}: {len(heap)} objects from above")
    for k, X in enumerate(heap.X_WO):
        ax.text(X[0, 3] * 1000, X[1, 3] * 1000, str(k), ha="center", va="center",
                fontsize=9, color="white", weight="bold")
    # The panels show the heap's part of the image, with a margin.
    rows, cols = np.nonzero(instance >= 0)
    if len(rows):
        r0, c0 = max(rows.min() - 30, 0), max(cols.min() - 30, 0)
        depth, instance = depth[r0:rows.max() + 31, c0:cols.max() + 31], \
            instance[r0:rows.max() + 31, c0:cols.max() + 31]
    seen = depth[depth > 0]
    im = axes[1].imshow(depth, cmap="viridis", vmin=seen.min() if seen.size else 0,
                        vmax=seen.max() if seen.size else 1)
    fig.colorbar(im, ax=axes[1], fraction=0.035, label="depth (m)")
    axes[1].set_title("depth image (the heap's part)")
    shown = np.ones((*instance.shape, 3))
    for k in range(len(heap)):
        shown[instance == k] = colours(k % 10)[:3]
    axes[2].imshow(shown)
    axes[2].set_title("instance mask: " + ", ".join(f"{k} {n}" for k, n in enumerate(ids))
                      if len(ids) <= 4 else "instance mask (colours as on the left)", fontsize=8)
    for a in axes[1:]:
        a.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def heap_workspace_half(heap, meshes) -> float:
    """Half the side (m) of the square the top view shows: the objects with a margin."""
    import numpy as np

    from dexgen.common.transforms import transform_points

    reach = max(float(np.abs(transform_points(X, np.asarray(m.vertices))[:, :2]).max())
                for m, X in zip(meshes, heap.X_WO))
    return max(0.08, 1.1 * reach)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from dexgen.common.config import ConfigError
    from dexgen.common.transforms import make_pose
    from dexgen.dataset.setups import load_setup
    from dexgen.meshes.intake import load_entry_mesh, read_manifest
    from dexgen.physics.trials import require_physics
    from dexgen.scene.heap import HeapConfig, HeapRenderer, sample_heap

    try:
        require_physics()
        setup = load_setup(args.setup)
        entries = read_manifest(args.mesh_dir)
        cfg = HeapConfig(kind=args.kind, objects=args.objects)
        heap = sample_heap(np.random.default_rng(args.seed), args.mesh_dir, entries, cfg)
    except (ConfigError, FileNotFoundError, ValueError, ImportError) as exc:
        return fail("dexgen", str(exc))
    meshes = [load_entry_mesh(args.mesh_dir, entries[i]) for i in heap.object_indices]
    ids = [entries[i].id for i in heap.object_indices]
    cam = setup.camera
    height = 0.5 * (cam.radius[0] + cam.radius[1])
    # Straight down, image right along +x and image up along +y, as the top view.
    X_WC = make_pose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, height])
    depth, instance = HeapRenderer(meshes, heap.X_WO).render(X_WC, cam.intrinsics)
    title = (f"{args.mesh_dir}: a {args.kind} of {args.objects} objects, seed {args.seed} "
             f"({len(heap.removed)} left the {cfg.workspace:.2f} m workspace); camera "
             f"{height:.2f} m above the table")
    try:
        save_scene_picture(meshes, heap, depth, instance, ids, args.out, title)
    except OSError as exc:
        return fail("dexgen", f"{args.out}: cannot write the picture ({exc.strerror or exc})")
    sys.stderr.write(f"wrote {args.out}: {len(heap)} objects settled "
                     f"({', '.join(ids)}), {len(heap.removed)} removed\n")
    return 0


def register(sub) -> None:
    s = sub.add_parser("show-scene", help="a heap of objects settled in MuJoCo, its depth image "
                       "and instance mask, drawn (extra [physics])")
    s.add_argument("mesh_dir", help="a mesh folder (dexgen meshes import/generate)")
    s.add_argument("--out", required=True, help="the PNG to write")
    s.add_argument("--kind", choices=("pile", "packed", "bin"), default="pile",
                   help="dropped from a lifted box (default), standing apart, or in a bin")
    s.add_argument("--objects", type=int_in(1, 25), default=5)
    s.add_argument("--seed", type=SEED, default=0)
    s.add_argument("--setup", default="dexnet2", metavar="NAME_OR_FILE",
                   help="the camera: a shipped setup or a setup YAML file (default dexnet2)")
    s.set_defaults(func=run)
