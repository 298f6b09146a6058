"""A journaled run on the winches: what ``rig run``, ``rig resume`` and ``rig release`` share.

- :func:`journal_path`: ``--journal FILE``, else rig.json ``"journal"``, else
  :data:`~rig.journal.DEFAULT_JOURNAL` in the working directory;
- :func:`refuse_open_runs`: the journal's runs of this rig (port and servos) that left
  threads reeled (unfinished, or completed and holding them) stop a new run, naming the run
  and the ways on; ``--abandon RUN`` marks one abandoned (the operator unrigged the sheet);
- :func:`ended_without_stop`: the runs of a rig whose program died mid-run (``kill -9``, a
  power cut): the journal has no end for them;
- :func:`fold_journaled`: prepare, home (or take the journal's homes), run with the
  journal and the live CSV as sinks, and whatever happens close the run's row in the
  journal with its outcome and stop reason, the servos stopped or holding;
- ``stringfold rig resume RUN`` (:func:`cmd_resume`, on :mod:`rig.resume`).
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from .errors import EnvelopeError, OpenRunError, RunStopped
from .journal import DEFAULT_JOURNAL, Journal
from .run_log import CsvLogWriter

log = logging.getLogger(__name__)

__all__ = ["add_resume_action", "cmd_resume", "describe_open_run", "ended_without_stop",
           "fold_journaled", "journal_path", "refuse_open_runs", "rig_doc", "winches_of"]


def journal_path(args: argparse.Namespace, config_journal: str | None = None) -> Path:
    """The journal a command uses (``--journal``, rig.json's, or the default in the cwd)."""
    given = getattr(args, "journal", None)
    if given is not None:
        return Path(given)
    if config_journal:
        return Path(config_journal)
    return Path(DEFAULT_JOURNAL)


def _pid_alive(run: dict) -> bool:
    import socket

    if run.get("host") != socket.gethostname() or not run.get("pid"):
        return False
    try:
        os.kill(int(run["pid"]), 0)
    except (OSError, ValueError):
        return False
    return int(run["pid"]) != os.getpid()


def ended_without_stop(journal: Journal, port: str, servo_ids) -> list[dict]:
    """Runs of this rig with no end in the journal whose program is gone."""
    return [r for r in journal.same_rig(port, servo_ids)
            if r["ended_utc"] is None and r["kind"] != "release" and not _pid_alive(r)]


def describe_open_run(journal: Journal, run: dict) -> str:
    """One line about a run that left threads reeled."""
    where = ""
    if run["cycles"]:
        last = journal.db.execute("SELECT MAX(schedule_s) FROM cycles WHERE run_id = ?",
                                  (run["id"],)).fetchone()[0]
        where = f" at the plan's {last:.2f} s after {run['cycles']} cycles"
    how = (f"is running now (pid {run['pid']})" if run["ended_utc"] is None and _pid_alive(run)
           else "ended without a stop (killed or a power cut: the servos' Bus Watchdog "
           "stopped them)" if run["ended_utc"] is None else
           f"ended {run['outcome']}: {run['stop_reason']}")
    return f"run {run['id']} (plan {run['plan_dir']}, started {run['started_utc']}) {how}{where}"


def refuse_open_runs(journal: Journal, port: str, servo_ids, abandon=()) -> None:
    """Mark ``abandon`` (run IDs) abandoned, then refuse if a run of this rig still leaves
    threads reeled.

    Raises
    ------
    OpenRunError
        Naming the run and the ways on (exit 2, nothing moved).
    """
    from .journal import utc_now

    open_runs = journal.open_runs(port, servo_ids)
    ids = {r["id"] for r in open_runs}
    for rid in abandon or ():
        journal.run(rid)  # a run that is not there is an error
        if rid not in ids:
            log.warning("run %d is not an open run of this rig: nothing to abandon", rid)
            continue
        for r in journal.chain(rid):
            if r["abandoned_utc"] is None:
                journal.update_run(r["id"], abandoned_utc=utc_now())
        journal.add_event(rid, "abandoned", "the operator unrigged the sheet (--abandon)")
        log.warning("run %d abandoned: its threads are taken as unrigged", rid)
    for r in journal.open_runs(port, servo_ids):
        text = describe_open_run(journal, r)
        if r["state"] == "holding":
            raise OpenRunError(r["id"], "holding", (
                f"{text}, and is holding its threads at the final lengths: release them first "
                f"('stringfold rig release --port {port}'), or, if the sheet was unrigged, "
                f"'stringfold rig run ... --abandon {r['id']}'"))
        raise OpenRunError(r["id"], "unfinished", (
            f"the journal {journal.path} holds an unfinished run of this rig: {text}; its "
            f"threads are partly reeled and are not taken as home. Continue it with "
            f"'stringfold rig resume {r['id']}', or unrig the sheet and start over with "
            f"'stringfold rig run ... --abandon {r['id']}'"))


def rig_doc(cfg, reel=None) -> dict:
    """The rig's configuration as the journal keeps it (enough to rebuild the winches and
    the envelope for a resume or a release), and the schedule's final reel."""
    from dataclasses import fields

    e = cfg.envelope
    doc = {"baud": cfg.baud, "control_hz": cfg.control_hz,
           "spool_radius_mm": cfg.spool_radius_mm, "reel_in_positive": cfg.reel_in_positive,
           "calibration": None if not cfg.calibration else str(Path(cfg.calibration).resolve()),
           "envelope": {f.name: getattr(e, f.name) for f in fields(e) if f.init},
           "monitor": {k: getattr(cfg, k) for k in ("tracking_tolerance_mm",
                                                    "tracking_grace_s", "max_comm_failures",
                                                    "num_retry", "watchdog_s")},
           "source": cfg.source}
    if reel is not None:
        doc["final_reel_mm"] = [round(float(x), 4) for x in reel[-1]]
    return doc


def winches_of(run: dict, cfg=None) -> list:
    """A journaled run's winches with its homes: from ``cfg`` (the journal's configuration
    of the run) when it names calibration files, else from the journal's rows."""
    from dataclasses import replace

    from .winch import Winch

    docs = run["winches"] or []
    if cfg is not None and cfg.calibration:
        built = cfg.with_overrides(servos=[d["servo_id"] for d in docs]).winches(len(docs))
        return [replace(w, home_ticks=d["home_ticks"]) for w, d in zip(built, docs)]
    return [Winch(servo_id=d["servo_id"], loop_index=d["loop_index"],
                  spool_radius_mm=d["spool_radius_mm"], reel_in_positive=d["reel_in_positive"],
                  home_ticks=d["home_ticks"]) for d in docs]


def _outcome(exc: BaseException | None, bus) -> str:
    if exc is None:
        return "completed"
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted"
    if getattr(bus, "lost", None) is not None:
        return "lost port"
    if isinstance(exc, EnvelopeError) or (isinstance(exc, RunStopped) and
                                          str(exc).startswith("refused")):
        return "refused"
    return "stopped"


def fold_journaled(runner, bus, writer, sched, *, speed_scale: float, names, log_path=None,
                   hold: bool, homes=None, start_fn=None, progress=None, slack=None,
                   tension_n=None, pace=None):
    """Prepare, home (and take up slack), run; the journal's row closed whatever happens.

    Parameters
    ----------
    runner : FoldRunner
    bus : MotorsBus
        Connected.
    writer : RunWriter
        The run's journal row.
    homes : dict, optional
        A resumed run's homes (servo ID -> ticks); None: the present positions.
    start_fn : callable, optional
        ``start_fn() -> StartPoint`` once homed (a resumed run).
    slack : SlackSettings, optional
        Take up slack after homing (:func:`~rig.slack.take_up_slack`): the taut positions
        are home (journaled).
    tension_n : (k, w) float, optional
        The plan's tension per winch per row, for the thread checks.
    pace : callable, optional
        :meth:`FoldRunner.run`'s ``pace`` (closed-loop tracking paces a run by a camera).

    Returns
    -------
    RunLog
    """
    sinks = [writer]
    csv = None
    if log_path is not None:
        try:
            csv = CsvLogWriter(log_path, runner.servo_ids)
            sinks.append(csv)
        except OSError as exc:
            print(f"rig run: cannot write the log {log_path}: {exc}", file=sys.stderr)
    failure: BaseException | None = None
    try:
        runner.prepare()
        writer.update(models={str(k): v for k, v in runner.models.items()},
                      firmware={str(k): v for k, v in runner.link.firmware.items()},
                      notes=list(runner.link.notes))
        got = runner.home(homes)
        writer.event("homing", json.dumps({str(k): v for k, v in got.items()}) +
                     (" (the journal's homes: threads not at home)" if homes else ""))
        if slack is not None:
            from .slack import take_up_slack

            taken = take_up_slack(bus, runner.winches, runner.envelope, settings=slack,
                                  num_retry=runner.num_retry)
            runner.taut_at_start = True
            writer.event("slack taken up", json.dumps(
                {str(r.servo_id): {"taken_up_mm": round(r.taken_up_mm, 3), "by": r.by,
                                   "tension_n": round(r.tension_n, 3),
                                   "home_ticks": r.taut_ticks} for r in taken.values()}))
        writer.update(winches=[{"servo_id": w.servo_id, "loop_index": w.loop_index,
                                "spool_radius_mm": w.spool_radius_mm,
                                "reel_in_positive": w.reel_in_positive,
                                "home_ticks": w.home_ticks} for w in runner.winches])
        start = start_fn() if start_fn is not None else None
        return runner.run(sched, progress=progress, speed_scale=speed_scale, loop_names=names,
                          sinks=sinks, start=start, hold_at_end=hold, tension_n=tension_n,
                          pace=pace)
    except BaseException as exc:
        failure = exc
        raise
    finally:
        if runner.homed:  # stopped between homing and the run: the run's own stop did not happen
            runner.safe_stop()
        bus.disconnect()
        run_log = runner.last_log
        reason = (run_log.stop_reason if run_log is not None else
                  "interrupted by the operator" if isinstance(failure, KeyboardInterrupt)
                  else str(failure) if failure is not None else "completed")
        timing = {}
        if run_log is not None:
            timing = {"control_hz": run_log.control_hz, "overruns": run_log.overruns,
                      "skipped_slots": run_log.skipped_slots, "max_late_s": run_log.max_late_s}
        writer.finish(_outcome(failure, bus), reason,
                      holding=bool(run_log is not None and run_log.holding and failure is None),
                      timing=timing, notes=run_log.notes if run_log is not None else ())
        if csv is not None and run_log is not None:
            csv.finish(run_log)


# ---------------------------------------------------------------------------- rig resume

RESUME_DESCRIPTION = """\
Continue a run the journal says did not finish (stopped by a fault, interrupted, or
killed: 'stringfold runs list'). Before anything moves it reads each servo's present
position and reconciles it with the journal's last confirmed one: a servo that rebooted
lost its multi-turn count, and the turn is recovered from the journal (and said so); a
difference no whole number of turns explains within --tolerance is refused. Then, with
the run's homes, it ramps each thread from where it stands onto the schedule at the last
confirmed time (at half the envelope's speed) and runs the rest of the schedule, journaled
as a new run that continues RUN, and ends as 'rig run' does (holding, unless
--release-at-end). The connection options default to the run's.
"""


def add_resume_action(sub, port_args, journal_arg, fmt) -> None:
    """The ``rig resume`` action on ``sub`` (the rig's sub-parsers), with
    ``--realtime-priority``."""
    from pathlib import Path

    from .run_command import add_priority_arg

    r = sub.add_parser("resume", help="continue a run that did not finish (see 'runs list')",
                       formatter_class=fmt, description=RESUME_DESCRIPTION)
    r.add_argument("run", type=int, metavar="RUN", help="the run's number in the journal")
    port_args(r, required=False, servos_required=False)
    r.add_argument("--config", type=Path, metavar="FILE",
                   help="rig.json (default: the configuration the run was started with)")
    r.add_argument("--tolerance", type=float, default=None, metavar="MM",
                   help="largest difference (mm) between a thread's present reel and the "
                   "journal's last confirmed one (default: the tracking tolerance plus "
                   "0.35 s at the envelope's speed)")
    r.add_argument("--log", type=Path, metavar="FILE", help="write the resumed run's CSV")
    r.add_argument("--yes", action="store_true", help="do not ask for confirmation")
    r.add_argument("--release-at-end", action="store_true",
                   help="turn torque off at the end (default: hold the final lengths)")
    journal_arg(r)
    add_priority_arg(r)
    r.set_defaults(func=cmd_resume)


def cmd_resume(args) -> int:
    """``stringfold rig resume RUN``: reconcile, confirm, continue the run (journaled).

    Raises
    ------
    ResumeRefused
        Nothing to resume, another plan or rig, or a servo not where the journal left it
        (exit 2, nothing moved).
    StringfoldError
        As ``rig run``.
    """
    from stringfold.planner import EXIT_OK

    from .errors import RigError
    from .journal import Journal
    from .motors_bus import MotorsBus
    from .registers import Reg
    from .resume import plan_resume, reconcile, resume_on
    from .run_command import (
        confirmed,
        load_rig_config,
        lost_port_error,
        progress_bar,
        raise_control_priority,
    )

    if getattr(args, "realtime_priority", False):
        print(f"control loop: {raise_control_priority()}", flush=True)
    cfg_file, config_journal = load_rig_config(args)
    path = journal_path(args, config_journal)
    with Journal(path, create=False) as journal:
        plan = plan_resume(journal, args.run, cfg_file=cfg_file if args.config else None,
                           servos=args.servos, port=args.port, baud=args.baud,
                           tolerance_mm=args.tolerance)
        cfg, run, sched = plan.cfg, plan.run, plan.record.schedule
        ids = [w.servo_id for w in plan.winches]
        bus = MotorsBus(cfg.port, ids, baud=cfg.baud)
        bus.connect()
        try:
            present = bus.sync_read(Reg.PRESENT_POSITION, ids, num_retry=cfg.num_retry,
                                    allow_alert=True)
            found = reconcile(plan.winches, plan.last_ticks, present, plan.tolerance_mm,
                              run["id"])
        except BaseException:
            bus.disconnect()
            raise
        print(f"resume run {run['id']} (plan {run['plan_dir']}) at the plan's "
              f"{plan.schedule_s:.2f} s of {float(sched.time_s[-1]):.2f} s; port {cfg.port}; "
              f"journal {path}")
        for w, f in zip(plan.winches, found):
            print(f"  winch {w.loop_index + 1}: servo {w.servo_id} stands at "
                  f"{f.present_mm:.2f} mm, {f.off_mm:+.2f} mm from the journal's last "
                  "confirmed reel" + (f"; {f.message()}" if f.turns_lost else ""))
        if not args.yes and not confirmed():
            bus.disconnect()
            print("not started")
            return EXIT_OK
        scale = float(run["speed_scale"] or 1.0)
        bar, progress = progress_bar(float(sched.time_s[-1] - plan.schedule_s) / scale + 1.0)
        writer = None
        try:
            with bar:
                writer, result = resume_on(journal, plan, bus, found, log_path=args.log,
                                           hold=not args.release_at_end, progress=progress)
        except RigError:
            if bus.lost is not None:
                last = journal.runs()[-1]["id"]
                raise lost_port_error(bus, path, last) from None
            raise
    final = result.present_mm[-1]
    print(f"done: run {writer.run_id} continued run {run['id']}: {len(result.time_s)} cycles; "
          f"threads at {', '.join(f'{x:.2f}' for x in final)} mm; "
          + ("holding the final lengths" if result.holding else "torque off"))
    return EXIT_OK
