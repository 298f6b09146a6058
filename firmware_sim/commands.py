"""The ``sim-bus`` sub-command: serve emulated servos on a pseudo-terminal.

``stringfold sim-bus --servos 1,2,3`` (or ``python -m stringfold.firmware_sim --servos 1,2,3``) prints
the device path on its first line, then serves until SIGINT or SIGTERM.

``--plan DIR`` calls ``firmware_sim.winch_plant.plant_from_plan(DIR, servo_ids)`` for the
plant (a :class:`firmware_sim.plant.Plant`), run in its own process
(:class:`firmware_sim.plant_process.ProcessPlant`: the sheet's computation never delays a
reply; a ``kill -9`` of this process ends it too) and asked for its last snapshot on exit
(``--record``). Bad input (an option out of range, a plan
that cannot be read, a malformed ``--faults`` file, a ``--link`` that is not a symlink)
raises an :class:`~stringfold.planner.errors.InputError`, which
:func:`stringfold.planner.run_command` turns into one line on stderr and exit 2.
"""
from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading
from pathlib import Path

from stringfold.planner import InputError, StringfoldError, configure_logging, run_command

from .bus import SimBus
from .control_table import BAUD_RATES, Model, baud_value_of, parse_model
from .faults import FaultSchedule
from .hanging_load import LOAD_HELP, HangingMassPlant, parse_hanging_load, serve_mass_changes
from .motor_model import OVERLOAD_TRIP_S
from .plant import NoLoadPlant, Plant
from .plant_process import PlantProcessError
from .servo import Servo

log = logging.getLogger(__name__)

DESCRIPTION = """\
Emulate a bus of Dynamixel Protocol 2.0 servos (XM430-W350 or XL430-W250) on a
pseudo-terminal. Any program that opens a serial device talks to it unmodified, e.g.
dynamixel_sdk's PortHandler('/dev/pts/N'). The first line printed is the device path;
then the bus serves until interrupted (Ctrl-C, SIGTERM), and removes its --link.

The servos keep their control tables (EEPROM writable with torque off only, limits,
errors), move on a clock with velocity-based profiles, answer after their Return Delay
Time and at the wire speed of the baud rate; a servo whose Baud Rate register differs from
the client's line speed does not answer. Without --plan or --load the shafts turn freely
(no load: Present Current reads 0 mA whatever hangs on the thread). With --load
hanging:GRAMS a mass hangs from every spool (a tension calibration rehearsal); sim-bus
then reads new masses from its standard input (run it in a terminal of its own, or feed it
a pipe: a background job reading its terminal is stopped by the shell).
"""

EPILOG = f"""\
fault scenario (--faults FILE, JSON; times in seconds since start, "servo" = initial ID):
  {{"seed": 7,
   "comms": [{{"servos": "all", "from_s": 0, "until_s": null, "drop_rate": 0.01,
              "corrupt_rate": 0.01, "delay_rate": 0.1, "delay_ms": 5}}],
   "events": [{{"type": "unplug", "servo": 2, "at_s": 5, "duration_s": 3}},
              {{"type": "overload", "servo": 1, "at_s": 10}},
              {{"type": "overheat", "servo": 1, "at_s": 12, "temperature_c": 85}},
              {{"type": "input_voltage", "servo": 3, "at_s": 15, "voltage_v": 9,
               "duration_s": 2}},
              {{"type": "hardware_error", "servo": 1, "at_s": 1, "bits": 8}},
              {{"type": "broken_thread", "servo": 1, "at_s": 20}},
              {{"type": "snag", "servo": 2, "at_s": 22, "duration_s": 1.5}}]}}
  (broken_thread and snag act through the --plan winch plant.) Overload trips after
  {OVERLOAD_TRIP_S:g} s of a load above the torque the current limit allows.

examples:
  stringfold sim-bus --servos 1,2,3,4 --baud 1000000
  stringfold sim-bus --servos 1 --model xl430-w250 --link /tmp/ttyDXL
  python -m stringfold.firmware_sim --servos 1,2 --faults faults.json
  stringfold sim-bus --servos 1-7 --baud 1000000 --plan plan-dir --record dry-run.json
  stringfold sim-bus --servos 1-5 --baud 1000000 --plan plan-dir --slack-mm 3 --material aluminium-0.3mm
  stringfold sim-bus --servos 1 --load hanging:0 --spool-radius 10 --link /tmp/ttyDXL
    (then 'stringfold calibrate tension --port /tmp/ttyDXL --servo 1 --radius 10' in
    another terminal; at each of its prompts type the grams it asks for here, e.g. 100)
"""


