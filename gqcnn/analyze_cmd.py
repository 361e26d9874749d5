"""The ``gqcnn analyze`` subcommand: validation metrics and plots of a model."""

from __future__ import annotations

import argparse
import json
import sys

from dexgen.cli.command import fail


def _analyze(args: argparse.Namespace) -> int:
    from gqcnn.analysis import analyze

    try:
        summary = analyze(args.model, args.dataset, against=args.against)
    except (ValueError, FileNotFoundError) as exc:
        return fail("gqcnn", str(exc))
    sys.stdout.write(json.dumps(summary, indent=1) + "\n")
    return 0


def register(sub) -> None:
    a = sub.add_parser("analyze", help="validation metrics and plots of a model and its baseline")
    a.add_argument("model")
    a.add_argument("dataset")
    a.add_argument("--against", metavar="MODEL", default=None,
                   help="a second model scored on the same validation rows: the paired "
                   "difference of their within-image AUCs (b − a, bootstrap over the views)")
    a.set_defaults(func=_analyze)
