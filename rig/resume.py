"""Continuing a run the journal says did not finish: where each thread stands, and the rows
that take the winches from there back onto the schedule without a jump.

- :func:`reconcile` compares each servo's present position with the journal's last
  confirmed one. A servo that rebooted (power lost, a reset) comes back with its
  multi-turn count lost: the present position is within one turn, at the same angle
  modulo 4096. The turn is recovered from the journal (said so, and in the journal); a
  difference no whole number of turns explains within the tolerance is refused
  (:class:`~rig.errors.ResumeRefused`): a partially reeled thread is never taken as home.
- :class:`StartPoint` is where a run continues (the plan's time and the servos' present
  positions); :func:`continue_rows` turns a run's rows (times from 0, reel per winch) into
  a ramp from the present reel to the schedule's at that time (at :data:`RAMP_FRACTION` of
  the envelope's speed) followed by the rest of the schedule, and maps the run's
  schedule clock back onto the plan's time axis.
- :func:`interp_rows`, the command of a cycle: every winch's reel interpolated at once.

:func:`plan_resume` checks a journaled run can be continued and gathers what it takes;
:func:`resume_on` continues it on a bus. The command ``stringfold rig resume RUN`` is in
:mod:`rig.run_session`.
"""
from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from .cycle_check import Watch
from .errors import ResumeRefused
from .registers import TICKS_PER_REV
from .winch import Winch

log = logging.getLogger(__name__)

__all__ = ["RAMP_FRACTION", "Reconciled", "ResumePlan", "StartPoint", "continue_rows",
           "interp_rows", "journal_config", "plan_resume", "reconcile", "resume_on", "resume_rows"]

#: A resume ramps to the schedule at this fraction of the envelope's speed.
RAMP_FRACTION = 0.5


