"""Run a plan's schedule on the winches, watching for faults, and always stop safely.

:class:`FoldRunner` drives one winch per schedule winch index:

1. :meth:`FoldRunner.prepare` (torque off) sets the operating mode (current-based position,
   5, on XM430, so Current Limit bounds the thread tension; extended position, 4, on
   XL430, which has no mode 5 and no current limit), Current Limit and Goal Current from
   the envelope, Profile Velocity from its maximum speed, and an indirect-address block
   (:data:`MONITOR_BLOCK`: Torque Enable, Hardware Error Status, Bus Watchdog, Present
   Current, Present Position, 9 bytes at Indirect Data 1) so one Sync Read per cycle sees
   everything the monitor needs. It refuses a servo with a hardware error, an input
   voltage outside its limits or a temperature within 10 C of its limit.
2. :meth:`FoldRunner.home` reads the present positions (the rigged state: the schedule's
   time 0), sets goal := present and turns torque on.
3. :meth:`FoldRunner.run` interpolates each winch's reel along the schedule at the control
   rate, checks every command against the envelope, and per cycle makes ONE Sync Write of
   goal positions and ONE Sync Read of the monitor block, with each servo's Bus Watchdog
   set (default 1 s) so a servo that stops hearing the host stops too. It stops on a
   hardware error
   (Alert bit or Hardware Error Status), a tracking error beyond a tolerance for longer
   than a grace time (a snag or a stall), more than ``max_comm_failures`` consecutive
   failed reads, or a servo found with torque off or a position jump of about a whole
   number of turns (a reboot: the multi-turn count is lost, re-home).

Every way out of :meth:`run` (the end, a fault, an exception, KeyboardInterrupt, an
envelope refusal) goes through :meth:`FoldRunner.safe_stop`: goal := present, then torque
off for each servo it can reach (thread tension released), logging those it cannot.
"""
from __future__ import annotations

import io
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .envelope import SafetyEnvelope
from .errors import (
    CommError,
    EnvelopeError,
    HardwareAlert,
    RigError,
    RigInputError,
    RunStopped,
)
from .motors_bus import MotorsBus
from .registers import (
    CURRENT_UNIT_MA,
    MODEL_NAMES,
    TICKS_PER_REV,
    VELOCITY_UNIT_RPM,
    VOLTAGE_UNIT_V,
    Model,
    OperatingMode,
    Reg,
    decode,
    hardware_error_names,
    has_register,
)
from .winch import Winch

log = logging.getLogger(__name__)

__all__ = ["MONITOR_BLOCK", "FoldRunner", "Monitor", "RunLog", "RunStopped"]

#: The monitor block: (register, offset in the block), mapped through Indirect Addresses
#: 1..MONITOR_SIZE, in the order of :class:`Monitor`.
MONITOR_BLOCK = ((Reg.TORQUE_ENABLE, 0), (Reg.HARDWARE_ERROR_STATUS, 1), (Reg.BUS_WATCHDOG, 2),
                 (Reg.PRESENT_CURRENT, 3), (Reg.PRESENT_POSITION, 5))
MONITOR_SIZE = max(offset + reg.size for reg, offset in MONITOR_BLOCK)
#: Bus Watchdog (98) unit (s).
WATCHDOG_UNIT_S = 0.020


class Monitor(NamedTuple):
    """One servo's monitor block as read in a cycle."""

    torque: int          # Torque Enable
    hardware_error: int  # Hardware Error Status bits
    watchdog: int        # Bus Watchdog: -1 once it expired
    current: int         # Present Current (2.69 mA units; XL430: load, 0.1 %)
    position: int        # Present Position (ticks)
#: A servo this close to its Temperature Limit (C) is not started.
TEMPERATURE_MARGIN_C = 10


