"""The Gauss-Newton solver never fails on a matrix PARDISO's Cholesky refuses."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from stringfold.planner.sim import pardiso
from stringfold.planner.sim.solver import PatternSolver


@pytest.mark.skipif(not pardiso.available(), reason="MKL PARDISO is not installed here")
def test_an_indefinite_matrix_is_solved_by_superlu_and_the_next_spd_one_by_pardiso(caplog):
    n = 40
    rng = np.random.default_rng(0)
    B = sp.random(n, n, density=0.1, random_state=1) + sp.identity(n)
    spd = (B @ B.T + sp.identity(n)).tocsc()
    spd.sort_indices()
    solver = PatternSolver(spd.indptr, spd.indices)
    b = rng.normal(size=n)
    indefinite = spd.copy()
    indefinite.data = indefinite.data.copy()
    d = indefinite.diagonal()
    indefinite = (indefinite - sp.diags(2.5 * d)).tocsc()  # now with negative pivots
    indefinite.sort_indices()
    with caplog.at_level("DEBUG", logger="stringfold.planner.sim.solver"):
        solver.factor(indefinite)
    assert "by SuperLU" in caplog.text  # PARDISO refused it
    assert np.allclose(indefinite @ solver.solve(b), b)
    solver.factor(spd)
    assert np.allclose(spd @ solver.solve(b), b)
