"""``python -m stringfold.rig ACTION ...``: the same as ``stringfold rig ACTION ...``."""
from __future__ import annotations

import argparse
import logging
import sys

from .commands import DESCRIPTION, add_rig_actions


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m stringfold.rig", description=DESCRIPTION,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="more log output (-vv for debugging)")
    p.add_argument("-q", "--quiet", action="store_true", help="only errors")
    add_rig_actions(p)
    args = p.parse_args(argv)
    level = logging.ERROR if args.quiet else (logging.WARNING, logging.INFO,
                                              logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("rig: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
