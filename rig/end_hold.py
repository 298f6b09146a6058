"""The end of a completed run: hold the final lengths, and later release them slowly.

- :func:`hold_servos`: goal := the final reel, Bus Watchdog cleared (the hold outlasts
  the program that ran the fold), torque kept on, checked; the current stays limited by
  the envelope's Current Limit / Goal Current set at prepare, so a held thread pulls no
  harder than during the run. ``stringfold rig run`` ends so by default.
- :func:`release_threads`: from the present positions, pay every thread out to its home
  (reel 0; a winch that paid out is left where it is) at ``rate_mm_s``, one Sync Write of
  goals and one Sync Read of the monitor block per cycle (each cycle to the sinks: the
  journal), then the safe stop (torque off). ``stringfold rig release``.
"""
from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence

import numpy as np

from .errors import RigError, RigInputError
from .monitor import read_monitors
from .registers import Reg
from .run_log import CycleRow, RunSink
from .servo_setup import safe_stop_servos, set_watchdog
from .time_source import RunClock, TimeSource
from .winch import Winch

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_RELEASE_MM_S", "RELEASE_HZ", "hold_servos", "release_threads"]

#: ``rig release`` pays out at this speed unless told (mm/s).
DEFAULT_RELEASE_MM_S = 2.0
#: Control rate of a release (Hz).
RELEASE_HZ = 50.0


def hold_servos(bus, ids: Sequence[int], goals: Mapping[int, int], *,
                num_retry: int = 0) -> list[int]:
    """Hold every servo at ``goals`` (servo ID -> ticks) with torque on, watchdog cleared.

    Returns
    -------
    list of int
        Servos that are not holding (not reached, or torque found off): the caller stops
        them all.
    """
    failed = []
    for sid in ids:
        try:
            bus.write(Reg.BUS_WATCHDOG, sid, 0, num_retry=num_retry, allow_alert=True)
            if sid in goals:
                bus.write(Reg.GOAL_POSITION, sid, int(goals[sid]), num_retry=num_retry)
            if not bus.read(Reg.TORQUE_ENABLE, sid, num_retry=num_retry):
                failed.append(sid)
        except RigError as exc:
            log.error("hold: servo %d: %s", sid, exc)
            failed.append(sid)
    if not failed:
        log.info("holding the final lengths: servos %s torque on", list(ids))
    return failed


def release_threads(bus, winches: Sequence[Winch], *, rate_mm_s: float = DEFAULT_RELEASE_MM_S,
                    time_source: TimeSource | None = None, sinks: Sequence[RunSink] = (),
                    num_retry: int = 2, watchdog_s: float = 1.0, settle_s: float = 2.0
                    ) -> dict:
    """Pay the threads out to home at ``rate_mm_s``, then torque off.

    Parameters
    ----------
    bus : MotorsBus
        Connected, with the winches' servos (holding, torque on).
    winches : sequence of Winch
        Homed (their ``home_ticks``: the run's, from the journal).
    rate_mm_s : float
        Pay-out speed (mm/s) of the farthest thread; the others in proportion, so all
        reach home together.

    Returns
    -------
    dict
        ``from_mm`` and ``to_mm`` (per winch, mm), ``cycles``, ``unreachable`` (servos the
        final stop could not reach).

    Raises
    ------
    RigError
        A servo that does not answer at the start (nothing moved: the stop follows).
    """
    if not (np.isfinite(rate_mm_s) and rate_mm_s > 0):
        raise RigInputError(f"release rate must be a positive number of mm/s, got {rate_mm_s!r}")
    source = time_source if time_source is not None else bus.time_source
    ids = [w.servo_id for w in winches]
    try:
        present = bus.sync_read(Reg.PRESENT_POSITION, ids, num_retry=num_retry)
        start = np.array([w.reel_for(present[w.servo_id]) for w in winches])
        target = np.minimum(start, 0.0)
        duration = max(float(np.abs(start - target).max()) / rate_mm_s, 1.0 / RELEASE_HZ)
        if watchdog_s > 0:
            set_watchdog(bus, ids, watchdog_s, num_retry=num_retry)
        clock = RunClock(duration, 1.0 / RELEASE_HZ, source)
        cycle = 0
        while True:
            clock.tick()
            f = clock.command_s / duration
            cmd = start + (target - start) * f
            goals = {w.servo_id: w.ticks_for(float(cmd[j])) for j, w in enumerate(winches)}
            bus.sync_write(Reg.GOAL_POSITION, goals)
            mon = read_monitors(bus, ids, num_retry=num_retry)
            now = np.array([w.reel_for(mon[w.servo_id].position) for w in winches])
            row = CycleRow.of(cycle, clock.elapsed_s, clock.command_s, ids, cmd, goals, mon,
                              now, event="release")
            for sink in sinks:
                sink.cycle(row)
            cycle += 1
            if clock.ended_s is not None and (
                    np.abs(now - target).max() < 0.1 or clock.elapsed_s > clock.ended_s + settle_s):
                break
    finally:
        unreachable = safe_stop_servos(bus, ids, num_retry=num_retry)
    return {"from_mm": start.round(3).tolist(), "to_mm": now.round(3).tolist(),
            "cycles": cycle, "unreachable": unreachable}
