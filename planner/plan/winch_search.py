"""Fewer winches: the smallest number of winches whose shared schedule still validates.

One XM430 costs as much as the rest of a rig, and the paper pulls its models with 2-5
strings together. After a plan's per-loop schedule (one winch per thread) validates, the
threads are grouped onto k winches by how alike their reel-in profiles are
(:func:`~stringfold.planner.plan.schedules.shared_winch_schedule`: each winch reels all its
threads in by the same length, the group's mean), and each grouping is simulated and
validated like any schedule. k runs upwards from 1, so the first grouping that validates is
the fewest winches that fold the sheet within the threshold with these threads; groupings
run side by side in the plan's worker pool, a batch at a time, and the search stops at the
first batch that holds a valid one (a larger k is never tried once a smaller one passed).

Every grouping tried is kept (winches -> Hausdorff), so plan.json and the report can show
the whole table and which one was chosen.

Threads on both sides of the sheet (``Loop.side``) never share a winch (a spool sits beyond
one side): the counts start at the number of sides the threads use.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .loops import Loop
from .schedules import Schedule, shared_winch_schedule
from .validation import Validation, find_props, validate_schedule

log = logging.getLogger(__name__)

__all__ = ["WinchTrial", "WinchSearch", "loop_sides", "search_winches", "winch_counts",
           "winch_table"]


@dataclass
class WinchTrial:
    """One grouping of the threads onto winches, validated.

    Attributes
    ----------
    winches : int
    schedule : Schedule
        The shared-winch schedule (``schedule.winch``: the winch of every thread).
    validation : Validation
    props : list of (int, float)
    """

    winches: int
    schedule: Schedule
    validation: Validation
    props: list

    def row(self) -> dict:
        """JSON-ready row of the table winches -> Hausdorff."""
        return {"winches": int(self.winches),
                "winch": [int(w) + 1 for w in self.schedule.winch],
                "hausdorff_rel_max": round(float(self.validation.hausdorff_rel_max), 6),
                "validated": bool(self.validation.accepted)}


@dataclass
class WinchSearch:
    """Every grouping tried and the one chosen.

    Attributes
    ----------
    threads : int
        Threads of the plan (its per-loop schedule uses as many winches).
    trials : list of WinchTrial
        In the order of their winch counts.
    chosen : int or None
        Index into ``trials`` of the grouping the plan drives; None: none tried validated
        (or none was tried), the per-loop schedule stays.
    asked : int or None
        The winch count asked for (``--winches N``); None for ``auto``.
    """

    threads: int
    trials: list
    chosen: int | None
    asked: int | None = None

    @property
    def best(self) -> WinchTrial | None:
        return None if self.chosen is None else self.trials[self.chosen]


def winch_counts(threads: int, asked: int | None, fewest: int = 1) -> list[int]:
    """The winch counts to try, in order: ``auto`` (None) ``fewest`` .. threads-1; N: just
    N (at least ``fewest``: the sides the threads use, which share no winch)."""
    if asked is not None:
        return [max(int(asked), fewest)] if max(asked, fewest) < threads else []
    return list(range(max(1, fewest), threads))


def loop_sides(loops: list[Loop]) -> list[str] | None:
    """The side of every thread, None when all run on one side (or none is known)."""
    sides = [lp.side or "front" for lp in loops]
    return sides if len(set(sides)) > 1 else None


def _trial(mesh, motion, loops: list[Loop], point_vertex: np.ndarray, t: np.ndarray,
           target_lengths: np.ndarray, k: int, threshold: float, sim, timing: dict,
           prop_tol: float, anchors=None) -> WinchTrial:
    sched = shared_winch_schedule(t, target_lengths, k, sides=loop_sides(loops), **timing)
    v = validate_schedule(mesh, motion, loops, point_vertex, sched, threshold, sim, anchors=anchors)
    props = find_props(target_lengths[-1], v.simulated.loop_lengths[-1], prop_tol)
    return WinchTrial(int(sched.winch.max()) + 1, sched, v, props)


def search_winches(mesh, motion, loops: list[Loop], point_vertex: np.ndarray,
                   target_lengths: np.ndarray, *, asked: int | None = None,
                   threshold: float = 0.05, sim=None, timing: dict | None = None,
                   prop_tol: float = 0.0, pool=None, batch: int = 1,
                   progress=None, anchors: np.ndarray | None = None) -> WinchSearch:
    """Search the fewest winches whose shared schedule validates (module docstring).

    Parameters
    ----------
    mesh, motion
        The plan's sheet and target motion.
    loops : list of Loop
        The chosen solution's threads.
    point_vertex : (a,) int
        Mesh vertex of every actuation point.
    target_lengths : (p, q) float
        Each thread's length at the motion's poses (mm).
    asked : int, optional
        ``--winches N``: try only N (validated or not, it is the one reported). None:
        ``auto``.
    threshold, sim, timing, prop_tol
        As the plan's own validation.
    pool : concurrent.futures.Executor, optional
        Runs ``batch`` groupings side by side (the results do not depend on it).
    progress : callable, optional
        ``progress(stage, done, total, info)`` after every grouping.
    anchors : (h, 3) float, optional
        Holes of anchor strings among the threads.
    """
    q = len(loops)
    timing = timing or {"max_speed": 5.0}
    sides = loop_sides(loops)
    counts = winch_counts(q, asked, 1 if sides is None else len(set(sides)))
    trials: list[WinchTrial] = []
    args = (mesh, motion, loops, point_vertex, motion.t, target_lengths)
    batch = max(1, int(batch)) if pool is not None else 1
    seen: set[int] = set()
    for start in range(0, len(counts), batch):
        ks = counts[start:start + batch]
        if pool is not None and len(ks) > 1:
            futures = [pool.submit(_trial, *args, k, threshold, sim, timing, prop_tol, anchors)
                       for k in ks]
            got = [f.result() for f in futures]
        else:
            got = [_trial(*args, k, threshold, sim, timing, prop_tol, anchors) for k in ks]
        for tr in got:
            # k-means may leave a winch empty: the same grouping under another k
            if tr.winches in seen:
                continue
            seen.add(tr.winches)
            trials.append(tr)
            log.info("threads on %d winch(es): Hausdorff max %.2f%% of the diagonal%s",
                     tr.winches, 100 * tr.validation.hausdorff_rel_max,
                     " (validated)" if tr.validation.accepted else "")
        if progress:
            progress("winches", min(start + batch, len(counts)), len(counts), {})
        if asked is None and any(tr.validation.accepted for tr in trials):
            break
    trials.sort(key=lambda tr: tr.winches)
    ok = [i for i, tr in enumerate(trials) if tr.validation.accepted]
    if asked is not None:
        chosen = 0 if trials else None
    else:
        chosen = ok[0] if ok else None
    return WinchSearch(q, trials, chosen, asked)


def winch_table(plan) -> dict:
    """plan.json's ``winches``: the search's table with the per-thread row.

    ``asked`` (``auto``, ``per-thread`` or N), ``threads``, ``chosen`` (winches the
    schedule uses) and ``tried``: per grouping ``winches``, ``winch`` (per thread, from 1),
    ``hausdorff_rel_max`` and ``validated``, in the order of their winch counts.
    """
    res = plan.solution
    search = getattr(plan, "winch_search", None)
    per = getattr(plan, "per_thread", None)
    ref = per.validation if per is not None else res.validation
    q = len(res.loops)
    rows = [] if search is None else [t.row() for t in search.trials]
    rows.append({"winches": q, "winch": list(range(1, q + 1)),
                 "hausdorff_rel_max": round(float(ref.hausdorff_rel_max), 6),
                 "validated": bool(ref.accepted)})
    rows.sort(key=lambda r: r["winches"])
    return {"asked": plan.options.winches, "threads": q,
            "chosen": int(np.max(res.schedule.winch)) + 1, "tried": rows}
