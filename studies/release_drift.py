"""Which stage changes, and by how much, when the dependencies move to other releases?

    python -m studies.release_drift meshes OUT_DIR [--count 12]          # shared inputs, once
    ENV/bin/python -m studies.release_drift record OUT_DIR/MESHES --out A.npz [--grasps-from B.npz]
    python -m studies.release_drift compare A.npz B.npz
    python -m studies.release_drift folders OLD/data/meshes/train NEW/data/meshes/train

``record`` runs each stage of the pipeline on the same inputs (a mesh folder that one environment
made) and stores what it gives, so that two environments (two virtual environments holding this
project, e.g. one installed with the previous constraints.txt and one from ``make test-latest``)
can be compared stage by stage, each stage isolated from the ones before it:

* ``generate``: the procedural objects made again in this environment (manifold3d Booleans, the
  trimesh repair and simplification): vertex and face arrays, volume, stable poses;
* ``poses``: trimesh's stable poses and probabilities of the shared meshes;
* ``render``: Embree depth images and masks of fixed states of the shared meshes;
* ``sensor``: the sensor model (OpenCV filters and resampling) on those clean images, one noise
  seed per image, and Dex-Net's noise model (NumPy and SciPy);
* ``labels``: antipodal grasps, robust epsilon (Embree rays, SciPy hulls) and the python-fcl
  collision check of every stable pose;
* ``physics``: MuJoCo trials (settle, approach, close, lift, shake) of fixed grasps on the
  shared meshes; with ``--grasps-from`` another record's grasps, so that MuJoCo is compared on
  identical inputs even where the labels moved.

``compare`` prints, per stage, how many arrays are bit-identical, the largest difference, and
what the difference does to the outputs a user sees (label and trial outcomes). ``folders``
compares, object by object, two mesh folders that the same ``dexgen meshes generate`` made in the
two environments (see :func:`compare_folders`).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

PACKAGES = ("numpy", "scipy", "trimesh", "embreex", "cv2", "mujoco", "manifold3d", "fcl",
            "coacd")
#: States rendered per object, physical trials per object.
VIEWS = 3
TRIALS = 6


def versions() -> dict[str, str]:
    import importlib
    out = {}
    for name in PACKAGES:
        try:
            mod = importlib.import_module(name)
        except ImportError:
            continue
        out[name] = str(getattr(mod, "__version__", "?"))
    if "embreex" in out:
        from importlib.metadata import version
        out["embreex"] = version("embreex")
    return out


def make_meshes(out_dir: Path, count: int) -> None:
    from dexgen.meshes.procedural import generate_meshes

    generate_meshes(out_dir, count, seed=0)


def record_generate(count: int) -> dict[str, np.ndarray]:
    """The procedural objects made in this environment: vertices, faces, stable poses."""
    from dexgen.meshes.intake import load_entry_mesh, read_manifest
    from dexgen.meshes.procedural import generate_meshes

    out = {}
    with tempfile.TemporaryDirectory(prefix="drift_") as tmp:
        generate_meshes(tmp, count, seed=0)
        for e in read_manifest(tmp):
            mesh = load_entry_mesh(tmp, e)
            out[f"generate/{e.id}/vertices"] = np.asarray(mesh.vertices)
            out[f"generate/{e.id}/faces"] = np.asarray(mesh.faces)
            out[f"generate/{e.id}/poses"] = e.stable_poses
            out[f"generate/{e.id}/probabilities"] = e.stable_probabilities
    return out


def record(mesh_dir: Path, grasps_from: Path | None = None) -> dict[str, np.ndarray]:
    """Every stage on the shared meshes of ``mesh_dir``; keys are ``stage/object/array``."""
    from dexgen.common.transforms import invert, rotate_vectors, transform_points
    from dexgen.grasps.collision import approach_frames
    from dexgen.grasps.labels import LabelConfig, is_positive, label_object
    from dexgen.grasps.objects import GraspObject
    from dexgen.meshes.intake import load_entry_mesh, read_manifest, stable_poses
    from dexgen.physics.trials import PhysicsScene
    from dexgen.scene.noise import apply_depth_noise
    from dexgen.scene.sensor import SensorConfig, apply_sensor_noise
    from dexgen.scene.state import StateConfig, sample_view

    other = dict(np.load(grasps_from)) if grasps_from else None
    cfg = LabelConfig()
    out: dict[str, np.ndarray] = {}
    entries = read_manifest(mesh_dir)
    for i, e in enumerate(entries):
        log.info("record: %s (%d/%d)", e.id, i + 1, len(entries))
        mesh = load_entry_mesh(mesh_dir, e)
        T, p = stable_poses(mesh, 0.0)
        out[f"poses/{e.id}/poses"], out[f"poses/{e.id}/probabilities"] = T, p
        obj = GraspObject(mesh, e.id)
        states = [sample_view(np.random.default_rng([i, v]), e, i, v % len(e.stable_poses),
                              StateConfig()) for v in range(VIEWS)]
        for v, s in enumerate(states):
            depth, mask = obj.render(s.X_WO, s.X_WC, s.intrinsics)
            out[f"render/{e.id}/depth{v}"], out[f"render/{e.id}/mask{v}"] = depth, mask
            out[f"sensor/{e.id}/sensor{v}"] = apply_sensor_noise(
                depth, s.intrinsics, np.random.default_rng([i, v, 1]), SensorConfig())
            out[f"sensor/{e.id}/dexnet{v}"] = apply_depth_noise(
                depth, np.random.default_rng([i, v, 2]))
        labels = label_object(obj, e.stable_poses, np.random.default_rng([i, 3]), cfg)
        out[f"labels/{e.id}/centers"] = labels.grasps.centers
        out[f"labels/{e.id}/axes"] = labels.grasps.axes
        out[f"labels/{e.id}/robust_epsilon"] = labels.robust.robust_epsilon
        out[f"labels/{e.id}/table_parallel"] = labels.table_parallel
        out[f"labels/{e.id}/collision_free"] = labels.collision_free
        out[f"labels/{e.id}/positive"] = is_positive(
            labels.robust.robust_epsilon[None, :], labels.collision_free, cfg.threshold)

        # Physics: the first TRIALS table-parallel grasps of the first pose, approached from
        # straight above, in the state of the first view.
        src = other if other is not None else out
        centers = src.get(f"labels/{e.id}/centers")
        if centers is None:
            continue
        axes, parallel = src[f"labels/{e.id}/axes"], src[f"labels/{e.id}/table_parallel"]
        s = states[0]
        chosen = np.flatnonzero(parallel[0])[:TRIALS]
        scene = PhysicsScene(mesh, cfg.gripper)
        X_OG = []
        for g in chosen:
            c_W = transform_points(s.X_WO, centers[g:g + 1])[0]
            a_W = rotate_vectors(s.X_WO, axes[g:g + 1])[0]
            X_OG.append(invert(s.X_WO) @ approach_frames(c_W, a_W, (0.0,))[0])
        results = [scene.trial(s.X_WO, X, s.mu) for X in X_OG]
        out[f"physics/{e.id}/X_OG"] = np.array(X_OG).reshape(-1, 4, 4)
        out[f"physics/{e.id}/held"] = np.array([r.held for r in results], bool)
        out[f"physics/{e.id}/strict"] = np.array([r.strict for r in results], bool)
        out[f"physics/{e.id}/rise"] = np.array([r.rise for r in results])
        out[f"physics/{e.id}/slip"] = np.array([r.slip for r in results])
        out[f"physics/{e.id}/settle_deg"] = np.array([r.settle_deg for r in results])
    return out


def _stage(key: str) -> str:
    return key.split("/", 1)[0]


def compare(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> list[dict]:
    """One row per stage: arrays compared, bit-identical ones, shape changes, the largest
    absolute difference, and the outcomes (booleans) that flip."""
    rows = {}
    for key in sorted(set(a) | set(b)):
        if key == "versions":
            continue
        r = rows.setdefault(_stage(key), {"stage": _stage(key), "arrays": 0, "identical": 0,
                                          "shape_changed": 0, "max_abs_diff": 0.0,
                                          "worst": "", "flipped": 0, "compared": 0})
        r["arrays"] += 1
        if key not in a or key not in b:
            r["shape_changed"] += 1
            continue
        x, y = a[key], b[key]
        if x.shape != y.shape:
            r["shape_changed"] += 1
            continue
        if np.array_equal(x, y):
            r["identical"] += 1
        if x.dtype == bool:
            r["flipped"] += int(np.sum(x != y))
            r["compared"] += int(x.size)
        elif x.size:
            d = float(np.max(np.abs(x.astype(np.float64) - y.astype(np.float64))))
            if d > r["max_abs_diff"]:
                r["max_abs_diff"], r["worst"] = d, key
    return list(rows.values())


def compare_folders(a_dir: Path, b_dir: Path) -> list[dict]:
    """Object by object, two mesh folders made by the same recipe in two environments: the file
    identical; the same solid (volume, principal moments, the sorted distances of the vertices
    from the centre of mass, all to 1e-6 relative); its frame moved (vertices more than 1 um from
    the other's nearest vertex); the stable poses' count and largest probability change (sorted)."""
    import trimesh
    from scipy.spatial import cKDTree

    from dexgen.meshes.intake import load_entry_mesh, read_manifest

    b_entries = {e.id: e for e in read_manifest(b_dir)}
    rows = []
    for ea in read_manifest(a_dir):
        eb = b_entries.get(ea.id)
        if eb is None:
            rows.append({"id": ea.id, "missing": True})
            continue
        ma, mb = load_entry_mesh(a_dir, ea), load_entry_mesh(b_dir, eb)
        row = {"id": ea.id, "family": ea.id.rsplit("-", 1)[-1], "identical": ea.sha256 == eb.sha256,
               "same_count": len(ma.vertices) == len(mb.vertices)}

        def invariants(m: trimesh.Trimesh) -> np.ndarray:
            r = np.sort(np.linalg.norm(m.vertices - m.center_mass, axis=1))
            return np.concatenate([[m.volume], np.linalg.eigvalsh(m.moment_inertia), r])

        ia, ib = invariants(ma), invariants(mb)
        row["same_solid"] = bool(row["same_count"] and np.allclose(ia, ib, rtol=1e-6, atol=1e-9))
        row["frame_moved"] = bool(cKDTree(mb.vertices).query(ma.vertices)[0].max() > 1e-6)
        pa, pb = np.sort(ea.stable_probabilities), np.sort(eb.stable_probabilities)
        row["poses"] = (len(pa), len(pb))
        row["max_probability_change"] = (float(np.abs(pa - pb).max()) if len(pa) == len(pb)
                                         else float("nan"))
        rows.append(row)
    return rows


def _load(path: str) -> dict[str, np.ndarray]:
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("meshes", help="make the shared mesh folder")
    m.add_argument("out")
    m.add_argument("--count", type=int, default=12)
    r = sub.add_parser("record", help="run every stage on a shared mesh folder")
    r.add_argument("meshes")
    r.add_argument("--out", required=True)
    r.add_argument("--generate", type=int, default=12, help="procedural objects made again")
    r.add_argument("--grasps-from", help="another record whose grasps the physics stage runs")
    c = sub.add_parser("compare", help="compare two records")
    c.add_argument("a")
    c.add_argument("b")
    f = sub.add_parser("folders", help="compare two mesh folders of one recipe, object by object")
    f.add_argument("a")
    f.add_argument("b")
    f.add_argument("--out", help="the per-object rows (JSON)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.cmd == "meshes":
        make_meshes(Path(args.out), args.count)
        return 0
    if args.cmd == "record":
        out = record(Path(args.meshes), Path(args.grasps_from) if args.grasps_from else None)
        out.update(record_generate(args.generate))
        out["versions"] = np.array(json.dumps(versions()))
        np.savez_compressed(args.out, **out)
        log.info("wrote %s (%d arrays)", args.out, len(out))
        return 0
    if args.cmd == "folders":
        rows = compare_folders(Path(args.a), Path(args.b))
        if args.out:
            Path(args.out).write_text(json.dumps(rows, indent=1))
        for fam in sorted({r.get("family", "?") for r in rows}):
            rs = [r for r in rows if r.get("family") == fam]
            changed = [r for r in rs if r["max_probability_change"] > 1e-6
                       or r["poses"][0] != r["poses"][1]]
            log.info("%-12s objects %4d  identical files %4d  same solid %4d  frame moved %4d  "
                     "poses changed %4d (largest probability change %.2g)", fam, len(rs),
                     sum(r["identical"] for r in rs), sum(r["same_solid"] for r in rs),
                     sum(r["frame_moved"] for r in rs), len(changed),
                     max([r["max_probability_change"] for r in changed], default=0.0))
        return 0
    a, b = _load(args.a), _load(args.b)
    va, vb = json.loads(str(a["versions"])), json.loads(str(b["versions"]))
    for k in sorted(set(va) | set(vb)):
        if va.get(k) != vb.get(k):
            log.info("%-11s %s -> %s", k, va.get(k), vb.get(k))
    log.info("%-9s %7s %9s %7s %13s %9s  %s", "stage", "arrays", "identical", "shape",
             "max |diff|", "flipped", "worst")
    for r in compare(a, b):
        flips = f"{r['flipped']}/{r['compared']}" if r["compared"] else "-"
        log.info("%-9s %7d %9d %7d %13.3g %9s  %s", r["stage"], r["arrays"], r["identical"],
                 r["shape_changed"], r["max_abs_diff"], flips, r["worst"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
