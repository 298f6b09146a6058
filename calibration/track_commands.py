"""``stringfold track run``: fold a plan on the winches, paced by a camera watching the sheet.

The rig must not import calibration, so calibration registers this command (entry point
``track`` of ``stringfold.commands``). It is ``rig run`` with a camera: the same options
of the connection, the envelope, the journal and the end (the rig's own helpers:
:func:`~stringfold.rig.run_command.configure`, :func:`~stringfold.rig.run_session.
fold_journaled` ...), the same :class:`~stringfold.rig.FoldRunner`, and as its ``pace``
a :class:`~calibration.track_run.JournaledPace` (:mod:`calibration.closed_loop`), which
journals the tracking figures of every frame (event ``frame``).

:func:`track_run` is the command's body; ``open_bus(port, ids, baud) -> MotorsBus`` is
where the bus comes from (a serial port; the tests give the lockstep emulated bus, whose
virtual clock the watch and the pace then read too).
"""
from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

from stringfold.planner import EXIT_OK

log = logging.getLogger(__name__)

__all__ = ["DESCRIPTION", "add_track_run_arguments", "cmd_track_run", "register_track",
           "track_run"]

DESCRIPTION = """\
Fold a plan on the winches as 'stringfold rig run' does, with a camera watching the sheet
and pacing the schedule (closed loop): full speed while the sheet is within --lag-tolerance
of fold progress behind the schedule, winches held once it is twice that behind, resumed
when it catches up; never faster than the plan, so the safety envelope holds.

The camera (--camera: a device index, or a video file, whose frames are read one per
--frame-period) is calibrated by the files of --calibration DIR: camera.json ('stringfold
calibrate camera'; the frames must have its size) and markers.json ('stringfold calibrate
markers PLAN_DIR', the markers glued on the sheet); spool and tension fits in DIR are read
by the rig as 'rig run --calibration'. Each frame says where the sheet is along the plan
('calibrate track'); the run stops safely (goal := present, torque off) when the sheet
deviates from the plan in --deviation-frames frames in a row (exit 3), has not followed
for --max-hold seconds, or the camera has not seen it for --stale seconds (exit 4), and on
every fault of 'rig run'.

Journaled as 'rig run' (--journal; 'stringfold runs show RUN'), with one event 'frame' per
tracked frame (JSON: t_plan, t_est, lag, rate, deviation, by (the checks that found it:
position, tilt), max_rel, rms_rel, normal_deg_max, markers). A completed run ends holding the final lengths ('stringfold rig
release') unless --release-at-end.

exit codes: 0 done, 2 bad input (nothing moved), 3 the sheet deviates from the plan,
4 stopped by a fault (also: the sheet did not follow, the camera lost it), 130 interrupted.
"""

EPILOG = """\
examples:
  stringfold track run plan-dir --camera 0 --calibration cal/ --port /dev/ttyUSB0 --servos 1-3
  stringfold track run plan-dir --camera rehearsal.mkv --calibration cal/ --config rig.json --yes
"""


def _ids(text: str) -> list[int]:
    ids: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        try:
            span = range(int(lo), int(hi or lo) + 1) if lo else range(0)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected IDs like 1,2,3 or 1-4, got {text!r}"
                                              ) from None
        for i in span:
            if not 0 <= i <= 252 or i in ids:
                raise argparse.ArgumentTypeError(f"servo ID {i} outside 0..252 or given twice")
            ids.append(i)
    if not ids:
        raise argparse.ArgumentTypeError("no servo IDs given")
    return ids


def _baud(text: str) -> int:
    from stringfold.rig.registers import BAUD_VALUES

    bauds = sorted(BAUD_VALUES.values())
    if not text.isdigit() or int(text) not in bauds:
        raise argparse.ArgumentTypeError(f"{text!r} is not a Dynamixel baud rate: "
                                         + ", ".join(map(str, bauds)))
    return int(text)


def _number(text: str, *, positive: bool) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and (v > 0 if positive else v >= 0)):
        raise argparse.ArgumentTypeError(f"expected a {'positive' if positive else 'non-negative'}"
                                         f" number, got {text!r}")
    return v


def _positive(text: str) -> float:
    return _number(text, positive=True)


