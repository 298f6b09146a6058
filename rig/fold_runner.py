"""Run a plan's schedule on the winches, watching for faults, and always stop safely.

:class:`FoldRunner` drives one winch per schedule winch index:

1. :meth:`FoldRunner.prepare` configures every servo (:func:`~rig.servo_setup.prepare_servo`:
   mode, current and speed limits from the envelope, the monitor block) and refuses one
   that is not fit; then the link (:func:`~rig.link_budget.set_up_link`): Return Delay
   Time 0, Fast Sync Read if every servo's firmware has it (else plain Sync Read for the
   whole bus), the cycle's wire time and a warning when ``control_hz`` exceeds it;
2. :meth:`FoldRunner.home` takes the present positions as home (the rigged state: the
   schedule's time 0), goal := present, torque on;
3. :meth:`FoldRunner.run` checks the whole schedule against the envelope, sets the Bus
   Watchdog, then runs the control loop at ``control_hz`` (100 Hz) on absolute deadlines
   (:class:`~rig.time_source.RunClock`; overruns counted, missed slots skipped). Each
   cycle: the command (checked against the envelope), ONE Sync Write of goals and ONE
   (Fast) Sync Read of the monitor block (:meth:`FoldRunner.exchange`), the per-cycle
   check (:class:`~rig.cycle_check.CycleCheck`), one row of the run record.

Its clocks (:class:`~rig.time_source.RunClock`) read the bus's time source (the wall
clock on a rig, a virtual clock on the lockstep emulated bus). Every cycle also goes to the
run's sinks (the journal, the live CSV: :class:`~rig.run_log.RunSink`). Every way out of
:meth:`run` but a completed run told to hold (the end, a fault, a lost port, an exception,
KeyboardInterrupt, an envelope refusal) goes through :meth:`FoldRunner.safe_stop`
(:func:`~rig.servo_setup.safe_stop_servos`: goal := present, then torque off).
"""
from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence

import numpy as np

from .cycle_check import Command, CycleCheck, CycleRead, Watch
from .end_hold import hold_servos, settled
from .envelope import SafetyEnvelope
from .bus_groups import ReadKind
from .errors import CommError, HardwareAlert, PortLostError, RigError, RigInputError, RunStopped
from .link_budget import LinkSetup, set_up_link
from .monitor import Monitor, read_monitors
from .motors_bus import MotorsBus
from .registers import Model, Reg, has_register
from .resume import StartPoint, interp_rows, resume_rows
from .run_log import CycleRow, RunLog, RunRecorder, RunSink
from .servo_setup import (
    check_watchdog_s,
    home_servos,
    prepare_servo,
    safe_stop_servos,
    set_watchdog,
)
from .time_source import WALL_CLOCK, RunClock, TimeSource, check_time_source
from .winch import Winch

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_CONTROL_HZ", "FoldRunner", "RunClock", "interp_rows"]

