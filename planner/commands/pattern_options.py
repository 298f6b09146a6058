"""The options the planner's commands share: reading a pattern (with the import limits),
meshing it and selecting strings; and what plan.json's ``inputs`` records of them.

Light at import (no numpy): the modules that do the work are imported where it is done, so
registering a command costs little (:mod:`planner.cli` imports only the command it runs).
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from ..patterns.limits import DEFAULT_LIMITS, ImportLimits

__all__ = ["LIMIT_NAMES", "PATTERN_HELP", "add_mesh_arguments", "add_pattern_arguments",
           "add_string_arguments", "import_limits_from_args", "load_from_args",
           "pattern_inputs", "string_options_from_args"]

LIMIT_NAMES = tuple(f.name for f in dataclasses.fields(ImportLimits))

PATTERN_HELP = (
    "crease pattern: an .svg (Origami Simulator colours), a .fold file, or "
    "builtin:NAME[?key=value&...] with NAME one of curved-pleat, curved-crease, "
    "straight-crease, apricot, sphere-strip (keys: see the README)"
)


def add_pattern_arguments(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that reads a crease pattern."""
    p.add_argument("pattern", metavar="PATTERN", help=PATTERN_HELP)
    g = p.add_argument_group("pattern import")
    size = g.add_mutually_exclusive_group()
    size.add_argument("--width", type=float, metavar="MM",
                      help="physical sheet width in mm (scales the file)")
    size.add_argument("--scale", type=float, metavar="MM_PER_UNIT",
                      help="millimetres per file unit")
    g.add_argument("--epsilon", type=float, metavar="MM",
                   help="curve sampling distance in mm (default: the mesh edge length when "
                        "one is given, else 2.5%% of the sheet diagonal)")
    g.add_argument("--merge-tol", type=float, metavar="MM",
                   help="merge vertices closer than this (default: SVG 3 px as in Origami "
                        "Simulator, FOLD 0.01%% of the diagonal)")
    g.add_argument("--strict", action="store_true",
                   help="unknown SVG stroke colours are an error, not a warning")
    g.add_argument("--frame", type=int, metavar="N",
                   help="FOLD frame to read (default: the first crease-pattern frame)")
    d = DEFAULT_LIMITS
    g.add_argument("--max-elements", type=int, metavar="N",
                   help="refuse a file with more drawn elements (SVG shapes, each <use> "
                        f"instance counted; FOLD edges) (default {d.max_elements:,})")
    g.add_argument("--max-segments", type=int, metavar="N",
                   help="refuse a pattern with more straight segments after curve sampling "
                        f"(default {d.max_segments:,})")
    g.add_argument("--max-segment-pairs", type=int, metavar="N",
                   help="refuse a pattern with more pairs of segments whose bounding boxes "
                        f"overlap, the crossing tests of noding (default {d.max_segment_pairs:,})")


def import_limits_from_args(args: argparse.Namespace) -> ImportLimits:
    """The import limits of ``--max-elements``, ``--max-segments`` and
    ``--max-segment-pairs`` (those not given: :data:`~..patterns.limits.DEFAULT_LIMITS`).

    Raises
    ------
    PatternError
        A limit that is not a positive integer.
    """
    given = {name: getattr(args, name, None) for name in LIMIT_NAMES}
    return dataclasses.replace(DEFAULT_LIMITS, **{k: v for k, v in given.items() if v is not None})


def pattern_inputs(args: argparse.Namespace) -> dict:
    """How the pattern was loaded, as plan.json's ``inputs`` records it: the ``pattern``
    spec (a file's absolute path), the keywords of :func:`load_pattern` and, when any was
    given, ``import_limits``: every limit in force (those not given at their defaults).
    Without one the key is left out, so a plan made with the defaults records what a
    ``stringfold sweep`` task of it records."""
    spec = args.pattern
    if not spec.startswith("builtin:") and Path(spec).is_file():
        spec = str(Path(spec).resolve())  # so the plan's sheet can be rebuilt from anywhere
    epsilon = args.epsilon if args.epsilon is not None else getattr(args, "edge_length", None)
    inputs = {"pattern": spec, "width": args.width, "scale": args.scale, "epsilon": epsilon,
              "merge_tol": args.merge_tol, "strict": args.strict, "frame": args.frame}
    if any(getattr(args, name, None) is not None for name in LIMIT_NAMES):
        inputs["import_limits"] = dataclasses.asdict(import_limits_from_args(args))
    return inputs


