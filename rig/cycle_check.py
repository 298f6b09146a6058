"""The per-cycle check of a run: does this cycle's monitor read let the run go on?

Pure: no bus, no clock, no logging. :meth:`CycleCheck.check` takes what one cycle read
(:class:`CycleRead`), what the check remembers of the cycles before (:class:`Watch`) and
the command just sent (:class:`Command`), and returns a :class:`Verdict`: continue (with
the cycle's measurements in mm and mA and the :class:`Watch` for the next cycle), or the
:class:`Fault` that stops the run and the servos it concerns. In the order they are
looked for:

==========================  ==========================================================
:attr:`Fault.HARDWARE_ERROR`  the Alert bit in a servo's status, or Hardware Error
                              Status bits in its monitor block (it cut its torque)
:attr:`Fault.WATCHDOG`        its Bus Watchdog expired (the host or the bus stalled)
:attr:`Fault.REBOOT`          Present Position jumped by half a turn or more in one
                              cycle (a reboot: the multi-turn count is lost)
:attr:`Fault.TORQUE_OFF`      torque found off (a reboot within a turn, or lost power)
:attr:`Fault.TRACKING_ERROR`  more than ``tracking_tolerance_mm`` off the previous
                              cycle's command for longer than ``tracking_grace_s`` (a
                              snag, a stall at the current limit, a jammed spool)
:attr:`Fault.BROKEN_THREAD`   a thread seen under tension whose tension fell at once to
                              the no-load level and stayed there ``thread_grace_s``
                              while the schedule says it pulls (the plan's tension,
                              else: its winch reels in)
:attr:`Fault.SLACK_THREAD`    a thread seen under tension that reeled ``slack_after_mm``
                              in at the no-load level where the plan's tension says it
                              pulls (judged only with the plan's tension)
:attr:`Fault.LOST_SERVO`      no reply in more than ``max_comm_failures`` consecutive
                              cycles (the servos that did answer are still checked)
==========================  ==========================================================

The first four are looked for servo by servo in winch order; the first fault found ends
the check (its measurements are NaN from that servo on, as nothing after it was taken).

Thread tension is read from Present Current (:meth:`~rig.winch.Winch.tension_n_for`:
``kt (I - i0) / r``, calibrated or the XM430's figures); "the no-load level" is at most
``no_load_tension_n`` and "under tension" at least ``loaded_tension_n`` (and at least 2.5
current units' tension: 1.2 N on a 10 mm spool) for ``loaded_s`` in a row. A thread is
judged only once it was seen under tension in the run (or, with ``taut_at_start``, after
the slack take-up), so a sheet that pulls about the
current resolution (one unit, 2.69 mA, is 0.48 N on a 10 mm spool) never stops a run; a
servo without current sensing (XL430) is not judged.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from functools import cached_property

import numpy as np

from .errors import CommError, RunStopped
from .monitor import Monitor
from .registers import CURRENT_UNIT_MA, TICKS_PER_REV, hardware_error_names
from .winch import Winch

__all__ = ["Command", "CycleCheck", "CycleRead", "Fault", "ThreadWatch", "Verdict", "Watch"]


class Fault(Enum):
    """What stops a run (the value is how an operator would say it)."""

    HARDWARE_ERROR = "hardware error"
    WATCHDOG = "bus watchdog expired"
    REBOOT = "rebooted"
    TORQUE_OFF = "torque off"
    TRACKING_ERROR = "tracking error"
    BROKEN_THREAD = "broken thread"
    SLACK_THREAD = "slack thread"
    LOST_SERVO = "lost servo"


@dataclass(frozen=True)
class CycleRead:
    """What one cycle's Sync Read of the monitor block brought back.

    Attributes
    ----------
    monitors : mapping
        Servo ID -> :class:`~rig.monitor.Monitor` of the servos that answered.
    alerted : tuple of int
        Servos whose status carried the Alert bit (a hardware error).
    comm_error : CommError or None
        The read failed for some servos (``comm_error.ids``) after every try.
    """

    monitors: Mapping[int, Monitor]
    alerted: tuple[int, ...] = ()
    comm_error: CommError | None = None


@dataclass(frozen=True, eq=False)
class Command:
    """The command just sent: ``reel_mm`` (w,) mm reeled in from home per winch, at
    ``time_s`` (s since the run started); ``planned_tension_n`` (w,) the plan's tension per
    winch now (N, :func:`~rig.winch.winch_tensions` interpolated), if the plan has one:
    then a winch "should be pulling" where it is at least ``loaded_tension_n``, else where
    it reels in."""

    reel_mm: np.ndarray
    time_s: float
    planned_tension_n: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class ThreadWatch:
    """What the thread checks remember between cycles, (w,) per winch.

    Attributes
    ----------
    loaded_since : tuple of (float or None)
        Since when (s) the thread has read under tension (None: it does not now).
    loaded_at : tuple of (float or None)
        When (s) it was last seen under tension for ``loaded_s`` (None: not yet).
    low_since : tuple of (float or None)
        Since when (s) it has been at the no-load level (None: it is not).
    abrupt : tuple of bool
        Whether that spell began right after the thread was under tension (a break).
    slack_mm : tuple of float
        Thread reeled in (commanded, mm) during that spell.
    loaded_n : tuple of float
        The tension (N) when last seen under tension (NaN: not yet).
    """

    loaded_since: tuple[float | None, ...]
    loaded_at: tuple[float | None, ...]
    low_since: tuple[float | None, ...]
    abrupt: tuple[bool, ...]
    slack_mm: tuple[float, ...]
    loaded_n: tuple[float, ...]

    @classmethod
    def fresh(cls, w: int, taut: bool = False) -> ThreadWatch:
        """Nothing seen yet (``taut``: as if under tension long before)."""
        return cls((None,) * w, (-np.inf if taut else None,) * w, (None,) * w, (False,) * w,
                   (0.0,) * w, (np.nan,) * w)


@dataclass(frozen=True, eq=False)
class Watch:
    """What the check remembers between cycles.

    Attributes
    ----------
    positions : mapping
        Servo ID -> the last Present Position accepted (ticks).
    command_mm : (w,) float
        The previous cycle's command (mm): the one the servos have had a cycle to reach.
    over_since : tuple of (float or None)
        (w,) since when (s) each winch has been off its command beyond the tolerance.
    comm_failures : int
        Consecutive cycles with a failed read.
    threads : ThreadWatch or None
        The thread checks' memory (None: nothing seen yet).
    """

    positions: Mapping[int, int]
    command_mm: np.ndarray
    over_since: tuple[float | None, ...]
    comm_failures: int = 0
    threads: ThreadWatch | None = None


@dataclass(frozen=True, eq=False)
class Verdict:
    """The check's answer for one cycle.

    Attributes
    ----------
    fault : Fault or None
        None: the run goes on.
    servo_ids : tuple of int
        The servos the fault concerns (empty when there is none).
    message : str
        What an operator reads: the servo(s), what happened, what to do.
    present_mm : (w,) float
        Thread reeled in as measured (mm; NaN where not read or not taken).
    current_ma : (w,) float
        Present current (mA; NaN where not read, or on a servo without current sensing).
    watch : Watch
        What to pass as ``previous`` to the next cycle's check.
    cause : BaseException or None
        The error behind the fault (the last failed read of a lost servo).
    tension_n : (w,) float or None
        Thread tension read from current (N; NaN where not read or without current
        sensing).
    """

    fault: Fault | None
    servo_ids: tuple[int, ...]
    message: str
    present_mm: np.ndarray
    current_ma: np.ndarray
    watch: Watch
    cause: BaseException | None = None
    tension_n: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.fault is None

    def error(self) -> RunStopped:
        """The :class:`~rig.errors.RunStopped` to raise for the fault."""
        exc = RunStopped(self.message, self.servo_ids)
        exc.__cause__ = self.cause
        return exc


@dataclass(frozen=True)
class CycleCheck:
    """The fault checks of a run with ``winches`` (homed: their ``home_ticks`` are set).

    Parameters
    ----------
    winches : sequence of Winch
        (w,) in the order of the commands' columns.
    reports_current : sequence of bool
        (w,) whether the servo reports Present Current (XM430; XL430 reports load).
    tracking_tolerance_mm : float
        |previous command - present| (mm) beyond which ...
    tracking_grace_s : float
        ... for longer than this (s) the run stops.
    max_comm_failures : int
        Consecutive failed reads tolerated; one more stops the run.
    watchdog_s : float
        The servos' Bus Watchdog (s), for the message.
    no_load_tension_n : float
        A thread at or below this tension (N) pulls nothing.
    loaded_tension_n : float
        A thread at or above this tension (N, and 2.5 current units' worth) ...
    loaded_s : float
        ... for this long (s) in a row is under tension: its thread is judged from then on.
    thread_grace_s : float
        How long (s) a thread that lost its tension at once may stay at the no-load level
        while its winch reels in before the run stops (a broken thread).
    slack_after_mm : float
        Thread (mm) a winch may reel in at the no-load level where the plan's tension says
        it pulls before the run stops (a slack thread).
    break_window_s : float
        A no-load reading within this time (s) of one under tension is a break.
    taut_at_start : bool
        The threads were taken up taut before time 0 (:func:`~rig.slack.take_up_slack`):
        each counts as seen under tension (not at once before a break), so a thread the
        plan's tension says pulls is judged for slack from the first cycle.
    thread_names : sequence of str, optional
        (w,) names of the winches' threads for messages (default ``L{loop_index + 1}``).
    """

    winches: Sequence[Winch]
    reports_current: Sequence[bool]
    tracking_tolerance_mm: float = 3.0
    tracking_grace_s: float = 0.5
    max_comm_failures: int = 5
    watchdog_s: float = 1.0
    no_load_tension_n: float = 0.2
    loaded_tension_n: float = 1.0
    loaded_s: float = 0.1
    thread_grace_s: float = 0.25
    slack_after_mm: float = 3.0
    break_window_s: float = 0.1
    taut_at_start: bool = False
    thread_names: Sequence[str] | None = None

    def start(self) -> Watch:
        """The :class:`Watch` of a run's first cycle: at home, nothing commanded yet."""
        w = len(self.winches)
        return Watch({x.servo_id: x.home_ticks for x in self.winches}, np.zeros(w),
                     (None,) * w, threads=ThreadWatch.fresh(w, self.taut_at_start))

    def check(self, monitor: CycleRead, previous: Watch, command: Command) -> Verdict:
        """Judge one cycle.

        Parameters
        ----------
        monitor : CycleRead
            This cycle's read of the monitor block.
        previous : Watch
            From the previous cycle's verdict (or :meth:`start`).
        command : Command
            The command sent this cycle.

        Returns
        -------
        Verdict
        """
        w = len(self.winches)
        present, current, tension = [np.nan] * w, [np.nan] * w, [np.nan] * w  # (w,) each
        failures = previous.comm_failures + 1 if monitor.comm_error is not None else 0
        watch = Watch(dict(previous.positions), np.asarray(command.reel_mm, dtype=float),
                      previous.over_since, failures)

        def stop(fault: Fault | None, ids, message: str, cause=None) -> Verdict:
            return Verdict(fault, tuple(ids), message, np.array(present), np.array(current),
                           watch, cause, np.array(tension))

        if monitor.alerted:
            return stop(Fault.HARDWARE_ERROR, sorted(monitor.alerted),
                        _hardware_message(sorted(monitor.alerted), monitor.monitors))
        for j, x in enumerate(self.winches):
            m = monitor.monitors.get(x.servo_id)
            if m is None:
                continue
            found = self._servo_fault(x.servo_id, m, previous.positions[x.servo_id])
            if found is not None:
                return stop(found[0], [x.servo_id], found[1])
            watch.positions[x.servo_id] = m.position
            present[j] = reel = x.reel_for(m.position)
            if self.reports_current[j]:
                current[j] = ma = float(m.current * CURRENT_UNIT_MA)
                tension[j] = x.tension_n_for(ma, reel)
        over_since, late = self._track(previous, present, command.time_s)
        threads, thread_fault = self._threads(previous, tension, command)
        watch = Watch(watch.positions, watch.command_mm, over_since, failures, threads)
        if late is not None:
            x = self.winches[late]
            err = abs(previous.command_mm[late] - present[late])
            return stop(Fault.TRACKING_ERROR, [x.servo_id],
                        f"servo {x.servo_id} (winch {x.loop_index + 1}): {err:.2f} mm off its "
                        f"command for {command.time_s - previous.over_since[late]:.2f} s "
                        f"(tolerance {self.tracking_tolerance_mm:g} mm): a snag, a stall at the "
                        "current limit or a jammed spool")
        if thread_fault is not None:
            fault, j, message = thread_fault
            return stop(fault, [self.winches[j].servo_id], message)
        if failures > self.max_comm_failures:
            exc = monitor.comm_error
            return stop(Fault.LOST_SERVO, exc.ids,
                        f"servo(s) {', '.join(map(str, exc.ids))} did not answer in {failures} "
                        f"consecutive cycles ({exc}): check the cable and power", exc)
        return stop(None, (), "")

    def _threads(self, previous: Watch, tension_n: np.ndarray, command: Command
                 ) -> tuple[ThreadWatch, tuple[Fault, int, str] | None]:
        """The thread checks: what to remember, and the first (fault, winch, message)."""
        time_s = command.time_s
        w = len(self.winches)
        tw = previous.threads if previous.threads is not None else ThreadWatch.fresh(w)
        since, loaded_at, low_since = list(tw.loaded_since), list(tw.loaded_at), list(tw.low_since)
        abrupt, slack, loaded_n = list(tw.abrupt), list(tw.slack_mm), list(tw.loaded_n)
        step = (np.asarray(command.reel_mm, dtype=float) - previous.command_mm).tolist()  # mm
        planned = command.planned_tension_n
        found = None
        for j, (x, armed) in enumerate(zip(self.winches, self._armed_n)):
            t = float(tension_n[j])
            if t != t:
                continue  # NaN: not read, or no current sensing: nothing learnt
            if t >= armed:
                since[j] = time_s if since[j] is None else since[j]
                if time_s - since[j] >= self.loaded_s - 1e-9:
                    loaded_at[j], loaded_n[j] = time_s, float(t)
            else:
                since[j] = None
            if t > self.no_load_tension_n:
                low_since[j], abrupt[j], slack[j] = None, False, 0.0
                continue
            if loaded_at[j] is None:
                continue  # never under tension in this run: not judged
            if low_since[j] is None:
                low_since[j] = time_s
                abrupt[j] = bool(step[j] >= -1e-9 and time_s - loaded_at[j] <= self.break_window_s)
            if step[j] > 0:
                slack[j] += float(step[j])
            pulls = step[j] > 1e-9 if planned is None else planned[j] >= armed
            if found is not None or not pulls:
                continue
            if abrupt[j] and time_s - low_since[j] >= self.thread_grace_s:
                found = (Fault.BROKEN_THREAD, j, self._thread_message(j, t, loaded_n[j], (
                    f"fell at once to the no-load level {time_s - low_since[j]:.2f} s ago and "
                    "stays there while the schedule pulls: a broken thread (or one come off "
                    "the sheet); re-rig it")))
            elif planned is not None and slack[j] >= self.slack_after_mm:
                found = (Fault.SLACK_THREAD, j, self._thread_message(j, t, loaded_n[j], (
                    f"stayed at the no-load level while the winch reeled {slack[j]:.1f} mm in "
                    f"where the plan pulls {planned[j]:.2f} N (slack_after_mm "
                    f"{self.slack_after_mm:g}): a slack thread (slipped, or the sheet moved "
                    "towards the winch); check the rigging")))
        return ThreadWatch(tuple(since), tuple(loaded_at), tuple(low_since), tuple(abrupt),
                           tuple(slack), tuple(loaded_n)), found

    @cached_property
    def _armed_n(self) -> tuple[float, ...]:
        """(w,) the tension (N) from which each thread reads as under tension."""
        return tuple(max(self.loaded_tension_n, 2.5 * x.kt_nm_per_a * CURRENT_UNIT_MA /
                         x.radius_mm_at(0.0)) for x in self.winches)

    def _thread_message(self, j: int, tension_n: float, loaded_n: float, what: str) -> str:
        x = self.winches[j]
        name = self.thread_names[j] if self.thread_names is not None else f"L{x.loop_index + 1}"
        was = f"{loaded_n:.2f} N" if np.isfinite(loaded_n) else "taut (taken up)"
        return (f"thread {name} (servo {x.servo_id}, winch {x.loop_index + 1}): its tension "
                f"({was} before, {max(tension_n, 0.0):.2f} N now, no-load level "
                f"{self.no_load_tension_n:g} N) {what}")

    def _servo_fault(self, sid: int, m: Monitor, last_position: int) -> tuple[Fault, str] | None:
        """The fault one servo's monitor block shows, with its message, or None."""
        if m.hardware_error:
            return Fault.HARDWARE_ERROR, _hardware_message([sid], {sid: m})
        if m.watchdog < 0:
            return Fault.WATCHDOG, (
                f"servo {sid}: its bus watchdog expired (no instruction for "
                f"{self.watchdog_s:g} s: the host or the bus stalled); it stopped and refuses "
                "goals")
        jump = m.position - last_position
        if abs(jump) >= TICKS_PER_REV // 2:
            return Fault.REBOOT, (
                f"servo {sid}: present position jumped by {jump} ticks "
                f"({jump / TICKS_PER_REV:+.2f} turns) in one cycle: it rebooted and lost its "
                "multi-turn count; re-home the winches (re-rig the threads) before running again")
        if not m.torque:
            return Fault.TORQUE_OFF, (
                f"servo {sid}: torque found off during the run (rebooted or lost power?): its "
                "multi-turn count may be lost; re-home the winches (re-rig the threads) before "
                "running again")
        return None

    def _track(self, previous: Watch, present_mm: np.ndarray, time_s: float
               ) -> tuple[tuple[float | None, ...], int | None]:
        """Each winch's time off its command, and the first winch past its grace (or None).

        Against the previous command: the one the servo has had a cycle to reach. A winch
        not read this cycle keeps its time.
        """
        err = np.abs(previous.command_mm - np.asarray(present_mm, dtype=float)).tolist()
        over = list(previous.over_since)
        for j, e in enumerate(err):
            if e != e:  # NaN: not read this cycle
                continue
            if e <= self.tracking_tolerance_mm:
                over[j] = None
            elif over[j] is None:
                over[j] = time_s
            elif time_s - over[j] > self.tracking_grace_s:
                return tuple(over), j
        return tuple(over), None


def _hardware_message(ids: Sequence[int], monitors: Mapping[int, Monitor]) -> str:
    parts = []
    for sid in ids:
        m = monitors.get(sid)
        if m is None:
            parts.append(f"servo {sid}: hardware error alert (status not read)")
            continue
        hw = m.hardware_error
        parts.append(f"servo {sid}: hardware error "
                     f"{', '.join(hardware_error_names(hw)) or 'alert'} (0x{hw:02x})")
    return ("; ".join(parts) + ": torque cut; find the cause, then reboot the servo and "
            "re-home the winches")
