"""``vimocap`` command line entry point.

Each subcommand lives in its own module under ``vimocap.cli`` and exposes
``add_parser(subparsers)``; the work itself is a library function callable from Python.
Exit codes: 0 success, 1 a check failed, 2 bad usage or bad input.
"""

from __future__ import annotations

import argparse
import logging
import sys

from vimocap import __version__
from vimocap.cli import (batch, calibrate, calibrate_session, demo, detect, evaluate, export, importer, report,
                         selfcheck, smooth, sync, synth, track, view)

_COMMANDS = (demo, selfcheck, synth, sync, detect, calibrate, track, smooth, evaluate, report, view, export, importer, batch)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vimocap", description="Visual-inertial human motion capture.")
    parser.add_argument("--version", action="version", version=f"vimocap {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="log more (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in _COMMANDS:
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    argv = calibrate_session.rewrite_argv(sync.rewrite_argv(argv))
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f"vimocap {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
