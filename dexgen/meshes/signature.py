"""A geometric fingerprint of a mesh that ignores its name, bytes, scale, pose and meshing.

The held-out check of an evaluation compared mesh ids and file checksums only, so a training
mesh copied under a new name (or re-exported, rescaled, turned) passed as held out.
:func:`signature` describes the shape itself, invariant to scale and rigid motion:

* the principal extents sorted and divided by the largest (2 numbers);
* the solidity, volume / convex-hull volume;
* the sphericity 36 pi V^2 / A^3 (1 for a ball);
* the D2 shape distribution (Osada et al. 2002): the histogram of distances between random
  pairs of surface points (area-weighted, a fixed seed), divided by their mean, in
  ``D2_BINS`` bins over [0, 3].

:func:`signature_distance` is the largest absolute difference of two signatures' entries (the
histogram's bins counted as fractions); two meshes closer than :data:`NEAR_DUPLICATE` are
near-duplicates for the held-out check. :func:`folder_signatures` computes them for a mesh folder
and caches them in ``MESH_DIR/.shape_signatures.json`` by mesh sha256.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

D2_BINS = 12
D2_PAIRS = 20000
#: Signatures at most this far apart (max-norm) are near-duplicates (README "Bad input":
#: distinct procedural objects lie >= 0.005 apart, a copy of the same mesh ~0, a re-meshed
#: copy 0.002-0.009); ``gqcnn.held_out.SAME_SHAPE`` (0.001) is a copy.
NEAR_DUPLICATE = 0.003
CACHE = ".shape_signatures.json"


def signature(mesh: trimesh.Trimesh) -> np.ndarray:
    """(4 + D2_BINS,) float64 — the shape's scale- and pose-invariant description."""
    m = mesh
    inertia_frame = m.principal_inertia_transform
    v = trimesh.transform_points(m.vertices, inertia_frame)
    ext = np.sort(v.max(axis=0) - v.min(axis=0))[::-1]
    ext = ext / max(float(ext[0]), 1e-300)
    volume = abs(float(m.volume))
    hull = abs(float(m.convex_hull.volume))
    area = float(m.area)
    solidity = volume / hull if hull > 0 else 0.0
    sphericity = 36.0 * np.pi * volume ** 2 / area ** 3 if area > 0 else 0.0
    rng = np.random.default_rng(0)
    pts, _ = trimesh.sample.sample_surface(m, 2 * D2_PAIRS, seed=rng)
    d = np.linalg.norm(pts[:D2_PAIRS] - pts[D2_PAIRS:], axis=1)
    d = d / max(float(d.mean()), 1e-300)
    hist, _ = np.histogram(d, bins=D2_BINS, range=(0.0, 3.0))
    return np.concatenate([ext[1:], [solidity, sphericity], hist / D2_PAIRS])


def signature_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Max-norm distances between signatures a (n, K) and b (m, K): (n, m)."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    return np.abs(a[:, None, :] - b[None, :, :]).max(axis=-1)


def folder_signatures(mesh_dir: str | Path, entries: list) -> np.ndarray:
    """Signatures (n, K) of a mesh folder's entries (``MeshEntry``), cached by sha256 in
    ``MESH_DIR/.shape_signatures.json`` (a folder that cannot be written is not cached)."""
    from dexgen.common.files import write_json
    from dexgen.meshes.intake import load_entry_mesh

    path = Path(mesh_dir) / CACHE
    try:
        cache = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        cache = {}
    out, changed = [], False
    for e in entries:
        sig = cache.get(e.sha256)
        if sig is None or len(sig) != 4 + D2_BINS:
            sig = signature(load_entry_mesh(mesh_dir, e)).tolist()
            cache[e.sha256] = sig
            changed = True
        out.append(sig)
    if changed:
        try:
            write_json(path, cache)
        except OSError:
            pass
    return np.asarray(out, dtype=np.float64).reshape(len(entries), 4 + D2_BINS)
