"""``dexgen show-setup SETUP --out setup.png``: a setup drawn to check it before a long run.

Three panels: the gripper opened, seen along y_G (its jaws, tips and palm, the grasp frame's
closing axis x_G and approach axis z_G) with a sample procedural object at the same scale; the
same from above (along z_G); and a view rendered with the setup's camera, at the middle of its
distance and angle ranges, with the planner's crop window and the opened jaws drawn at a grasp
through the object's centre.
"""

from __future__ import annotations

import argparse
import math
import sys

from dexgen.cli.command import SEED, fail


def _cmd_show_setup(args: argparse.Namespace) -> int:
    from dexgen.common.config import ConfigError
    from dexgen.dataset.setups import load_setup, setup_path

    try:
        setup = load_setup(args.setup)
    except ConfigError as exc:
        return fail("dexgen", str(exc))
    try:
        title = save_setup_picture(setup, args.out, args.seed)
    except OSError as exc:
        return fail("dexgen", f"{args.out}: cannot write the picture ({exc.strerror or exc})")
    sys.stderr.write(f"wrote {args.out}: {title} ({setup_path(args.setup)})\n")
    return 0


def save_setup_picture(setup, path, seed: int = 0) -> str:
    """Draw ``setup`` (a :class:`dexgen.dataset.setups.SetupConfig`) into the PNG ``path``;
    returns the title."""
    import matplotlib
    import numpy as np
    from scipy.spatial import ConvexHull

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon, Rectangle

    from dexgen.grasps.objects import GraspObject
    from dexgen.grasps.project import ProjectionConfig
    from dexgen.hardware.gripper import box_layout
    from dexgen.meshes.intake import canonicalize
    from dexgen.meshes.procedural import generate_object
    from dexgen.scene.state import camera_pose

    g, cam = setup.gripper, setup.camera
    family, raw = generate_object(seed, 0)
    mesh, _ = canonicalize(raw, 0.04)
    fig, axes = plt.subplots(1, 3, figsize=(15, 5))
    for ax, (i, j), name in ((axes[0], (0, 2), "side (along y_G)"),
                             (axes[1], (0, 1), "top (along z_G)")):
        hull = mesh.convex_hull.vertices[:, [i, j]]
        outline = hull[ConvexHull(hull).vertices]
        if j == 2:  # the object hangs below the grasp centre along the approach
            outline = outline * np.array([1.0, -1.0])
        ax.add_patch(Polygon(outline * 1000, closed=True, color="0.8", label=f"{family} object"))
        for part in box_layout(g):
            lo = (part.centre - part.extents / 2)[[i, j]]
            size = part.extents[[i, j]]
            if j == 2:
                lo = np.array([lo[0], -(lo[1] + size[1])])
            ax.add_patch(Rectangle(lo * 1000, *(size * 1000), fill=False,
                                   color="tab:blue" if part.kind == "jaw" else "tab:purple",
                                   lw=2))
        reach = 0.6 * g.max_width * 1000
        ax.plot([0, reach * 1.3], [0, -reach * 1.2 if j == 2 else 0], alpha=0)  # in the frame
        ax.annotate("", (reach, 0), (0, 0), arrowprops={"color": "tab:red", "width": 1.5})
        ax.text(reach, 0, " x_G (closing)", color="tab:red", va="center")
        if j == 2:
            ax.annotate("", (0, -reach), (0, 0), arrowprops={"color": "tab:green", "width": 1.5})
            ax.text(0, -reach, " z_G (approach)", color="tab:green", va="top")
        else:
            ax.text(0, reach * 0.3, " y_G", color="tab:green")
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.set_xlabel("mm")
        ax.set_title(f"gripper {name}: opening {g.max_width * 1000:.0f} mm")
        ax.legend(loc="lower left", fontsize=8)
    # one view with the setup's camera
    obj = GraspObject(mesh)
    X_WO = np.eye(4)
    X_WO[2, 3] = -float(mesh.bounds[0, 2])
    radius, polar = float(np.mean(cam.radius)), float(np.mean(cam.polar))
    X_WC = camera_pose(radius, 0.0, polar)
    intr = cam.intrinsics
    depth, mask = obj.render(X_WO, X_WC, intr)
    ax = axes[2]
    ax.imshow(np.where(depth > 0, depth, np.nan), cmap="viridis")
    rows, cols = np.nonzero(mask)
    proj = ProjectionConfig(crop_window=setup.crop_window)
    if len(rows):
        r, c = rows.mean(), cols.mean()
        z = float(np.median(depth[mask]))
        crop = float(proj.crop_px(intr.fx, np.array([z]))[0])  # the setup's window at z
        half_open = g.max_width / 2 * intr.fx / z
        ax.add_patch(Rectangle((c - crop / 2, r - crop / 2), crop, crop, fill=False,
                               color="white", lw=1.5, label=f"crop {crop:.0f} px"))
        for s in (-1, 1):
            ax.plot([c + s * half_open] * 2, [r - 8, r + 8], color="tab:red", lw=2)
        ax.plot([c - half_open, c + half_open], [r, r], color="tab:red", lw=1,
                label=f"opening at {z:.2f} m: {2 * half_open:.0f} px")
        ax.legend(loc="lower left", fontsize=8)
    ax.set_title(f"camera {intr.width} x {intr.height}, fx {intr.fx:.0f} px, at {radius:.2f} m, "
                 f"{math.degrees(polar):.0f} deg")
    title = (f"setup '{setup.name}': {g.max_width * 1000:.0f} mm gripper, {intr.width} x "
             f"{intr.height} camera at {cam.radius[0]:g}-{cam.radius[1]:g} m")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return title


def register(sub) -> None:
    s = sub.add_parser("show-setup", help="draw a setup's gripper, a sample object and a view "
                                          "of its camera with the crop window")
    s.add_argument("setup", help="a shipped setup (dexnet2, robotiq_d435) or a setup YAML file")
    s.add_argument("--out", required=True, help="PNG file to write")
    s.add_argument("--seed", type=SEED, default=0, help="the sample object's seed")
    s.set_defaults(func=_cmd_show_setup)
