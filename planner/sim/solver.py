"""The sparse solver of every Gauss-Newton step: one factorisation, many right-hand sides.

SuperLU without pivoting in a geometric nested-dissection order of the sheet's face graph,
measured here faster than cholespy at every size up to 25k faces and than SuperLU's own
orderings (benchmarks/bench_solvers.py); it needs no extra wheel.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["SparseSPDSolver", "ManyRHSSolver", "nested_dissection"]


def nested_dissection(xy: np.ndarray, i: np.ndarray, j: np.ndarray, leaf: int = 64) -> np.ndarray:
    """Fill-reducing order of the nodes of a planar graph by geometric nested dissection.

    Nodes are split at the median of their longer axis; the nodes of one half that touch
    the other form the separator, ordered after both halves (recursively). On the flat
    sheet's face graph this beats SuperLU's minimum-degree orderings 2-5x (benchmarks/
    bench_solvers.py).

    Parameters
    ----------
    xy : (n, 2) float
        Node positions.
    i, j : (m,) int
        Graph edges.

    Returns
    -------
    (n,) int
        The order.
    """
    n = len(xy)
    adj = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    adj = (adj + adj.T).tocsr()

    def rec(ids):
        if len(ids) <= leaf:
            return [ids]
        p = xy[ids]
        axis = int(np.argmax(np.ptp(p, axis=0)))
        left = p[:, axis] < np.median(p[:, axis])
        if left.all() or not left.any():
            return [ids]
        right = np.zeros(n, bool)
        right[ids[~left]] = True
        lids = ids[left]
        sub = adj[lids]
        touches = np.bincount(np.repeat(np.arange(len(lids)), np.diff(sub.indptr)),
                              weights=right[sub.indices], minlength=len(lids)) > 0
        return rec(lids[~touches]) + rec(ids[~left]) + [lids[touches]]

    return np.concatenate(rec(np.arange(n)))


class SparseSPDSolver:
    """Factor a sparse SPD matrix once, solve for many right-hand sides.

    SuperLU without pivoting on a matrix permuted by a given fill-reducing order (the
    geometric nested dissection of the sheet), or with SuperLU's own symmetric
    minimum-degree order when none is given; never scipy's default COLAMD.

    Parameters
    ----------
    A : (n, n) sparse SPD
    order : (n,) int, optional
        Elimination order.
    prepermuted : bool
        ``A`` is already in its elimination order (e.g. assembled on a
        :class:`~stringfold.planner.sim.sparse_pattern.BlockPattern`): factor it as it is;
        ``solve`` then takes and returns vectors in that order.
    """

    def __init__(self, A: sp.spmatrix, order: np.ndarray | None = None, prepermuted: bool = False):
        from scipy.sparse.linalg import splu

        self.n = A.shape[0]
        self.order = None if prepermuted else order
        if prepermuted:
            spec = "NATURAL"
        elif order is not None:
            A = sp.csr_matrix(A)[order][:, order]
            spec = "NATURAL"
        else:
            spec = "MMD_AT_PLUS_A"
        self._lu = splu(sp.csc_matrix(A), permc_spec=spec, diag_pivot_thresh=0.0,
                        options={"SymmetricMode": True})

    def solve(self, b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, dtype=np.float64)
        if self.order is None:
            return self._lu.solve(b)
        x = np.empty_like(b)
        x[self.order] = self._lu.solve(b[self.order])
        return x


class ManyRHSSolver:
    """Factor a sparse SPD matrix once for many right-hand sides at a time (the actuation
    modes: every candidate string at one pose).

    cholespy's supernodal Cholesky (``CholeskySolverD``) when it is installed: its
    triangular solves with hundreds of right-hand sides cost 20-75x less than SuperLU's
    (numerics notes); else :class:`SparseSPDSolver`.

    Parameters
    ----------
    A : (n, n) sparse SPD
    order : (n,) int, optional
        Elimination order for the SuperLU fallback (cholespy orders by itself).
    backend : {"auto", "cholespy", "superlu"}
    """

    def __init__(self, A: sp.spmatrix, order: np.ndarray | None = None, backend: str = "auto"):
        self.n = A.shape[0]
        self._chol = None
        if backend in ("auto", "cholespy"):
            try:
                from cholespy import CholeskySolverD, MatrixType
            except ImportError:
                if backend == "cholespy":
                    raise
            else:
                csc = sp.csc_matrix(A)
                csc.sort_indices()
                self._chol = CholeskySolverD(self.n, csc.indptr.astype(np.int32),
                                             csc.indices.astype(np.int32),
                                             np.ascontiguousarray(csc.data, dtype=np.float64),
                                             MatrixType.CSC)
        self.backend = "cholespy" if self._chol is not None else "superlu"
        self._lu = None if self._chol is not None else SparseSPDSolver(A, order)

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solutions for ``b`` (n,) or (n, k)."""
        if self._lu is not None:
            return self._lu.solve(b)
        b = np.ascontiguousarray(b, dtype=np.float64)
        x = np.empty_like(b)
        self._chol.solve(b, x)
        return x
