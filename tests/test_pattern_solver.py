"""The Gauss-Newton iterations' solver: PARDISO on a fixed pattern against SuperLU, and
the seam-aware touch test of the penetration check."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from stringfold.planner import load_pattern
from stringfold.planner.mesh.meshing import mesh_pattern
from stringfold.planner.motion.folding import FoldSettings, build_model, default_pin_face
from stringfold.planner.sim import pardiso
from stringfold.planner.sim.collision import coincident_ids, edge_face_intersections
from stringfold.planner.sim.primo import RigidState, helical_update
from stringfold.planner.sim.solver import PatternSolver, SparseSPDSolver


def _system(seed=0):
    mesh = mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=10.0), 10.0)
    model, _ = build_model(mesh, FoldSettings())
    rng = np.random.default_rng(seed)
    st = helical_update(RigidState.identity(model.n_faces), 0.02 * rng.normal(size=(model.n_faces, 6)))
    pattern = model.block_pattern(default_pin_face(mesh))
    vals, _ = model.system_values(st)
    return pattern, pattern.assemble(vals, translation_ridge=1e-10), rng


@pytest.mark.skipif(not pardiso.available(), reason="MKL PARDISO not installed")
def test_pardiso_on_the_fixed_pattern_matches_superlu_and_reuses_its_analysis():
    pattern, A, rng = _system()
    ps = PatternSolver(pattern.indptr, pattern.indices, backend="pardiso")
    b = rng.normal(size=(A.shape[0], 3))
    ref = SparseSPDSolver(A, prepermuted=True)
    for scale in (1.0, 2.0):  # a second matrix of the same pattern: no new analysis
        ps.factor(A * scale)
        x = ps.solve(b)
        assert np.abs(x - ref.solve(b) / scale).max() <= 1e-6 * np.abs(x).max()
    assert ps.analyses == 1 and ps.backend == "pardiso"
    # Entries outside the pattern (contact couplings) get an analysis of their own.
    n = A.shape[0]
    far = sp.csc_matrix(([1.0, 1.0], ([0, n - 1], [n - 1, 0])), shape=(n, n))
    B = (A + 1e-3 * far + 1e-3 * sp.identity(n)).tocsc()
    ps.factor(B)
    assert ps.analyses == 2
    assert np.abs(B @ ps.solve(b[:, 0]) - b[:, 0]).max() <= 1e-6 * np.abs(b).max()
    ps.factor(B * 1.5)  # same wider pattern: kept
    assert ps.analyses == 2


def test_superlu_fallback_solves_the_same_system():
    pattern, A, rng = _system(1)
    ps = PatternSolver(pattern.indptr, pattern.indices, backend="superlu")
    ps.factor(A)
    b = rng.normal(size=A.shape[0])
    assert ps.backend == "superlu"
    assert np.abs(A @ ps.solve(b) - b).max() <= 1e-6 * np.abs(b).max()


def test_vertices_that_coincide_at_rest_touch():
    # Two triangles along one side, the side's ends duplicated (a seam of an imported mesh),
    # and a third far away; nearly flat with rounding-size noise.
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0], [1, 0, 0], [1, -1, 0],
                  [5, 5, 0], [6, 5, 0], [5, 6, 0]], float)
    ids = coincident_ids(V, 1e-9)
    assert ids[0] == ids[3] and ids[1] == ids[4] and len(np.unique(ids)) == 7
    faces = np.array([[0, 1, 2], [3, 5, 4], [6, 7, 8]])
    edges = np.array([[0, 1], [1, 2], [2, 0], [3, 5], [5, 4], [4, 3], [6, 7], [7, 8], [8, 6]])
    assert len(edge_face_intersections(V, faces, edges, ids)) == 0


@pytest.mark.parametrize("pinned", [None, 0, 7])
def test_the_block_built_pattern_is_the_entry_built_one(pinned):
    """The sparsity structure and scatter map built from 6x6 blocks equal those built entry
    by entry (every face has an interior edge here), and assemble the same matrix."""
    from stringfold.planner.sim.sparse_pattern import BlockPattern

    mesh = mesh_pattern(load_pattern("builtin:curved-pleat", epsilon=8.0), 8.0)
    model = build_model(mesh, FoldSettings())[0]
    order = None if pinned is None else model.dof_order(pinned)
    fast = BlockPattern(model.n_faces, model.fi, model.fj, pinned, order)
    ref = BlockPattern(model.n_faces, model.fi, model.fj, pinned, order, by_blocks=False)
    for name in ("nnz", "indptr", "indices", "slot", "diag", "diag_translation", "full_of", "pos"):
        assert np.array_equal(getattr(fast, name), getattr(ref, name)), name
    values = np.random.default_rng(0).normal(size=len(ref.slot))
    assert (fast.assemble(values, 1e-9) != ref.assemble(values, 1e-9)).nnz == 0
