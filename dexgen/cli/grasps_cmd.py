"""``dexgen show-grasps MESH --out F.png`` and ``dexgen label-stats MESH_DIR``: an object's grasp
labels, drawn and counted.

A label is one (stable pose, grasp) pair: the grasps are sampled once per object, and each of its
stable poses decides which of them are table-parallel (a datapoint) and collision-free. The
positive rate is the positives among the table-parallel pairs of every pose; an object none of
whose grasps is table-parallel in any pose has no datapoints, and says so instead of a rate.
"""

from __future__ import annotations

import argparse
import json
import sys

from dexgen.cli.command import SEED, WORKERS, fail, int_in


def _rate_text(positives: int, datapoints: int, poses: int) -> str:
    """The positive rate over ``datapoints`` table-parallel pairs of ``poses`` stable poses."""
    if not datapoints:
        return f"no table-parallel grasp in any of its {poses} stable poses (no datapoints)"
    return (f"positive rate {positives / datapoints:.1%} ({positives} of {datapoints} "
            f"table-parallel pose-grasp pairs over {poses} stable poses)")


def _cmd_show_grasps(args: argparse.Namespace) -> int:
    import numpy as np

    from dexgen.dataset.pictures import save_grasps_picture
    from dexgen.grasps.antipodal import close_jaws
    from dexgen.grasps.labels import LabelConfig, label_object
    from dexgen.grasps.objects import GraspObject
    from dexgen.meshes.intake import MeshConfig, MeshError, load_mesh_file, process_mesh

    try:
        raw = load_mesh_file(args.mesh)
        extent = None if args.keep_scale else args.min_extent
        mesh, _, poses, _ = process_mesh(raw, MeshConfig(target_min_extent=extent))
    except (MeshError, OSError, ValueError) as exc:
        return fail("dexgen", f"{args.mesh}: {exc}")
    cfg = LabelConfig()
    obj = GraspObject(mesh)
    labels = label_object(obj, poses, np.random.default_rng(args.seed), cfg)
    r = labels.robust.robust_epsilon
    g = labels.grasps
    if len(g):  # the contacts the closing jaws reach (the sampled ones where they miss)
        points, _, valid = close_jaws(obj.caster, g.centers, g.axes, cfg.gripper.max_width)
        points = np.where(valid[:, None, None], points, g.contacts)
    else:
        points = np.zeros((0, 2, 3))
    median = float(np.median(r)) if len(r) else 0.0
    above = float(np.mean(r > cfg.threshold)) if len(r) else 0.0
    rate = _rate_text(int(labels.positive(cfg.threshold).sum()),
                      int(labels.table_parallel.sum()), len(poses))
    title = (f"{args.mesh}: {len(r)} grasps, robust epsilon median {median:.2g}, "
             f"{above:.0%} above delta {cfg.threshold}; {rate}")
    save_grasps_picture(mesh, points, r, title, args.out)
    sys.stderr.write(f"wrote {args.out}: {title}\n")
    return 0


def _label_stats_job(args):
    import numpy as np

    from dexgen.dataset.pipeline import unit_seed
    from dexgen.grasps.labels import LabelConfig, label_object
    from dexgen.meshes.intake import load_entry_mesh

    mesh_dir, entry, seed = args
    cfg = LabelConfig()
    lab = label_object(load_entry_mesh(mesh_dir, entry, verify=True), entry.stable_poses,
                       np.random.default_rng(unit_seed(seed, entry.id)), cfg)
    pos = int(lab.positive(cfg.threshold).sum())
    n = int(lab.table_parallel.sum())
    return {"id": entry.id, "stable_poses": len(entry.stable_poses), "grasps": len(lab.grasps),
            "datapoints": n, "positives": pos, "positive_rate": pos / n if n else None,
            "force_closure": float(lab.robust.force_closure.mean()) if len(lab.grasps) else 0.0}


def _cmd_label_stats(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from dexgen.common.workers import process_pool
    from dexgen.meshes.intake import read_manifest

    try:
        entries = read_manifest(args.mesh_dir)[: args.limit]
    except (FileNotFoundError, ValueError) as exc:
        return fail("dexgen", str(exc))
    jobs = [(args.mesh_dir, e, args.seed) for e in entries]
    with process_pool(args.workers) as pool:
        rows = list(tqdm(pool.map(_label_stats_job, jobs), total=len(jobs), desc="label",
                         unit="obj", disable=None))
    n = sum(r["datapoints"] for r in rows)
    pos = sum(r["positives"] for r in rows)
    # strict JSON: the rate of an object (or a folder) with no datapoints is null, not NaN
    summary = {"objects": rows, "datapoints": n, "positives": pos,
               "positive_rate": pos / n if n else None}
    sys.stdout.write(json.dumps(summary, indent=1, allow_nan=False) + "\n")
    empty = sum(1 for r in rows if not r["datapoints"])
    rate = f"positive rate {pos / n:.1%}" if n else "no positive rate"
    sys.stderr.write(f"{len(rows)} objects, {n} table-parallel datapoints, {rate}"
                     + (f", {empty} of them without datapoints" if empty else "") + "\n")
    return 0


def register(sub) -> None:
    sg = sub.add_parser("show-grasps", help="draw a mesh's grasps coloured by robust epsilon")
    sg.add_argument("mesh", help="a mesh file (scaled as an import unless --keep-scale)")
    sg.add_argument("--out", required=True, help="PNG file to write")
    sg.add_argument("--seed", type=SEED, default=0)
    sg.add_argument("--min-extent", type=float, default=0.04,
                    help="scale the smallest extent to this (m), as dexgen meshes import does")
    sg.add_argument("--keep-scale", action="store_true", help="keep the file's scale")
    sg.set_defaults(func=_cmd_show_grasps)
    ls = sub.add_parser("label-stats", help="per-object and overall positive rates of a mesh "
                                            "folder's grasp labels (JSON on stdout)")
    ls.add_argument("mesh_dir")
    ls.add_argument("--limit", type=int_in(1), default=None, help="only the first N objects")
    ls.add_argument("--seed", type=SEED, default=0)
    ls.add_argument("--workers", type=WORKERS, default=2)
    ls.set_defaults(func=_cmd_label_stats)

