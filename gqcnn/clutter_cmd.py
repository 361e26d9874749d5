"""The ``gqcnn clutter`` subcommand: the clutter-removal protocol on heaps of a mesh folder."""

from __future__ import annotations

import argparse
import sys

from dexgen.cli.command import SEED, WORKERS, fail, int_in
from gqcnn.clutter_report import EXTRA_POLICIES, ORACLE_TRIES, POLICIES


def _policies(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    known = POLICIES + EXTRA_POLICIES
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"expected a comma list of {', '.join(known)}, "
                                         f"got {text!r}")
    return names


def _clutter(args: argparse.Namespace) -> int:
    from dexgen.common.files import output_dir, write_json, write_text
    from dexgen.scene.heap import HeapConfig
    from gqcnn.clutter_report import markdown, save_plots, with_intervals
    from gqcnn.clutter_run import run_clutter

    try:
        out = output_dir(args.out, "clutter report folder") if args.out else None
        scene = HeapConfig(kind=args.scene, objects=args.objects)
        names = args.policies
        if args.volume_model is not None and "volumetric" not in names:
            names = (*names, "volumetric")
        if "volumetric" in names and args.volume_model is None:
            raise ValueError("the volumetric policy needs --volume-model DIR (gqcnn train "
                             "with a kind: volumetric config)")
        if args.dense_model is not None and "dense" not in names:
            names = (*names, "dense")
        if "dense" in names and args.dense_model is None:
            raise ValueError("the dense policy needs --dense-model DIR (gqcnn train "
                             "configs/train_angular.yaml)")
        report, gallery = run_clutter(args.model, args.meshes, scene, args.rounds, args.seed,
                                      names, args.max_failures, args.workers,
                                      args.oracle_tries, {k: v for k, v in (
                                          ("volumetric", args.volume_model),
                                          ("dense", args.dense_model)) if v is not None},
                                      args.min_q)
    except (ValueError, FileNotFoundError, ImportError) as exc:
        return fail("gqcnn", str(exc))
    with_intervals(report)
    for name, p in report["policies"].items():
        g, d = p["gsr_ci95"], p["dr_ci95"]
        sys.stderr.write(f"{name:>8}: GSR {p['gsr']:.1%} [{g[0]:.1%}, {g[1]:.1%}], DR "
                         f"{p['dr']:.1%} [{d[0]:.1%}, {d[1]:.1%}] ({p['successes']} of "
                         f"{p['attempts']} attempts, {p['placed']} objects)\n")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "report.json", report)
        write_text(out / "report.md", markdown(report))
        save_plots(out, report, gallery)
        sys.stderr.write(f"report in {out}/report.md\n")
    return 0


def register(sub) -> None:
    c = sub.add_parser("clutter", help="clear heaps of objects grasp by grasp in MuJoCo: GSR "
                       "and DR of the GQ-CNN, the logistic baseline, a random candidate and "
                       "the physical oracle (extra [physics])")
    c.add_argument("model")
    c.add_argument("--meshes", required=True, help="the objects' mesh folder (held out)")
    c.add_argument("--scene", choices=("pile", "packed", "bin"), default="pile")
    c.add_argument("--rounds", type=int_in(1, 100_000), default=100)
    c.add_argument("--objects", type=int_in(1, 25), default=5)
    c.add_argument("--seed", type=SEED, default=0)
    c.add_argument("--policies", type=_policies, default=POLICIES,
                   help="comma list of gqcnn, logistic, random, oracle, volumetric, dense "
                        "(default the first four; volumetric with --volume-model, dense with "
                        "--dense-model)")
    c.add_argument("--volume-model", default=None, metavar="DIR",
                   help="a volumetric model folder: adds the volumetric policy (the image "
                        "fused into the workspace's TSDF, the network's best clear grasp)")
    c.add_argument("--dense-model", default=None, metavar="DIR",
                   help="an angular GQ-CNN (gqcnn train configs/train_angular.yaml): adds the "
                        "dense policy (every cell, angle and depth of the image scored at once)")
    c.add_argument("--max-failures", type=int_in(1, 100), default=2,
                   help="failures in a row that end a round")
    c.add_argument("--oracle-tries", type=int_in(1, 10_000), default=ORACLE_TRIES,
                   help="candidates the physical oracle tries per step")
    c.add_argument("--min-q", type=float, default=0.0, metavar="Q",
                   help="the scoring policies (gqcnn, dense, volumetric) give no grasp, ending "
                        "the round, when their best grasp's q is below Q (default 0: always "
                        "try); the report shows what each higher threshold would give")
    c.add_argument("--workers", type=WORKERS, default=1)
    c.add_argument("--out", default=None,
                   help="folder for report.md, report.json, rates.png, thresholds.png and "
                        "gallery.png")
    c.set_defaults(func=_clutter)
