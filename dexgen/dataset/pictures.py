"""Pictures a person would rather look at than read: states, grasps."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dexgen.common.files import atomic_path  # noqa: E402
from dexgen.dataset.shards import HAND_POSE  # noqa: E402


def save_figure(fig, path: str | Path, dpi: int) -> None:
    """Write ``fig`` as a PNG to ``path`` atomically (a killed run leaves no half picture) and
    close it."""
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    except OSError as exc:  # named by the picture's path, not its temporary name
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
    finally:
        plt.close(fig)


def save_state_picture(depth: np.ndarray, mask: np.ndarray, title: str, path: str | Path) -> None:
    """Depth image (H, W) metres and object mask (H, W) side by side, with a title."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), constrained_layout=True)
    valid = depth > 0
    lo, hi = (np.percentile(depth[valid], [1, 99]) if valid.any() else (0.0, 1.0))
    im = axes[0].imshow(np.where(valid, depth, np.nan), cmap="viridis_r", vmin=lo, vmax=hi)
    fig.colorbar(im, ax=axes[0], label="depth (m)")
    axes[0].set_title("depth")
    axes[1].imshow(mask, cmap="gray")
    axes[1].set_title(f"object mask ({int(mask.sum())} px)")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=9)
    save_figure(fig, path, 110)


def save_grasps_picture(mesh, points: np.ndarray, quality: np.ndarray, title: str,
                        path: str | Path, vmax: float | None = None) -> None:
    """The mesh with its grasps (contact pairs (G, 2, 3)) as lines coloured by ``quality`` (G,),
    from two viewpoints."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    fig = plt.figure(figsize=(11, 5.2), constrained_layout=True)
    vmax = vmax or (float(np.max(quality)) if len(quality) and np.max(quality) > 0 else 1.0)
    cmap = plt.get_cmap("plasma")
    tri = np.asarray(mesh.vertices)[np.asarray(mesh.faces)]
    ext = float(np.abs(mesh.vertices).max()) * 1.1
    for k, (elev, azim) in enumerate([(25, 35), (80, -60)]):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.add_collection3d(Poly3DCollection(tri, facecolor=(0.75, 0.75, 0.8, 0.25),
                                             edgecolor=(0.4, 0.4, 0.45, 0.08), linewidths=0.2))
        if len(points):
            order = np.argsort(quality)
            seg = np.asarray(points)[order]
            colors = cmap(np.clip(np.asarray(quality)[order] / vmax, 0, 1))
            ax.add_collection3d(Line3DCollection(seg, colors=colors, linewidths=1.4))
            ax.scatter(*seg.reshape(-1, 3).T, c=np.repeat(colors, 2, axis=0), s=4)
        for setter in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
            setter(-ext, ext)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x (m)", fontsize=7)
        ax.set_ylabel("y (m)", fontsize=7)
        ax.set_zlabel("z (m)", fontsize=7)
        ax.tick_params(labelsize=6)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, vmax))
    fig.colorbar(sm, ax=fig.axes, shrink=0.7, label="robust epsilon")
    fig.suptitle("\n".join(textwrap.wrap(title, 140)), fontsize=9)
    save_figure(fig, path, 110)


def save_dataset_picture(crops: np.ndarray, hand_poses: np.ndarray, quality: np.ndarray,
                         positive: np.ndarray, view_depth: np.ndarray,
                         view_poses: np.ndarray, view_positive: np.ndarray,
                         crop_scale: float | np.ndarray, title: str, path: str | Path) -> None:
    """A grid of datapoints (crops (n, s, s, 1) with the grasp drawn, label and quality) and one
    rendered view with all its projected grasps (hand_poses rows of that image); crop_scale:
    crop pixels per image pixel, one or (n,) (metric crops)."""
    n = len(crops)
    cols = 8
    rows = max(1, int(np.ceil(n / cols)))
    fig = plt.figure(figsize=(17, max(4.8, 1.45 * rows + 0.6)), constrained_layout=True)
    grid = fig.add_gridspec(rows, cols + 6)
    s = crops.shape[1]
    for k in range(n):
        ax = fig.add_subplot(grid[k // cols, k % cols])
        ax.imshow(crops[k, :, :, 0], cmap="gray_r")
        half = 0.5 * hand_poses[k, HAND_POSE["width_px"]] * np.broadcast_to(crop_scale, (n,))[k]
        mid = (s - 1) / 2
        color = "lime" if positive[k] else "red"
        ax.plot([mid - half, mid + half], [mid, mid], color=color, lw=1.5)
        ax.plot([mid - half, mid + half], [mid, mid], "|", color=color, ms=6)
        ax.set_title(f"{'+' if positive[k] else '-'} {quality[k]:.3f}", fontsize=7, color=color)
        ax.set_xticks([])
        ax.set_yticks([])
    ax = fig.add_subplot(grid[:, cols:])
    valid = view_depth > 0
    lo, hi = (np.percentile(view_depth[valid], [1, 99]) if valid.any() else (0, 1))
    ax.imshow(np.where(valid, view_depth, np.nan), cmap="gray_r", vmin=lo, vmax=hi)
    col = {name: view_poses[:, i] for name, i in HAND_POSE.items()}
    for r, c, a, w, pos in zip(col["row"], col["col"], col["angle"], col["width_px"],
                               view_positive):
        dx, dy = 0.5 * w * np.cos(a), 0.5 * w * np.sin(a)
        ax.plot([c - dx, c + dx], [r - dy, r + dy], color="lime" if pos else "red", lw=1)
        ax.plot(c, r, ".", color="yellow", ms=3)
    if len(view_poses):
        r0, c0 = np.median(col["row"]), np.median(col["col"])
        ax.set_xlim(c0 - 90, c0 + 90)
        ax.set_ylim(r0 + 90, r0 - 90)
    ax.set_title(f"one view, {len(view_poses)} projected grasps (green: positive)", fontsize=9)
    fig.suptitle(title, fontsize=10)
    save_figure(fig, path, 100)
