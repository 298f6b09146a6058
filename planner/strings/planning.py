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
from .anchors import Anchors, parse_anchors
from .points import ActuationPoints, actuation_points, parse_sampling_spec
from .candidates import Candidates, candidate_strings, string_crossings
from ..errors import PatternError
from .selection import SelectionProblem, Solution, solve_many
from .symmetry import detect_symmetries, string_groups

log = logging.getLogger(__name__)

__all__ = ["PreparedStrings", "StringOptions", "StringPlan", "plan_strings", "prepare_strings"]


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
    #: Anchor strings (a point tied to a fixed hole): ``none``, ``below`` or ``grid:MM``
    #: (:mod:`~stringfold.planner.strings.anchors`).
    anchors: str = "none"

    def check(self, where: str) -> None:
        """Raise PatternError for options no plan can use (before any work is done)."""
        parse_sampling_spec(self.sampling)
        parse_anchors(self.anchors)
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
    anchors: Anchors | None = None
    end_vertex: np.ndarray | None = None  # (a + h,) see point_vertex
    sampling: str = ""  # the --sampling spec its points came from
    pair_side: np.ndarray | None = None  # (m,) "front" / "back" of every kept candidate
    omega: float | None = None  # the selection's omega

    @property
    def point_vertex(self) -> np.ndarray:
        """(a + h,) int: mesh vertex of every actuation point, then ``n + h`` for hole h
        (``n`` mesh vertices; :mod:`~stringfold.planner.sim.string_lengths`)."""
        return self.points.vertex if self.end_vertex is None else self.end_vertex

    @property
    def anchor_positions(self) -> np.ndarray:
        """(h, 3) float: the holes anchor strings run to (mm); none: empty."""
        return np.zeros((0, 3)) if self.anchors is None else self.anchors.position


@dataclass
class PreparedStrings:
    """What the selection of :func:`plan_strings` needs that does not depend on omega or
    the number of solutions: points, pruned candidates and their modes. A round of the
    Fig. 6 loop that lowers omega on the same points reuses it (:func:`prepare_strings`)."""

    key: tuple
    points: ActuationPoints
    candidates: Candidates
    pairs: np.ndarray
    times: np.ndarray
    modes: ModeSet
    symmetries: list
    groups: list | None
    holes: np.ndarray
    point_vertex: np.ndarray
    seconds: dict
    pair_side: np.ndarray | None = None  # (m,) "front" / "back" of every kept candidate


def _prepare_key(o: StringOptions) -> tuple:
    return dataclasses.astuple(dataclasses.replace(o, omega=1.0, solutions=1, solver="ours"))


def prepare_strings(pattern, mesh, motion, options: StringOptions | None = None) -> PreparedStrings:
    """Actuation points, candidate strings pruned along the motion and their modes.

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
                              max_length=max_length, max_count=o.max_candidates,
                              anchors=o.anchors)
    log.info("candidate strings: %s", cands.counts())
    kept = np.flatnonzero(cands.kept)
    pairs = np.stack([cands.a[kept], cands.b[kept]], axis=1)
    seconds["candidates"] = time.perf_counter() - t0
    if len(kept) == 0:
        hint = "" if parse_sampling_spec(o.sampling).panels else \
            ", points on the panels (e.g. --sampling midpoints,panels:20)"
        raise PatternError(f"no candidate string survives pruning ({cands.counts()}); try "
                           f"--side (both: threads on either side), a finer --sampling{hint} "
                           "or a smaller --min-length",
                           pattern.source)
    times = np.arange(1, o.poses + 1) / (o.poses + 1)
    t0 = time.perf_counter()
    anchors = cands.anchors
    holes = anchors.position if anchors is not None else np.zeros((0, 3))
    point_vertex = np.r_[points.vertex, len(mesh.vertices) + np.arange(len(holes))]
    va, vb = point_vertex[pairs[:, 0]], point_vertex[pairs[:, 1]]
    settings = dataclasses.replace(motion.settings, crease_height=o.mode_crease_height)
    modes = compute_modes(mesh, motion, times, va, vb, settings, anchors=holes)
    seconds["modes"] = time.perf_counter() - t0
    symmetries = detect_symmetries(pattern)
    groups = None
    if o.symmetry and symmetries:
        surface = pairs[:, 1] < len(points)
        groups = string_groups(symmetries, points.position, pairs[surface], 0.005 * pattern.diagonal)
        ids = np.flatnonzero(surface)
        groups = [ids[g] for g in groups] + [np.array([i]) for i in np.flatnonzero(~surface)]
    return PreparedStrings(_prepare_key(o), points, cands, pairs, times, modes, symmetries,
                           groups, holes, point_vertex, seconds, cands.sides[kept])


def plan_strings(pattern, mesh, motion, options: StringOptions | None = None,
                 prepared: PreparedStrings | None = None) -> StringPlan:
    """Run the string planning of paper section 4 on a mesh and its target motion.

    ``prepared`` (from :func:`prepare_strings` with the same options but for omega, the
    number of solutions and the solver) skips the points, candidates and modes.

    Raises
    ------
    PatternError
        For bad options, or when no candidate string survives pruning.
    """
    o = options or StringOptions()
    if prepared is None or prepared.key != _prepare_key(o):
        prepared = prepare_strings(pattern, mesh, motion, o)
    else:
        o.check(pattern.source)
        log.info("candidate strings and modes of the same points reused (%d candidates)",
                 len(prepared.pairs))
        prepared = dataclasses.replace(prepared, seconds={"candidates": 0.0, "modes": 0.0})
    p = prepared
    seconds = dict(p.seconds)
    t0 = time.perf_counter()
    problem = SelectionProblem(p.modes.G, p.modes.bvec, p.modes.c, o.omega, p.groups)
    solutions = solve_many(problem, o.solutions, o.solver)
    seconds["selection"] = time.perf_counter() - t0
    poses = motion.vertices
    holes = p.holes
    if len(holes):
        poses = np.concatenate([poses, np.broadcast_to(holes, (len(poses),) + holes.shape)], axis=1)
    va, vb = p.point_vertex[p.pairs[:, 0]], p.point_vertex[p.pairs[:, 1]]
    crossings = [string_crossings(va[s.strings], vb[s.strings], poses, motion.t,
                                  o.crossing_clearance) for s in solutions]
    anchors = p.candidates.anchors
    return StringPlan(p.points, p.candidates, p.pairs, p.times, p.modes, solutions, crossings,
                      p.symmetries, bool(p.groups), seconds, anchors if len(holes) else None,
                      p.point_vertex if len(holes) else None, o.sampling, p.pair_side, o.omega)
