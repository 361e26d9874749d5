"""The ``gqcnn`` command: a table of contents of what the package runs.

    gqcnn train CONFIG --dataset DIR --out MODEL_DIR   train a GQ-CNN (resumable)
    gqcnn analyze MODEL DATASET                        validation metrics, plots, baseline
    gqcnn plan MODEL --depth D.npy --intrinsics F      plan a grasp on a depth image
"""

from __future__ import annotations

import argparse
import logging
import sys

from . import __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gqcnn", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"gqcnn {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True)
    from . import plan_cmd, train_cmd

    plan = sub.add_parser("plan", help="plan a parallel-jaw grasp on a depth image")
    plan_cmd.add_arguments(plan)
    plan.set_defaults(func=plan_cmd.run)
    train_cmd.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
