"""The ``stringfold rig`` command: check, run, resume, release and stop the winch rig.

``register_rig(subparsers)`` adds ``rig`` with five actions (entry point of the
``stringfold.commands`` group), and ``runs`` (:mod:`rig.runs_commands`, the journal) when its
own entry point has not; ``python -m stringfold.rig ACTION ...`` is the same without the
``stringfold`` front end. ``run`` is in :mod:`rig.run_command`, ``resume`` in
:mod:`rig.run_session`, ``release`` in :mod:`rig.end_hold`.

The actions return an exit code or raise: errors of the rig and of the planner (the
:class:`~stringfold.planner.errors.StringfoldError` family) become one line on stderr and
their exit code in :func:`stringfold.planner.cli.run_command`, the codes being the
planner's: 0 done, 2 bad input (plan, config, options, port, a schedule outside the
envelope), 4 stopped by a fault (a servo missing, a hardware error, a snag ...), 130
interrupted by the operator (the winches were stopped safely first).
"""
from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

from stringfold.planner import EXIT_FAULT, EXIT_OK

from .errors import RigError
from .registers import (
    BAUD_VALUES,
    FACTORY_BAUD,
    MODEL_NAMES,
    VOLTAGE_UNIT_V,
    OperatingMode,
    Reg,
    hardware_error_names,
)

log = logging.getLogger(__name__)

__all__ = ["DESCRIPTION", "add_rig_actions", "check_servos", "cmd_check", "cmd_run", "cmd_stop",
           "register_rig"]

BAUDS = tuple(sorted(BAUD_VALUES.values()))
#: Retries of every transaction of ``rig check`` and ``rig stop``.
CHECK_RETRIES = 2
STOP_RETRIES = 3

DESCRIPTION = """\
Drive the winch rig: one Dynamixel servo (XM430-W350 or XL430-W250, Protocol 2.0) per
thread of a plan, over a serial adapter (U2D2). 'check' lists the servos, 'run' folds a
plan within the safety envelope (journaled), 'resume' continues a run that did not finish,
'release' pays out the threads a completed run holds, 'stop' turns every servo's torque off.

exit codes: 0 done, 2 bad input, 4 stopped by a fault, 130 interrupted (winches stopped).
"""

RUN_DESCRIPTION = """\
Run a plan's schedule (stringfold plan PATTERN -o PLAN_DIR) on the winches. Winch k of the
schedule (thread Lk of a per-loop plan) is reeled by the k-th servo of --servos (default
1..n). The threads must be rigged at the schedule's time 0 (the flat sheet): the present
positions are taken as home.

Before anything moves the whole schedule is checked against the safety envelope (travel
from home, thread speed) and refused if it leaves it; the servos are set to current-based
position mode (XM430; extended position on XL430) with the envelope's current limit and
speed. Then it shows what it will do and asks for confirmation (--yes skips that). During
the run it stops on a hardware error, a winch off its command for too long (snag or stall),
repeated communication failures, a servo that rebooted or a lost serial port; every
stop, also Ctrl-C, holds each servo where it is and turns its torque off (tension
released). A completed run ends HOLDING the final lengths (torque on, current limited by
the envelope) until 'stringfold rig release' pays the threads out slowly (or
--release-at-end: torque off at once).

Every run is journaled as it goes (--journal FILE, default ./stringfold-runs.sqlite: every
control cycle, committed at least every 0.25 s; see 'stringfold runs'). A run of the same
rig (port and servos) that did not finish, or that is holding its threads, stops a new run:
continue it with 'stringfold rig resume RUN', or unrig the sheet and pass --abandon RUN.
"""

