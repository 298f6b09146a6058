"""The ``stringfold`` command line.

Sub-commands are plug-ins found by convention: every entry point in the group
``stringfold.commands`` names a function ``register(subparsers)`` that adds one command
and sets ``func`` on it (pyserial-style). So each package (planner, rig, firmware_sim,
calibration) brings its own commands and none has to import another. Logging is
configured here and nowhere else.
"""
from __future__ import annotations

import argparse
import logging
import sys
from importlib.metadata import entry_points

from .errors import PatternError

log = logging.getLogger("stringfold")

ENTRY_POINT_GROUP = "stringfold.commands"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stringfold",
        description=(
            "Fold curved crease patterns with strings and motors: import a crease pattern, "
            "mesh it, plan strings and drive Dynamixel winches. Lengths are millimetres, "
            "angles degrees on the command line."
        ),
        epilog="Run 'stringfold COMMAND --help' for the options of a command.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-vv for debugging)")
    parser.add_argument("-q", "--quiet", action="store_true", help="only errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    eps = sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name)
    for ep in eps:
        try:
            register = ep.load()
        except Exception as exc:  # a broken plug-in must not take the other commands down
            log.error("command %r (%s) failed to load: %s", ep.name, ep.value, exc)
            continue
        register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.ERROR if args.quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        return int(args.func(args) or 0)
    except PatternError as exc:
        print(f"stringfold {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"stringfold {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # python -m stringfold
    sys.exit(main())
