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
    :mod:`dexgen.progress`) and run the chosen subcommand."""
    args = parser.parse_args(argv)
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


def fail(prog: str, message: str) -> int:
    """Write ``PROG: error: MESSAGE`` to standard error; returns the exit status 2."""
    sys.stderr.write(f"{prog}: error: {message}\n")
    return 2