#: The control rate of a run unless told (Hz).
DEFAULT_CONTROL_HZ = 100.0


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
        Control loop rate (Hz, 100 by default): cycle k starts k / control_hz s after the
        run's start; :meth:`prepare` warns when the wire cannot carry it
        (:attr:`link`).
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
        Bus Watchdog (98) of every servo during the run (s, 0.02 .. 2.54; 0: off): a
        servo that hears nothing for that long stops where it is.
    settle_s : float
        After the last row, how long (s) the winches may take to reach the final command.
    time_source : TimeSource, optional
        Where the run reads the time and waits between cycles (:mod:`rig.time_source`):
        the bus's (:attr:`MotorsBus.time_source`, by default the wall clock); one given
        here must be that same object (one clock for the bus and the run).

    Raises
    ------
    RigInputError
        No winches, a bad control rate, repeated servo IDs, or a time source other than
        the bus's.
    """

    def __init__(self, bus: MotorsBus, winches: Sequence[Winch], envelope: SafetyEnvelope, *,
                 control_hz: float = DEFAULT_CONTROL_HZ, num_retry: int = 2, max_comm_failures: int = 5,
                 tracking_tolerance_mm: float = 3.0, tracking_grace_s: float = 0.5,
                 watchdog_s: float = 1.0, settle_s: float = 2.0,
                 time_source: TimeSource | None = None) -> None:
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
        bus_source = getattr(bus, "time_source", None)
        if time_source is None:
            time_source = bus_source if bus_source is not None else WALL_CLOCK
        elif bus_source is not None and time_source is not bus_source:
            raise RigInputError(f"the runner's time source {time_source!r} is not its bus's "
                                f"{bus_source!r}: give MotorsBus(..., time_source=...) the same")
        self.time_source = check_time_source(time_source)
        self.models: dict[int, int] = {}
        self.prepared = False
        self.homed = False
        self.last_log: RunLog | None = None
        #: How the run talks to the servos (set by :meth:`prepare`).
        self.link: LinkSetup | None = None
        self.run_clock: RunClock | None = None
        self._sinks: list[RunSink] = []
        self._last_goals: dict[int, int] = {}
        self._tension = None
        #: The threads are known taut at the run's start (after a slack take-up).
        self.taut_at_start = False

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
            A servo that does not answer or refuses a setting, or (GeometryError) one without
            a current limit whose stall pulls beyond the envelope's tension (made safe).
        """
        try:
            for w in self.winches:
                self.models[w.servo_id] = prepare_servo(self.bus, w, self.envelope,
                                                        num_retry=self.num_retry)
            self.link = set_up_link(self.bus, self.servo_ids, self.models, self.control_hz,
                                    num_retry=self.num_retry)
            self.envelope.check_models(self.models, self.winches)  # XL430: stall tension
        except BaseException:
            self.safe_stop()
            raise
        self.prepared = True
        self.homed = False

    def home(self, homes: dict[int, int] | None = None) -> dict[int, int]:
        """Take the present positions as home (the rigged state), or ``homes`` (servo ID ->
        ticks: a resumed run's, from the journal, reconciled), goal := present, torque on.

        Returns
        -------
        dict
            Servo ID -> home position (ticks).
        """
        if not self.prepared:
            raise RigInputError("prepare() the servos before homing")
        try:
            homes = home_servos(self.bus, self.winches, num_retry=self.num_retry, homes=homes)
        except BaseException:
            self.safe_stop()
            raise
        self.homed = True
        log.info("homed: %s", homes)
        return homes

    def safe_stop(self) -> list[int]:
        """Goal := present, then torque off, for every servo (best effort, one by one);
        the servos that could not be reached (their torque may be on)."""
        try:
            return safe_stop_servos(self.bus, self.servo_ids, num_retry=self.num_retry)
        finally:
            self.homed = False

    # ------------------------------------------------------------------ one cycle

    @property
    def read_kind(self) -> ReadKind:
        """The monitor read of each cycle (:attr:`link`'s; plain Sync Read before prepare)."""
        return self.link.kind if self.link is not None else ReadKind.SYNC

    def exchange(self, goals: dict[int, int]) -> dict[int, Monitor]:
        """One control cycle's bus traffic: ONE Sync Write of goal positions (ticks) and ONE
        Sync Read or Fast Sync Read (:attr:`read_kind`) of the monitor block.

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
        return read_monitors(self.bus, self.servo_ids, num_retry=self.num_retry,
                             kind=self.read_kind)

    def cycle_check(self) -> CycleCheck:
        """The per-cycle fault check with this runner's settings (the winches homed)."""
        reports = [has_register(self.models.get(s, Model.XM430_W350), Reg.CURRENT_LIMIT)
                   for s in self.servo_ids]
        return CycleCheck(self.winches, reports, self.tracking_tolerance_mm,
                          self.tracking_grace_s, self.max_comm_failures, self.watchdog_s,
                          taut_at_start=self.taut_at_start)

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
            pace: Callable[[float, float], float] | None = None,
            sinks: Sequence[RunSink] = (), start: StartPoint | None = None,
            hold_at_end: bool = False, tension_n=None) -> RunLog:
        """Run ``schedule`` from the homed state; ends with :meth:`safe_stop`, or holding.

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
            ``pace(schedule_s, duration_s) -> rate`` once per cycle, clipped to [0, 1]: how
            fast the schedule's clock runs (0 holds the winches; never past the plan). It
            may raise :class:`RunStopped` to end the run (camera pacing:
            :mod:`calibration.closed_loop`).
        sinks : sequence of RunSink
            Each gets every cycle (:class:`~rig.run_log.CycleRow`) and event as the run
            goes (the journal, the live CSV).
        start : StartPoint, optional
            Continue a run (:mod:`rig.resume`): a ramp from the present positions onto the
            schedule at ``start.schedule_s`` (the plan's time), then the rest of it.
        hold_at_end : bool
            After a COMPLETED run, hold the final lengths (torque on, current limited,
            Bus Watchdog cleared) instead of the safe stop.
        tension_n : (k, w) float, optional
            The plan's tension per winch per row (N; :func:`~rig.winch.winch_tensions`),
            for the thread checks (where the plan pulls).

        Returns
        -------
        RunLog
            ``completed`` True, servos torque-off (or ``holding``).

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
        self.run_clock = None
        self._sinks = list(sinks)
        try:
            reel = self.envelope.check(schedule, self.winches, loop_names=loop_names,
                                       speed_scale=speed_scale)
        except BaseException as exc:
            self._finish(record, f"refused: {exc}")
            raise
        t0 = float(schedule.time_s[0])
        times = (np.asarray(schedule.time_s, dtype=float) - t0) / speed_scale
        self._tension = None if tension_n is None else \
            (t0, speed_scale, times, np.asarray(tension_n, dtype=float))
        watch = None
        try:
            if start is not None:
                times, reel, watch, to_plan = resume_rows(self.winches, self.envelope, times,
                                                          reel, t0, speed_scale, start)
            else:
                def to_plan(command_s: float) -> float:
                    return t0 + speed_scale * command_s
            if self.watchdog_s > 0:
                set_watchdog(self.bus, self.servo_ids, self.watchdog_s, num_retry=self.num_retry)
            self._loop(times, reel, record, progress, pace, watch, to_plan)
        except KeyboardInterrupt:
            log.warning("interrupted: stopping the winches")
            self._finish(record, "interrupted by the operator")
            raise
        except RunStopped as exc:
            log.error("run stopped: %s", exc.reason)
            exc.run_log = self._finish(record, exc.reason)
            raise
        except BaseException as exc:
            lost = isinstance(exc, PortLostError)
            log.log(logging.INFO if lost else logging.ERROR, "run failed: %s", exc)
            run_log = self._finish(record, str(exc) if lost else f"error: {exc}")
            if isinstance(exc, RigError):  # also an EnvelopeError of a live command
                raise RunStopped(str(exc), getattr(exc, "ids", []), run_log) from exc
            raise
        run_log = self._finish(record, "completed", completed=True, hold=hold_at_end)
        if run_log.unreachable:
            raise RunStopped(f"completed, but servos {run_log.unreachable} could not be "
                             "stopped", run_log.unreachable, run_log)
        return run_log

    def _emit(self, method: str, *args) -> None:
        for sink in self._sinks:
            getattr(sink, method)(*args)

    def _finish(self, record: RunRecorder, reason: str, completed: bool = False,
                hold: bool = False) -> RunLog:
        """Safe stop (or the hold of a completed run), then the run's log (also kept as
        :attr:`last_log`)."""
        clock = self.run_clock
        if clock is not None:
            clock.close()
        holding = False
        if completed and hold:
            not_holding = hold_servos(self.bus, self.servo_ids, self._last_goals,
                                      num_retry=self.num_retry)
            holding = not not_holding
            if not holding:
                log.error("servos %s could not hold the final lengths: stopping all", not_holding)
        unreachable = [] if holding else self.safe_stop()
        self.homed = False
        timing = {"control_hz": self.control_hz,
                  "notes": list(self.link.notes) if self.link is not None else []}
        if clock is not None:
            timing.update(overruns=clock.overruns, skipped_slots=clock.skipped_slots,
                          max_late_s=clock.max_late_s)
            if clock.overruns:
                log.warning("%d of %d control cycles overran their deadline (late by up to "
                            "%.2f ms; %d slot(s) skipped)", clock.overruns, clock.cycle,
                            clock.max_late_s * 1e3, clock.skipped_slots)
        self.last_log = record.finish(reason, completed, unreachable, holding=holding, **timing)
        self._emit("event", "hold" if holding else "stop", reason, None)
        return self.last_log

    def _loop(self, times: np.ndarray, reel: np.ndarray, record: RunRecorder,
              progress: Callable[[float, float], None] | None,
              pace: Callable[[float, float], float] | None, watch: Watch | None,
              to_plan: Callable[[float], float]) -> None:
        """Cycles until the winches settle at the end. Each: the command (checked against
        the envelope) -> one exchange (goals out, monitor block in) -> the check of what was
        read -> one row of the record and of every sink. ``times`` (k,) s from 0, ``reel``
        (k, w) mm per winch; ``watch``: the first cycle's (None: at home)."""
        clock = RunClock(float(times[-1]), 1.0 / self.control_hz, self.time_source, pace)
        self.run_clock = clock
        checker = self.cycle_check()
        watch = checker.start() if watch is None else watch
        ids = self.servo_ids
        last_s = -1.0
        while True:
            clock.tick()
            cmd, goals = self._command(times, reel, clock, watch.command_mm)
            self._last_goals = goals
            try:
                read = self._read_cycle(goals)
            except BaseException:
                record.add(clock.elapsed_s, clock.command_s, cmd)  # sent, nothing read
                self._emit("cycle", CycleRow.of(len(record) - 1, clock.elapsed_s,
                                                to_plan(clock.command_s), ids, cmd, goals, {},
                                                event="stop"))
                raise
            verdict = checker.check(read, watch, Command(cmd, clock.elapsed_s,
                                                         self._planned(to_plan(clock.command_s))))
            record.add(clock.elapsed_s, clock.command_s, cmd, verdict.present_mm,
                       verdict.current_ma)
            event = (f"fault: {verdict.fault.value}" if not verdict.ok else
                     "pause" if clock.command_s == last_s and clock.ended_s is None else None)
            last_s = clock.command_s
            if self._sinks:  # a row only for someone to take it (hundreds a second)
                self._emit("cycle", CycleRow.of(len(record) - 1, clock.elapsed_s,
                                                to_plan(clock.command_s), ids, cmd, goals,
                                                read.monitors, verdict.present_mm,
                                                verdict.current_ma, event))
            if read.comm_error is not None:
                log.warning("cycle %d: %s (%d consecutive)", clock.cycle, read.comm_error,
                            verdict.watch.comm_failures)
            if not verdict.ok:
                raise verdict.error()
            watch = verdict.watch
            if progress is not None:
                progress(clock.command_s, clock.duration_s)
            if settled(self.winches, clock, cmd, verdict.present_mm, self.settle_s):
                return

    def _command(self, times: np.ndarray, reel: np.ndarray, clock: RunClock,
                 previous_mm: np.ndarray) -> tuple[np.ndarray, dict[int, int]]:
        """This cycle's command: (w,) mm per winch, checked against the envelope (its step
        from ``previous_mm`` too), and the goal positions (ticks) per servo."""
        cmd = interp_rows(clock.command_s, times, reel)
        goals = {}
        for j, x in enumerate(self.winches):
            self.envelope.check_command(x, float(cmd[j]), clock.elapsed_s,
                                        previous_mm=float(previous_mm[j]), dt_s=clock.dt_s)
            goals[x.servo_id] = x.ticks_for(float(cmd[j]))
        return cmd, goals

    def _planned(self, plan_s: float):
        """The plan's tension per winch at the plan's time ``plan_s`` (N), or None."""
        if self._tension is None:
            return None
        t0, scale, times, rows = self._tension
        return interp_rows((plan_s - t0) / scale, times, rows)

