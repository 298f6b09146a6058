"""String planning: modes from one factorisation against one per mode, and our selection
against the paper's relaxation, at the paper's sizes. One JSON line per measurement.

    python benchmarks/bench_strings.py [--sizes 66 120 210 325] [--poses 3 10]
                                       [--paper-cap 600] [--modes-only]

Modes: process time (best of 3) of one factorisation with all m right-hand sides, with
cholespy (what planning uses), SuperLU and PARDISO, against one SuperLU factorisation per
mode (``ratio``) and against one PARDISO numeric factorisation per mode with its analysis
reused (``ratio_pardiso_per_mode_vs_cholespy``: PARDISO is the fastest for a single solve;
its process time counts all its threads, ``pardiso_threads``).

Pattern: the built-in curved pleat at 1.4k faces, its motion to 100 degrees; candidates
are the kept strings of iterative-midpoint sampling, subsampled (seeded) to each size m.
The paper's relaxation (SLSQP) runs with a time cap per row (--paper-cap seconds, after which
it is stopped where it is and polished; such rows say "paper_capped": true), and the ratio
of times is reported.
"""
from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from stringfold.planner import load_pattern
from stringfold.planner.strings.modes import compute_modes
from stringfold.planner.strings.points import actuation_points
from stringfold.planner.motion.folding import FoldSettings, crease_drive, default_pin_face, build_model, fold_motion
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.sim.primo import RigidState
from stringfold.planner.sim import pardiso
from stringfold.planner.sim.solver import ManyRHSSolver, PatternSolver, SparseSPDSolver
from stringfold.planner.strings.paper_relaxation import solve_paper
from stringfold.planner.strings.selection import SelectionProblem, solve_ours
from stringfold.planner.sim.string_lengths import length_jacobians, vertex_velocity_matrix


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[66, 120, 210, 325])
    ap.add_argument("--poses", type=int, nargs="+", default=[3, 10])
    ap.add_argument("--paper-cap", type=float, default=600.0,
                    help="stop the paper's relaxation after this many seconds per row")
    ap.add_argument("--modes-only", action="store_true", help="only the modes' timings")
    args = ap.parse_args()
    p = load_pattern("builtin:curved-pleat")
    length = math.sqrt(4 * p.area / (math.sqrt(3) * 1400 * 1.15))
    mesh = mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=length), length)
    motion = fold_motion(mesh, FoldSettings(max_angle_deg=100, poses=21))
    points = actuation_points(mesh, "midpoints:3")
    k = len(points)
    ia, ib = np.triu_indices(k, 1)
    # All pairs that are long enough (pruning would keep too few for m = 325 here).
    keep = np.linalg.norm(points.position[ia] - points.position[ib], axis=1) > 0.05 * p.diagonal
    allpairs = np.stack([ia[keep], ib[keep]], axis=1)
    rng = np.random.default_rng(0)

    # Modes: one factorisation and all right-hand sides against one factorisation per mode.
    s = FoldSettings()
    model, _ = build_model(mesh, s)
    target, _, _ = crease_drive(mesh, model, s)
    pin = default_pin_face(mesh)
    kpose = len(motion.t) // 2
    state = RigidState(motion.R[kpose], motion.trans[kpose])
    model.alpha = np.sign(target) * np.minimum(np.abs(target), np.radians(motion.drive_deg[kpose]))
    pattern = model.block_pattern(pin)
    Hk = pattern.assemble(model.system_values(state)[0], 1e-12)  # reduced, in elimination order

    def clock(func, repeat=3):  # best process time of a few runs (the host is shared)
        best = math.inf
        for _ in range(repeat):
            t = time.process_time()
            func()
            best = min(best, time.process_time() - t)
        return best

    for m in args.sizes:
        sel = allpairs[rng.choice(len(allpairs), size=min(m, len(allpairs)), replace=False)]
        va, vb = points.vertex[sel[:, 0]], points.vertex[sel[:, 1]]
        Vm = vertex_velocity_matrix(model, state)
        _, J = length_jacobians(model, state, va, vb, Vm)
        rhs = -J[:, pattern.full_of].T.toarray()
        row = {"benchmark": "modes", "faces": len(mesh.faces), "unknowns": int(Hk.shape[0]),
               "m": int(len(sel))}
        for backend in ("cholespy", "superlu"):
            row[f"one_factorisation_{backend}_s"] = round(
                clock(lambda: ManyRHSSolver(Hk, backend=backend).solve(rhs)), 4)
        k = min(m, 8)  # per-mode factorisations (what is fastest for one solve), from 8

        def per_mode():
            for i in range(k):
                SparseSPDSolver(Hk, prepermuted=True).solve(rhs[:, i])

        t_each = clock(per_mode, 1) / k * m
        row["factorisation_per_mode_s"] = round(t_each, 3)
        row["ratio"] = round(t_each / row["one_factorisation_cholespy_s"], 1)
        row["ratio_superlu"] = round(t_each / row["one_factorisation_superlu_s"], 1)
        if pardiso.available():
            # PARDISO, what the motion's iterations use: its analysis once (not timed), then
            # one numeric factorisation with all m right-hand sides, and one per mode.
            ps = PatternSolver(pattern.indptr, pattern.indices)

            def all_at_once():
                ps.factor(Hk)
                ps.solve(rhs)

            def per_mode_pardiso():
                for i in range(k):
                    ps.factor(Hk)
                    ps.solve(rhs[:, i])

            row["pardiso_threads"] = pardiso.THREADS
            row["one_factorisation_pardiso_s"] = round(clock(all_at_once), 4)
            t_each_p = clock(per_mode_pardiso, 1) / k * m
            row["factorisation_per_mode_pardiso_s"] = round(t_each_p, 3)
            row["ratio_pardiso_per_mode_vs_cholespy"] = round(t_each_p / row["one_factorisation_cholespy_s"], 1)
        print(json.dumps(row), flush=True)
        if args.modes_only:
            continue
        for n in args.poses:
            times = np.arange(1, n + 1) / (n + 1)
            modes = compute_modes(mesh, motion, times, va, vb)
            row = {"benchmark": "selection", "m": int(len(sel)), "n": n}
            t = time.perf_counter()
            ours = solve_ours(SelectionProblem(modes.G, modes.bvec, modes.c, 0.1))
            row.update(ours_s=round(time.perf_counter() - t, 3), ours_objective=round(ours.objective, 5),
                       ours_strings=len(ours.strings), ours_gap=round(ours.gap, 4))
            t = time.perf_counter()
            paper = solve_paper(SelectionProblem(modes.G, modes.bvec, modes.c, 0.1),
                                time_limit=args.paper_cap)
            tp = time.perf_counter() - t
            row.update(paper_s=round(tp, 3), paper_objective=round(paper.objective, 5),
                       paper_strings=len(paper.strings), paper_capped=paper.solver != "paper",
                       speedup=round(tp / row["ours_s"], 1),
                       ours_not_worse=bool(ours.objective <= paper.objective + 1e-9))
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
