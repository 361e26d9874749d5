"""What the ``dexgen`` and ``gqcnn`` commands share: the top-level parser and its run."""

from __future__ import annotations

import argparse
import logging
import sys


def command_parser(prog: str, doc: str, version: str
                   ) -> tuple[argparse.ArgumentParser, argparse._SubParsersAction]:
    """A parser with ``--version`` and ``-v/--verbose`` and its required subcommands."""
    parser = argparse.ArgumentParser(prog=prog, description=doc.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"{prog} {version}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    return parser, parser.add_subparsers(dest="command", required=True)


def run_command(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse ``argv``, set up logging (INFO with ``-v``; progress lines always, see
    :mod:`dexgen.common.progress`) and run the chosen subcommand."""
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (2, its message already written), or --help (0)
        return exc.code if isinstance(exc.code, int) else 2
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("progress").setLevel(logging.INFO)
    try:
        return int(args.func(args))
    except OSError as exc:  # a file or folder the command could not read or write
        where = f"{exc.filename}: " if exc.filename else ""
        return fail(parser.prog, f"{where}{exc.strerror or exc}")
    except KeyboardInterrupt:
        sys.stderr.write(f"{parser.prog}: interrupted\n")
        return 130


def int_in(low: int, high: int | None = None):
    """An argparse ``type`` for an integer flag in [low, high]: a value outside is a usage
    error naming the flag and the range (``argument --workers: must be >= 1, got 0``)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if value < low or (high is not None and value > high):
            bound = f">= {low}" if high is None else f">= {low} and <= {high}"
            raise argparse.ArgumentTypeError(f"must be {bound}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


#: Worker processes: at least one, at most what a machine could hold.
WORKERS = int_in(1, 4096)
#: Random seeds (numpy's SeedSequence takes non-negative integers).
SEED = int_in(0)


def fail(prog: str, message: str) -> int:
    """Write ``PROG: error: MESSAGE`` to standard error; returns the exit status 2."""
    sys.stderr.write(f"{prog}: error: {message}\n")
    return 2