def _parse_ids(text: str) -> list[int]:
    ids: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if "-" in part:
            lo, hi = part.split("-", 1)
            rng = range(int(lo), int(hi) + 1)
        else:
            rng = range(int(part), int(part) + 1)
        for i in rng:
            if not 0 <= i <= 252:
                raise argparse.ArgumentTypeError(f"servo ID {i} outside 0..252")
            if i in ids:
                raise argparse.ArgumentTypeError(f"servo ID {i} given twice")
            ids.append(i)
    if not ids:
        raise argparse.ArgumentTypeError("no servo IDs given")
    return ids


def _ids_type(text: str) -> list[int]:
    try:
        return _parse_ids(text)
    except ValueError as exc:
        if isinstance(exc, argparse.ArgumentTypeError):
            raise
        raise argparse.ArgumentTypeError(f"expected IDs like 1,2,3 or 1-4, got {text!r}")


def _model_type(text: str) -> Model:
    try:
        return parse_model(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _baud_type(text: str) -> int:
    try:
        bps = int(text)
        baud_value_of(bps)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return bps


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``sim-bus`` (shared by ``python -m stringfold.firmware_sim``)."""
    p.add_argument("--servos", type=_ids_type, required=True, metavar="IDS",
                   help="servo IDs on the bus, e.g. 1,2,3 or 1-4")
    p.add_argument("--model", type=_model_type, default=Model.XM430_W350,
                   metavar="MODEL", help="servo model: " + " or ".join(m.value for m in Model)
                   + " (default xm430-w350)")
    p.add_argument("--baud", type=_baud_type, default=57600, metavar="BPS",
                   help="the servos' baud rate (Baud Rate register) in bit/s: "
                   + ", ".join(str(r) for r in BAUD_RATES.values()) + " (default 57600, "
                   "the factory setting); the client must open the port at the same speed")
    p.add_argument("--return-delay", type=int, default=None, metavar="N",
                   help="Return Delay Time register of every servo, 2 us units, 0..254 "
                   "(default: the factory 250 = 500 us)")
    p.add_argument("--plan", type=Path, metavar="DIR",
                   help="a plan directory (stringfold plan): servo k (in --servos order) "
                   "becomes the winch of thread Lk, reeling it against the plan's simulated "
                   "sheet (a dry run of the fold); threads without a servo stay slack")
    p.add_argument("--load", metavar="hanging:GRAMS",
                   help=LOAD_HELP.replace("%", "%%"))
    p.add_argument("--spool-radius", type=float, default=10.0, metavar="MM",
                   help="with --plan or --load: spool radius of every winch (default "
                   "%(default)s mm; positive shaft angles reel in)")
    p.add_argument("--slack-mm", type=float, default=0.0, metavar="MM",
                   help="with --plan: every thread hangs this much slack at the start and "
                   "pulls nothing until its winch has reeled it in (default 0: rigged taut)")
    p.add_argument("--material", metavar="NAME",
                   help="with --plan: the sheet's material (sets the thread tensions in N and "
                   "so the servos' current), e.g. paper-80gsm, paper-160gsm, paper-300gsm, "
                   "aluminium-0.1mm, aluminium-0.3mm (default: the plan's)")
    p.add_argument("--record", type=Path, metavar="FILE",
                   help="with --plan: on exit write the dry run as JSON: per winch the "
                   "thread reeled in from the schedule's time 0 (reeled_mm, after any slack), "
                   "the slack taken up, the tension and peak tension in N; the plan's reel "
                   "(schedule_reel_mm) and the distance of the simulated sheet from the plan's "
                   "final target")
    p.add_argument("--faults", type=Path, metavar="FILE",
                   help="fault scenario, JSON (format below)")
    p.add_argument("--link", type=Path, metavar="PATH",
                   help="also make a symlink PATH -> the pty (e.g. /tmp/ttyUSB0); an "
                   "existing symlink is replaced, any other file is refused; removed on exit")


def register_sim_bus(subparsers) -> argparse.ArgumentParser:
    """Add ``sim-bus`` to the ``stringfold`` CLI (entry point of ``stringfold.commands``)."""
    p = subparsers.add_parser(
        "sim-bus", help="emulate Dynamixel servos on a pseudo-terminal",
        description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=run_sim_bus)
    return p


def _plant(args: argparse.Namespace) -> Plant:
    """The plant of ``--plan`` (winches), of ``--load`` (hanging masses), or no load."""
    if args.load is not None:
        if args.plan is not None:
            raise InputError("--load and --plan exclude each other (the plan's threads are "
                             "the load)")
        if args.record is not None or args.slack_mm or args.material is not None:
            raise InputError("--record, --slack-mm and --material need --plan, not --load")
        if not args.spool_radius > 0:
            raise InputError(f"--spool-radius must be positive, got {args.spool_radius}")
        try:
            grams = parse_hanging_load(args.load, args.servos)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        return HangingMassPlant(grams, args.spool_radius)
    if args.plan is None:
        if args.record is not None:
            raise InputError("--record needs --plan (it records the simulated sheet)")
        if args.slack_mm or args.material is not None:
            raise InputError("--slack-mm and --material need --plan (they are the sheet's)")
        return NoLoadPlant()
    from .winch_plant import WinchSettings, plant_from_plan

    if not args.spool_radius > 0:
        raise InputError(f"--spool-radius must be positive, got {args.spool_radius}")
    if not (args.slack_mm >= 0 and math.isfinite(args.slack_mm)):
        raise InputError(f"--slack-mm must be 0 or more, got {args.slack_mm}")
    try:
        return plant_from_plan(args.plan, args.servos,
                               WinchSettings(spool_radius_mm=args.spool_radius,
                                             slack_mm=args.slack_mm, material=args.material,
                                             equilibrium=True))
    except (OSError, ValueError) as exc:
        raise InputError(f"--plan {args.plan}: {exc}") from exc


def run_sim_bus(args: argparse.Namespace) -> int:
    """Serve until SIGINT/SIGTERM; 0 on a clean stop.

    Raises
    ------
    InputError
        Bad input, found before the bus serves (exit 2 through ``run_command``).
    """
    if args.return_delay is not None and not 0 <= args.return_delay <= 254:
        raise InputError(f"--return-delay {args.return_delay} outside 0..254")
    plant = _plant(args)
    faults = FaultSchedule.from_file(args.faults) if args.faults is not None else None
    servos = [Servo(i, args.model, baud_rate=baud_value_of(args.baud),
                    return_delay=args.return_delay) for i in args.servos]
    # the winch plant's sheet is CPU-heavy: in its own process, it never holds the
    # interpreter the replies need (issue 11); the no-load plant stays in process. The
    # serving threads ask for priority over ordinary work, as a servo's firmware has it.
    bus = SimBus(servos, plant=plant, faults=faults, link=args.link,
                 plant_process=args.plan is not None, reply_priority=True)
    try:
        bus.start()
    except StringfoldError:
        raise
    except OSError as exc:  # e.g. --link in a folder that does not exist
        raise InputError(str(exc)) from exc
    stop = threading.Event()
    previous = {}

    def on_signal(signum, frame):
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, on_signal)
        except ValueError:  # not the main thread
            pass
    try:
        print(bus.device_path, flush=True)
        if args.link is not None:
            print(f"linked {args.link} -> {bus.device_path}", file=sys.stderr, flush=True)
        if isinstance(plant, HangingMassPlant):
            print("sim-bus: hanging " + ", ".join(
                f"servo {i} {g:g} g" for i, g in sorted(plant.grams.items()))
                + f" on {plant.spool_radius_mm:g} mm spools; type GRAMS or ID=GRAMS and "
                "Enter to hang another mass", file=sys.stderr, flush=True)
            serve_mass_changes(plant, args.servos)
        while not stop.wait(0.5):
            pass
    finally:
        bus.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if args.plan is not None:
        try:
            _report_dry_run(bus.plant, args.record)
        except PlantProcessError as exc:
            log.error("no dry run to report: %s", exc)
            return 1
    return 0


def _report_dry_run(plant, record_path) -> None:
    """One line per winch on stderr, and the JSON file of ``--record``.

    ``plant`` is the bus's: the :class:`~firmware_sim.plant_process.ProcessPlant` of the
    winch plant, ended, holding its last snapshot.
    """
    from .winch_plant import dry_run_summary

    summary = dry_run_summary(plant)
    for w in summary["winches"]:
        took = (f" after taking up {w['slack_taken_up_mm']:.2f} of {w['slack_mm']:.2f} mm "
                "slack" if w["slack_mm"] else "")
        print(f"servo {w['servo']} ({w['loop']}): reeled {w['reeled_mm']:.2f} mm{took}, tension "
              f"{w['tension_n']:.2f} N (peak {w['peak_tension_n']:.2f} N)"
              + (" (slack)" if w["slack"] else ""), file=sys.stderr)
    if "hausdorff_rel_to_final_target" in summary:
        print(f"sheet: {100 * summary['hausdorff_rel_to_final_target']:.2f}% of the diagonal "
              "from the plan's final target", file=sys.stderr)
    if record_path is not None:
        from stringfold.planner import write_json_atomic

        write_json_atomic(record_path, summary)


def main(argv: list[str] | None = None) -> int:
    """``python -m stringfold.firmware_sim``: the same as ``stringfold sim-bus``."""
    prog = "python -m stringfold.firmware_sim"
    p = argparse.ArgumentParser(prog=prog, description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="more log output (-vv for debugging)")
    p.add_argument("-q", "--quiet", action="store_true", help="only errors")
    add_arguments(p)
    args = p.parse_args(argv)
    configure_logging(args.verbose, args.quiet)
    return run_command(prog, run_sim_bus, args)