RUN_EPILOG = """\
rig.json (--config; every field optional, options on the command line win):
  {"port": "/dev/ttyUSB0", "baud": 57600, "servos": [1, 2, 3],
   "spool_radius_mm": 10.0,            (or a list, one per winch)
   "reel_in_positive": true,           (or a list: increasing ticks reel in)
   "control_hz": 100,
   "journal": "stringfold-runs.sqlite", (relative to the file's folder)
   "calibration": "calibration/",      (the fits of 'stringfold calibrate spool|tension')
   "envelope": {"max_reel_mm": 200, "max_payout_mm": 5, "max_speed_mm_s": 10,
                "max_tension_n": 15,   (the current limit is derived from it)
                "min_spool_radius_mm": 3, "max_spool_radius_mm": 60,
                "max_spool_turns": 20},
   "monitor": {"tracking_tolerance_mm": 3, "tracking_grace_s": 0.5,
               "max_comm_failures": 5, "num_retry": 2, "watchdog_s": 1.0},
   "slack": {"max_mm": 30, "speed_mm_s": 2, "taut_tension_n": 0.3}}
  (every key: rig/rig_config.py)

examples:
  stringfold rig check --port /dev/ttyUSB0 --servos 1-5
  stringfold rig run plan-dir --port /dev/ttyUSB0 --servos 1,2,3,4,5 --log run.csv
  stringfold rig run plan-dir --config rig.json --speed-scale 0.5 --yes
  stringfold rig stop --port /dev/ttyUSB0 --servos 1-5
  stringfold rig resume 7 --yes                 (after a crash: continue run 7)
  stringfold rig release --port /dev/ttyUSB0 --rate 1
  stringfold runs list
"""


def _ids_type(text: str) -> list[int]:
    ids: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if not part:
                continue
            lo, _, hi = part.partition("-")
            for i in range(int(lo), int(hi or lo) + 1):
                if not 0 <= i <= 252:
                    raise argparse.ArgumentTypeError(f"servo ID {i} outside 0..252")
                if i in ids:
                    raise argparse.ArgumentTypeError(f"servo ID {i} given twice")
                ids.append(i)
    except ValueError as exc:
        if isinstance(exc, argparse.ArgumentTypeError):
            raise
        raise argparse.ArgumentTypeError(f"expected IDs like 1,2,3 or 1-4, got {text!r}") from None
    if not ids:
        raise argparse.ArgumentTypeError("no servo IDs given")
    return ids


def _baud_type(text: str) -> int:
    try:
        bps = int(text)
    except ValueError:
        bps = -1
    if bps not in BAUDS:
        raise argparse.ArgumentTypeError(f"{text!r} is not a Dynamixel baud rate: "
                                         + ", ".join(map(str, BAUDS)))
    return bps


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def _port_args(p: argparse.ArgumentParser, *, required: bool = True, servos_required=True) -> None:
    p.add_argument("--port", required=required, metavar="DEV",
                   help="serial device of the adapter, e.g. /dev/ttyUSB0 (or the pty printed "
                   "by 'stringfold sim-bus')")
    p.add_argument("--servos", type=_ids_type, required=servos_required, metavar="IDS",
                   help="servo IDs, e.g. 1,2,3 or 1-4")
    p.add_argument("--baud", type=_baud_type, default=None, metavar="BPS",
                   help=f"line speed in bit/s, the servos' Baud Rate (default {FACTORY_BAUD}, the "
                   "factory setting)")


def _journal_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--journal", type=Path, metavar="FILE",
                   help="the run journal, SQLite (default: rig.json's \"journal\", else "
                   "./stringfold-runs.sqlite)")


