"""Procedural objects: the built-in data for a machine with no mesh download.

Four families, each a watertight solid made from a random stream:

* ``convex``: the convex hull of Gaussian points with random axis lengths;
* ``superquadric``: the surface (|x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) = 1, made by
  moving the vertices of an icosphere radially onto it (star-shaped: never self-intersecting);
* ``union``: a union of 2 to 6 overlapping boxes, cylinders and spheres (manifold3d Booleans);
* ``extrusion``: a random star-shaped polygon extruded along z (manifold3d).

``complexity`` (1 to 5) sets the number of points, the tessellation, the number of parts and of
polygon vertices. Every object is then cleaned, canonicalised, scaled and given stable poses
exactly as an import (:mod:`dexgen.meshes.intake`), so a generated folder reads like an imported
one.
Object ``i`` of seed ``S`` draws from ``SeedSequence([S, i])``: different seeds give different,
disjoint sets; the same seed and count give the same meshes.
"""

from __future__ import annotations

from pathlib import Path

import manifold3d
import numpy as np
import trimesh

from dexgen.meshes.intake import MeshConfig, MeshError, process_mesh, run_import, write_entry

FAMILIES = ("convex", "superquadric", "union", "extrusion")
MAX_ATTEMPTS = 8


def _from_manifold(man: manifold3d.Manifold) -> trimesh.Trimesh:
    mesh = man.to_mesh()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3].astype(np.float64),
                           np.asarray(mesh.tri_verts), process=True)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return trimesh.transformations.quaternion_matrix(q)


def convex_object(rng: np.random.Generator, complexity: int) -> trimesh.Trimesh:
    axes = rng.uniform(0.4, 1.0, size=3)
    pts = rng.normal(size=(6 + 6 * complexity, 3)) * axes
    return trimesh.convex.convex_hull(pts)


def superquadric_object(rng: np.random.Generator, complexity: int) -> trimesh.Trimesh:
    e1, e2 = rng.uniform(0.3, 1.2, size=2)
    a, b, c = rng.uniform(0.5, 1.0, size=3)
    sphere = trimesh.creation.icosphere(subdivisions=1 + min(complexity, 4))
    d = sphere.vertices
    f = (np.abs(d[:, 0] / a) ** (2 / e2) + np.abs(d[:, 1] / b) ** (2 / e2)) ** (e2 / e1)
    f = f + np.abs(d[:, 2] / c) ** (2 / e1)
    r = f ** (-e1 / 2.0)
    return trimesh.Trimesh(d * r[:, None], sphere.faces, process=True)


def union_object(rng: np.random.Generator, complexity: int) -> trimesh.Trimesh:
    parts = []
    segments = 12 + 4 * complexity
    for k in range(1 + min(complexity, 5)):
        kind = rng.integers(3)
        size = rng.uniform(0.3, 1.0, size=3)
        if kind == 0:
            part = manifold3d.Manifold.cube(tuple(size), center=True)
        elif kind == 1:
            # The segment count positionally: manifold3d 3 names it circular_segments, 4 quality.
            part = manifold3d.Manifold.cylinder(float(size[2]), float(size[0] / 2), -1.0,
                                                segments, center=True)
        else:
            part = manifold3d.Manifold.sphere(float(size[0] / 2), segments)
        R = _random_rotation(rng)[:3, :3]
        offset = rng.uniform(-0.35, 0.35, size=3) if k else np.zeros(3)
        part = part.transform(np.c_[R, offset].astype(np.float64))
        parts.append(part)
    man = parts[0]
    for p in parts[1:]:
        man = man + p
    return _from_manifold(man)


def extrusion_object(rng: np.random.Generator, complexity: int) -> trimesh.Trimesh:
    n = 4 + 3 * complexity
    theta = np.sort(rng.uniform(0, 2 * np.pi, size=n))
    radius = rng.uniform(0.45, 1.0, size=n)
    # An elongated outline and a tall extrusion keep one horizontal width graspable.
    poly = np.c_[radius * np.cos(theta), rng.uniform(0.3, 0.6) * radius * np.sin(theta)]
    height = float(rng.uniform(0.6, 1.2))
    man = manifold3d.Manifold.extrude(manifold3d.CrossSection([poly]), height)
    return _from_manifold(man.translate((0.0, 0.0, -height / 2)))


BUILDERS = {"convex": convex_object, "superquadric": superquadric_object,
            "union": union_object, "extrusion": extrusion_object}


def generate_object(seed: int, index: int, complexity: int = 2, family: str | None = None,
                    attempt: int = 0) -> tuple[str, trimesh.Trimesh]:
    """Raw procedural object ``index`` of ``seed``; the family cycles unless given."""
    fam = family or FAMILIES[index % len(FAMILIES)]
    if fam not in BUILDERS:
        raise ValueError(f"unknown family {fam!r}; expected one of {FAMILIES}")
    if not 1 <= complexity <= 5:
        raise ValueError(f"complexity must be in 1..5, got {complexity}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, index, attempt]))
    return fam, BUILDERS[fam](rng, complexity)


def _generate_job(args) -> tuple[dict | None, dict | None]:
    seed, index, complexity, family, out_dir, cfg = args
    mesh_id = f"proc-s{seed}-{index:05d}"
    reasons = []
    for attempt in range(MAX_ATTEMPTS):
        fam, raw = generate_object(seed, index, complexity, family, attempt)
        source = f"procedural:{fam}:seed={seed}:index={index}:attempt={attempt}"
        try:
            canon, scale, poses, probs = process_mesh(raw, cfg)
        except MeshError as exc:
            reasons.append(str(exc))
            continue
        entry = write_entry(f"{mesh_id}-{fam}", canon, Path(out_dir), source, "", scale,
                            poses, probs)
        return entry.to_json(), None
    return None, {"source": mesh_id, "reason": f"{MAX_ATTEMPTS} attempts failed: {reasons}"}


def generate_meshes(out_dir: str | Path, count: int, seed: int, complexity: int = 2,
                    family: str | None = None, cfg: MeshConfig | None = None,
                    workers: int = 1) -> dict:
    """Make ``count`` procedural objects in ``out_dir`` with a manifest; returns the manifest."""
    cfg = cfg or MeshConfig()
    out = Path(out_dir)
    jobs = [(seed, i, complexity, family, str(out), cfg) for i in range(count)]
    extra = {"source_dir": f"procedural(seed={seed}, count={count}, complexity={complexity})",
             "seed": seed}
    return run_import(jobs, out, cfg, workers, extra, desc="generate", job=_generate_job)
