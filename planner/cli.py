"""The ``stringfold`` command line.

Sub-commands are plug-ins found by convention: every entry point in the group
``stringfold.commands`` names a function ``register(subparsers)`` that adds one command
and sets ``func`` on it (pyserial-style). So each package (planner, rig, firmware_sim,
calibration) brings its own commands and none has to import another.

Plug-ins load lazily (git style): ``stringfold --help`` lists the commands from the entry
points without importing any of them (their one-line help from :data:`COMMAND_HELP`, the
plug-in's ``module:function`` for an unknown one), and ``stringfold COMMAND ...`` imports
only that command's plug-in, so the numerics (numpy, scipy, shapely, OpenCV) load only for
a command that uses them. Logging is configured by :func:`configure_logging`, here and
nowhere else; errors of the :class:`~stringfold.planner.errors.StringfoldError` family
become one line on stderr and their exit code in :func:`main`, and nowhere else.
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
from importlib.metadata import entry_points

# One BLAS thread, set before a plug-in loads numpy: stringfold's BLAS calls are small
# (6x6 blocks, least squares over a few hundred strings) and OpenBLAS' idle workers spin,
# taking the core the sparse solver, the emulator or the control loop needs (the wavy
# pleats fold at 5.1k faces, idle 2 cores: 25-28 s of wall and 49-55 s of CPU time with
# them, 19 s and 36 s without).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from .errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, StringfoldError

log = logging.getLogger("stringfold")

ENTRY_POINT_GROUP = "stringfold.commands"

__all__ = ["COMMAND_HELP", "ENTRY_POINT_GROUP", "build_parser", "configure_logging",
           "hoist_global_flags", "main", "run_command"]

#: The one-line help of the known commands, shown by ``stringfold --help`` without
#: importing their plug-ins (``tests/test_cli_lazy.py`` checks it against the help each
#: plug-in registers).
COMMAND_HELP = {
    "calibrate": "calibrate spools, thread tension, camera and markers",
    "demo": "plan the bundled pattern, fold it on the emulated rig, write the report",
    "export": "write a plan's files again (schedule, plan, FOLD, glTF, report)",
    "fold": "compute the target folding motion (PriMo prism model)",
    "inspect": "describe a crease pattern",
    "mesh": "triangulate a pattern with every crease as mesh edges",
    "plan": "the whole plan: strings, threads, validated schedules, report",
    "rig": "drive the winch rig (check, run, resume, release, stop)",
    "runs": "list, show and export the journaled runs",
    "sim-bus": "emulate Dynamixel servos on a pseudo-terminal",
    "strings": "choose strings that drive the folding motion (paper section 4)",
    "sweep": "plan many patterns and option grids at once, on Dask",
    "track": "closed loop: fold a plan paced by a camera",
}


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


def command_entry_points() -> dict:
    """``{command name: entry point}`` of the ``stringfold.commands`` group, by name (the
    first of a name installed twice)."""
    found = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)
    return dict(sorted(found.items()))


class PluginLoadError(StringfoldError):
    """A command's plug-in cannot be imported (exit 2, naming the plug-in)."""

    exit_code = EXIT_BAD_INPUT


def build_parser(load: str | list[str] | None = "all") -> argparse.ArgumentParser:
    """The ``stringfold`` parser.

    Parameters
    ----------
    load : "all", list of str or None
        The commands whose plug-ins are imported and registered in full: every one
        (``"all"``, the default), those named, or none. The others are listed by name
        with their one-line help only (enough for ``stringfold --help`` and for argparse to
        name the valid commands), which imports nothing.

    Raises
    ------
    PluginLoadError
        A plug-in named in ``load`` failed to import (with ``"all"`` a broken plug-in is
        logged and left out, so it cannot take the other commands down).
    """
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
    eps = command_entry_points()
    wanted = set(eps) if load == "all" else set([load] if isinstance(load, str) else load or [])
    for name, ep in eps.items():
        if name not in wanted:
            continue
        try:
            register = ep.load()
        except Exception as exc:
            if load != "all":
                raise PluginLoadError(f"command {name!r} failed to load ({ep.value}): "
                                      f"{type(exc).__name__}: {exc}") from exc
            log.error("command %r (%s) failed to load: %s", name, ep.value, exc)
            continue
        register(sub)
    for name, ep in eps.items():  # the rest: listed, not imported
        if name not in sub.choices:
            sub.add_parser(name, help=COMMAND_HELP.get(name, f"(plug-in {ep.value})"),
                           add_help=False)
    _sort_commands(sub)
    _name_commands(parser)
    return parser


def _sort_commands(sub: argparse._SubParsersAction) -> None:
    """List the commands by name in ``--help`` (plug-ins load in any order)."""
    sub._choices_actions.sort(key=lambda a: a.dest)  # argparse keeps the help rows only here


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


def _is_global_flag(token: str) -> bool:
    return token in _GLOBAL_FLAGS or (token.startswith("-v") and set(token[1:]) == {"v"})


def hoist_global_flags(argv: list[str]) -> list[str]:
    """``-v``/``-vv``/``--verbose`` and ``-q``/``--quiet`` anywhere on the line (before a
    ``--``), moved in front of the command, so ``stringfold plan P -o D -v`` works as
    ``stringfold -v plan P -o D``."""
    front, rest = [], []
    for i, token in enumerate(argv):
        if token == "--":
            rest.extend(argv[i:])
            break
        if _is_global_flag(token):
            front.append(token)
        else:
            rest.append(token)
    return front + rest


def command_name(argv: list[str]) -> str | None:
    """The command ``argv`` (global flags hoisted) names: its first word that is not an
    option (the top-level options take no values), or None."""
    for token in argv:
        if token == "--":
            return None
        if not token.startswith("-"):
            return token
    return None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv == ["--version"]:  # without building the parser
        print(version_text())
        return 0
    argv = hoist_global_flags(argv)
    name = command_name(argv)
    # only the named command's plug-in; a name no entry point has (an old install that
    # lacks a newer command's entry point) loads them all, as one of them may add it
    try:
        parser = build_parser(name if name in command_entry_points() else
                              ("all" if name else None))
    except PluginLoadError as exc:
        print(f"stringfold: error: {exc}", file=sys.stderr)
        return exc.exit_code
    args = parser.parse_args(argv)
    configure_logging(args.verbose, args.quiet)
    return run_command(args.command_prog, args.func, args)


if __name__ == "__main__":  # python -m stringfold.planner.cli
    sys.exit(main())