def interp_rows(t: float, times: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``np.interp(t, times, rows[:, j])`` for every column ``j`` at once (the same
    arithmetic: held at the ends, linear between).

    Parameters
    ----------
    t : float
    times : (k,) float, increasing
    rows : (k, w) float

    Returns
    -------
    (w,) float
    """
    if t <= times[0]:
        return rows[0].copy()
    if t >= times[-1]:
        return rows[-1].copy()
    i = int(np.searchsorted(times, t, side="right")) - 1
    slope = (rows[i + 1] - rows[i]) / (times[i + 1] - times[i])
    return slope * (t - times[i]) + rows[i]


@dataclass(frozen=True)
class StartPoint:
    """Where a resumed run starts.

    Attributes
    ----------
    schedule_s : float
        The plan's time to continue from (s, the plan's ``time_s`` axis).
    positions : mapping
        Servo ID -> present position (ticks, in the servo's own count).
    """

    schedule_s: float
    positions: Mapping[int, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Reconciled:
    """What :func:`reconcile` found for one winch.

    Attributes
    ----------
    servo_id : int
    home_ticks : int
        The home to use from now on, in the servo's present count (the journal's, moved by
        whole turns the servo lost).
    turns_lost : int
        Whole turns the servo's count lost (0: none).
    present_mm : float
        Its thread reeled in now (mm from home).
    off_mm : float
        How far it is from the journal's last confirmed reel (mm).
    """

    servo_id: int
    home_ticks: int
    turns_lost: int
    present_mm: float
    off_mm: float

    def message(self) -> str | None:
        if not self.turns_lost:
            return None
        return (f"servo {self.servo_id}: its multi-turn count was lost (a reboot?): present "
                f"position is {self.turns_lost:+d} turn(s) from the journal's; the turn is "
                "recovered from the journal")


def reconcile(winches: Sequence[Winch], last_ticks: Mapping[int, float],
              present_ticks: Mapping[int, int], tolerance_mm: float,
              run_id: int | str = "RUN") -> list[Reconciled]:
    """Each winch's home in the servo's present count, from the journal's last confirmed
    position (``last_ticks``, in the count of the journal's ``home_ticks``, set on the
    winches) and the present position.

    Raises
    ------
    ResumeRefused
        A servo off the journal's position by more than ``tolerance_mm`` after the best
        whole number of turns, or without a confirmed position.
    """
    out = []
    for w in winches:
        sid = w.servo_id
        last = last_ticks.get(sid)
        if last is None or not np.isfinite(last):
            raise ResumeRefused(f"servo {sid}: the journal has no confirmed position of it: "
                                "cannot tell where its thread stands (unrig, then "
                                f"'rig run ... --abandon {run_id}')")
        now = int(present_ticks[sid])
        turns = int(round((last - now) / TICKS_PER_REV))
        if turns and not 0 <= now < TICKS_PER_REV:  # a reboot leaves it within one turn
            turns = 0
        home = int(w.home_ticks) - turns * TICKS_PER_REV
        moved = replace(w, home_ticks=home)
        present_mm = moved.reel_for(now)
        off = present_mm - moved.reel_for(last - turns * TICKS_PER_REV)
        if abs(off) > tolerance_mm:
            turned = f", after {turns} lost turn(s)" if turns else ""
            raise ResumeRefused(
                f"servo {sid}: {abs(off):.2f} mm off the journal's last confirmed reel "
                f"(tolerance {tolerance_mm:g} mm{turned}): the thread may have been moved or "
                "slipped; not resuming. Unrig the sheet, then 'stringfold rig run ... "
                f"--abandon {run_id}'")
        out.append(Reconciled(sid, home, -turns, float(present_mm), float(off)))
    return out


def continue_rows(times: np.ndarray, reel: np.ndarray, *, plan_t0_s: float,
                  speed_scale: float, start_s: float, present_mm: np.ndarray,
                  ramp_speed_mm_s: float
                  ) -> tuple[np.ndarray, np.ndarray, float, Callable[[float], float]]:
    """The rows of a run that continues the schedule from the plan's time ``start_s``.

    Parameters
    ----------
    times : (k,) float
        The run's row times (s from 0, at the speed scale).
    reel : (k, w) float
        Reel per winch per row (mm from home).
    plan_t0_s, speed_scale : float
        The plan's first time (s) and the run's speed scale: plan time =
        ``plan_t0_s + speed_scale * run time``.
    start_s : float
        Where to continue on the plan's time axis (s).
    present_mm : (w,) float
        Where the threads are now (mm from home).
    ramp_speed_mm_s : float
        The ramp's speed (mm/s) from ``present_mm`` to the schedule at ``start_s``.

    Returns
    -------
    times, reel : (k', ) and (k', w) float
        A ramp row at 0 s (the present reel) and at ``ramp_s`` (the schedule's reel at
        ``start_s``), then the schedule's rows after ``start_s``.
    ramp_s : float
    to_plan : callable
        The run's schedule clock (s) -> the plan's time (s).
    """
    tc = float(np.clip((start_s - plan_t0_s) / speed_scale, 0.0, times[-1]))
    at = interp_rows(tc, times, reel)
    present = np.asarray(present_mm, dtype=float)
    ramp_s = max(float(np.abs(at - present).max()) / ramp_speed_mm_s, 1e-3)
    later = times > tc
    new_times = np.concatenate([[0.0, ramp_s], ramp_s + times[later] - tc])
    new_reel = np.vstack([present[None, :], at[None, :], reel[later]])

    def to_plan(command_s: float) -> float:
        return plan_t0_s + speed_scale * (tc + max(0.0, command_s - ramp_s))

    return new_times, new_reel, ramp_s, to_plan


def resume_rows(winches: Sequence[Winch], envelope, times: np.ndarray, reel: np.ndarray,
                plan_t0_s: float, speed_scale: float, start: StartPoint):
    """A resumed run's rows (:func:`continue_rows` from the servos' present positions, at
    :data:`RAMP_FRACTION` of ``envelope``'s speed), its first cycle check's
    :class:`~rig.cycle_check.Watch` and its plan clock: ``(times, reel, watch, to_plan)``."""
    present = np.array([x.reel_for(start.positions[x.servo_id]) for x in winches])
    times, reel, ramp_s, to_plan = continue_rows(
        times, reel, plan_t0_s=plan_t0_s, speed_scale=speed_scale, start_s=start.schedule_s,
        present_mm=present, ramp_speed_mm_s=RAMP_FRACTION * envelope.max_speed_mm_s)
    log.info("resuming at the plan's %.3f s: a %.2f s ramp from %s mm", start.schedule_s,
             ramp_s, np.round(present, 3).tolist())
    watch = Watch(dict(start.positions), present, (None,) * len(winches))
    return times, reel, watch, to_plan


# ---------------------------------------------------------------------------- the command

def _resumable(journal, run: dict) -> dict:
    """The open run to continue, or the refusal."""
    open_runs = journal.open_runs(run["port"], run["servo_ids"])
    for r in open_runs:
        if r["id"] == run["id"]:
            if r["state"] == "holding":
                raise ResumeRefused(f"run {run['id']} completed and is holding its threads: "
                                    "nothing to resume ('stringfold rig release')")
            return r
    for r in open_runs:
        if run["id"] in [c["id"] for c in journal.chain(r["id"])]:
            raise ResumeRefused(f"run {run['id']} was continued by run {r['id']}: "
                                f"'stringfold rig resume {r['id']}'")
    why = ("was abandoned" if run["abandoned_utc"] else "never moved" if not run["cycles"]
           else f"ended {run['outcome']}" if run["outcome"] else "was continued")
    raise ResumeRefused(f"run {run['id']} {why}: nothing to resume")


def journal_config(run: dict, cfg_file=None, given_config: bool = False):
    """The run's configuration: ``cfg_file`` when given, else the journal's."""
    from .envelope import SafetyEnvelope
    from .rig_config import RigConfig

    if given_config:
        return cfg_file
    doc = run["rig_config"] or {}
    kw = {k: doc[k] for k in ("spool_radius_mm", "reel_in_positive", "calibration")
          if doc.get(k) is not None}
    return RigConfig(baud=run["baud"] or doc.get("baud", 57600),
                     control_hz=doc.get("control_hz", 100.0),
                     envelope=SafetyEnvelope(**doc.get("envelope", {})),
                     **doc.get("monitor", {}), **kw, source=f"journal run {run['id']}")


def _last_confirmed(journal, run: dict, winches):
    """(plan time s, servo ID -> ticks) of the last cycle every servo was read in; the
    homes at the plan's start when none was committed."""
    c = journal.cycles(run["id"])
    ok = np.flatnonzero(np.isfinite(c["present_ticks"]).all(axis=1))
    if ok.size == 0:
        return None, {w.servo_id: float(w.home_ticks) for w in winches}
    i = int(ok[-1])
    return float(c["schedule_s"][i]), {w.servo_id: float(c["present_ticks"][i, j])
                                       for j, w in enumerate(winches)}


