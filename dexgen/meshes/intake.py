"""Mesh intake: read, clean, canonicalise, scale, compute stable poses, write with a manifest.

A cleaned mesh is a single closed (watertight, consistently wound, outward) triangle mesh in its
object frame ``O``: the origin at the centre of mass and the axes along the principal axes of
inertia (largest extent first). Its stable poses ``X_WO`` (trimesh's quasi-static method) put it
at rest on the table z = 0.

One bad file never stops an import: :func:`import_meshes` records it with the reason and goes on.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import trimesh

from dexgen import __version__
from dexgen.common.config import FRACTION, NON_NEGATIVE, POSITIVE, Range, to_dict
from dexgen.common.files import atomic_path, output_dir, read_json, sha256_file, write_json
from dexgen.common.workers import process_pool
from dexgen.meshes.repair import MeshError, clean_mesh

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class MeshConfig:
    """Mesh intake: scaling and stable poses."""

    #: Scale so that the smallest extent is this many metres; null keeps the file's scale.
    target_min_extent: Annotated[float | None, POSITIVE] = 0.04
    #: Stable poses with a lower probability are dropped.
    min_stable_probability: Annotated[float, FRACTION] = 0.01
    #: Holes with at most this many boundary edges are filled.
    max_hole_edges: Annotated[int, NON_NEGATIVE] = 64
    #: A filled mesh is refused when the ways of filling its holes could change its volume by
    #: more than this fraction (bounded by the convex hulls of the holes' boundaries): a flat
    #: hole is exact, a warped one a guess.
    max_fill_volume: Annotated[float, FRACTION] = 0.02
    #: Release every stable pose in MuJoCo (extra [physics]) and drop those that turn more
    #: than ``dexgen.physics.trials.PhysicsConfig.unstable_deg`` while settling.
    settle_check: bool = False
    #: A mesh with more faces is decimated (quadric, fast-simplification) to this many before
    #: anything else: the cost of intake and of every later ray cast stays bounded.
    max_faces: Annotated[int, Range(ge=100, le=10_000_000)] = 200_000
    #: Stable poses are computed on the convex hull; a hull with more vertices is decimated to
    #: about this many first (trimesh's method costs about the square of the hull's size).
    max_hull_vertices: Annotated[int, Range(ge=8, le=20_000)] = 1000


@dataclass(frozen=True)
class MeshEntry:
    """One cleaned mesh of a mesh folder's manifest."""

    id: str
    file: str
    source: str
    source_sha256: str
    sha256: str
    scale: float
    volume: float
    extents: tuple[float, float, float]
    stable_poses: np.ndarray  # (P, 4, 4) X_WO resting poses
    stable_probabilities: np.ndarray  # (P,)

    def to_json(self) -> dict:
        return {"id": self.id, "file": self.file, "source": self.source,
                "source_sha256": self.source_sha256, "sha256": self.sha256, "scale": self.scale,
                "volume": self.volume, "extents": list(self.extents),
                "num_stable_poses": len(self.stable_probabilities),
                "stable_probabilities": self.stable_probabilities.tolist(),
                "stable_poses": self.stable_poses.tolist()}

    @classmethod
    def from_json(cls, d: dict) -> MeshEntry:
        return cls(d["id"], d["file"], d["source"], d["source_sha256"], d["sha256"],
                   float(d["scale"]), float(d["volume"]), tuple(d["extents"]),
                   np.asarray(d["stable_poses"], dtype=np.float64).reshape(-1, 4, 4),
                   np.asarray(d["stable_probabilities"], dtype=np.float64))


