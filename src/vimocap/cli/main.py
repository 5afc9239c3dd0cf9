"""``vimocap`` command line entry point.

Each subcommand lives in its own module under ``vimocap.cli`` and exposes
``add_parser(subparsers)``; the work itself is a library function callable from Python.
Exit codes: 0 success, 1 a check failed, 2 bad usage or bad input.
"""

from __future__ import annotations

import argparse
import errno
import logging
import sys

from vimocap import __version__
from vimocap.cli import (batch, calibrate, calibrate_session, demo, detect, evaluate, export, importer, precompile,
                         report, selfcheck, smooth, subject, sync, synth, track, view)

_COMMANDS = (demo, selfcheck, synth, sync, detect, calibrate, subject, track, smooth, evaluate, report, view, export,
             importer, batch, precompile)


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
    except KeyboardInterrupt:
        print(f"vimocap {args.command}: interrupted; {_what_was_kept(args)}", file=sys.stderr)
        return 130
    except OSError as exc:
        if exc.errno not in _DISK_FULL:
            raise
        where = f" writing {exc.filename}" if exc.filename else ""
        print(f"vimocap {args.command}: error: {exc.strerror or 'no space left on the device'}{where}; free some "
              f"space, then {_what_was_kept(args)}", file=sys.stderr)
        return 2


#: errno values of a full disk or an exhausted quota.
_DISK_FULL = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC), getattr(errno, "EFBIG", errno.ENOSPC)}


def _what_was_kept(args) -> str:
    """One clause: what an interrupted command kept and how to go on (every file is written
    atomically, so what is there is whole)."""
    out = getattr(args, "out", None)
    if args.command == "track" and out:
        import tomllib
        from pathlib import Path

        try:
            doc = tomllib.loads((Path(out) / "result.toml").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return f"no checkpoint was written to {out}; run the same command to start again"
        if doc.get("complete"):
            return f"{out} holds the finished result ({doc.get('frames')} frames)"
        return (f"{out} keeps the checkpoint of {doc.get('frames')} frames; run the same command to resume from "
                f"it")
    if args.command == "synth" and out:
        return f"nothing was written to {out} (the session is built in a temporary folder, now removed)"
    if args.command == "batch" and out:
        return f"finished and checkpointed sessions are kept in {out}; run the same command to resume"
    return "the files written are whole (each is written atomically), the one being written was not; run the " \
           "same command again"


if __name__ == "__main__":
    sys.exit(main())
