"""The MuJoCo settle check of a mesh's stable poses (``dexgen meshes import|generate
--settle-check``, extra [physics]): a pose that turns more than the physics config's
``unstable_deg`` when released on the table is dropped from the manifest entry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh


class NoStandingPose(ValueError):
    """None of a mesh's stable poses stands when released in MuJoCo."""


def settle_check_entry(entry: dict, out_dir: str | Path) -> dict:
    """A manifest entry with the stable poses that stand when released in MuJoCo: each pose's
    settling rotation in ``settle_deg``, the others dropped (counted in ``unstable_poses``).
    Raises :class:`NoStandingPose` when none stands."""
    from dexgen.physics.trials import PhysicsConfig, mesh_folder_scene

    cfg = PhysicsConfig()
    out = Path(out_dir)
    mesh = trimesh.load(str(out / entry["file"]), force="mesh", process=False)
    scene = mesh_folder_scene(out, mesh, entry["sha256"], cfg=cfg)
    poses = np.asarray(entry["stable_poses"], dtype=np.float64).reshape(-1, 4, 4)
    angles = np.array([scene.settle(X, 0.5)[1] for X in poses])
    keep = angles <= cfg.unstable_deg
    if not keep.any():
        raise NoStandingPose(f"none of its {len(poses)} stable poses stands in MuJoCo (settling "
                        f"rotations {np.round(angles, 1).tolist()} deg > {cfg.unstable_deg})")
    probs = np.asarray(entry["stable_probabilities"])[keep]
    return {**entry, "stable_poses": poses[keep].tolist(), "stable_probabilities": probs.tolist(),
            "num_stable_poses": int(keep.sum()), "settle_deg": angles[keep].tolist(),
            "unstable_poses": int((~keep).sum())}


def settle_checked(job, out_dir: str, args) -> tuple[dict | None, dict | None]:
    """``job(args)`` followed by :func:`settle_check_entry` (one bad mesh is one rejection)."""
    ok, bad = job(args)
    if ok is None:
        return ok, bad
    try:
        return settle_check_entry(ok, out_dir), None
    except NoStandingPose as exc:
        return None, {"source": ok["source"], "reason": str(exc)}
