"""``stringfold calibrate``: spools, thread tension, the camera and the sheet's markers.

Each sub-command writes one JSON file (units inside) through a temporary name, so an
interrupted calibration leaves nothing half-written; the winch procedures leave the servo
torque-off however they end.

Errors: those of the project's family (:class:`~stringfold.planner.StringfoldError`: a bad
file, measurement or image, :class:`~calibration.errors.CalibrationError`, exit code 2; the
rig's :class:`~stringfold.rig.RigError`, exit 2 for a port that does not open, 4 for a bus
or servo fault) go to the CLI, which prints them and exits with their code. The two other
exceptions a user causes (a spool that does not turn, a file that cannot be written) become
a :class:`~calibration.errors.CalibrationError` with the same message, in
:func:`user_errors_as_calibration_errors`. End of input at a prompt of ``spool`` or
``tension`` is a :class:`CalibrationError` (exit 2), Ctrl-C a
:class:`~calibration.errors.CalibrationInterrupted` (exit 130): one line saying the servo is
torque-off and nothing was written (:func:`_prompts_end_cleanly`). ``track`` exits 3 when
the sheet deviates from the plan (:func:`verdict_line` says by which check and which
markers), 2 for a setup error such as a camera file made for another image size.
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import logging
import sys
from pathlib import Path

from stringfold.planner import EXIT_OK, EXIT_VERDICT, StringfoldError, write_json_atomic

from .errors import CalibrationError, CalibrationInterrupted

log = logging.getLogger(__name__)

__all__ = ["camera_report", "register_calibrate", "user_errors_as_calibration_errors",
           "verdict_line"]


def _floats(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected numbers separated by commas, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one number")
    return values


def _ask_number(question: str) -> float:
    while True:
        answer = input(question).strip()
        if not answer:
            continue
        try:
            return float(answer)
        except ValueError:
            print(f"  not a number: {answer!r}", file=sys.stderr)


def _bus(args):
    from stringfold.rig import MotorsBus

    return MotorsBus(args.port, [args.servo], baud=args.baud).connect()


def user_errors_as_calibration_errors(run):
    """``run(args)`` with the non-stringfold exceptions a user causes as CalibrationError.

    A :class:`TimeoutError` (a spool that does not turn:
    :func:`~calibration.winch_calibration.calibrate_spool`) and an :class:`OSError` (a file
    that cannot be written) are re-raised as :class:`CalibrationError` with the same
    message (exit code 2, as ``calibrate`` has always ended for them); a
    :class:`StringfoldError` passes as it is, and anything else is a bug.
    """

    @functools.wraps(run)
    def wrapped(args) -> int:
        try:
            return run(args)
        except StringfoldError:
            raise
        except OSError as exc:  # TimeoutError is one
            raise CalibrationError(str(exc)) from exc

    return wrapped


@contextlib.contextmanager
def _prompts_end_cleanly(servo_id: int, output):
    """End of input or Ctrl-C at a prompt of a winch procedure: one line, no traceback.

    The procedure's own ``finally`` has turned the servo's torque off by the time this
    sees the exception; nothing was written.
    """
    try:
        yield
    except EOFError:
        print(file=sys.stdout, flush=True)  # end the prompt's line
        raise CalibrationError(
            f"end of input at a prompt (standard input closed): servo {servo_id} is "
            f"torque-off and {output} was not written; run it again on a terminal, or give "
            "one answer per prompt") from None
    except KeyboardInterrupt:
        print(file=sys.stdout, flush=True)
        raise CalibrationInterrupted(
            f"interrupted: servo {servo_id} is torque-off and {output} was not written; run "
            "it again to calibrate") from None


def cmd_spool(args) -> int:
    from .winch_calibration import calibrate_spool

    print(f"Mark the thread where it leaves the spool of servo {args.servo}. The winch reels "
          f"in to {', '.join(f'{n:g}' for n in args.turns)} "
          f"turn{'' if args.turns == [1.0] else 's'}; after each, measure how "
          "far the mark moved (mm).", file=sys.stderr)
    bus = _bus(args)
    try:
        with _prompts_end_cleanly(args.servo, args.output):
            fit = calibrate_spool(bus, args.servo, args.turns,
                                  lambda n: _ask_number(f"  reeled in after {n:g} "
                                                        f"turn{'' if n == 1 else 's'} (mm): "),
                                  reel_in_positive=not args.reverse)
    finally:
        bus.disconnect()
    doc = {"servo": args.servo, **fit.to_dict()}
    write_json_atomic(Path(args.output), doc)
    print(f"spool of servo {args.servo}: radius {fit.radius_mm:.3f} mm, build-up "
          f"{fit.growth_mm_per_turn:.4f} mm/turn, fit residual {fit.rms_mm:.2f} mm; wrote "
          f"{args.output}")
    return EXIT_OK


def cmd_tension(args) -> int:
    from .winch_calibration import calibrate_tension

    bus = _bus(args)
    try:
        with _prompts_end_cleanly(args.servo, args.output):
            fit = calibrate_tension(
                bus, args.servo, args.masses, args.radius,
                lambda m: input(f"  hang {m:g} kg ({1000 * m:g} g) on the thread of servo "
                                f"{args.servo}, let it settle, press Enter "),
                reel_in_positive=not args.reverse)
    finally:
        bus.disconnect()
    doc = {"servo": args.servo, **fit.to_dict()}
    write_json_atomic(Path(args.output), doc)
    print(f"servo {args.servo}: {fit.kt_nm_per_a:.3f} N m/A, holding {1000 * fit.i0_a:.1f} mA, "
          f"residual {fit.rms_n:.3f} N; wrote {args.output}")
    return EXIT_OK


def _board(args):
    from .charuco_calibration import make_charuco_board

    return make_charuco_board(args.squares_x, args.squares_y, args.square, args.marker,
                              args.dictionary)


def cmd_board(args) -> int:
    from .charuco_calibration import write_charuco_board_png

    info = write_charuco_board_png(args.output, _board(args), dpi=args.dpi)
    print(f"wrote {args.output}: {info['size_mm'][0]:.0f} x {info['size_mm'][1]:.0f} mm at "
          f"{args.dpi:g} dpi; print it at 100% and check that a square measures "
          f"{info['square_mm']:g} mm")
    return EXIT_OK


def camera_report(cal) -> list[str]:
    """The lines ``calibrate camera`` prints after its summary: distortion, coverage, the
    held-out check, every view's error and every view dropped with why."""
    lines = [f"  distortion {cal.distortion}" + (f" ({cal.terms_note})" if cal.terms_note
                                                 else "")]
    if cal.coverage is not None:
        lines.append(f"  coverage: {cal.coverage.describe()}")
    if cal.held_out_rms_px is None:
        lines.append("  held-out check: too few views to leave some out")
    else:
        lines.append(f"  held-out check: {cal.held_out_rms_px:.3f} px on "
                     f"{', '.join(cal.held_out)} (left out of a fit on the other views)")
    why = dict(cal.dropped)
    for name, err, n in zip(cal.names, cal.per_image_errors, cal.corners_per_image):
        if name in why:
            lines.append(f"  {name}: dropped: {why[name]}")
        else:
            lines.append(f"  {name}: {err:.3f} px over {n} corners")
    return lines


