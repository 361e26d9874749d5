"""Sharded HDF5 datasets: the Dex-Net 2.0 tensor names, atomic writes, a manifest, checksums.

A dataset folder holds ``shard_00000.h5`` ... (each a fixed number of datapoints, the last one
possibly fewer; every field a chunked, gzip-compressed dataset named as in Dex-Net 2.0) and
``manifest.json`` (resolved config, seed, package and schema versions, each shard's count, sha256
and objects, and the object-wise train/validation split), and ``views.h5``, a table of every
rendered view (:func:`write_views` / :func:`read_views`). Files are written under a temporary
name and renamed when complete (:mod:`dexgen.common.files`); HDF5 object times are not stored, so
the
same data give the same bytes. ``hand_poses`` columns are named in :data:`HAND_POSE_COLUMNS`;
readers index them through :data:`HAND_POSE`.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, replace
from pathlib import Path

import h5py
import numpy as np

from dexgen import __version__
from dexgen.common.files import atomic_path, sha256_file, write_json
from dexgen.common.transforms import pose_to_quaternion

SCHEMA_VERSION = 1
log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
VIEWS = "views.h5"

#: The columns of ``hand_poses`` (Dex-Net 2.0's order): the grasp centre pixel, its camera z (m),
#: the axis angle in the image (rad), the centre relative to the principal point (px) and the
#: gripper opening in pixels at that depth.
HAND_POSE_COLUMNS = ("row", "col", "depth", "angle", "row_minus_cy", "col_minus_cx", "width_px")
HAND_POSE = {name: i for i, name in enumerate(HAND_POSE_COLUMNS)}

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


def hand_poses(**columns: np.ndarray) -> np.ndarray:
    """(n, 7) ``hand_poses`` rows from the named columns (n,) of :data:`HAND_POSE_COLUMNS`."""
    missing = set(HAND_POSE_COLUMNS) - set(columns)
    if missing or len(columns) != len(HAND_POSE_COLUMNS):
        raise ValueError(f"hand_poses needs exactly the columns {HAND_POSE_COLUMNS}")
    return np.stack([columns[c] for c in HAND_POSE_COLUMNS], axis=1)


def datapoint_rows(crops: np.ndarray, ig, intrinsics, X_WC: np.ndarray, object_index: int,
                   pose_label: int, image_label: int, **labels: np.ndarray) -> dict:
    """The dataset fields of n grasps seen in one view: ``crops`` (n, 32, 32, 1), ``ig`` their
    :class:`dexgen.grasps.project.ImageGrasps` (n), the view's intrinsics and X_WC (4, 4), its
    object,
    pose and image labels, and the label fields (n,) each (``robust_ferrari_canny``, ...)."""
    n = len(ig.row)
    i = intrinsics
    return {
        "depth_ims_tf_table": crops,
        "hand_poses": hand_poses(row=ig.row, col=ig.col, depth=ig.depth, angle=ig.angle,
                                 row_minus_cy=ig.row - i.cy, col_minus_cx=ig.col - i.cx,
                                 width_px=ig.width_px),
        **labels,
        "obj_labels": np.full(n, object_index),
        "pose_labels": np.full(n, pose_label),
        "image_labels": np.full(n, image_label),
        "camera_poses": np.repeat(pose_to_quaternion(X_WC)[None], n, axis=0),
        "camera_intrs": np.repeat(np.array([[i.fx, i.fy, i.cx, i.cy]]), n, axis=0),
    }


def write_shard(path: str | Path, data: dict[str, np.ndarray]) -> str:
    """Write one shard atomically (temporary name, then rename); returns its sha256."""
    path = Path(path)
    n = len(data["hand_poses"])
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w", track_order=False) as f:
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["count"] = n
            for name in sorted(data):
                arr = np.ascontiguousarray(data[name])
                if len(arr) != n:
                    raise ValueError(f"field {name} has {len(arr)} rows, expected {n}")
                chunk_rows = max(1, min(n, 1024 if arr.ndim == 1 else 256))
                f.create_dataset(name, data=arr,
                                 chunks=(chunk_rows, *arr.shape[1:]) if n else None,
                                 compression="gzip" if n else None,
                                 compression_opts=4 if n else None, shuffle=bool(n),
                                 track_times=False)
        digest = sha256_file(tmp)
    return digest


class ShardWriter:
    """Rows added in order, written as shards of ``size`` rows (:func:`write_shard`, named
    :func:`shard_name`) into ``out_dir``; ``object_id(index)`` names the objects of each shard
    for its manifest entry. :meth:`close` writes the rest and returns the entries."""

    def __init__(self, out_dir: str | Path, size: int, object_id) -> None:
        self.out, self.size, self.object_id = Path(out_dir), size, object_id
        self.shards: list[dict] = []
        self._parts: dict[str, list[np.ndarray]] = {}
        self._rows = 0

    def add(self, rows: dict[str, np.ndarray]) -> None:
        """Append rows (every field, n rows each); full shards are written at once."""
        for k, v in rows.items():
            self._parts.setdefault(k, []).append(v)
        self._rows += len(next(iter(rows.values())))
        self._flush()

    def close(self) -> list[dict]:
        self._flush(final=True)
        return self.shards

    def _flush(self, final: bool = False) -> None:
        while self._rows >= self.size or (final and self._rows > 0):
            merged = {k: np.concatenate(v) for k, v in self._parts.items()}
            take = min(self.size, self._rows)
            name = shard_name(len(self.shards))
            digest = write_shard(self.out / name, {k: a[:take] for k, a in merged.items()})
            ids = sorted({self.object_id(int(i)) for i in np.unique(merged["obj_labels"][:take])})
            self.shards.append({"file": name, "count": int(take), "sha256": digest,
                                "objects": ids})
            self._parts = {k: [a[take:]] for k, a in merged.items()}
            self._rows -= take


_VERIFIED: set[tuple[str, int, int, str]] = set()


def verify_shard(out_dir: str | Path, shard: dict) -> Path:
    """The path of a manifest's shard entry after checking it against its sha256 (once per
    process for an unchanged file), or raise :class:`ShardError` naming the file."""
    path = Path(out_dir) / shard["file"]
    try:
        st = path.stat()
    except OSError:
        raise ShardError(f"{path}: missing (listed in the manifest)") from None
    key = (str(path), st.st_size, st.st_mtime_ns, shard["sha256"])
    if key not in _VERIFIED:
        if sha256_file(path) != shard["sha256"]:
            raise ShardError(f"{path}: checksum mismatch (corrupted or truncated); "
                             f"'dexgen inspect {out_dir}' lists every damaged file")
        _VERIFIED.add(key)
    return path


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
    write_json(Path(out_dir) / MANIFEST, manifest)


#: What every dataset manifest holds, and the type of each.
MANIFEST_KEYS = {"kind": str, "seed": int, "config": dict, "fields": dict, "datapoints": int,
                 "shards": list, "objects": list, "split": dict, "meshes_dir": str}
SHARD_KEYS = {"file": str, "count": int, "sha256": str}


def read_manifest(out_dir: str | Path) -> dict:
    """The dataset manifest of ``out_dir``, its structure checked; a ShardError names the file
    and what is wrong."""
    path = Path(out_dir) / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except OSError as exc:
        raise ShardError(f"{path}: cannot read the dataset manifest ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise ShardError(f"{path}: corrupted manifest ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("kind") != "dexgen-dataset":
        kind = manifest.get("kind") if isinstance(manifest, dict) else type(manifest).__name__
        raise ShardError(f"{path}: not a dexgen dataset manifest (kind {kind!r}, expected "
                         "'dexgen-dataset')")
    for key, tp in MANIFEST_KEYS.items():
        if not isinstance(manifest.get(key), tp) or isinstance(manifest.get(key), bool):
            kind = {str: "a string", int: "an integer", dict: "a mapping", list: "a list"}[tp]
            raise ShardError(f"{path}: '{key}' is missing or not {kind}")
    for i, shard in enumerate(manifest["shards"]):
        if not isinstance(shard, dict) or not all(
                isinstance(shard.get(k), tp) for k, tp in SHARD_KEYS.items()):
            raise ShardError(f"{path}: shards[{i}] must hold file, count and sha256, got "
                             f"{shard!r}")
        if Path(shard["file"]).name != shard["file"]:
            raise ShardError(f"{path}: shards[{i}].file must be a file name in the dataset "
                             f"folder, got {shard['file']!r}")
    return manifest


def verify_dataset(out_dir: str | Path) -> list[str]:
    """Problems found (empty when every shard exists, matches its sha256 and reads back, the
    view table matches its sha256, and no other HDF5 file lies in the folder): missing,
    corrupted, truncated, listed twice, extra or duplicated files."""
    out = Path(out_dir)
    manifest = read_manifest(out)
    problems = []
    listed: dict[str, str] = {}
    for shard in manifest["shards"]:
        path = out / shard["file"]
        if shard["file"] in listed:
            problems.append(f"{path}: listed twice in the manifest")
            continue
        listed[shard["file"]] = shard["sha256"]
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
        except (OSError, KeyError) as exc:
            problems.append(f"{path}: unreadable ({exc})")
    views = out / manifest.get("views_file", VIEWS)
    if not views.exists():
        problems.append(f"{views}: missing")
    elif "views_sha256" in manifest:
        if sha256_file(views) != manifest["views_sha256"]:
            problems.append(f"{views}: checksum mismatch (corrupted or truncated)")
        else:
            listed[views.name] = manifest["views_sha256"]
    else:
        log.warning("%s: the manifest records no checksum of %s (a dataset made before "
                    "checksums); it is not verified", out / MANIFEST, views.name)
        listed[views.name] = ""
    by_sha = {sha: name for name, sha in listed.items() if sha}
    for path in sorted(out.glob("*.h5")):
        if path.name in listed:
            continue
        twin = by_sha.get(sha256_file(path))
        problems.append(f"{path}: not in the manifest" + (f" (a copy of {twin})" if twin
                                                           else " (a stray file)"))
    return problems


def dataset_meshes(manifest: dict) -> list[dict]:
    """(id, sha256) of every object of a dataset (both splits), sorted by id; the sha256 is ""
    where the mesh folder is gone. For held-out checks of the models trained on it."""
    from dexgen.meshes.intake import read_manifest as read_meshes

    ids = {o["id"] for o in manifest["objects"]}
    try:
        shas = {e.id: e.sha256 for e in read_meshes(manifest["meshes_dir"]) if e.id in ids}
    except (FileNotFoundError, ValueError):
        shas = {}
    return [{"id": i, "sha256": shas.get(i, "")} for i in sorted(ids)]


def base_manifest(config: dict, seed: int) -> dict:
    return {"kind": "dexgen-dataset", "package_version": __version__,
            "schema_version": SCHEMA_VERSION, "seed": seed, "config": config, "fields":
            {k: {"shape": list(s), "dtype": d} for k, (s, d) in FIELDS.items()}}


def write_views(path: str | Path, rows: dict[str, list[np.ndarray]]) -> None:
    """Write the view table: per column its per-object parts, concatenated (images gzip'd)."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        for k, parts in sorted(rows.items()):
            arr = np.concatenate([np.asarray(p) for p in parts]) if parts else np.zeros(0)
            big = arr.ndim >= 3
            f.create_dataset(k, data=arr, compression="gzip" if big else None,
                             chunks=(1, *arr.shape[1:]) if big and len(arr) else None,
                             track_times=False)


@dataclass(frozen=True)
class Views:
    """The rendered views of a dataset, (V, ...) each: image labels, object and camera poses
    X_WO, X_WC (V, 4, 4), friction mu, intrinsics (fx, fy, cx, cy); the depth images and masks
    (V, H, W) when the dataset stored them (else None). Single objects: the pose labels and
    object index. Heaps (a clutter dataset): the scene labels, the heap's objects (V, K) (mesh
    indices, -1 past the heap's size), their poses X_WO (V, K, 4, 4) (NaN past it) and counts."""

    image_labels: np.ndarray
    X_WO: np.ndarray
    X_WC: np.ndarray
    mu: np.ndarray
    camera_intrs: np.ndarray
    pose_labels: np.ndarray | None = None
    obj_labels: np.ndarray | None = None
    depth: np.ndarray | None = None
    mask: np.ndarray | None = None
    scene_labels: np.ndarray | None = None
    object_indices: np.ndarray | None = None
    objects: np.ndarray | None = None

    def index(self, image: int) -> int:
        """The row of image label ``image``."""
        rows = np.flatnonzero(self.image_labels == image)
        if not len(rows):
            raise KeyError(f"no view with image label {image}")
        return int(rows[0])

    def intrinsics(self, v: int, base):
        """The camera of view row ``v``: ``base`` (an :class:`dexgen.hardware.camera.Intrinsics`,
        which gives the image size) with the view's fx, fy, cx, cy."""
        fx, fy, cx, cy = map(float, self.camera_intrs[v])
        return replace(base, fx=fx, fy=fy, cx=cx, cy=cy)


def read_views(dataset_dir: str | Path, images: bool = False) -> Views:
    """The view table of a dataset folder; ``images`` also loads the stored depth images and
    masks (all of them: :func:`read_view_image` reads one)."""
    path = Path(dataset_dir) / VIEWS
    try:
        with h5py.File(path, "r") as f:
            cols = {k: f[k][()] for k in f.keys() if images or k not in ("depth", "mask")}
    except OSError as exc:
        raise ShardError(f"{path}: cannot read the view table ({exc})") from None
    try:
        return Views(**cols)
    except TypeError as exc:
        raise ShardError(f"{path}: not a view table ({exc})") from None


def read_view_image(dataset_dir: str | Path, row: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The stored depth image and mask (H, W) of view ``row``, or None when the dataset did not
    store its views."""
    path = Path(dataset_dir) / VIEWS
    try:
        with h5py.File(path, "r") as f:
            if "depth" not in f:
                return None
            return f["depth"][row], f["mask"][row]
    except OSError as exc:
        raise ShardError(f"{path}: cannot read the view table ({exc})") from None
