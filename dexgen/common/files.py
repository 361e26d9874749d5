"""Atomic file writes: every output is written under a hidden temporary name beside its final
path and renamed onto it only when complete, so a killed run never leaves a half-written file
under a real name (a rename within one folder is atomic on POSIX file systems).

``atomic_path`` serves writers that take a path (h5py, ``torch.save``, ``np.savez`` with a file
handle); ``write_text`` and ``write_json`` cover text. A failed write removes its temporary file.
``sha256_file`` is the checksum every manifest records and every reader verifies.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def temp_name(path: str | Path, suffix: str = "") -> Path:
    """The hidden temporary name of ``path``: ``DIR/.NAME.tmp`` (+ ``suffix``)."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp{suffix}")


@contextmanager
def atomic_path(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path``, on error it is removed."""
    path = Path(path)
    tmp = temp_name(path, suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: str | Path, obj, indent: int | None = 1) -> None:
    """Write ``obj`` as JSON to ``path`` atomically."""
    write_text(path, json.dumps(obj, indent=indent))


def read_json(path: str | Path, what: str = "manifest", hint: str = ""):
    """A JSON file's content; a missing or unreadable file is a FileNotFoundError and bad JSON a
    ValueError, both naming the file, ``what`` it should be and ``hint`` (how to make one)."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise FileNotFoundError(f"{path}: cannot read the {what} ({exc.strerror})"
                                + (f"; {hint}" if hint else "")) from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: corrupted {what} ({exc})") from None


def sha256_file(path: str | Path) -> str:
    """The hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def output_dir(path: str | Path, what: str = "output folder", create: bool = True) -> Path:
    """Create (or reuse) the folder ``path`` for writing; a ValueError names it when it is a
    file, lies under a file, or cannot be created or written. ``create=False`` only checks that
    it could be (nothing is written: the caller creates it once its other inputs passed)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{p}: the {what} is a file, not a folder")
    if not create and not p.exists():
        parent = next(a for a in p.absolute().parents if a.exists())
        if not parent.is_dir():
            raise ValueError(f"{p}: cannot create the {what}: {parent} is a file")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise ValueError(f"{p}: cannot create the {what}: {parent} is not writable")
        return p
    try:
        p.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ValueError(f"{p}: cannot create the {what}: a part of its path is a file") from None
    except PermissionError:
        raise ValueError(f"{p}: cannot create the {what}: permission denied") from None
    except OSError as exc:
        raise ValueError(f"{p}: cannot create the {what}: {exc.strerror}") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise ValueError(f"{p}: the {what} is not writable")
    return p
