"""Operations on whole mesh folders: merging several into one (``dexgen meshes merge``)."""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

from dexgen import __version__
from dexgen.common.files import read_json, sha256_file, write_json
from dexgen.meshes.intake import MANIFEST
from dexgen.physics.trials import CACHE

log = logging.getLogger(__name__)


def _link(src_file: Path, dst_file: Path) -> None:
    try:
        os.link(src_file, dst_file)
    except OSError:
        shutil.copy2(src_file, dst_file)


def merge_meshes(out_dir: str | Path, src_dirs: list[str | Path],
                 first: int | None = None, skip: int = 0) -> dict:
    """One mesh folder holding the meshes of several (e.g. procedural and pybullet_data objects
    in one dataset): files hard-linked (copied across file systems) and checked against their
    manifests, entries sorted by id; returns the manifest. Ids must be unique across folders.
    ``first``: only the first this many meshes of each folder (its manifest's order), so that
    a dataset's ``max_objects`` draws on every folder; ``skip``: leave out the first this many
    of each folder before that (the next ``first`` meshes: objects no earlier merge took).
    Cached convex decompositions of the meshes taken (``.physics``, the physics check's) come
    along."""
    out = Path(out_dir)
    if not src_dirs:
        raise ValueError("merge needs at least one mesh folder")
    if first is not None and first < 1:
        raise ValueError(f"first must be at least 1, got {first}")
    if skip < 0:
        raise ValueError(f"skip must be at least 0, got {skip}")
    entries: dict[str, dict] = {}
    sources = []
    for src in map(Path, src_dirs):
        if src.resolve() == out.resolve():
            raise ValueError(f"{src}: the output folder cannot be one of the inputs")
        path = src / MANIFEST
        data = read_json(path, "mesh manifest")
        sources.append({"dir": str(src), "meshes": len(data["meshes"]), "config": data.get(
            "config")})
        for d in data["meshes"][skip:None if first is None else skip + first]:
            if d["id"] in entries:
                raise ValueError(f"{path}: mesh id {d['id']!r} is also in an earlier folder; "
                                 "ids must be unique to merge")
            entries[d["id"]] = {**d, "_src": src}
    out.mkdir(parents=True, exist_ok=True)
    for d in entries.values():
        src_file, dst_file = d["_src"] / d["file"], out / d["file"]
        if sha256_file(src_file) != d["sha256"]:
            raise ValueError(f"{src_file}: checksum mismatch against its manifest")
        if not (dst_file.exists() and sha256_file(dst_file) == d["sha256"]):
            dst_file.unlink(missing_ok=True)
            _link(src_file, dst_file)
        for cached in (d["_src"] / CACHE).glob(f"{d['sha256']}-*"):
            (out / CACHE).mkdir(exist_ok=True)
            if not (out / CACHE / cached.name).exists():
                _link(cached, out / CACHE / cached.name)
    meshes = [{k: v for k, v in d.items() if k != "_src"} for _, d in sorted(entries.items())]
    manifest = {"kind": "dexgen-meshes", "version": __version__, "config": sources[0]["config"],
                "meshes": meshes, "rejected": [], "merged_from": sources}
    write_json(out / MANIFEST, manifest)
    log.info("%d meshes from %d folders merged into %s", len(meshes), len(sources), out)
    return manifest
