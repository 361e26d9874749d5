"""The ``dexgen`` command: a table of contents of what the package runs.

    dexgen quality FILE.json | -              every quality measure of one grasp or a list of grasps
    dexgen meshes import SRC_DIR OUT_DIR      clean, scale and pose a folder of mesh files
    dexgen meshes generate OUT_DIR -n N -s S  procedural objects (the built-in data)
    dexgen meshes import-pybullet OUT_DIR     pybullet_data's objects (train and heldout)
    dexgen meshes merge OUT_DIR SRC_DIR...    one mesh folder from several
    dexgen physics-check SOURCE --out DIR     the labels executed in MuJoCo: how often they agree
    dexgen show-setup SETUP --out F.png       a setup's gripper and camera drawn
    dexgen show-scene MESH_DIR --out F.png    a heap settled in MuJoCo, its depth and instances
    dexgen show-state CONFIG --seed S --out F a sampled state's depth image and mask
    dexgen show-grasps MESH --out F.png       a mesh's grasps coloured by robust epsilon
    dexgen label-stats MESH_DIR               positive rates of the grasp labels, per object
    dexgen snapshot MESH_DIR --out DIR        one rendered, noisy image to plan on (gqcnn plan)
    dexgen generate CONFIG --out DIR          the sharded HDF5 dataset (parallel, resumable)
    dexgen inspect DIR                        counts, positive rates, checksums
    dexgen concat OUT SRC... --meshes DIR     one dataset from several on different objects
    dexgen recrop SRC OUT --crop-size N       the same rows with their crops cut again
    dexgen show DIR --out F.png               random datapoints and one view with its grasps

Every command module imports only argparse-level code at the top and its heavy dependencies
(numpy, trimesh, Embree, h5py, matplotlib, MuJoCo) inside the command, so that ``--help`` and a
usage error answer at once.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time

from dexgen import __version__
from dexgen.cli import (
    dataset_cmd,
    grasps_cmd,
    meshes_cmd,
    physics_cmd,
    scene_cmd,
    setup_cmd,
    snapshot_cmd,
)
from dexgen.cli.command import SEED, WORKERS, command_parser, fail, int_in, run_command

log = logging.getLogger("dexgen")


def _cmd_quality(args: argparse.Namespace) -> int:
    from dexgen.mechanics.evaluate import GraspInputError, evaluate_grasps, parse_grasps

    source = "standard input" if args.file == "-" else args.file
    try:
        if args.file == "-":
            data = json.load(sys.stdin)
        else:
            with open(args.file, encoding="utf-8") as fh:
                data = json.load(fh)
    except OSError as exc:
        return _fail(f"cannot read {source}: {exc.strerror}")
    except json.JSONDecodeError as exc:
        return _fail(f"{source} is not valid JSON: {exc}")
    except RecursionError:
        return _fail(f"{source}: nested too deeply to be a grasp")
    except UnicodeDecodeError as exc:
        return _fail(f"{source} is not UTF-8 text ({exc.reason})")
    t0 = time.perf_counter()
    try:
        grasps = parse_grasps(data)
    except GraspInputError as exc:
        return _fail(f"{source}: {exc}")
    results = evaluate_grasps(grasps, workers=args.workers)
    log.info("evaluated %d grasps in %.2f s", len(results), time.perf_counter() - t0)
    out = results if isinstance(data, list) else results[0]
    # strict JSON: a measure that is undefined for a grasp (NaN, infinite) is written as null
    sys.stdout.write(json.dumps(_finite_or_null(out), indent=args.indent, allow_nan=False)
                     + "\n")
    return 0


def _finite_or_null(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite_or_null(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_finite_or_null(x) for x in v]
    return v


def _cmd_show_state(args: argparse.Namespace) -> int:
    import numpy as np

    from dexgen.common.config import ConfigError, load_config
    from dexgen.dataset.pictures import save_state_picture
    from dexgen.meshes.intake import load_entry_mesh, read_manifest
    from dexgen.scene.noise import apply_image_noise
    from dexgen.scene.render import DepthRenderer
    from dexgen.scene.state import SceneConfig, sample_state

    try:
        cfg = load_config(SceneConfig, args.config)
        meshes = read_manifest(cfg.meshes_dir)
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        return _fail(str(exc))
    rng = np.random.default_rng(args.seed)
    state = sample_state(rng, meshes, cfg.state)
    mesh = load_entry_mesh(cfg.meshes_dir, meshes[state.object_index], verify=True)
    depth, mask = DepthRenderer(mesh).render(state.X_WO, state.X_WC, state.intrinsics)
    title = f"seed {args.seed}: {state.describe()}"
    if args.noise != "none":
        depth = apply_image_noise(args.noise, depth, state.intrinsics, rng)
        title += f" | {args.noise} noise"
    save_state_picture(depth, mask, title, args.out)
    sys.stderr.write(f"wrote {args.out}: {state.describe()}\n")
    return 0


def _cmd_generate(args: argparse.Namespace) -> int:
    from dexgen.common.config import ConfigError, load_config
    from dexgen.dataset.pipeline import DatasetConfig, generate_dataset

    try:
        cfg = load_config(DatasetConfig, args.config)
        if args.meshes:
            import dataclasses

            cfg = dataclasses.replace(cfg, meshes_dir=args.meshes)
        setup = None
        if args.setup:
            from dexgen.dataset.setups import apply_setup, load_setup, setup_path

            setup = load_setup(args.setup)
            cfg = apply_setup(cfg, setup, args.config, str(setup_path(args.setup)))
        t0 = time.perf_counter()
        manifest = generate_dataset(cfg, args.out, args.workers, args.backend, args.ray_address,
                                    setup.to_json() if setup else None)
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        return _fail(str(exc))
    dt = time.perf_counter() - t0
    sys.stderr.write(f"{args.out}: {manifest['datapoints']} datapoints in "
                     f"{len(manifest['shards'])} shards from {len(manifest['objects'])} objects, "
                     f"positive rate {manifest['positive_rate']:.1%}, {dt:.1f} s\n")
    return 0


def _cmd_inspect(args: argparse.Namespace) -> int:
    from dexgen.dataset.shards import ShardError, read_manifest, verify_dataset

    try:
        manifest = read_manifest(args.dir)
        problems = verify_dataset(args.dir)
    except ShardError as exc:
        return _fail(str(exc))
    lines = [f"dataset {args.dir}: {manifest['datapoints']} datapoints, "
             f"{len(manifest['shards'])} shards, {len(manifest['objects'])} objects, "
             f"{manifest['images']} images, seed {manifest['seed']}",
             f"positives {manifest['positives']} ({manifest['positive_rate']:.1%}), split "
             f"{len(manifest['split']['train'])} train / "
             f"{len(manifest['split']['validation'])} validation objects",
             *_physics_line(manifest),
             f"{'object':<34}{'split':<12}{'grasps':>7}{'points':>8}{'positive':>10}"]
    for o in manifest["objects"]:
        rate = o["positives"] / o["datapoints"] if o["datapoints"] else float("nan")
        lines.append(f"{o['id']:<34}{o['split']:<12}{o['grasps']:>7}{o['datapoints']:>8}"
                     f"{rate:>10.1%}")
    stage = manifest.get("stage_seconds", {})
    total = sum(stage.values()) or 1.0
    lines.append("time by stage: " + ", ".join(f"{k} {v / total:.0%}" for k, v in stage.items()))
    sys.stdout.write("\n".join(lines) + "\n")
    if problems:
        for p in problems:
            sys.stderr.write(f"dexgen: error: {p}\n")
        return 1
    sys.stderr.write(f"all {len(manifest['shards'])} shard checksums verified\n")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    import numpy as np

    from dexgen.dataset.pictures import save_dataset_picture
    from dexgen.dataset.pipeline import dataset_config
    from dexgen.dataset.shards import (
        HAND_POSE,
        ShardError,
        read_manifest,
        read_shard,
        read_view_image,
        read_views,
        verify_shard,
    )
    from dexgen.grasps.labels import is_positive
    from dexgen.meshes.intake import load_entry_mesh
    from dexgen.meshes.intake import read_manifest as read_meshes
    from dexgen.scene.render import DepthRenderer

    try:
        manifest = read_manifest(args.dir)
        cfg = dataset_config(manifest, f"{args.dir}/manifest.json")
        if not manifest["shards"]:
            return _fail(f"{args.dir}/manifest.json: the dataset has no shards")
        data = read_shard(verify_shard(args.dir, manifest["shards"][0]))
        views = read_views(args.dir)
    except (ShardError, ValueError) as exc:
        return _fail(str(exc))
    delta = cfg.labels.threshold
    rng = np.random.default_rng(args.seed)
    n = len(data["hand_poses"])
    pick = np.sort(rng.choice(n, size=min(args.count, n), replace=False))
    q = data["robust_ferrari_canny"]
    pos = is_positive(q, data["collision_free"], delta)
    image = int(data["image_labels"][pick[0]])
    rows = np.flatnonzero(data["image_labels"] == image)
    k = views.index(image)
    stored = read_view_image(args.dir, k)
    if stored is not None:
        stored = stored[0]
    elif views.object_indices is not None:  # a heap
        from dexgen.scene.heap import HeapRenderer

        entries = read_meshes(manifest["meshes_dir"])
        keep = views.object_indices[k] >= 0
        meshes = [load_entry_mesh(manifest["meshes_dir"], entries[int(i)])
                  for i in views.object_indices[k][keep]]
        stored = HeapRenderer(meshes, views.X_WO[k][keep]).render(views.X_WC[k],
                                                                  cfg.state.intrinsics)[0]
    else:
        entries = read_meshes(manifest["meshes_dir"])
        mesh = load_entry_mesh(manifest["meshes_dir"], entries[int(views.obj_labels[k])])
        stored = DepthRenderer(mesh).render(views.X_WO[k], views.X_WC[k],
                                            cfg.state.intrinsics)[0]
    proj = cfg.projection
    title = (f"{args.dir}: {manifest['datapoints']} datapoints, positive rate "
             f"{manifest['positive_rate']:.1%} (robust epsilon > {delta} and collision-free)")
    save_dataset_picture(data["depth_ims_tf_table"][pick], data["hand_poses"][pick], q[pick],
                         pos[pick], stored, data["hand_poses"][rows], pos[rows],
                         proj.out_size / proj.crop_px(cfg.state.intrinsics.fx, data[
                             "hand_poses"][pick, HAND_POSE["depth"]]), title, args.out)
    sys.stderr.write(f"wrote {args.out}\n")
    return 0


def _physics_line(manifest: dict) -> list[str]:
    """The physical labels' line of ``dexgen inspect`` (none without them)."""
    c = manifest.get("physics")
    if not c:
        return []
    rate = c["physics_held"] / c["physics_executed"] if c["physics_executed"] else float("nan")
    return [f"physical labels (MuJoCo): {c['physics_executed']} image-sampled rows executed, "
            f"{c['physics_held']} held ({rate:.1%})"]


