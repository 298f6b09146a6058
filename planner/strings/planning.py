"""The string-planning pipeline on a meshed pattern and its target motion.

Actuation points -> candidate strings pruned along the motion -> modes at the time samples
-> sparse selection (K disjoint solutions, optionally tied by symmetry) -> crossings, and
the ``strings.json`` document (:mod:`planner.strings_export`).
"""
from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from .modes import ModeSet, compute_modes
from .points import ActuationPoints, actuation_points, parse_sampling_spec
from .candidates import Candidates, candidate_strings, string_crossings
from ..errors import PatternError
from .selection import SelectionProblem, Solution, solve_many
from .symmetry import detect_symmetries, string_groups

log = logging.getLogger(__name__)

__all__ = ["StringOptions", "StringPlan", "plan_strings"]


@dataclass(frozen=True)
class StringOptions:
    """Options of :func:`plan_strings` (the ``stringfold strings`` flags)."""

    sampling: str = "midpoints"
    poses: int = 3
    omega: float = 0.1
    solutions: int = 3
    solver: str = "ours"
    side: str = "auto"
    min_length: float | None = None
    mode_crease_height: float = 0.1
    symmetry: bool = False
    crossing_clearance: float = 1.0
    #: Longest candidate string (mm on the flat sheet); None: the sheet's diagonal.
    max_length: float | None = None
    #: Most candidate strings kept after pruning (the modes and the selection grow with it).
    max_candidates: int = 400

    def check(self, where: str) -> None:
        """Raise PatternError for options no plan can use (before any work is done)."""
        parse_sampling_spec(self.sampling)
        if self.poses < 1 or self.solutions < 1 or not self.omega > 0:
            raise PatternError("--poses and --solutions must be at least 1 and --omega "
                               "positive", where)
        if self.max_candidates < 1 or (self.max_length is not None and not self.max_length > 0):
            raise PatternError("the candidate caps must be positive (max_candidates "
                               f"{self.max_candidates}, max_length {self.max_length})", where)


@dataclass
class StringPlan:
    """Everything the selection saw and found."""

    points: ActuationPoints
    candidates: Candidates
    pairs: np.ndarray  # (m, 2) actuation point ids of the kept candidates
    times: np.ndarray
    modes: ModeSet
    solutions: list[Solution]
    crossings: list[list[dict]]
    symmetries: list
    tied: bool
    seconds: dict = field(default_factory=dict)


def plan_strings(pattern, mesh, motion, options: StringOptions | None = None) -> StringPlan:
    """Run the string planning of paper section 4 on a mesh and its target motion.

    Raises
    ------
    PatternError
        For bad options, or when no candidate string survives pruning.
    """
    o = options or StringOptions()
    o.check(pattern.source)
    seconds = {}
    t0 = time.perf_counter()
    points = actuation_points(mesh, o.sampling)
    min_length = o.min_length if o.min_length is not None else 0.05 * pattern.diagonal
    max_length = o.max_length if o.max_length is not None else pattern.diagonal
    cands = candidate_strings(points, mesh, motion.vertices, min_length, o.side,
                              max_length=max_length, max_count=o.max_candidates)
    log.info("candidate strings: %s", cands.counts())
    kept = np.flatnonzero(cands.kept)
    pairs = np.stack([cands.a[kept], cands.b[kept]], axis=1)
    seconds["candidates"] = time.perf_counter() - t0
    if len(kept) == 0:
        hint = "" if parse_sampling_spec(o.sampling).panels else \
            ", points on the panels (e.g. --sampling midpoints,panels:20)"
        raise PatternError(f"no candidate string survives pruning ({cands.counts()}); try "
                           f"--side, a finer --sampling{hint} or a smaller --min-length",
                           pattern.source)
    times = np.arange(1, o.poses + 1) / (o.poses + 1)
    t0 = time.perf_counter()
    va, vb = points.vertex[pairs[:, 0]], points.vertex[pairs[:, 1]]
    settings = dataclasses.replace(motion.settings, crease_height=o.mode_crease_height)
    modes = compute_modes(mesh, motion, times, va, vb, settings)
    seconds["modes"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    symmetries = detect_symmetries(pattern)
    groups = None
    if o.symmetry and symmetries:
        groups = string_groups(symmetries, points.position, pairs, 0.005 * pattern.diagonal)
    problem = SelectionProblem(modes.G, modes.bvec, modes.c, o.omega, groups)
    solutions = solve_many(problem, o.solutions, o.solver)
    seconds["selection"] = time.perf_counter() - t0
    crossings = [string_crossings(va[s.strings], vb[s.strings], motion.vertices, motion.t,
                                  o.crossing_clearance) for s in solutions]
    return StringPlan(points, cands, pairs, times, modes, solutions, crossings, symmetries,
                      bool(groups), seconds)
