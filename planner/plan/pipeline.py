"""The whole plan: mesh, target motion, strings, threads, simulation, validation, props and
schedules (``stringfold plan``).

Stages, each reported through ``progress(stage, done, total, info)``:

1. ``mesh`` and ``motion``: the crease-conforming mesh and the target folding motion;
2. per round of the paper's Fig. 6 loop, ``strings``: candidates, modes and the sparse
   selection at that round's omega (``omega * omega_factor**round``), K solutions;
3. per solution ``validation``: its strings become threads (one per string by default,
   or traced into loops), each thread follows its own length along the target motion (the
   per-loop schedule) and the string-driven simulation of the precreased sheet checks it:
   the Hausdorff distance to the target at every matched time over the sheet diagonal
   (:func:`planner.plan_validation.validate_schedule`). Props are the strings the
   simulation leaves too short at t = 1 (the sheet overfolds there);
4. when no solution of a round is within the threshold, the next round lowers omega (more
   strings); after ``rounds`` the solution closest to the target is chosen and the plan says
   it was not validated;
5. for the chosen solution, ``uniform``: the paper's pull (every thread shortened by 1% of
   its initial length per step), its props and the re-run with them (``props``), and with
   ``winches`` the ``shared-winch`` schedule, each validated like any schedule.

Why one thread per string by default: merging strings into loops was measured to make
every case worse (wavy pleats, 7 strings: 7.1% of the diagonal as separate threads, 17% as
3 loops), so ``threads="loops"`` is an option, not the default. The anchor legs of a thread
are routing and not part of the pulled length (eq. 15); they count in the thread to cut.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import PatternError
from ..motion.folding import FoldSettings, FoldingMotion, fold_motion
from .loops import Loop, loop_lengths, place_anchor, trace_loops
from ..mesh.meshing import CreaseMesh, mesh_pattern
from .validation import (Validation, find_props, per_string_loops, target_thread_lengths,
                              validate_schedule)
from .schedules import Schedule, per_loop_schedule, shared_winch_schedule, uniform_schedule
from ..strings.planning import StringOptions, StringPlan, plan_strings
from .simulation import SimSettings

log = logging.getLogger(__name__)

__all__ = ["PlanOptions", "SolutionResult", "Comparison", "Plan", "make_plan", "plan_rounds"]

THREADS = ("per-string", "loops")


@dataclass(frozen=True)
class PlanOptions:
    """Options of :func:`make_plan` (the ``stringfold plan`` flags).

    Attributes
    ----------
    strings : StringOptions
        Selection options; ``strings.omega`` is the first round's omega.
    max_angle_deg, poses : float, int
        Drive cap and pose count of the target motion.
    threads : {"per-string", "loops"}
    threshold : float
        Largest accepted Hausdorff distance over the sheet diagonal.
    rounds, omega_factor : int, float
        The Fig. 6 loop: at most ``rounds`` selections, omega times ``omega_factor`` each.
    max_speed, duration : float or None
        Schedule timing, exactly one: the fastest thread's speed (mm/s) or the total (s).
    winches : int or None
        Also build and validate a shared-winch schedule on this many winches.
    anchor : (3,) float or None
        Anchor position (mm, the flat sheet's frame); default below the folded model.
    uniform_step : float
        The paper's pull: shortening per step as a fraction of each thread's initial length.
    prop_tolerance : float or None
        Shortfall (mm) at t = 1 that needs a prop; default 0.5% of the sheet diagonal.
    seed : int
        Seeds the loop tracing.
    jobs : int
        Processes that validate a round's solutions side by side (0: one per core; the
        results do not depend on it).
    sim : SimSettings
        The precreased sheet the strings pull (weak creases, rest angle).
    """

    strings: StringOptions = field(default_factory=lambda: StringOptions(omega=0.01))
    max_angle_deg: float = 100.0
    poses: int = 21
    threads: str = "per-string"
    threshold: float = 0.05
    rounds: int = 3
    omega_factor: float = 0.25
    max_speed: float | None = 5.0
    duration: float | None = None
    winches: int | None = None
    anchor: tuple | None = None
    uniform_step: float = 0.01
    prop_tolerance: float | None = None
    seed: int = 0
    sim: SimSettings = field(default_factory=SimSettings)
    jobs: int = 0

    def check(self, where: str) -> None:
        """Raise PatternError for options no plan can use, before any work is done."""
        self.strings.check(where)
        problems = []
        if self.threads not in THREADS:
            problems.append(f"threads must be one of {', '.join(THREADS)}")
        if not 0 < self.threshold:
            problems.append("--threshold must be positive")
        if self.rounds < 1:
            problems.append("--rounds must be at least 1")
        if not 0 < self.omega_factor < 1:
            problems.append("--omega-factor must be in (0, 1)")
        if (self.max_speed is None) == (self.duration is None):
            problems.append("give exactly one of --max-speed and --duration")
        elif not (self.max_speed or self.duration) > 0:
            problems.append("--max-speed / --duration must be positive")
        if self.jobs < 0:
            problems.append("--jobs must be 0 (one per core) or more")
        if self.winches is not None and self.winches < 1:
            problems.append("--winches must be at least 1")
        if not 0 < self.max_angle_deg <= 180:
            problems.append(f"--max-angle must be in (0, 180] degrees, got {self.max_angle_deg}")
        if self.poses < 3:
            problems.append("--poses must be at least 3")
        if not 0 < self.uniform_step < 1:
            problems.append("--uniform-step must be in (0, 1)")
        if self.anchor is not None and (len(self.anchor) != 3
                                        or not all(math.isfinite(x) for x in self.anchor)):
            problems.append("--anchor must be three finite numbers X,Y,Z (mm)")
        if problems:
            raise PatternError("; ".join(problems), where)

    def prop_tol(self, diagonal: float) -> float:
        """Shortfall (mm) that needs a prop on a sheet of this diagonal."""
        return self.prop_tolerance if self.prop_tolerance is not None else 0.005 * diagonal

    @property
    def timing(self) -> dict:
        return {"max_speed": self.max_speed} if self.duration is None else {"duration": self.duration}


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


@dataclass
class Comparison:
    """Another schedule for the chosen threads, validated the same way."""

    schedule: Schedule
    validation: Validation
    props: list = field(default_factory=list)


@dataclass
class Plan:
    """Everything :func:`make_plan` computed; :mod:`planner.plan_document` writes it."""

    options: PlanOptions
    pattern: object
    mesh: CreaseMesh
    motion: FoldingMotion
    string_plans: list[StringPlan]
    results: list[SolutionResult]
    chosen: int
    anchor: np.ndarray
    uniform: Comparison | None
    uniform_props: Comparison | None
    shared: Comparison | None
    seconds: dict
    inputs: dict = field(default_factory=dict)

    @property
    def solution(self) -> SolutionResult:
        return self.results[self.chosen]

    @property
    def points(self):
        return self.string_plans[self.solution.round].points

    @property
    def validated(self) -> bool:
        return self.solution.validation.accepted


def _threads(pairs: np.ndarray, kind: str, seed: int) -> list[Loop]:
    return per_string_loops(pairs) if kind == "per-string" else trace_loops(pairs, seed)


def _default_anchor(mesh: CreaseMesh, motion: FoldingMotion, side: str) -> np.ndarray:
    import trimesh

    final = motion.vertices[-1]
    normals = trimesh.Trimesh(final, mesh.faces, process=False).vertex_normals
    sign = 1.0 if side == "front" else -1.0
    return place_anchor(final, sign * normals, mesh.pattern.diagonal)


def _evaluate(mesh, motion, pairs: np.ndarray, point_vertex: np.ndarray, meta: dict,
              o: PlanOptions, anchor: np.ndarray, prop_tol: float, progress=None) -> SolutionResult:
    """Threads, per-loop schedule and its validation for one selected string set."""
    loops = _threads(pairs, o.threads, o.seed)
    lengths = target_thread_lengths(loops, point_vertex, motion.vertices)
    sched = per_loop_schedule(motion.t, lengths, **o.timing)
    v = validate_schedule(mesh, motion, loops, point_vertex, sched, o.threshold, o.sim,
                          progress=progress)
    props = find_props(lengths[-1], v.simulated.loop_lengths[-1], prop_tol)
    path = loop_lengths(loops, point_vertex, mesh.vertices, anchor)
    return SolutionResult(meta["round"], meta["index"], meta["omega"], meta["strings"], pairs,
                          meta["objective"], meta["gap"], meta["lower_bound"], loops, path,
                          lengths, sched, v, props)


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
        jobs.append((sp.pairs[sol.strings], sp.points.vertex, meta))
    stage = f"validation {r + 1}"
    if pool is None or len(jobs) < 2:
        out = []
        for k, (pairs, pv, meta) in enumerate(jobs):
            step = _stage_progress(progress, f"{stage}.{meta['index'] + 1}")
            out.append(_evaluate(mesh, motion, pairs, pv, meta, o, anchor, prop_tol, step))
        return out
    futures = [pool.submit(_evaluate, mesh, motion, pairs, pv, meta, o, anchor, prop_tol)
               for pairs, pv, meta in jobs]
    if progress:
        progress(stage, 0, len(futures), {})
    from concurrent.futures import as_completed

    for done, _ in enumerate(as_completed(futures), 1):
        if progress:
            progress(stage, done, len(futures), {})
    return [f.result() for f in futures]


def _stage_progress(progress, stage: str):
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
    with _worker_pool(o) as pool:
        return _plan_rounds(pattern, mesh, motion, o, anchor, progress, pool)


def _worker_pool(o: PlanOptions):
    """Processes for the validations of a round (``o.jobs``; 0 = one per core)."""
    import contextlib
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    jobs = o.jobs or (os.cpu_count() or 1)
    jobs = min(jobs, o.strings.solutions)
    if jobs < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return contextlib.nullcontext(None)
    return ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("fork"))


def _plan_rounds(pattern, mesh, motion, o: PlanOptions, anchor, progress, pool):
    prop_tol = o.prop_tol(pattern.diagonal)
    string_plans, results = [], []
    for r in range(o.rounds):
        omega = o.strings.omega * o.omega_factor**r
        if progress:
            progress(f"strings {r + 1}", 0, None, {"omega": omega})
        sp = plan_strings(pattern, mesh, motion, dataclasses.replace(o.strings, omega=omega))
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


def _comparisons(mesh, motion, sp: StringPlan, res: SolutionResult, o: PlanOptions,
                 prop_tol: float, progress):
    """The paper's uniform pull, with its props, and the shared-winch schedule."""
    L = res.target_lengths
    uni_s = uniform_schedule(motion.t, L, step_fraction=o.uniform_step, **o.timing)
    uni_v = validate_schedule(mesh, motion, res.loops, sp.points.vertex, uni_s, o.threshold,
                              o.sim, progress=_stage_progress(progress, "uniform pull"))
    props = find_props(L[-1], uni_v.simulated.loop_lengths[-1], prop_tol)
    uniform = Comparison(uni_s, uni_v, props)
    propped = None
    if props:
        pv = validate_schedule(mesh, motion, res.loops, sp.points.vertex, uni_s, o.threshold,
                               o.sim, progress=_stage_progress(progress, "uniform with props"),
                               props=props)
        propped = Comparison(uni_s, pv, props)
    shared = None
    if o.winches is not None and o.winches < len(res.loops):
        sh_s = shared_winch_schedule(motion.t, L, o.winches, **o.timing)
        sh_v = validate_schedule(mesh, motion, res.loops, sp.points.vertex, sh_s, o.threshold,
                                 o.sim, progress=_stage_progress(progress, "shared winch"))
        shared = Comparison(sh_s, sh_v, find_props(L[-1], sh_v.simulated.loop_lengths[-1], prop_tol))
    return uniform, propped, shared