def _fail(message: str) -> int:
    return fail("dexgen", message)


def build_parser() -> argparse.ArgumentParser:
    parser, sub = command_parser("dexgen", __doc__, __version__)
    q = sub.add_parser("quality", help="grasp quality measures of grasps given as JSON")
    q.add_argument("file", help="JSON file with one grasp or a list of grasps, or - for stdin")
    q.add_argument("--workers", type=WORKERS, default=None,
                   help="processes for hulls (default: all)")
    q.add_argument("--indent", type=int_in(0, 16), default=None, help="indent the JSON output")
    q.set_defaults(func=_cmd_quality)

    meshes_cmd.register(sub)
    physics_cmd.register(sub)
    setup_cmd.register(sub)
    scene_cmd.register(sub)
    show = sub.add_parser("show-state", help="draw a sampled state's depth image and mask")
    show.add_argument("config", help="YAML scene config (see configs/scene.yaml)")
    show.add_argument("--seed", type=SEED, default=0)
    show.add_argument("--out", required=True, help="PNG file to write")
    show.add_argument("--noise", nargs="?", const="dexnet", default="none",
                      choices=("none", "sensor", "dexnet"),
                      help="image noise: the structured-light sensor model or Dex-Net's "
                           "training noise (--noise alone: dexnet)")
    show.set_defaults(func=_cmd_show_state)
    grasps_cmd.register(sub)
    snapshot_cmd.register(sub)
    g = sub.add_parser("generate", help="generate a sharded HDF5 grasp dataset")
    g.add_argument("config", help="YAML dataset config (configs/default.yaml, configs/smoke.yaml)")
    g.add_argument("--out", required=True, help="dataset folder")
    g.add_argument("--workers", type=WORKERS, default=1)
    g.add_argument("--backend", choices=("process", "ray"), default="process")
    g.add_argument("--ray-address", default=None,
                   help="an existing Ray cluster (e.g. ray://head:10001 or auto); default: a "
                        "local Ray instance with --workers CPUs")
    g.add_argument("--meshes", default=None, help="override the config's meshes_dir")
    g.add_argument("--setup", default=None, metavar="NAME_OR_FILE",
                   help="the gripper and camera: a shipped setup (dexnet2, robotiq_d435) or a "
                        "setup YAML file (configs/setups/); default: the config's own values")
    g.set_defaults(func=_cmd_generate)
    ins = sub.add_parser("inspect", help="counts, positive rates, and checksum verification")
    ins.add_argument("dir")
    ins.set_defaults(func=_cmd_inspect)
    dataset_cmd.register(sub)
    sh = sub.add_parser("show", help="a grid of random datapoints and one view with its grasps")
    sh.add_argument("dir")
    sh.add_argument("--out", required=True)
    sh.add_argument("--count", type=int_in(1), default=48)
    sh.add_argument("--seed", type=SEED, default=0)
    sh.set_defaults(func=_cmd_show)
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_command(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
