"""Sharded HDF5 datasets: the Dex-Net 2.0 tensor names, atomic writes, a manifest, checksums.

A dataset folder holds ``shard_00000.h5`` ... (each a fixed number of datapoints, the last one
possibly fewer; every field a chunked, gzip-compressed dataset named as in Dex-Net 2.0) and
``manifest.json`` (resolved config, seed, package and schema versions, each shard's count, sha256
and objects, and the object-wise train/validation split). Shards are written under a temporary
name and renamed when complete; HDF5 object times are not stored, so the same data give the same
bytes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .meshes import sha256_file

SCHEMA_VERSION = 1
MANIFEST = "manifest.json"

#: field -> (per-datapoint shape, dtype)
FIELDS: dict[str, tuple[tuple[int, ...], str]] = {
    "depth_ims_tf_table": ((32, 32, 1), "float32"),
    "hand_poses": ((7,), "float32"),
    "robust_ferrari_canny": ((), "float32"),
    "robust_ferrari_canny_std": ((), "float32"),
    "ferrari_canny": ((), "float32"),
    "force_closure": ((), "uint8"),
    "collision_free": ((), "uint8"),
    "obj_labels": ((), "uint32"),
    "pose_labels": ((), "uint32"),
    "image_labels": ((), "uint32"),
    "camera_poses": ((7,), "float32"),
    "camera_intrs": ((4,), "float32"),
}


class ShardError(ValueError):
    """A shard is missing, truncated or corrupted; the message names the file."""


def shard_name(index: int) -> str:
    return f"shard_{index:05d}.h5"


def write_shard(path: str | Path, data: dict[str, np.ndarray]) -> str:
    """Write one shard atomically (temporary name, then rename); returns its sha256."""
    path = Path(path)
    n = len(data["hand_poses"])
    tmp = path.with_name(f".{path.name}.tmp")
    with h5py.File(tmp, "w", track_order=False) as f:
        f.attrs["schema_version"] = SCHEMA_VERSION
        f.attrs["count"] = n
        for name in sorted(data):
            arr = np.ascontiguousarray(data[name])
            if len(arr) != n:
                raise ValueError(f"field {name} has {len(arr)} rows, expected {n}")
            chunk_rows = max(1, min(n, 1024 if arr.ndim == 1 else 256))
            f.create_dataset(name, data=arr, chunks=(chunk_rows, *arr.shape[1:]) if n else None,
                             compression="gzip" if n else None, compression_opts=4 if n else None,
                             shuffle=bool(n), track_times=False)
    digest = sha256_file(tmp)
    os.replace(tmp, path)
    return digest


def read_shard(path: str | Path, fields: list[str] | None = None) -> dict[str, np.ndarray]:
    """Read a shard's fields (all by default)."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            names = fields or list(f.keys())
            return {k: f[k][()] for k in names}
    except (OSError, KeyError) as exc:
        raise ShardError(f"{path}: cannot read shard ({exc})") from None


def write_manifest(out_dir: Path, manifest: dict) -> None:
    tmp = out_dir / f".{MANIFEST}.tmp"
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, out_dir / MANIFEST)


def read_manifest(out_dir: str | Path) -> dict:
    path = Path(out_dir) / MANIFEST
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise ShardError(f"{path}: cannot read the dataset manifest ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise ShardError(f"{path}: corrupted manifest ({exc})") from None


def verify_dataset(out_dir: str | Path) -> list[str]:
    """Problems found (empty when every shard exists, matches its sha256 and reads back)."""
    out = Path(out_dir)
    manifest = read_manifest(out)
    problems = []
    for shard in manifest["shards"]:
        path = out / shard["file"]
        if not path.exists():
            problems.append(f"{path}: missing")
            continue
        if sha256_file(path) != shard["sha256"]:
            problems.append(f"{path}: checksum mismatch (corrupted or truncated)")
            continue
        try:
            with h5py.File(path, "r") as f:
                if int(f.attrs["count"]) != shard["count"]:
                    problems.append(f"{path}: holds {f.attrs['count']} datapoints, manifest says "
                                    f"{shard['count']}")
        except OSError as exc:
            problems.append(f"{path}: unreadable ({exc})")
    return problems


def base_manifest(config: dict, seed: int) -> dict:
    return {"kind": "dexgen-dataset", "package_version": __version__,
            "schema_version": SCHEMA_VERSION, "seed": seed, "config": config, "fields":
            {k: {"shape": list(s), "dtype": d} for k, (s, d) in FIELDS.items()}}
