"""``python -m stringfold.rig ACTION ...``: the same as ``stringfold rig ACTION ...``.

Logging and errors as the ``stringfold`` command does them
(:func:`stringfold.planner.configure_logging`, :func:`stringfold.planner.run_command`).
"""
from __future__ import annotations

import argparse
import sys

from stringfold.planner import configure_logging, run_command

from .commands import DESCRIPTION, add_rig_actions


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m stringfold.rig", description=DESCRIPTION,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="more log output (-vv for debugging)")
    p.add_argument("-q", "--quiet", action="store_true", help="only errors")
    add_rig_actions(p)
    args = p.parse_args(argv)
    configure_logging(args.verbose, args.quiet)
    return run_command(f"rig {args.rig_action}", args.func, args)


if __name__ == "__main__":
    sys.exit(main())