@dataclass
class ResumePlan:
    """What the journal says about a run to continue (:func:`plan_resume`).

    Attributes
    ----------
    run : dict
        Its journal row.
    record : planner PlanRecord
    cfg : RigConfig
        The run's configuration (the journal's, or the one given).
    winches : list of Winch
        With the run's homes (the journal's count).
    schedule_s : float
        The last confirmed plan time (s).
    last_ticks : dict
        Servo ID -> last confirmed position (ticks, the journal's count).
    tolerance_mm : float
    """

    run: dict
    record: object
    cfg: object
    winches: list
    schedule_s: float
    last_ticks: dict
    tolerance_mm: float


def plan_resume(journal, run_id: int, *, cfg_file=None, servos=None, port=None, baud=None,
                tolerance_mm: float | None = None) -> ResumePlan:
    """Check that run ``run_id`` can be continued and gather what it takes.

    Raises
    ------
    ResumeRefused
        Nothing to resume (finished, abandoned, continued, never homed), other servos, or a
        plan.json missing or changed.
    """
    from stringfold.planner import read_plan

    from .journal import COMMIT_PERIOD_S, plan_sha256

    run = _resumable(journal, journal.run(run_id))
    ids = list(run["servo_ids"])
    if servos is not None and sorted(servos) != sorted(ids):
        raise ResumeRefused(f"run {run['id']} ran servos {ids}, not {list(servos)}")
    if plan_sha256(run["plan_dir"]) != run["plan_sha256"]:
        raise ResumeRefused(f"run {run['id']}: {run['plan_dir']}/plan.json is missing or "
                            "changed since the run started: not resuming")
    record = read_plan(run["plan_dir"])
    cfg = journal_config(run, cfg_file, cfg_file is not None)
    cfg = cfg.with_overrides(port=port or run["port"], baud=baud, servos=ids)
    from .run_session import winches_of

    winches = winches_of(run, cfg)
    if any(w.home_ticks is None for w in winches):
        raise ResumeRefused(f"run {run['id']} was never homed: nothing moved, nothing to "
                            "resume")
    t_c, last = _last_confirmed(journal, run, winches)
    t_c = float(record.schedule.time_s[0]) if t_c is None else t_c
    tol = tolerance_mm if tolerance_mm is not None else \
        cfg.tracking_tolerance_mm + cfg.envelope.max_speed_mm_s * (COMMIT_PERIOD_S + 0.1)
    return ResumePlan(run, record, cfg, winches, t_c, last, float(tol))


