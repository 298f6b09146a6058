"""The rounds of the paper's Fig. 6 loop: select strings at a round's omega, validate every
solution's per-loop schedule (in parallel processes), and lower omega until one is within
the threshold.
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

import numpy as np

from ..errors import PatternError
from ..mesh.meshing import CreaseMesh
from ..motion.folding import FoldingMotion
from ..strings.planning import PreparedStrings, StringPlan, plan_strings, prepare_strings
from .loops import Loop, loop_lengths, place_anchor, trace_loops
from .options import PlanOptions
from .schedules import Schedule, per_loop_schedule
from .validation import (Validation, find_props, per_string_loops, target_thread_lengths,
                         validate_schedule)

log = logging.getLogger(__name__)

__all__ = ["SolutionResult", "plan_rounds", "stage_progress", "worker_pool"]


@dataclass
class SolutionResult:
    """One selected string set, its threads and the check of its per-loop schedule.

    Attributes
    ----------
    round, index : int
        Fig. 6 round and the solution's index in it.
    omega : float
    strings : (s,) int
        Indices into the round's kept candidates.
    pairs : (s, 2) int
        Actuation point ids of each string.
    objective, gap, lower_bound : float
    loops : list of Loop
    thread_path_mm : (q,) float
        Each thread's path on the flat sheet with its legs to the anchor (thread to cut).
    target_lengths : (p, q) float
        Pulled length (the strings of the thread) at every target pose (mm).
    schedule : Schedule
        The per-loop schedule.
    validation : Validation
    props : list of (int, float)
        ``(thread, prop length mm)`` for threads the simulation leaves too short at t = 1.
    anchors : (h, 3) float
        Holes of the round's anchor strings (string ends after the actuation points).
    side_anchors : dict
        ``front`` / ``back`` -> (3,) float: the anchor beyond each side, that the open
        threads of the side (``Loop.side``) run to.
    """

    round: int
    index: int
    omega: float
    strings: np.ndarray
    pairs: np.ndarray
    objective: float
    gap: float
    lower_bound: float
    loops: list[Loop]
    thread_path_mm: np.ndarray
    target_lengths: np.ndarray
    schedule: Schedule
    validation: Validation
    props: list
    anchors: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    side_anchors: dict = field(default_factory=dict)



def _threads(pairs: np.ndarray, kind: str, seed: int, n_points: int | None = None,
             sides=None) -> list[Loop]:
    """Threads of a string set; anchor strings (an end ``>= n_points``) are each their own.

    ``sides`` ((s,) str, optional): each string's side; every thread gets the side of its
    strings (strings of two sides are never traced into one loop).
    """
    sides = None if sides is None else np.asarray(sides)
    if kind == "per-string":
        loops = per_string_loops(pairs)
        for lp in loops:
            lp.side = "" if sides is None else str(sides[lp.strings[0]])
        return loops
    anchored = np.zeros(len(pairs), bool) if n_points is None else pairs.max(axis=1) >= n_points
    surface = np.flatnonzero(~anchored)
    traced = trace_loops(pairs[surface], seed, None if sides is None else sides[surface]) \
        if len(surface) else []
    loops = [Loop(lp.points, [int(surface[k]) for k in lp.strings], lp.closed, lp.side)
             for lp in traced]
    return loops + [Loop([int(a), int(b)], [int(k)], False, "" if sides is None else str(sides[k]))
                    for k, (a, b) in zip(np.flatnonzero(anchored), pairs[anchored].tolist())]


def _default_anchor(mesh: CreaseMesh, motion: FoldingMotion, side: str) -> np.ndarray:
    import trimesh

    final = motion.vertices[-1]
    normals = trimesh.Trimesh(final, mesh.faces, process=False).vertex_normals
    sign = 1.0 if side == "front" else -1.0
    return place_anchor(final, sign * normals, mesh.pattern.diagonal)


def side_anchors(mesh: CreaseMesh, motion: FoldingMotion, side: str,
                 given: np.ndarray | None = None) -> dict:
    """``{"front": (3,), "back": (3,)}``: the anchor beyond each side of the folded model.

    ``given`` (``--anchor``) replaces the anchor of the threads' side (``side`` ``front``
    or ``back``); with threads on both sides, that of the side it lies on (as seen from
    the folded model's centre).
    """
    out = {name: _default_anchor(mesh, motion, name) for name in ("front", "back")}
    if given is not None:
        given = np.asarray(given, dtype=float)
        if side in out:
            out[side] = given
        else:
            centre = motion.vertices[-1].mean(axis=0)
            on_front = (given - centre) @ (out["front"] - centre) >= 0
            out["front" if on_front else "back"] = given
    return out


def _main_side(loops: list[Loop]) -> str:
    """The side most threads run on (front on a tie)."""
    back = sum(lp.side == "back" for lp in loops)
    return "back" if back > len(loops) - back else "front"


def _evaluate(mesh, motion, pairs: np.ndarray, point_vertex: np.ndarray, meta: dict,
              o: PlanOptions, anchors: dict, prop_tol: float, progress=None,
              holes: np.ndarray | None = None) -> SolutionResult:
    """Threads, per-loop schedule and its validation for one selected string set.

    ``point_vertex`` holds the anchor ids ``n + h`` after the actuation points' vertices
    when the round has anchor strings to ``holes`` (h, 3); ``anchors`` is
    :func:`side_anchors`, ``meta["sides"]`` the side of every string.
    """
    holes = np.zeros((0, 3)) if holes is None else np.asarray(holes, float)
    n_points = len(point_vertex) - len(holes)
    loops = _threads(pairs, o.threads, o.seed, n_points, meta.get("sides"))
    lengths = target_thread_lengths(loops, point_vertex, motion.vertices, holes)
    sched = per_loop_schedule(motion.t, lengths, **o.timing)
    v = validate_schedule(mesh, motion, loops, point_vertex, sched, o.threshold, o.sim,
                          progress=progress, anchors=holes)
    props = find_props(lengths[-1], v.simulated.loop_lengths[-1], prop_tol)
    per_loop = np.array([anchors[lp.side or "front"] for lp in loops]).reshape(-1, 3)
    path = loop_lengths(loops, point_vertex, mesh.vertices, per_loop, holes)
    return SolutionResult(meta["round"], meta["index"], meta["omega"], meta["strings"], pairs,
                          meta["objective"], meta["gap"], meta["lower_bound"], loops, path,
                          lengths, sched, v, props, holes, dict(anchors))


def _validate_round(mesh, motion, sp: StringPlan, r: int, omega: float, o: PlanOptions,
                    anchors: dict, prop_tol: float, pool, progress) -> list[SolutionResult]:
    """Every non-empty solution of a round, in parallel processes when ``pool`` is given.

    Each validation is deterministic, so the results do not depend on the pool.
    """
    jobs = []
    for i, sol in enumerate(sp.solutions):
        if len(sol.strings) == 0:
            log.info("round %d solution %d selects no string", r + 1, i + 1)
            continue
        meta = {"round": r, "index": i, "omega": omega, "strings": np.asarray(sol.strings),
                "objective": float(sol.objective), "gap": float(sol.gap),
                "lower_bound": float(sol.lower_bound),
                "sides": None if sp.pair_side is None else sp.pair_side[sol.strings]}
        jobs.append((sp.pairs[sol.strings], sp.point_vertex, meta))
    stage = f"validation {r + 1}"
    if pool is None or len(jobs) < 2:
        out = []
        for k, (pairs, pv, meta) in enumerate(jobs):
            step = stage_progress(progress, f"{stage}.{meta['index'] + 1}")
            out.append(_evaluate(mesh, motion, pairs, pv, meta, o, anchors, prop_tol, step,
                                 sp.anchor_positions))
        return out
    futures = [pool.submit(_evaluate, mesh, motion, pairs, pv, meta, o, anchors, prop_tol, None,
                           sp.anchor_positions)
               for pairs, pv, meta in jobs]
    if progress:
        progress(stage, 0, len(futures), {})
    from concurrent.futures import as_completed

    for done, _ in enumerate(as_completed(futures), 1):
        if progress:
            progress(stage, done, len(futures), {})
    return [f.result() for f in futures]


def stage_progress(progress, stage: str):
    if progress is None:
        return None
    return lambda done, total, info: progress(stage, done, total, info)


def plan_rounds(pattern, mesh, motion, o: PlanOptions, anchor=None, progress=None):
    """The Fig. 6 loop: select, validate every solution's per-loop schedule, and lower
    omega until one is within the threshold.

    With ``side="auto"`` the rounds run on the side that keeps more candidates; when none
    of their solutions is within the threshold, one round more runs with threads on both
    sides (the candidates of each side pooled, :func:`candidate_strings`) at the first
    round's omega.

    Returns
    -------
    string_plans : list of StringPlan
        One per round run.
    results : list of SolutionResult
        Every non-empty solution of every round.
    chosen : int
        Index into ``results``: the best accepted solution of the first round that has
        one, else the closest to the target over all rounds.
    anchor : (3,) float
    """
    with worker_pool(o) as pool:
        return _plan_rounds(pattern, mesh, motion, o, anchor, progress, pool)


def worker_pool(o: PlanOptions, tasks: int | None = None):
    """Processes for the validations of a round (``o.jobs``; 0 = one per core), at most
    ``tasks`` (default: the solutions per round)."""
    import contextlib
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    jobs = o.jobs or (os.cpu_count() or 1)
    jobs = min(jobs, o.strings.solutions if tasks is None else tasks)
    if jobs < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return contextlib.nullcontext(None)
    return ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("fork"))


def _widened(o: PlanOptions) -> str:
    """The sampling of the rounds after the first: the crease points and ``o.extra_points``
    (points on panels and the boundary), unless the user's sampling has such parts already
    or ``extra_points`` is empty."""
    from ..strings.points import parse_sampling_spec

    spec = parse_sampling_spec(o.strings.sampling)
    if not o.extra_points or spec.panels or spec.boundary:
        return o.strings.sampling
    return f"{o.strings.sampling},{o.extra_points}"


def _strings(pattern, mesh, motion, o: PlanOptions, omega: float, sampling: str,
             prepared: dict, side: str) -> StringPlan:
    """One round's string plan; the points, candidates and modes of a sampling (and side)
    are computed once and reused by the later rounds on the same points (only omega
    changes)."""
    so = dataclasses.replace(o.strings, omega=omega, sampling=sampling, side=side)
    if (sampling, side) not in prepared:
        prepared[sampling, side] = prepare_strings(pattern, mesh, motion, so)
    sp = plan_strings(pattern, mesh, motion, so, prepared=prepared[sampling, side])
    sp.sampling, sp.omega = sampling, omega
    return sp


def _plan_rounds(pattern, mesh, motion, o: PlanOptions, anchor, progress, pool):
    prop_tol = o.prop_tol(pattern.diagonal)
    anchors = None
    string_plans, results = [], []
    widen = False
    prepared: dict[tuple, PreparedStrings] = {}
    side = o.strings.side
    r = 0
    while r < o.rounds:
        # auto's round on both sides (after the rounds on one side) at the first omega
        extra = side == "both" and o.strings.side == "auto"
        omega = o.strings.omega * o.omega_factor ** (0 if extra else r)
        n = len(string_plans)  # this round's index (auto's round on both sides is one more)
        if progress:
            progress(f"strings {n + 1}", 0, None, {"omega": omega})
        sampling = o.strings.sampling if r == 0 and not widen else _widened(o)
        try:
            sp = _strings(pattern, mesh, motion, o, omega, sampling, prepared, side)
        except PatternError as exc:
            if sampling == _widened(o) or "no candidate string survives" not in str(exc):
                raise
            log.info("round %d: %s; again with points beyond the creases (--sampling %s)",
                     n + 1, exc, _widened(o))
            widen = True
            sampling = _widened(o)
            sp = _strings(pattern, mesh, motion, o, omega, sampling, prepared, side)
        string_plans.append(sp)
        if anchors is None:
            anchors = side_anchors(mesh, motion, sp.candidates.side, anchor)
        first = len(results)
        for res in _validate_round(mesh, motion, sp, n, omega, o, anchors, prop_tol, pool, progress):
            log.info("round %d (omega %.4g, %s) solution %d: %d strings, %d threads, Hausdorff "
                     "max %.2f%% of the diagonal", n + 1, omega, sp.candidates.side,
                     res.index + 1, len(res.strings), len(res.loops),
                     100 * res.validation.hausdorff_rel_max)
            results.append(res)
        accepted = [k for k in range(first, len(results)) if results[k].validation.accepted]
        if accepted:
            best = min(accepted, key=lambda k: results[k].validation.hausdorff_rel_max)
            return string_plans, results, best, _plan_anchor(results[best], anchors)
        if side == "auto" and r == o.rounds - 1:
            # the side that keeps more did not fold it: one round more, with threads on
            # both sides (mountains and valleys pulled) at the first omega. (The rounds
            # on one side come first: pooled under the count cap, the two sides' halves
            # lost diagonal-cp's validation at a lower omega, 3.4% -> 6.4%.)
            log.info("%d rounds on the %s side not within the threshold: one more with threads "
                     "on both sides", o.rounds, sp.candidates.side)
            side = "both"
            continue
        r += 1
    if not results:
        kept = string_plans[-1].candidates.counts()["after_pruning"]
        raise PatternError(
            f"no round selected any string (omega down to {o.strings.omega * o.omega_factor ** (o.rounds - 1):.3g}; "
            f"{kept} candidate strings kept after pruning, none of which helps the fold): try "
            "a finer --sampling, the other --side (or both), more --rounds or a lower --omega",
            pattern.source)
    chosen = min(range(len(results)), key=lambda k: results[k].validation.hausdorff_rel_max)
    return string_plans, results, chosen, _plan_anchor(results[chosen], anchors)


def _plan_anchor(res: SolutionResult, anchors: dict) -> np.ndarray:
    """The plan's anchor (``anchor_mm``): that of the side most of the chosen threads run
    on (``--anchor``'s when it is that side's)."""
    return np.asarray(anchors[_main_side(res.loops)], float)