def cmd_camera(args) -> int:
    from .charuco_calibration import calibrate_charuco
    from .images import load_images

    images = load_images(args.images)
    cal = calibrate_charuco(images, _board(args), names=[str(p) for p in args.images],
                            distortion=args.distortion, strict=args.strict)
    cal.camera.save(args.output)
    used = int(sum(cal.used))
    print(f"camera: fx {cal.camera.fx:.1f} fy {cal.camera.fy:.1f} cx {cal.camera.cx:.1f} "
          f"cy {cal.camera.cy:.1f} px, reprojection {cal.rms_px:.3f} px over {used} of "
          f"{len(images)} views; wrote {args.output}")
    print("\n".join(camera_report(cal)))
    return EXIT_OK


def cmd_markers(args) -> int:
    from .marker_placement import layout_for_plan

    layout = layout_for_plan(args.plan, marker_mm=args.marker_mm, count=args.count)
    out = Path(args.output)
    layout.save(out)
    svg = out.with_suffix(".svg")
    layout.write_layout_svg(svg)
    print(f"{len(layout.ids)} markers of {args.marker_mm:g} mm; wrote {out} and {svg} (print "
          "the SVG at 100% on the sheet, or glue the markers at the positions it shows)")
    return EXIT_OK


def verdict_line(result) -> str:
    """One line: where the sheet is, and which check found a deviation, with its markers."""
    where = f"t = {result.t_est:.3f}"
    if result.mode == "compare":
        where += " (asked" + ("" if result.t_fitted is None
                              else f"; it fits best at t = {result.t_fitted:.3f}") + ")"
    else:
        where += " (fitted)"
    if result.deviation:
        return (f"{result.matched} markers; the sheet DEVIATES from the plan at {where}: "
                + result.reasons())
    position, tilt = result.checks()
    return (f"{result.matched} markers; the sheet follows the plan at {where}: by position "
            f"{position}, rms {100 * result.rms_rel:.2f}%; {tilt}")


