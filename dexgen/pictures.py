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
