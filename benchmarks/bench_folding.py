"""The target motion: wavy pleats to a 100-degree drive at about 2k, 5k and 20k faces.

    python benchmarks/bench_folding.py [--edge-lengths 4.0 2.4 1.2] [--max-angle 100]
                                       [--adaptive] [--pattern PATH] [--phases]

Pattern: ``../shared/patterns/origamisimulator/Curved_wavy_pleats.svg`` (the built-in curved
pleat when it is missing). One JSON line per size: the motion's wall and process time
(``time.process_time``: the host is shared, wall time is noisy), drive steps, Gauss-Newton
iterations and factorisations, max strain over the poses and the final mean fold, and
the linear solver of the iterations (PARDISO with its thread count, or SuperLU without MKL).
``--phases`` runs each motion under cProfile and adds the seconds of its phases
(``phases_s``: penetration tests, numeric factorisations and solves, assembly of the
Gauss-Newton values, barrier pairs, pose metrics; profiled, so all a little slower).
"""
from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the CLI does, before numpy loads

from stringfold.planner import load_pattern  # noqa: E402
from stringfold.planner.mesh.meshing import mesh_pattern  # noqa: E402
from stringfold.planner.motion.folding import FoldSettings, fold_motion  # noqa: E402
from stringfold.planner.sim import pardiso  # noqa: E402

#: phase name -> (module file, function) whose cumulative time it is
PHASES = {
    "penetration": ("collision.py", "penetrates"),
    "factorisation": ("solver.py", "factor"),
    "solves": ("solver.py", "solve"),
    "assembly": ("primo.py", "system_values"),
    "assembly_csc": ("sparse_pattern.py", "assemble"),
    "barrier": ("contact.py", "barrier"),
    "pose_metrics": ("metrics.py", "pose_metrics"),
    "final_iterations": ("drive.py", "converge"),
}


def phase_seconds(profile: cProfile.Profile) -> dict:
    """Cumulative seconds of every phase of :data:`PHASES` in a profile."""
    out = {}
    for (path, _, name), row in pstats.Stats(profile).stats.items():
        for phase, (file, fn) in PHASES.items():
            if name == fn and path.endswith(file):
                out[phase] = round(out.get(phase, 0.0) + row[3], 2)
    return out


WAVY = Path(__file__).resolve().parents[2] / "shared" / "patterns" / "origamisimulator" / "Curved_wavy_pleats.svg"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--edge-lengths", type=float, nargs="+", default=[4.0, 2.4, 1.2])
    ap.add_argument("--max-angle", type=float, default=100.0)
    ap.add_argument("--adaptive", action="store_true")
    ap.add_argument("--pattern", default=str(WAVY) if WAVY.exists() else "builtin:curved-pleat")
    ap.add_argument("--phases", action="store_true", help="profile the phases (cProfile)")
    args = ap.parse_args()
    for length in args.edge_lengths:
        mesh = mesh_pattern(load_pattern(args.pattern, epsilon=length), length)
        s = FoldSettings(max_angle_deg=args.max_angle, adaptive=args.adaptive)
        profile = cProfile.Profile() if args.phases else None
        t0, c0 = time.perf_counter(), time.process_time()
        if profile is not None:
            profile.enable()
        motion = fold_motion(mesh, s)
        if profile is not None:
            profile.disable()
        row = {
            "benchmark": "folding", "pattern": Path(args.pattern).name, "edge_length": length,
            "faces": len(mesh.faces), "adaptive": args.adaptive,
            "motion_s": round(time.perf_counter() - t0, 2),
            "process_s": round(time.process_time() - c0, 2),
            "drive_steps": motion.steps, "iterations": motion.iterations,
            "factorisations": motion.factorisations, "stop_reason": motion.stop_reason,
            "max_rel_edge_change": round(max(m["max_rel_edge_change"] for m in motion.metrics), 5),
            "final_mean_fold_deg": motion.metrics[-1]["mean_abs_fold_angle_deg"],
            "solver": f"pardiso ({pardiso.THREADS} threads)" if pardiso.available() else "superlu",
        }
        if profile is not None:
            row["phases_s"] = phase_seconds(profile)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
