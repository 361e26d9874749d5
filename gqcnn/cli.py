"""The ``gqcnn`` command: a table of contents of what the package runs.

    gqcnn train CONFIG --dataset DIR --out MODEL_DIR   train a GQ-CNN (resumable)
    gqcnn analyze MODEL DATASET                        validation metrics and plots
    gqcnn plan MODEL --depth D.npy --intrinsics F      plan a grasp on a depth image
    gqcnn baseline MODEL DATASET                       refit the logistic-regression baseline
    gqcnn evaluate MODEL --meshes DIR                  the policy and baselines on held-out meshes
    gqcnn clutter MODEL --meshes DIR                   clear heaps grasp by grasp: GSR and DR
    gqcnn serve MODEL [--port 8000]                    the policy as a web service (FastAPI)

The command modules import only argparse-level code at the top and torch, numpy, cv2 and the
planner inside the commands, so that ``--help`` and a usage error answer at once
(tests/test_commands.py checks that none of them is loaded).
"""

from __future__ import annotations

import argparse
import sys

from dexgen.cli.command import command_parser, run_command

from . import __version__


def build_parser() -> argparse.ArgumentParser:
    parser, sub = command_parser("gqcnn", __doc__, __version__)
    from . import analyze_cmd, clutter_cmd, evaluate_cmd, plan_cmd, serve_cmd, train_cmd

    plan = sub.add_parser("plan", help="plan a parallel-jaw grasp on a depth image")
    plan_cmd.add_arguments(plan)
    plan.set_defaults(func=plan_cmd.run)
    train_cmd.register(sub)
    analyze_cmd.register(sub)
    evaluate_cmd.register(sub)
    clutter_cmd.register(sub)
    serve_cmd.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_command(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
