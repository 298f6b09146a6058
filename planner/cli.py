"""The ``stringfold`` command line.

Sub-commands are plug-ins found by convention: every entry point in the group
``stringfold.commands`` names a function ``register(subparsers)`` that adds one command
and sets ``func`` on it (pyserial-style). So each package (planner, rig, firmware_sim,
calibration) brings its own commands and none has to import another. Logging is
configured by :func:`configure_logging`, here and nowhere else; errors of the
:class:`~stringfold.planner.errors.StringfoldError` family become one line on stderr and
their exit code in :func:`main`, and nowhere else.
"""
from __future__ import annotations

import argparse
import logging
import sys
from importlib.metadata import entry_points

from .errors import EXIT_INTERRUPTED, StringfoldError

log = logging.getLogger("stringfold")

ENTRY_POINT_GROUP = "stringfold.commands"

__all__ = ["ENTRY_POINT_GROUP", "build_parser", "configure_logging", "main", "run_command"]


def configure_logging(verbose: int = 0, quiet: bool = False) -> None:
    """Log to stderr: warnings by default, ``-v`` info, ``-vv`` debug, ``-q`` errors only.

    The one place where stringfold configures logging (library modules only log to
    ``logging.getLogger(__name__)``); every entry point (``stringfold``, ``python -m
    stringfold.rig``, ``python -m stringfold.firmware_sim``) calls it.
    """
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr, force=True)


def version_text() -> str:
    from stringfold import __version__
    return f"stringfold {__version__}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stringfold",
        description=(
            "Fold curved crease patterns with strings and motors: import a crease pattern, "
            "mesh it, plan strings and drive Dynamixel winches. Lengths are millimetres, "
            "angles degrees on the command line."
        ),
        epilog=("Run 'stringfold COMMAND --help' for the options of a command; -v and -q may "
                "also follow the command. Exit codes: 0 done, "
                "2 bad input, 3 a negative verdict (plan not validated with --require-valid, "
                "sheet deviating), 4 a hardware or run fault, 130 interrupted."),
    )
    parser.add_argument("--version", action="version", version=version_text())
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
    _name_commands(parser)
    return parser


def _name_commands(parser: argparse.ArgumentParser) -> None:
    """Give every (sub-)command's namespace its full name (``stringfold rig run``), so an
    error names the command the user typed."""
    for action in parser._actions:  # argparse keeps sub-parsers only here
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                child.set_defaults(command_prog=child.prog)
                _name_commands(child)


def run_command(prog: str, func, args) -> int:
    """Run ``func(args)``; a :class:`StringfoldError` becomes ``prog: error: message`` on
    stderr and its exit code, Ctrl-C exit 130."""
    try:
        return int(func(args) or 0)
    except StringfoldError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # the reader went away (``stringfold inspect P | head``)
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


_GLOBAL_FLAGS = {"-v", "--verbose", "-q", "--quiet"}


def hoist_global_flags(argv: list[str]) -> list[str]:
    """``-v``/``-vv``/``--verbose`` and ``-q``/``--quiet`` anywhere on the line (before a
    ``--``), moved in front of the command, so ``stringfold plan P -o D -v`` works as
    ``stringfold -v plan P -o D``."""
    front, rest = [], []
    for i, token in enumerate(argv):
        if token == "--":
            rest.extend(argv[i:])
            break
        if token in _GLOBAL_FLAGS or (token.startswith("-v") and set(token[1:]) == {"v"}):
            front.append(token)
        else:
            rest.append(token)
    return front + rest


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv == ["--version"]:  # without loading every command's plug-in
        print(version_text())
        return 0
    parser = build_parser()
    args = parser.parse_args(hoist_global_flags(argv))
    configure_logging(args.verbose, args.quiet)
    return run_command(args.command_prog, args.func, args)


if __name__ == "__main__":  # python -m stringfold.planner.cli
    sys.exit(main())
