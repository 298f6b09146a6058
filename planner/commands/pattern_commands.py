"""The planner's sub-commands: ``inspect``, ``mesh``, ``fold`` and ``strings``.

Each ``register_*`` adds one command to the CLI (see :mod:`planner.cli`). Commands compute
everything before they write, and write through temporary files, so bad input leaves
nothing behind.
"""
from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

from ..errors import PatternError
from .pattern_options import (PATTERN_HELP, add_mesh_arguments, add_pattern_arguments,
                              add_string_arguments, import_limits_from_args, load_from_args,
                              pattern_inputs, string_options_from_args)

log = logging.getLogger(__name__)

# the shared options live in .pattern_options; their names stay importable from here
__all__ = ["PATTERN_HELP", "add_mesh_arguments", "add_pattern_arguments", "add_string_arguments",
           "cmd_fold", "cmd_inspect", "cmd_mesh", "cmd_strings", "format_inspect",
           "import_limits_from_args", "load_from_args", "pattern_inputs", "register_fold",
           "register_inspect", "register_mesh", "register_strings", "string_options_from_args"]


def format_inspect(s: dict) -> str:
    w, h = s["sheet_size_mm"]
    counts = ", ".join(f"{k} {v}" for k, v in s["creases_by_assignment"].items())
    lengths = ", ".join(f"{k} {v:.1f}" for k, v in s["crease_length_mm_by_assignment"].items())
    lines = [
        f"pattern        {s['source']}",
        f"sheet          {w:.2f} x {h:.2f} mm, area {s['sheet_area_mm2']:.1f} mm^2"
        + (f", {s['holes']} holes" if s["holes"] else ""),
        f"scale          {s['scale']}",
        f"creases        {counts}",
        f"length (mm)    {lengths}",
        f"intersections  {s['intersections']}",
        f"sampling       epsilon {s['epsilon_mm']:.3g} mm, merge {s['merge_tol_mm']:.3g} mm, "
        f"{s['vertices']} vertices, {s['edges']} edges",
    ]
    for warning in s["warnings"]:
        lines.append(f"warning        {warning}")
    return "\n".join(lines)


