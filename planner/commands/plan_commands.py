"""``stringfold plan`` (the whole pipeline) and ``stringfold export`` (its files again)."""
from __future__ import annotations

import logging
import math
import sys
import time
from pathlib import Path

from .pattern_options import (add_mesh_arguments, add_pattern_arguments, add_string_arguments,
                              load_from_args, string_options_from_args)
from ..errors import PatternError
from .plan_inputs import check_plan_inputs, plan_inputs

log = logging.getLogger(__name__)


class StageProgress:
    """One tqdm bar per pipeline stage on stderr, and a line when a stage ends."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.stage = None
        self.bar = None
        self.t0 = time.perf_counter()

    def __call__(self, stage, done, total, info):
        from tqdm import tqdm

        if stage != self.stage:
            self.close()
            self.stage, self.t0 = stage, time.perf_counter()
            unit = "deg" if stage == "motion" else "step"
            self.bar = tqdm(total=total, desc=stage, unit=unit, disable=self.quiet or None,
                            file=sys.stderr, leave=False)
        self.bar.total = total
        self.bar.n = done
        post = {k: (f"{v:.3g}" if isinstance(v, float) else v) for k, v in info.items()
                if k in ("fold_deg", "contacts", "t", "omega", "faces")}
        self.bar.set_postfix(post, refresh=False)
        self.bar.refresh()

    def close(self):
        if self.bar is not None:
            self.bar.close()
            if not self.quiet:
                print(f"  {self.stage}: {time.perf_counter() - self.t0:.1f} s", file=sys.stderr)
            self.bar = None


def _anchor(text: str | None, where: str):
    if text is None:
        return None
    try:
        xyz = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise PatternError(f"--anchor {text!r}: expected X,Y,Z in mm", where) from None
    return xyz


def _winches_arg(text: str):
    import argparse

    if text in ("auto", "per-thread"):
        return text
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected auto, per-thread or a number of winches >= 1, "
                                         f"got {text!r}")
    return n


def plan_options_from_args(args):
    from ..mesh.remesh_options import remesh_settings_from_args
    from ..plan.options import PlanOptions
    from ..plan.sim_settings import SimSettings

    return PlanOptions(
        strings=string_options_from_args(args), max_angle_deg=args.max_angle,
        poses=args.motion_poses, motion_steps=args.motion_steps, threads=args.threads,
        threshold=args.threshold / 100.0,
        rounds=args.rounds, omega_factor=args.omega_factor,
        max_speed=None if args.duration is not None else args.max_speed,
        duration=args.duration,
        winches=args.winches if args.winches is not None else PlanOptions.winches, anchor=_anchor(args.anchor, args.pattern),
        uniform_step=args.uniform_step / 100.0, seed=args.seed, jobs=args.jobs,
        extra_points=args.extra_points if args.extra_points is not None else PlanOptions.extra_points,
        sim=SimSettings(crease_height=args.crease_height, rest_angle_deg=args.rest_angle,
                        cap=args.tension_cap, material=args.material),
        remesh=remesh_settings_from_args(args))


def print_plan_summary(record, out: Path) -> None:
    d, sol = record.doc, record.solution
    v = sol["validation"]
    for r in d["rounds"]:
        figures = ", ".join(
            f"#{k}: {len(d['solutions'][k]['strings'])} strings "
            f"{100 * d['solutions'][k]['validation']['hausdorff_rel_max']:.1f}%"
            for k in r["solutions"])
        print(f"round {r['round']} omega {r['omega']:.4g}: {figures or 'no strings'}"
              + (" (accepted)" if r["accepted"] else ""))
    state = "validated" if d["validated"] else "NOT validated"
    sides = [lp.get("side", "") for lp in sol["loops"]]
    on = (f" ({sides.count('front')} front, {sides.count('back')} back)"
          if "front" in sides and "back" in sides else "")
    print(f"chosen #{d['chosen']}: {len(sol['strings'])} strings on {len(sol['loops'])} threads{on}, "
          f"{state}: Hausdorff at most {100 * v['hausdorff_rel_max']:.2f}% of the diagonal "
          f"(threshold {100 * v['threshold']:.1f}%), max strain {100 * v['max_strain']:.2f}%")
    mo = d["motion"]
    if mo.get("why"):
        print(f"target motion: {mo['why']}")
    if not mo["stop_reason"].startswith("reached"):
        # the plan follows the target motion it has: one that stopped early is a partial fold
        print(f"warning: the target motion stopped early ({mo['stop_reason']}); the plan folds "
              f"the sheet only that far, to a mean of {mo['mean_fold_deg_final']:.1f} deg")
    w = d.get("winches")
    if w and len(w["tried"]) > 1:
        rows = ", ".join(f"{r['winches']}: {100 * r['hausdorff_rel_max']:.1f}%"
                         + (" ok" if r["validated"] else "") for r in w["tried"])
        print(f"winches ({w['asked']}): {w['threads']} threads on {w['chosen']} winch(es); "
              f"tried winches -> Hausdorff {rows}")
    if d.get("diagnosis"):
        print("why not: " + d["diagnosis"]["words"])
    for key, label in (("uniform", "uniform pull"), ("uniform_props", "uniform pull + props"),
                       ("shared_winch", "shared winch")):
        c = d["comparisons"].get(key)
        if c:
            print(f"{label}: {100 * c['validation']['hausdorff_rel_max']:.2f}%, "
                  f"{len(c['props'])} props")
    lengths = d["schedule"]["length_mm"]
    reel = [a - b for a, b in zip(lengths[0], lengths[-1])]
    peak = d["schedule"].get("peak_tension_n")
    if peak:
        material = d.get("material", {}).get("name", "?")
        print(f"thread tension ({material}): peak " + ", ".join(
            f"{n} {f:.2f} N" for n, f in zip(d["schedule"]["loops"], peak)))
    diag = math.hypot(*d["pattern"]["sheet_size_mm"])
    print(f"schedule: {d['schedule']['time_s'][-1]:.1f} s, {max(d['schedule']['winch'])} winches, "
          f"each reels in {min(reel):.1f} to {max(reel):.1f} mm")
    if max(reel) < 0.005 * diag:
        print(f"warning: no thread shortens by more than {max(reel):.2f} mm over the whole fold: "
              "these strings cannot fold this sheet (try a finer --sampling)")
    rm = d["inputs"].get("remesh")
    if rm:
        from ..mesh.adaptive import describe_remesh

        print(describe_remesh(rm))
    print(f"wrote {out}/ ({', '.join(sorted(d['files']))})")


def cmd_plan(args) -> int:
    from ..formats.plan_folder import save_plan
    from ..plan.pipeline import make_plan

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise PatternError("exists and is not a folder", str(out))
    options = plan_options_from_args(args)
    options.check(args.pattern)  # before any work
    check_plan_inputs(args)  # before any work
    pattern = load_from_args(args)
    inputs = plan_inputs(args)  # what a sweep task records for the same options
    progress = StageProgress(args.quiet)
    try:
        plan = make_plan(pattern, options, edge_length=args.edge_length,
                         min_angle_deg=args.min_angle, compare=not args.no_compare,
                         inputs=inputs, progress=progress)
    finally:
        progress.close()
    t0 = time.perf_counter()
    record, _ = save_plan(plan, out)
    log.info("files written in %.1f s", time.perf_counter() - t0)
    if args.json:
        import json

        print(json.dumps(plan_summary(record, out), indent=1))
    else:
        print_plan_summary(record, out)
    return 0 if plan.validated or not args.require_valid else 3


def plan_summary(record, out: Path) -> dict:
    """``stringfold plan --json``: what the text summary says, as one JSON object (lengths
    in mm, hausdorff_rel over the sheet diagonal, tensions in N)."""
    d, sol = record.doc, record.solution
    v = sol["validation"]
    return {"folder": str(out), "source": d["source"], "validated": d["validated"],
            "chosen": d["chosen"], "strings": len(sol["strings"]), "threads": len(sol["loops"]),
            "winches": max(d["schedule"]["winch"]),
            "hausdorff_rel_max": v["hausdorff_rel_max"], "threshold": v["threshold"],
            "max_strain_simulated": v["max_strain"],
            "motion": {k: d["motion"][k] for k in ("stop_reason", "mean_fold_deg_final",
                                                     "max_strain")},
            "rounds": [{"round": r["round"], "omega": r["omega"], "accepted": r["accepted"]}
                       for r in d["rounds"]],
            "winch_search": d.get("winches"), "diagnosis": d.get("diagnosis"),
            "schedule_s": d["schedule"]["time_s"][-1],
            "peak_tension_n": d["schedule"].get("peak_tension_n"),
            "files": sorted(d["files"])}


def register_plan(sub) -> None:
    from ..mesh.remesh_options import add_remesh_arguments
    from ..plan.sim_settings import SimSettings
    from ..sim.material import MATERIALS

    sim = SimSettings()
    p = sub.add_parser(
        "plan", help="the whole plan: strings, threads, validated schedules, report",
        description="Mesh the pattern, compute its target motion, select strings (paper "
                    "section 4), make threads of them, and check by simulating the "
                    "precreased sheet that pulling each thread along its own length schedule "
                    "folds the sheet into the target (Hausdorff distance at matched fold "
                    "progress). When no solution passes, omega is lowered and the selection "
                    "runs again (Fig. 6). Writes DIR/plan.json (schema stringfold.plan/1), "
                    "plan.npz, schedule.csv (time_s,loop,length_mm,rate_mm_s), plan.fold, "
                    "target.glb, simulated.glb and report.html (open it in a browser).",
        epilog="Exit status: 0 done (also when not validated, unless --require-valid), "
               "2 bad input, 3 not validated with --require-valid.",
    )
    add_pattern_arguments(p)
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    add_mesh_arguments(p)
    m = p.add_argument_group("target motion")
    m.add_argument("--max-angle", type=float, default=100.0, metavar="DEG",
                   help="drive of the target motion (default %(default)s)")
    m.add_argument("--motion-poses", type=int, default=21, metavar="N",
                   help="poses of the target motion; the schedule has one row per pose "
                        "after the flat one (default %(default)s)")
    m.add_argument("--motion-steps", choices=("auto", "uniform", "adaptive"), default="auto",
                   help="drive stepping of the target motion: uniform, the paper's steps "
                        "(one iteration per degree, as fold); adaptive, converged at every "
                        "pose (as fold --adaptive); auto (default): uniform, folded again "
                        "adaptively when its last pose jumps (more than 4 times the median "
                        "step: it lagged its drive)")
    add_remesh_arguments(p)
    add_string_arguments(p, omega=0.01)
    t = p.add_argument_group("threads and validation")
    t.add_argument("--threads", choices=("per-string", "loops"), default="per-string",
                   help="per-string: one thread and winch per string (default; measured to "
                        "track far better); loops: strings traced into loops (paper section 4)")
    t.add_argument("--threshold", type=float, default=5.0, metavar="PCT",
                   help="largest accepted Hausdorff distance, %% of the sheet diagonal "
                        "(default %(default)s)")
    t.add_argument("--rounds", type=int, default=3, metavar="N",
                   help="selections at most, omega lowered each time (default %(default)s)")
    t.add_argument("--omega-factor", type=float, default=0.25, metavar="F",
                   help="omega multiplier per round (default %(default)s)")
    t.add_argument("--anchor", metavar="X,Y,Z",
                   help="anchor position in mm (default: below the folded model on the "
                        "threads' side; with --side both, the anchor of the side it lies on)")
    t.add_argument("--seed", type=int, default=0, help="seed of the loop tracing (default 0)")
    t.add_argument("--jobs", type=int, default=0, metavar="N",
                   help="processes validating a round's solutions side by side (default 0: "
                        "one per core; the plan does not depend on it)")
    t.add_argument("--crease-height", type=float, default=sim.crease_height, metavar="F",
                   help="precreasing: crease prism height over the panels' in the "
                        "string-driven simulation (default %(default)s)")
    t.add_argument("--rest-angle", type=float, default=sim.rest_angle_deg, metavar="DEG",
                   help="precreasing: rest angle the creases remember, in their fold "
                        "direction (default %(default)s)")
    t.add_argument("--material", default=sim.material, type=str.lower, choices=sorted(MATERIALS),
                   metavar="NAME",
                   help="the sheet's material, which sets the thread tensions in newtons (not "
                        "the shapes): " + ", ".join(sorted(MATERIALS)) + " (default %(default)s)")
    t.add_argument("--tension-cap", type=float, default=sim.cap, metavar="MM",
                   help="thread excess beyond which the pull stops growing (the winch's "
                        "limit; default %(default)s)")
    s = p.add_argument_group("schedule")
    timing = s.add_mutually_exclusive_group()
    timing.add_argument("--max-speed", type=float, default=5.0, metavar="MM_S",
                        help="fastest thread speed, sets the timing (default %(default)s mm/s)")
    timing.add_argument("--duration", type=float, metavar="S", help="total time instead")
    s.add_argument("--winches", type=_winches_arg, metavar="auto|N|per-thread",
                   help="winches the plan drives: auto searches the fewest whose shared "
                        "schedule (threads with alike reel-in profiles on one spool) still "
                        "validates, each grouping simulated; N groups the threads onto N "
                        "winches; per-thread keeps one winch per thread (default: the plan "
                        "options' default, auto)")
    s.add_argument("--extra-points", metavar="SPEC",
                   help="sampling parts added from the second round on (and in the first when "
                        "no string between crease points survives pruning), e.g. "
                        "'panels:12%%,boundary:8%%' (the default: points on the panels and the "
                        "boundary, spacings in %% of the sheet diagonal); '' for none")
    s.add_argument("--uniform-step", type=float, default=1.0, metavar="PCT",
                   help="the paper's uniform pull: shortening per step, %% of each thread's "
                        "initial length (default %(default)s)")
    s.add_argument("--no-compare", action="store_true",
                   help="skip the uniform pull, props and shared-winch comparisons")
    s.add_argument("--hole-margin", type=float, metavar="MM",
                   help="the report flags holes closer than this to the sheet's edge (a punched "
                        "hole there tears; default the plan's own hole margin, --sampling "
                        "...,margin:MM); recorded in plan.json's inputs")
    s.add_argument("--json", action="store_true",
                   help="print the summary as one JSON object instead of text")
    s.add_argument("--require-valid", action="store_true",
                   help="exit with status 3 when no solution passes validation")
    p.set_defaults(func=cmd_plan)


def cmd_export(args) -> int:
    from ..formats.plan_files import read_plan
    from ..formats.plan_folder import EXPORT_FORMATS, export_plan

    record = read_plan(args.plan)
    names = [n for f in args.format for n in EXPORT_FORMATS[f]]
    if names and any(n != "plan.json" for n in names) and not record.arrays:
        raise PatternError("plan.npz is missing: only --format json can be written", args.plan)
    out = Path(args.output) if args.output else Path(args.plan)
    if out.exists() and not out.is_dir():
        raise PatternError("exists and is not a folder", str(out))
    if args.hole_margin is not None:
        if not args.hole_margin >= 0:
            raise PatternError(f"--hole-margin must be >= 0 mm, got {args.hole_margin}", args.plan)
        record.doc.setdefault("inputs", {})["hole_margin_mm"] = args.hole_margin
    paths = export_plan(record, out, names)
    if args.json:
        import json

        print(json.dumps({"folder": str(out), "written": [str(p) for p in paths]}))
    else:
        print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def register_export(sub) -> None:
    from ..formats.plan_formats import EXPORT_FORMATS

    p = sub.add_parser(
        "export", help="write a plan's files again (schedule, plan, FOLD, glTF, report)",
        description="Read DIR/plan.json (checked against its schema) and DIR/plan.npz and "
                    "write the requested files: csv = schedule.csv (time_s,loop,length_mm,"
                    "rate_mm_s,cut_length_mm), json = plan.json, fold = plan.fold, glb = target.glb and "
                    "simulated.glb, html = report.html.",
    )
    p.add_argument("plan", metavar="DIR", help="a folder written by 'stringfold plan'")
    p.add_argument("--format", action="append", choices=sorted(EXPORT_FORMATS), required=True,
                   help="what to write (repeat for several)")
    p.add_argument("-o", "--output", metavar="OUTDIR", help="where (default: DIR itself)")
    p.add_argument("--hole-margin", type=float, metavar="MM",
                   help="the report flags holes closer than this to the sheet's edge (default: "
                        "plan.json's inputs.hole_margin_mm, else the plan's own hole margin); "
                        "a --format json plan.json records it")
    p.add_argument("--json", action="store_true", help="say what was written as JSON")
    p.set_defaults(func=cmd_export)