def make_plan(pattern, options: PlanOptions | None = None, *, edge_length: float | None = None,
              min_angle_deg: float | None = None, motion: FoldingMotion | None = None,
              compare: bool = True, inputs: dict | None = None, progress=None) -> Plan:
    """Run the whole pipeline on a crease pattern (see the module docstring).

    Parameters
    ----------
    pattern : CreasePattern
    options : PlanOptions
    edge_length, min_angle_deg : float, optional
        Meshing (default: the pattern's epsilon, 28 degrees).
    motion : FoldingMotion, optional
        A target motion of this mesh to reuse.
    compare : bool
        Also run the uniform pull, its props and the shared-winch schedule.
    inputs : dict, optional
        How the pattern was loaded (``pattern`` spec and the keywords of
        :func:`planner.pattern_io.load_pattern`), kept so the plan's sheet can be rebuilt
        (:meth:`planner.plan_document.PlanRecord.rebuild_mesh`); by default the pattern's
        source, sheet width, sampling and merge tolerance.
    progress : callable, optional
        ``progress(stage, done, total, info)``.

    Raises
    ------
    PatternError
        Bad options, or a pattern no string can fold.
    """
    o = options or PlanOptions()
    o.check(pattern.source)
    seconds = {}
    t0 = time.perf_counter()
    if motion is None:
        kw = {} if min_angle_deg is None else {"min_angle_deg": min_angle_deg}
        mesh = mesh_pattern(pattern, edge_length, **kw)
    else:
        mesh = motion.mesh
    seconds["mesh"] = time.perf_counter() - t0
    if progress:
        progress("mesh", 1, 1, {"faces": len(mesh.faces)})
    t0 = time.perf_counter()
    if motion is None:
        fold_progress = _stage_progress(progress, "motion")
        motion = fold_motion(mesh, FoldSettings(poses=o.poses, max_angle_deg=o.max_angle_deg),
                             fold_progress)
    seconds["motion"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    anchor = None if o.anchor is None else np.asarray(o.anchor, dtype=float)
    sps, results, chosen, anchor = plan_rounds(pattern, mesh, motion, o, anchor, progress)
    seconds["strings_and_validation"] = time.perf_counter() - t0
    for k in ("candidates", "modes", "selection"):
        seconds[k] = sum(sp.seconds.get(k, 0.0) for sp in sps)
    seconds["validation"] = seconds["strings_and_validation"] - sum(
        seconds[k] for k in ("candidates", "modes", "selection"))
    uniform = propped = shared = None
    if compare:
        t0 = time.perf_counter()
        prop_tol = o.prop_tol(pattern.diagonal)
        res = results[chosen]
        uniform, propped, shared = _comparisons(mesh, motion, sps[res.round], res, o, prop_tol,
                                                progress)
        seconds["comparisons"] = time.perf_counter() - t0
    summary = pattern.summary()
    load = inputs or {"pattern": pattern.source, "width": summary["sheet_size_mm"][0],
                      "epsilon": summary["epsilon_mm"], "merge_tol": summary["merge_tol_mm"]}
    load = {**load, "edge_length": float(mesh.edge_length), "min_angle_deg": float(mesh.min_angle_deg)}
    return Plan(o, pattern, mesh, motion, sps, results, chosen, anchor, uniform, propped,
                shared, seconds, load)