def add_rig_actions(p: argparse.ArgumentParser) -> None:
    """Add the ``check``, ``run``, ``stop``, ``resume`` and ``release`` actions to ``p``."""
    sub = p.add_subparsers(dest="rig_action", metavar="ACTION", required=True)
    fmt = argparse.RawDescriptionHelpFormatter

    c = sub.add_parser("check", help="ping the servos and show their state",
                       formatter_class=fmt, description=(
                           "Ping each servo and show a table: model, firmware, operating mode, "
                           "torque, hardware error status, input voltage, temperature.\n"
                           "Exit 0 when every servo answers without a hardware error, 4 "
                           "otherwise, 2 when the port cannot be opened."))
    _port_args(c)
    _journal_arg(c)
    c.add_argument("--json", action="store_true",
                   help="print one JSON object (port, baud, ok, every servo's state, the "
                        "journal's notes) instead of the table")
    c.set_defaults(func=cmd_check)

    r = sub.add_parser("run", help="fold a plan on the winches (asks first)", formatter_class=fmt,
                       description=RUN_DESCRIPTION, epilog=RUN_EPILOG)
    r.add_argument("plan_dir", type=Path, metavar="PLAN_DIR",
                   help="plan folder written by 'stringfold plan' (plan.json, plan.npz)")
    _port_args(r, required=False, servos_required=False)
    r.add_argument("--config", type=Path, metavar="FILE",
                   help="rig.json: port, servos, spools, envelope, control rate (format below)")
    r.add_argument("--spool-radius", type=_positive, default=None, metavar="MM",
                   help="spool radius of every winch in mm (default 10, or the config's)")
    r.add_argument("--calibration", metavar="DIR", default=None,
                   help="the spool and tension fits of 'stringfold calibrate' (default the "
                   "config's \"calibration\")")
    r.add_argument("--take-up-slack", action="store_true",
                   help="before time 0, reel each thread in at a low current until it is "
                   "taut (rig.json \"slack\"); that is home (journaled)")
    r.add_argument("--speed-scale", type=_positive, default=1.0, metavar="F",
                   help="run the schedule F times as fast (default 1; 0.5 = half speed); "
                   "the envelope's speed limit is checked at that speed")
    r.add_argument("--log", type=Path, metavar="FILE",
                   help="write the run (commanded and present thread per winch, current) as "
                   "CSV")
    r.add_argument("--yes", action="store_true",
                   help="do not ask for confirmation before moving the winches")
    _journal_arg(r)
    r.add_argument("--abandon", type=int, action="append", metavar="RUN",
                   help="the sheet of unfinished run RUN was unrigged: mark it abandoned and "
                   "start (repeatable)")
    r.add_argument("--release-at-end", action="store_true",
                   help="turn torque off at the end of a completed run (default: hold the "
                   "final lengths until 'rig release')")
    from .run_command import add_priority_arg

    add_priority_arg(r)  # --realtime-priority
    r.set_defaults(func=cmd_run)  # rig/run_command.py

    from .end_hold import add_release_action
    from .run_session import add_resume_action

    add_resume_action(sub, _port_args, _journal_arg, fmt)
    add_release_action(sub, _port_args, _journal_arg, _positive, fmt)

    s = sub.add_parser("stop", help="turn every servo's torque off now", formatter_class=fmt,
                       description=(
                           "For an operator in a hurry: broadcast Torque Enable = 0 to every "
                           "servo on the bus, then confirm it on each servo of --servos "
                           "(threads go slack).\nExit 0 when every listed servo confirmed, "
                           "4 otherwise."))
    _port_args(s)
    s.set_defaults(func=cmd_stop)


def cmd_run(args: argparse.Namespace) -> int:
    """``rig run`` (:func:`rig.run_command.cmd_run`, imported when it runs)."""
    from .run_command import cmd_run as run

    return run(args)


