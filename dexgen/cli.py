"""The ``dexgen`` command: a table of contents of what the package runs.

    dexgen quality FILE.json | -     every quality measure of one grasp or a list of grasps
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

from . import __version__

log = logging.getLogger("dexgen")


def _cmd_quality(args: argparse.Namespace) -> int:
    from .mechanics.evaluate import GraspInputError, evaluate_grasps, parse_grasps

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
    t0 = time.perf_counter()
    try:
        grasps = parse_grasps(data)
    except GraspInputError as exc:
        return _fail(f"{source}: {exc}")
    results = evaluate_grasps(grasps, workers=args.workers)
    log.info("evaluated %d grasps in %.2f s", len(results), time.perf_counter() - t0)
    out = results if isinstance(data, list) else results[0]
    sys.stdout.write(json.dumps(out, indent=args.indent) + "\n")
    return 0


def _fail(message: str) -> int:
    sys.stderr.write(f"dexgen: error: {message}\n")
    return 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dexgen", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"dexgen {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True)
    q = sub.add_parser("quality", help="grasp quality measures of grasps given as JSON")
    q.add_argument("file", help="JSON file with one grasp or a list of grasps, or - for stdin")
    q.add_argument("--workers", type=int, default=None, help="processes for hulls (default: all)")
    q.add_argument("--indent", type=int, default=None, help="indent the JSON output")
    q.set_defaults(func=_cmd_quality)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
