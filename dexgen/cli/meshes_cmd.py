"""``dexgen meshes``: mesh intake (import, generate, import-pybullet) and merging folders."""

from __future__ import annotations

import argparse
import sys

from dexgen.cli.command import SEED, WORKERS, fail, int_in


def _mesh_config(args: argparse.Namespace):
    """The MeshConfig of the flags, checked as a config file's values would be."""
    from dexgen.common.config import from_dict
    from dexgen.meshes.intake import MeshConfig

    extent = None if args.keep_scale else args.min_extent
    given = {"max_faces": args.max_faces} if args.max_faces is not None else {}
    return from_dict(MeshConfig, {"target_min_extent": extent,
                                  "min_stable_probability": args.min_probability,
                                  "max_hole_edges": args.max_hole_edges,
                                  "settle_check": args.settle_check, **given}, "command line")


def _report_meshes(manifest: dict, out_dir: str) -> int:
    n_ok, bad = len(manifest["meshes"]), manifest["rejected"]
    skipped = manifest.get("skipped", [])
    sys.stderr.write(f"{n_ok} meshes written to {out_dir}, {len(bad)} rejected"
                     + (f", {len(skipped)} other entries skipped" if skipped else "") + "\n")
    for r in bad:
        sys.stderr.write(f"  rejected {r['source']}: {r['reason']}\n")
    for r in skipped:
        sys.stderr.write(f"  skipped {r['source']}: {r['reason']}\n")
    return 0 if n_ok else 1


def _cmd_meshes_import(args: argparse.Namespace) -> int:
    from dexgen.meshes.intake import import_meshes

    try:
        manifest = import_meshes(args.src_dir, args.out_dir, _mesh_config(args), args.workers)
    except (FileNotFoundError, ValueError, ImportError) as exc:
        return fail("dexgen", str(exc))
    return _report_meshes(manifest, args.out_dir)


def _cmd_meshes_generate(args: argparse.Namespace) -> int:
    from dexgen.meshes.procedural import generate_meshes

    try:
        manifest = generate_meshes(args.out_dir, args.count, args.seed, args.complexity,
                                   args.family, _mesh_config(args), args.workers)
    except (ValueError, ImportError) as exc:
        return fail("dexgen", str(exc))
    return _report_meshes(manifest, args.out_dir)


def _cmd_meshes_import_pybullet(args: argparse.Namespace) -> int:
    from dexgen.meshes.pybullet import SPLITS, import_pybullet

    try:
        manifests = import_pybullet(args.out_dir, _mesh_config(args), args.workers, args.limit,
                                    tuple(args.split or SPLITS))
    except (RuntimeError, ValueError) as exc:
        return fail("dexgen", str(exc))
    codes = [_report_meshes(m, f"{args.out_dir}/{split}") for split, m in manifests.items()]
    return max(codes)


def _cmd_meshes_merge(args: argparse.Namespace) -> int:
    from dexgen.meshes.merge import merge_meshes

    try:
        manifest = merge_meshes(args.out_dir, args.src_dirs, first=args.first,
                                skip=args.skip)
    except (FileNotFoundError, ValueError) as exc:
        return fail("dexgen", str(exc))
    return _report_meshes(manifest, args.out_dir)


def register(sub) -> None:
    meshes = sub.add_parser("meshes", help="mesh intake").add_subparsers(dest="action",
                                                                          required=True)
    imp = meshes.add_parser("import", help="import a folder of OBJ/STL/PLY/OFF/GLB files")
    imp.add_argument("src_dir")
    imp.add_argument("out_dir")
    gen = meshes.add_parser("generate", help="make procedural objects")
    gen.add_argument("out_dir")
    gen.add_argument("-n", "--count", type=int_in(1), required=True)
    gen.add_argument("-s", "--seed", type=SEED, required=True)
    gen.add_argument("--complexity", type=int_in(1, 5), default=2,
                     help="1 (simple) to 5 (detailed)")
    gen.add_argument("--family", default=None,
                     help="convex, superquadric, union or extrusion (default: all, in turn)")
    pyb = meshes.add_parser("import-pybullet",
                            help="pybullet_data's random objects and single objects "
                                 "(extra [pybullet]) into OUT_DIR/train and OUT_DIR/heldout")
    pyb.add_argument("out_dir")
    pyb.add_argument("--limit", type=int_in(1), default=None, help="only the first N objects")
    pyb.add_argument("--split", action="append", choices=("train", "heldout"), default=None,
                     help="import only this split (repeatable; default both)")
    pyb.set_defaults(func=_cmd_meshes_import_pybullet)
    mrg = meshes.add_parser("merge", help="one mesh folder from several (ids must be unique)")
    mrg.add_argument("out_dir")
    mrg.add_argument("src_dirs", nargs="+")
    mrg.add_argument("--first", type=int, default=None, metavar="N",
                     help="only the first N meshes of each folder (so that a dataset's "
                          "max_objects draws on all of them)")
    mrg.add_argument("--skip", type=int_in(0), default=0, metavar="K",
                     help="leave out the first K meshes of each folder (before --first)")
    mrg.set_defaults(func=_cmd_meshes_merge)
    for p in (imp, gen, pyb):
        p.add_argument("--min-extent", type=float, default=0.04,
                       help="scale the smallest extent to this (m); default 0.04 as Dex-Net")
        p.add_argument("--keep-scale", action="store_true", help="keep the file's scale")
        p.add_argument("--min-probability", type=float, default=0.01,
                       help="drop stable poses less likely than this")
        p.add_argument("--max-hole-edges", type=int, default=64,
                       help="fill holes up to this many boundary edges")
        p.add_argument("--max-faces", type=int, default=None,
                       help="decimate meshes with more faces to this many first (default: "
                            "MeshConfig's, 200,000)")
        p.add_argument("--settle-check", action="store_true",
                       help="drop stable poses that turn > 5 deg when released in MuJoCo "
                            "(extra [physics])")
        p.add_argument("--workers", type=WORKERS, default=1)
    imp.set_defaults(func=_cmd_meshes_import)
    gen.set_defaults(func=_cmd_meshes_generate)
