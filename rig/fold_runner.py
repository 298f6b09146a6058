"""Run a plan's schedule on the winches, watching for faults, and always stop safely.

:class:`FoldRunner` drives one winch per schedule winch index:

1. :meth:`FoldRunner.prepare` configures every servo (:func:`~rig.servo_setup.prepare_servo`:
   mode, current and speed limits from the envelope, the monitor block) and refuses one
   that is not fit;
2. :meth:`FoldRunner.home` takes the present positions as home (the rigged state: the
   schedule's time 0), goal := present, torque on;
3. :meth:`FoldRunner.run` checks the whole schedule against the envelope, sets the servos'
   Bus Watchdog, then runs the control loop at ``control_hz``. Each cycle: interpolate the
   command, check it against the envelope, ONE Sync Write of goal positions and ONE Sync
   Read of the monitor block (:meth:`FoldRunner.exchange`), the pure per-cycle check
   (:class:`~rig.cycle_check.CycleCheck`: hardware error, watchdog, reboot, torque off,
   tracking error, lost servo), and one row of the run record
   (:class:`~rig.run_log.RunRecorder`).

This module owns the run's sequence and its clocks; every way out of :meth:`run` (the end,
a fault, an exception, KeyboardInterrupt, an envelope refusal) goes through
:meth:`FoldRunner.safe_stop` (:func:`~rig.servo_setup.safe_stop_servos`: goal := present,
then torque off for each servo it can reach, logging those it cannot).
"""
from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from .cycle_check import Command, CycleCheck, CycleRead
from .envelope import SafetyEnvelope
from .errors import CommError, HardwareAlert, RigError, RigInputError, RunStopped
from .monitor import Monitor, read_monitors
from .motors_bus import MotorsBus
from .registers import Model, Reg, has_register
from .run_log import RunLog, RunRecorder
from .servo_setup import (
    check_watchdog_s,
    home_servos,
    prepare_servo,
    safe_stop_servos,
    set_watchdog,
)
from .winch import Winch

log = logging.getLogger(__name__)

__all__ = ["FoldRunner", "RunClock"]


class RunClock:
    """A run's two clocks: the wall's (s since the start) and the schedule's.

    The schedule's clock runs at the wall's rate times the pace's (clipped to [0, 1]); it
    stops at ``duration_s``.

    Parameters
    ----------
    duration_s : float
        The schedule's duration (s, at the run's speed scale).
    period_s : float
        The control period (s).
    clock : callable
        Monotonic seconds.
    pace : callable, optional
        ``pace(schedule_s, duration_s) -> rate`` (see :meth:`FoldRunner.run`).
    """

    def __init__(self, duration_s: float, period_s: float, clock: Callable[[], float],
                 pace: Callable[[float, float], float] | None = None) -> None:
        self.duration_s = float(duration_s)
        self.period_s = float(period_s)
        self._clock = clock
        self._pace = pace
        self._t0 = clock()
        self.cycle = 0
        self.elapsed_s = 0.0   # wall time of this cycle
        self.dt_s = 0.0        # since the previous cycle
        self.schedule_s = 0.0  # the schedule's clock
        self.ended_s: float | None = None  # wall time the schedule reached its end

    @property
    def command_s(self) -> float:
        """Where on the schedule this cycle commands (s)."""
        return min(self.schedule_s, self.duration_s)

    def tick(self) -> None:
        """Wait for the next cycle's time, then advance both clocks."""
        wait = self._t0 + self.cycle * self.period_s - self._clock()
        if wait > 0:
            time.sleep(wait)
        self.cycle += 1
        now = self._clock() - self._t0
        rate = 1.0 if self._pace is None else \
            float(np.clip(self._pace(self.command_s, self.duration_s), 0.0, 1.0))
        self.dt_s = now - self.elapsed_s
        self.schedule_s += rate * self.dt_s
        self.elapsed_s = now
        if self.schedule_s >= self.duration_s and self.ended_s is None:
            self.ended_s = now