@dataclass
class RunLog:
    """What a run commanded and measured, one row per control cycle.

    Attributes
    ----------
    servo_ids : list of int
        (w,) servo of each column.
    time_s : (c,) float
        Seconds since the run started.
    commanded_mm : (c, w) float
        Thread reeled in that was commanded (mm from home).
    present_mm : (c, w) float
        Thread reeled in as measured (mm; NaN when the read failed).
    current_ma : (c, w) float
        Present current (mA, signed; NaN when not read or on XL430, which reports load).
    stop_reason : str
        ``"completed"``, ``"interrupted by the operator"`` or the fault.
    completed : bool
    unreachable : list of int
        Servos the safe stop could not reach.
    schedule_s : (c,) float
        Where the schedule's clock was at each cycle (s): ``time_s`` unless a pace slowed
        the run.
    """

    servo_ids: list[int]
    time_s: np.ndarray
    commanded_mm: np.ndarray
    present_mm: np.ndarray
    current_ma: np.ndarray
    stop_reason: str
    completed: bool = False
    unreachable: list[int] = field(default_factory=list)
    schedule_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def max_tracking_error_mm(self) -> np.ndarray:
        """(w,) largest |commanded - present| per winch over the run (mm), each position
        against the previous cycle's command (the one the servo has had a cycle to reach), as
        the run's tracking check measures."""
        if len(self.time_s) < 2:
            return np.zeros(len(self.servo_ids))
        err = np.abs(self.commanded_mm[:-1] - self.present_mm[1:])
        return np.where(np.isnan(err), 0.0, err).max(axis=0)  # unread cycles count as 0

    def to_csv(self) -> str:
        """CSV with units in the header: ``time_s`` then per servo N ``sN_commanded_mm``,
        ``sN_present_mm``, ``sN_current_ma``; a last comment line gives the stop reason."""
        buf = io.StringIO()
        head = ["time_s"]
        for sid in self.servo_ids:
            head += [f"s{sid}_commanded_mm", f"s{sid}_present_mm", f"s{sid}_current_ma"]
        buf.write(",".join(head) + "\n")
        for c in range(len(self.time_s)):
            row = [f"{self.time_s[c]:.4f}"]
            for j in range(len(self.servo_ids)):
                row += [f"{self.commanded_mm[c, j]:.4f}", f"{self.present_mm[c, j]:.4f}",
                        f"{self.current_ma[c, j]:.1f}"]
            buf.write(",".join(row).replace("nan", "") + "\n")
        buf.write(f"# stop_reason: {self.stop_reason}\n")
        return buf.getvalue()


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
        if not (watchdog_s == 0 or WATCHDOG_UNIT_S <= watchdog_s <= 127 * WATCHDOG_UNIT_S):
            raise RigInputError(f"watchdog must be 0 (off) or 0.02..2.54 s, got {watchdog_s!r}")
        self.watchdog_s = float(watchdog_s)
        self.clock = clock
        self.models: dict[int, int] = {}
        self.prepared = False
        self.homed = False
        self.last_log: RunLog | None = None

    @property
    def servo_ids(self) -> list[int]:
        return [w.servo_id for w in self.winches]

    # ------------------------------------------------------------------ preparation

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
                self._prepare_one(w)
        except BaseException:
            self.safe_stop()
            raise
        self.prepared = True
        self.homed = False

    def _prepare_one(self, w: Winch) -> None:
        b, sid, n = self.bus, w.servo_id, self.num_retry
        model = b.ping(sid, num_retry=n)
        self.models[sid] = model
        name = MODEL_NAMES.get(model, f"model {model}")
        b.write(Reg.TORQUE_ENABLE, sid, 0, num_retry=n, allow_alert=True)
        hw = b.read(Reg.HARDWARE_ERROR_STATUS, sid, num_retry=n, allow_alert=True)
        if hw:
            raise RunStopped(f"servo {sid} ({name}) reports hardware error "
                             f"{', '.join(hardware_error_names(hw))} (status 0x{hw:02x}): "
                             "find the cause, then reboot the servo (stringfold rig check)", [sid])
        volts = b.read(Reg.PRESENT_INPUT_VOLTAGE, sid, num_retry=n) * VOLTAGE_UNIT_V
        lo = b.read(Reg.MIN_VOLTAGE_LIMIT, sid, num_retry=n) * VOLTAGE_UNIT_V
        hi = b.read(Reg.MAX_VOLTAGE_LIMIT, sid, num_retry=n) * VOLTAGE_UNIT_V
        if not lo <= volts <= hi:
            raise RunStopped(f"servo {sid}: input voltage {volts:.1f} V outside its limits "
                             f"{lo:.1f}..{hi:.1f} V: check the supply", [sid])
        temp = b.read(Reg.PRESENT_TEMPERATURE, sid, num_retry=n)
        tlim = b.read(Reg.TEMPERATURE_LIMIT, sid, num_retry=n)
        if temp >= tlim - TEMPERATURE_MARGIN_C:
            raise RunStopped(f"servo {sid}: temperature {temp} C is within "
                             f"{TEMPERATURE_MARGIN_C} C of its limit {tlim} C: let it cool", [sid])
        has_current = has_register(model, Reg.CURRENT_LIMIT)
        mode = OperatingMode.CURRENT_BASED_POSITION if has_current else OperatingMode.EXTENDED_POSITION
        b.write(Reg.OPERATING_MODE, sid, int(mode), num_retry=n)  # resets profile, goal current
        if has_current:
            units = math.floor(self.envelope.current_limit_ma / CURRENT_UNIT_MA)
            if units < 1:
                raise RigInputError(f"envelope current_limit_ma {self.envelope.current_limit_ma} "
                                    f"is below one current unit ({CURRENT_UNIT_MA} mA)")
            b.write(Reg.CURRENT_LIMIT, sid, units, num_retry=n)
            b.write(Reg.GOAL_CURRENT, sid, units, num_retry=n)
        else:
            log.warning("servo %d (%s) has no current limit: thread tension is bounded only by "
                        "its overload shutdown", sid, name)
        rpm = self.envelope.max_speed_mm_s / (2 * math.pi * w.spool_radius_mm) * 60.0
        pv = math.floor(rpm / VELOCITY_UNIT_RPM)
        if pv < 1:
            raise RigInputError(f"servo {sid}: max speed {self.envelope.max_speed_mm_s} mm/s on a "
                                f"{w.spool_radius_mm} mm spool is below one velocity unit "
                                f"({VELOCITY_UNIT_RPM} rpm)")
        vlim = b.read(Reg.VELOCITY_LIMIT, sid, num_retry=n)
        if pv > vlim:
            log.warning("servo %d: Velocity Limit %d units is below the envelope's max speed "
                        "(%d units): the servo will be slower", sid, vlim, pv)
        b.write(Reg.PROFILE_VELOCITY, sid, pv, num_retry=n)
        for reg, offset in MONITOR_BLOCK:
            for i in range(reg.size):
                k = offset + i
                b.write((Reg.INDIRECT_ADDRESS_1.address + 2 * k, 2), sid, reg.address + i,
                        num_retry=n)
        log.info("servo %d (%s): mode %s, profile velocity %d (%.1f mm/s), current limit %s",
                 sid, name, mode.name, pv, self.envelope.max_speed_mm_s,
                 f"{self.envelope.current_limit_ma:g} mA" if has_current else "none")

    def _read_monitor(self) -> dict[int, Monitor]:
        """One Sync Read of the monitor block: servo ID -> :class:`Monitor`."""
        try:
            raw = self.bus.sync_read_bytes(Reg.INDIRECT_DATA_1.address, MONITOR_SIZE,
                                           self.servo_ids, num_retry=self.num_retry)
        except CommError as exc:
            exc.partial = {sid: _unpack(b) for sid, b in exc.partial.items()}
            raise
        return {sid: _unpack(b) for sid, b in raw.items()}

    def exchange(self, goals: dict[int, int]) -> dict[int, Monitor]:
        """One control cycle's bus traffic: ONE Sync Write of goal positions (ticks) and ONE
        Sync Read of the monitor block.

        Returns
        -------
        dict
            Servo ID -> :class:`Monitor` (torque enable, hardware error status, bus
            watchdog, present current (units), present position (ticks)).

        Raises
        ------
        CommError
            With ``partial`` holding the monitor values of the servos that answered.
        HardwareAlert
        """
        self.bus.sync_write(Reg.GOAL_POSITION, goals)
        return self._read_monitor()

    def home(self) -> dict[int, int]:
        """Take the present positions as home (the rigged state), goal := present, torque on.

        Returns
        -------
        dict
            Servo ID -> home position (ticks).
        """
        if not self.prepared:
            raise RigInputError("prepare() the servos before homing")
        n = self.num_retry
        try:
            homes = {}
            for w in self.winches:
                pos = self.bus.read(Reg.PRESENT_POSITION, w.servo_id, num_retry=n)
                self.bus.write(Reg.GOAL_POSITION, w.servo_id, pos, num_retry=n)
                self.bus.write(Reg.TORQUE_ENABLE, w.servo_id, 1, num_retry=n)
                w.home_ticks = pos
                homes[w.servo_id] = pos
            mon = self._read_monitor()
            off = [sid for sid, m in mon.items() if not m.torque]
            if off:
                raise RunStopped(f"servo(s) {off} did not take torque on", off)
        except BaseException:
            self.safe_stop()
            raise
        self.homed = True
        log.info("homed: %s", homes)
        return homes

    # ------------------------------------------------------------------ stopping

    def safe_stop(self) -> list[int]:
        """Goal := present, then torque off, for every servo (best effort, one by one).

        After torque off the goal is set to the present position once more, so it matches
        where the shaft came to rest (the next torque on does not jump).

        Returns
        -------
        list of int
            Servos that could not be reached (logged as errors): their torque may be on.
        """
        unreachable = []
        interrupted = None
        for w in self.winches:
            sid, n = w.servo_id, self.num_retry
            try:
                try:  # an expired watchdog would refuse the goal below
                    self.bus.write(Reg.BUS_WATCHDOG, sid, 0, num_retry=n, allow_alert=True)
                except RigError as exc:
                    log.debug("safe stop: servo %d: watchdog not cleared: %s", sid, exc)
                try:
                    pos = self.bus.read(Reg.PRESENT_POSITION, sid, num_retry=n, allow_alert=True)
                    self.bus.write(Reg.GOAL_POSITION, sid, pos, num_retry=n, allow_alert=True)
                except RigError as exc:
                    log.warning("safe stop: servo %d: could not hold its position: %s", sid, exc)
                try:
                    self.bus.write(Reg.TORQUE_ENABLE, sid, 0, num_retry=n, allow_alert=True)
                except RigError as exc:
                    log.error("safe stop: servo %d NOT reached, its torque may still be on: %s",
                              sid, exc)
                    unreachable.append(sid)
                    continue
                try:  # the shaft may have turned a little before torque went off
                    pos = self.bus.read(Reg.PRESENT_POSITION, sid, num_retry=n, allow_alert=True)
                    self.bus.write(Reg.GOAL_POSITION, sid, pos, num_retry=n, allow_alert=True)
                except RigError as exc:
                    log.warning("safe stop: servo %d: torque off, goal not updated: %s", sid, exc)
            except KeyboardInterrupt as exc:  # finish stopping the others first
                interrupted = exc
                unreachable.append(sid)
        self.homed = False
        if interrupted is not None:
            raise interrupted
        log.info("safe stop: torque off on %s", [s for s in self.servo_ids if s not in unreachable])
        return unreachable

    # ------------------------------------------------------------------ running

    def run(self, schedule, *, progress: Callable[[float, float], None] | None = None,
            speed_scale: float = 1.0, loop_names: Sequence[str] | None = None,
            pace: Callable[[float, float], float] | None = None) -> RunLog:
        """Run ``schedule`` from the homed state; always ends with :meth:`safe_stop`.

        Parameters
        ----------
        schedule : planner.schedules.Schedule
            ``time_s`` (k,) s, ``lengths`` (k, q) mm, ``winch`` (q,).
        progress : callable, optional
            ``progress(elapsed_s, duration_s)`` once per cycle.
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
        w = len(self.winches)
        rows_t: list[float] = []
        rows_cmd: list[np.ndarray] = []
        rows_pos: list[np.ndarray] = []
        rows_cur: list[np.ndarray] = []
        rows_sched: list[float] = []

        def make_log(reason: str, completed: bool, unreachable=()) -> RunLog:
            shape = (len(rows_t), w)
            rl = RunLog(self.servo_ids, np.array(rows_t, dtype=float),
                        np.array(rows_cmd, dtype=float).reshape(shape),
                        np.array(rows_pos, dtype=float).reshape(shape),
                        np.array(rows_cur, dtype=float).reshape(shape), reason, completed,
                        list(unreachable), np.array(rows_sched[:len(rows_t)], dtype=float))
            self.last_log = rl
            return rl

        try:
            reel = self.envelope.check(schedule, self.winches, loop_names=loop_names,
                                       speed_scale=speed_scale)
        except BaseException as exc:
            unreachable = self.safe_stop()
            make_log(f"refused: {exc}", False, unreachable)
            raise
        times = (np.asarray(schedule.time_s, dtype=float) - schedule.time_s[0]) / speed_scale
        try:
            if self.watchdog_s > 0:
                units = round(self.watchdog_s / WATCHDOG_UNIT_S)
                for x in self.winches:
                    self.bus.write(Reg.BUS_WATCHDOG, x.servo_id, units, num_retry=self.num_retry)
            self._loop(times, reel, progress, rows_t, rows_cmd, rows_pos, rows_cur, pace,
                       rows_sched)
        except KeyboardInterrupt:
            log.warning("interrupted: stopping the winches")
            unreachable = self.safe_stop()
            make_log("interrupted by the operator", False, unreachable)
            raise
        except RunStopped as exc:
            log.error("run stopped: %s", exc.reason)
            unreachable = self.safe_stop()
            exc.run_log = make_log(exc.reason, False, unreachable)
            raise
        except BaseException as exc:
            log.error("run failed: %s", exc)
            unreachable = self.safe_stop()
            rl = make_log(f"error: {exc}", False, unreachable)
            if isinstance(exc, (EnvelopeError, RigError)):
                raise RunStopped(str(exc), getattr(exc, "ids", []), rl) from exc
            raise
        unreachable = self.safe_stop()
        rl = make_log("completed", True, unreachable)
        if unreachable:
            raise RunStopped(f"completed, but servos {unreachable} could not be stopped",
                             unreachable, rl)
        return rl

    def _loop(self, times, reel, progress, rows_t, rows_cmd, rows_pos, rows_cur, pace=None,
              rows_sched=None) -> None:
        winches = self.winches
        w = len(winches)
        ids = self.servo_ids
        duration = float(times[-1])
        period = 1.0 / self.control_hz
        prev_pos = {x.servo_id: x.home_ticks for x in winches}
        over_since: list[float | None] = [None] * w
        comm_failures = 0
        settle_tol = np.array([max(0.1, 2.0 / x.ticks_per_mm) for x in winches])
        is_xm = [has_register(self.models.get(s, Model.XM430_W350), Reg.CURRENT_LIMIT) for s in ids]
        prev_cmd = np.zeros(w)
        prev_elapsed = 0.0
        t_sched = 0.0  # the schedule's clock: the wall clock unless a pace slows it
        t_done = None  # wall time the schedule reached its end
        rows_sched = [] if rows_sched is None else rows_sched
        t0 = self.clock()
        cycle = 0
        while True:
            wait = t0 + cycle * period - self.clock()
            if wait > 0:
                time.sleep(wait)
            cycle += 1
            elapsed = self.clock() - t0
            rate = 1.0 if pace is None else float(np.clip(pace(min(t_sched, duration), duration), 0.0, 1.0))
            t_sched += rate * (elapsed - prev_elapsed)
            t_cmd = min(t_sched, duration)
            cmd = np.array([np.interp(t_cmd, times, reel[:, j]) for j in range(w)])
            goals = {}
            for j, x in enumerate(winches):
                self.envelope.check_command(x, float(cmd[j]), elapsed,
                                            previous_mm=float(prev_cmd[j]),
                                            dt_s=elapsed - prev_elapsed)
                goals[x.servo_id] = x.ticks_for(float(cmd[j]))
            pos_mm = np.full(w, np.nan)
            cur_ma = np.full(w, np.nan)
            comm_stop = None
            try:  # the cycle is logged also when a fault ends it
                try:
                    mon = self.exchange(goals)
                    comm_failures = 0
                except HardwareAlert as exc:
                    self._raise_hardware_fault(exc.ids)
                except CommError as exc:
                    comm_failures += 1
                    log.warning("cycle %d: %s (%d consecutive)", cycle, exc, comm_failures)
                    if comm_failures > self.max_comm_failures:
                        comm_stop = RunStopped(
                            f"servo(s) {', '.join(map(str, exc.ids))} did not answer in "
                            f"{comm_failures} consecutive cycles ({exc}): check the cable and "
                            "power", exc.ids)
                        comm_stop.__cause__ = exc
                    mon = exc.partial  # the servos that answered are still watched
                complete = len(mon) == w
                if mon:
                    for j, x in enumerate(winches):
                        if x.servo_id not in mon:
                            continue
                        m = mon[x.servo_id]
                        pos = m.position
                        if m.hardware_error:
                            self._raise_hardware_fault([x.servo_id])
                        if m.watchdog < 0:
                            raise RunStopped(
                                f"servo {x.servo_id}: its bus watchdog expired (no instruction "
                                f"for {self.watchdog_s:g} s: the host or the bus stalled); it "
                                "stopped and refuses goals", [x.servo_id])
                        jump = pos - prev_pos[x.servo_id]
                        if abs(jump) >= TICKS_PER_REV // 2:
                            raise RunStopped(
                                f"servo {x.servo_id}: present position jumped by {jump} ticks "
                                f"({jump / TICKS_PER_REV:+.2f} turns) in one cycle: it rebooted and "
                                "lost its multi-turn count; re-home the winches (re-rig the "
                                "threads) before running again", [x.servo_id])
                        if not m.torque:
                            raise RunStopped(
                                f"servo {x.servo_id}: torque found off during the run (rebooted or "
                                "lost power?): its multi-turn count may be lost; re-home the "
                                "winches (re-rig the threads) before running again", [x.servo_id])
                        prev_pos[x.servo_id] = pos
                        pos_mm[j] = x.reel_for(pos)
                        cur_ma[j] = m.current * CURRENT_UNIT_MA if is_xm[j] else np.nan
                    # against the previous command: the one the servo has had a cycle to reach
                    err = np.abs(prev_cmd - pos_mm)
                    for j, x in enumerate(winches):
                        if np.isnan(err[j]):
                            continue
                        if err[j] > self.tracking_tolerance_mm:
                            if over_since[j] is None:
                                over_since[j] = elapsed
                            elif elapsed - over_since[j] > self.tracking_grace_s:
                                raise RunStopped(
                                    f"servo {x.servo_id} (winch {x.loop_index + 1}): {err[j]:.2f} mm "
                                    f"off its command for {elapsed - over_since[j]:.2f} s (tolerance "
                                    f"{self.tracking_tolerance_mm:g} mm): a snag, a stall at the "
                                    "current limit or a jammed spool", [x.servo_id])
                        else:
                            over_since[j] = None
                if comm_stop is not None:
                    raise comm_stop
            finally:
                prev_cmd, prev_elapsed = cmd, elapsed
                rows_t.append(elapsed)
                rows_sched.append(t_cmd)
                rows_cmd.append(cmd)
                rows_pos.append(pos_mm)
                rows_cur.append(cur_ma)
            if progress is not None:
                progress(t_cmd, duration)
            if t_sched >= duration:
                t_done = elapsed if t_done is None else t_done
                if complete and (np.abs(cmd - pos_mm) <= settle_tol).all():
                    return
                if elapsed >= t_done + self.settle_s:
                    log.warning("winches did not settle within %.1f s of the end: final error "
                                "%s mm", self.settle_s, np.round(np.abs(cmd - pos_mm), 3).tolist())
                    return

    def _raise_hardware_fault(self, ids: Sequence[int]) -> None:
        parts = []
        for sid in ids:
            try:
                hw = self.bus.read(Reg.HARDWARE_ERROR_STATUS, sid, num_retry=self.num_retry,
                                   allow_alert=True)
                parts.append(f"servo {sid}: hardware error "
                             f"{', '.join(hardware_error_names(hw)) or 'alert'} (0x{hw:02x})")
            except RigError as exc:
                parts.append(f"servo {sid}: hardware error alert (status unreadable: {exc})")
        raise RunStopped("; ".join(parts) + ": torque cut; find the cause, then reboot the "
                         "servo and re-home the winches", list(ids))


def _unpack(b: bytes) -> Monitor:
    return Monitor(*(decode(reg, int.from_bytes(b[offset:offset + reg.size], "little"))
                     for reg, offset in MONITOR_BLOCK))
