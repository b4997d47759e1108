"""``curbside`` entry point.

Each sub-command lives in its own module ``curbside.cli.<name>`` with ``add_parser(subparsers)``
and ``run(args) -> int``; they are imported only to build the parser, and their heavy imports
happen inside ``run`` so ``curbside --help`` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from .. import __version__
from ..errors import CurbsideError

COMMANDS = ["info", "convert", "simulate", "ground", "roads", "objects", "markings", "register", "harmonise", "dtm",
            "detect", "track", "monitor", "evaluate", "demo"]


class _Parser(argparse.ArgumentParser):
    """A usage error is one line that names the problem and where the options are listed, not the
    usage block (which runs to forty lines for ``simulate``); exit code 2 as argparse's own."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="curbside", description="Street LiDAR to maps people use.")
    parser.add_argument("--version", action="version", version=f"curbside {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"curbside.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"curbside.cli.{name}":
                continue  # a workflow that has not landed yet
            raise
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, a usage error: argparse has printed its line
        return int(exc.code or 0)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2), format="%(levelname)s %(name)s: %(message)s"
    )
    if args.verbose < 2:
        # laspy logs its own ERROR line before raising; curbside already reports the problem once
        logging.getLogger("laspy").setLevel(logging.CRITICAL)
    if not getattr(args, "run", None):
        parser.print_help()
        return 0
    try:
        return int(args.run(args) or 0)
    except CurbsideError as exc:
        print(f"curbside {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"curbside {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