def cmd_inspect(args) -> int:
    pattern = load_from_args(args)
    summary = pattern.summary()
    if args.json:
        json.dump(summary, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print(format_inspect(summary))
    return 0


def register_inspect(sub) -> None:
    from ..patterns.model import ASSIGNMENT_ORDER

    p = sub.add_parser(
        "inspect", help="describe a crease pattern",
        description="Read a crease pattern and report its sheet size, creases by assignment "
                    f"({' '.join(ASSIGNMENT_ORDER)}), lengths, intersections and warnings.",
    )
    add_pattern_arguments(p)
    p.add_argument("--json", action="store_true",
                   help="print a JSON object (creases_by_assignment, sheet_bbox_mm, ...)")
    p.set_defaults(func=cmd_inspect)


def cmd_mesh(args) -> int:
    from ..formats.mesh_files import MESH_EXPORTERS, export_mesh
    from ..mesh.meshing import mesh_pattern

    out = Path(args.output)
    if out.suffix.lower() not in MESH_EXPORTERS:
        raise PatternError(f"unknown mesh format {out.suffix!r}; use "
                           + ", ".join(MESH_EXPORTERS), str(out))
    if not out.parent.is_dir():
        raise PatternError("the output folder does not exist", str(out.parent))
    pattern = load_from_args(args)
    mesh = mesh_pattern(pattern, args.edge_length, args.min_angle)
    export_mesh(mesh, out)
    s = mesh.summary()
    print(f"wrote {out}: {s['faces']} faces, {s['vertices']} vertices, "
          f"{s['crease_edges']} crease edges, min angle {s['min_angle_deg']:.1f} deg "
          f"({s['faces_below_bound']} faces below {s['min_angle_bound_deg']:g} near sharp "
          "crease angles)")
    return 0


def register_mesh(sub) -> None:
    from ..formats.mesh_files import MESH_EXPORTERS

    p = sub.add_parser(
        "mesh", help="triangulate a pattern with every crease as mesh edges",
        description="Constrained Delaunay mesh (Triangle) of the sheet whose edges follow "
                    "every crease. Formats by suffix: " + ", ".join(MESH_EXPORTERS)
                    + " (.fold keeps the crease labels).",
    )
    add_pattern_arguments(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="output mesh file (.ply, .obj or .fold)")
    add_mesh_arguments(p)
    p.set_defaults(func=cmd_mesh)


def cmd_fold(args) -> int:
    from ..mesh.meshing import mesh_pattern
    from ..mesh.remesh_options import remesh_settings_from_args
    from ..motion.folding import FoldSettings, fold_motion
    from ..formats.atomic import write_files
    from ..formats.motion_files import MOTION_EXPORTERS

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise PatternError("exists and is not a folder", str(out))
    for value, name in ((args.poses, "--poses"), (args.step, "--step"),
                        (args.max_step, "--max-step"),
                        (1.0 if args.time_limit is None else args.time_limit, "--time-limit")):
        if value is not None and not value > 0:
            raise PatternError(f"{name} must be positive, got {value}", args.pattern)
    if args.max_angle is not None and not 0 < args.max_angle <= 180:
        raise PatternError(f"--max-angle must be in (0, 180] degrees, got {args.max_angle}",
                           args.pattern)
    remesh = remesh_settings_from_args(args)
    pattern = load_from_args(args)
    mesh = mesh_pattern(pattern, args.edge_length, args.min_angle)
    settings = FoldSettings(
        lam=args.lam, height=args.height, crease_height=args.crease_height,
        step_deg=args.step, max_angle_deg=args.max_angle, poses=args.poses,
        contact=not args.no_contact, adaptive=args.adaptive, max_step_deg=args.max_step,
        max_strain=args.max_strain / 100 if args.max_strain > 0 else None, time_limit=args.time_limit,
    )
    record = None
    bar, progress = _progress_bar(args.quiet, "remesh: pilot" if remesh else "folding")
    try:
        if remesh is None:
            motion = fold_motion(mesh, settings, progress)
        else:
            from ..mesh.adaptive import remeshed_motion

            def tagged(done, total, info):
                bar.set_description("remesh: " + info["pass"], refresh=False)
                progress(done, total, info)

            pilot = None
            if args.remesh_pilot:
                from ..formats.motion_files import load_motion

                pilot = load_motion(args.remesh_pilot, mesh)
            mesh, motion, record, _ = remeshed_motion(pattern, mesh, settings, remesh, tagged,
                                                      pilot)
    finally:
        bar.close()
    files = {name: writer(motion) for name, (writer, _) in MOTION_EXPORTERS.items()}
    if record is not None:
        files["remesh.json"] = (json.dumps(record.summary(with_field=True), indent=1)
                                + "\n").encode()
    write_files(out, files)
    last = motion.metrics[-1]
    worst = max(m["max_rel_edge_change"] for m in motion.metrics)
    if record is not None:
        print(record.describe())
    print(f"folded {len(mesh.faces)} faces in {motion.seconds:.1f} s: {motion.stop_reason}")
    print(f"max relative edge change {worst * 100:.2f}%, last pose min clearance "
          f"{last['min_clearance_mm']} mm")
    print(f"wrote {', '.join(str(out / n) for n in files)}")
    return 0


def register_fold(sub) -> None:
    from ..mesh.remesh_options import add_remesh_arguments
    from ..motion.folding import FoldSettings

    d = FoldSettings()
    p = sub.add_parser(
        "fold", help="compute the target folding motion (PriMo prism model)",
        description="Fold the pattern from flat by driving its mountain and valley creases "
                    "in 1-degree steps (--adaptive: steps that grow while Gauss-Newton "
                    "converges at every drive) to their target angles (paper section 6.2), "
                    "keeping the sheet from passing through itself. Writes DIR/motion.npz, "
                    "motion.glb, motion.fold and motion.json. The drive is not the fold "
                    "angle: the achieved angles are reported per pose. The first motion "
                    "after installing compiles the numerical kernels once (numba, 10-15 s; "
                    "STRINGFOLD_NO_NUMBA=1 runs the slower numpy code instead).",
    )
    add_pattern_arguments(p)
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    add_mesh_arguments(p)
    g = p.add_argument_group("folding")
    g.add_argument("--poses", type=int, default=d.poses, metavar="N",
                   help="poses to keep, evenly spaced from flat to folded (default %(default)s)")
    g.add_argument("--max-angle", type=float, metavar="DEG",
                   help="cap the drive (default: the pattern's target angles; 180 where none)")
    g.add_argument("--step", type=float, default=d.step_deg, metavar="DEG",
                   help="drive increment; with --adaptive the smallest step "
                        "(default %(default)s)")
    g.add_argument("--adaptive", action="store_true",
                   help="adaptive drive steps from --step to --max-step, converged at every "
                        "drive (default: the paper's uniform steps, one iteration each)")
    g.add_argument("--max-step", type=float, default=d.max_step_deg, metavar="DEG",
                   help="largest adaptive drive step (default %(default)s)")
    g.add_argument("--max-strain", type=float, default=100 * d.max_strain, metavar="PCT",
                   help="stop the motion, saying why, before a pose would stretch an edge "
                        "beyond this (percent; 0: no limit; default %(default)g)")
    g.add_argument("--time-limit", type=float, metavar="S",
                   help="end the motion after S seconds with the poses it has")
    g.add_argument("--height", type=float, default=d.height, metavar="H",
                   help="prism half-height over the mean edge length; strain grows with "
                        "lambda h^2 (default %(default)s)")
    g.add_argument("--crease-height", type=float, default=d.crease_height, metavar="F",
                   help="precreasing: prism height at crease edges over the panels' "
                        "(default %(default)s, full height)")
    g.add_argument("--lambda", dest="lam", type=float, default=d.lam, metavar="L",
                   help="bending weight lambda of eq. 11 (default %(default)s)")
    g.add_argument("--no-contact", action="store_true",
                   help="do not prevent self-penetration (faster, may pass through itself)")
    add_remesh_arguments(p, pilot=True)
    p.set_defaults(func=cmd_fold)


def _sides(c: dict) -> str:
    """``the front``, ``the back``, or both sides with how many each kept."""
    if c["side"] != "both":
        return f"the {c['side']}"
    return f"both sides: {c.get('kept_front', 0)} front, {c.get('kept_back', 0)} back"


def _print_strings(doc: dict, out: Path) -> None:
    c = doc["candidates"]
    kinds = [p["kind"] for p in doc["actuation_points"]]
    extra = ", ".join(f"{kinds.count(k)} {k}" for k in ("panel", "boundary", "anchor") if k in kinds)
    print(f"{len(doc['actuation_points'])} actuation points{' (' + extra + ')' if extra else ''}, "
          f"{c['before_pruning']} candidate strings, {c['after_pruning']} kept (threads on "
          f"{_sides(c)}; cut: {c['too_short']} too short, {c.get('too_long', 0)} too long, "
          f"{c['wrong_side']} wrong side, {c['cuts_sheet']} through the sheet, "
          f"{c.get('over_cap', 0)} over --max-candidates); symmetries: "
          + (", ".join(doc["symmetries"]) or "none") + (" (tied)" if doc["symmetry_tied"] else ""))
    for i, sol in enumerate(doc["solutions"], 1):
        names = " ".join(s["name"] for s in sol["strings"]) or "(none)"
        print(f"#{i}: {len(sol['strings'])} strings {names}: objective {sol['objective']:.4f}, "
              f"gap {sol['gap']:.1%}, {sol['seconds']:.1f} s, {len(sol['crossings'])} crossings")


def cmd_strings(args) -> int:
    import time

    from ..mesh.meshing import mesh_pattern
    from ..motion.folding import FoldSettings, fold_motion
    from ..formats.motion_files import load_motion
    from ..strings.planning import plan_strings
    from ..formats.atomic import write_files
    from ..formats.strings_files import strings_document, strings_json, strings_svg

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise PatternError("exists and is not a folder", str(out))
    options = string_options_from_args(args)
    options.check(args.pattern)  # fail before the motion is computed
    t0 = time.perf_counter()
    pattern = load_from_args(args)
    mesh = mesh_pattern(pattern, args.edge_length, args.min_angle)
    t_mesh = time.perf_counter() - t0
    t0 = time.perf_counter()
    if args.motion:
        remeshed = Path(args.motion) / "remesh.json"
        if remeshed.is_file():  # a 'fold --remesh' folder: its sheet again, from its field
            from ..mesh.adaptive import remesh_from_record

            mesh = remesh_from_record(pattern, mesh, json.loads(remeshed.read_text()))
        motion = load_motion(args.motion, mesh)
    else:
        bar, progress = _progress_bar(args.quiet, "target motion")
        try:
            motion = fold_motion(mesh, FoldSettings(poses=21, max_angle_deg=args.max_angle), progress)
        finally:
            bar.close()
    t_motion = time.perf_counter() - t0
    log.info("motion: %s", motion.stop_reason)
    plan = plan_strings(pattern, mesh, motion, options)
    plan.seconds = {"mesh": t_mesh, "motion": t_motion, **plan.seconds}
    doc = strings_document(plan, pattern.source, options)
    write_files(out, {"strings.json": strings_json(doc),
                      "strings.svg": strings_svg(pattern, plan.points, plan.pairs, doc)})
    _print_strings(doc, out)
    print(f"wrote {out / 'strings.json'}, {out / 'strings.svg'}")
    return 0


def register_strings(sub) -> None:
    p = sub.add_parser(
        "strings", help="choose strings that drive the folding motion (paper section 4)",
        description="Sample actuation points on the creases, prune the strings between them "
                    "that would cut the sheet along the target motion, compute each string's "
                    "actuation mode and select a sparse set over time (eq. 5). Writes "
                    "DIR/strings.json and DIR/strings.svg.",
    )
    add_pattern_arguments(p)
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    add_mesh_arguments(p)
    g = add_string_arguments(p)
    g.add_argument("--motion", metavar="DIR",
                   help="reuse the motion of 'stringfold fold ... -o DIR' (same pattern and "
                        "meshing options; a --remesh folder's remeshed sheet is made again "
                        "from its remesh.json); default: compute it up to --max-angle")
    g.add_argument("--max-angle", type=float, default=100.0, metavar="DEG",
                   help="drive of the target motion computed here (default %(default)s; the "
                        "folded end of a motion is where strings are most often pruned)")
    p.set_defaults(func=cmd_strings)


def _progress_bar(quiet: bool, desc: str):
    """A tqdm bar on stderr and the callback that drives it."""
    from tqdm import tqdm

    bar = tqdm(total=None, unit="deg", desc=desc, disable=quiet or None, file=sys.stderr,
               leave=False)

    def progress(done, total, info):
        bar.total = total
        bar.n = done
        bar.set_postfix(fold=f"{info['fold_deg']:.1f}", contacts=info["contacts"], refresh=False)
        bar.refresh()

    return bar, progress