class FoldRunner:
    """Drive winches along a schedule within a safety envelope.

    Parameters
    ----------
    bus : MotorsBus
        Connected bus with the winches' servos.
    winches : sequence of Winch
        One per winch index of the schedules to run.
    envelope : SafetyEnvelope
    control_hz : float
        Control loop rate (Hz).
    num_retry : int
        Retries of each read in a cycle (and of every transaction while preparing and
        stopping).
    max_comm_failures : int
        Consecutive failed cycles tolerated; one more stops the run.
    tracking_tolerance_mm : float
        |commanded - present| thread (mm), against the previous cycle's command (the one
        the servo has had a cycle to reach), beyond which ...
    tracking_grace_s : float
        ... for longer than this (s) the run stops (a snag or a stall).
    watchdog_s : float
        Bus Watchdog (98) set on every servo for the run (s, 0.02 .. 2.54; 0: off): a
        servo that hears no instruction for that long (the host crashed, the cable came
        off) stops where it is. Cleared by :meth:`safe_stop`.
    settle_s : float
        After the last row, how long (s) the winches may take to reach the final command.
    clock : callable
        Monotonic seconds (for tests).
    """

    def __init__(self, bus: MotorsBus, winches: Sequence[Winch], envelope: SafetyEnvelope, *,
                 control_hz: float = 20.0, num_retry: int = 2, max_comm_failures: int = 5,
                 tracking_tolerance_mm: float = 3.0, tracking_grace_s: float = 0.5,
                 watchdog_s: float = 1.0, settle_s: float = 2.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not winches:
            raise RigInputError("no winches")
        if not (math.isfinite(control_hz) and 0 < control_hz <= 1000):
            raise RigInputError(f"control rate must be in (0, 1000] Hz, got {control_hz!r}")
        ids = [w.servo_id for w in winches]
        if len(set(ids)) != len(ids):
            raise RigInputError(f"servo IDs repeat among the winches: {ids}")
        self.bus = bus
        self.winches = list(winches)
        self.envelope = envelope
        self.control_hz = float(control_hz)
        self.num_retry = int(num_retry)
        self.max_comm_failures = int(max_comm_failures)
        self.tracking_tolerance_mm = float(tracking_tolerance_mm)
        self.tracking_grace_s = float(tracking_grace_s)
        self.settle_s = float(settle_s)
        self.watchdog_s = check_watchdog_s(watchdog_s)
        self.clock = clock
        self.models: dict[int, int] = {}
        self.prepared = False
        self.homed = False
        self.last_log: RunLog | None = None

    @property
    def servo_ids(self) -> list[int]:
        return [w.servo_id for w in self.winches]

    # ------------------------------------------------------------------ before and after

    def prepare(self) -> None:
        """Configure every servo for a run (torque off first); refuse one that is not fit.

        Raises
        ------
        RunStopped
            A servo with a hardware error, or input voltage / temperature out of bounds.
        RigError
            A servo that does not answer or refuses a setting (the servos are made safe).
        """
        try:
            for w in self.winches:
                self.models[w.servo_id] = prepare_servo(self.bus, w, self.envelope,
                                                        num_retry=self.num_retry)
        except BaseException:
            self.safe_stop()
            raise
        self.prepared = True
        self.homed = False

    def home(self) -> dict[int, int]:
        """Take the present positions as home (the rigged state), goal := present, torque on.

        Returns
        -------
        dict
            Servo ID -> home position (ticks).
        """
        if not self.prepared:
            raise RigInputError("prepare() the servos before homing")
        try:
            homes = home_servos(self.bus, self.winches, num_retry=self.num_retry)
        except BaseException:
            self.safe_stop()
            raise
        self.homed = True
        log.info("homed: %s", homes)
        return homes

    def safe_stop(self) -> list[int]:
        """Goal := present, then torque off, for every servo (best effort, one by one).

        Returns
        -------
        list of int
            Servos that could not be reached (logged as errors): their torque may be on.
        """
        try:
            return safe_stop_servos(self.bus, self.servo_ids, num_retry=self.num_retry)
        finally:
            self.homed = False

    # ------------------------------------------------------------------ one cycle

    def exchange(self, goals: dict[int, int]) -> dict[int, Monitor]:
        """One control cycle's bus traffic: ONE Sync Write of goal positions (ticks) and ONE
        Sync Read of the monitor block.

        Returns
        -------
        dict
            Servo ID -> :class:`~rig.monitor.Monitor`.

        Raises
        ------
        CommError
            With ``partial`` holding the monitor values of the servos that answered.
        HardwareAlert
            With ``values`` holding every servo's monitor values.
        """
        self.bus.sync_write(Reg.GOAL_POSITION, goals)
        return read_monitors(self.bus, self.servo_ids, num_retry=self.num_retry)

    def cycle_check(self) -> CycleCheck:
        """The per-cycle fault check with this runner's settings (the winches homed)."""
        reports = [has_register(self.models.get(s, Model.XM430_W350), Reg.CURRENT_LIMIT)
                   for s in self.servo_ids]
        return CycleCheck(self.winches, reports, self.tracking_tolerance_mm,
                          self.tracking_grace_s, self.max_comm_failures, self.watchdog_s)

    def _read_cycle(self, goals: dict[int, int]) -> CycleRead:
        """:meth:`exchange`, with a failed read or an alert as data for the check."""
        try:
            return CycleRead(self.exchange(goals))
        except HardwareAlert as exc:
            return CycleRead(exc.values, alerted=tuple(exc.ids))
        except CommError as exc:
            return CycleRead(exc.partial, comm_error=exc)

    # ------------------------------------------------------------------ running

    def run(self, schedule, *, progress: Callable[[float, float], None] | None = None,
            speed_scale: float = 1.0, loop_names: Sequence[str] | None = None,
            pace: Callable[[float, float], float] | None = None) -> RunLog:
        """Run ``schedule`` from the homed state; always ends with :meth:`safe_stop`.

        Parameters
        ----------
        schedule : planner Schedule
            ``time_s`` (k,) s, ``lengths`` (k, q) mm, ``winch`` (q,).
        progress : callable, optional
            ``progress(elapsed_s, duration_s)`` once per cycle (the schedule's clock, s).
        speed_scale : float
            Time scale (2 runs twice as fast; the envelope is checked at that speed).
        loop_names : sequence of str, optional
            The schedule's loop names, for messages.
        pace : callable, optional
            ``pace(schedule_s, duration_s) -> rate`` once per cycle: how fast the schedule's
            clock runs this cycle, clipped to [0, 1] (0 holds the winches where they are, 1
            is the planned speed: a pace can slow a run down, never speed it past the plan,
            so the envelope holds). It may raise :class:`RunStopped` to end the run (the
            safe stop follows). Closed-loop tracking (:mod:`calibration.closed_loop`) paces
            a run by where a camera sees the sheet.

        Returns
        -------
        RunLog
            ``completed`` True, servos torque-off.

        Raises
        ------
        EnvelopeError
            The schedule leaves the envelope (nothing moved; torque is off).
        RunStopped
            A fault stopped the run (``run_log`` attached; torque is off).
        KeyboardInterrupt
            After the safe stop (:attr:`last_log` holds the log).
        """
        if not self.homed:
            raise RigInputError("home() the winches before a run")
        record = RunRecorder(self.servo_ids)
        try:
            reel = self.envelope.check(schedule, self.winches, loop_names=loop_names,
                                       speed_scale=speed_scale)
        except BaseException as exc:
            self._finish(record, f"refused: {exc}")
            raise
        times = (np.asarray(schedule.time_s, dtype=float) - schedule.time_s[0]) / speed_scale
        try:
            if self.watchdog_s > 0:
                set_watchdog(self.bus, self.servo_ids, self.watchdog_s, num_retry=self.num_retry)
            self._loop(times, reel, record, progress, pace)
        except KeyboardInterrupt:
            log.warning("interrupted: stopping the winches")
            self._finish(record, "interrupted by the operator")
            raise
        except RunStopped as exc:
            log.error("run stopped: %s", exc.reason)
            exc.run_log = self._finish(record, exc.reason)
            raise
        except BaseException as exc:
            log.error("run failed: %s", exc)
            run_log = self._finish(record, f"error: {exc}")
            if isinstance(exc, RigError):  # also an EnvelopeError of a live command
                raise RunStopped(str(exc), getattr(exc, "ids", []), run_log) from exc
            raise
        run_log = self._finish(record, "completed", completed=True)
        if run_log.unreachable:
            raise RunStopped(f"completed, but servos {run_log.unreachable} could not be "
                             "stopped", run_log.unreachable, run_log)
        return run_log

    def _finish(self, record: RunRecorder, reason: str, completed: bool = False) -> RunLog:
        """Safe stop, then the run's log (also kept as :attr:`last_log`)."""
        unreachable = self.safe_stop()
        self.last_log = record.finish(reason, completed, unreachable)
        return self.last_log

    def _loop(self, times: np.ndarray, reel: np.ndarray, record: RunRecorder,
              progress: Callable[[float, float], None] | None,
              pace: Callable[[float, float], float] | None) -> None:
        """Cycles until the winches settle at the end. Each: the command (checked against
        the envelope) -> one exchange (goals out, monitor block in) -> the check of what was
        read -> one row of the record. ``times`` (k,) s from 0, ``reel`` (k, w) mm per
        winch."""
        clock = RunClock(float(times[-1]), 1.0 / self.control_hz, self.clock, pace)
        checker = self.cycle_check()
        watch = checker.start()
        while True:
            clock.tick()
            cmd, goals = self._command(times, reel, clock, watch.command_mm)
            try:
                read = self._read_cycle(goals)
            except BaseException:
                record.add(clock.elapsed_s, clock.command_s, cmd)  # sent, nothing read
                raise
            verdict = checker.check(read, watch, Command(cmd, clock.elapsed_s))
            record.add(clock.elapsed_s, clock.command_s, cmd, verdict.present_mm,
                       verdict.current_ma)
            if read.comm_error is not None:
                log.warning("cycle %d: %s (%d consecutive)", clock.cycle, read.comm_error,
                            verdict.watch.comm_failures)
            if not verdict.ok:
                raise verdict.error()
            watch = verdict.watch
            if progress is not None:
                progress(clock.command_s, clock.duration_s)
            if self._settled(clock, cmd, verdict.present_mm):
                return

    def _command(self, times: np.ndarray, reel: np.ndarray, clock: RunClock,
                 previous_mm: np.ndarray) -> tuple[np.ndarray, dict[int, int]]:
        """This cycle's command: (w,) mm per winch, checked against the envelope (its step
        from ``previous_mm`` too), and the goal positions (ticks) per servo."""
        t = clock.command_s
        cmd = np.array([np.interp(t, times, reel[:, j]) for j in range(len(self.winches))])
        goals = {}
        for j, x in enumerate(self.winches):
            self.envelope.check_command(x, float(cmd[j]), clock.elapsed_s,
                                        previous_mm=float(previous_mm[j]), dt_s=clock.dt_s)
            goals[x.servo_id] = x.ticks_for(float(cmd[j]))
        return cmd, goals

    def _settled(self, clock: RunClock, cmd: np.ndarray, present_mm: np.ndarray) -> bool:
        """After the schedule's end: every winch within 2 ticks (at least 0.1 mm) of the final
        command, or ``settle_s`` gone by (logged)."""
        if clock.ended_s is None:
            return False
        tol = np.array([max(0.1, 2.0 / x.ticks_per_mm) for x in self.winches])
        err = np.abs(cmd - present_mm)
        if (err <= tol).all():  # an unread winch (NaN) is not settled
            return True
        if clock.elapsed_s >= clock.ended_s + self.settle_s:
            log.warning("winches did not settle within %.1f s of the end: final error %s mm",
                        self.settle_s, np.round(err, 3).tolist())
            return True
        return False
