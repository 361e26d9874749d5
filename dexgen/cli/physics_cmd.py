"""``dexgen physics-check``: the MuJoCo audit of a dataset's or mesh folder's labels."""

from __future__ import annotations

import argparse
import sys

from dexgen.cli.command import SEED, WORKERS, fail


def run(args: argparse.Namespace) -> int:
    from dexgen.audit.physics_check import AuditConfig, physics_check
    from dexgen.common.config import ConfigError, load_config, with_overrides

    try:
        audit = load_config(AuditConfig, args.config) if args.config else AuditConfig()
        over = {k: v for k, v in (("objects", args.objects), ("grasps", args.grasps),
                                  ("seed", args.seed),
                                  ("perturbed", args.perturbed)) if v is not None}
        physics = {k: v for k, v in (("grip_force", args.grip_force),
                                     ("protocol", args.protocol)) if v is not None}
        audit = with_overrides(audit, {**over, "physics": physics})
        report = physics_check(args.source, args.out, audit, args.workers,
                               dataset_config=args.dataset_config)
    except (ConfigError, FileNotFoundError, ValueError, ImportError) as exc:
        return fail("dexgen", str(exc))
    a = report["strict"]
    sys.stderr.write(f"{args.out}: {report['trials']} trials on {report['objects']} objects, "
                     f"agreement {a['agreement']['value']:.1%}, precision "
                     f"{a['precision']['value']:.1%} (strict), "
                     f"{report['trials_per_second']:.1f} trials/s\n")
    return 0


def register(sub) -> None:
    pc = sub.add_parser("physics-check", help="execute a dataset's (or mesh folder's) labelled "
                        "grasps in MuJoCo and report how often the labels agree (extra [physics])")
    pc.add_argument("source", help="a dataset folder or a mesh folder")
    pc.add_argument("--out", required=True, help="report folder")
    pc.add_argument("--config", default=None, help="YAML audit config (dexgen.audit.physics_check."
                    "AuditConfig: objects, grasps, seed, physics)")
    pc.add_argument("--dataset-config", default=None, help="for a mesh folder: label it as this "
                    "dataset config (YAML, as dexgen generate takes, e.g. configs/default.yaml) "
                    "does; default the built-in defaults")
    pc.add_argument("--objects", type=int, default=None, help="objects to audit (default 20)")
    pc.add_argument("--grasps", type=int, default=None, help="grasps per object (default 25)")
    pc.add_argument("--seed", type=SEED, default=None)
    pc.add_argument("--perturbed", type=int, default=None, help="per grasp, this many more "
                    "executions under the labels' pose and friction perturbations (default 0)")
    pc.add_argument("--grip-force", type=float, default=None, help="N (default 20)")
    pc.add_argument("--protocol", choices=("default", "fast"), default=None)
    pc.add_argument("--workers", type=WORKERS, default=2)
    pc.set_defaults(func=run)
