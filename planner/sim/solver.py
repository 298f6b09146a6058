"""The sparse solvers of the Gauss-Newton steps.

* :class:`PatternSolver`, every iteration of a motion: matrices of one fixed sparsity
  pattern, MKL PARDISO with one symbolic analysis for the whole motion and a numeric
  Cholesky factorisation per iteration (:mod:`~stringfold.planner.sim.pardiso`; measured
  6-12x faster than SuperLU at 5k faces), SuperLU where MKL is missing.
* :class:`SparseSPDSolver`: SuperLU without pivoting in a geometric nested-dissection order
  of the sheet's face graph (faster than cholespy for one right-hand side at every size up
  to 25k faces and than SuperLU's own orderings, benchmarks/bench_solvers.py).
* :class:`ManyRHSSolver`: one factorisation for hundreds of right-hand sides (cholespy).
"""
from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

__all__ = ["SparseSPDSolver", "ManyRHSSolver", "PatternSolver", "nested_dissection"]

log = logging.getLogger(__name__)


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


class PatternSolver:
    """Factor SPD matrices of one sparsity pattern again and again; solve with the last.

    With MKL PARDISO (:func:`~stringfold.planner.sim.pardiso.available`) the symbolic
    analysis of the pattern runs once, in the constructor, and :meth:`factor` is only the
    numeric factorisation. A matrix with entries outside the pattern (the contact
    barrier's couplings of faces far apart on the sheet) gets an analysis of its own
    pattern, kept while the next matrices have that same pattern (the barrier's pairs
    often last several iterations). Without MKL every :meth:`factor` is a SuperLU
    factorisation (:class:`SparseSPDSolver`, the matrices already in elimination order).

    Parameters
    ----------
    indptr, indices : (n + 1,) int, (nnz,) int
        The pattern in CSC form (symmetric, sorted indices, every diagonal entry present).
    backend : {"auto", "pardiso", "superlu"}

    Attributes
    ----------
    backend : str
        "pardiso" or "superlu".
    analyses : int
        Symbolic analyses so far.
    factorisations : int
        Numeric factorisations so far (which factor :meth:`solve` uses).
    """

    def __init__(self, indptr: np.ndarray, indices: np.ndarray, backend: str = "auto"):
        from . import pardiso

        self.indptr, self.indices = np.asarray(indptr), np.asarray(indices)
        self.n = len(self.indptr) - 1
        self.analyses = 0
        self.factorisations = 0
        self._main = self._other = None
        self._other_key = None
        self._active = None
        self._lu = None
        use = backend == "pardiso" or (backend == "auto" and pardiso.available())
        if use:
            self._main = pardiso.PardisoSPD(self.indptr, self.indices)
            self.analyses += 1
        self.backend = "pardiso" if use else "superlu"

    def _same(self, A: sp.csc_matrix, indptr, indices) -> bool:
        return (A.nnz == len(indices) and (A.indices is indices or (
            np.array_equal(A.indptr, indptr) and np.array_equal(A.indices, indices))))

    def factor(self, A: sp.spmatrix) -> None:
        """Numeric factorisation of ``A`` (n, n) SPD, CSC on this pattern (or a wider one)."""
        self.factorisations += 1
        if not (sp.issparse(A) and A.format == "csc"):  # (a CSC matrix keeps its sorted flag)
            A = sp.csc_matrix(A)
        if self._main is None:
            self._lu = SparseSPDSolver(A, prepermuted=True)
            return
        if not A.has_sorted_indices:
            A.sort_indices()
        try:
            self._factor_pardiso(A)
        except np.linalg.LinAlgError as exc:
            # PARDISO's Cholesky needs a positive definite matrix; a Gauss-Newton matrix
            # that is only semidefinite (a sheet part held by nothing but its ridge)
            # factors by SuperLU without pivoting, as before PARDISO
            log.debug("%s: this factorisation by SuperLU", exc)
            self._lu = SparseSPDSolver(A, prepermuted=True)
            self._active = None

    def _factor_pardiso(self, A: sp.csc_matrix) -> None:
        if self._same(A, self.indptr, self.indices):
            self._active = None
            self._main.factor(A.data)
            self._active = self._main
            return
        from . import pardiso

        key = self._other_key
        if key is None or not self._same(A, key[0], key[1]):
            self._other = pardiso.PardisoSPD(A.indptr, A.indices)
            self._other_key = (A.indptr.copy(), A.indices.copy())
            self.analyses += 1
        self._active = None
        self._other.factor(A.data)
        self._active = self._other

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solutions for ``b`` (n,) or (n, k) with the last factor."""
        if self._active is None:
            return self._lu.solve(b)
        return self._active.solve(b)
