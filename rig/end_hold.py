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

__all__ = ["DEFAULT_RELEASE_MM_S", "RELEASE_HZ", "hold_servos", "release_threads", "settled"]

#: ``rig release`` pays out at this speed unless told (mm/s).
DEFAULT_RELEASE_MM_S = 2.0
#: Control rate of a release (Hz).
RELEASE_HZ = 50.0


def settled(winches: Sequence[Winch], clock: RunClock, cmd: np.ndarray, present_mm: np.ndarray,
            settle_s: float) -> bool:
    """After the schedule's end (``clock.ended_s``): every winch within 2 ticks (at least
    0.1 mm) of the final command ``cmd`` (mm), or ``settle_s`` gone by (logged)."""
    if clock.ended_s is None:
        return False
    tol = np.array([max(0.1, 2.0 / x.ticks_per_mm) for x in winches])
    err = np.abs(cmd - present_mm)
    if (err <= tol).all():  # an unread winch (NaN) is not settled
        return True
    if clock.elapsed_s >= clock.ended_s + settle_s:
        log.warning("winches did not settle within %.1f s of the end: final error %s mm",
                    settle_s, np.round(err, 3).tolist())
        return True
    return False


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


# ---------------------------------------------------------------------------- the command

def add_release_action(sub, port_args, journal_arg, positive, fmt) -> None:
    """The ``rig release`` action on ``sub`` (the rig's sub-parsers)."""
    r = sub.add_parser(
        "release", help="pay out the threads a completed run holds, then torque off",
        formatter_class=fmt, description=(
            "A completed 'rig run' ends holding the final lengths. Once the threads are "
            "tied off, this pays every thread out to its rigged length (home) at --rate, "
            "journaled, then turns torque off. The run is the journal's last one of this "
            "port holding its threads (or --run RUN)."))
    port_args(r, required=True, servos_required=False)
    r.add_argument("--rate", type=positive, default=DEFAULT_RELEASE_MM_S, metavar="MM_S",
                   help="pay-out speed in mm/s (default %(default)s)")
    r.add_argument("--run", type=int, default=None, metavar="RUN",
                   help="the holding run to release (default: the last one on --port)")
    journal_arg(r)
    r.set_defaults(func=cmd_release)


def _holding_run(journal, port: str, servos, run_id):
    from .errors import ResumeRefused

    holding = [r for r in journal.runs() if r["port"] == str(port) and r["holding"]
               and r["released_utc"] is None and r["abandoned_utc"] is None
               and (servos is None or sorted(r["servo_ids"]) == sorted(servos))]
    if run_id is not None:
        holding = [r for r in holding if r["id"] == run_id]
    if not holding:
        raise ResumeRefused(f"the journal {journal.path} has no run holding its threads on "
                            f"{port}{'' if run_id is None else f' numbered {run_id}'}: "
                            "nothing to release ('stringfold rig stop' turns torque off at "
                            "once)")
    return holding[-1]


def cmd_release(args) -> int:
    """``stringfold rig release``: pay out the held threads slowly, then torque off.

    Raises
    ------
    ResumeRefused
        No run holding its threads on that port (exit 2).
    RigError
        A servo that does not answer (exit 4).
    """
    from stringfold.planner import EXIT_OK

    from .journal import Journal, utc_now
    from .motors_bus import MotorsBus
    from .resume import journal_config
    from .run_session import journal_path, winches_of

    with Journal(journal_path(args), create=False) as journal:
        run = _holding_run(journal, args.port, args.servos, args.run)
        ids = list(run["servo_ids"])
        winches = winches_of(run, journal_config(run))
        baud = args.baud or run["baud"]
        writer = journal.start_run(kind="release", parent_id=run["id"], port=args.port,
                                   servo_ids=ids, plan_dir=run["plan_dir"], baud=baud,
                                   winches=winches, control_hz=RELEASE_HZ)
        outcome, reason = "stopped", "not started"
        try:
            with MotorsBus(args.port, ids, baud=baud) as bus:
                try:
                    done = release_threads(bus, winches, rate_mm_s=args.rate, sinks=[writer])
                except KeyboardInterrupt:
                    outcome, reason = "interrupted", "interrupted by the operator"
                    raise
                except RigError as exc:
                    reason = str(exc)
                    raise
            outcome, reason = "completed", "released"
            journal.update_run(run["id"], holding=0, released_utc=utc_now())
        finally:
            writer.finish(outcome, reason)
    print(f"released run {run['id']}: threads paid out from "
          f"{', '.join(f'{x:.2f}' for x in done['from_mm'])} mm to "
          f"{', '.join(f'{x:.2f}' for x in done['to_mm'])} mm at {args.rate:g} mm/s; "
          "torque off" + (f"; servos {done['unreachable']} NOT reached: cut their power"
                          if done["unreachable"] else ""))
    return EXIT_OK