def register_rig(subparsers) -> argparse.ArgumentParser:
    """Add ``rig`` to the ``stringfold`` CLI (entry point of ``stringfold.commands``)."""
    p = subparsers.add_parser("rig", help="drive the winch rig (check, run, resume, release, "
                              "stop)", description=DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_rig_actions(p)
    from .runs_commands import register_runs

    register_runs(subparsers)  # the rig's journal; a no-op once its own entry point did it
    return p


# ---------------------------------------------------------------------------- check

CHECK_HEAD = ["servo", "model", "firmware", "mode", "torque", "hardware error", "voltage_V",
              "temperature_C"]


def cmd_check(args: argparse.Namespace) -> int:
    """Print a table of the servos' state (``--json``: one object, :func:`check_servos`);
    exit 4 when one is silent or has a hardware error.

    Raises
    ------
    PortError
        The port cannot be opened (exit 2).
    """
    report = check_servos(args)
    if getattr(args, "json", False):
        import json

        print(json.dumps(report, indent=1))
    else:
        rows = [_check_text(s) for s in report["servos"]]
        widths = [max(len(r[i]) for r in rows + [CHECK_HEAD]) for i in range(len(CHECK_HEAD))]
        for r in [CHECK_HEAD] + rows:
            print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
        for line in report["journal"]:
            print(line)
    return EXIT_OK if report["ok"] else EXIT_FAULT


def check_servos(args: argparse.Namespace) -> dict:
    """What ``rig check`` finds, JSON-ready: ``port``, ``baud``, ``ok`` (every servo
    answered without a hardware error), ``servos`` (one object per ID: ``id``, ``reply``,
    ``error`` (why it did not), ``model``, ``model_number``, ``firmware``, ``mode``,
    ``torque``, ``hardware_error`` (the status byte), ``hardware_errors`` (their names),
    ``voltage_v``, ``temperature_c``) and ``journal`` (what the run journal says about
    this rig, lines of text)."""
    from .motors_bus import MotorsBus

    baud = args.baud or FACTORY_BAUD
    with MotorsBus(args.port, args.servos, baud=baud) as bus:
        servos = [_check_servo(bus, sid) for sid in args.servos]
    ok = all(s["reply"] and not s["hardware_error"] for s in servos)
    return {"port": args.port, "baud": baud, "ok": ok, "servos": servos,
            "journal": _journal_notes(args)}


def _journal_notes(args: argparse.Namespace) -> list[str]:
    """What the journal (if there is one) says about this rig's last runs."""
    from .journal import Journal, JournalError
    from .run_session import describe_open_run, ended_without_stop, journal_path

    path = journal_path(args)
    if not path.is_file():
        return []
    try:
        with Journal(path, create=False) as journal:
            dead = ended_without_stop(journal, args.port, args.servos)
            return [f"journal {path}: the last run ended without a stop: "
                    f"{describe_open_run(journal, r)}; 'stringfold rig resume {r['id']}' "
                    "continues it" for r in dead[-1:]]
    except JournalError as exc:
        return [f"journal: {exc}"]


def _check_servo(bus, sid: int) -> dict:
    """One servo's state, or why it did not answer."""
    def read(reg):
        return bus.read(reg, sid, num_retry=CHECK_RETRIES, allow_alert=True)

    try:
        model = bus.ping(sid, num_retry=CHECK_RETRIES)
        fw, mode, torque, hw, volts, temp = (read(reg) for reg in (
            Reg.FIRMWARE_VERSION, Reg.OPERATING_MODE, Reg.TORQUE_ENABLE,
            Reg.HARDWARE_ERROR_STATUS, Reg.PRESENT_INPUT_VOLTAGE, Reg.PRESENT_TEMPERATURE))
    except RigError as exc:
        return {"id": sid, "reply": False, "error": str(exc), "model": None,
                "model_number": None, "firmware": None, "mode": None, "torque": None,
                "hardware_error": None, "hardware_errors": [], "voltage_v": None,
                "temperature_c": None}
    try:
        mode_name = OperatingMode(mode).name.lower().replace("_", "-")
    except ValueError:
        mode_name = str(mode)
    return {"id": sid, "reply": True, "error": None,
            "model": MODEL_NAMES.get(model, str(model)), "model_number": int(model),
            "firmware": int(fw), "mode": mode_name, "torque": bool(torque),
            "hardware_error": int(hw), "hardware_errors": list(hardware_error_names(hw)),
            "voltage_v": round(volts * VOLTAGE_UNIT_V, 1), "temperature_c": int(temp)}


def _check_text(s: dict) -> list[str]:
    """A servo's row of the ``rig check`` table."""
    if not s["reply"]:
        return [str(s["id"]), "no reply", "", "", "", s["error"], "", ""]
    hw = s["hardware_error"]
    hw_text = "none" if not hw else f"0x{hw:02x} " + ",".join(s["hardware_errors"])
    return [str(s["id"]), s["model"], str(s["firmware"]), s["mode"],
            "on" if s["torque"] else "off", hw_text, f"{s['voltage_v']:.1f}",
            str(s["temperature_c"])]


# ---------------------------------------------------------------------------- stop

def cmd_stop(args: argparse.Namespace) -> int:
    """Broadcast torque off, then confirm it servo by servo.

    Raises
    ------
    PortError
        The port cannot be opened (exit 2).
    RigError
        A servo did not confirm torque off (exit 4).
    """
    from .motors_bus import MotorsBus

    missing = []
    with MotorsBus(args.port, args.servos, baud=args.baud or FACTORY_BAUD) as bus:
        try:
            bus.broadcast_write(Reg.TORQUE_ENABLE, 0)
        except RigError as exc:
            log.warning("broadcast torque off failed: %s", exc)
        for sid in args.servos:
            try:
                bus.write(Reg.TORQUE_ENABLE, sid, 0, num_retry=STOP_RETRIES, allow_alert=True)
                print(f"servo {sid}: torque off")
            except RigError as exc:
                print(f"servo {sid}: NOT REACHED ({exc})")
                missing.append(sid)
    if missing:
        raise RigError(f"servos {missing} did not confirm torque off: cut their power")
    return EXIT_OK