def resume_on(journal, plan: ResumePlan, bus, found: Sequence[Reconciled], *,
              log_path=None, hold: bool = True, progress=None):
    """Continue ``plan`` on ``bus`` (connected) from the reconciled positions ``found``:
    a new journal run (``kind`` resume) that continues it; ``(writer, RunLog)``."""
    from .fold_runner import FoldRunner
    from .registers import Reg
    from .run_session import fold_journaled, rig_doc

    cfg, run, sched = plan.cfg, plan.run, plan.record.schedule
    ids = [w.servo_id for w in plan.winches]
    runner = FoldRunner(bus, plan.winches, cfg.envelope, control_hz=cfg.control_hz,
                        num_retry=cfg.num_retry, max_comm_failures=cfg.max_comm_failures,
                        tracking_tolerance_mm=cfg.tracking_tolerance_mm,
                        tracking_grace_s=cfg.tracking_grace_s, watchdog_s=cfg.watchdog_s)
    names = run["loop_names"] or [f"L{q + 1}" for q in range(len(sched.winch))]
    final = {k: v for k, v in (run["rig_config"] or {}).items() if k == "final_reel_mm"}
    writer = journal.start_run(kind="resume", parent_id=run["id"], port=cfg.port,
                               servo_ids=ids, plan_dir=run["plan_dir"], baud=cfg.baud,
                               winches=plan.winches, loop_names=names,
                               rig_config={**rig_doc(cfg), **final},
                               speed_scale=float(run["speed_scale"] or 1.0),
                               control_hz=cfg.control_hz)
    for f in found:
        if f.turns_lost:
            writer.event("turn recovered", f.message())

    def start_fn() -> StartPoint:
        return StartPoint(plan.schedule_s, bus.sync_read(Reg.PRESENT_POSITION, ids,
                                                         num_retry=cfg.num_retry))

    from .run_command import plan_tensions

    result = fold_journaled(runner, bus, writer, sched, speed_scale=float(run["speed_scale"] or 1.0),
                            names=names, log_path=log_path, hold=hold,
                            homes={f.servo_id: f.home_ticks for f in found},
                            start_fn=start_fn, progress=progress,
                            tension_n=plan_tensions(plan.record, plan.winches))
    return writer, result
