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



def _threads(pairs: np.ndarray, kind: str, seed: int, n_points: int | None = None) -> list[Loop]:
    """Threads of a string set; anchor strings (an end ``>= n_points``) are each their own."""
    if kind == "per-string":
        return per_string_loops(pairs)
    anchored = np.zeros(len(pairs), bool) if n_points is None else pairs.max(axis=1) >= n_points
    surface = np.flatnonzero(~anchored)
    loops = [Loop(lp.points, [int(surface[k]) for k in lp.strings], lp.closed)
             for lp in trace_loops(pairs[surface], seed)] if len(surface) else []
    return loops + [Loop([int(a), int(b)], [int(k)], False)
                    for k, (a, b) in zip(np.flatnonzero(anchored), pairs[anchored].tolist())]


def _default_anchor(mesh: CreaseMesh, motion: FoldingMotion, side: str) -> np.ndarray:
    import trimesh

    final = motion.vertices[-1]
    normals = trimesh.Trimesh(final, mesh.faces, process=False).vertex_normals
    sign = 1.0 if side == "front" else -1.0
    return place_anchor(final, sign * normals, mesh.pattern.diagonal)


def _evaluate(mesh, motion, pairs: np.ndarray, point_vertex: np.ndarray, meta: dict,
              o: PlanOptions, anchor: np.ndarray, prop_tol: float, progress=None,
              holes: np.ndarray | None = None) -> SolutionResult:
    """Threads, per-loop schedule and its validation for one selected string set.

    ``point_vertex`` holds the anchor ids ``n + h`` after the actuation points' vertices
    when the round has anchor strings to ``holes`` (h, 3).
    """
    holes = np.zeros((0, 3)) if holes is None else np.asarray(holes, float)
    n_points = len(point_vertex) - len(holes)
    loops = _threads(pairs, o.threads, o.seed, n_points)
    lengths = target_thread_lengths(loops, point_vertex, motion.vertices, holes)
    sched = per_loop_schedule(motion.t, lengths, **o.timing)
    v = validate_schedule(mesh, motion, loops, point_vertex, sched, o.threshold, o.sim,
                          progress=progress, anchors=holes)
    props = find_props(lengths[-1], v.simulated.loop_lengths[-1], prop_tol)
    path = loop_lengths(loops, point_vertex, mesh.vertices, anchor, holes)
    return SolutionResult(meta["round"], meta["index"], meta["omega"], meta["strings"], pairs,
                          meta["objective"], meta["gap"], meta["lower_bound"], loops, path,
                          lengths, sched, v, props, holes)


def _validate_round(mesh, motion, sp: StringPlan, r: int, omega: float, o: PlanOptions, anchor,
                    prop_tol: float, pool, progress) -> list[SolutionResult]:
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
                "lower_bound": float(sol.lower_bound)}
        jobs.append((sp.pairs[sol.strings], sp.point_vertex, meta))
    stage = f"validation {r + 1}"
    if pool is None or len(jobs) < 2:
        out = []
        for k, (pairs, pv, meta) in enumerate(jobs):
            step = stage_progress(progress, f"{stage}.{meta['index'] + 1}")
            out.append(_evaluate(mesh, motion, pairs, pv, meta, o, anchor, prop_tol, step,
                                 sp.anchor_positions))
        return out
    futures = [pool.submit(_evaluate, mesh, motion, pairs, pv, meta, o, anchor, prop_tol, None,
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
             prepared: dict) -> StringPlan:
    """One round's string plan; the points, candidates and modes of a sampling are computed
    once and reused by the later rounds on the same points (only omega changes)."""
    so = dataclasses.replace(o.strings, omega=omega, sampling=sampling)
    if sampling not in prepared:
        prepared[sampling] = prepare_strings(pattern, mesh, motion, so)
    return plan_strings(pattern, mesh, motion, so, prepared=prepared[sampling])


def _plan_rounds(pattern, mesh, motion, o: PlanOptions, anchor, progress, pool):
    prop_tol = o.prop_tol(pattern.diagonal)
    string_plans, results = [], []
    widen = False
    prepared: dict[str, PreparedStrings] = {}
    for r in range(o.rounds):
        omega = o.strings.omega * o.omega_factor**r
        if progress:
            progress(f"strings {r + 1}", 0, None, {"omega": omega})
        sampling = o.strings.sampling if r == 0 and not widen else _widened(o)
        try:
            sp = _strings(pattern, mesh, motion, o, omega, sampling, prepared)
        except PatternError as exc:
            if sampling == _widened(o) or "no candidate string survives" not in str(exc):
                raise
            log.info("round %d: %s; again with points beyond the creases (--sampling %s)",
                     r + 1, exc, _widened(o))
            widen = True
            sampling = _widened(o)
            sp = _strings(pattern, mesh, motion, o, omega, sampling, prepared)
        sp.sampling = sampling
        string_plans.append(sp)
        if anchor is None:
            anchor = _default_anchor(mesh, motion, sp.candidates.side)
        first = len(results)
        for res in _validate_round(mesh, motion, sp, r, omega, o, anchor, prop_tol, pool, progress):
            log.info("round %d (omega %.4g) solution %d: %d strings, %d threads, Hausdorff "
                     "max %.2f%% of the diagonal", r + 1, omega, res.index + 1, len(res.strings),
                     len(res.loops), 100 * res.validation.hausdorff_rel_max)
            results.append(res)
        accepted = [k for k in range(first, len(results)) if results[k].validation.accepted]
        if accepted:
            return string_plans, results, min(accepted, key=lambda k: results[k].validation.hausdorff_rel_max), anchor
    if not results:
        kept = string_plans[-1].candidates.counts()["after_pruning"]
        raise PatternError(
            f"no round selected any string (omega down to {o.strings.omega * o.omega_factor ** (o.rounds - 1):.3g}; "
            f"{kept} candidate strings kept after pruning, none of which helps the fold): try "
            "a finer --sampling, the other --side, more --rounds or a lower --omega",
            pattern.source)
    chosen = min(range(len(results)), key=lambda k: results[k].validation.hausdorff_rel_max)
    return string_plans, results, chosen, anchor
