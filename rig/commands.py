"""The ``stringfold rig`` command: check, run and stop the winch rig.

``register_rig(subparsers)`` adds ``rig`` with three actions (entry point of the
``stringfold.commands`` group); ``python -m stringfold.rig ACTION ...`` is the same without the
``stringfold`` front end.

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
import sys
from pathlib import Path

import numpy as np

from stringfold.planner import EXIT_FAULT, EXIT_OK

from .errors import EnvelopeError, RigError, RigInputError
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

__all__ = ["DESCRIPTION", "add_rig_actions", "cmd_check", "cmd_run", "cmd_stop", "register_rig"]

BAUDS = tuple(sorted(BAUD_VALUES.values()))
#: Retries of every transaction of ``rig check`` and ``rig stop``.
CHECK_RETRIES = 2
STOP_RETRIES = 3

DESCRIPTION = """\
Drive the winch rig: one Dynamixel servo (XM430-W350 or XL430-W250, Protocol 2.0) per
thread of a plan, over a serial adapter (U2D2). 'check' lists the servos, 'run' folds a
plan within the safety envelope, 'stop' turns every servo's torque off.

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
repeated communication failures or a servo that rebooted; every stop, also Ctrl-C, holds
each servo where it is and turns its torque off (tension released).
"""

RUN_EPILOG = """\
rig.json (--config; every field optional, options on the command line win):
  {"port": "/dev/ttyUSB0", "baud": 57600, "servos": [1, 2, 3],
   "spool_radius_mm": 10.0,            (or a list, one per winch)
   "reel_in_positive": true,           (or a list: increasing ticks reel in)
   "control_hz": 100,
   "envelope": {"max_reel_mm": 200, "max_payout_mm": 5, "max_speed_mm_s": 10,
                "current_limit_ma": 1000},
   "monitor": {"tracking_tolerance_mm": 3, "tracking_grace_s": 0.5,
               "max_comm_failures": 5, "num_retry": 2, "watchdog_s": 1.0}}

examples:
  stringfold rig check --port /dev/ttyUSB0 --servos 1-5
  stringfold rig run plan-dir --port /dev/ttyUSB0 --servos 1,2,3,4,5 --log run.csv
  stringfold rig run plan-dir --config rig.json --speed-scale 0.5 --yes
  stringfold rig stop --port /dev/ttyUSB0 --servos 1-5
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


def add_rig_actions(p: argparse.ArgumentParser) -> None:
    """Add the ``check``, ``run`` and ``stop`` actions to ``p``."""
    sub = p.add_subparsers(dest="rig_action", metavar="ACTION", required=True)
    fmt = argparse.RawDescriptionHelpFormatter

    c = sub.add_parser("check", help="ping the servos and show their state",
                       formatter_class=fmt, description=(
                           "Ping each servo and show a table: model, firmware, operating mode, "
                           "torque, hardware error status, input voltage, temperature.\n"
                           "Exit 0 when every servo answers without a hardware error, 4 "
                           "otherwise, 2 when the port cannot be opened."))
    _port_args(c)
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
    r.add_argument("--speed-scale", type=_positive, default=1.0, metavar="F",
                   help="run the schedule F times as fast (default 1; 0.5 = half speed); "
                   "the envelope's speed limit is checked at that speed")
    r.add_argument("--log", type=Path, metavar="FILE",
                   help="write the run (commanded and present thread per winch, current) as "
                   "CSV")
    r.add_argument("--yes", action="store_true",
                   help="do not ask for confirmation before moving the winches")
    r.set_defaults(func=cmd_run)

    s = sub.add_parser("stop", help="turn every servo's torque off now", formatter_class=fmt,
                       description=(
                           "For an operator in a hurry: broadcast Torque Enable = 0 to every "
                           "servo on the bus, then confirm it on each servo of --servos "
                           "(threads go slack).\nExit 0 when every listed servo confirmed, "
                           "4 otherwise."))
    _port_args(s)
    s.set_defaults(func=cmd_stop)


