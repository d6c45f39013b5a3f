"""Entry point: ``lhlink <subcommand> ...``; errors are one line on stderr, exit 2."""
from __future__ import annotations

import argparse
import logging
import sys

from .. import __version__
from ..errors import LhlinkError
from . import (analyze, calibrate, config, decode, demo, download, geometry, mock, replay,
               session, status, tune, usd)
from .common import ParseRefusal

SUBCOMMANDS = (demo, status, geometry, usd, download, session, config, decode, replay, analyze,
               calibrate, tune, mock)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lhlink",
        description="Record Crazyflie Lighthouse experiments and measure positioning accuracy.")
    parser.add_argument("--version", action="version", version=f"lhlink {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in SUBCOMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except ParseRefusal as e:
        print(f"{e.prog}: {e}", file=sys.stderr)
        return 2
    # cflib logs its tracebacks itself; lhlink reports failures in one line instead
    logging.getLogger("cflib").addHandler(logging.NullHandler())
    logging.getLogger("cflib").propagate = False
    try:
        return args.run(args) or 0
    except LhlinkError as e:  # every layer's errors, the CLI's own among them
        print(f"lhlink {args.command}: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        where = f"{e.filename}: " if e.filename else ""
        print(f"lhlink {args.command}: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lhlink {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
