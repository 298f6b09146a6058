"""Where a plan's time goes: string-driven simulation iterations, and a whole plan.

    python benchmarks/bench_plan.py [--pattern SPEC] [--whole]

Default pattern: ../shared/patterns/origamisimulator/Curved_wavy_pleats.svg (the issue's
done-when pattern; falls back to the built-in pleat). Prints JSON lines: the string-driven
simulation of a per-string schedule (11 rows, 2 Gauss-Newton iterations each) with and
without the contact guard: relaxation, schedule and seconds per iteration; with ``--whole``
the seconds per stage of ``make_plan`` with its defaults.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the CLI does, before numpy loads

from stringfold.planner import load_pattern  # noqa: E402
from stringfold.planner.motion.folding import FoldSettings, fold_motion  # noqa: E402
from stringfold.planner.mesh.meshing import mesh_pattern  # noqa: E402
from stringfold.planner.plan.pipeline import PlanOptions, make_plan  # noqa: E402
from stringfold.planner.plan.validation import per_string_loops, target_thread_lengths, thread_segments  # noqa: E402
from stringfold.planner.strings.planning import StringOptions, plan_strings  # noqa: E402
from stringfold.planner.plan.simulation import SimSettings, StringDrivenSheet  # noqa: E402

WAVY = Path(__file__).resolve().parents[2] / "shared/patterns/origamisimulator/Curved_wavy_pleats.svg"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pattern", default=str(WAVY) if WAVY.is_file() else "builtin:curved-pleat")
    ap.add_argument("--whole", action="store_true", help="also time a whole plan")
    args = ap.parse_args()
    pattern = load_pattern(args.pattern)
    mesh = mesh_pattern(pattern)
    motion = fold_motion(mesh, FoldSettings(poses=11, max_angle_deg=100))
    sp = plan_strings(pattern, mesh, motion, StringOptions(omega=0.0025, solutions=1))
    loops = per_string_loops(sp.pairs[sp.solutions[0].strings])
    L = target_thread_lengths(loops, sp.points.vertex, motion.vertices)
    segs = thread_segments(loops, sp.points.vertex)
    for contact in (True, False):
        settings = SimSettings(contact=contact)
        t = time.perf_counter()
        sheet = StringDrivenSheet(mesh, segs, None, settings)
        t_relax = time.perf_counter() - t
        t = time.perf_counter()
        for row in L:
            sheet.pull(row)
        t_pull = time.perf_counter() - t
        iters = len(L) * settings.iterations_per_step
        print(json.dumps({"pattern": pattern.source, "faces": int(len(mesh.faces)),
                          "threads": len(loops), "contact": contact, "rows": len(L),
                          "relax_s": round(t_relax, 2), "schedule_s": round(t_pull, 2),
                          "s_per_iteration": round(t_pull / iters, 4)}), flush=True)
    if args.whole:
        t = time.perf_counter()
        plan = make_plan(pattern, PlanOptions())
        print(json.dumps({"pattern": pattern.source, "whole_s": round(time.perf_counter() - t, 1),
                          "validated": plan.validated,
                          "hausdorff_rel_max": round(plan.solution.validation.hausdorff_rel_max, 4),
                          "seconds": {k: round(v, 1) for k, v in plan.seconds.items()}}))


if __name__ == "__main__":
    main()
