"""``stringfold rig run``: check a plan against the rig, confirm, fold it, journaled.

The helpers here are shared with ``rig resume`` (:mod:`rig.resume`): the config with the
command line's overrides (:func:`configure`, :func:`load_rig_config`: rig.json and its
``"journal"``), the confirmation, the progress bar and the one line of a lost port.
"""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from stringfold.planner import EXIT_OK

from .errors import EnvelopeError, RigError, RigInputError

log = logging.getLogger(__name__)

__all__ = ["cmd_run", "configure", "confirmed", "load_rig_config", "lost_port_error",
           "plan_tensions", "progress_bar", "add_priority_arg", "raise_control_priority",
           "summary"]


def summary(record, sched, winches, reel, names, cfg, speed_scale) -> str:
    idx = np.asarray(sched.winch)
    duration = (sched.time_s[-1] - sched.time_s[0]) / speed_scale
    t = (np.asarray(sched.time_s) - sched.time_s[0]) / speed_scale
    lines = [(f"plan {record.doc.get('source', '?')}: {sched.kind} schedule, {len(idx)} "
              f"loop(s), {len(winches)} winch(es), {len(t)} rows"),
             (f"port {cfg.port} at {cfg.baud} baud, control {cfg.control_hz:g} Hz, speed scale "
              f"{speed_scale:g}: duration {duration:.1f} s")]
    for j, w in enumerate(winches):
        loops = ", ".join(names[q] for q in np.flatnonzero(idx == w.loop_index))
        final = reel[-1, j]
        peak = np.abs(np.diff(reel[:, j]) / np.maximum(np.diff(t), 1e-12)).max() if len(t) > 1 else 0
        lines.append(f"  winch {w.loop_index + 1}: servo {w.servo_id} <- {loops}: reel "
                     f"{'in' if final >= 0 else 'out'} {abs(final):.2f} mm "
                     f"({w.turns_for(abs(final)):.3f} turns of a {w.spool_radius_mm:g} mm spool, "
                     f"{'+' if w.reel_in_positive else '-'} ticks reel in), peak {peak:.2f} mm/s")
    e = cfg.envelope
    lines.append(f"envelope: reel in <= {e.max_reel_mm:g} mm, pay out <= {e.max_payout_mm:g} mm, "
                 f"<= {e.max_speed_mm_s:g} mm/s, current <= {e.current_limit_ma:g} mA")
    return "\n".join(lines)


def configure(args: argparse.Namespace, sched, names, peak_tension_n=None):
    """The config with the command line's overrides (its envelope checked against the
    winches' geometry: :meth:`~rig.envelope.SafetyEnvelope.check_geometry`), the winches
    (calibrated when the config names calibration files), the checked reel and rig.json's
    journal (or None).

    Raises
    ------
    RigInputError
        A bad config or calibration, no port, servos that do not fit the schedule, spools
        the envelope refuses, a plan pulling harder than it allows, or a schedule that
        leaves it (exit 2, nothing moved).
    """
    cfg, config_journal = load_rig_config(args)
    cfg = cfg.with_overrides(port=args.port, baud=args.baud, servos=args.servos,
                             spool_radius_mm=args.spool_radius,
                             calibration=getattr(args, "calibration", None))
    if not cfg.port:
        raise RigInputError("no serial port: give --port DEV or \"port\" in --config")
    winches = cfg.winches(int(np.max(sched.winch)) + 1)
    env = cfg.envelope_for(winches)  # refuses before anything moves (exit 2)
    env.check_tension(peak_tension_n, sched.winch, winches, names)
    cfg = cfg.with_overrides(envelope=env)
    try:
        reel = env.check(sched, winches, loop_names=names, speed_scale=args.speed_scale)
    except EnvelopeError as exc:
        raise RigInputError(f"the schedule leaves the safety envelope, nothing moved: {exc}"
                            ) from exc
    return cfg, winches, reel, config_journal


