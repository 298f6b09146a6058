"""What ``plan.json``'s ``inputs`` records of a ``stringfold plan`` command line, shared by
``stringfold plan`` and the tasks of ``stringfold sweep`` (so a sweep's plan.json equals the
one the same ``stringfold plan`` run writes).

Light at import (no numpy), like :mod:`.pattern_options`.
"""
from __future__ import annotations

import argparse

from .pattern_options import import_limits_from_args, pattern_inputs
from ..errors import PatternError

__all__ = ["check_plan_inputs", "plan_inputs"]


def check_plan_inputs(args: argparse.Namespace) -> None:
    """Refuse what ``inputs`` cannot record, before any work: an import limit that is not a
    positive integer, a negative ``--hole-margin``.

    Raises
    ------
    PatternError
        Naming the option (and the pattern).
    """
    import_limits_from_args(args)  # raises for a limit < 1
    margin = getattr(args, "hole_margin", None)
    if margin is not None and not margin >= 0:
        raise PatternError(f"--hole-margin must be >= 0 mm, got {margin}", args.pattern)


def plan_inputs(args: argparse.Namespace) -> dict:
    """plan.json's ``inputs`` (without the mesh's ``edge_length`` and ``min_angle_deg``,
    which :func:`~..plan.pipeline.make_plan` adds): :func:`.pattern_options.pattern_inputs`
    and, when ``--hole-margin`` was given, ``hole_margin_mm``.

    Raises
    ------
    PatternError
        What :func:`check_plan_inputs` refuses.
    """
    check_plan_inputs(args)
    inputs = pattern_inputs(args)
    margin = getattr(args, "hole_margin", None)
    if margin is not None:
        inputs["hole_margin_mm"] = margin
    return inputs
