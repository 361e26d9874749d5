"""Pictures of the physics audit: success against robust epsilon, the confusion matrix, and a
strip of trial frames (approach, closed, lifted, shaken) seen from the side."""

from __future__ import annotations

from itertools import product
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from scipy.spatial import ConvexHull  # noqa: E402

from dexgen.common.stats import wilson_interval  # noqa: E402
from dexgen.hardware.gripper import box_layout  # noqa: E402
from dexgen.physics.trials import PhysicsConfig, mesh_folder_scene  # noqa: E402


def save_audit_plots(objects: list[dict], report: dict, out: Path) -> None:
    """``audit.png``: strict success rate against binned robust epsilon (95 % intervals) with
    the label threshold, and the strict confusion matrix."""
    trials = [t for o in objects for t in o["trials"] if not t["unstable"]]
    eps = np.array([t["robust_epsilon"] for t in trials])
    ok = np.array([t["strict"] for t in trials], bool)
    fig, (ax, cm) = plt.subplots(1, 2, figsize=(10.5, 4.2), constrained_layout=True)
    free = np.array([t["collision_free"] for t in trials], bool)
    if len(eps):
        edges = np.unique(np.quantile(eps, np.linspace(0, 1, 9)))
        for sel_all, name in ((np.ones(len(eps), bool), "all trials"),
                              (free, "collision-free by the label")):
            _binned(ax, eps[sel_all], ok[sel_all], edges, name)
    ax.axvline(report["threshold"], color="grey", ls="--", label="label threshold")
    ax.set_xlabel("robust epsilon (bins of equal count)")
    ax.set_ylabel("held in MuJoCo (strict)")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(loc="lower right")
    ax.set_title(f"{len(trials)} trials on {report['objects']} objects")
    c = report["strict"]["confusion"]
    m = np.array([[c["tp"], c["fp"]], [c["fn"], c["tn"]]])
    cm.imshow(m, cmap="Blues")
    for i, j in product(range(2), range(2)):
        cm.text(j, i, str(m[i, j]), ha="center", va="center", fontsize=14)
    cm.set_xticks([0, 1], ["held", "not held"])
    cm.set_yticks([0, 1], ["label +", "label −"])
    cm.set_title(f"strict agreement {report['strict']['agreement']['value']:.1%}")
    fig.savefig(out / "audit.png", dpi=110)
    plt.close(fig)


def _binned(ax, eps: np.ndarray, ok: np.ndarray, edges: np.ndarray, name: str) -> None:
    """Success rate per epsilon bin (95 % Wilson intervals) as one curve."""
    idx = np.clip(np.searchsorted(edges, eps, side="right") - 1, 0, len(edges) - 2)
    mids, rates, lo, hi = [], [], [], []
    for b in range(len(edges) - 1):
        sel = idx == b
        if not sel.any():
            continue
        k, n = int(ok[sel].sum()), int(sel.sum())
        a, c = wilson_interval(k, n)
        mids.append(float(np.median(eps[sel])))
        rates.append(k / n)
        lo.append(k / n - a)
        hi.append(c - k / n)
    ax.errorbar(mids, rates, yerr=[lo, hi], fmt="o-", capsize=3, label=name)


def _project(points: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(n, 2): the horizontal coordinate along ``h`` and the height."""
    return np.stack([points @ h, points[:, 2]], axis=1)


def draw_frame(ax, mesh, X_WO: np.ndarray, X_WH: np.ndarray, opening: float, gripper,
               h: np.ndarray, title: str) -> None:
    """The object (its triangles) and the gripper's boxes at ``opening`` seen from the side."""
    tri = np.asarray(mesh.vertices) @ X_WO[:3, :3].T + X_WO[:3, 3]
    polys = _project(tri[np.asarray(mesh.faces)].reshape(-1, 3), h).reshape(-1, 3, 2)
    ax.add_collection(PolyCollection(polys, facecolor=(0.55, 0.6, 0.75, 0.5), edgecolor="none"))
    for part in box_layout(gripper, opening):
        corners = part.centre + (np.array(list(product((-1, 1), repeat=3))) * part.extents / 2)
        w = corners @ X_WH[:3, :3].T + X_WH[:3, 3]
        p = _project(w, h)
        hull = p[ConvexHull(p).vertices]
        ax.add_patch(plt.Polygon(hull, facecolor=(0.85, 0.35, 0.2, 0.6), edgecolor="k", lw=0.5))
    ax.axhline(0.0, color="k", lw=1)
    ax.set_title(title, fontsize=8)
    ax.set_aspect("equal")


def save_trial_strip(objects: list[dict], cfg, physics: PhysicsConfig, path: Path,
                     rows: int = 4) -> None:
    """Re-run a few trials (true and false positives and negatives where there are) and draw
    their frames, one trial per row."""
    from dexgen.meshes.intake import load_entry_mesh
    from dexgen.meshes.intake import read_manifest as read_meshes

    trials = [t for o in objects for t in o["trials"] if not t["unstable"]]
    picks = []
    for want_label, want_held in ((True, True), (True, False), (False, True), (False, False)):
        found = [t for t in trials if t["label"] == want_label and
                 t["strict"] == want_held]
        if found:
            picks.append(found[0])
    picks = picks[:rows]
    if not picks:
        return
    entries = {e.id: e for e in read_meshes(cfg.meshes_dir)}
    phases = ("approach", "closed", "lifted", "shaken")
    fig, axes = plt.subplots(len(picks), len(phases), figsize=(11, 2.9 * len(picks)),
                             squeeze=False, constrained_layout=True)
    for row, t in zip(axes, picks):
        entry = entries[t["object"]]
        mesh = load_entry_mesh(cfg.meshes_dir, entry)
        scene = mesh_folder_scene(cfg.meshes_dir, mesh, entry.sha256, cfg.labels.gripper,
                                  physics)
        frames: list = []
        res = scene.trial(np.array(t["X_WO"]), np.array(t["X_OG"]), t["mu"], frames)
        by_phase = {f[0]: f for f in frames}
        X_OG = np.array(t["X_OG"])
        h = (np.array(t["X_WO"])[:3, :3] @ X_OG[:3, 0]) * np.array([1.0, 1.0, 0.0])
        h = h / np.linalg.norm(h) if np.linalg.norm(h) > 1e-9 else np.array([1.0, 0.0, 0.0])
        verdict = ("held" if res.strict else "held, but touched on the way in" if res.held
                   else "not held")
        centre = float(np.array(t["X_WO"])[:3, 3] @ h)
        for ax, phase in zip(row, phases):
            _, X_WO, X_WH, opening = by_phase[phase]
            draw_frame(ax, mesh, X_WO, X_WH, opening, cfg.labels.gripper, h, phase)
            ax.set_xlim(centre - 0.12, centre + 0.12)
            ax.set_ylim(-0.01, 0.25)
            ax.tick_params(labelsize=6)
        row[0].set_ylabel(f"{t['object']}\nε = {t['robust_epsilon']:.4f}, label "
                          f"{'+' if t['label'] else '−'}\n{verdict}", fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)