def confirmed() -> bool:
    if not sys.stdin.isatty():
        raise RigInputError("not asking for confirmation on a non-terminal: pass --yes")
    answer = input("Threads rigged at the flat sheet and the area clear? Start [y/N] ")
    return answer.strip().lower() in ("y", "yes")


def progress_bar(duration_s: float):
    """A progress bar on stderr and its ``progress(elapsed, total)`` callback."""
    from tqdm import tqdm

    bar = tqdm(total=round(duration_s, 1), unit="s", desc="fold", file=sys.stderr,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s")

    def progress(elapsed, total):
        bar.n = round(min(elapsed, bar.total), 1)
        bar.refresh()

    return bar, progress


def plan_tensions(record, winches):
    """The plan's tension per winch per row (N), None for a plan without them."""
    from .winch import winch_tensions

    tension = record.doc["schedule"].get("tension_n")
    return None if tension is None else winch_tensions(tension, record.schedule.winch, winches)


def _fold(runner, bus, writer, sched, args, names, slack=None, tension_n=None):
    """Prepare, home and run with a progress bar, journaled; the run's :class:`RunLog`."""
    from .run_session import fold_journaled

    duration = float(sched.time_s[-1] - sched.time_s[0]) / args.speed_scale
    bar, progress = progress_bar(duration)
    with bar:
        return fold_journaled(runner, bus, writer, sched, speed_scale=args.speed_scale,
                              names=names, log_path=args.log, hold=not args.release_at_end,
                              progress=progress, slack=slack, tension_n=tension_n)


def load_rig_config(args: argparse.Namespace):
    """``--config`` (or the defaults) and rig.json's ``"journal"`` (relative to the file's
    folder; read here, as the config's schema does not know it yet)."""
    from .rig_config import RigConfig, config_from_dict, load_config

    if getattr(args, "config", None) is None:
        return RigConfig(), None
    import json

    try:
        data = json.loads(Path(args.config).read_text("utf-8"))
    except (OSError, ValueError):
        return load_config(args.config), None  # its error names the file and the line
    journal = data.pop("journal", None) if isinstance(data, dict) else None
    if journal is not None and not (isinstance(journal, str) and journal):
        raise RigInputError(f"{args.config}: journal: expected a file name, got {journal!r}")
    if journal is not None:  # as "calibration": relative to the file's folder
        journal = str(Path(args.config).parent / journal)
    return config_from_dict(data, str(args.config)), journal


def add_priority_arg(parser: argparse.ArgumentParser) -> None:
    """``--realtime-priority`` on a parser of a command that runs the control loop."""
    if any("--realtime-priority" in a.option_strings for a in parser._actions):
        return  # declared already
    parser.add_argument("--realtime-priority", action="store_true",
                        help="run the control loop at real-time round-robin priority (root "
                        "or CAP_SYS_NICE; opt-in, for a host busy with other work; the "
                        "default is ordinary priority, which keeps 100 Hz on an idle host)")


def raise_control_priority() -> str:
    """Run this process (the control loop) at the lowest real-time round-robin priority,
    for ``rig run --realtime-priority``: an opt-in for a host busy with other work, where
    an ordinary process may wait for a core past its control slot (root or
    ``CAP_SYS_NICE``, or an ``rtprio`` limit; the loop waits in ``select`` and ``sleep``
    between its packets, so it does not starve the host). What was granted, for the log;
    a refusal leaves the priority as it was.
    """
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(os.sched_get_priority_min(
            os.SCHED_RR)))
    except (AttributeError, OSError) as exc:
        log.warning("real-time priority not granted (%s): the control loop runs at "
                    "ordinary priority", exc)
        return "ordinary priority (real-time refused)"
    log.info("control loop at real-time round-robin priority")
    return "real-time round-robin priority"


