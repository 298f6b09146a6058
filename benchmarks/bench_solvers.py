"""Sparse SPD solvers on the Gauss-Newton matrix of the prism model, one JSON line each.

    python benchmarks/bench_solvers.py

Factor time of SuperLU without pivoting in our geometric nested-dissection order (what
planner.primo uses), of SuperLU with its own MMD_AT_PLUS_A order, and of cholespy when it is
installed (``pip install cholespy``), on a perturbed (non-flat) state of the built-in curved
pleat.
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from stringfold.planner import load_pattern
from stringfold.planner.motion.folding import FoldSettings, build_model
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.sim.primo import RigidState, helical_update
from stringfold.planner.sim.solver import SparseSPDSolver


def timed(func, repeat=3):
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        func()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    try:
        from cholespy import CholeskySolverD, MatrixType
    except ImportError:
        CholeskySolverD = None

    for faces in (1000, 2000, 4000, 8000, 20000):
        p = load_pattern("builtin:curved-pleat")
        length = math.sqrt(4 * p.area / (math.sqrt(3) * faces * 1.2))
        m = mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=length), length)
        model, _ = build_model(m, FoldSettings())
        rng = np.random.default_rng(0)
        st = helical_update(RigidState.identity(len(m.faces)), 0.01 * rng.normal(size=(len(m.faces), 6)))
        H, _ = model.system(st)
        A = H[6:, 6:].tocsr()
        A = A + sp.identity(A.shape[0]) * (1e-12 * A.diagonal().max())
        row = {"benchmark": "factor", "faces": len(m.faces), "unknowns": A.shape[0]}
        order = model.dof_order(0)
        row["superlu_nd_s"] = round(timed(lambda: SparseSPDSolver(A, order)), 4)
        csc = A.tocsc()
        row["superlu_mmd_s"] = round(timed(lambda: splu(csc, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                                        options={"SymmetricMode": True})), 4)
        if CholeskySolverD is not None:
            coo = A.tocoo()
            row["cholespy_s"] = round(timed(lambda: CholeskySolverD(
                A.shape[0], coo.row.astype(np.int32), coo.col.astype(np.int32), coo.data,
                MatrixType.COO)), 4)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
