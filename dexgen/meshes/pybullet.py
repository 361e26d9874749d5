"""A real mesh set from a registry: pybullet_data's ``random_urdfs`` and its single objects.

``pip install -e ".[pybullet]"`` brings the ``pybullet`` wheel, whose ``pybullet_data`` folder holds
about 1,000 random objects (``random_urdfs/NNN/NNN.obj``) built from touching convex pieces, and a
few single objects (duck, bunny, teddy, mug, ...).

Most random objects are several convex pieces, not one closed body, and a plain Boolean union of
touching pieces often stays disconnected. Each piece is replaced by its convex hull grown about
its centroid, and the grown pieces are united with manifold3d: by 2 % first, and by 5 % and then
10 % for the objects whose pieces still leave gaps (``GROWS``); an object that is still more than
one body, or not closed, is reported and skipped.

Split by object id (documented in the README): random object ``NNN`` is held out when
``NNN % 5 == 0`` (20 %); the single objects are all held out. ``OUT_DIR/train`` and
``OUT_DIR/heldout`` are ordinary mesh folders with their own manifests.
"""

from __future__ import annotations

from pathlib import Path

import manifold3d
import numpy as np
import trimesh

from dexgen.common.files import sha256_file
from dexgen.meshes.intake import (
    MeshConfig,
    MeshError,
    clean_mesh,
    load_mesh_file,
    process_mesh,
    run_import,
    write_entry,
)
from dexgen.meshes.procedural import _from_manifold

SINGLE_OBJECTS = ("duck_vhacd.obj", "bunny.obj", "teddy2_VHACD_CHs.obj", "soccerball.obj",
                  "stone.obj", "objects/mug.obj", "sphere_smooth.obj", "cube.obj")
HELDOUT_EVERY = 5
GROWS = (0.02, 0.05, 0.10)  # tried in turn until the pieces unite


def data_path() -> Path:
    try:
        import pybullet_data
    except ImportError:
        raise RuntimeError("pybullet is not installed: pip install -e '.[pybullet]'") from None
    return Path(pybullet_data.getDataPath())


def sources(root: Path | None = None) -> list[tuple[str, Path, str]]:
    """(object id, path, split) of every object of the set."""
    root = root or data_path()
    out = []
    for obj in sorted((root / "random_urdfs").glob("*/*.obj")):
        if not obj.stem.isdigit():
            continue
        split = "heldout" if int(obj.stem) % HELDOUT_EVERY == 0 else "train"
        out.append((f"pb-random-{obj.stem}", obj, split))
    for name in SINGLE_OBJECTS:
        path = root / name
        if path.exists():
            out.append((f"pb-{Path(name).stem.split('_')[0].lower()}", path, "heldout"))
    return out


def solidify_pieces(mesh: trimesh.Trimesh, grows: tuple[float, ...] = GROWS) -> trimesh.Trimesh:
    """One closed solid from a mesh of touching convex pieces: their convex hulls grown by the
    first of ``grows`` (fractions about each hull's centroid) that unites them, united."""
    if not grows:
        raise ValueError("solidify_pieces: grows must hold at least one growth fraction")
    pieces = mesh.split(only_watertight=False)
    if len(pieces) == 0:
        raise MeshError("no pieces")
    hulls = []
    for piece in pieces:
        if len(piece.vertices) < 4:
            continue
        try:
            hull = piece.convex_hull
        except Exception:  # noqa: BLE001 - qhull fails on flat pieces; skip them
            continue
        if hull.volume > 0:
            hulls.append(hull)
    if not hulls:
        raise MeshError("no solid piece")
    bodies = 0
    for grow in grows:
        solids = []
        for hull in hulls:
            c = hull.centroid
            v = (hull.vertices - c) * (1.0 + grow) + c
            solids.append(manifold3d.Manifold(manifold3d.Mesh(
                v.astype(np.float32), np.asarray(hull.faces, dtype=np.uint32))))
        merged = _from_manifold(manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add))
        bodies = len(merged.split(only_watertight=False))
        if bodies == 1:
            return merged
    raise MeshError(f"{len(pieces)} pieces stay {bodies} separate bodies after growing them by "
                    f"{grows[-1]:.0%}")


def _pybullet_job(args) -> tuple[dict | None, dict | None]:
    src, mesh_id, out_dir, cfg = args
    try:
        raw = load_mesh_file(src)
        try:
            solid = clean_mesh(raw, cfg.max_hole_edges, cfg.max_fill_volume)
            if len(solid.split(only_watertight=False)) != 1:
                raise MeshError("several bodies")
        except MeshError:
            solid = solidify_pieces(raw)
        canon, scale, poses, probs = process_mesh(solid, cfg)
        entry = write_entry(mesh_id, canon, Path(out_dir), str(src), sha256_file(src), scale,
                            poses, probs)
        return entry.to_json(), None
    except MeshError as exc:
        return None, {"source": str(src), "reason": str(exc)}
    except Exception as exc:  # noqa: BLE001 - one bad mesh never stops the import
        return None, {"source": str(src), "reason": f"unexpected {type(exc).__name__}: {exc}"}


SPLITS = ("train", "heldout")


def import_pybullet(out_dir: str | Path, cfg: MeshConfig | None = None, workers: int = 1,
                    limit: int | None = None, splits: tuple[str, ...] = SPLITS
                    ) -> dict[str, dict]:
    """Import the set's ``splits`` into ``out_dir/train`` and ``out_dir/heldout``; returns
    their manifests."""
    unknown = [s for s in splits if s not in SPLITS]
    if unknown:
        raise ValueError(f"pybullet_data splits are {SPLITS}, got {unknown}")
    cfg = cfg or MeshConfig()
    out = Path(out_dir)
    items = sources()
    if limit is not None:
        items = items[:limit]
    manifests = {}
    for split in splits:
        jobs = [(str(p), i, str(out / split), cfg) for i, p, s in items if s == split]
        extra = {"source_dir": str(data_path()), "split": split,
                 "split_rule": f"random object NNN held out when NNN % {HELDOUT_EVERY} == 0; "
                               "single objects held out"}
        manifests[split] = run_import(jobs, out / split, cfg, workers, extra,
                                      desc=f"pybullet {split}", job=_pybullet_job)
    return manifests
