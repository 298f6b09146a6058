"""The whole plan: mesh, target motion, strings, threads, simulation, validation, props and
schedules (``stringfold plan``).

Stages, each reported through ``progress(stage, done, total, info)``:

1. ``mesh`` and ``motion``: the crease-conforming mesh and the target folding motion
   (uniform drive steps, or adaptive ones where those lag: :mod:`.target_motion`; with
   ``options.remesh``: a pilot motion on the uniform mesh, the sheet remeshed from its
   folded pose's curvature and the motion on that mesh; ``inputs["remesh"]`` records it);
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
5. for the chosen solution, its threads' tension in newtons along its schedule, in the
   sheet's material (``options.sim.material``; :func:`planner.plan.simulation.schedule_tensions`:
   the simulated poses settled a little, shapes untouched), and ``uniform``: the paper's
   pull (every thread shortened by 1% of its initial length per step), its props and the
   re-run with them (``props``), each validated like any schedule;
6. winches (``options.winches``, :mod:`~stringfold.planner.plan.winch_search`): with
   ``auto`` (after the per-thread schedule validated) the fewest winches whose shared
   schedule still validates, with N that grouping; the chosen grouping becomes the plan's
   schedule and validation, the per-thread schedule stays as the reference;
7. a plan that is not validated gets a :class:`~stringfold.planner.plan.diagnosis.Diagnosis`
   (lagging creases, creases no string spans, tension only, what to try).

Why one thread per string by default: merging strings into loops was measured to make
every case worse (wavy pleats, 7 strings: 7.1% of the diagonal as separate threads, 17% as
3 loops), so ``threads="loops"`` is an option, not the default. The anchor legs of a thread
are routing and not part of the pulled length (eq. 15); they count in the thread to cut.
"""
from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..mesh.meshing import CreaseMesh, mesh_pattern
from ..motion.folding import FoldingMotion, FoldSettings
from ..strings.planning import StringPlan
from .options import PlanOptions
from .rounds import SolutionResult, plan_rounds, stage_progress, worker_pool
from .schedules import Schedule, shared_winch_schedule, uniform_schedule
from .simulation import schedule_tensions
from .target_motion import target_motion
from .diagnosis import Diagnosis, diagnose
from .interrupts import workers_stopped_on_interrupt
from .validation import Validation, find_props, thread_segments, validate_schedule
from .winch_search import WinchSearch, search_winches

log = logging.getLogger(__name__)

__all__ = ["Comparison", "Plan", "PlanOptions", "SolutionResult", "make_plan", "plan_rounds"]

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
    tension_n: np.ndarray | None = None  # (k, q) N along the chosen schedule, its material
    winch_search: WinchSearch | None = None
    per_thread: Comparison | None = None  # the chosen threads' per-thread schedule (reference)
    diagnosis: Diagnosis | None = None
    motion_steps: dict = field(default_factory=dict)  # how the target motion was stepped

    @property
    def solution(self) -> SolutionResult:
        return self.results[self.chosen]

    @property
    def points(self):
        return self.string_plans[self.solution.round].points

    @property
    def validated(self) -> bool:
        return self.solution.validation.accepted