def cmd_track(args) -> int:
    import dataclasses

    from .images import load_images
    from .sheet_tracking import SheetTracker

    tracker = SheetTracker(args.camera, args.markers, args.plan, threshold_rel=args.threshold / 100,
                           angle_threshold_deg=args.angle_threshold,
                           progress_tolerance=args.progress_tolerance or None)
    (image,) = load_images([args.image])
    obs = tracker.observe(image)
    result = tracker.match(obs)
    if args.t is not None:
        result = dataclasses.replace(tracker.compare_to(args.t, obs), t_fitted=result.t_est)
    doc = {"image": str(args.image), **result.to_dict()}
    if args.output:
        write_json_atomic(Path(args.output), doc)
    print(verdict_line(result))
    return EXIT_VERDICT if result.deviation else EXIT_OK


def _add_board_arguments(p) -> None:
    g = p.add_argument_group("ChArUco board")
    g.add_argument("--squares-x", type=int, default=7, help="squares across (default 7)")
    g.add_argument("--squares-y", type=int, default=5, help="squares down (default 5)")
    g.add_argument("--square", type=float, default=30.0, metavar="MM",
                   help="square side (default 30 mm)")
    g.add_argument("--marker", type=float, default=22.0, metavar="MM",
                   help="marker side (default 22 mm)")
    g.add_argument("--dictionary", default="DICT_5X5_100", help="ArUco dictionary (default "
                                                                 "DICT_5X5_100)")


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
                       description="Calibration of the rig: each sub-command writes one JSON "
                                   "file. 'stringfold rig run --calibration DIR' (and 'track "
                                   "run') read the spool and tension fits (spool.json, "
                                   "tension.json: one per winch, any names) in DIR; 'calibrate "
                                   "track' and 'track run' read camera.json and markers.json. "
                                   "The board PNG is for printing.")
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
    s.set_defaults(func=user_errors_as_calibration_errors(cmd_spool))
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
    t.set_defaults(func=user_errors_as_calibration_errors(cmd_tension))
    b = cs.add_parser("board", help="a printable ChArUco board for camera calibration",
                      description="Write a PNG of a ChArUco board with its dpi, to print at "
                                  "100% and photograph from 10-20 angles for 'calibrate "
                                  "camera'.")
    _add_board_arguments(b)
    b.add_argument("--dpi", type=float, default=300.0, help="print resolution (default 300)")
    b.add_argument("-o", "--output", default="charuco.png", metavar="FILE",
                   help="PNG to write (default %(default)s)")
    b.set_defaults(func=user_errors_as_calibration_errors(cmd_board))
    c = cs.add_parser("camera", help="camera intrinsics from photos of the ChArUco board",
                      description="Detect the board in each image and calibrate focal "
                                  "lengths, centre and distortion (OpenCV); writes "
                                  "camera.json (schema stringfold.camera/1, pixels). Says how "
                                  "far to trust it: the coverage of the frame by the corners "
                                  "(a warning when low: the image corners are extrapolated), "
                                  "the distortion terms it supports, the error of views left "
                                  "out of a check fit, every view's error and the views "
                                  "dropped, with why.")
    c.add_argument("images", nargs="+", type=Path, metavar="IMAGE", help="photos of the board")
    _add_board_arguments(c)
    c.add_argument("--distortion", default="auto", choices=("auto", "k1", "k1,k2", "k1,k2,k3"),
                   help="radial distortion terms to fit (p1, p2 always); auto: those the "
                        "coverage of the frame supports, k3 only when the corners reach near "
                        "every image corner (default auto)")
    c.add_argument("--strict", action="store_true",
                   help="a coverage too low for the distortion fitted is an error (exit 2), "
                        "not a warning")
    c.add_argument("-o", "--output", default="camera.json", metavar="FILE",
                   help="where to write the camera (default %(default)s)")
    c.set_defaults(func=user_errors_as_calibration_errors(cmd_camera))
    m = cs.add_parser("markers", help="ArUco markers to put on a plan's sheet",
                      description="Place ArUco markers on the panels of a plan's sheet, away "
                                  "from creases and each other; writes markers.json (schema "
                                  "stringfold.markers/1, mm) and a 1:1 SVG to print.")
    m.add_argument("plan", type=Path, metavar="PLAN_DIR", help="a 'stringfold plan' folder")
    m.add_argument("--marker-mm", type=float, default=16.0, metavar="MM",
                   help="marker side (default %(default)s mm)")
    m.add_argument("--count", type=int, help="markers to place (default: as many as fit)")
    m.add_argument("-o", "--output", default="markers.json", metavar="FILE",
                   help="layout to write; the SVG goes beside it (default %(default)s)")
    m.set_defaults(func=user_errors_as_calibration_errors(cmd_markers))
    k = cs.add_parser("track", help="where the sheet in a photo is along the plan",
                      description="Detect the sheet's markers in an image, fit the plan's "
                                  "poses and say the fold progress t the sheet is at and how "
                                  "far it is from that pose (over the sheet diagonal); with "
                                  "--t, compare against the pose at that t instead (and say "
                                  "the t it fits best too). A deviation is by position (a "
                                  "marker's residual beyond --threshold of the diagonal; with "
                                  "--t, beyond half the residual the plan's own pose "
                                  "--progress-tolerance away would show from this camera, "
                                  "0.5% to --threshold) or by tilt (a marker turned beyond "
                                  "--angle-threshold); the verdict names the check and the "
                                  "markers. Exit status 3 when the sheet deviates, 2 for a "
                                  "setup error (e.g. a camera file for another image size).")
    k.add_argument("plan", type=Path, metavar="PLAN_DIR")
    k.add_argument("image", type=Path, metavar="IMAGE")
    k.add_argument("--camera", required=True, type=Path, metavar="FILE", help="camera.json")
    k.add_argument("--markers", required=True, type=Path, metavar="FILE", help="markers.json")
    k.add_argument("--t", type=float, help="fold progress the sheet should be at")
    k.add_argument("--threshold", type=float, default=3.0, metavar="PCT",
                   help="position threshold, %% of the sheet diagonal; with --t its upper "
                        "bound (default %(default)s)")
    k.add_argument("--progress-tolerance", type=float, default=0.25, metavar="DT",
                   help="with --t: fold progress away from t whose plan pose must read as "
                        "a deviation by position (default %(default)s; 0: the position "
                        "threshold is --threshold)")
    k.add_argument("--angle-threshold", type=float, default=10.0, metavar="DEG",
                   help="deviation when a marker is tilted more than this from the fitted "
                        "pose (default %(default)s)")
    k.add_argument("-o", "--output", metavar="FILE", help="also write the result as JSON")
    k.set_defaults(func=user_errors_as_calibration_errors(cmd_track))
