"""``stringfold calibrate``: spools, thread tension and (with the camera modules) the
camera and the sheet's markers.

Each sub-command writes one JSON file (units inside) through a temporary name, so an
interrupted calibration leaves nothing half-written; the winch procedures leave the servo
torque-off however they end.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

log = logging.getLogger(__name__)

__all__ = ["register_calibrate"]


def _floats(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one number")
    return values


def _write_json(path: Path, doc: dict) -> None:
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    tmp.replace(path)


def _ask_number(question: str) -> float:
    while True:
        answer = input(question).strip()
        try:
            return float(answer)
        except ValueError:
            print(f"  not a number: {answer!r}", file=sys.stderr)


def _bus(args):
    from rig.motors_bus import MotorsBus

    return MotorsBus(args.port, [args.servo], baud=args.baud).connect()


def _guarded(run):
    """Run a procedure; rig faults and bad measurements end in a message and status 2."""
    from rig.errors import RigError

    def wrapped(args) -> int:
        try:
            return run(args)
        except (RigError, ValueError, TimeoutError) as exc:
            print(f"stringfold calibrate {args.what}: error: {exc}", file=sys.stderr)
            return 2

    return wrapped


def cmd_spool(args) -> int:
    from .winch_calibration import calibrate_spool

    print(f"Mark the thread where it leaves the spool of servo {args.servo}. The winch reels "
          f"in to {', '.join(f'{n:g}' for n in args.turns)} turns; after each, measure how "
          "far the mark moved (mm).", file=sys.stderr)
    bus = _bus(args)
    try:
        fit = calibrate_spool(bus, args.servo, args.turns,
                              lambda n: _ask_number(f"  reeled in after {n:g} turns (mm): "),
                              reel_in_positive=not args.reverse)
    finally:
        bus.disconnect()
    doc = {"servo": args.servo, **fit.to_dict()}
    _write_json(Path(args.output), doc)
    print(f"spool of servo {args.servo}: radius {fit.radius_mm:.3f} mm, build-up "
          f"{fit.growth_mm_per_turn:.4f} mm/turn, fit residual {fit.rms_mm:.2f} mm; wrote "
          f"{args.output}")
    return 0


def cmd_tension(args) -> int:
    from .winch_calibration import calibrate_tension

    bus = _bus(args)
    try:
        fit = calibrate_tension(
            bus, args.servo, args.masses, args.radius,
            lambda m: input(f"  hang {m:g} kg on the thread of servo {args.servo}, let it "
                            "settle, press Enter "),
            reel_in_positive=not args.reverse)
    finally:
        bus.disconnect()
    doc = {"servo": args.servo, **fit.to_dict()}
    _write_json(Path(args.output), doc)
    print(f"servo {args.servo}: {fit.kt_nm_per_a:.3f} N m/A, holding {1000 * fit.i0_a:.1f} mA, "
          f"residual {fit.rms_n:.3f} N; wrote {args.output}")
    return 0


def _add_winch_arguments(p) -> None:
    p.add_argument("--port", required=True, metavar="DEV", help="serial device of the bus")
    p.add_argument("--servo", type=int, required=True, metavar="ID", help="the winch's servo ID")
    p.add_argument("--baud", type=int, default=57600, metavar="BPS",
                   help="line speed (default %(default)s)")
    p.add_argument("--reverse", action="store_true",
                   help="negative shaft angles reel in on this winch")


def register_calibrate(sub) -> None:
    """Add ``stringfold calibrate`` (entry point of ``stringfold.commands``)."""
    p = sub.add_parser("calibrate", help="calibrate spools, thread tension, camera and markers",
                       description="Calibration of the rig: each sub-command writes a JSON "
                                   "file the rig and the tracker read.")
    cs = p.add_subparsers(dest="what", metavar="WHAT", required=True)
    s = cs.add_parser("spool", help="spool radius and thread build-up of one winch",
                      description="Reel in whole turns and type how much thread each reeled "
                                  "in; fits the spool radius and how it grows as thread winds "
                                  "on (mm per turn). The servo is torque-off at the end.")
    _add_winch_arguments(s)
    s.add_argument("--turns", type=_floats, default=[1.0, 2.0, 4.0, 8.0], metavar="N,N,...",
                   help="cumulative turns to measure at (default 1,2,4,8)")
    s.add_argument("-o", "--output", default="spool.json", metavar="FILE",
                   help="where to write the fit (default %(default)s)")
    s.set_defaults(func=_guarded(cmd_spool))
    t = cs.add_parser("tension", help="thread tension from motor current, with known weights",
                      description="Hold the thread, hang each mass on it and read Present "
                                  "Current; fits the torque constant seen at the spool and the "
                                  "holding current, so the rig can read tension while it "
                                  "folds. The servo is torque-off at the end.")
    _add_winch_arguments(t)
    t.add_argument("--masses", type=_floats, default=[0.0, 0.1, 0.2, 0.5], metavar="KG,...",
                   help="masses to hang, kg (default 0,0.1,0.2,0.5)")
    t.add_argument("--radius", type=float, required=True, metavar="MM",
                   help="spool radius (from 'calibrate spool')")
    t.add_argument("-o", "--output", default="tension.json", metavar="FILE",
                   help="where to write the fit (default %(default)s)")
    t.set_defaults(func=_guarded(cmd_tension))