def _comparisons(mesh, motion, sp: StringPlan, res: SolutionResult, o: PlanOptions,
                 prop_tol: float, progress):
    """The paper's uniform pull, with its props, and the shared-winch schedule."""
    L = res.target_lengths
    uni_s = uniform_schedule(motion.t, L, step_fraction=o.uniform_step, **o.timing)
    uni_v = validate_schedule(mesh, motion, res.loops, sp.point_vertex, uni_s, o.threshold,
                              o.sim, progress=stage_progress(progress, "uniform pull"),
                              anchors=res.anchors)
    props = find_props(L[-1], uni_v.simulated.loop_lengths[-1], prop_tol)
    uniform = Comparison(uni_s, uni_v, props)
    propped = None
    if props:
        pv = validate_schedule(mesh, motion, res.loops, sp.point_vertex, uni_s, o.threshold,
                               o.sim, progress=stage_progress(progress, "uniform with props"),
                               props=props, anchors=res.anchors)
        propped = Comparison(uni_s, pv, props)
    shared = None  # the winch search replaced the one --winches N comparison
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

    Ctrl-C (in the main thread) stops the worker processes at once and raises
    ``KeyboardInterrupt`` (:func:`~.interrupts.workers_stopped_on_interrupt`).

    Raises
    ------
    PatternError
        Bad options, or a pattern no string can fold.
    """
    o = options or PlanOptions()
    o.check(pattern.source)
    with workers_stopped_on_interrupt():  # Ctrl-C: the validation workers end at once
        return _make_plan(pattern, o, edge_length, min_angle_deg, motion, compare, inputs,
                          progress)


def _make_plan(pattern, o: PlanOptions, edge_length, min_angle_deg, motion, compare, inputs,
               progress) -> Plan:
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
    remesh, stepping = None, {}
    if motion is None:
        fold = FoldSettings(poses=o.poses, max_angle_deg=o.max_angle_deg)
        mesh, motion, remesh, stepping = target_motion(pattern, mesh, fold, o.motion_steps,
                                                       o.remesh, stage_progress(progress, "motion"))
    seconds["motion"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    anchor = None if o.anchor is None else np.asarray(o.anchor, dtype=float)
    sps, results, chosen, anchor = plan_rounds(pattern, mesh, motion, o, anchor, progress)
    seconds["strings_and_validation"] = time.perf_counter() - t0
    for k in ("candidates", "modes", "selection"):
        seconds[k] = sum(sp.seconds.get(k, 0.0) for sp in sps)
    seconds["validation"] = seconds["strings_and_validation"] - sum(
        seconds[k] for k in ("candidates", "modes", "selection"))
    res = results[chosen]
    # The paper's comparisons (uniform pull, then with its props) depend only on the chosen
    # strings' threads and target lengths: they run in a process of their own beside the
    # winch search, the diagnosis and the tensions (the plan is the same either way).
    t0 = time.perf_counter()
    prop_tol = o.prop_tol(pattern.diagonal)
    side = _side_process(o) if compare else contextlib.nullcontext(None)
    with side as pool:
        later = None
        if compare and pool is not None:
            later = pool.submit(_comparisons, mesh, motion, sps[res.round], res, o, prop_tol, None)
            if progress:
                progress("comparisons", 0, 1, {})
        t1 = time.perf_counter()
        search, per_thread = _fewer_winches(mesh, motion, sps[res.round], res, o,
                                            pattern.diagonal, progress)
        seconds["winches"] = time.perf_counter() - t1
        diagnosis = None
        if not res.validation.accepted:
            t1 = time.perf_counter()
            diagnosis = diagnose(mesh, motion, sps[res.round], res, o)
            log.info("not validated: %s", diagnosis.words())
            seconds["diagnosis"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        tension = _tensions(mesh, sps[res.round], res, o)
        seconds["tension"] = time.perf_counter() - t1
        uniform = propped = shared = None
        if compare:
            if later is None:
                uniform, propped, shared = _comparisons(mesh, motion, sps[res.round], res, o,
                                                        prop_tol, progress)
            else:
                uniform, propped, shared = later.result()
                if progress:
                    progress("comparisons", 1, 1, {})
            seconds["comparisons"] = time.perf_counter() - t0
    summary = pattern.summary()
    load = inputs or {"pattern": pattern.source, "width": summary["sheet_size_mm"][0],
                      "epsilon": summary["epsilon_mm"], "merge_tol": summary["merge_tol_mm"]}
    load = {**load, "edge_length": float(mesh.edge_length), "min_angle_deg": float(mesh.min_angle_deg)}
    if remesh is not None:  # with the field: remesh_from_record makes the sheet again
        load["remesh"] = remesh.summary(with_field=True)
    return Plan(o, pattern, mesh, motion, sps, results, chosen, anchor, uniform, propped,
                shared, seconds, load, tension, search, per_thread, diagnosis, stepping)


def _side_process(o: PlanOptions):
    """One forked worker for work beside the main process (``o.jobs`` 1, one core or no
    fork: none, and the work runs in line)."""
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    if o.jobs == 1 or (os.cpu_count() or 1) < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return contextlib.nullcontext(None)
    return ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("fork"))


def _fewer_winches(mesh, motion, sp: StringPlan, res: SolutionResult, o: PlanOptions,
                   diagonal: float, progress):
    """Search the winches (``o.winches``) and make the chosen grouping the solution's
    schedule; returns the search and the per-thread schedule it replaced (or None)."""
    asked = o.asked_winches
    q = len(res.loops)
    if o.winches == "per-thread" or q < 2 or (asked is None and not res.validation.accepted):
        return None, None
    if asked is not None and asked >= q:
        return None, None
    with worker_pool(o, tasks=q - 1) as pool:
        batch = getattr(pool, "_max_workers", 1) if pool is not None else 1
        search = search_winches(mesh, motion, res.loops, sp.point_vertex, res.target_lengths,
                                asked=asked, threshold=o.threshold, sim=o.sim, timing=o.timing,
                                prop_tol=o.prop_tol(diagonal), pool=pool, batch=batch,
                                progress=progress, anchors=res.anchors)
    best = search.best
    if best is None:
        log.info("winches: no grouping of the %d threads onto fewer winches validates; one "
                 "winch per thread", q)
        return search, None
    per_thread = Comparison(res.schedule, res.validation, res.props)
    res.schedule, res.validation, res.props = best.schedule, best.validation, best.props
    log.info("winches: %d threads on %d winch(es), Hausdorff max %.2f%% of the diagonal",
             q, best.winches, 100 * best.validation.hausdorff_rel_max)
    return search, per_thread


def _tensions(mesh, sp: StringPlan, res: SolutionResult, o: PlanOptions) -> np.ndarray:
    """Each thread's tension (N) along the chosen schedule, in the sheet's material."""
    segments = thread_segments(res.loops, sp.point_vertex)
    fixed = res.anchors if len(res.anchors) else np.zeros((1, 3))
    tension = schedule_tensions(mesh, segments, fixed, res.validation.simulated,
                                res.schedule.lengths, o.sim)
    log.info("thread tension (%s): peak %s N", o.sim.material,
             np.array2string(tension.max(axis=0), precision=2))
    return tension
