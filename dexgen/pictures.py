"""Pictures a person would rather look at than read: states, grasps."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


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
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
    fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)