def register_rig(subparsers) -> argparse.ArgumentParser:
    """Add ``rig`` to the ``stringfold`` CLI (entry point of ``stringfold.commands``)."""
    p = subparsers.add_parser("rig", help="drive the winch rig (check, run, stop)",
                              description=DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_rig_actions(p)
    return p


# ---------------------------------------------------------------------------- check

CHECK_HEAD = ["servo", "model", "firmware", "mode", "torque", "hardware error", "voltage_V",
              "temperature_C"]


def cmd_check(args: argparse.Namespace) -> int:
    """Print a table of the servos' state; exit 4 when one is silent or has a hardware error.

    Raises
    ------
    PortError
        The port cannot be opened (exit 2).
    """
    from .motors_bus import MotorsBus

    rows = []
    bad = False
    with MotorsBus(args.port, args.servos, baud=args.baud or FACTORY_BAUD) as bus:
        for sid in args.servos:
            row, fault = _check_row(bus, sid)
            rows.append(row)
            bad |= fault
    widths = [max(len(r[i]) for r in rows + [CHECK_HEAD]) for i in range(len(CHECK_HEAD))]
    for r in [CHECK_HEAD] + rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    return EXIT_FAULT if bad else EXIT_OK


def _check_row(bus, sid: int) -> tuple[list[str], bool]:
    """One servo's row of the table, and whether it is at fault."""
    def read(reg):
        return bus.read(reg, sid, num_retry=CHECK_RETRIES, allow_alert=True)

    try:
        model = bus.ping(sid, num_retry=CHECK_RETRIES)
        fw, mode, torque, hw, volts, temp = (read(reg) for reg in (
            Reg.FIRMWARE_VERSION, Reg.OPERATING_MODE, Reg.TORQUE_ENABLE,
            Reg.HARDWARE_ERROR_STATUS, Reg.PRESENT_INPUT_VOLTAGE, Reg.PRESENT_TEMPERATURE))
    except RigError as exc:
        return [str(sid), "no reply", "", "", "", str(exc), "", ""], True
    try:
        mode_name = OperatingMode(mode).name.lower().replace("_", "-")
    except ValueError:
        mode_name = str(mode)
    hw_text = "none" if not hw else f"0x{hw:02x} " + ",".join(hardware_error_names(hw))
    return [str(sid), MODEL_NAMES.get(model, str(model)), str(fw), mode_name,
            "on" if torque else "off", hw_text, f"{volts * VOLTAGE_UNIT_V:.1f}", str(temp)], bool(hw)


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


# ---------------------------------------------------------------------------- run

def _summary(record, sched, winches, reel, names, cfg, speed_scale) -> str:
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


def _configure(args: argparse.Namespace, sched, names):
    """The config with the command line's overrides, the winches and the checked reel.

    Raises
    ------
    RigInputError
        A bad config, no port, servos that do not fit the schedule, or a schedule that
        leaves the envelope.
    """
    from .rig_config import RigConfig, load_config

    cfg = load_config(args.config) if args.config is not None else RigConfig()
    cfg = cfg.with_overrides(port=args.port, baud=args.baud, servos=args.servos,
                             spool_radius_mm=args.spool_radius)
    if not cfg.port:
        raise RigInputError("no serial port: give --port DEV or \"port\" in --config")
    winches = cfg.winches(int(np.max(sched.winch)) + 1)
    try:
        reel = cfg.envelope.check(sched, winches, loop_names=names, speed_scale=args.speed_scale)
    except EnvelopeError as exc:
        raise RigInputError(f"the schedule leaves the safety envelope, nothing moved: {exc}"
                            ) from exc
    return cfg, winches, reel


def _confirmed() -> bool:
    if not sys.stdin.isatty():
        raise RigInputError("not asking for confirmation on a non-terminal: pass --yes")
    answer = input("Threads rigged at the flat sheet and the area clear? Start [y/N] ")
    return answer.strip().lower() in ("y", "yes")


def _fold(runner, sched, speed_scale: float, names):
    """Prepare, home and run with a progress bar; the run's :class:`RunLog`."""
    runner.prepare()
    runner.home()
    from tqdm import tqdm

    duration = float(sched.time_s[-1] - sched.time_s[0]) / speed_scale
    with tqdm(total=round(duration, 1), unit="s", desc="fold", file=sys.stderr,
              bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s") as bar:
        def progress(elapsed, total):
            bar.n = round(elapsed, 1)
            bar.refresh()

        return runner.run(sched, progress=progress, speed_scale=speed_scale, loop_names=names)


def _after_run(run_log, log_path: Path | None) -> None:
    """Write the run's log (``--log``) and shout about servos left with torque on."""
    if run_log is None:
        return
    if log_path is not None:
        from stringfold.planner import write_text_atomic

        try:
            write_text_atomic(log_path, run_log.to_csv())
            print(f"log: {log_path}", file=sys.stderr)
        except OSError as exc:
            print(f"rig run: could not write the log {log_path}: {exc}", file=sys.stderr)
    if run_log.unreachable:
        print(f"rig run: WARNING: servos {run_log.unreachable} could not be reached "
              "to turn torque off: cut their power", file=sys.stderr)


def cmd_run(args: argparse.Namespace) -> int:
    """Check, confirm, then fold the plan on the winches; always ends torque-off.

    Raises
    ------
    StringfoldError
        A bad plan, config or port (exit 2), or a fault that stopped the run (exit 4).
    KeyboardInterrupt
        After the winches were held and their torque turned off (exit 130).
    """
    from stringfold.planner import read_plan

    from .fold_runner import FoldRunner
    from .motors_bus import MotorsBus

    record = read_plan(args.plan_dir)
    sched = record.schedule
    names = list(record.doc["schedule"].get("loops") or
                 [f"L{q + 1}" for q in range(len(sched.winch))])
    cfg, winches, reel = _configure(args, sched, names)
    print(_summary(record, sched, winches, reel, names, cfg, args.speed_scale), flush=True)
    if not args.yes and not _confirmed():
        print("not started")
        return EXIT_OK
    bus = MotorsBus(cfg.port, [w.servo_id for w in winches], baud=cfg.baud)
    runner = FoldRunner(bus, winches, cfg.envelope, control_hz=cfg.control_hz,
                        num_retry=cfg.num_retry, max_comm_failures=cfg.max_comm_failures,
                        tracking_tolerance_mm=cfg.tracking_tolerance_mm,
                        tracking_grace_s=cfg.tracking_grace_s, watchdog_s=cfg.watchdog_s)
    bus.connect()
    try:
        result = _fold(runner, sched, args.speed_scale, names)
    finally:
        if runner.homed:  # stopped between homing and the run: the run's own stop did not happen
            runner.safe_stop()
        bus.disconnect()
        _after_run(runner.last_log, args.log)
    err = result.max_tracking_error_mm
    print(f"done: {len(result.time_s)} cycles, largest tracking error "
          f"{np.max(err):.2f} mm (per winch: {', '.join(f'{e:.2f}' for e in err)}); "
          "torque off")
    return EXIT_OK