def load_mesh_file(path: str | Path) -> trimesh.Trimesh:
    """Read any trimesh-supported file into one mesh, merging all bodies of a multi-body file."""
    path = Path(path)
    if path.stat().st_size == 0:
        raise MeshError("empty file")
    if path.suffix.lower() == ".stl":
        with open(path, "rb") as fh:
            head = fh.read(512)
        text = all(32 <= b < 127 or b in (9, 10, 13) for b in head)
        if text and not head.lstrip().lower().startswith(b"solid"):
            raise MeshError("a text file that is not ASCII STL (it does not begin with "
                            "'solid'): another format under the .stl name?")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types on bad files
        raise MeshError(f"not a readable mesh ({type(exc).__name__}: {exc})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError("no triangles in the file (not a mesh)")
    return loaded


def canonicalize(
    mesh: trimesh.Trimesh, target_min_extent: float | None
) -> tuple[trimesh.Trimesh, float]:
    """Centre at the centre of mass, align to the principal axes, scale. Returns (mesh, scale)."""
    m = mesh.copy()
    m.apply_transform(m.principal_inertia_transform)
    m.apply_translation(-m.center_mass)
    # Order the axes by extent, largest first, keeping a right-handed frame.
    order = np.argsort(-m.extents)
    R = np.eye(3)[order]
    if np.linalg.det(R) < 0:
        R[2] *= -1
    X = np.eye(4)
    X[:3, :3] = R
    m.apply_transform(X)
    scale = 1.0
    if target_min_extent is not None:
        scale = float(target_min_extent / m.extents.min())
        m.apply_scale(scale)
    return m, scale


def decimate(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    """The mesh itself when it has at most ``max_faces`` faces, else its quadric decimation to
    about that many (fast-simplification); a failure is a :class:`MeshError`."""
    if len(mesh.faces) <= max_faces:
        return mesh
    import fast_simplification

    n = len(mesh.faces)
    try:
        v, f = fast_simplification.simplify(np.asarray(mesh.vertices, np.float32),
                                            np.asarray(mesh.faces, np.int32),
                                            target_reduction=1.0 - max_faces / n)
    except Exception as exc:  # noqa: BLE001 - the C extension raises several kinds
        raise MeshError(f"{n} faces (limit max_faces {max_faces}) and decimation failed "
                        f"({type(exc).__name__}: {exc})") from None
    log.info("decimated %d faces to %d (max_faces %d)", n, len(f), max_faces)
    return trimesh.Trimesh(np.asarray(v, np.float64), np.asarray(f), process=False)


def stable_poses(mesh: trimesh.Trimesh, min_probability: float,
                 max_hull_vertices: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """Resting poses X_WO (P, 4, 4) on the table z = 0 and their probabilities (P,), the poses
    below ``min_probability`` dropped and the rest sorted by probability. A convex hull of more
    than ``max_hull_vertices`` vertices is decimated first (then each pose is shifted so that
    the mesh itself rests on z = 0)."""
    hull = mesh.convex_hull
    bounded = len(hull.vertices) > max_hull_vertices
    if bounded:
        small = decimate(hull, max(4, 2 * max_hull_vertices - 4))
        hull = trimesh.convex.convex_hull(small.vertices)
    transforms, probs = hull.compute_stable_poses(center_mass=mesh.center_mass, sigma=0.0,
                                                  n_samples=1, threshold=0.0)
    transforms = np.asarray(transforms, dtype=np.float64)
    if bounded and len(transforms):
        z = np.einsum("pj,nj->pn", transforms[:, 2, :3], mesh.vertices).min(axis=1)
        transforms[:, 2, 3] = -z
    keep = probs >= min_probability
    order = np.argsort(-probs[keep], kind="stable")
    return transforms[keep][order], np.asarray(probs)[keep][order]


def process_mesh(mesh: trimesh.Trimesh, cfg: MeshConfig) -> tuple[trimesh.Trimesh, float,
                                                                 np.ndarray, np.ndarray]:
    """Bound its size, clean, canonicalise and scale a mesh and compute its stable poses."""
    clean = clean_mesh(decimate(mesh, cfg.max_faces), cfg.max_hole_edges, cfg.max_fill_volume)
    canon, scale = canonicalize(clean, cfg.target_min_extent)
    # Meshes are stored as float32 PLY: compute everything from exactly what will be stored.
    canon = trimesh.Trimesh(canon.vertices.astype(np.float32).astype(np.float64), canon.faces,
                            process=False)
    poses, probs = stable_poses(canon, cfg.min_stable_probability, cfg.max_hull_vertices)
    if len(poses) == 0:
        raise MeshError(f"no stable pose with probability >= {cfg.min_stable_probability}")
    return canon, scale, poses, probs


def write_entry(mesh_id: str, mesh: trimesh.Trimesh, out_dir: Path, source: str,
                source_sha: str, scale: float, poses: np.ndarray, probs: np.ndarray) -> MeshEntry:
    """Write ``mesh_id.ply`` atomically and return its manifest entry."""
    out_dir.mkdir(parents=True, exist_ok=True)
    name = f"{mesh_id}.ply"
    with atomic_path(out_dir / name) as tmp:
        tmp.write_bytes(mesh.export(file_type="ply"))
    return MeshEntry(mesh_id, name, source, source_sha, sha256_file(out_dir / name), scale,
                     float(mesh.volume), tuple(float(e) for e in mesh.extents), poses, probs)


def _import_one(args: tuple[str, str, str, MeshConfig]) -> tuple[dict | None, dict | None]:
    src, mesh_id, out_dir, cfg = args
    try:
        mesh = load_mesh_file(src)
        canon, scale, poses, probs = process_mesh(mesh, cfg)
        entry = write_entry(mesh_id, canon, Path(out_dir), src, sha256_file(src), scale,
                            poses, probs)
        return entry.to_json(), None
    except MeshError as exc:
        return None, {"source": src, "reason": str(exc)}
    except Exception as exc:  # noqa: BLE001 - one bad mesh never stops a run of thousands
        return None, {"source": src, "reason": f"unexpected {type(exc).__name__}: {exc}"}


def find_mesh_files(src_dir: str | Path) -> tuple[list[Path], list[dict]]:
    """All mesh files under ``src_dir`` (recursively), sorted, and every other entry passed
    over with the reason (``{"source", "reason"}``): links to nothing, folders named like mesh
    files, files of other types."""
    src = Path(src_dir)
    if not src.is_dir():
        raise FileNotFoundError(f"{src}: not a directory")
    files, skipped = [], []
    for p in sorted(src.rglob("*")):
        suffix = p.suffix.lower()
        if p.is_symlink() and not p.exists():
            reason = "a link to nothing"
        elif p.is_dir():
            if suffix not in MESH_SUFFIXES:
                continue
            reason = f"a folder named like a {suffix} file"
        elif suffix in MESH_SUFFIXES and p.is_file():
            files.append(p)
            continue
        elif not p.is_file():
            reason = "not a regular file"
        else:
            reason = (f"not a mesh file type ({suffix or 'no suffix'}; expected one of "
                      f"{', '.join(MESH_SUFFIXES)})")
        skipped.append({"source": str(p), "reason": reason})
    return files, skipped


def mesh_id_for(path: Path, root: Path) -> str:
    """A file-system-safe id from the path relative to the import root."""
    rel = path.relative_to(root).with_suffix("")
    return "-".join(rel.parts).replace(" ", "_")


def run_import(jobs: list[tuple[str, str, str, MeshConfig]], out_dir: Path, cfg: MeshConfig,
               workers: int = 1, extra: dict | None = None, desc: str = "meshes",
               job=None) -> dict:
    """Run mesh jobs in a pool and write the manifest; ``job`` maps one job to
    ``(entry dict, None)`` or ``(None, rejection dict)`` (default: import a file)."""
    job = job or _import_one
    from dexgen.common.progress import progress_bar

    if cfg.settle_check:
        from functools import partial

        from dexgen.physics.settle import settle_checked
        from dexgen.physics.trials import require_physics

        require_physics()
        job = partial(settle_checked, job, str(out_dir))

    output_dir(out_dir, "mesh folder")
    entries, rejected = [], []
    t0 = time.perf_counter()
    with progress_bar(len(jobs), desc, "mesh") as bar:
        if workers > 1 and len(jobs) > 1:
            with process_pool(workers) as pool:
                results = pool.map(job, jobs, chunksize=1)
                for ok, bad in results:
                    (entries.append(ok) if ok else rejected.append(bad))
                    bar.update()
        else:
            for args in jobs:
                ok, bad = job(args)
                (entries.append(ok) if ok else rejected.append(bad))
                bar.update()
    for bad in rejected:
        log.info("rejected %s: %s", bad["source"], bad["reason"])
    manifest = {"kind": "dexgen-meshes", "version": __version__, "config": to_dict(cfg),
                "meshes": sorted(entries, key=lambda e: e["id"]), "rejected": rejected,
                **(extra or {})}
    write_json(out_dir / MANIFEST, manifest)
    log.info("%d meshes written, %d rejected, in %.1f s", len(entries), len(rejected),
             time.perf_counter() - t0)
    return manifest


def import_meshes(src_dir: str | Path, out_dir: str | Path, cfg: MeshConfig | None = None,
                  workers: int = 1) -> dict:
    """Import every mesh file under ``src_dir`` into ``out_dir``; returns the manifest."""
    cfg = cfg or MeshConfig()
    src, out = Path(src_dir), Path(out_dir)
    files, skipped = find_mesh_files(src)
    for s in skipped:
        log.warning("skipped %s: %s", s["source"], s["reason"])
    jobs = [(str(f), mesh_id_for(f, src), str(out), cfg) for f in files]
    return run_import(jobs, out, cfg, workers, {"source_dir": str(src), "skipped": skipped},
                      desc="import")


def read_manifest(mesh_dir: str | Path) -> list[MeshEntry]:
    """The meshes of a folder written by ``dexgen meshes import`` or ``generate``."""
    data = read_json(Path(mesh_dir) / MANIFEST, "mesh manifest",
                     "make one with `dexgen meshes import` or `generate`")
    return [MeshEntry.from_json(d) for d in data["meshes"]]


def load_entry_mesh(
    mesh_dir: str | Path, entry: MeshEntry, verify: bool = False
) -> trimesh.Trimesh:
    """Load a cleaned mesh; ``verify`` checks its sha256 against the manifest."""
    path = Path(mesh_dir) / entry.file
    if verify and sha256_file(path) != entry.sha256:
        raise ValueError(f"{path}: checksum mismatch (the file changed or is corrupted)")
    return trimesh.load(str(path), force="mesh", process=False)