def _count(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return int(text)


def add_track_run_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``track run``: the camera's, then those of ``rig run``."""
    p.add_argument("plan_dir", type=Path, metavar="PLAN_DIR",
                   help="plan folder written by 'stringfold plan'")
    g = p.add_argument_group("camera and tracking")
    g.add_argument("--camera", required=True, metavar="INDEX|VIDEO_FILE",
                   help="camera device index (0, 1 ...) or a video file (a rehearsal)")
    g.add_argument("--calibration", required=True, type=Path, metavar="DIR",
                   help="folder with camera.json and markers.json (and the winches' spool and "
                   "tension fits, if any)")
    g.add_argument("--markers", type=Path, metavar="FILE",
                   help="the sheet's markers.json (default DIR/markers.json)")
    g.add_argument("--frame-period", type=_positive, default=None, metavar="S",
                   help="seconds between frames (default: a video file's 1/fps, else 0.1)")
    g.add_argument("--lag-tolerance", type=_positive, default=0.1, metavar="T",
                   help="fold progress the sheet may lag before the schedule slows (default "
                   "%(default)s; held at twice that)")
    g.add_argument("--deviation-frames", type=_count, default=3, metavar="N",
                   help="stop when the sheet deviates in N frames in a row (default "
                   "%(default)s)")
    g.add_argument("--max-hold", type=_positive, default=15.0, metavar="S",
                   help="stop when the winches were held this long (default %(default)s s)")
    g.add_argument("--stale", type=_positive, default=3.0, metavar="S",
                   help="stop when the camera has not seen the sheet this long (default "
                   "%(default)s s)")
    g.add_argument("--threshold", type=_positive, default=3.0, metavar="PCT",
                   help="deviation threshold, %% of the sheet diagonal (default %(default)s)")
    g.add_argument("--angle-threshold", type=_positive, default=10.0, metavar="DEG",
                   help="deviation when a marker is tilted more than this from the fitted pose "
                   "(default %(default)s)")
    r = p.add_argument_group("rig (as 'stringfold rig run')")
    r.add_argument("--port", metavar="DEV", help="serial device of the adapter (or the "
                   "config's)")
    r.add_argument("--servos", type=_ids, metavar="IDS", help="servo IDs, e.g. 1,2,3 or 1-4")
    r.add_argument("--baud", type=_baud, metavar="BPS", help="line speed in bit/s")
    r.add_argument("--config", type=Path, metavar="FILE", help="rig.json ('rig run --help')")
    r.add_argument("--spool-radius", type=_positive, metavar="MM",
                   help="spool radius of every winch in mm (default 10, or the config's)")
    r.add_argument("--take-up-slack", action="store_true",
                   help="before time 0, reel each thread in until it is taut")
    r.add_argument("--speed-scale", type=_positive, default=1.0, metavar="F",
                   help="run the schedule F times as fast (default 1)")
    r.add_argument("--log", type=Path, metavar="FILE", help="also write the run as CSV")
    r.add_argument("--yes", action="store_true", help="do not ask before moving the winches")
    r.add_argument("--journal", type=Path, metavar="FILE",
                   help="the run journal (default: rig.json's, else ./stringfold-runs.sqlite)")
    r.add_argument("--abandon", type=int, action="append", metavar="RUN",
                   help="the sheet of unfinished run RUN was unrigged (repeatable)")
    r.add_argument("--release-at-end", action="store_true",
                   help="torque off at the end of a completed run (default: hold)")


def register_track(sub) -> argparse.ArgumentParser:
    """Add ``stringfold track`` (entry point of ``stringfold.commands``)."""
    fmt = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser("track", help="closed loop: fold a plan paced by a camera",
                       description="Closed loop: the rig's run paced by a camera watching "
                       "the sheet ('track run'). A single photo: 'stringfold calibrate track'.")
    ts = p.add_subparsers(dest="track_action", metavar="ACTION", required=True)
    r = ts.add_parser("run", help="fold a plan on the winches, paced by a camera",
                      formatter_class=fmt, description=DESCRIPTION, epilog=EPILOG)
    add_track_run_arguments(r)
    r.set_defaults(func=cmd_track_run)
    return p


def cmd_track_run(args: argparse.Namespace) -> int:
    """``stringfold track run`` on the serial port (:func:`track_run`)."""
    return track_run(args)


def _serial_bus(port, ids, baud):
    from stringfold.rig import MotorsBus

    return MotorsBus(port, ids, baud=baud)


def track_run(args: argparse.Namespace, *, open_bus=None, out=None) -> int:
    """Check, confirm, then fold the plan paced by the camera, journaled.

    Parameters
    ----------
    args : Namespace
        As parsed by :func:`add_track_run_arguments`.
    open_bus : callable, optional
        ``open_bus(port, ids, baud) -> MotorsBus`` (not connected); default a serial port.
    out : file, optional
        Where the summary goes (default stdout).

    Returns
    -------
    int
        0 (done, or not started).

    Raises
    ------
    StringfoldError
        Bad input (exit 2, nothing moved), :class:`~calibration.track_run.SheetDeviates`
        (exit 3), a fault that stopped the run (exit 4).
    KeyboardInterrupt
        After the safe stop (exit 130).
    """
    import numpy as np

    from stringfold.planner import read_plan
    from stringfold.rig import FoldRunner, Journal, RigError
    from stringfold.rig.run_command import (configure, confirmed, lost_port_error,
                                            plan_tensions, progress_bar, summary)
    from stringfold.rig.run_session import (fold_journaled, journal_path, refuse_open_runs,
                                            rig_doc)

    from .closed_loop import CameraWatch
    from .track_run import JournaledPace, VideoSource, has_winch_fits, tracker_from_dir

    out = sys.stdout if out is None else out
    open_bus = _serial_bus if open_bus is None else open_bus
    record = read_plan(args.plan_dir)
    sched = record.schedule
    names = list(record.doc["schedule"].get("loops") or
                 [f"L{q + 1}" for q in range(len(sched.winch))])
    tracker = tracker_from_dir(args.calibration, record, markers=args.markers,
                               threshold_rel=args.threshold / 100,
                               angle_threshold_deg=args.angle_threshold)
    rig_args = argparse.Namespace(**vars(args))  # the winch fits, if the folder has any
    rig_args.calibration = str(args.calibration) if has_winch_fits(args.calibration) else None
    cfg, winches, reel, config_journal = configure(
        rig_args, sched, names, record.doc["schedule"].get("peak_tension_n"))
    ids = [w.servo_id for w in winches]
    path = journal_path(args, config_journal)
    with VideoSource(args.camera, tuple(tracker.camera.image_size)) as camera, \
            Journal(path) as journal:
        period = args.frame_period or (1.0 / camera.fps if camera.is_file and camera.fps > 0
                                       else 0.1)
        refuse_open_runs(journal, cfg.port, ids, args.abandon)
        print(summary(record, sched, winches, reel, names, cfg, args.speed_scale), file=out)
        print(f"camera {args.camera}: {camera.size[0]} x {camera.size[1]} px, a frame every "
              f"{period:g} s, {len(tracker.layout.ids)} markers; pace: full speed within "
              f"{args.lag_tolerance:g} of fold progress behind, held at "
              f"{2 * args.lag_tolerance:g}", file=out)
        print(f"journal: {path}", file=out, flush=True)
        if not args.yes and not confirmed():
            print("not started", file=out)
            return EXIT_OK
        bus = open_bus(cfg.port, ids, cfg.baud)
        runner = FoldRunner(bus, winches, cfg.envelope, control_hz=cfg.control_hz,
                            num_retry=cfg.num_retry, max_comm_failures=cfg.max_comm_failures,
                            tracking_tolerance_mm=cfg.tracking_tolerance_mm,
                            tracking_grace_s=cfg.tracking_grace_s, watchdog_s=cfg.watchdog_s)
        bus.connect()
        doc = rig_doc(cfg, reel)
        doc["closed_loop"] = {"camera": str(args.camera), "calibration": str(
            Path(args.calibration).resolve()), "frame_period_s": period,
            "lag_tolerance": args.lag_tolerance, "deviation_frames": args.deviation_frames,
            "max_hold_s": args.max_hold, "stale_s": args.stale,
            "threshold_rel": args.threshold / 100, "angle_threshold_deg": args.angle_threshold}
        writer = journal.start_run(kind="run", port=cfg.port, servo_ids=ids,
                                   plan_dir=args.plan_dir, baud=cfg.baud, winches=winches,
                                   loop_names=names, rig_config=doc,
                                   speed_scale=args.speed_scale, control_hz=cfg.control_hz)
        watch = CameraWatch(camera.grab, tracker, period_s=period, time_source=bus.time_source)
        pace = JournaledPace(watch, sched, writer, lag_tolerance=args.lag_tolerance,
                             deviation_frames=args.deviation_frames, max_hold_s=args.max_hold,
                             stale_s=args.stale)
        duration = float(sched.time_s[-1] - sched.time_s[0]) / args.speed_scale
        bar, progress = progress_bar(duration)
        try:
            with bar:
                result = fold_journaled(
                    runner, bus, writer, sched, speed_scale=args.speed_scale, names=names,
                    log_path=args.log, hold=not args.release_at_end, progress=progress,
                    slack=cfg.slack if args.take_up_slack else None,
                    tension_n=plan_tensions(record, winches), pace=pace)
        except RigError:
            if bus.lost is not None:
                raise lost_port_error(bus, path, writer.run_id) from None
            raise
        finally:
            pace.stop()
            if runner.last_log is not None and runner.last_log.unreachable and bus.lost is None:
                print(f"track run: WARNING: servos {runner.last_log.unreachable} could not be "
                      "reached to turn torque off: cut their power", file=sys.stderr)
    frames = [f for f in pace.frames if f["t_est"] is not None]
    lags = [f["lag"] for f in frames if f["lag"] is not None]
    err = result.max_tracking_error_mm
    end = ("holding the final lengths (torque on, current limited to "
           f"{cfg.envelope.current_limit_ma:g} mA): tie the threads off, then 'stringfold rig "
           f"release --port {cfg.port}'" if result.holding else "torque off")
    print(f"done: run {writer.run_id}, {len(result.time_s)} cycles in {result.time_s[-1]:.1f} s "
          f"(the plan: {duration:.1f} s), {len(pace.frames)} frames ({len(frames)} tracked), "
          f"the sheet last at t = {frames[-1]['t_est'] if frames else float('nan'):.3f}, lag "
          f"up to {max(lags, default=float('nan')):.3f}; largest winch tracking error "
          f"{np.max(err):.2f} mm; {end}", file=out)
    return EXIT_OK
