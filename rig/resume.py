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

The command ``stringfold rig resume RUN`` is in :mod:`rig.run_session`.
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

__all__ = ["RAMP_FRACTION", "Reconciled", "StartPoint", "continue_rows", "interp_rows",
           "reconcile", "resume_rows"]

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
              present_ticks: Mapping[int, int], tolerance_mm: float) -> list[Reconciled]:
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
                                "'rig run ... --abandon RUN')")
        now = int(present_ticks[sid])
        turns = int(round((last - now) / TICKS_PER_REV))
        if turns and not 0 <= now < TICKS_PER_REV:  # a reboot leaves it within one turn
            turns = 0
        home = int(w.home_ticks) - turns * TICKS_PER_REV
        moved = replace(w, home_ticks=home)
        present_mm = moved.reel_for(now)
        off = present_mm - moved.reel_for(last - turns * TICKS_PER_REV)
        if abs(off) > tolerance_mm:
            raise ResumeRefused(
                f"servo {sid}: {abs(off):.2f} mm off the journal's last confirmed reel "
                f"(tolerance {tolerance_mm:g} mm{', after ' + str(turns) + ' lost turn(s)' if turns else ''}"
                "): the thread may have been moved or slipped; not resuming. Unrig the "
                "sheet, then 'stringfold rig run ... --abandon RUN'")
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