def load_from_args(args: argparse.Namespace):
    """The pattern of ``args`` (PATTERN and the pattern import options)."""
    from ..patterns.loading import load_pattern

    epsilon = args.epsilon
    if epsilon is None:  # the paper samples creases at the mesh's edge length
        epsilon = getattr(args, "edge_length", None)
    return load_pattern(args.pattern, width=args.width, scale=args.scale,
                        epsilon=epsilon, merge_tol=args.merge_tol,
                        strict=args.strict, frame=args.frame,
                        limits=import_limits_from_args(args))



def add_mesh_arguments(p: argparse.ArgumentParser) -> None:
    from ..mesh.meshing import DEFAULT_MIN_ANGLE_DEG

    g = p.add_argument_group("meshing")
    g.add_argument("--edge-length", type=float, metavar="MM",
                   help="target mean edge length in mm (default: epsilon, 2.5%% of the "
                        "sheet diagonal)")
    g.add_argument("--min-angle", type=float, default=DEFAULT_MIN_ANGLE_DEG, metavar="DEG",
                   help="minimum triangle angle, except where creases meet at smaller "
                        "angles (default %(default)s)")


def add_string_arguments(p: argparse.ArgumentParser, omega: float = 0.1):
    """The selection options shared by ``strings`` and ``plan``; returns the group."""
    g = p.add_argument_group("strings")
    g.add_argument("--poses", type=int, default=3, metavar="N",
                   help="time samples t_j = j / (N + 1) (default %(default)s)")
    g.add_argument("--omega", type=float, default=omega, metavar="W",
                   help="cost of one string against the fit (default %(default)s)")
    g.add_argument("--solutions", type=int, default=3, metavar="K",
                   help="solutions, each without the strings of the earlier ones (default "
                        "%(default)s)")
    g.add_argument("--sampling", default="midpoints", metavar="SPEC",
                   help="actuation points besides crease ends and intersections: endpoints, "
                        "midpoints[:K] (iterative midpoints, K levels) or spacing:MM, then "
                        "optionally ,panels:MM (a hexagonal grid of points on the panels), "
                        ",boundary:MM (points along the sheet's edge) and ,margin:MM (least "
                        "distance of a panel hole from creases and the edge; default a quarter "
                        "of the panel spacing, at least 2 mm), e.g. midpoints,panels:25 "
                        "(default %(default)s)")
    g.add_argument("--anchors", default="none", metavar="SPEC",
                   help="anchor strings, each tying one point to a fixed hole the winch pulls "
                        "it towards: none, below (the anchor below the folded model) or "
                        "grid:MM (a base plate with holes MM apart; each point's candidate is "
                        "the hole nearest below it) (default %(default)s)")
    g.add_argument("--max-candidates", type=int, default=400, metavar="N",
                   help="most candidate strings kept after pruning, those the target motion "
                        "shortens most (default %(default)s)")
    g.add_argument("--max-string-length", type=float, metavar="MM",
                   help="longest candidate string on the flat sheet (default: the sheet "
                        "diagonal)")
    g.add_argument("--solver", choices=("ours", "paper"), default="ours",
                   help="ours: local search with a certified gap; paper: the relaxation of "
                        "eq. 6 (default %(default)s)")
    g.add_argument("--side", choices=("auto", "front", "back", "both"), default="auto",
                   help="side of the sheet the threads run on (front = +z, the printed side; "
                        "both: each thread on the side its strings keep clear of the sheet, "
                        "so valleys and mountains can both be pulled; default: the side "
                        "that keeps more strings, and for plan one round more on both sides "
                        "when no round on it validates)")
    g.add_argument("--min-length", type=float, metavar="MM",
                   help="shortest string (default 5%% of the sheet diagonal)")
    g.add_argument("--mode-crease-height", type=float, default=0.1, metavar="F",
                   help="crease prism height (over the panels') of the sheet the modes are "
                        "computed on: the precreased sheet strings will pull, weak creases "
                        "(default %(default)s; measured: 0.1 tracks the target better than "
                        "full-height creases)")
    g.add_argument("--symmetry", action="store_true",
                   help="tie strings related by the pattern's symmetries (rotations about the "
                        "centre, mirrors) to one selection variable")
    g.add_argument("--crossing-clearance", type=float, default=1.0, metavar="MM",
                   help="report strings of a solution closer than this (default %(default)s)")
    return g


def string_options_from_args(args, **overrides):
    from ..strings.planning import StringOptions

    kw = dict(sampling=args.sampling, poses=args.poses, omega=args.omega,
              solutions=args.solutions, solver=args.solver, side=args.side,
              min_length=args.min_length, mode_crease_height=args.mode_crease_height,
              symmetry=args.symmetry, crossing_clearance=args.crossing_clearance,
              anchors=args.anchors, max_candidates=args.max_candidates,
              max_length=args.max_string_length)
    kw.update(overrides)
    return StringOptions(**kw)
