"""The ``gqcnn clutter`` subcommand: the clutter-removal protocol on heaps of a mesh folder."""

from __future__ import annotations

import argparse
import sys

from dexgen.cli.command import SEED, fail, int_in


def _clutter(args: argparse.Namespace) -> int:
    from dexgen.common.files import output_dir, write_json, write_text
    from dexgen.common.stats import wilson_interval
    from dexgen.scene.heap import HeapConfig
    from gqcnn.clutter import run_clutter

    try:
        out = output_dir(args.out, "clutter report folder") if args.out else None
        scene = HeapConfig(kind=args.scene, objects=args.objects)
        report = run_clutter(args.model, args.meshes, scene, args.rounds, args.seed)
    except (ValueError, FileNotFoundError, ImportError) as exc:
        return fail("gqcnn", str(exc))
    lines = [f"# Clutter removal: {args.rounds} rounds of {args.scene} heaps of {args.objects} "
             f"objects on {args.meshes}\n\n", f"Model `{args.model}`, seed {args.seed}. GSR = "
             "successful grasps / attempts; DR = objects removed / objects placed (95 % Wilson "
             "intervals); a round ends when the heap is clear, no grasp is found, or after 2 "
             "failures in a row.\n\n",
             "| policy | GSR (95 % CI) | DR (95 % CI) | attempts | objects placed |\n",
             "|---|---|---|---|---|\n"]
    for name, p in report["policies"].items():
        g = wilson_interval(p["successes"], p["attempts"])
        d = wilson_interval(p["successes"], p["placed"])
        p["gsr_ci95"], p["dr_ci95"] = list(g), list(d)
        lines.append(f"| {name} | {p['gsr']:.1%} ({g[0]:.1%}–{g[1]:.1%}) | {p['dr']:.1%} "
                     f"({d[0]:.1%}–{d[1]:.1%}) | {p['attempts']} | {p['placed']} |\n")
        sys.stderr.write(f"{name:>8}: GSR {p['gsr']:.1%} [{g[0]:.1%}, {g[1]:.1%}], DR "
                         f"{p['dr']:.1%} [{d[0]:.1%}, {d[1]:.1%}] ({p['successes']} of "
                         f"{p['attempts']} attempts, {p['placed']} objects)\n")
    if out is not None:
        write_json(out / "report.json", report)
        write_text(out / "report.md", "".join(lines))
        sys.stderr.write(f"report in {out}/report.md\n")
    return 0


def register(sub) -> None:
    c = sub.add_parser("clutter", help="clear heaps of objects grasp by grasp in MuJoCo: GSR "
                       "and DR of the GQ-CNN and a random candidate (extra [physics])")
    c.add_argument("model")
    c.add_argument("--meshes", required=True, help="the objects' mesh folder (held out)")
    c.add_argument("--scene", choices=("pile", "packed", "bin"), default="pile")
    c.add_argument("--rounds", type=int_in(1, 100_000), default=100)
    c.add_argument("--objects", type=int_in(1, 25), default=5)
    c.add_argument("--seed", type=SEED, default=0)
    c.add_argument("--out", default=None, help="folder for report.md and report.json")
    c.set_defaults(func=_clutter)
