"""One Gauss-Newton step and one whole folding motion at about 2k, 8k and 20k faces.

    python benchmarks/bench_folding.py [--sizes 2000 8000 20000] [--max-angle 90]

Pattern: the built-in curved pleat (targets 90 degrees). Prints one JSON line per size:
assembly, factorisation and whole-step times (best of 3, on a folded state), and the
motion's wall time, drive steps and figures.
"""
from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from stringfold.planner import load_pattern
from stringfold.planner.motion.folding import FoldSettings, crease_drive, default_pin_face, build_model, fold_motion
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.sim.primo import RigidState
from stringfold.planner.sim.solver import SparseSPDSolver


def best(func, repeat=3):
    out, t_best = None, math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = func()
        t_best = min(t_best, time.perf_counter() - t)
    return t_best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[2000, 8000, 20000])
    ap.add_argument("--max-angle", type=float, default=None)
    args = ap.parse_args()
    for faces in args.sizes:
        area = load_pattern("builtin:curved-pleat").area
        length = math.sqrt(4 * area / (math.sqrt(3) * faces * 1.15))
        mesh = mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=length), length)
        s = FoldSettings(max_angle_deg=args.max_angle)
        model, _ = build_model(mesh, s)
        target, _, _ = crease_drive(mesh, model, s)
        pin = default_pin_face(mesh)
        state = RigidState.identity(len(mesh.faces))
        for deg in range(1, 31):  # a folded state to time the step on
            model.alpha = np.sign(target) * np.minimum(np.abs(target), math.radians(deg))
            state = model.gauss_newton_step(state, pin).state
        t_asm, (H, g) = best(lambda: model.system(state))
        keep = np.ones(len(g), bool)
        keep[6 * pin : 6 * pin + 6] = False
        Hk = H[keep][:, keep]
        t_fac, _ = best(lambda: SparseSPDSolver(Hk, model.dof_order(pin)))
        t_step, _ = best(lambda: model.gauss_newton_step(state, pin))
        t0 = time.perf_counter()
        motion = fold_motion(mesh, s)
        wall = time.perf_counter() - t0
        print(json.dumps({
            "benchmark": "folding", "faces": len(mesh.faces), "unknowns": int(keep.sum()),
            "assembly_s": round(t_asm, 4), "factor_s": round(t_fac, 4),
            "gauss_newton_step_s": round(t_step, 4), "motion_s": round(wall, 2),
            "drive_steps": motion.steps, "stop_reason": motion.stop_reason,
            "max_rel_edge_change": round(max(m["max_rel_edge_change"] for m in motion.metrics), 5),
            "final_mean_fold_deg": motion.metrics[-1]["mean_abs_fold_angle_deg"],
        }), flush=True)


if __name__ == "__main__":
    main()