def _after_run(run_log, lost) -> None:
    """Shout about servos left with torque on (said once in the error of a lost port)."""
    if run_log is not None and run_log.unreachable and lost is None:
        print(f"rig run: WARNING: servos {run_log.unreachable} could not be reached "
              "to turn torque off: cut their power", file=sys.stderr)


def lost_port_error(bus, journal_file: Path, run_id: int):
    """The one line of a run that lost its port."""
    from .errors import PortLostError

    exc = PortLostError(bus.lost.port, bus.lost.cause_text)
    exc.args = (f"{exc}; the servos' Bus Watchdog stops them where they are. Run {run_id} "
                f"is in the journal {journal_file}: reconnect, then 'stringfold rig resume "
                f"{run_id}'",)
    return exc


def cmd_run(args: argparse.Namespace) -> int:
    """Check, confirm, then fold the plan on the winches, journaled; ends holding the final
    lengths (or torque-off with ``--release-at-end``, or on any stop).

    Raises
    ------
    StringfoldError
        A bad plan, config or port, an open run in the journal (exit 2), or a fault that
        stopped the run, also a lost port (exit 4).
    KeyboardInterrupt
        After the winches were held and their torque turned off (exit 130).
    """
    from stringfold.planner import read_plan

    from .fold_runner import FoldRunner
    from .journal import Journal
    from .motors_bus import MotorsBus
    from .run_session import journal_path, refuse_open_runs, rig_doc

    record = read_plan(args.plan_dir)
    sched = record.schedule
    names = list(record.doc["schedule"].get("loops") or
                 [f"L{q + 1}" for q in range(len(sched.winch))])
    cfg, winches, reel, config_journal = configure(
        args, sched, names, record.doc["schedule"].get("peak_tension_n"))
    ids = [w.servo_id for w in winches]
    path = journal_path(args, config_journal)
    with Journal(path) as journal:
        refuse_open_runs(journal, cfg.port, ids, args.abandon)
        print(summary(record, sched, winches, reel, names, cfg, args.speed_scale), flush=True)
        print(f"journal: {path}", flush=True)
        if not args.yes and not confirmed():
            print("not started")
            return EXIT_OK
        if getattr(args, "realtime_priority", False):  # the flag: rig/commands.py
            print(f"control loop: {raise_control_priority()}", flush=True)
        bus = MotorsBus(cfg.port, ids, baud=cfg.baud)
        runner = FoldRunner(bus, winches, cfg.envelope, control_hz=cfg.control_hz,
                            num_retry=cfg.num_retry, max_comm_failures=cfg.max_comm_failures,
                            tracking_tolerance_mm=cfg.tracking_tolerance_mm,
                            tracking_grace_s=cfg.tracking_grace_s, watchdog_s=cfg.watchdog_s)
        bus.connect()
        writer = journal.start_run(kind="run", port=cfg.port, servo_ids=ids,
                                   plan_dir=args.plan_dir, baud=cfg.baud, winches=winches,
                                   loop_names=names, rig_config=rig_doc(cfg, reel),
                                   speed_scale=args.speed_scale, control_hz=cfg.control_hz)
        try:
            result = _fold(runner, bus, writer, sched, args, names,
                           slack=cfg.slack if args.take_up_slack else None,
                           tension_n=plan_tensions(record, winches))
        except RigError:
            if bus.lost is not None:
                raise lost_port_error(bus, path, writer.run_id) from None
            raise
        finally:
            _after_run(runner.last_log, bus.lost)
    err = result.max_tracking_error_mm
    end = ("holding the final lengths (torque on, current limited to "
           f"{cfg.envelope.current_limit_ma:g} mA): tie the threads off, then 'stringfold rig "
           f"release --port {cfg.port}'" if result.holding else "torque off")
    print(f"done: run {writer.run_id}, {len(result.time_s)} cycles, largest tracking error "
          f"{np.max(err):.2f} mm (per winch: {', '.join(f'{e:.2f}' for e in err)}); {end}")
    return EXIT_OK
